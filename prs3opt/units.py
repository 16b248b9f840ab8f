"""Units that cannot be mistaken: the unit of every angle and angular speed is in its key.

Patient, session and programme files are written by therapists, who think in degrees. In
those files an angle, an angular speed or a fraction carries its unit in its key's suffix,
and the value is converted once, when the file is loaded (:func:`to_si`); inside prs3opt
everything is SI (rad, rad/s, s, fractions):

==============  ============================  =====================================
suffix          unit in the file              stored as (key without the suffix)
==============  ============================  =====================================
``_deg``        degrees                       radians
``_rad``        radians                       radians
``_deg_s``      degrees per second            radians per second
``_rad_s``      radians per second            radians per second
``_percent``    percent                       fraction (50 -> 0.5)
==============  ============================  =====================================

Times are in seconds and their keys end in ``_s`` already (``hold_s``, ``rest_after_s``);
``repetitions`` are counts. The keys of :data:`QUANTITIES` *must* carry a suffix of their
kind: a bare ``dorsiflexion: 10`` is refused with a hint (``did you mean dorsiflexion_deg:
10?``), because 10 could be degrees or radians and the two differ 57-fold. Exercise files
are for engineers and stay in SI without suffixes (see docs/planning.md).

Plausibility bounds (:data:`ROM_MIN`, :data:`ANGLE_MAX`, :data:`SPEED_MAX`) are applied by
the models, in SI; they refuse what is clearly the other unit and they choose the hint.

The anatomical helpers map a foot's angles to the platform's and back (MODEL.md and
:class:`~prs3opt.config.PatientConfig`): plantarflexion is beta > 0 and dorsiflexion
beta < 0 for either foot; for a right foot inversion is alpha > 0 and eversion alpha < 0,
and a left foot mirrors alpha.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from prs3opt.exceptions import ConfigError

__all__ = [
    "DEG",
    "SUFFIXES",
    "KINDS",
    "QUANTITIES",
    "ROM_MIN",
    "ANGLE_MAX",
    "SPEED_MAX",
    "deg",
    "deg_s",
    "to_deg",
    "to_si",
    "file_keys",
    "platform_angles",
    "anatomical_angles",
]

#: One degree in radians.
DEG = math.pi / 180.0

#: Suffix -> (factor to SI, SI unit, the file's unit as shown in messages). Longest first.
SUFFIXES: dict[str, tuple[float, str, str]] = {
    "_deg_s": (DEG, "rad/s", "deg/s"),
    "_rad_s": (1.0, "rad/s", "rad/s"),
    "_deg": (DEG, "rad", "deg"),
    "_rad": (1.0, "rad", "rad"),
    "_percent": (0.01, "", "%"),
}

#: Kind of quantity -> the suffixes it may carry.
KINDS: dict[str, tuple[str, ...]] = {
    "angle": ("_deg", "_rad"),
    "angular_speed": ("_deg_s", "_rad_s"),
    "fraction": ("_percent",),
}

#: The keys (SI names) of patient, session and programme files that must carry a unit.
QUANTITIES: dict[str, str] = {
    "dorsiflexion": "angle", "plantarflexion": "angle", "inversion": "angle",
    "eversion": "angle", "range_step": "angle", "limit_margin": "angle",
    "link_angle_max": "angle", "spherical_cone": "angle",
    "inclination": "angle", "deviation": "angle",  # a patient's ankle.axes
    "speed": "angular_speed", "speed_limit": "angular_speed", "speed_step": "angular_speed",
    "speed_max": "angular_speed", "platform_speed": "angular_speed",
    "warmup": "fraction", "start": "fraction",
}

#: Smallest anatomical range of motion in one direction, rad (2 deg). A goniometer reads in
#: 1-2 deg steps and repeated clinical measurements of the ankle differ by several degrees
#: (e.g. Youdas et al., Arch Phys Med Rehabil 1993; Konor et al., Int J Sports Phys Ther
#: 2012): a smaller range is not a measurement, and 0.35 "deg" is a range in radians.
ROM_MIN = 2.0 * DEG
#: Largest ankle angle in any direction, rad (90 deg). The normal ranges are 20 deg
#: dorsiflexion, 50 deg plantarflexion, 35 deg inversion and 15 deg eversion (AAOS; Greene
#: and Heckman, The Clinical Measurement of Joint Motion, 1994); no ankle reaches 90 deg,
#: and 10 "rad" (573 deg) is a range in degrees.
ANGLE_MAX = 90.0 * DEG
#: Largest angular speed of the foot plate, rad/s (360 deg/s, a turn per second). The
#: ankle's fastest motion in walking, at push-off, is a few hundred deg/s (Winter,
#: Biomechanics and Motor Control of Human Movement); passive-motion devices move at a
#: fraction of a degree to a few degrees per second (14-230 deg/min for the Artromot E2) and
#: robot therapy at tens of deg/s; 15 "rad/s" (860 deg/s) is a speed in deg/s.
SPEED_MAX = 360.0 * DEG


def deg(value: float) -> float:
    """Degrees -> radians."""
    return float(value) * DEG


def deg_s(value: float) -> float:
    """Degrees per second -> radians per second."""
    return float(value) * DEG


def to_deg(value: float) -> float:
    """Radians (or rad/s) -> degrees (or deg/s)."""
    return float(value) / DEG


def file_keys(name: str) -> tuple[str, ...]:
    """The keys a file may use for the SI field ``name`` (``speed`` -> ``speed_deg_s``,
    ``speed_rad_s``); the name itself for a field that needs no unit."""
    kind = QUANTITIES.get(name)
    return (name,) if kind is None else tuple(name + s for s in KINDS[kind])


_WORDS = {"deg": "degrees", "deg/s": "degrees per second", "rad": "radians",
          "rad/s": "radians per second", "%": "percent"}


def _convert(value: Any, factor: float, unit: str, where: str) -> Any:
    def one(v: Any, at: str) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"{at}: expected a finite number of {_WORDS[unit]} (got {v!r})")
        return float(v) * factor

    if isinstance(value, list | tuple):
        return [one(v, f"{where}[{k}]") for k, v in enumerate(value)]
    return one(value, where)


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _plausible(base: str, kind: str, si: float, context: str) -> bool:
    if kind == "angle":
        lo = ROM_MIN if context == "patient" else 0.0
        return lo <= si <= ANGLE_MAX
    return 0.0 < si <= SPEED_MAX


def _hint(base: str, kind: str, value: Any, context: str) -> str:
    """How a bare value of a unit-bearing key should be written."""
    keys = file_keys(base)
    if kind == "fraction":
        if isinstance(value, list) and all(isinstance(v, int | float) for v in value):
            pct = [_fmt(100 * v) if v <= 1 else _fmt(v) for v in value]
            return f"did you mean {keys[0]}: [{', '.join(pct)}]?"
        if isinstance(value, int | float) and not isinstance(value, bool):
            return f"did you mean {keys[0]}: {_fmt(100 * value if value <= 1 else value)}?"
        return f"write {keys[0]}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"write {keys[0]} or {keys[1]}"
    as_deg = _plausible(base, kind, value * DEG, context)
    as_rad = _plausible(base, kind, value, context)
    if as_deg and not as_rad:
        return f"did you mean {keys[0]}: {_fmt(value)}?"
    if as_rad and not as_deg:
        return f"did you mean {keys[0]}: {_fmt(value / DEG)} ({_fmt(value)} read as radians)?"
    if as_deg and as_rad:
        return f"did you mean {keys[0]}: {_fmt(value)} or {keys[1]}: {_fmt(value)}?"
    return f"write {keys[0]} or {keys[1]}"


def to_si(data: Any, *, file: str = "<config>", prefix: str = "", skip: Iterable[str] = (),
          context: str = "session") -> tuple[Any, dict[str, tuple[str, float, str]]]:
    """Convert every unit-suffixed key of a mapping (recursively) to SI; refuse bare ones.

    Parameters
    ----------
    data : dict, list or value
        The parsed YAML.
    file : str
        The file, for error messages.
    prefix : str
        Key path of ``data`` inside the file (``"items[2]."``).
    skip : iterable of str
        Keys whose values are left as they are (an inline SI exercise).
    context : {"patient", "session", "programme"}
        The kind of file (the plausible ranges of its hints).

    Returns
    -------
    converted : same type as ``data``
        The data with ``plantarflexion_deg: 15`` turned into ``plantarflexion: 0.2618``.
    renamed : dict of str to (str, float, str)
        SI key path (dotted, with ``.0`` indices, as pydantic reports it) -> the key path as
        written in the file, the factor from the file's unit to SI and the file's unit, to
        report validation errors in the file's words and units.

    Raises
    ------
    ConfigError
        A bare value for a key of :data:`QUANTITIES` (with a hint), a non-numeric value
        under a unit suffix, or one quantity given twice (``speed_deg_s`` and
        ``speed_rad_s``).

    Examples
    --------
    >>> from prs3opt.units import to_si
    >>> to_si({"speed_deg_s": 18.0, "hold_s": 2})[0]  # doctest: +ELLIPSIS
    {'speed': 0.314159..., 'hold_s': 2}
    """
    skip = set(skip)
    renamed: dict[str, tuple[str, float, str]] = {}

    def walk(node: Any, path: str, dotted: str) -> Any:
        if isinstance(node, Mapping):
            out: dict[str, Any] = {}
            given: dict[str, str] = {}
            for key, value in node.items():
                k = str(key)
                if k in skip:
                    out[k] = value
                    continue
                if k in QUANTITIES:
                    kind = QUANTITIES[k]
                    what = {"angle": "an angle", "angular_speed": "an angular speed",
                            "fraction": "a fraction"}[kind]
                    raise ConfigError(
                        f"{file}: {path}{k}: {value!r} has no unit; {what} here carries its"
                        f" unit in its key ({' or '.join(file_keys(k))}):"
                        f" {_hint(k, kind, value, context)}")
                for suffix, (factor, _si, unit) in SUFFIXES.items():
                    base = k[: -len(suffix)]
                    if k.endswith(suffix) and suffix in KINDS.get(QUANTITIES.get(base, ""), ()):
                        if base in given:
                            raise ConfigError(f"{file}: {path}{k}: give {given[base]} or {k},"
                                              " not both")
                        given[base] = k
                        out[base] = _convert(value, factor, unit, f"{file}: {path}{k}")
                        renamed[f"{dotted}{base}"] = (f"{path}{k}", factor, unit)
                        break
                else:
                    out[k] = walk(value, f"{path}{k}.", f"{dotted}{k}.")
            return out
        if isinstance(node, list):
            base_path, base_dotted = path.rstrip("."), dotted.rstrip(".")
            return [walk(v, f"{base_path}[{i}].", f"{base_dotted}.{i}.")
                    for i, v in enumerate(node)]
        return node

    return walk(data, prefix, ""), renamed


def platform_angles(side: str, *, plantarflexion: float = 0.0, dorsiflexion: float = 0.0,
                    inversion: float = 0.0, eversion: float = 0.0) -> tuple[float, float]:
    """(alpha, beta) of the platform, rad, for anatomical angles (rad, each >= 0).

    Plantarflexion and dorsiflexion (and inversion and eversion) are opposite directions:
    give at most one of each pair, or the two are added with their signs.
    """
    sign = 1.0 if side == "right" else -1.0
    return sign * (inversion - eversion), plantarflexion - dorsiflexion


def anatomical_angles(side: str, alpha: float, beta: float) -> dict[str, float]:
    """The anatomical reading of a platform pose, rad (each >= 0, one of each pair zero)."""
    a = alpha if side == "right" else -alpha
    return {"plantarflexion": max(beta, 0.0), "dorsiflexion": max(-beta, 0.0),
            "inversion": max(a, 0.0), "eversion": max(-a, 0.0)}
