"""Session and item files: what a therapist writes, validated in the file's own units.

A session file (``configs/sessions/*.yaml``) names a robot and a patient and lists its items:
exercise files, inline exercises (SI) or anatomical movements in therapist units (``_deg``,
``_deg_s``, ``_percent``; times in ``_s``), converted to SI once, at loading
(:mod:`prs3opt.units`). :func:`load_session` also checks the session against its robot and
patient before anything is planned (:func:`check_session`): its limits only tighten the
robot's, and no movement asks for more than the patient's working range. Planning is in
:mod:`prs3opt.session`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from prs3opt.budgets import MAX_ITEM_REPETITIONS, MAX_ITEMS, MAX_TEXT_LENGTH
from prs3opt.config import (
    Count,
    Name,
    Number,
    PatientConfig,
    Ref,
    RobotConfig,
    Text,
    TimeSpan,
    budget,
    expect_kind,
    load_patient_config,
    load_robot_config,
    read_yaml,
    resolve_config,
    validate_model,
)
from prs3opt.exceptions import ConfigError
from prs3opt.exercise import CheckRate, Intervals, LimitOverrides, check_tightens
from prs3opt.units import ANGLE_MAX, SPEED_MAX, to_deg, to_si

__all__ = [
    "MOVEMENTS",
    "SessionItem",
    "SessionConfig",
    "session_from_dict",
    "check_session",
    "load_session",
]

#: The movements a session item can name (anatomical terms).
MOVEMENTS = ("dorsiflexion_plantarflexion", "inversion_eversion", "circumduction")

#: A warm-up amplitude, a fraction in (0, 1] (``_percent`` in files).
Fraction = Annotated[Number, Field(gt=0, le=1)]
#: An end range, rad: 0 (unused) up to 90 deg (:data:`prs3opt.units.ANGLE_MAX`).
Angle = Annotated[Number, Field(ge=0, le=ANGLE_MAX)]
#: An angular speed, rad/s: above 0, at most 360 deg/s (:data:`prs3opt.units.SPEED_MAX`).
Speed = Annotated[Number, Field(gt=0, le=SPEED_MAX)]
#: Warm-up amplitudes: at most 20.
Warmup = Annotated[list[Fraction], Field(max_length=20)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class SessionItem(_Model):
    """One item of a session: an exercise (file or inline) or an anatomical movement.

    Angles in rad, speeds in rad/s, times in s (files may use ``_deg``, ``_deg_s``).
    """

    name: Name | None = None
    """Shown in the report (default: the movement or the exercise's name)."""
    exercise: Ref | dict[str, Any] | None = None
    """An exercise file (name under configs/exercises or path) or an inline exercise (SI)."""
    movement: Literal["dorsiflexion_plantarflexion", "inversion_eversion",
                      "circumduction"] | None = None
    """An anatomical movement planned from the ranges below."""
    dorsiflexion: Angle = 0.0
    """Toes up at the end range, rad."""
    plantarflexion: Angle = 0.0
    """Toes down at the end range, rad."""
    inversion: Angle = 0.0
    """Sole inward at the end range, rad."""
    eversion: Angle = 0.0
    """Sole outward at the end range, rad."""
    speed: Speed | None = None
    """Peak angular speed of the movement, rad/s (required for a movement)."""
    hold_s: TimeSpan = 0.0
    """Hold at each end range, s (movements only)."""
    turns: Annotated[Count, Field(ge=1, le=20)] = 2
    """Circumduction: full turns at the full range per repetition (each repetition adds
    half a turn fading in before them and half a turn fading out after them)."""
    repetitions: Annotated[Count, budget("repetitions", 1, MAX_ITEM_REPETITIONS)] | None = None
    """Repetitions (default: the exercise file's, or 1); warm-up repetitions included."""
    rest_between_s: TimeSpan | None = None
    """Rest at the rest pose between repetitions, s (default: the exercise's, or 0)."""
    rest_after_s: TimeSpan | None = None
    """Rest after this item, s (default: the session's ``rest_between_items_s``)."""
    warmup: Warmup | None = None
    """Amplitudes of the first repetitions as fractions (file: ``warmup_percent``);
    default the session's."""
    mode: Literal["track", "time_optimal", "shaped"] | None = None
    """Planning mode (default the session's)."""
    pivot: Literal["platform", "ankle"] | None = None
    """Centre of the rotations (default the session's; see :class:`SessionConfig`)."""

    @model_validator(mode="after")
    def _one_kind(self) -> SessionItem:
        if (self.exercise is None) == (self.movement is None):
            raise ValueError("give either exercise: (a file or an inline exercise) or"
                             f" movement: (one of {', '.join(MOVEMENTS)}), exactly one")
        if self.movement is not None:
            if self.speed is None:
                raise ValueError("a movement needs speed_deg_s (its peak angular speed)")
            ranges = self.ranges()
            if not any(v > 0 for v in ranges.values()):
                keys = " or ".join(f"{k}_deg" for k in ranges)
                raise ValueError(f"a {self.movement} movement needs {keys} above 0")
        else:
            given = [k for k in ("dorsiflexion", "plantarflexion", "inversion", "eversion",
                                 "speed", "hold_s", "turns") if k in self.model_fields_set]
            if given:
                raise ValueError(f"{', '.join(given)} apply to a movement: only; for an"
                                 " exercise file change its reference (or use movement:)")
        return self

    def ranges(self) -> dict[str, float]:
        """The end ranges this movement uses, rad, by anatomical direction."""
        if self.movement == "dorsiflexion_plantarflexion":
            keys: tuple[str, ...] = ("dorsiflexion", "plantarflexion")
        elif self.movement == "inversion_eversion":
            keys = ("inversion", "eversion")
        elif self.movement == "circumduction":
            keys = ("dorsiflexion", "plantarflexion", "inversion", "eversion")
        else:
            keys = ()
        return {k: getattr(self, k) for k in keys}

    def label(self) -> str:
        """The item's name for reports."""
        if self.name:
            return self.name
        if self.movement:
            return self.movement.replace("_", " / ")
        if isinstance(self.exercise, str):
            return Path(self.exercise).stem
        return str((self.exercise or {}).get("name", "exercise"))


class SessionConfig(_Model):
    """A session: robot, patient, planning options, rests, warm-up and items (SI)."""

    name: Name = "session"
    description: Text = ""
    robot: Ref = "paper"
    """Robot config name or path."""
    patient: Ref = "default"
    """Patient config name or path."""
    mode: Literal["track", "time_optimal", "shaped"] = "shaped"
    """Planning mode of every item (an item may override it)."""
    pivot: Literal["platform", "ankle"] | None = None
    """Centre of the rotations of every item (an item may override it): ``ankle`` keeps the
    patient's ankle centre at its height (the platform's height follows the tilt),
    ``platform`` rotates about the platform centre; default: ``platform`` for movements, an
    exercise file's own ``pivot:`` for exercise items."""
    warmup: Warmup = []
    """Amplitudes of each item's first repetitions (file: ``warmup_percent: [50, 75]``)."""
    rest_start_s: TimeSpan = 1.0
    """Rest at the rest pose before the first item, s."""
    rest_between_items_s: TimeSpan = 3.0
    """Rest between items, s (an item's ``rest_after_s`` overrides it)."""
    rest_end_s: TimeSpan = 1.0
    """Rest after the last item, s."""
    speed_limit: Speed | None = None
    """The therapist's largest platform angular speed for the whole session, rad/s
    (file: ``speed_limit_deg_s``)."""
    limits: LimitOverrides = LimitOverrides()
    """Limits for the whole session (the robot's keys, SI; in a file the angle and angular
    speed keys carry their unit: ``platform_speed_deg_s``); they may only tighten the
    robot's."""
    intervals: Intervals | None = None
    """OCP intervals per planned repetition (default: 5 per second, 30 to 200)."""
    rate: CheckRate = 1000.0
    """Dense verification rate, Hz."""
    items: Annotated[list[SessionItem], Field(min_length=1, max_length=MAX_ITEMS)]
    """The items, in order."""
    notes: Annotated[list[Annotated[str, Field(max_length=MAX_TEXT_LENGTH)]],
                     Field(max_length=1000)] = []
    """Notes for the report (e.g. a programme's ranges clipped to the patient's limits)."""
    source: str = Field(default="<memory>", exclude=True)

    def folder(self) -> Path | None:
        """The folder of the session file (None for a session built in memory)."""
        return None if self.source == "<memory>" else Path(self.source).parent

    def robot_path(self) -> Path:
        """The robot config file."""
        return resolve_config(self.robot, "robot", relative_to=self.folder())

    def patient_path(self) -> Path:
        """The patient config file."""
        return resolve_config(self.patient, "patients", relative_to=self.folder())


# ====================================================================== loading
def _from_dict(data: dict[str, Any], file: str
               ) -> tuple[SessionConfig, dict[str, tuple[str, float, str]]]:
    si, renamed = to_si(data, file=file, skip=("exercise",), context="session")
    cfg = validate_model(SessionConfig, si, file=file, renamed=renamed, units=True)
    return cfg.model_copy(update={"source": file}), renamed


def session_from_dict(data: dict[str, Any], *, file: str = "<memory>") -> SessionConfig:
    """Validate a session mapping in the units of a session file (``_deg``, ``_deg_s``,
    ``_percent``; times in ``_s``).

    Raises
    ------
    ConfigError
        Naming the file, the key path as written (``items[1].plantarflexion_deg``), the
        value in the file's unit and what is allowed; a bare angle or speed (``speed: 20``)
        with a hint.
    """
    return _from_dict(data, file)[0]


def _limit_keys(renamed: dict[str, tuple[str, float, str]], prefix: str = "limits."
                ) -> dict[str, tuple[str, float, str]]:
    return {k.removeprefix(prefix): v for k, v in renamed.items() if k.startswith(prefix)}


def check_session(cfg: SessionConfig, robot: RobotConfig, patient: PatientConfig, *,
                  renamed: dict[str, tuple[str, float, str]] | None = None) -> None:
    """Check a session against its robot and patient before anything is planned.

    Its ``limits:`` may only tighten the robot file's, and no movement item may ask for
    more than the patient's working range in any direction (the patient's range is the
    patient's limit).

    Raises
    ------
    ConfigError
        Naming the key as written, the value, and the robot's or the patient's bound.
    """
    renamed = renamed or {}
    check_tightens(cfg.limits.overrides(), robot.limits, file=cfg.source,
                   robot_file=robot.source, renamed=_limit_keys(renamed))
    working = patient.working_limits()
    for k, item in enumerate(cfg.items):
        for direction, r in item.ranges().items():
            if r > working[direction] * (1 + 1e-12):
                key = renamed.get(f"items.{k}.{direction}", (f"items[{k}].{direction}",))[0]
                raise ConfigError(
                    f"{cfg.source}: {key}: {to_deg(r):.4g} deg is beyond the patient's working"
                    f" limit of {to_deg(working[direction]):.4g} deg in {direction}"
                    f" ({patient.source}: range_of_motion x working_fraction); the patient's"
                    " range is the limit: ask for at most that")


def load_session(ref: str | Path) -> SessionConfig:
    """Load a session file by path or by name under ``configs/sessions``.

    Its robot and patient files must exist, its limits may only tighten the robot's and
    its movements stay within the patient's working range (:func:`check_session`); the
    items' exercise files are resolved when the session is planned.

    Raises
    ------
    ConfigError
        On a missing file, invalid YAML, an unknown key or a bad value (in the file's
        words), a limit that would loosen the robot's, or a range beyond the patient's.
    """
    path = resolve_config(ref, "sessions")
    data = read_yaml(path)
    expect_kind(data, "session", str(path))
    data.setdefault("name", path.stem)
    cfg, renamed = _from_dict(data, str(path))
    found = {}
    for what, fn in (("robot", cfg.robot_path), ("patient", cfg.patient_path)):
        try:
            found[what] = fn()
        except ConfigError as exc:
            raise ConfigError(f"{path}: {what}: {exc}") from None
    check_session(cfg, load_robot_config(found["robot"]), load_patient_config(found["patient"]),
                  renamed=renamed)
    return cfg
