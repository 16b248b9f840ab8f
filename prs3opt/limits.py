"""One definition per limit: what it bounds, in which unit and sense, and how it is judged.

Every part of prs3opt that meets a limit reads it here: the OCP's constraint rows, the
pre-solve diagnosis, the dense verification of a plan, the re-check of the setpoint stream,
the workspace margins and the reports. They may compute the bounded quantity in their own,
independent ways (the plan's states, forward kinematics of the stream); they agree on what the
limit *is*: its key, the quantity, the unit, the sense, the tolerance rule and its words.

Senses
------
``upper``
    value <= bound. For a ``symmetric`` limit the value is a magnitude (|dH/dt|, |omega|).
``lower``
    value >= bound.

A limit set in the robot file is a hardware limit: anything else (an exercise, a session, a
programme, the command line) may only *tighten* it (:func:`tightens`): an upper bound may only
fall, a lower bound only rise.

Tolerance
---------
The nominal limit is the limit: a value counts as beyond its bound when it passes it by more
than floating-point rounding, :data:`RELATIVE_TOLERANCE` times the larger of the bound's
magnitude and the quantity's scale (:func:`tolerance`). The optimiser backs off from its
bounds by what the dense check needs; the check itself allows nothing more.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

__all__ = [
    "RELATIVE_TOLERANCE",
    "Sense",
    "LimitSpec",
    "LIMITS",
    "ROBOT_LIMIT_KEYS",
    "spec",
    "tolerance",
    "tightens",
    "Margin",
]

#: Relative tolerance of every limit check: floating-point rounding, nothing more.
RELATIVE_TOLERANCE = 1e-9

Sense = Literal["upper", "lower"]


@dataclass(frozen=True)
class LimitSpec:
    """The definition of one limit.

    Attributes
    ----------
    key : str
        The limit's name, as in the robot file's ``limits:`` (``force_max``) or as reported
        (``reachability``, ``range_of_motion_beta_max``).
    quantity : str
        The quantity bounded, in symbols (``F_i``, ``|dH_i/dt|``).
    unit : str
        SI unit of the quantity and the bound (``""``: dimensionless).
    sense : {"upper", "lower"}
        ``upper``: quantity <= bound; ``lower``: quantity >= bound.
    words : str
        The limit in plain words, for reports and error messages.
    symmetric : bool
        The bound applies to the magnitude of a signed quantity (rates and angles).
    per_slider : bool
        The bound may be given per slider (a list of three values).
    source : {"robot", "patient", "mechanism"}
        Where the bound comes from: the robot file's ``limits:`` (hardware, only tightened
        elsewhere), the patient file (range of motion), or the mechanism itself (always on).
    scale : float
        The quantity's natural scale, in ``unit``: the tolerance's floor where the bound is 0.
    """

    key: str
    quantity: str
    unit: str
    sense: Sense
    words: str
    symmetric: bool = False
    per_slider: bool = False
    source: Literal["robot", "patient", "mechanism"] = "robot"
    scale: float = 1.0

    @property
    def upper(self) -> bool:
        """True for an upper bound (value <= bound)."""
        return self.sense == "upper"

    def margin(self, value: float, bound: float) -> float:
        """bound - value for an upper bound, value - bound for a lower one (>= 0: met)."""
        return bound - value if self.upper else value - bound


def _table(*specs: LimitSpec) -> Mapping[str, LimitSpec]:
    return MappingProxyType({s.key: s for s in specs})


#: Every limit prs3opt knows, by key.
LIMITS: Mapping[str, LimitSpec] = _table(
    LimitSpec("force_min", "F_i", "N", "lower", "the pulling force of an actuator (downward)",
              per_slider=True, scale=1.0),
    LimitSpec("force_max", "F_i", "N", "upper", "the pushing force of an actuator (upward)",
              per_slider=True, scale=1.0),
    LimitSpec("stroke_min", "H_i", "m", "lower", "the lower end of the actuator travel",
              scale=0.1),
    LimitSpec("stroke_max", "H_i", "m", "upper", "the upper end of the actuator travel",
              scale=0.1),
    LimitSpec("slider_velocity", "|dH_i/dt|", "m/s", "upper", "the actuator speed",
              symmetric=True, scale=0.1),
    LimitSpec("slider_acceleration", "|d2H_i/dt2|", "m/s^2", "upper",
              "the actuator acceleration", symmetric=True, scale=1.0),
    LimitSpec("slider_jerk", "|d3H_i/dt3|", "m/s^3", "upper", "the actuator jerk",
              symmetric=True, scale=10.0),
    LimitSpec("platform_speed", "|omega|", "rad/s", "upper",
              "the foot plate's angular speed", symmetric=True, scale=1.0),
    LimitSpec("link_angle_max", "|theta_i|", "rad", "upper",
              "the angle of a link to its rail", symmetric=True, scale=1.0),
    LimitSpec("spherical_cone", "cone_i", "rad", "upper",
              "the ball-joint angle (link to the foot plate's normal)", scale=1.0),
    LimitSpec("condition_max", "cond(dH/dq)", "", "upper",
              "the distance from a singular (badly conditioned) pose", scale=10.0),
    LimitSpec("reachability", "L^2 - (R - rho_i)^2", "m^2", "lower",
              "the links' reach (the pose can be assembled)", source="mechanism", scale=0.01),
    LimitSpec("range_of_motion_alpha_min", "alpha", "rad", "lower",
              "the patient's working range about the foot plate's x axis", source="patient"),
    LimitSpec("range_of_motion_alpha_max", "alpha", "rad", "upper",
              "the patient's working range about the foot plate's x axis", source="patient"),
    LimitSpec("range_of_motion_beta_min", "beta", "rad", "lower",
              "the patient's working range in dorsiflexion (toes up)", source="patient"),
    LimitSpec("range_of_motion_beta_max", "beta", "rad", "upper",
              "the patient's working range in plantarflexion (toes down)", source="patient"),
    LimitSpec("ankle_misalignment_max", "|A - (c + z_off e_z)|", "m", "upper",
              "the distance the patient's ankle centre moves from its place", source="patient",
              scale=0.01),
)

#: The keys a robot file's ``limits:`` may set, in the file's order (the patient's limits that
#: :class:`~prs3opt.config.Limits` also carries, ``ankle_misalignment_max``, are not among them).
ROBOT_LIMIT_KEYS: tuple[str, ...] = tuple(k for k, s in LIMITS.items() if s.source == "robot")


def spec(key: str) -> LimitSpec:
    """The definition of a limit by key; per-slider report names (``force_max_2``) too.

    Raises
    ------
    KeyError
        For a key that names no limit; the message lists the known ones.
    """
    if key in LIMITS:
        return LIMITS[key]
    base, _, suffix = key.rpartition("_")
    if suffix in ("1", "2", "3") and base in LIMITS and LIMITS[base].per_slider:
        return LIMITS[base]
    raise KeyError(f"no limit named {key!r}; known: {', '.join(LIMITS)}")


def tolerance(key: str, bound: float) -> float:
    """The largest excess beyond ``bound`` that counts as meeting it: floating-point
    rounding, :data:`RELATIVE_TOLERANCE` times max(|bound|, the quantity's scale), in the
    limit's unit."""
    s = spec(key)
    b = abs(float(bound))
    return RELATIVE_TOLERANCE * max(b if math.isfinite(b) else 0.0, s.scale)


def tightens(key: str, value: float | Sequence[float] | None,
             hardware: float | Sequence[float] | None) -> bool:
    """True when ``value`` is at least as strict as the hardware limit ``hardware``.

    An upper bound tightens when it is not above the hardware's, a lower bound when it is not
    below it; per-slider lists compare element by element (a single number stands for all
    three sliders). ``None`` (no limit) tightens only a hardware limit that is ``None`` too;
    any value tightens a missing hardware limit.

    Examples
    --------
    >>> from prs3opt.limits import tightens
    >>> tightens("force_max", 120.0, 250.0), tightens("force_max", 400.0, 250.0)
    (True, False)
    >>> tightens("stroke_min", 0.12, 0.10), tightens("slider_jerk", None, 60.0)
    (True, False)
    """
    s = spec(key)
    if hardware is None:
        return True
    if value is None:
        return False
    vals, hard = _three(value), _three(hardware)
    if s.upper:
        return all(v <= h for v, h in zip(vals, hard, strict=True))
    return all(v >= h for v, h in zip(vals, hard, strict=True))


def _three(v: float | Sequence[float]) -> tuple[float, ...]:
    if isinstance(v, int | float):
        return (float(v),) * 3
    out = tuple(float(x) for x in v)
    if len(out) != 3:
        raise ValueError(f"a per-slider limit has three values, got {len(out)}")
    return out


@dataclass(frozen=True)
class Margin:
    """The smallest margin of one limit over a set of samples (positive: met).

    Attributes
    ----------
    name : str
        The limit as reported (``force_max_2``, ``slider_velocity``, ...); :func:`spec` gives
        its definition.
    margin : float
        bound - value (upper bounds) or value - bound (lower bounds), in ``unit``.
    value, bound : float
        The value at the worst sample and the bound there.
    time : float
        Time of the worst sample, s.
    index : int
        Index of the worst sample.
    unit : str
        The unit of margin, value and bound.
    tolerance : float
        The excess allowed by floating-point rounding (:func:`tolerance`), in ``unit``.
    """

    name: str
    margin: float
    value: float
    bound: float
    time: float
    index: int
    unit: str
    tolerance: float

    @property
    def violated(self) -> bool:
        """True when the limit is passed by more than floating-point rounding."""
        return not self.margin >= -self.tolerance

    @property
    def relative(self) -> float:
        """The margin as a fraction of the bound's magnitude (inf for a zero bound)."""
        return self.margin / abs(self.bound) if self.bound else math.inf

    def to_dict(self) -> dict:
        """A JSON-ready dict."""
        return {"margin": self.margin, "value": self.value, "bound": self.bound,
                "time": self.time, "unit": self.unit, "tolerance": self.tolerance}
