"""Command-line options, read and validated as the files' own fields are.

Every option of ``prs3opt`` goes through the same types as the file key it stands for
(``--intervals`` is an ``ocp.intervals``, ``--limit force_max=120`` a ``limits.force_max``),
so an option the file format refuses is refused on the command line too, before any work,
as one :class:`~prs3opt.exceptions.ConfigError` line naming the option. Values are read as
YAML 1.2 scalars (:mod:`prs3opt.safe_yaml`): ``--intervals 1e3`` is 1000, ``--z .nan`` is a
number that is refused as not finite, ``--extent true`` a boolean that is refused as not a
number.

``--limit KEY=VALUE`` takes the keys of a session's ``limits:``: SI for forces (N), strokes
(m) and slider rates, a unit suffix for the angle and angular-speed limits
(``platform_speed_deg_s=30``, ``spherical_cone_deg=40``); every one may only tighten the
robot file's limit.
"""

from __future__ import annotations

import argparse
import re
from typing import Annotated, Any

from pydantic import Field

from prs3opt.budgets import MAX_MAP_POINTS, MAX_WORKERS
from prs3opt.config import Count, Number, RobotConfig, validate_model
from prs3opt.config_errors import validate_value
from prs3opt.exceptions import ConfigError
from prs3opt.exercise import LimitOverrides, check_tightens
from prs3opt.safe_yaml import check_path, load_yaml_text
from prs3opt.units import ANGLE_MAX, to_si

__all__ = [
    "Parser",
    "out_path",
    "scalar",
    "limit_item",
    "Workers",
    "MapHeight",
    "MapExtent",
    "MapPoints",
    "option",
    "cli_limits",
    "check_scheduler",
]

#: ``--workers``: worker processes.
Workers = Annotated[Count, Field(ge=1, le=MAX_WORKERS)]
#: ``workspace --z``: platform height above home, m.
MapHeight = Annotated[Number, Field(ge=-1.0, le=1.0)]
#: ``workspace --extent``: half-width of the map, rad.
MapExtent = Annotated[Number, Field(gt=0, le=ANGLE_MAX)]
#: ``workspace --points``: grid points per axis.
MapPoints = Annotated[Count, Field(ge=3, le=MAX_MAP_POINTS)]


class Parser(argparse.ArgumentParser):
    """argparse, with a usage error on one line (exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def out_path(text: str) -> str:
    """``--out``: a path the file system can hold (not empty, names and path not too long)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path; give an output folder")
    try:
        check_path(text, "folder")
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def scalar(text: str) -> Any:
    """An option's value as YAML 1.2 reads it (a number, a boolean, null or a text)."""
    try:
        value = load_yaml_text(text, "option")
    except ConfigError:
        return text
    return value if value is None or isinstance(value, bool | int | float) else text


def limit_item(text: str) -> tuple[str, Any]:
    """``--limit KEY=VALUE``: the key and the value as YAML reads it (``[200, 200, 180]``,
    ``null``)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not re.fullmatch(r"[a-z_0-9]+", key):
        raise argparse.ArgumentTypeError(f"{text!r}: give KEY=VALUE, e.g. force_max=120")
    try:
        return key, load_yaml_text(value, f"--limit {key}")
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def option(value: Any, annotation: Any, flag: str) -> Any:
    """An option's value validated as ``annotation`` (None stays None).

    Raises
    ------
    ConfigError
        ``--intervals: Input should be greater than or equal to 10 (got 3)``.
    """
    return None if value is None else validate_value(annotation, value, where=flag)


def cli_limits(items: list[tuple[str, Any]] | None, robot: RobotConfig) -> dict[str, Any]:
    """The ``--limit`` options as limit overrides (SI), checked to tighten ``robot``'s.

    Raises
    ------
    ConfigError
        A key given twice, an unknown key, a bare angle, a bad value, or a value that would
        loosen the robot file's limit (named with the robot's value).
    """
    data: dict[str, Any] = {}
    for key, value in items or []:
        if key in data:
            raise ConfigError(f"command line: --limit {key}: given twice; give it once")
        data[key] = value
    if not data:
        return {}
    si, renamed = to_si(data, file="command line", prefix="--limit ", context="session")
    given = validate_model(LimitOverrides, si, file="command line", prefix="--limit ",
                           renamed=renamed, units=True).overrides()
    check_tightens(given, robot.limits, file="command line", prefix="--limit ",
                   robot_file=robot.source, renamed=renamed)
    return given


def check_scheduler(address: str | None) -> str | None:
    """``--scheduler``: ``local`` or a Dask address ``tcp://host:port``.

    Raises
    ------
    ConfigError
        For anything else.
    """
    if address is None or address == "local":
        return address
    if not re.fullmatch(r"[a-z][a-z0-9+.-]*://[^\s/:]+(:\d{1,5})?/?", address):
        raise ConfigError(f"--scheduler: {address!r} is not 'local' or a scheduler address"
                          " such as tcp://host:8786")
    return address
