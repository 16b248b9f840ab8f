"""Validated configuration: robots, patients and exercises, loaded from YAML.

Every model forbids unknown keys and checks physical sense. Numbers are strict: a boolean or
a text is not a number, NaN and infinities are refused, and every duration and rate lies
within its budget (:mod:`prs3opt.budgets`). Files are read by one hardened YAML reader
(:func:`read_yaml`, :mod:`prs3opt.safe_yaml`). Errors become
:class:`~prs3opt.exceptions.ConfigError` naming the file, the key path, the value and what is
allowed (:func:`format_validation_error`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    AfterValidator,
    BeforeValidator,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

from prs3opt.budgets import (
    CONTROL_RATE_HZ,
    MAX_SAMPLES,
    SENSOR_RATE_HZ,
)
from prs3opt.config_errors import format_validation_error, validate_model
from prs3opt.config_types import (
    ANKLE_REACH_MAX,
    MISALIGNMENT_MAX,
    AnkleCoordinate,
    ConfigModel,
    Count,
    Duration,
    Expr,
    Finite,
    Flag,
    Misalignment,
    Name,
    NonNegative,
    Number,
    Positive,
    Ref,
    Text,
    TimeSpan,
    Vec3,
    as_number,
    budget,
    length_at_most,
    where,
)
from prs3opt.exceptions import ConfigError
from prs3opt.expressions import check_expression
from prs3opt.safe_yaml import check_path, load_yaml_file
from prs3opt.units import ANGLE_MAX, DEG, ROM_MIN, to_si

__all__ = [
    "CONFIG_DIR",
    "ConfigModel",
    "Number",
    "Count",
    "Flag",
    "Name",
    "Ref",
    "Text",
    "Expr",
    "Finite",
    "NonNegative",
    "Positive",
    "Duration",
    "TimeSpan",
    "Vec3",
    "format_validation_error",
    "validate_model",
    "where",
    "budget",
    "file_kind",
    "expect_kind",
    "Geometry",
    "Masses",
    "Inertias",
    "Limits",
    "Drive",
    "RobotConfig",
    "Payload",
    "Wrench",
    "Ankle",
    "TalocruralAxis",
    "SubtalarAxis",
    "AnatomicalAxes",
    "PatientLimits",
    "ANKLE_REACH_MAX",
    "MISALIGNMENT_MAX",
    "RangeOfMotion",
    "PatientConfig",
    "PoseExpressions",
    "MotionConfig",
    "ExerciseConfig",
    "resolve_config",
    "read_yaml",
    "load_robot_config",
    "load_patient_config",
    "load_exercise_config",
]

#: The configs shipped with prs3opt (the repository's ``configs/`` folder).
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


class Geometry(ConfigModel):
    """Geometry of the 3-PRS mechanism (MODEL.md)."""

    platform_radius: Positive
    """r: radius of the spherical-joint circle on the platform, m."""
    base_radius: Positive
    """R: radius of the rail circle on the base, m."""
    link_length: Positive
    """L: length of each link, m."""

    @model_validator(mode="after")
    def _home_reachable(self) -> Geometry:
        d = self.base_radius - self.platform_radius
        if abs(d) >= self.link_length:
            raise ValueError(
                f"home pose unreachable: |base_radius - platform_radius| = {abs(d):g} m must be"
                f" less than link_length = {self.link_length:g} m"
            )
        return self


class Masses(ConfigModel):
    """Masses of the bodies, kg."""

    platform: Positive
    """m_N: platform mass, kg (centroid at the platform centre O2)."""
    link: Positive
    """m_L: mass of each link, kg (uniform, centroid at mid-length)."""
    slider: Positive
    """m_h: mass of each slider, kg."""


class Inertias(ConfigModel):
    """Moments of inertia, kg m^2."""

    link: Positive
    """J_L: each link about its centroid, about the revolute axis, kg m^2."""
    platform: tuple[Positive, Positive, Positive]
    """(Jx, Jy, Jz): platform about O2 in the platform frame, kg m^2."""

    @field_validator("platform")
    @classmethod
    def _triangle(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        a, b, c = v
        if a + b < c or a + c < b or b + c < a:
            raise ValueError(f"principal inertias {v} violate the triangle inequality")
        return v


def _force_shape(v: Any) -> Any:
    if v is None:
        return v
    if isinstance(v, list | tuple):
        if len(v) != 3:
            raise ValueError(f"must be a number or a list of three numbers (got {len(v)} items)")
        return tuple(as_number(x) for x in v)
    return as_number(v)


ForceBound = Annotated[
    Finite | tuple[Finite, Finite, Finite] | None, BeforeValidator(_force_shape)
]


class Limits(ConfigModel):
    """Actuator, joint and workspace limits. ``None`` drops a limit (never the stroke)."""

    force_min: ForceBound = None
    """Lowest actuator force, N (a number or one per slider)."""
    force_max: ForceBound = None
    """Highest actuator force, N (a number or one per slider)."""
    stroke_min: Finite
    """Lowest slider height H, m."""
    stroke_max: Finite
    """Highest slider height H, m."""
    slider_velocity: Positive | None = None
    """Largest |dH/dt|, m/s."""
    slider_acceleration: Positive | None = None
    """Largest |d2H/dt2|, m/s^2."""
    slider_jerk: Positive | None = None
    """Largest |d3H/dt3|, m/s^3."""
    platform_speed: Positive | None = None
    """Largest platform angular speed |omega|, rad/s."""
    link_angle_max: Positive | None = None
    """Largest |theta_i| (link against rail), rad."""
    spherical_cone: Positive | None = None
    """Largest angle between a link and the platform normal at the spherical joint, rad."""
    condition_max: Annotated[Number, Field(gt=1)] | None = None
    """Largest condition number (2-norm) of the Jacobian dH/dq, in SI units (m/m for z,
    m/rad for the angles)."""
    ankle_misalignment_max: Misalignment | None = None
    """Largest distance of the patient's ankle centre from its place (the home ankle centre
    shifted by the reference's height offset), m: the patient's limit (a patient file's or an
    exercise's ``limits:``), never the robot file's (:mod:`prs3opt.model.ankle`)."""

    @model_validator(mode="after")
    def _ordered(self) -> Limits:
        if self.stroke_min >= self.stroke_max:
            raise ValueError(
                f"stroke_min = {self.stroke_min:g} m must be less than"
                f" stroke_max = {self.stroke_max:g} m"
            )
        if self.force_min is not None and self.force_max is not None:
            lo, hi = self.force_bounds()
            for i, (a, b) in enumerate(zip(lo, hi, strict=True)):
                if a >= b:
                    raise ValueError(
                        f"force_min = {a:g} N must be less than force_max = {b:g} N"
                        f" (slider {i + 1})"
                    )
        return self

    def force_bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Per-slider force bounds (lower, upper), N; +-inf where dropped."""
        return _per_slider(self.force_min, -math.inf), _per_slider(self.force_max, math.inf)

    def merged(self, overrides: dict[str, Any]) -> Limits:
        """These limits with some keys replaced (``None`` drops one, but never the stroke)."""
        data = self.model_dump()
        for key, value in overrides.items():
            if key in ("stroke_min", "stroke_max") and value is None:
                continue
            data[key] = value
        return Limits.model_validate(data)


def _per_slider(v: ForceBound, default: float) -> tuple[float, float, float]:
    if v is None:
        return (default,) * 3
    if isinstance(v, tuple):
        return tuple(float(x) for x in v)  # type: ignore[return-value]
    return (float(v),) * 3


class Drive(ConfigModel):
    """The slider drives: ball screw, motor and servo loop (the paper gives none of these).

    The defaults describe a 200 W class servo motor on a 10 mm lead ball screw and are
    assumptions, to be replaced by the real hardware's data sheet values.
    """

    screw_lead: Positive = 0.010
    """Ball-screw lead, m per revolution."""
    motor_inertia: Positive = 1.8e-5
    """Motor rotor inertia, kg m^2."""
    screw_inertia: NonNegative = 0.8e-5
    """Ball-screw (and coupling) inertia about its axis, kg m^2."""
    viscous_friction: NonNegative = 40.0
    """Viscous friction of screw and guide referred to the slider, N s/m."""
    coulomb_friction: NonNegative = 0.0
    """Coulomb (dry) friction of screw and guide referred to the slider, N: a force
    F_c sgn(dH) against the slider's motion (smoothed near zero speed, see
    :mod:`prs3opt.drive`)."""
    force_limit: Positive = 300.0
    """Peak thrust the drive can produce on the slider (current limit times the force
    constant), N."""
    control_rate: Annotated[Number, budget("control rate", *CONTROL_RATE_HZ, "Hz")] = 1000.0
    """Servo loop and setpoint rate, Hz."""
    sensor_rate: Annotated[Number, budget("sensor rate", *SENSOR_RATE_HZ, "Hz")] = 1000.0
    """Position sensor (encoder) sampling rate, Hz."""

    def reflected_inertia(self) -> float:
        """Rotor and screw inertia seen at the slider, (J_m + J_s) (2 pi / lead)^2, kg."""
        return (self.motor_inertia + self.screw_inertia) * (2 * math.pi / self.screw_lead) ** 2


class RobotConfig(ConfigModel):
    """A 3-PRS robot: geometry, masses, inertias, gravity, limits and drives (SI)."""

    name: Name = "robot"
    geometry: Geometry
    masses: Masses
    inertias: Inertias
    gravity: NonNegative = 9.81
    """Gravitational acceleration along -z, m/s^2."""
    limits: Limits
    drive: Drive = Drive()
    source: str = Field(default="<memory>", exclude=True)

    @model_validator(mode="after")
    def _hardware_only(self, info: ValidationInfo) -> RobotConfig:
        if self.limits.ankle_misalignment_max is not None:
            raise ConfigError(
                f"{where(info, 'limits.ankle_misalignment_max')}: the ankle's misalignment is"
                " the patient's limit, not the robot's: give it in the patient file's or an"
                " exercise's limits: (got"
                f" {self.limits.ankle_misalignment_max:g} m)")
        return self

    @model_validator(mode="after")
    def _home_in_stroke(self, info: ValidationInfo) -> RobotConfig:
        g = self.geometry
        h = math.sqrt(g.link_length**2 - (g.base_radius - g.platform_radius) ** 2)
        lim = self.limits
        if not lim.stroke_min <= h <= lim.stroke_max:
            key = "stroke_min" if h < lim.stroke_min else "stroke_max"
            value = getattr(lim, key)
            raise ConfigError(
                f"{where(info, 'limits.' + key)}: home pose unreachable: its slider height"
                f" {h:.6g} m lies outside the stroke [{lim.stroke_min:g}, {lim.stroke_max:g}] m"
                f" (got {key} = {value:g}; allowed: {'<=' if key == 'stroke_min' else '>='}"
                f" {h:.6g} m)"
            )
        return self


class Payload(ConfigModel):
    """A rigid body fixed on the platform (foot and shoe)."""

    mass: Positive
    """Mass, kg."""
    centroid: Vec3 = (0.0, 0.0, 0.0)
    """Centroid in the platform frame D, m."""
    inertia: tuple[Positive, Positive, Positive] | tuple[Vec3, Vec3, Vec3]
    """Inertia about the centroid in the platform frame, kg m^2: (Ixx, Iyy, Izz) or a 3x3 matrix."""

    @field_validator("inertia")
    @classmethod
    def _spd(cls, v: Any) -> Any:
        import numpy as np

        m = np.diag(v) if not isinstance(v[0], tuple) else np.array(v, dtype=float)
        if not np.allclose(m, m.T, rtol=0, atol=1e-15 + 1e-12 * np.abs(m).max()):
            raise ValueError("inertia matrix must be symmetric")
        ev = np.linalg.eigvalsh(m)
        if ev.min() <= 0:
            raise ValueError(f"inertia must be positive definite (eigenvalues {ev.tolist()})")
        s = ev.sum()
        if (2 * ev.max() > s * (1 + 1e-12)):
            raise ValueError(f"principal inertias {ev.tolist()} violate the triangle inequality")
        return v

    def inertia_matrix(self) -> list[list[float]]:
        """The inertia as a 3x3 nested list, kg m^2."""
        v = self.inertia
        if isinstance(v[0], tuple):
            return [list(row) for row in v]  # type: ignore[arg-type]
        return [[v[0], 0.0, 0.0], [0.0, v[1], 0.0], [0.0, 0.0, v[2]]]  # type: ignore[list-item]


class Wrench(ConfigModel):
    """An external wrench on the platform: force and moment applied at a point.

    Components are numbers or expressions of ``t`` (s).
    """

    force: tuple[Expr, Expr, Expr] = (0.0, 0.0, 0.0)
    """Force, N."""
    moment: tuple[Expr, Expr, Expr] = (0.0, 0.0, 0.0)
    """Pure moment, N m."""
    point: Vec3 = (0.0, 0.0, 0.0)
    """Point of application of the force, in the platform frame D, m."""
    frame: Literal["world", "platform"] = "world"
    """Frame of the force and moment components: the base frame G or the platform frame D."""

    @field_validator("force", "moment")
    @classmethod
    def _exprs(cls, v: tuple, info: ValidationInfo) -> tuple:
        for k, e in enumerate(v):
            check_expression(e, where=f"{where(info, 'wrench.' + info.field_name)}[{k}]")
        return v

    def check_finite(self, t: Any, where_: str) -> None:
        """Refuse a component that is not finite at some of the times ``t`` (s), such as
        ``1/t`` at t = 0.

        Raises
        ------
        ConfigError
            Naming the component, its expression and the first such time.
        """
        import numpy as np

        from prs3opt.expressions import expression_function

        t = np.asarray(t, dtype=float).reshape(1, -1)
        for key in ("force", "moment"):
            for k, e in enumerate(getattr(self, key)):
                if not isinstance(e, str):
                    continue
                at = f"{where_}: wrench.{key}[{k}]"
                f = expression_function(e, where=at)
                v = np.asarray(f.map(t.shape[1])(t)).reshape(-1)
                bad = ~np.isfinite(v)
                if bad.any():
                    raise ConfigError(f"{at}: {e!r} is not finite at t ="
                                      f" {t[0, np.argmax(bad)]:.6g} s; give a load defined"
                                      " over the whole motion")


def _axis_angle(lo_deg: float, hi_deg: float) -> Any:
    """The bounds of an axis angle, rad: [lo, hi] deg (files: ``_deg`` or ``_rad``)."""
    return Field(ge=lo_deg * DEG, le=hi_deg * DEG)


class TalocruralAxis(ConfigModel):
    """The talocrural (ankle) joint's axis, for the right foot (mirrored for the left).

    Its direction from the lateral to the medial malleolus is (tan d, 1, tan i) in the
    platform frame (x toes, y medial, z up), with i the inclination (medial end up, in the
    frontal plane's projection) and d the deviation (medial end forward, in the transverse
    plane's projection). A positive rotation about it is plantarflexion. Defaults: Inman's
    means (The Joints of the Ankle, 1976): the axis makes 82.7 deg with the tibia's midline
    in the frontal plane (i = 7.3 deg) and 84 deg with the foot's long axis in the
    transverse plane (d = 6 deg); docs/ankle.md gives the sources and the spread.
    """

    inclination: Annotated[Number, _axis_angle(-30.0, 30.0)] = 7.3 * DEG
    """Inclination of the axis above the horizontal, medial end up, rad (default 7.3 deg)."""
    deviation: Annotated[Number, _axis_angle(-45.0, 45.0)] = 6.0 * DEG
    """Deviation from the medio-lateral line, medial end forward, rad (default 6 deg)."""


class SubtalarAxis(ConfigModel):
    """The subtalar joint's axis, for the right foot (mirrored for the left).

    Its direction from the heel forward is (1, tan d, tan i) in the platform frame (x toes,
    y medial, z up), with i the inclination (anterior end up, in the sagittal plane's
    projection) and d the deviation (anterior end medial, in the transverse plane's
    projection). A positive rotation about it is inversion (with the adduction and
    plantarflexion the axis's obliquity couples to it). Defaults: Inman's means (1976):
    42 deg above the horizontal and 23 deg medial to the foot's long axis (Manter 1941:
    42 deg and 16 deg); docs/ankle.md gives the sources and the spread.
    """

    inclination: Annotated[Number, _axis_angle(10.0, 80.0)] = 42.0 * DEG
    """Inclination above the horizontal, anterior end up, rad (default 42 deg)."""
    deviation: Annotated[Number, _axis_angle(-60.0, 60.0)] = 23.0 * DEG
    """Deviation from the foot's long axis, anterior end medial, rad (default 23 deg)."""


class AnatomicalAxes(ConfigModel):
    """The foot's two anatomical axes (:mod:`prs3opt.model.ankle` maps exercises in
    anatomical angles about them to platform poses). ``axes: {}`` takes the literature's
    means for both."""

    talocrural: TalocruralAxis = TalocruralAxis()
    """Dorsi/plantarflexion."""
    subtalar: SubtalarAxis = SubtalarAxis()
    """Inversion/eversion."""


class Ankle(ConfigModel):
    """The patient's ankle joint: where it is, its axes and its passive mechanics."""

    height: Annotated[NonNegative, length_at_most(ANKLE_REACH_MAX, "an ankle height")] = 0.08
    """Height of the ankle joint centre above the platform centre O2 (platform frame), m: the
    shorthand of ``centre: [0, 0, height]``."""
    centre: tuple[AnkleCoordinate, AnkleCoordinate, AnkleCoordinate] | None = None
    """The ankle joint centre in the platform frame (x toes, y to the right foot's medial
    side, z up), m; default ``[0, 0, height]``."""
    axes: AnatomicalAxes | None = None
    """The talocrural and subtalar axes (None: exercises in anatomical angles use the
    literature's means, and sessions move in platform angles)."""
    stiffness: tuple[NonNegative, NonNegative] = (0.0, 0.0)
    """Passive stiffness about the platform's x and y axes (alpha, beta), N m/rad."""
    damping: tuple[NonNegative, NonNegative] = (0.0, 0.0)
    """Passive damping about the platform's x and y axes (alpha, beta), N m s/rad."""

    @model_validator(mode="after")
    def _one_position(self, info: ValidationInfo) -> Ankle:
        if self.centre is not None and "height" in self.model_fields_set:
            raise ConfigError(f"{where(info, 'ankle.centre')}: give ankle.centre or ankle.height"
                              f" (the shorthand of [0, 0, height]), not both (got centre"
                              f" {list(self.centre)} m and height {self.height:g} m)")
        if self.centre is not None and self.centre[2] < 0:
            raise ConfigError(f"{where(info, 'ankle.centre')}: the ankle centre lies above the"
                              f" foot plate: its z is at least 0 m (got {self.centre[2]:g} m)")
        return self

    @property
    def position(self) -> tuple[float, float, float]:
        """The ankle joint centre in the platform frame, m: ``centre``, or (0, 0, height)."""
        if self.centre is not None:
            return tuple(float(v) for v in self.centre)  # type: ignore[return-value]
        return (0.0, 0.0, float(self.height))


class PatientLimits(ConfigModel):
    """The patient's own limits (a patient file's ``limits:``); where an exercise, a session
    or the command line gives one too, the stricter holds."""

    ankle_misalignment_max: Misalignment | None = None
    """Largest distance of the ankle centre from its place during a plan, m."""


def _fraction(v: float) -> float:
    if 1.0 < v <= 100.0:
        raise ValueError(f"a fraction lies in (0, 1]; did you mean {v / 100:g} ({v:g} %)?")
    return v


#: One anatomical range, rad: within the plausibility bounds of :mod:`prs3opt.units`.
AnatomicalRange = Annotated[Number, Field(ge=ROM_MIN, le=ANGLE_MAX)]


class RangeOfMotion(ConfigModel):
    """The patient's anatomical range of motion, rad (defaults from the literature).

    Each direction lies between 2 and 90 deg (:data:`prs3opt.units.ROM_MIN`,
    :data:`prs3opt.units.ANGLE_MAX`); a patient file gives them in degrees
    (``dorsiflexion_deg: 20``) or radians (``dorsiflexion_rad: 0.349``).
    """

    dorsiflexion: AnatomicalRange = math.radians(20.0)
    """Toes up, rad (default 20 deg)."""
    plantarflexion: AnatomicalRange = math.radians(50.0)
    """Toes down, rad (default 50 deg)."""
    inversion: AnatomicalRange = math.radians(35.0)
    """Sole turned inward (medial edge up), rad (default 35 deg)."""
    eversion: AnatomicalRange = math.radians(15.0)
    """Sole turned outward (lateral edge up), rad (default 15 deg)."""
    working_fraction: Annotated[Number, AfterValidator(_fraction), Field(gt=0, le=1)] = 0.8
    """Fraction of the anatomical range a therapist works within (0, 1]."""


class PatientConfig(ConfigModel):
    """A patient: the load on the platform, the ankle, the range of motion.

    The foot lies along +x of the platform with the ankle above O2. For a right foot
    (``side: right``) dorsiflexion is beta < 0 (toes up), plantarflexion beta > 0,
    inversion alpha > 0 (medial edge, +y, up) and eversion alpha < 0; a left foot mirrors
    the sign of alpha.
    """

    name: Name = "patient"
    side: Literal["right", "left"] = "right"
    payload: Payload | None = None
    wrench: Wrench | None = None
    ankle: Ankle = Ankle()
    range_of_motion: RangeOfMotion = RangeOfMotion()
    limits: PatientLimits = PatientLimits()
    source: str = Field(default="<memory>", exclude=True)

    def angle_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Working bounds ((alpha_lo, alpha_hi), (beta_lo, beta_hi)), rad.

        The anatomical range times the working fraction, mapped to platform angles.
        """
        rom = self.range_of_motion
        f = rom.working_fraction
        inv, ev = f * rom.inversion, f * rom.eversion
        alpha = (-ev, inv) if self.side == "right" else (-inv, ev)
        beta = (-f * rom.dorsiflexion, f * rom.plantarflexion)
        return alpha, beta

    def working_limits(self) -> dict[str, float]:
        """The working limit in each anatomical direction, rad (all positive): the range of
        motion times the working fraction."""
        f = self.range_of_motion.working_fraction
        rom = self.range_of_motion
        return {d: f * getattr(rom, d)
                for d in ("dorsiflexion", "plantarflexion", "inversion", "eversion")}


class PoseExpressions(ConfigModel):
    """The three coordinates q(t) = (z, alpha, beta) as expressions of ``t`` (s)."""

    #: The key under which these expressions stand in a file (for error messages).
    key_path: ClassVar[str] = "motion"

    z: Expr = 0.0
    """Platform height above home, m."""
    alpha: Expr = 0.0
    """Rotation about x, rad."""
    beta: Expr = 0.0
    """Rotation about y, rad."""

    @field_validator("z", "alpha", "beta")
    @classmethod
    def _exprs(cls, v: Expr, info: ValidationInfo) -> Expr:
        check_expression(v, where=where(info, f"{cls.key_path}.{info.field_name}"))
        return v


class MotionConfig(PoseExpressions):
    """A platform motion q(t) = (z, alpha, beta) given by expressions of ``t``."""

    duration: Duration
    """Duration, s (within the duration budget)."""
    samples: Annotated[Count, Field(ge=2), budget("samples", 2, MAX_SAMPLES)]
    """Number of samples, including both ends."""


class ExerciseConfig(ConfigModel):
    """An exercise file: a robot, optionally a patient, and a motion."""

    robot: Ref
    patient: Ref | None = None
    motion: MotionConfig
    source: str = Field(default="<memory>", exclude=True)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping from a file with the hardened reader, as a ConfigError on any
    failure (see :mod:`prs3opt.safe_yaml`)."""
    data = load_yaml_file(path)
    if not isinstance(data, dict):
        got = "an empty file" if data is None else type(data).__name__
        raise ConfigError(f"{path}: expected a mapping of keys at the top, got {got}")
    return data


#: What to do with a file of each kind, for a file given where another kind was expected.
_USE = {
    "exercise": "plan it with `prs3opt plan FILE`",
    "session": "plan it with `prs3opt session FILE`",
    "programme": "plan its sessions with `prs3opt batch FILE`",
    "robot": "name it as the robot: of an exercise or session, or map it with"
             " `prs3opt workspace FILE`",
    "patient": "name it as the patient: of an exercise or session",
}


def file_kind(data: Mapping[str, Any]) -> str | None:
    """The kind of a configuration file from its top-level keys: ``exercise``, ``session``,
    ``programme``, ``robot``, ``patient``, or None when the keys say nothing."""
    keys = set(data)
    if "items" in keys:
        return "session"
    if "session" in keys:
        return "programme"
    if keys & {"reference", "motion"}:
        return "exercise"
    if keys & {"geometry", "masses", "inertias"}:
        return "robot"
    if keys & {"range_of_motion", "payload", "ankle", "wrench", "side"}:
        return "patient"
    return None


def expect_kind(data: Mapping[str, Any], kind: str, file: str) -> None:
    """Refuse a file of another kind than ``kind`` with a hint of what to do with it.

    Raises
    ------
    ConfigError
        ``file: this is a session file, not an exercise file: plan it with ...``.
    """
    found = file_kind(data)
    if found is not None and found != kind:
        def art(word: str) -> str:
            return f"an {word}" if word[0] in "aeiou" else f"a {word}"

        raise ConfigError(f"{file}: this is {art(found)} file, not {art(kind)} file:"
                          f" {_USE[found]}")


def resolve_config(ref: str | Path, kind: str, *, relative_to: Path | None = None) -> Path:
    """Find a config file from a path or a bare name under ``configs/<kind>/``.

    Parameters
    ----------
    ref : str or Path
        A path to a YAML file, or a name such as ``"paper"``.
    kind : str
        The folder of named configs: ``"robot"``, ``"patients"``, ``"exercises"``.
    relative_to : Path, optional
        Folder of the file that names ``ref``; relative paths are tried from there first.

    Raises
    ------
    ConfigError
        When no file is found; the message lists where it looked.
    """
    ref_s = str(ref)
    if not ref_s.strip():
        raise ConfigError(f"{kind} config: an empty name; give a file or a name under"
                          f" configs/{kind}/")
    check_path(ref_s)
    tried: list[Path] = []
    candidates: list[Path] = []
    p = Path(ref_s)
    is_name = p.suffix == "" and len(p.parts) == 1
    if relative_to is not None and not p.is_absolute():
        candidates.append(relative_to / p)
    candidates.append(p)
    if is_name:
        if relative_to is not None:
            candidates.append(relative_to.parent / kind / f"{ref_s}.yaml")
        candidates.append(Path("configs") / kind / f"{ref_s}.yaml")
        candidates.append(CONFIG_DIR / kind / f"{ref_s}.yaml")
    for c in candidates:
        tried.append(c)
        check_path(c)
        try:
            if c.is_file():
                return c
            folder = c.is_dir()
        except OSError as exc:
            raise ConfigError(f"{c}: cannot read: {exc.strerror}") from None
        if folder and c == p:
            what = {"exercises": "an exercise", "patients": "a patient", "sessions": "a session",
                    "programmes": "a programme"}.get(kind, f"a {kind}")
            raise ConfigError(f"{c}: is a folder, not {what} file")
    shown = ref_s if len(ref_s) <= 120 else ref_s[:60] + "..."
    raise ConfigError(
        f"{kind} config {shown!r} not found; looked at: " + ", ".join(str(t) for t in tried)
    )


def _validate(model: type[ConfigModel], data: dict[str, Any], file: str, prefix: str = "",
              renamed: dict | None = None, units: bool = False) -> Any:
    return validate_model(model, data, file=file, prefix=prefix, renamed=renamed, units=units)


def load_robot_config(ref: str | Path) -> RobotConfig:
    """Load and validate a robot config by name or path."""
    path = resolve_config(ref, "robot")
    data = read_yaml(path)
    expect_kind(data, "robot", str(path))
    data.setdefault("name", path.stem)
    cfg = _validate(RobotConfig, data, str(path))
    return cfg.model_copy(update={"source": str(path)})


def load_patient_config(ref: str | Path, *, relative_to: Path | None = None) -> PatientConfig:
    """Load and validate a patient config by name or path."""
    path = resolve_config(ref, "patients", relative_to=relative_to)
    data = read_yaml(path)
    expect_kind(data, "patient", str(path))
    data.setdefault("name", path.stem)
    si, renamed = to_si(data, file=str(path), skip=("wrench",), context="patient")
    cfg = _validate(PatientConfig, si, str(path), renamed=renamed, units=True)
    return cfg.model_copy(update={"source": str(path)})


def load_exercise_config(path: str | Path) -> ExerciseConfig:
    """Load and validate an exercise (motion) file; its robot and patient must exist."""
    p = resolve_config(path, "exercises")
    data = read_yaml(p)
    expect_kind(data, "exercise", str(p))
    if "reference" in data and "motion" not in data:
        raise ConfigError(f"{p}: this exercise gives a reference:, and this command takes a"
                          " motion file (robot, patient, motion:): plan it with"
                          " `prs3opt plan FILE`")
    cfg = _validate(ExerciseConfig, data, str(p))
    for key, kind in (("robot", "robot"), ("patient", "patients")):
        ref = getattr(cfg, key)
        if ref is None:
            continue
        try:
            found = resolve_config(ref, kind, relative_to=p.parent)
        except ConfigError as exc:
            raise ConfigError(f"{p}: {key}: {exc}") from None
        if key == "patient":
            patient = load_patient_config(found)
            if patient.wrench is not None:
                import numpy as np

                m = cfg.motion
                patient.wrench.check_finite(np.linspace(0.0, m.duration, m.samples),
                                            patient.source)
    return cfg.model_copy(update={"source": str(p)})
