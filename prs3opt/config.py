"""Validated configuration: robots, patients and exercises, loaded from YAML.

Every model forbids unknown keys and checks physical sense. Errors become
:class:`~prs3opt.exceptions.ConfigError` naming the file, the key path, the value
and what is allowed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from prs3opt.exceptions import ConfigError
from prs3opt.expressions import check_expression

__all__ = [
    "CONFIG_DIR",
    "ConfigModel",
    "Expr",
    "Finite",
    "NonNegative",
    "Positive",
    "Vec3",
    "format_validation_error",
    "where",
    "Geometry",
    "Masses",
    "Inertias",
    "Limits",
    "Drive",
    "RobotConfig",
    "Payload",
    "Wrench",
    "Ankle",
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

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
Expr = str | float


class ConfigModel(BaseModel):
    """Base of every config model: frozen, unknown keys refused."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


def where(info: ValidationInfo, field: str) -> str:
    """``file: key.path`` of a field being validated (for error messages)."""
    ctx = info.context or {}
    prefix = ctx.get("prefix", "")
    return f"{ctx.get('file', '<config>')}: {prefix}{field}"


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
    if isinstance(v, list | tuple) and len(v) != 3:
        raise ValueError(f"must be a number or a list of three numbers (got {len(v)} items)")
    return v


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
    condition_max: Annotated[float, Field(gt=1, allow_inf_nan=False)] | None = None
    """Largest condition number (2-norm) of the Jacobian dH/dq, in SI units (m/m for z,
    m/rad for the angles)."""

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
    control_rate: Annotated[float, Field(gt=0, le=100_000)] = 1000.0
    """Servo loop and setpoint rate, Hz."""
    sensor_rate: Annotated[float, Field(gt=0, le=1_000_000)] = 1000.0
    """Position sensor (encoder) sampling rate, Hz."""

    def reflected_inertia(self) -> float:
        """Rotor and screw inertia seen at the slider, (J_m + J_s) (2 pi / lead)^2, kg."""
        return (self.motor_inertia + self.screw_inertia) * (2 * math.pi / self.screw_lead) ** 2


class RobotConfig(ConfigModel):
    """A 3-PRS robot: geometry, masses, inertias, gravity, limits and drives (SI)."""

    name: str = "robot"
    geometry: Geometry
    masses: Masses
    inertias: Inertias
    gravity: NonNegative = 9.81
    """Gravitational acceleration along -z, m/s^2."""
    limits: Limits
    drive: Drive = Drive()
    source: str = Field(default="<memory>", exclude=True)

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


class Ankle(ConfigModel):
    """The patient's ankle joint: where it is and its passive mechanics."""

    height: NonNegative = 0.08
    """Height of the ankle joint centre above the platform centre O2 (platform frame), m."""
    stiffness: tuple[NonNegative, NonNegative] = (0.0, 0.0)
    """Passive stiffness about the platform's x and y axes (alpha, beta), N m/rad."""
    damping: tuple[NonNegative, NonNegative] = (0.0, 0.0)
    """Passive damping about the platform's x and y axes (alpha, beta), N m s/rad."""


class RangeOfMotion(ConfigModel):
    """The patient's anatomical range of motion, rad (defaults from the literature)."""

    dorsiflexion: Positive = math.radians(20.0)
    """Toes up, rad (default 20 deg)."""
    plantarflexion: Positive = math.radians(50.0)
    """Toes down, rad (default 50 deg)."""
    inversion: Positive = math.radians(35.0)
    """Sole turned inward (medial edge up), rad (default 35 deg)."""
    eversion: Positive = math.radians(15.0)
    """Sole turned outward (lateral edge up), rad (default 15 deg)."""
    working_fraction: Annotated[float, Field(gt=0, le=1)] = 0.8
    """Fraction of the anatomical range a therapist works within (0, 1]."""


class PatientConfig(ConfigModel):
    """A patient: the load on the platform, the ankle, the range of motion.

    The foot lies along +x of the platform with the ankle above O2. For a right foot
    (``side: right``) dorsiflexion is beta < 0 (toes up), plantarflexion beta > 0,
    inversion alpha > 0 (medial edge, +y, up) and eversion alpha < 0; a left foot mirrors
    the sign of alpha.
    """

    name: str = "patient"
    side: Literal["right", "left"] = "right"
    payload: Payload | None = None
    wrench: Wrench | None = None
    ankle: Ankle = Ankle()
    range_of_motion: RangeOfMotion = RangeOfMotion()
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

    duration: Positive
    """Duration, s."""
    samples: Annotated[int, Field(ge=2, le=10_000_000)]
    """Number of samples, including both ends."""


class ExerciseConfig(ConfigModel):
    """An exercise file: a robot, optionally a patient, and a motion."""

    robot: str
    patient: str | None = None
    motion: MotionConfig
    source: str = Field(default="<memory>", exclude=True)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping from a file, as a ConfigError on any failure."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: file not found") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise ConfigError(f"{p}: not valid YAML{at}: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping of keys at the top, got {type(data).__name__}")
    return data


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
        if c.is_file():
            return c
    raise ConfigError(
        f"{kind} config {ref_s!r} not found; looked at: " + ", ".join(str(t) for t in tried)
    )


def format_validation_error(exc: ValidationError, file: str, prefix: str = "") -> str:
    """One line per error: file, key path, what is wrong and the value given."""
    lines = []
    for err in exc.errors(include_url=False):
        loc = ".".join(str(x) for x in err["loc"] if not str(x).startswith("function-"))
        loc = prefix + loc
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        value = err.get("input")
        shown = "" if err["type"] == "missing" else f" (got {_short(value)})"
        lines.append(f"{file}: {loc or '<top>'}: {msg}{shown}")
        if msg.startswith(file):  # an error from our own validators, already complete
            lines[-1] = msg
    return "; ".join(lines[:5]) + (f"; and {len(lines) - 5} more" if len(lines) > 5 else "")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _validate(model: type[ConfigModel], data: dict[str, Any], file: str, prefix: str = "") -> Any:
    try:
        return model.model_validate(data, context={"file": file, "prefix": prefix})
    except ConfigError as exc:
        raise ConfigError(str(exc)) from None
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, file, prefix)) from None


def load_robot_config(ref: str | Path) -> RobotConfig:
    """Load and validate a robot config by name or path."""
    path = resolve_config(ref, "robot")
    data = read_yaml(path)
    data.setdefault("name", path.stem)
    cfg = _validate(RobotConfig, data, str(path))
    return cfg.model_copy(update={"source": str(path)})


def load_patient_config(ref: str | Path, *, relative_to: Path | None = None) -> PatientConfig:
    """Load and validate a patient config by name or path."""
    path = resolve_config(ref, "patients", relative_to=relative_to)
    data = read_yaml(path)
    data.setdefault("name", path.stem)
    cfg = _validate(PatientConfig, data, str(path))
    return cfg.model_copy(update={"source": str(path)})


def load_exercise_config(path: str | Path) -> ExerciseConfig:
    """Load and validate an exercise (motion) file; its robot and patient must exist."""
    p = resolve_config(path, "exercises")
    data = read_yaml(p)
    cfg = _validate(ExerciseConfig, data, str(p))
    for key, kind in (("robot", "robot"), ("patient", "patients")):
        ref = getattr(cfg, key)
        if ref is None:
            continue
        try:
            resolve_config(ref, kind, relative_to=p.parent)
        except ConfigError as exc:
            raise ConfigError(f"{p}: {key}: {exc}") from None
    return cfg.model_copy(update={"source": str(p)})
