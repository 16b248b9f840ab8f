"""Exercise files for planning: the reference, the mode, repetitions, rests and limits.

An exercise file names a robot and a patient, describes the reference motion (``reference:``,
see :mod:`prs3opt.reference`) and how to plan it (``mode:``, ``limits:``, ``ocp:``). The
foundation's motion files (``robot``, ``patient``, ``motion``) are accepted too: ``motion:`` is
read as a reference of type ``expression`` and planned in ``track`` mode.

Every model forbids unknown keys; errors are :class:`~prs3opt.exceptions.ConfigError` naming
the file, the key path, the value and what is allowed. SI units throughout (m, rad, s, N).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import (
    ConfigDict,
    Field,
    ValidationError,
    create_model,
    model_validator,
)

from prs3opt.config import (
    ConfigModel,
    ExerciseConfig,
    Finite,
    Limits,
    NonNegative,
    PoseExpressions,
    Positive,
    Vec3,
    format_validation_error,
    read_yaml,
    resolve_config,
)
from prs3opt.exceptions import ConfigError
from prs3opt.reference import (
    CircumductionReference,
    ExpressionReference,
    HoldReference,
    RampReference,
    Reference,
    SineReference,
    sequence,
)

__all__ = [
    "MODES",
    "ExpressionSpec",
    "SineSpec",
    "CircumductionSpec",
    "HoldSpec",
    "RampSpec",
    "SequenceSpec",
    "ReferenceSpec",
    "Rest",
    "LimitOverrides",
    "OcpOptions",
    "VerifyOptions",
    "PlanningExercise",
    "load_exercise",
]

#: The planning modes.
MODES = ("track", "time_optimal", "shaped")

HOME: tuple[float, float, float] = (0.0, 0.0, 0.0)


class _Model(ConfigModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


# ---------------------------------------------------------------------- references
class ExpressionSpec(PoseExpressions):
    """``type: expression``: q_ref(t) by three expressions of ``t`` (the motion format)."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)
    key_path: ClassVar[str] = "reference"

    type: Literal["expression"] = "expression"
    duration: Positive
    """Duration, s."""
    samples: Annotated[int, Field(ge=2)] | None = None
    """Number of samples (used by ``simulate``; the planner chooses its own grids)."""


class _Periodic(_Model):
    period: Positive
    """Period of one cycle, s."""
    cycles: Positive = 1.0
    """Number of cycles; the duration is cycles * period."""
    phase: Finite = 0.0
    """Phase at t = 0, rad."""
    fade: NonNegative = 0.0
    """Minimum-jerk fade-in and fade-out of the amplitude, s (0: none)."""

    @model_validator(mode="after")
    def _fade_fits(self) -> _Periodic:
        if 2 * self.fade > self.cycles * self.period:
            raise ValueError(
                f"fade = {self.fade:g} s is longer than half the duration"
                f" ({self.cycles * self.period:g} s)"
            )
        return self


class SineSpec(_Periodic):
    """``type: sine``: center + amplitude sin(2 pi t / period + phase), per coordinate."""

    type: Literal["sine"] = "sine"
    center: Vec3 = HOME
    """(z m, alpha rad, beta rad) about which to oscillate."""
    amplitude: Vec3
    """(z m, alpha rad, beta rad) amplitudes."""


class CircumductionSpec(_Periodic):
    """``type: circumduction``: an ellipse in (alpha, beta) with the given semi-axes."""

    type: Literal["circumduction"] = "circumduction"
    center: Vec3 = HOME
    """(z m, alpha rad, beta rad) of the ellipse's centre."""
    semi_axes: tuple[Positive, Positive]
    """Semi-axes along alpha and beta, rad."""
    direction: Literal["counterclockwise", "clockwise"] = "counterclockwise"
    """Direction of travel in the (alpha, beta) plane."""


class HoldSpec(_Model):
    """``type: hold``: a pose held for a time."""

    type: Literal["hold"] = "hold"
    duration: Positive
    """Duration, s."""
    pose: Vec3 | None = None
    """(z m, alpha rad, beta rad); default where the previous part ends (or home)."""


class RampSpec(_Model):
    """``type: ramp``: minimum-jerk point-to-point motion (at rest at both ends)."""

    type: Literal["ramp"] = "ramp"
    duration: Positive
    """Duration, s."""
    to: Vec3
    """Final pose (z m, alpha rad, beta rad)."""
    from_: Vec3 | None = Field(default=None, alias="from")
    """Initial pose; default where the previous part ends (or home)."""


class SequenceSpec(_Model):
    """``type: sequence``: parts played one after the other."""

    type: Literal["sequence"] = "sequence"
    parts: Annotated[list[ReferenceSpec], Field(min_length=1)]
    """The parts, in order."""


ReferenceSpec = Annotated[
    ExpressionSpec | SineSpec | CircumductionSpec | HoldSpec | RampSpec | SequenceSpec,
    Field(discriminator="type"),
]
SequenceSpec.model_rebuild()


def _build(spec: Any, where: str, previous_end: tuple[float, ...]) -> Reference:
    """The Reference of a spec; ``previous_end`` fills omitted start poses."""
    if isinstance(spec, ExpressionSpec):
        return ExpressionReference(spec.duration, spec.z, spec.alpha, spec.beta, where=where)
    if isinstance(spec, SineSpec):
        return SineReference(spec.center, spec.amplitude, spec.period, spec.cycles,
                             spec.phase, spec.fade)
    if isinstance(spec, CircumductionSpec):
        return CircumductionReference(spec.center, spec.semi_axes, spec.period, spec.cycles,
                                      spec.phase, spec.fade, spec.direction == "clockwise")
    if isinstance(spec, HoldSpec):
        return HoldReference(tuple(spec.pose or previous_end), spec.duration)
    if isinstance(spec, RampSpec):
        return RampReference(tuple(spec.from_ or previous_end), spec.to, spec.duration)
    parts: list[Reference] = []
    end = previous_end
    for k, part in enumerate(spec.parts):
        ref = _build(part, f"{where}.parts[{k}]", end)
        parts.append(ref)
        end = tuple(float(v) for v in ref.end)
    return sequence(parts, where=where)


# ---------------------------------------------------------------------- options
class Rest(_Model):
    """Rests (the pose held still), s."""

    start: NonNegative = 0.0
    """Before the first repetition, at the reference's start pose, s."""
    end: NonNegative = 0.0
    """After the last repetition, at the reference's end pose, s."""
    between: NonNegative = 0.0
    """Between repetitions, s."""


class _LimitOverridesBase(_Model):
    """Overrides of the robot's limits: same keys; ``null`` drops a limit (not the stroke)."""

    def overrides(self) -> dict[str, Any]:
        """The keys given in the file (None where set to ``null``)."""
        return {k: getattr(self, k) for k in self.model_fields_set}


def _optional(field: Any) -> tuple[Any, Any]:
    """A Limits field as an optional override (same type and constraints, default None)."""
    return (field.rebuild_annotation() | None,
            Field(default=None, description=field.description))


#: The robot's ``limits:`` keys, each optional: one source of truth, :class:`Limits`.
LimitOverrides = create_model(
    "LimitOverrides", __base__=_LimitOverridesBase, __module__=__name__,
    **{name: _optional(f) for name, f in Limits.model_fields.items()},
)


class OcpOptions(_Model):
    """Options of the optimal control problem."""

    intervals: Annotated[int, Field(ge=10, le=4000)] = 100
    """Number of OCP intervals N."""
    tracking_scale: tuple[Positive, Positive, Positive] = (0.005, 0.01, 0.01)
    """track: deviation that costs as much as one unit (z m, alpha rad, beta rad)."""
    jerk_weight: NonNegative = 1e-4
    """Weight of the jerk regularisation (relative to the main objective)."""
    max_stretch: Annotated[float, Field(ge=1, le=100)] = 3.0
    """shaped: largest duration as a multiple of the reference's duration."""
    max_progress: Annotated[float, Field(ge=1.0, le=100.0)] = 2.0
    """time_optimal, shaped: largest advance of the path parameter sigma in one interval, as
    a multiple of T_ref / N (keeps the check points dense along the path where the path
    stands still, e.g. in rests, and sigma would otherwise race past them)."""
    hessian: Literal["auto", "exact", "gauss-newton", "limited-memory"] = "auto"
    """IPOPT's Hessian of the Lagrangian: ``exact`` (second derivatives, the NLP expanded to
    scalar operations), ``gauss-newton`` (the objective's Hessian only, the constraints'
    curvature left out; in track mode the pointwise constraints run as compiled C),
    ``limited-memory`` (L-BFGS), or ``auto`` (gauss-newton)."""
    max_iter: Annotated[int, Field(ge=1)] = 1000
    """Largest number of IPOPT iterations."""
    tolerance: Positive = 1e-8
    """IPOPT's convergence tolerance."""
    transcription: Literal["auto", "bspline", "multiple_shooting_jerk", "phased_bspline"] = "auto"
    """The NLP's transcription: ``bspline`` (control points of a uniform cubic B-spline,
    no continuity constraints), ``multiple_shooting_jerk`` (states at the nodes, jerk per
    interval, exact continuity constraints); both give the same piecewise cubics;
    ``phased_bspline`` (time_optimal only, experimental): one B-spline of sigma per smooth
    piece of the reference, each with its own duration, rests held for their own time.
    ``auto``: ``bspline``."""
    screening: bool = True
    """Leave blocks of path constraints far from their limits out of the NLP (``track`` and
    ``shaped``); every block left out is checked on the OCP grid after the solve and joins
    the NLP (solved again from the solution) when it comes near its limit."""


class VerifyOptions(_Model):
    """Options of the dense verification."""

    rate: Annotated[float, Field(ge=1000, le=1e6)] = 1000.0
    """Sampling rate of the dense grid, Hz (at least 1 kHz)."""


class PlanningExercise(_Model):
    """An exercise to plan: robot, patient, reference, mode and limits."""

    name: str = "exercise"
    description: str = ""
    robot: str = "paper"
    """Robot config name or path."""
    patient: str | None = None
    """Patient config name or path (None: no patient load and no range of motion)."""
    mode: Literal["track", "time_optimal", "shaped"] = "shaped"
    """track, time_optimal or shaped (see docs/planning.md)."""
    reference: ReferenceSpec
    """The reference motion (one repetition)."""
    repetitions: Annotated[int, Field(ge=1, le=1000)] = 1
    """Number of repetitions of the reference."""
    rest: Rest = Rest()
    """Rests at the start, the end and between repetitions, s."""
    speed_limit: Positive | None = None
    """The therapist's largest platform angular speed |omega|, rad/s (None: robot's only)."""
    limits: LimitOverrides = LimitOverrides()
    """Overrides of the robot's limits."""
    ocp: OcpOptions = OcpOptions()
    verify: VerifyOptions = VerifyOptions()
    source: str = Field(default="<memory>", exclude=True)

    def build_reference(self) -> Reference:
        """The whole reference: rests, repetitions (with rests between) and the motion.

        Raises
        ------
        ConfigError
            When repetitions are asked for but the reference does not end where it starts,
            or when the parts of a sequence do not meet.
        """
        where = f"{self.source}: reference"
        body = _build(self.reference, where, HOME)
        start, end = body.start, body.end
        if self.repetitions > 1 and np.abs(start - end).max() > 1e-6:
            raise ConfigError(
                f"{self.source}: repetitions: {self.repetitions} repetitions need a reference"
                f" that ends where it starts; it starts at {np.round(start, 6).tolist()} and"
                f" ends at {np.round(end, 6).tolist()}"
            )
        parts: list[Reference] = []
        if self.rest.start > 0:
            parts.append(HoldReference(tuple(start), self.rest.start))
        for k in range(self.repetitions):
            parts.append(body)
            if self.rest.between > 0 and k < self.repetitions - 1:
                parts.append(HoldReference(tuple(end), self.rest.between))
        if self.rest.end > 0:
            parts.append(HoldReference(tuple(end), self.rest.end))
        return sequence(parts, where=where)

    def limits_for(self, robot_limits: Limits) -> Limits:
        """The robot's limits with this exercise's overrides and speed limit applied.

        Raises
        ------
        ConfigError
            When the merged limits are inconsistent (e.g. force_min above force_max).
        """
        overrides = self.limits.overrides()
        try:
            merged = robot_limits.merged(overrides)
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, self.source, "limits.")) from None
        if self.speed_limit is not None:
            speed = merged.platform_speed
            speed = self.speed_limit if speed is None else min(speed, self.speed_limit)
            merged = merged.model_copy(update={"platform_speed": speed})
        return merged

    def robot_path(self) -> Path:
        """The robot config file (resolved relative to the exercise file)."""
        return resolve_config(self.robot, "robot", relative_to=self._folder())

    def patient_path(self) -> Path | None:
        """The patient config file, or None."""
        if self.patient is None:
            return None
        return resolve_config(self.patient, "patients", relative_to=self._folder())

    def _folder(self) -> Path | None:
        return None if self.source == "<memory>" else Path(self.source).parent


_MOTION_KEYS = {"robot", "patient", "motion"}


def _validate(data: dict[str, Any], file: str) -> PlanningExercise:
    try:
        return PlanningExercise.model_validate(data, context={"file": file, "prefix": ""})
    except ConfigError as exc:
        raise ConfigError(str(exc)) from None
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, file)) from None


def _from_motion_file(data: dict[str, Any], file: str) -> PlanningExercise:
    """Read a foundation motion file (robot, patient, motion) as a track exercise."""
    if set(data) <= _MOTION_KEYS:
        try:
            cfg = ExerciseConfig.model_validate(data, context={"file": file, "prefix": ""})
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, file)) from None
        data = {"robot": cfg.robot, "patient": cfg.patient, "mode": "track",
                "reference": {"type": "expression", **cfg.motion.model_dump()}}
        return _validate(data, file)
    if "reference" in data:
        raise ConfigError(f"{file}: give either motion: or reference:, not both")
    data = dict(data)
    motion = data.pop("motion")
    if not isinstance(motion, dict):
        raise ConfigError(f"{file}: motion: expected a mapping (got {motion!r})")
    data["reference"] = {"type": "expression", **motion}
    data.setdefault("mode", "track")
    try:
        return _validate(data, file)
    except ConfigError as exc:
        raise ConfigError(str(exc).replace(": reference.", ": motion.")) from None


def load_exercise(ref: str | Path) -> PlanningExercise:
    """Load and validate an exercise file by path or by name under ``configs/exercises``.

    Parameters
    ----------
    ref : str or Path
        A YAML file, or a name such as ``"circumduction"``.

    Returns
    -------
    PlanningExercise
        The validated exercise; its robot and patient files exist.

    Raises
    ------
    ConfigError
        On a missing file, invalid YAML, an unknown key, a bad value, or a robot or patient
        config that cannot be found.
    """
    path = resolve_config(ref, "exercises")
    data = read_yaml(path)
    file = str(path)
    ex = _from_motion_file(data, file) if "motion" in data else _validate(data, file)
    if "name" not in data:
        ex = ex.model_copy(update={"name": path.stem})
    ex = ex.model_copy(update={"source": file})
    try:
        ex.robot_path()
        ex.patient_path()
    except ConfigError as exc:
        raise ConfigError(f"{file}: robot/patient: {exc}") from None
    return ex
