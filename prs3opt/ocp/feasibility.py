"""The pre-solve diagnosis: what the whole exercise needs of the limits it cannot meet.

:func:`check_feasibility` samples the whole reference and, for every limit no plan could
meet, finds the *requirement*: the peak need over the whole reference (the largest static
force, the lowest slider height, the farthest angle, the platform speed the exercise needs
within ``ocp.max_stretch``), where it is (time, pose in anatomical words) and the smallest
change that makes the exercise plan, as one machine-readable phrase (:func:`phrase`):
``force_max >= 52.4 N``, ``stroke_min <= 99.85 mm``, ``amplitude <= 87.3 %``,
``max_stretch >= 3.42``. It raises one :class:`~prs3opt.exceptions.InfeasiblePlan` naming
every violated limit (``err.limit``, ``err.required``, ``err.suggestions``).

A suggested value is the requirement plus :data:`SUGGESTION_MARGIN`, rounded in the safe
direction to the digits printed. Where the limit cannot be the fix (the patient's range of
motion, the mechanism's reach) or the fix would loosen the robot file's (hardware) limit
(:func:`prs3opt.limits.tightens`), the suggestion changes the exercise instead: its
amplitude about the start pose (the largest scale at which every checked pose passes,
found by bisection) or, for speed, its duration (``max_stretch``).

The checks, each over the samples the mode must keep:

* workspace (every sample, every mode; ``condition_max`` at the start and end in ``track``);
* the patient's range of motion (every sample in the path modes, the ends in ``track``);
* the ankle's misalignment (:func:`prs3opt.ocp.ankle.check_ankle`);
* the static forces: holding the pose at rest (every sample in the path modes, the ends in
  ``track``);
* ``shaped`` only: the speed limits (``platform_speed``, ``slider_velocity``) within
  ``max_stretch``: the time the path needs at those limits alone, sum of dt max(1,
  |omega|/omega_max, |dH/dt|/v_max) over the reference, must fit in ``max_stretch`` times
  its duration (a lower bound: the acceleration and jerk limits may need a little more);
* ``track`` only: the slider limits of the motion from the start pose to the end pose at
  rest in the reference's duration (the plan may leave the reference in between, not its
  ends or its timing): each slider's least rest-to-rest time within ``slider_velocity``,
  ``slider_acceleration`` and ``slider_jerk`` (:func:`rest_to_rest_time`, Ruckig's
  profile) must fit in the duration; the requirement of each limit is exact, the
  suggestion ``slider_acceleration >= 229.7 mm/s^2`` adds the grid allowance, or beyond the
  robot file an amplitude, and ``mode: shaped`` (the time is free there) where a uniform
  slow-down within ``max_stretch`` meets the limits.

The speed suggestions add :func:`grid_allowance` to the continuous requirement (the NLP's
spline of N intervals needs more, measured).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from prs3opt.exceptions import InfeasiblePlan
from prs3opt.limits import RELATIVE_TOLERANCE, spec, tightens
from prs3opt.ocp.ankle import check_ankle
from prs3opt.ocp.problem import load_function
from prs3opt.report_text import rom_direction
from prs3opt.units import DEG

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem

__all__ = ["check_feasibility", "diagnose", "infeasible", "Requirement", "phrase",
           "rest_to_rest_time",
           "pose_words", "grid_allowance", "SUGGESTION_MARGIN", "SPEED_GRID_LINEAR",
           "SPEED_GRID_QUADRATIC", "DIGITS"]

#: A suggestion's margin beyond the requirement, relative to it (to the limit's scale for a
#: requirement of 0); the value is then rounded in the safe direction to :data:`DIGITS`.
SUGGESTION_MARGIN = 1e-3

#: The speed check's allowance for the NLP's grid, :func:`grid_allowance` =
#: ``SPEED_GRID_LINEAR / N + SPEED_GRID_QUADRATIC / N**2`` for N intervals: a spline of N
#: intervals needs more than the continuous requirement (it must start and end at rest, and
#: follow the speed limit's profile with N cubics). Measured as the smallest speed limit that
#: planned over the continuous requirement, and the requirement over the largest item speed
#: that planned, to 0.4 % (two ramp-hold-ramp exercises, two session movements; see
#: docs/planning.md): 20.5 % to 28.4 % at N = 20, 10.8 % to 14.3 % at 30, 4.8 % to 7.4 %
#: at 50, 2.4 % to 2.9 % at 100; the allowance is above every one (30.8 %, 16.3 %, 7.8 %,
#: 3.2 %; 1.4 % at 200, where about 1 % was measured).
SPEED_GRID_LINEAR = 2.4
#: See :data:`SPEED_GRID_LINEAR`.
SPEED_GRID_QUADRATIC = 75.0


def grid_allowance(intervals: int) -> float:
    """The speed check's allowance for the NLP's grid of ``intervals`` intervals, relative:
    a speed limit (or ``max_stretch``) suggestion is the continuous requirement times
    (1 + allowance), a speed suggestion the largest that passes divided by it.

    Examples
    --------
    >>> from prs3opt.ocp.feasibility import grid_allowance
    >>> round(grid_allowance(20), 4), round(grid_allowance(100), 4)
    (0.3075, 0.0315)
    """
    n = max(int(intervals), 1)
    return SPEED_GRID_LINEAR / n + SPEED_GRID_QUADRATIC / n**2


#: SI unit -> (factor, the unit users write, decimals printed in a suggestion).
DIGITS: dict[str, tuple[float, str, int]] = {
    "N": (1.0, "N", 1), "m": (1e3, "mm", 2), "m/s": (1e3, "mm/s", 1),
    "m/s^2": (1e3, "mm/s^2", 1), "m/s^3": (1e3, "mm/s^3", 1),
    "rad": (1 / DEG, "deg", 2), "rad/s": (1 / DEG, "deg/s", 2), "": (1.0, "", 2),
    "%": (100.0, "%", 1),
}

#: Bisection steps of an amplitude (a scale in [0, 1]: to 2^-16 of it, below the printed 0.1 %).
_BISECTIONS = 16

#: The limits the speed check (``shaped``) names.
_SPEEDS = ("platform_speed", "slider_velocity")

_WORDS = {
    "reachability": "the links cannot reach the platform joints",
    "stroke_min": "a slider would go below stroke_min",
    "stroke_max": "a slider would go above stroke_max",
    "link_angle_max": "a link angle would pass link_angle_max",
    "spherical_cone": "a spherical joint would pass its cone",
    "condition_max": "the Jacobian's condition number would pass condition_max",
}


@dataclass(frozen=True)
class Requirement:
    """What the whole exercise needs of one limit it cannot meet.

    Attributes
    ----------
    limit : str
        The limit's key (:data:`prs3opt.limits.LIMITS`).
    required : float
        The peak need over the checked samples, in the limit's SI unit (a magnitude for a
        symmetric limit; for ``reachability`` the most negative root argument).
    bound : float
        The bound in force there (SI).
    time : float
        Reference time of the peak, s.
    sample : int
        Its sample index.
    pose : tuple of float
        The pose there (z m, alpha rad, beta rad).
    count : int
        Samples beyond the bound.
    what : str
        The violation in words.
    slider : int or None
        The slider (1, 2, 3) of the peak, for a per-slider quantity.
    suggestion : str
        The phrase that fixes this limit alone ("" when only the exercise can change).
    amplitude : float or None
        The largest scale of the reference about its start pose at which this limit is met
        (None: none, or not computed; 1: no need).
    extra : dict
        Further suggestions or data (``max_stretch``, per-slider needs).
    """

    limit: str
    required: float
    bound: float
    time: float
    sample: int
    pose: tuple[float, float, float]
    count: int
    what: str
    slider: int | None = None
    suggestion: str = ""
    amplitude: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (``details["requirements"]``)."""
        return {"limit": self.limit, "required": self.required, "bound": self.bound,
                "time": self.time, "sample": self.sample, "pose": list(self.pose),
                "count": self.count, "slider": self.slider, "suggestion": self.suggestion,
                "amplitude": self.amplitude, **self.extra}


# ====================================================================== words
def phrase(name: str, op: str, value: float, unit: str) -> str:
    """One machine-readable suggestion, ``NAME OP VALUE UNIT``, in the unit users write,
    rounded in the safe direction to :data:`DIGITS`' decimals (up for ``>=``, down for
    ``<=``).

    Parameters
    ----------
    name : str
        The limit's key or the exercise's key (``amplitude``, ``max_stretch``).
    op : {">=", "<="}
        The sense of the change.
    value : float
        The value in SI (``unit``), or a fraction for ``%``.
    unit : str
        The SI unit of ``value`` (a key of :data:`DIGITS`).

    Examples
    --------
    >>> from prs3opt.ocp.feasibility import phrase
    >>> phrase("force_max", ">=", 52.31, "N"), phrase("stroke_min", "<=", 0.099856, "m")
    ('force_max >= 52.4 N', 'stroke_min <= 99.85 mm')
    """
    factor, shown, digits = DIGITS[unit]
    scale = 10.0 ** digits
    v = factor * value * scale
    v = math.ceil(v - 1e-9) if op == ">=" else math.floor(v + 1e-9)
    text = f"{v / scale:.{digits}f}"
    return f"{name} {op} {text} {shown}".rstrip()


def _with_margin(key: str, value: float, up: bool) -> float:
    step = SUGGESTION_MARGIN * (abs(value) or spec(key).scale)
    return value + step if up else value - step


def pose_words(q: Any, side: str = "right") -> str:
    """A platform pose in a clinician's words: the angles in degrees as dorsiflexion or
    plantarflexion and inversion or eversion of a ``right`` or ``left`` foot, and the height
    in mm where it is not zero.

    Examples
    --------
    >>> from prs3opt.ocp.feasibility import pose_words
    >>> pose_words([0.0, 0.1, -0.2], "left")
    '11.46 deg dorsiflexion, 5.73 deg eversion (left foot)'
    """
    z, alpha, beta = (float(v) for v in q)
    a = alpha if side == "right" else -alpha
    words = [f"{abs(beta) / DEG:.2f} deg {'plantarflexion' if beta > 0 else 'dorsiflexion'}"
             if abs(beta) > 1e-9 else "", f"{abs(a) / DEG:.2f} deg"
             f" {'inversion' if a > 0 else 'eversion'}" if abs(a) > 1e-9 else ""]
    words = [w for w in words if w] or ["neutral"]
    if abs(z) > 1e-9:
        words.append(f"height {1e3 * z:+.1f} mm")
    return f"{', '.join(words)} ({side} foot)"


def _value(key: str, v: float) -> str:
    """A value of a limit in the unit users write, one digit more than a suggestion."""
    factor, shown, digits = DIGITS[spec(key).unit]
    return f"{factor * v:.{digits + 1}f} {shown}".rstrip()


# ====================================================================== the checks
def check_feasibility(problem: OcpProblem, rate: float = 1000.0) -> None:
    """Diagnose infeasibility before the optimiser runs (see the module's docstring).

    Raises
    ------
    InfeasiblePlan
        Naming every limit the exercise cannot meet: ``limit`` the first (workspace, range
        of motion, ankle, static forces, speed, in that order), ``required`` its peak need
        (SI), ``suggestions`` the phrases that together make it plan, ``details`` where
        (sample, time, pose, value, bound, excess) and every requirement.
    """
    found = diagnose(problem, rate)
    if found:
        raise infeasible(found, problem.side)


def diagnose(problem: OcpProblem, rate: float = 1000.0) -> list[Requirement]:
    """Every limit the reference cannot meet, with its requirement and suggestion (empty:
    none found before solving)."""
    ref = problem.reference
    n = max(int(np.ceil(ref.duration * rate)) + 1, 2)
    t = np.linspace(0.0, ref.duration, n)
    q, dq, ddq, dddq = ref.evaluate(t)
    ends = np.arange(n) if problem.is_path_mode else np.array([0, n - 1])
    found = _workspace(problem, t, q)
    found += _rom(problem, t, q, ends)
    found += _ankle(problem, t, q)
    found += _static_forces(problem, t, q, ends)
    if problem.mode == "shaped":
        found += _speed(problem, t, q, dq, ddq)
    if problem.mode == "track":
        found += _rest_to_rest(problem, t, q, dq, ddq, dddq)
    return found


def infeasible(found: list[Requirement], side: str = "right") -> InfeasiblePlan:
    """The error naming every requirement in ``found`` (the first is ``err.limit``)."""
    first = found[0]
    suggestions = [r.suggestion for r in found if r.suggestion]
    only = [r for r in found if not r.suggestion and r.limit not in _SPEEDS
            and (r.amplitude is not None or "rest_to_rest" not in r.extra)]
    stuck = [r.limit for r in only if r.amplitude is None or r.amplitude <= 0]
    amplitude = None
    if only and not stuck:
        amplitude = min(float(r.amplitude) for r in only if r.amplitude is not None)
        suggestions.append(phrase("amplitude", "<=", amplitude * (1 - SUGGESTION_MARGIN), "%"))
    texts = [_describe(r, side) for r in found]
    if stuck:
        texts.append(f"no amplitude of this exercise fits: {', '.join(stuck)} fails at its"
                     " start pose")
    fix = f"; to plan: {', '.join(suggestions)}" if suggestions else ""
    return InfeasiblePlan(
        "; ".join(texts) + fix, limit=first.limit, required=first.required,
        suggestions=suggestions,
        details={"sample": first.sample, "time": first.time, "pose": list(first.pose),
                 "slider": first.slider, "value": first.required, "bound": first.bound,
                 "excess": _excess(first), "required": first.required, **first.extra,
                 "amplitude": amplitude, "side": side,
                 "requirements": [r.to_dict() for r in found]})


def _excess(r: Requirement) -> float:
    s = spec(r.limit)
    return float(r.required - r.bound if s.upper else r.bound - r.required)


def _describe(r: Requirement, side: str) -> str:
    slider = f" on slider {r.slider}" if r.slider else ""
    samples = f"{r.count} sample{'s' if r.count != 1 else ''}"
    where = f"at t = {r.time:.3f} s ({pose_words(r.pose, side)}; {samples} beyond the limit)"
    if r.limit.startswith("range_of_motion_"):
        direction = rom_direction(r.limit, side)
        return (f"{r.limit}: the exercise reaches {abs(r.required) / DEG:.2f} deg of"
                f" {direction} {where}, beyond the patient's working limit of"
                f" {abs(r.bound) / DEG:.2f} deg in {direction} (the patient's range is the"
                " limit: the exercise must change)")
    if r.limit == "ankle_misalignment_max":
        return f"{r.limit}: {r.what} ({pose_words(r.pose, side)})"
    if r.limit == "reachability":
        return f"reachability: {r.what} {where} (the mechanism's reach: the exercise must change)"
    if "rest_to_rest" in r.extra:
        x = r.extra
        hardware = "" if r.suggestion else ", beyond the robot file's limit"
        alt = f" (or: {', '.join(x['alternatives'])})" if x["alternatives"] else ""
        need = f"{r.limit} >= {_value(r.limit, r.required)}"
        return (f"{r.limit}: in track mode the timing is the reference's: slider {r.slider} must"
                f" move {1e3 * x['distance']:.2f} mm from rest to rest in {x['duration']:.3f} s,"
                f" which needs {need} (the least any motion needs; the optimiser's"
                f" {x['intervals']} intervals need up to {100 * x['grid']:.0f} % more), the"
                f" limit in force is {_value(r.limit, r.bound)}{hardware}; within the limits in"
                f" force a motion needs {x['time_needed']:.3f} s{alt}")
    if r.limit in _SPEEDS:
        alt = r.extra["alternatives"]
        more = f" (or: {', '.join(alt)})" if alt else ""
        hardware = "" if r.suggestion.startswith(r.limit) else (
            ", beyond the robot file's limit: the exercise must be slower or longer")
        if not r.extra["alone"]:
            hardware = (f"; no {r.limit} alone fits it (the other speed limit binds too): the"
                        " exercise must be slower or longer")
            return (f"{r.limit}: {r.what} {where}; slowed to the limits in force it needs"
                    f" {r.extra['stretch_needed']:.3f} times its duration, beyond max_stretch"
                    f" = {r.extra['max_stretch']:g}{hardware}{more}")
        return (f"{r.limit}: {r.what} {where}; slowed to the limit in force,"
                f" {_value(r.limit, r.bound)}, it needs {r.extra['stretch_needed']:.3f} times"
                f" its duration, beyond max_stretch = {r.extra['max_stretch']:g}; within"
                f" max_stretch it needs {r.limit} >= {_value(r.limit, r.required)}{hardware}"
                f"{more}")
    hardware = "" if r.suggestion else " (beyond the robot file's limit: the exercise must change)"
    return (f"{r.limit}: {r.what}{slider} {where}: the exercise needs"
            f" {r.limit} {'>=' if spec(r.limit).upper else '<='} {_value(r.limit, r.required)},"
            f" the limit in force is {_value(r.limit, r.bound)}{hardware}")


def _amplitude(ok: Callable[[np.ndarray], bool], q: np.ndarray) -> float | None:
    """The largest scale s in [0, 1] at which ``ok(q0 + s (q - q0))`` holds (q0 the start
    pose), by bisection; None when it fails at the start pose itself."""
    q0 = q[:1]
    if not ok(q0):
        return None
    lo, hi = 0.0, 1.0
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(q0 + mid * (q - q0)) else (lo, mid)
    return lo


def _limit_fix(problem: OcpProblem, key: str, required: float) -> str:
    """The phrase raising (or lowering) a limit to ``required`` plus the margin, or "" when
    that would loosen the robot file's limit."""
    s = spec(key)
    value = _with_margin(key, required, s.upper)
    hardware = getattr(problem.robot.limits, key, None)
    if not tightens(key, value, hardware):
        return ""
    return phrase(key, ">=" if s.upper else "<=", value, s.unit)


def _met(key: str, values: np.ndarray, bound: Any) -> np.ndarray:
    """Where a limit is met, element by element: its margin at least minus the tolerance of
    floating-point rounding (:func:`prs3opt.limits.tolerance`, as the dense check judges);
    NaN is not met."""
    s = spec(key)
    v = np.abs(values) if s.symmetric else np.asarray(values, dtype=float)
    b = np.broadcast_to(np.asarray(bound, dtype=float), v.shape)
    mag = np.abs(b)
    tol = RELATIVE_TOLERANCE * np.maximum(np.where(np.isfinite(mag), mag, 0.0), s.scale)
    with np.errstate(invalid="ignore"):
        return s.margin(v, b) >= -tol


def _requirement(problem: OcpProblem, key: str, what: str, values: np.ndarray,
                 bound: np.ndarray, t: np.ndarray, q: np.ndarray, idx: np.ndarray,
                 ok: Callable[[np.ndarray], bool], *, fixable: bool = True,
                 slider: bool = False, scale: bool = True) -> Requirement | None:
    """The requirement of one limit from its values (M,) or (M, 3) at the samples ``idx``
    of ``t`` and ``q`` (``scale``: find the amplitude that fits where no limit can)."""
    s = spec(key)
    v = np.abs(values) if s.symmetric else values
    b = np.broadcast_to(np.asarray(bound, dtype=float), v.shape)
    met = _met(key, values, bound)
    if met.all():
        return None
    finite = np.where(np.isnan(v), -np.inf if s.upper else np.inf, v)
    at = np.unravel_index(int(np.argmax(finite) if s.upper else np.argmin(finite)), v.shape)
    i = int(idx[at[0]])
    need = float(finite[at])
    fix = _limit_fix(problem, key, need) if fixable and np.isfinite(need) else ""
    return Requirement(
        key, need, float(b[at]), float(t[i]), i, tuple(float(x) for x in q[i]),
        int((~met).reshape(met.shape[0], -1).any(axis=1).sum()), what,
        slider=int(at[1]) + 1 if slider and v.ndim == 2 else None, suggestion=fix,
        amplitude=None if fix or not scale else _amplitude(ok, q[idx]))


def _workspace(problem: OcpProblem, t: np.ndarray, q: np.ndarray) -> list[Requirement]:
    robot, limits = problem.robot, problem.limits
    values = robot.workspace_values(q)
    out = []
    for key, v in values.items():
        bound = 0.0 if key == "reachability" else getattr(limits, key, None)
        if bound is None:
            continue
        idx = np.arange(t.size)
        if key == "condition_max" and not problem.is_path_mode:
            idx = np.array([0, t.size - 1])
            v = v[idx]

        def ok(qs: np.ndarray, key: str = key, bound: float = float(bound)) -> bool:
            return bool(_met(key, robot.workspace_values(qs)[key], bound).all())

        r = _requirement(problem, key, _WORDS[key], v, np.asarray(bound, dtype=float), t, q,
                         idx, ok, fixable=key != "reachability")
        if r is not None:
            out.append(r)
    return out


def _rom(problem: OcpProblem, t: np.ndarray, q: np.ndarray,
         idx: np.ndarray) -> list[Requirement]:
    if problem.rom is None:
        return []
    out = []
    for col, axis, (lo, hi) in ((1, "alpha", problem.rom[0]), (2, "beta", problem.rom[1])):
        for end, bound in (("min", lo), ("max", hi)):
            key = f"range_of_motion_{axis}_{end}"

            def ok(qs: np.ndarray, key: str = key, col: int = col,
                   bound: float = float(bound)) -> bool:
                return bool(_met(key, qs[:, col], bound).all())

            r = _requirement(problem, key, "", q[idx, col], np.asarray(bound), t, q, idx, ok,
                             fixable=False)
            if r is not None:
                out.append(r)
    return out


def _ankle(problem: OcpProblem, t: np.ndarray, q: np.ndarray) -> list[Requirement]:
    try:
        check_ankle(problem, t, q)
    except InfeasiblePlan as exc:
        d = exc.details
        key = "ankle_misalignment_max"
        what = re.sub(r"; this \w+ needs ankle_misalignment_max >= [^;]*", "",
                      str(exc).split(": ", 1)[1])
        return [Requirement(key, float(d["required"]), float(d["bound"]), float(d["time"]),
                            int(d["sample"]), tuple(d["pose"]), 1, what,
                            suggestion=phrase(key, ">=", _with_margin(key, d["required"], True),
                                              "m"),
                            extra={"required_pivot_ankle": d["required_pivot_ankle"]})]
    return []


def _static_forces(problem: OcpProblem, t: np.ndarray, q: np.ndarray,
                   idx: np.ndarray) -> list[Requirement]:
    lo, hi = (np.asarray(b, dtype=float) for b in problem.limits.force_bounds())
    hw_lo, hw_hi = (np.asarray(b, dtype=float) for b in problem.robot.limits.force_bounds())
    load = load_function(problem)

    def forces(tt: np.ndarray, qs: np.ndarray) -> np.ndarray:
        zeros = np.zeros_like(qs)
        lv = np.asarray(load.map(qs.shape[0])(tt[None, :], qs.T, zeros.T)).T
        return problem.robot.evaluate("inverse_dynamics", qs, zeros, zeros, lv)[0]

    force = forces(t[idx], q[idx])
    out = []
    for key, bound, hw in (("force_max", hi, hw_hi), ("force_min", lo, hw_lo)):
        s = spec(key)
        what = ("holding the pose at rest (gravity, the patient's load and the ankle's"
                f" stiffness) needs a force {'above' if s.upper else 'below'} {key}")

        def ok(qs: np.ndarray, key: str = key, bound: np.ndarray = bound) -> bool:
            tt = np.zeros(qs.shape[0]) if qs.shape[0] == 1 else np.linspace(
                t[idx[0]], t[idx[-1]], qs.shape[0])
            return bool(_met(key, forces(tt, qs), bound).all())

        r = _requirement(problem, key, what, force, bound, t, q, idx, ok, fixable=False,
                         slider=True, scale=False)
        if r is None:
            continue
        # per slider: the need where it passes the bound, else the bound as it is
        peak = force.max(axis=0) if s.upper else force.min(axis=0)
        beyond = ~_met(key, peak, bound)
        new = np.where(beyond, [_with_margin(key, float(p), s.upper) for p in peak], bound)
        fix = ""
        if tightens(key, tuple(new), tuple(hw)):
            op = ">=" if s.upper else "<="
            if np.allclose(bound, bound[0]):
                fix = phrase(key, op, float(new.max() if s.upper else new.min()), "N")
            else:  # per slider: one value each
                each = (phrase("f", op, float(v), "N").split()[2] for v in new)
                fix = f"{key} {op} [{', '.join(each)}] N"
        out.append(Requirement(r.limit, r.required, r.bound, r.time, r.sample, r.pose, r.count,
                               r.what, slider=r.slider, suggestion=fix,
                               amplitude=None if fix else _amplitude(ok, q[idx]),
                               extra={"required_per_slider": peak.tolist()}))
    return out


def _speed(problem: OcpProblem, t: np.ndarray, q: np.ndarray, dq: np.ndarray,
           ddq: np.ndarray) -> list[Requirement]:
    """shaped: the time the speed limits alone need must fit in max_stretch T_ref."""
    limits = problem.limits
    bounds = {"platform_speed": limits.platform_speed, "slider_velocity": limits.slider_velocity}
    if all(b is None for b in bounds.values()):
        return []
    motion = problem.robot.slider_motion(q, dq, ddq)
    values = {"platform_speed": np.linalg.norm(motion.omega, axis=1),
              "slider_velocity": np.abs(motion.dH).max(axis=1)}
    dt = np.diff(t)
    duration = float(t[-1] - t[0])
    stretch = float(problem.options.max_stretch)
    span = stretch * duration

    progress = float(problem.options.max_progress)

    def needed(b: dict[str, float | None], stretch: float = stretch) -> float:
        # sigma advances at most max_progress T_ref / N per interval of D / N: at most
        # max_progress / stretch on average at the longest duration D = stretch T_ref
        r = np.full_like(t, max(1.0, stretch / progress))
        for key, bound in b.items():
            if bound is not None:
                r = np.maximum(r, values[key] / bound)
        return float(np.sum(0.5 * (r[1:] + r[:-1]) * dt))

    total = needed(bounds)
    if total <= span * (1 + 1e-9):
        return []
    ratios = {k: values[k] / b for k, b in bounds.items() if b is not None}
    order = sorted((k for k in ratios if ratios[k].max() > 1), key=lambda k: -ratios[k].max())
    stretch_needed = _smallest(lambda x: needed(bounds, x) / x, duration, 1.0, 100.0)
    stretch_needed = 100.0 if stretch_needed is None else stretch_needed
    grid = grid_allowance(problem.options.intervals)
    stretch_fix = (phrase("max_stretch", ">=", stretch_needed * (1 + grid), "")
                   if stretch_needed * (1 + grid) <= 100 else "")
    fixes, needs = [], {}
    for key in order:
        def at(x: float, key: str = key) -> float:
            return needed({**bounds, key: x})

        need = _smallest(at, span, float(bounds[key]), float(values[key].max()))
        needs[key] = need
        fix = _limit_fix(problem, key, need * (1 + grid)) if need is not None else ""
        if fix:
            fixes.append(fix)
    key = order[0]
    i = int(np.argmax(ratios[key]))
    need = needs[key]
    fix = _limit_fix(problem, key, need * (1 + grid)) if need is not None else ""
    alternatives = [f for f in fixes if f != fix] + ([stretch_fix] if stretch_fix else [])
    return [Requirement(
        key, float(need) if need is not None else float(values[key].max()),
        float(bounds[key]), float(t[i]), i, tuple(float(x) for x in q[i]),
        int((ratios[key] > 1).sum()),
        f"the path moves at up to {_value(key, float(values[key].max()))}",
        suggestion=fix or (alternatives.pop(0) if alternatives else ""),
        extra={"max_stretch": stretch, "stretch_needed": stretch_needed,
               "alternatives": alternatives, "alone": need is not None})]


def _smallest(at: Callable[[float], float], span: float, bound: float,
              peak: float) -> float | None:
    """The smallest x in [bound, peak] with ``at(x) <= span`` (``at`` falling in x), by
    bisection on a log scale; None when even x = peak does not fit."""
    if at(peak) > span * (1 + 1e-12):
        return None
    lo, hi = math.log(bound), math.log(peak)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if at(math.exp(mid)) <= span else (mid, hi)
    return math.exp(hi)


# ====================================================================== track: rest to rest
#: The limits of a track plan's rest-to-rest motion (:func:`rest_to_rest_time`).
_REST_TO_REST = ("slider_velocity", "slider_acceleration", "slider_jerk")


def rest_to_rest_time(distance: float, velocity: float | None = None,
                      acceleration: float | None = None, jerk: float | None = None) -> float:
    """The least time of a motion over ``distance`` (m) from rest to rest (velocity and
    acceleration zero at both ends) within a velocity, acceleration and jerk limit (None or
    inf: none): the time-optimal profile of constant jerk phases (at most seven), s.

    Examples
    --------
    >>> from prs3opt.ocp.feasibility import rest_to_rest_time
    >>> rest_to_rest_time(0.1, acceleration=0.4)  # bang-bang: 2 sqrt(d / a)
    1.0
    """
    d = abs(float(distance))
    v, a, j = (math.inf if x is None else float(x) for x in (velocity, acceleration, jerk))
    if d == 0.0:
        return 0.0
    if math.isinf(a) and math.isinf(j):
        return d / v if math.isfinite(v) else 0.0

    def ramp(vp: float) -> float:  # time from rest to vp (acceleration back to 0)
        if math.isinf(j):
            return vp / a
        return vp / a + a / j if vp >= a * a / j else 2.0 * math.sqrt(vp / j)

    if math.isfinite(v) and v * ramp(v) <= d:
        return ramp(v) + d / v  # cruise at v
    # no cruise: the peak velocity vp with vp ramp(vp) = d (increasing in vp)
    if math.isinf(j):
        vp = math.sqrt(d * a)
    else:
        vp = (d * math.sqrt(j) / 2.0) ** (2.0 / 3.0)  # jerk alone
        if vp > a * a / j:  # the acceleration limit is reached: vp^2/a + vp a/j = d
            vp = 0.5 * a * (-a / j + math.sqrt((a / j) ** 2 + 4.0 * d / a))
    return 2.0 * ramp(vp)


def _rest_to_rest(problem: OcpProblem, t: np.ndarray, q: np.ndarray, dq: np.ndarray,
                  ddq: np.ndarray, dddq: np.ndarray) -> list[Requirement]:
    """track: the plan goes from the reference's start pose to its end pose at rest in the
    reference's duration, each slider over its distance: it needs the least time of that
    rest-to-rest motion within the slider limits (:func:`rest_to_rest_time`), whatever it
    does in between (the other limits can only need more). The requirement of a limit is
    exact (the others as they are); its suggestion adds :func:`grid_allowance` (the NLP's
    piecewise-constant jerk on N intervals needed 10.8 %, 6.9 % and 3.2 % more slider
    acceleration at N = 20, 30 and 60, and up to 1.3 % more jerk)."""
    limits = problem.limits
    bounds = {k: getattr(limits, k, None) for k in _REST_TO_REST}
    if all(bounds[k] is None for k in _REST_TO_REST):
        return []
    robot = problem.robot
    ends = q[[0, -1]]
    h = robot.slider_motion(ends, np.zeros_like(ends), np.zeros_like(ends)).H
    dist = np.abs(h[1] - h[0])
    i = int(np.argmax(dist))
    duration = float(t[-1] - t[0])

    def time_at(b: dict[str, float | None], d: float = float(dist[i])) -> float:
        return rest_to_rest_time(d, b["slider_velocity"], b["slider_acceleration"],
                                 b["slider_jerk"])

    needed = time_at(bounds)
    if needed <= duration * (1 + 1e-9):
        return []
    motion = robot.slider_motion(q, dq, ddq, dddq)
    # the reference slowed uniformly by s: the velocity falls as 1/s, acceleration 1/s^2, ...
    peaks = {"slider_velocity": (np.abs(motion.dH).max(), 1.0),
             "slider_acceleration": (np.abs(motion.ddH).max(), 2.0),
             "slider_jerk": (np.abs(motion.dddH).max(), 3.0)}
    stretch = max([1.0] + [(p / bounds[k]) ** (1 / n) for k, (p, n) in peaks.items()
                           if bounds[k]])
    alternatives = []
    if stretch * (1 + grid_allowance(problem.options.intervals)) <= problem.options.max_stretch:
        alternatives.append("mode: shaped (the time is free there)")

    grid = 1 + grid_allowance(problem.options.intervals)
    within = {k: None if b is None else b / grid for k, b in bounds.items()}

    def ok(qs: np.ndarray) -> bool:  # an amplitude that fits, with the grid's allowance
        hs = robot.slider_motion(qs[[0, -1]], np.zeros((2, 3)), np.zeros((2, 3))).H
        return time_at(within, float(np.abs(hs[1] - hs[0]).max())) <= duration

    out = []
    for key in _REST_TO_REST:
        bound = bounds[key]
        if bound is None:
            continue
        others = {k: v for k, v in bounds.items() if k != key}
        if time_at({**others, key: math.inf}) > duration:
            continue  # no value of this limit alone fits: the others bind
        else:
            lo, hi = math.log(float(bound)), math.log(float(bound)) + math.log(2.0)
            while time_at({**others, key: math.exp(hi)}) > duration:
                hi += math.log(2.0)
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if time_at({**others, key: math.exp(mid)}) <= duration \
                    else (mid, hi)
            need = math.exp(hi)
        if need <= bound * (1 + RELATIVE_TOLERANCE):
            continue
        fix = _limit_fix(problem, key, need * grid)
        out.append(Requirement(
            key, float(need), float(bound), float(t[0]), 0, tuple(float(x) for x in q[0]), 1,
            "a rest-to-rest motion in the reference's time", slider=i + 1, suggestion=fix,
            amplitude=None if fix else _amplitude(ok, q[[0, -1]]),
            extra={"rest_to_rest": True, "distance": float(dist[i]), "duration": duration,
                   "intervals": int(problem.options.intervals),
                   "grid": grid_allowance(problem.options.intervals),
                   "time_needed": needed, "alternatives": alternatives}))
    return out
