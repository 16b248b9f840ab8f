"""Exercise files for planning: the reference, the mode, repetitions, rests and limits.

An exercise file names a robot and a patient, describes the reference motion (``reference:``,
see :mod:`prs3opt.reference`) and how to plan it (``mode:``, ``limits:``, ``ocp:``). The
foundation's motion files (``robot``, ``patient``, ``motion``) are accepted too: ``motion:`` is
read as a reference of type ``expression`` and planned in ``track`` mode.

Every model forbids unknown keys; errors are :class:`~prs3opt.exceptions.ConfigError` naming
the file, the key path, the value and what is allowed. SI units throughout (m, rad, s, N): an
exercise file is for engineers, and its keys carry no unit suffix.

Limits only tighten: the robot file holds the hardware's limits, and an exercise's
``limits:`` (or a session's, a programme's, the API's, the command line's) may only make them
stricter (:func:`check_tightens`); where several of these give one limit, the strictest holds
(:func:`strictest`). Durations, repetitions, parts and samples stay within
:mod:`prs3opt.budgets`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    create_model,
    model_validator,
)

from prs3opt.budgets import (
    CHECK_RATE_HZ,
    MAX_DURATION_S,
    MAX_INTERVALS,
    MAX_PARTS,
    MAX_REPETITIONS,
    MAX_SAMPLES,
    MIN_INTERVALS,
    check_duration,
    check_samples,
)
from prs3opt.config import (
    ConfigModel,
    Count,
    Duration,
    ExerciseConfig,
    Finite,
    Flag,
    Limits,
    Name,
    NonNegative,
    Number,
    PatientConfig,
    PoseExpressions,
    Positive,
    Ref,
    RobotConfig,
    Text,
    TimeSpan,
    Vec3,
    budget,
    expect_kind,
    format_validation_error,
    load_patient_config,
    load_robot_config,
    read_yaml,
    resolve_config,
    validate_model,
    where,
)
from prs3opt.exceptions import ConfigError
from prs3opt.limits import spec as limit_spec
from prs3opt.limits import tightens
from prs3opt.reference import (
    CircumductionReference,
    ExpressionReference,
    HoldReference,
    RampReference,
    Reference,
    SineReference,
    sequence,
)
from prs3opt.units import ANGLE_MAX, DEG, SPEED_MAX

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
    "Intervals",
    "CheckRate",
    "OcpOptions",
    "VerifyOptions",
    "PlanningExercise",
    "reference_duration",
    "reference_parts",
    "validate_overrides",
    "check_tightens",
    "strictest",
    "combine_overrides",
    "with_patient_limits",
    "load_exercise",
]

#: The planning modes.
MODES = ("track", "time_optimal", "shaped")

HOME: tuple[float, float, float] = (0.0, 0.0, 0.0)

#: Largest |z| of a pose, m, and largest |alpha|, |beta|, rad, an exercise may name: a value
#: past them is a pose in mm or degrees (an exercise file is in m and rad).
POSE_Z_MAX, POSE_ANGLE_MAX = 1.0, ANGLE_MAX


def _pose(v: tuple[float, float, float]) -> tuple[float, float, float]:
    z, alpha, beta = v
    if abs(z) > POSE_Z_MAX:
        raise ValueError(f"z = {z:g} m is not a platform height (at most {POSE_Z_MAX:g} m);"
                         f" exercise files are in m: did you mean {z / 1000:g} ({z:g} mm)?")
    for name, a in (("alpha", alpha), ("beta", beta)):
        if abs(a) > POSE_ANGLE_MAX:
            raise ValueError(f"{name} = {a:g} rad is not an ankle angle (at most 90 deg);"
                             f" exercise files are in rad: did you mean {a * DEG:.4g}"
                             f" ({a:g} deg)?")
    return v


def _angles(v: tuple[float, ...]) -> tuple[float, ...]:
    for a in v:
        if abs(a) > POSE_ANGLE_MAX:
            raise ValueError(f"{a:g} rad is not an ankle angle (at most 90 deg); exercise"
                             f" files are in rad: did you mean {a * DEG:.4g} ({a:g} deg)?")
    return v


def _speed(v: float) -> float:
    if v > SPEED_MAX:
        raise ValueError(f"{v:g} rad/s is faster than any ankle motion (at most 360 deg/s ="
                         f" {SPEED_MAX:.4g} rad/s); exercise files are in rad/s: did you mean"
                         f" {v * DEG:.4g} ({v:g} deg/s)?")
    return v


#: A pose (z m, alpha rad, beta rad) within the plausibility bounds above.
Pose = Annotated[Vec3, AfterValidator(_pose)]


class _Model(ConfigModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


# ---------------------------------------------------------------------- references
class ExpressionSpec(PoseExpressions):
    """``type: expression``: q_ref(t) by three expressions of ``t`` (the motion format)."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)
    key_path: ClassVar[str] = "reference"

    type: Literal["expression"] = "expression"
    duration: Duration
    """Duration, s."""
    samples: Annotated[Count, budget("samples", 2, MAX_SAMPLES)] | None = None
    """Number of samples (used by ``simulate``; the planner chooses its own grids)."""


class _Periodic(_Model):
    period: Duration
    """Period of one cycle, s."""
    cycles: Positive = 1.0
    """Number of cycles; the duration is cycles * period."""
    phase: Finite = 0.0
    """Phase at t = 0, rad."""
    fade: TimeSpan = 0.0
    """Minimum-jerk fade-in and fade-out of the amplitude, s (0: none)."""

    @model_validator(mode="after")
    def _fade_fits(self) -> _Periodic:
        if self.cycles * self.period > MAX_DURATION_S:
            raise ValueError(
                f"cycles x period = {self.cycles:g} x {self.period:g} s ="
                f" {self.cycles * self.period:.6g} s is over the duration budget of"
                f" {MAX_DURATION_S:g} s (2 h)")
        if 2 * self.fade > self.cycles * self.period:
            raise ValueError(
                f"fade = {self.fade:g} s is longer than half the duration"
                f" ({self.cycles * self.period:g} s)"
            )
        return self


class SineSpec(_Periodic):
    """``type: sine``: center + amplitude sin(2 pi t / period + phase), per coordinate."""

    type: Literal["sine"] = "sine"
    center: Pose = HOME
    """(z m, alpha rad, beta rad) about which to oscillate."""
    amplitude: Pose
    """(z m, alpha rad, beta rad) amplitudes."""


class CircumductionSpec(_Periodic):
    """``type: circumduction``: an ellipse in (alpha, beta) with the given semi-axes."""

    type: Literal["circumduction"] = "circumduction"
    center: Pose = HOME
    """(z m, alpha rad, beta rad) of the ellipse's centre."""
    semi_axes: Annotated[tuple[Positive, Positive], AfterValidator(_angles)]
    """Semi-axes along alpha and beta, rad."""
    direction: Literal["counterclockwise", "clockwise"] = "counterclockwise"
    """Direction of travel in the (alpha, beta) plane."""


class HoldSpec(_Model):
    """``type: hold``: a pose held for a time."""

    type: Literal["hold"] = "hold"
    duration: Duration
    """Duration, s."""
    pose: Pose | None = None
    """(z m, alpha rad, beta rad); default where the previous part ends (or home)."""


class RampSpec(_Model):
    """``type: ramp``: minimum-jerk point-to-point motion (at rest at both ends)."""

    type: Literal["ramp"] = "ramp"
    duration: Duration
    """Duration, s."""
    to: Pose
    """Final pose (z m, alpha rad, beta rad)."""
    from_: Pose | None = Field(default=None, alias="from")
    """Initial pose; default where the previous part ends (or home)."""


class SequenceSpec(_Model):
    """``type: sequence``: parts played one after the other."""

    type: Literal["sequence"] = "sequence"
    parts: Annotated[list[ReferenceSpec], Field(min_length=1, max_length=MAX_PARTS)]
    """The parts, in order."""


ReferenceSpec = Annotated[
    ExpressionSpec | SineSpec | CircumductionSpec | HoldSpec | RampSpec | SequenceSpec,
    Field(discriminator="type"),
]
SequenceSpec.model_rebuild()


def _build(spec: Any, where: str, previous_end: tuple[float, ...]) -> Reference:
    """The Reference of a spec; ``previous_end`` fills omitted start poses."""
    if isinstance(spec, ExpressionSpec):
        ref = ExpressionReference(spec.duration, spec.z, spec.alpha, spec.beta, where=where)
        _check_finite(ref, spec, where)
        return ref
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


#: Samples per second at which an expression reference is checked to be finite.
FINITE_CHECK_RATE = 1000.0


def _check_finite(ref: Reference, spec: ExpressionSpec, where: str) -> None:
    """Refuse expressions that are not finite (or whose derivatives are not) on a 1 kHz grid:
    ``log(t)`` at t = 0, ``sqrt(t - 1)`` before t = 1."""
    n = int(np.ceil(spec.duration * FINITE_CHECK_RATE)) + 1
    t = np.linspace(0.0, spec.duration, n)
    names = ("position", "velocity", "acceleration", "jerk")
    for what, values in zip(names, ref.evaluate(t), strict=True):
        bad = ~np.isfinite(values)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            coord = ("z", "alpha", "beta")[j]
            raise ConfigError(f"{where}.{coord}: {getattr(spec, coord)!r} is not finite at"
                              f" t = {t[i]:.6g} s (its {what}); give an expression defined"
                              " over the whole duration")


# ---------------------------------------------------------------------- options
class Rest(_Model):
    """Rests (the pose held still), s."""

    start: TimeSpan = 0.0
    """Before the first repetition, at the reference's start pose, s."""
    end: TimeSpan = 0.0
    """After the last repetition, at the reference's end pose, s."""
    between: TimeSpan = 0.0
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


#: Number of OCP intervals (a file's ``ocp.intervals``, a session's ``intervals``, and
#: ``--intervals``): within the intervals budget.
Intervals = Annotated[Count, budget("intervals", MIN_INTERVALS, MAX_INTERVALS)]
#: Rate of the dense check, Hz (``verify.rate``, a session's ``rate``).
CheckRate = Annotated[Number, budget("check rate", *CHECK_RATE_HZ, "Hz")]


class OcpOptions(_Model):
    """Options of the optimal control problem."""

    intervals: Intervals = 100
    """Number of OCP intervals N."""
    tracking_scale: tuple[Positive, Positive, Positive] = (0.005, 0.01, 0.01)
    """track: deviation that costs as much as one unit (z m, alpha rad, beta rad)."""
    jerk_weight: NonNegative = 1e-4
    """Weight of the jerk regularisation (relative to the main objective)."""
    max_stretch: Annotated[Number, Field(ge=1, le=100)] = 3.0
    """shaped: largest duration as a multiple of the reference's duration."""
    max_progress: Annotated[Number, Field(ge=1.0, le=100.0)] = 2.0
    """time_optimal, shaped: largest advance of the path parameter sigma in one interval, as
    a multiple of T_ref / N (keeps the check points dense along the path where the path
    stands still, e.g. in rests, and sigma would otherwise race past them)."""
    hessian: Literal["auto", "exact", "gauss-newton", "limited-memory"] = "auto"
    """IPOPT's Hessian of the Lagrangian: ``exact`` (second derivatives, the NLP expanded to
    scalar operations), ``gauss-newton`` (the objective's Hessian only, the constraints'
    curvature left out; in track mode the pointwise constraints run as compiled C),
    ``limited-memory`` (L-BFGS), or ``auto`` (gauss-newton)."""
    max_iter: Annotated[Count, Field(ge=1, le=100_000)] = 1000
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
    screening: Flag = True
    """Leave blocks of path constraints far from their limits out of the NLP (``track`` and
    ``shaped``); every block left out is checked on the OCP grid after the solve and joins
    the NLP (solved again from the solution) when it comes near its limit."""


class VerifyOptions(_Model):
    """Options of the dense verification."""

    rate: CheckRate = 1000.0
    """Sampling rate of the dense grid, Hz (at least 1 kHz)."""


class PlanningExercise(_Model):
    """An exercise to plan: robot, patient, reference, mode and limits."""

    name: Name = "exercise"
    description: Text = ""
    robot: Ref = "paper"
    """Robot config name or path."""
    patient: Ref | None = None
    """Patient config name or path (None: no patient load and no range of motion)."""
    mode: Literal["track", "time_optimal", "shaped"] = "shaped"
    """track, time_optimal or shaped (see docs/planning.md)."""
    reference: ReferenceSpec
    """The reference motion (one repetition)."""
    repetitions: Annotated[Count, budget("repetitions", 1, MAX_REPETITIONS)] = 1
    """Number of repetitions of the reference."""
    rest: Rest = Rest()
    """Rests at the start, the end and between repetitions, s."""
    speed_limit: Annotated[Positive, AfterValidator(_speed)] | None = None
    """The therapist's largest platform angular speed |omega|, rad/s (None: robot's only)."""
    limits: LimitOverrides = LimitOverrides()
    """Overrides of the robot's limits (they may only tighten them)."""
    pivot: Literal["platform", "ankle"] = "platform"
    """Centre of the rotations: the platform centre (the reference's z is the platform's
    height), or the patient's ankle centre (the reference's z is the offset of the ankle
    centre's height, and the platform's height keeps it there; :mod:`prs3opt.model.ankle`)."""
    angles: Literal["platform", "anatomical"] = "platform"
    """The reference's angles: the platform's (alpha, beta), or anatomical angles (inversion
    about the subtalar axis, plantarflexion about the talocrural axis, rad; either foot),
    mapped to the reachable platform pose nearest to the foot's orientation."""
    ocp: OcpOptions = OcpOptions()
    verify: VerifyOptions = VerifyOptions()
    source: str = Field(default="<memory>", exclude=True)

    @model_validator(mode="after")
    def _within_budgets(self, info: ValidationInfo) -> PlanningExercise:
        parts = reference_parts(self.reference)
        if parts > MAX_PARTS:
            raise ConfigError(f"{where(info, 'reference')}: {parts} parts, over the reference"
                              f" parts budget of {MAX_PARTS}")
        total = self.duration()
        what = (f"the exercise ({self.repetitions} repetitions of"
                f" {reference_duration(self.reference):.6g} s, with its rests)")
        check_duration(total, where(info, "repetitions"), what)
        check_samples(total, self.verify.rate, where(info, "verify.rate"), "the dense check")
        return self

    def duration(self) -> float:
        """Duration of the whole reference (rests and repetitions), s."""
        body = reference_duration(self.reference)
        r = self.rest
        return r.start + self.repetitions * body + (self.repetitions - 1) * r.between + r.end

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

    def limits_for(self, robot_limits: Limits, *, robot_file: str = "the robot file"
                   ) -> Limits:
        """The robot's limits with this exercise's overrides and speed limit applied.

        Parameters
        ----------
        robot_limits : Limits
            The robot file's (hardware) limits.
        robot_file : str
            The robot file, named in the error of a limit that would loosen it.

        Raises
        ------
        ConfigError
            When an override would loosen (or drop) a hardware limit, or when the merged
            limits are inconsistent (e.g. force_min above force_max).
        """
        overrides = self.limits.overrides()
        check_tightens(overrides, robot_limits, file=self.source, robot_file=robot_file)
        try:
            merged = robot_limits.merged(overrides)
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, self.source, "limits.")) from None
        if self.speed_limit is not None:
            speed = merged.platform_speed
            speed = self.speed_limit if speed is None else min(speed, self.speed_limit)
            merged = merged.model_copy(update={"platform_speed": speed})
        return merged

    def check_patient(self, patient: PatientConfig | None) -> None:
        """Check the patient against this exercise before anything is computed: ``pivot:
        ankle``, anatomical angles and an ankle misalignment limit need a patient, and a
        wrench expression must be finite over the whole motion (the reference's duration,
        stretched by ``ocp.max_stretch`` outside track mode), on a 1 kHz grid.

        Raises
        ------
        ConfigError
            Naming the key that needs a patient, or the wrench component and the first time
            where it is not finite.
        """
        if patient is None:
            needs = [f"{k}: {getattr(self, k)}" for k in ("pivot", "angles")
                     if getattr(self, k) != "platform"]
            if self.limits.ankle_misalignment_max is not None:
                needs.append("ankle_misalignment_max (a limit)")
            if needs:
                raise ConfigError(f"{self.source}: {needs[0]}: needs a patient (the ankle's"
                                  " centre and axes are in the patient file); add patient:")
        if patient is None or patient.wrench is None:
            return
        span = self.duration() * (1.0 if self.mode == "track" else self.ocp.max_stretch)
        n = min(int(np.ceil(span * FINITE_CHECK_RATE)) + 1, 2_000_000)
        patient.wrench.check_finite(np.linspace(0.0, span, n), patient.source)

    def check_robot(self, robot: RobotConfig) -> None:
        """Check this exercise against its robot before anything is computed: every limit
        only tightens the robot file's, and the setpoint stream (the exercise's duration at
        the drive's control rate) stays within the samples budget.

        Raises
        ------
        ConfigError
            Naming the limit, the robot file's value and the budget.
        """
        self.limits_for(robot.limits, robot_file=robot.source)
        check_samples(self.duration(), robot.drive.control_rate,
                      f"{self.source}: repetitions", "the setpoint stream at the robot's"
                      f" control rate ({robot.source}: drive.control_rate)")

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


# ---------------------------------------------------------------------- durations
def reference_duration(spec: Any) -> float:
    """Duration of one repetition of a reference spec, s, read from the spec (no CasADi)."""
    if isinstance(spec, SequenceSpec):
        return float(sum(reference_duration(p) for p in spec.parts))
    if isinstance(spec, SineSpec | CircumductionSpec):
        return float(spec.cycles * spec.period)
    return float(spec.duration)


def reference_parts(spec: Any) -> int:
    """Number of parts of a reference spec, nested sequences' parts counted."""
    if isinstance(spec, SequenceSpec):
        return 1 + sum(reference_parts(p) for p in spec.parts)
    return 1


# ---------------------------------------------------------------------- limits only tighten
def validate_overrides(data: Any, where_: str) -> dict[str, Any]:
    """Limit overrides given outside a file (the API's ``limits=``, ``--limit``), validated
    as an exercise's ``limits:``; returns the keys given.

    Raises
    ------
    ConfigError
        An unknown key or a bad value, named after ``where_``.
    """
    if isinstance(data, LimitOverrides):
        return data.overrides()
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where_}: expected a mapping of limit keys to values"
                          f" (got {type(data).__name__})")
    return validate_model(LimitOverrides, dict(data), file=where_).overrides()


def _three(v: Any) -> tuple[float, float, float]:
    if isinstance(v, tuple | list):
        return tuple(float(x) for x in v)  # type: ignore[return-value]
    return (float(v),) * 3


def strictest(key: str, a: Any, b: Any) -> Any:
    """The stricter of two values of one limit (``None``: no limit; per-slider lists are
    compared slider by slider)."""
    if a is None:
        return b
    if b is None:
        return a
    pick = min if limit_spec(key).upper else max
    if isinstance(a, tuple | list) or isinstance(b, tuple | list):
        return tuple(pick(x, y) for x, y in zip(_three(a), _three(b), strict=True))
    return pick(a, b)


def combine_overrides(*layers: Mapping[str, Any]) -> dict[str, Any]:
    """The overrides of several layers (exercise, session, programme, command line) in one:
    for a limit given in several, the strictest."""
    out: dict[str, Any] = {}
    for layer in layers:
        for key, value in layer.items():
            out[key] = strictest(key, out[key], value) if key in out else value
    return out


def with_patient_limits(limits: Limits, patient: PatientConfig | None) -> Limits:
    """The limits in force with the patient file's own (``limits:`` of the patient): where
    both give one, the stricter holds."""
    if patient is None:
        return limits
    own = {k: v for k, v in patient.limits.model_dump().items() if v is not None}
    if not own:
        return limits
    return limits.model_copy(update={k: strictest(k, getattr(limits, k), v)
                                     for k, v in own.items()})


def _show(value: Any, unit: str, factor: float = 1.0) -> str:
    if value is None:
        return "null"
    if isinstance(value, tuple | list):
        return "[" + ", ".join(f"{v / factor:.6g}" for v in value) + f"] {unit}".rstrip()
    return f"{value / factor:.6g} {unit}".rstrip()


def check_tightens(overrides: Mapping[str, Any], hardware: Limits, *, file: str,
                   prefix: str = "limits.", robot_file: str = "the robot file",
                   renamed: Mapping[str, tuple[str, float, str]] | None = None) -> None:
    """Refuse any override that would loosen or drop a hardware limit.

    Parameters
    ----------
    overrides : mapping
        Limit key -> value (SI; ``None`` to drop the limit).
    hardware : Limits
        The robot file's limits.
    file, prefix : str
        Where the overrides stand (``ex.yaml``, ``limits.``), for the message.
    robot_file : str
        The robot file, for the message.
    renamed : mapping, optional
        Limit key -> (key path as written, factor to SI, the file's unit), for values given
        in a file's own units (``limits.platform_speed_deg_s``).

    Raises
    ------
    ConfigError
        ``file: limits.force_max: 400 N would loosen the robot's hardware limit force_max =
        250 N (robot.yaml: limits.force_max); a limit here may only tighten it (at most
        250 N)``.
    """
    renamed = renamed or {}
    for key, value in overrides.items():
        hard = getattr(hardware, key)
        if tightens(key, value, hard):
            continue
        s = limit_spec(key)
        shown, factor, unit = renamed.get(key, (prefix + key, 1.0, s.unit))
        word = "drop" if value is None else "loosen"
        bound = "at most" if s.upper else "at least"
        hw = _show(hard, s.unit)
        if factor != 1.0:
            hw += f" = {_show(hard, unit, factor)}"
        raise ConfigError(
            f"{file}: {shown}: {_show(value, unit, factor)} would {word} the robot's hardware"
            f" limit {key} = {hw} ({robot_file}: limits.{key}); a limit here may only tighten"
            f" it ({bound} {hw})")


_MOTION_KEYS = {"robot", "patient", "motion"}


def _validate(data: dict[str, Any], file: str) -> PlanningExercise:
    return validate_model(PlanningExercise, data, file=file)


def _from_motion_file(data: dict[str, Any], file: str) -> PlanningExercise:
    """Read a foundation motion file (robot, patient, motion) as a track exercise."""
    if set(data) <= _MOTION_KEYS:
        cfg = validate_model(ExerciseConfig, data, file=file)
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
        On a missing file, invalid YAML, an unknown key, a bad value, a robot or patient
        config that cannot be found, a limit that would loosen the robot's, or a budget
        passed.
    """
    path = resolve_config(ref, "exercises")
    data = read_yaml(path)
    file = str(path)
    expect_kind(data, "exercise", file)
    ex = _from_motion_file(data, file) if "motion" in data else _validate(data, file)
    if "name" not in data:
        ex = ex.model_copy(update={"name": path.stem})
    ex = ex.model_copy(update={"source": file})
    try:
        robot_file = ex.robot_path()
        ex.patient_path()
    except ConfigError as exc:
        raise ConfigError(f"{file}: robot/patient: {exc}") from None
    ex.check_robot(load_robot_config(robot_file))
    ppath = ex.patient_path()
    ex.check_patient(load_patient_config(ppath) if ppath is not None else None)
    return ex
