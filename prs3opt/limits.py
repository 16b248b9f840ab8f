"""One definition per limit: what it bounds, in which unit and sense, and how it is judged.

Every part of prs3opt that meets a limit reads it here: the OCP's constraint rows and their
back-off, the pre-solve diagnosis, the dense verification of a plan, the re-check of the
setpoint stream, the safe stop, the workspace margins and the reports. They may compute the
bounded quantity in their own, independent ways (the plan's states, forward kinematics of the
stream); they agree on what the limit *is*: its key, the quantity, the unit, the sense, the
tolerance rule and its words, and they report it with one type, :class:`Margin`, built by
one function, :func:`margin_of`.

Senses
------
``upper``
    value <= bound. For a ``symmetric`` limit the value is a magnitude (|dH/dt|, |omega|).
``lower``
    value >= bound.

A limit set in the robot file is a hardware limit: anything else (an exercise, a session, a
programme, the command line) may only *tighten* it (:func:`tightens`): an upper bound may only
fall, a lower bound only rise.

Names
-----
A margin is reported under its limit's key (``slider_velocity``, ``stroke_min``), with the
slider where it is worst in :attr:`Margin.slider`. The force limits, which may differ from
slider to slider, are reported once per slider (``force_max_1`` .. ``force_max_3``,
:func:`slider_key`), by every checker. Some keys name where a limit is checked rather than a
limit of their own (``stroke_min_between_samples``, ``safe_stop_stroke_max``): their bound is
another key's (:attr:`LimitSpec.bound_key`).

Tolerance
---------
The nominal limit is the limit: a value counts as beyond its bound when it passes it by more
than floating-point rounding, :data:`RELATIVE_TOLERANCE` times the larger of the bound's
magnitude and the quantity's scale (:func:`tolerance`). The optimiser backs off from its
bounds by what the dense check needs (:func:`backed_off`, :data:`DEFAULT_BACKOFF`); the check
itself allows nothing more.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

__all__ = [
    "RELATIVE_TOLERANCE",
    "DEFAULT_BACKOFF",
    "Sense",
    "Source",
    "AngleBounds",
    "LimitSpec",
    "LIMITS",
    "ROBOT_LIMIT_KEYS",
    "spec",
    "slider_key",
    "nominal_bounds",
    "tolerance",
    "backed_off",
    "tightens",
    "Margin",
    "margin_of",
    "passed",
]

#: Relative tolerance of every limit check: floating-point rounding, nothing more.
RELATIVE_TOLERANCE = 1e-9

#: The OCP's first back-off from every bound, relative (see :func:`backed_off`); raised per
#: limit where the dense check or the stream's re-check finds more is needed.
DEFAULT_BACKOFF = 1e-5

Sense = Literal["upper", "lower"]
#: Where a bound comes from: the robot file's ``limits:`` (hardware, only tightened
#: elsewhere), the patient file (range of motion), the mechanism itself (always on), the
#: robot's ``drive:``, a plan's own conditions, the stream's checks, or the patient's load
#: between the dense check's samples (:mod:`prs3opt.between_samples`).
Source = Literal["robot", "patient", "mechanism", "drive", "plan", "stream", "load"]
#: The patient's range of motion ((alpha_lo, alpha_hi), (beta_lo, beta_hi)), rad.
AngleBounds = tuple[tuple[float, float], tuple[float, float]]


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
        The bound may be given per slider (a list of three values); its margins are
        reported per slider (:func:`slider_key`).
    source : str
        Where the bound comes from (:data:`Source`).
    scale : float
        The quantity's natural scale, in ``unit``: the tolerance's floor where the bound is 0.
    bound_of : str
        The key whose bound this check uses, when it is not its own (``stroke_min`` for
        ``stroke_min_between_samples``); empty: its own.
    """

    key: str
    quantity: str
    unit: str
    sense: Sense
    words: str
    symmetric: bool = False
    per_slider: bool = False
    source: Source = "robot"
    scale: float = 1.0
    bound_of: str = ""

    @property
    def upper(self) -> bool:
        """True for an upper bound (value <= bound)."""
        return self.sense == "upper"

    @property
    def bound_key(self) -> str:
        """The key of the limit whose bound this one uses (its own key by default): the
        limit the OCP backs off when this check is passed."""
        return self.bound_of or self.key

    def margin(self, value: Any, bound: Any) -> Any:
        """bound - value for an upper bound, value - bound for a lower one (>= 0: met);
        element by element for arrays."""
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
    LimitSpec("drive_thrust", "|F_i + m_r d2H_i/dt2 + b dH_i/dt + F_c sgn(dH_i/dt)|", "N",
              "upper", "the drive's thrust (the force with the rotor's inertia and friction)",
              symmetric=True, source="drive", scale=1.0),
    LimitSpec("rest_at_ends", "|dq|, |d2q/dt2| at the start and the end", "", "upper",
              "being at rest at the start and the end", source="plan", scale=1.0),
    LimitSpec("force_min_between_samples", "F_i between two check samples", "N", "lower",
              "the pulling force of an actuator, between the check's samples (where the"
              " patient's wrench varies faster than the check grid)", per_slider=True,
              source="load", scale=1.0, bound_of="force_min"),
    LimitSpec("force_max_between_samples", "F_i between two check samples", "N", "upper",
              "the pushing force of an actuator, between the check's samples (where the"
              " patient's wrench varies faster than the check grid)", per_slider=True,
              source="load", scale=1.0, bound_of="force_max"),
    LimitSpec("stroke_min_between_samples", "H_i between two setpoints", "m", "lower",
              "the lower end of the actuator travel, between two setpoints", source="stream",
              scale=0.1, bound_of="stroke_min"),
    LimitSpec("stroke_max_between_samples", "H_i between two setpoints", "m", "upper",
              "the upper end of the actuator travel, between two setpoints", source="stream",
              scale=0.1, bound_of="stroke_max"),
    LimitSpec("safe_stop_stroke_min", "H_i during a stop to rest", "m", "lower",
              "the lower end of the actuator travel, in a safe stop from any setpoint",
              source="stream", scale=0.1, bound_of="stroke_min"),
    LimitSpec("safe_stop_stroke_max", "H_i during a stop to rest", "m", "upper",
              "the upper end of the actuator travel, in a safe stop from any setpoint",
              source="stream", scale=0.1, bound_of="stroke_max"),
    LimitSpec("max_deviation", "|H_i(stream) - H_i(plan)|", "m", "upper",
              "the setpoints' deviation from the plan", symmetric=True, source="stream",
              scale=1e-3),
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


def slider_key(key: str, slider: int) -> str:
    """The report name of a per-slider limit on one slider (1, 2 or 3): ``force_max_2``.

    Raises
    ------
    KeyError
        For a limit that is not given per slider, or a slider other than 1, 2, 3.
    """
    if not spec(key).per_slider or slider not in (1, 2, 3):
        raise KeyError(f"{key!r} has no per-slider name for slider {slider!r}")
    return f"{key}_{slider}"


def nominal_bounds(limits: Any, rom: AngleBounds | None = None) -> dict[str, Any]:
    """The bound the user wrote of every limit in force, by key: the one place that says
    which value each key is bounded by.

    Parameters
    ----------
    limits : Limits
        The limits in force (:class:`prs3opt.config.Limits`: the robot's, tightened).
    rom : tuple, optional
        The patient's range of motion ((alpha_lo, alpha_hi), (beta_lo, beta_hi)), rad.

    Returns
    -------
    dict
        ``force_min``, ``force_max``: three values (one per slider, -inf / inf where
        dropped), present when one is finite; every other limit of the robot file that is
        set; ``reachability`` (0, always); ``ankle_misalignment_max``, the patient's, when
        set (judged where the checker has the patient's ankle centre); the four
        ``range_of_motion_*`` with ``rom``.
        Limits dropped (``None``) are left out. Checks with a bound of their own source
        (``drive_thrust``, ``max_deviation``) are not here: their checkers know them.
    """
    out: dict[str, Any] = {}
    lo, hi = limits.force_bounds()
    for key, b in (("force_min", lo), ("force_max", hi)):
        if np.isfinite(np.asarray(b, dtype=float)).any():
            out[key] = tuple(float(x) for x in b)
    for key in ROBOT_LIMIT_KEYS:
        if key not in ("force_min", "force_max") and getattr(limits, key) is not None:
            out[key] = float(getattr(limits, key))
    out["reachability"] = 0.0
    ankle = getattr(limits, "ankle_misalignment_max", None)
    if ankle is not None:
        out["ankle_misalignment_max"] = float(ankle)
    if rom is not None:
        for axis, (a_lo, a_hi) in zip(("alpha", "beta"), rom, strict=True):
            out[f"range_of_motion_{axis}_min"] = float(a_lo)
            out[f"range_of_motion_{axis}_max"] = float(a_hi)
    return out


def _reference(s: LimitSpec, bound: Any) -> Any:
    b = np.abs(np.asarray(bound, dtype=float))
    return np.maximum(np.where(np.isfinite(b), b, 0.0), s.scale)


def tolerance(key: str, bound: float) -> float:
    """The largest excess beyond ``bound`` that counts as meeting it: floating-point
    rounding, :data:`RELATIVE_TOLERANCE` times max(|bound|, the quantity's scale), in the
    limit's unit."""
    return float(RELATIVE_TOLERANCE * _reference(spec(key), bound))


def backed_off(key: str, bound: Any, relative: float) -> Any:
    """A bound moved inwards by ``relative`` times max(|bound|, the quantity's scale): down
    for an upper bound, up for a lower one (the magnitude's bound for a symmetric limit).

    This is how the OCP backs off from the limits so that its plan meets the nominal bound
    on the dense grid; an infinite bound stays infinite.

    Examples
    --------
    >>> from prs3opt.limits import backed_off
    >>> backed_off("force_max", 250.0, 1e-5), backed_off("stroke_min", 0.1, 1e-5)
    (249.9975, 0.100001)
    """
    s = spec(key)
    step = relative * _reference(s, bound)
    out = np.asarray(bound, dtype=float) + (-step if s.upper else step)
    return float(out) if np.ndim(out) == 0 else out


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
        The value at the worst sample (a magnitude for a symmetric limit) and the bound there.
    time : float
        Time of the worst sample, s.
    index : int
        Index of the worst sample.
    unit : str
        The unit of margin, value and bound.
    tolerance : float
        The excess allowed by floating-point rounding (:func:`tolerance`), in ``unit``.
    slider : int or None
        The slider (1, 2, 3) at the worst sample, for a quantity with one value per slider.
    count : int
        How many samples pass the bound by more than the tolerance (0: met).
    """

    name: str
    margin: float
    value: float
    bound: float
    time: float
    index: int
    unit: str
    tolerance: float
    slider: int | None = None
    count: int = 0

    @property
    def violated(self) -> bool:
        """True when the limit is passed by more than floating-point rounding."""
        return not self.margin >= -self.tolerance

    @property
    def excess(self) -> float:
        """How far the worst sample passes the bound (-margin; negative: within it)."""
        return -self.margin

    @property
    def relative(self) -> float:
        """The margin as a fraction of the bound's magnitude (inf for a zero bound)."""
        return self.margin / abs(self.bound) if self.bound else math.inf

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (report.json's ``margins``)."""
        return {"margin": self.margin, "value": self.value, "bound": self.bound,
                "time": self.time, "unit": self.unit, "tolerance": self.tolerance,
                "slider": self.slider}

    def violation(self) -> dict[str, Any]:
        """The violation record of :class:`~prs3opt.exceptions.VerificationError`: limit,
        sample, time, slider, value, bound, excess, unit, tolerance and count."""
        return {"limit": self.name, "sample": self.index, "time": self.time,
                "slider": self.slider, "value": self.value, "bound": self.bound,
                "excess": self.excess, "unit": self.unit, "tolerance": self.tolerance,
                "count": self.count}

    @classmethod
    def from_violation(cls, record: Mapping[str, Any]) -> Margin:
        """The margin a violation record (:meth:`violation`) was made of."""
        return cls(str(record["limit"]), -float(record["excess"]), float(record["value"]),
                   float(record["bound"]), float(record["time"]), int(record["sample"]),
                   str(record["unit"]), float(record["tolerance"]), record.get("slider"),
                   int(record.get("count", 0)))

    def describe(self) -> str:
        """One phrase for error messages: the limit, where, the value, the bound, the
        excess."""
        slider = f" on slider {self.slider}" if self.slider else ""
        unit = f" {self.unit}" if self.unit else ""
        samples = f", {self.count} samples" if self.count > 1 else ""
        return (f"{self.name} at t = {self.time:.6g} s{slider}: {self.value:.9g}{unit} against"
                f" {self.bound:.9g}{unit}, beyond it by {self.excess:.3g}{unit}{samples}")


def margin_of(name: str, values: Any, bound: Any, t: Any) -> Margin:
    """The smallest margin of one limit over samples: the one way every checker judges one.

    Parameters
    ----------
    name : str
        The limit as reported (a key of :data:`LIMITS`, or a per-slider name).
    values : array_like, shape (N,) or (N, 3)
        The bounded quantity at each sample (and slider), in the limit's unit; signed for a
        symmetric limit (its magnitude is taken). NaN counts as beyond the bound.
    bound : float or array_like
        The bound, broadcast against ``values`` (e.g. one per slider).
    t : array_like, shape (N,)
        Times of the samples, s.

    Returns
    -------
    Margin
        The worst sample's margin, value, bound, time, index and slider, the tolerance
        (:func:`tolerance`) and the number of samples beyond it.
    """
    s = spec(name)
    v = np.asarray(values, dtype=float)
    if s.symmetric:
        v = np.abs(v)
    b = np.broadcast_to(np.asarray(bound, dtype=float), v.shape)
    with np.errstate(invalid="ignore"):
        m = s.margin(v, b)
    m = np.where(np.isnan(m), -np.inf, m)
    tol = RELATIVE_TOLERANCE * _reference(s, b)
    beyond = ~(m >= -tol)
    idx = np.unravel_index(int(np.argmin(m)), m.shape) if m.size else (0,)
    count = int(beyond.reshape(beyond.shape[0], -1).any(axis=1).sum()) if m.size else 0
    slider = int(idx[1]) + 1 if v.ndim == 2 and v.shape[1] == 3 else None
    times = np.asarray(t, dtype=float).reshape(-1)
    i = int(idx[0])
    return Margin(name, float(m[idx]), float(v[idx]), float(b[idx]),
                  float(times[min(i, times.size - 1)]), i, s.unit, float(tol[idx]), slider,
                  count)


def passed(records: Sequence[Mapping[str, Any]]) -> list[Margin]:
    """The limits a list of violation records (``VerificationError.violations``) names as
    passed beyond their tolerance, as margins; records of other kinds (a join, a
    disagreement between two computations) are left out."""
    keys = ("limit", "excess", "tolerance", "value", "bound", "time", "sample", "unit")
    return [Margin.from_violation(r) for r in records
            if all(r.get(k) is not None for k in keys) and r["excess"] > r["tolerance"]]
