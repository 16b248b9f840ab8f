"""Slider setpoints at the control rate: Ruckig smoothing, the dense re-check, the safe stop.

The pipeline turns a dense slider trajectory (a plan, t and H, dH, ddH) into the stream a
slider servo consumes:

1. :func:`ruckig_stream` runs Ruckig (community edition, position interface) online, cycle by
   cycle at the control rate, with the plan's state one cycle ahead as the moving target and
   ``minimum_duration`` set to one cycle. Where the plan respects the slider velocity,
   acceleration and jerk limits Ruckig reaches the target in exactly one cycle and the
   stream reproduces the plan; where it does not, the stream lags behind within the limits.
2. :func:`recheck_stream` re-checks every sample: the stroke (on the samples and between them
   with a rigorous jerk bound), the slider limits, forward kinematics of every setpoint,
   workspace margins, platform speed, the actuator forces from inverse dynamics with the
   patient load, and the drive thrust.
3. :func:`smooth_setpoints` assembles both into :class:`Setpoints`, or raises
   :class:`~prs3opt.exceptions.VerificationError`: a violating stream is never returned.

The safe stop (:func:`safe_stop`, :func:`safe_stop_envelope`) is a jerk-limited stop to rest
through Ruckig's velocity interface, each slider independently time-optimal; the envelope
over a whole stream uses the closed form of that profile (:func:`stop_profiles`), which the
tests prove equal to Ruckig.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from prs3opt.config import Limits
from prs3opt.drive import drive_thrust
from prs3opt.exceptions import ConfigError, Prs3Error, VerificationError
from prs3opt.io import write_csv
from prs3opt.load import Load
from prs3opt.robot import Robot
from prs3opt.verify import ABSOLUTE_TOLERANCE, RELATIVE_TOLERANCE

__all__ = [
    "SETPOINT_HEADER",
    "RUCKIG_SCALE",
    "AngleBounds",
    "SliderLimits",
    "Deviation",
    "Stream",
    "StreamCheck",
    "Setpoints",
    "StopProfiles",
    "SafeStop",
    "SafeStopEnvelope",
    "slider_limits",
    "resample",
    "ruckig_stream",
    "stroke_envelope",
    "recheck_stream",
    "smooth_setpoints",
    "write_setpoints",
    "stop_profiles",
    "safe_stop",
    "safe_stop_envelope",
]

#: The first columns of setpoints.csv (more follow: jerk and feedforward thrust).
SETPOINT_HEADER: tuple[str, ...] = (
    "t", "H1", "H2", "H3", "dH1", "dH2", "dH3", "ddH1", "ddH2", "ddH3",
    "F1", "F2", "F3", "z", "alpha", "beta",
)
_EXTRA_HEADER: tuple[str, ...] = ("dddH1", "dddH2", "dddH3", "u1", "u2", "u3")

#: Ruckig is given the slider limits times this factor, so that its round-off (about 1e-12
#: relative) can never put a sample beyond the true limit the re-check applies.
RUCKIG_SCALE = 1.0 - 1e-8

#: Largest time the stream may take after the plan's end to settle on its final state, s.
SETTLE_MAX = 5.0

#: Distance to the plan's final state below which the stream counts as settled (m, m/s,
#: m/s^2): Ruckig matches target positions to its precision of about 1e-8.
SETTLE_TOLERANCE = 1e-8


# ====================================================================== limits
@dataclass(frozen=True)
class SliderLimits:
    """Per-slider kinematic limits Ruckig enforces (absolute maxima, equal for all sliders).

    Attributes
    ----------
    velocity : float
        Largest |dH/dt|, m/s.
    acceleration : float
        Largest |d2H/dt2|, m/s^2.
    jerk : float
        Largest |d3H/dt3|, m/s^3.
    """

    velocity: float
    acceleration: float
    jerk: float


def slider_limits(limits: Limits) -> SliderLimits:
    """The slider velocity, acceleration and jerk limits of a robot's limits.

    Raises
    ------
    ConfigError
        When one of them is dropped (``None``): a servo cannot follow unbounded setpoints.
    """
    values = {}
    for key in ("slider_velocity", "slider_acceleration", "slider_jerk"):
        v = getattr(limits, key)
        if v is None:
            raise ConfigError(
                f"limits.{key} is dropped (None), but setpoint smoothing needs finite slider"
                " velocity, acceleration and jerk limits; give limits.slider_velocity (m/s),"
                " limits.slider_acceleration (m/s^2) and limits.slider_jerk (m/s^3)"
            )
        values[key] = float(v)
    return SliderLimits(values["slider_velocity"], values["slider_acceleration"],
                        values["slider_jerk"])


# ====================================================================== plan resampling
def _as3(a: Any, name: str, n: int) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def resample(t: np.ndarray, H: np.ndarray, dH: np.ndarray, ddH: np.ndarray,
             t_new: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic Hermite interpolation of a slider trajectory (exact at the knots).

    Parameters
    ----------
    t : numpy.ndarray, shape (N,)
        Strictly increasing knot times, s.
    H, dH, ddH : numpy.ndarray, shape (N, 3)
        Slider heights (m), velocities (m/s) and accelerations (m/s^2) at the knots.
    t_new : numpy.ndarray, shape (M,)
        Times at which to evaluate, s; clipped to [t[0], t[-1]] (the end states are held).

    Returns
    -------
    tuple of numpy.ndarray
        H, dH, ddH at t_new, shape (M, 3) each. The interpolant matches position, velocity
        and acceleration at every knot, so it is C2 across knots.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    tn = np.clip(np.asarray(t_new, dtype=float).reshape(-1), t[0], t[-1])
    k = np.clip(np.searchsorted(t, tn, side="right") - 1, 0, t.size - 2)
    h = (t[k + 1] - t[k])[:, None]
    s = ((tn - t[k])[:, None] / h)
    p0, v0, a0 = H[k], dH[k] * h, ddH[k] * h**2
    p1, v1, a1 = H[k + 1], dH[k + 1] * h, ddH[k + 1] * h**2
    dp = p1 - p0
    c3 = 10 * dp - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
    c4 = -15 * dp + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
    c5 = 6 * dp - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
    pos = p0 + s * (v0 + s * (0.5 * a0 + s * (c3 + s * (c4 + s * c5))))
    vel = v0 + s * (a0 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
    acc = a0 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))
    return pos, vel / h, acc / h**2


def _admissible_target(v: np.ndarray, a: np.ndarray, lim: SliderLimits
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Clip a target (v, a) into a set Ruckig accepts, both as a target and as the next
    cycle's current state: |v| <= v_max and a^2 <= 2 j (v_max - |v|), that is, ramping the
    acceleration to zero at the jerk limit, forward or backward in time, keeps |v| <= v_max
    (which also gives |a| <= a_max where a_max^2 <= 2 j v_max does not already)."""
    vmax, amax, jmax = (x * RUCKIG_SCALE**2 for x in (lim.velocity, lim.acceleration, lim.jerk))
    v = np.clip(v, -vmax, vmax)
    room = np.minimum(np.sqrt(2 * jmax * np.maximum(vmax - np.abs(v), 0.0)), amax)
    return v, np.clip(a, -room, room)


# ====================================================================== Ruckig stream
#: Bracketing factor and bisection steps of the interception time of a lagging cycle.
INTERCEPT_GROW = 1.25
INTERCEPT_BISECTIONS = 3
#: Longest interception time searched, s.
INTERCEPT_MAX = 2.0
#: Synchronisation of the three sliders in the stream (see :func:`ruckig_stream`).
SYNCHRONIZATION = Synchronization.Time


def _ruckig_input(lim: SliderLimits) -> InputParameter:
    inp = InputParameter(3)
    inp.max_velocity = [lim.velocity * RUCKIG_SCALE] * 3
    inp.max_acceleration = [lim.acceleration * RUCKIG_SCALE] * 3
    inp.max_jerk = [lim.jerk * RUCKIG_SCALE] * 3
    inp.synchronization = SYNCHRONIZATION
    return inp


class _Follower:
    """Ruckig online following a plan: one :meth:`step` per control cycle."""

    def __init__(self, plan: tuple[np.ndarray, ...], limits: SliderLimits, dt: float,
                 start: np.ndarray) -> None:
        self.plan, self.limits, self.dt = plan, limits, dt
        self.otg, self.out, self.traj = Ruckig(3, dt), OutputParameter(3), Trajectory(3)
        self.offline = Ruckig(3)
        self.inp, self.probe = _ruckig_input(limits), _ruckig_input(limits)
        self.inp.current_position = start[0:3].tolist()
        self.inp.current_velocity = start[3:6].tolist()
        self.inp.current_acceleration = start[6:9].tolist()
        self.lagging = 0
        self.now = 0.0
        self.tau = 0.0

    def target(self, time: float) -> np.ndarray:
        """The plan's state at ``time`` (held after its end), admissible for Ruckig."""
        p, v, a = resample(*self.plan, np.array([time]))
        v, a = _admissible_target(v[0], a[0], self.limits)
        return np.concatenate([p[0], v, a])

    def _update(self, target: np.ndarray, duration: float) -> float:
        inp = self.inp
        inp.target_position = target[0:3].tolist()
        inp.target_velocity = target[3:6].tolist()
        inp.target_acceleration = target[6:9].tolist()
        inp.minimum_duration = duration
        try:
            res = self.otg.update(inp, self.out)
        except RuckigError as exc:
            raise Prs3Error(f"Ruckig failed: {exc}".strip()) from None
        if res not in (Result.Working, Result.Finished):
            raise Prs3Error(f"Ruckig failed: {res.name}")
        return float(self.out.trajectory.duration)

    def _reachable(self, tau: float) -> tuple[bool, np.ndarray]:
        """Whether the plan's state at now + tau is reachable from the current state
        within tau (Ruckig's minimum time), and that state."""
        target = self.target(self.now + tau)
        probe, inp = self.probe, self.inp
        probe.current_position = inp.current_position
        probe.current_velocity = inp.current_velocity
        probe.current_acceleration = inp.current_acceleration
        probe.target_position = target[0:3].tolist()
        probe.target_velocity = target[3:6].tolist()
        probe.target_acceleration = target[6:9].tolist()
        try:
            res = self.offline.calculate(probe, self.traj)
        except RuckigError:
            return False, target
        ok = res in (Result.Working, Result.Finished) and self.traj.duration <= tau
        return ok, target

    def step(self, now: float, target: np.ndarray) -> np.ndarray:
        """Advance one cycle from time ``now`` towards the plan; returns (p, v, a) (9,)."""
        dt = self.dt
        self.now = now
        if self._update(target, dt) > dt * (1 + 1e-9):
            self.lagging += 1
            self.tau, target = self.intercept()
            self._update(target, self.tau)
        else:
            self.tau = 0.0
        out = self.out
        state = np.concatenate([out.new_position, out.new_velocity, out.new_acceleration])
        out.pass_to_input(self.inp)
        return state

    def intercept(self) -> tuple[float, np.ndarray]:
        """The earliest time tau (s) at which the plan's state at now + tau is reachable
        from the current state (to within a factor of about 3 %), and that state.

        The search starts from the previous cycle's tau less one cycle (warm start),
        brackets by factors of :data:`INTERCEPT_GROW` and bisects.
        """
        dt = self.dt
        guess = max(self.tau - dt, 2 * dt)
        ok, target = self._reachable(guess)
        if ok:
            hi, best, lo = guess, target, guess / INTERCEPT_GROW
            while lo > dt:
                ok, target = self._reachable(lo)
                if not ok:
                    break
                hi, best, lo = lo, target, lo / INTERCEPT_GROW
        else:
            lo, hi = guess, guess * INTERCEPT_GROW
            while True:
                ok, best = self._reachable(hi)
                if ok or hi > INTERCEPT_MAX:
                    break
                lo, hi = hi, hi * INTERCEPT_GROW
        for _ in range(INTERCEPT_BISECTIONS):
            mid = 0.5 * (lo + hi)
            ok, target = self._reachable(mid)
            if ok:
                hi, best = mid, target
            else:
                lo = mid
        return hi, best


@dataclass(frozen=True)
class Stream:
    """Raw Ruckig output at the control rate (before the re-check).

    Attributes
    ----------
    t : numpy.ndarray, shape (N,)
        Times, s.
    H, dH, ddH : numpy.ndarray, shape (N, 3)
        Slider heights (m), velocities (m/s), accelerations (m/s^2).
    lagging : int
        Number of cycles in which the plan's next state was out of reach (the stream
        intercepted the plan instead of reproducing it).
    """

    t: np.ndarray
    H: np.ndarray
    dH: np.ndarray
    ddH: np.ndarray
    lagging: int


def ruckig_stream(t: np.ndarray, H: np.ndarray, dH: np.ndarray, ddH: np.ndarray,
                  limits: SliderLimits, rate: float) -> Stream:
    """Ruckig online, cycle by cycle, following the plan's state as a moving target.

    Parameters
    ----------
    t : numpy.ndarray, shape (N,)
        Plan times, s (any grid; the plan is resampled by :func:`resample`).
    H, dH, ddH : numpy.ndarray, shape (N, 3)
        Plan slider heights (m), velocities (m/s), accelerations (m/s^2).
    limits : SliderLimits
        Slider velocity, acceleration and jerk limits.
    rate : float
        Control rate, Hz.

    Returns
    -------
    Stream
        Stream times (s) at 1/rate from t[0], and H, dH, ddH (N', 3) at them. The stream runs
        to the plan's end and, when the plan ends at rest and the stream lags there, on until
        it has settled on the plan's final state (at most :data:`SETTLE_MAX` s later).

    Raises
    ------
    Prs3Error
        When Ruckig reports an error, or the stream does not settle.

    Notes
    -----
    Each cycle the current state is the previous output (``pass_to_input``) and the target
    is the plan's state at the next cycle time (clipped into Ruckig's admissible target set),
    with ``minimum_duration`` one cycle: a reachable target is reached exactly at the next
    sample, so a plan within the limits is reproduced to Ruckig's precision (1e-8 m).
    When the target cannot be reached in one cycle, the stream lags: it then intercepts the
    plan, aiming at the plan's state at the time tau it can reach it (tau from a few
    fixed-point iterations of Ruckig's minimum time, ``minimum_duration = tau``), rather than
    chasing a point the plan has already left, which makes time-optimal profiles overshoot.
    All three sliders are time-synchronised, so that a lagging stream meets the plan at one
    plan time and the platform's orientation is not distorted.
    """
    dt = 1.0 / float(rate)
    n_plan = int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
    times = t[0] + dt * np.arange(n_plan)
    tp, tv, ta = resample(t, H, dH, ddH, times)
    tv, ta = _admissible_target(tv, ta, limits)
    targets = np.column_stack([tp, tv, ta])
    final = np.concatenate([H[-1], *_admissible_target(dH[-1], ddH[-1], limits)])
    at_rest = np.abs(final[3:]).max() <= SETTLE_TOLERANCE
    settle = int(math.ceil(SETTLE_MAX / dt)) if at_rest else 0
    follower = _Follower((t, H, dH, ddH), limits, dt, targets[0])
    rows = [targets[0]]
    for k in range(1, n_plan + settle):
        state = follower.step(t[0] + (k - 1) * dt, targets[k] if k < n_plan else final)
        rows.append(state)
        if k >= n_plan - 1 and at_rest and np.abs(state - final).max() <= SETTLE_TOLERANCE:
            break
    else:
        if at_rest and np.abs(rows[-1] - final).max() > SETTLE_TOLERANCE:
            raise Prs3Error(f"the setpoint stream did not settle on the plan's final state"
                            f" within {SETTLE_MAX:g} s after the plan's end")
    s = np.asarray(rows)
    ts = t[0] + dt * np.arange(s.shape[0])
    return Stream(ts, s[:, 0:3], s[:, 3:6], s[:, 6:9], follower.lagging)


def stroke_envelope(H: np.ndarray, dH: np.ndarray, ddH: np.ndarray, jerk: float,
                    dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Rigorous lower and upper bounds of each slider's height between stream samples.

    On [t_k, t_k + dt] the height is p + v s + a s^2 / 2 + e(s) with |e(s)| <= j s^3 / 6
    (the jerk is bounded by j); the quadratic's extrema on the interval, widened by
    j dt^3 / 6, bound the continuous trajectory.

    Returns
    -------
    tuple of numpy.ndarray
        (lo, hi), each (N - 1, 3), m.
    """
    p, v, a = H[:-1], dH[:-1], ddH[:-1]
    ends = p + v * dt + 0.5 * a * dt**2
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(a != 0.0, -v / a, -1.0)
    inside = (s > 0) & (s < dt)
    turn = np.where(inside, p + v * s + 0.5 * a * s**2, p)
    lo = np.minimum(np.minimum(p, ends), np.minimum(turn, H[1:]))
    hi = np.maximum(np.maximum(p, ends), np.maximum(turn, H[1:]))
    slack = jerk * dt**3 / 6
    return lo - slack, hi + slack


# ====================================================================== re-check
#: ((alpha_lo, alpha_hi), (beta_lo, beta_hi)), rad.
AngleBounds = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class StreamCheck:
    """The dense re-check of a setpoint stream.

    Attributes
    ----------
    q, dq, ddq : numpy.ndarray, shape (N, 3)
        Platform pose (z m, alpha rad, beta rad) from forward kinematics of every setpoint,
        and its first two derivatives.
    F : numpy.ndarray, shape (N, 3)
        Actuator forces on the sliders from inverse dynamics with the load, N.
    thrust : numpy.ndarray, shape (N, 3)
        Feedforward drive thrust F + m_r ddH + b dH + F_c s(dH) (:mod:`prs3opt.drive`), N.
    margins : dict of str to float
        Smallest margin of every limit over the stream (positive: satisfied), in the
        limit's unit.
    violations : list of dict
        One entry per violated limit: limit, sample, time, slider, value, bound, excess.
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    F: np.ndarray
    thrust: np.ndarray
    margins: dict[str, float]
    violations: list[dict[str, Any]]

    @property
    def ok(self) -> bool:
        """True when no limit is violated."""
        return not self.violations


def _record(margins: dict, violations: list, name: str, margin: np.ndarray, t: np.ndarray,
            value: np.ndarray, bound: float | np.ndarray, unit: str) -> None:
    """Store the smallest margin of one limit and, beyond the tolerance, a violation entry.

    The tolerance is the plan's dense verification's (:mod:`prs3opt.verify`): a relative
    part of the bound's magnitude plus an absolute part by unit, so that a plan accepted
    there is judged by the same rule here.
    """
    m = np.asarray(margin, dtype=float)
    m2 = m.reshape(m.shape[0], -1)
    margins[name] = float(np.nanmin(m2)) if np.isfinite(m2).any() else -math.inf
    bmax = np.abs(np.asarray(bound, dtype=float))
    tol = RELATIVE_TOLERANCE * (float(bmax.max()) if bmax.size else 0.0)
    tol += ABSOLUTE_TOLERANCE.get(unit, 0.0)
    bad = ~(m2 >= -tol)
    if bad.any():
        i, j = (int(x) for x in np.argwhere(bad)[0])
        val = np.asarray(value, dtype=float).reshape(m2.shape[0], -1)
        b = np.broadcast_to(np.asarray(bound, dtype=float), m2.shape[1:])
        violations.append({
            "limit": name, "sample": i, "time": float(t[min(i, t.size - 1)]),
            "slider": j + 1 if m2.shape[1] == 3 else None,
            "value": float(val[i, j]), "bound": float(b[j]) if b.ndim else float(b),
            "excess": float(-m2[i, j]), "unit": unit, "count": int(bad.any(axis=1).sum()),
        })


def _kinematic_margins(margins: dict, violations: list, t: np.ndarray, H: np.ndarray,
                       dH: np.ndarray, ddH: np.ndarray, dddH: np.ndarray, limits: Limits,
                       dt: float) -> None:
    lo, hi = stroke_envelope(H, dH, ddH, limits.slider_jerk or 0.0, dt)
    _record(margins, violations, "stroke_min", H - limits.stroke_min, t, H,
            limits.stroke_min, "m")
    _record(margins, violations, "stroke_max", limits.stroke_max - H, t, H,
            limits.stroke_max, "m")
    _record(margins, violations, "stroke_min_between_samples", lo - limits.stroke_min, t, lo,
            limits.stroke_min, "m")
    _record(margins, violations, "stroke_max_between_samples", limits.stroke_max - hi, t, hi,
            limits.stroke_max, "m")
    for name, val, bound, unit in (
        ("slider_velocity", dH, limits.slider_velocity, "m/s"),
        ("slider_acceleration", ddH, limits.slider_acceleration, "m/s^2"),
        ("slider_jerk", dddH, limits.slider_jerk, "m/s^3"),
    ):
        if bound is not None:
            _record(margins, violations, name, bound - np.abs(val), t, val, bound, unit)


def _platform_motion(robot: Robot, q: np.ndarray, dH: np.ndarray, ddH: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dq = J^-1 dH and ddq = J^-1 (ddH - dJ dq); returns dq, ddq and omega (rad/s)."""
    jac = robot.jacobian(q[:, 0], q[:, 1], q[:, 2])
    dq = np.linalg.solve(jac, dH[:, :, None])[:, :, 0]
    zero = robot.slider_motion(q, dq, np.zeros_like(q))
    ddq = np.linalg.solve(jac, (ddH - zero.ddH)[:, :, None])[:, :, 0]
    return dq, ddq, zero.omega


def recheck_stream(robot: Robot, t: np.ndarray, H: np.ndarray, dH: np.ndarray,
                   ddH: np.ndarray, *, load: Load | None = None, limits: Limits | None = None,
                   seed: np.ndarray | None = None, check_thrust: bool = True,
                   angle_bounds: AngleBounds | None = None) -> StreamCheck:
    """Re-check a setpoint stream against every limit, sample by sample.

    Parameters
    ----------
    robot : Robot
        The robot (its drive data give the thrust check).
    t : numpy.ndarray, shape (N,)
        Equally spaced stream times, s.
    H, dH, ddH : numpy.ndarray, shape (N, 3)
        Setpoint heights (m), velocities (m/s) and accelerations (m/s^2).
    load : Load, optional
        The patient load for inverse dynamics (None: no load).
    limits : Limits, optional
        The limits to check (default the robot's).
    seed : numpy.ndarray, shape (3,), optional
        Initial guess of the first pose for forward kinematics (default home).
    check_thrust : bool
        Also require |F + m_r ddH + b dH + F_c s(dH)| <= drive.force_limit (default True).
    angle_bounds : tuple, optional
        ((alpha_lo, alpha_hi), (beta_lo, beta_hi)), rad: the patient's range of motion
        (``PatientConfig.angle_bounds()``), checked on the forward-kinematics poses.

    Returns
    -------
    StreamCheck
        Poses, forces, margins and violations (empty when every limit holds).

    Notes
    -----
    Checked: the stroke on the samples and between them (:func:`stroke_envelope`); slider
    velocity, acceleration and jerk (the jerk is the per-cycle difference of the
    acceleration, the mean jerk over the cycle); forward kinematics of every setpoint; the
    workspace margins (reachability, stroke, link angle, spherical cone, condition number);
    the platform angular speed; the actuator forces; the drive thrust. The forces are the
    inverse dynamics at the forward-kinematics poses with dq = J^-1 dH and
    ddq = J^-1 (ddH - dJ dq), so they are exact for the stream, not for the plan.
    """
    lim = limits or robot.limits
    t = np.asarray(t, dtype=float).reshape(-1)
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    dddH = _cycle_jerk(ddH, dt)
    margins: dict[str, float] = {}
    violations: list[dict[str, Any]] = []
    _kinematic_margins(margins, violations, t, H, dH, ddH, dddH, lim, dt)
    fk = robot.forward_kinematics(H, seed=seed, mode="previous")
    q = fk.q
    units = {"root_argument": "m^2", "link_angle_max": "rad", "spherical_cone": "rad",
             "condition_max": ""}
    for key, m in robot.workspace_margins(q, lim).items():
        if key not in ("stroke_min", "stroke_max"):
            bound = 0.0 if key == "root_argument" else float(getattr(lim, key))
            _record(margins, violations, key, m, t, bound - m, bound, units[key])
    if angle_bounds is not None:
        for col, name, (lo_a, hi_a) in ((1, "alpha", angle_bounds[0]),
                                        (2, "beta", angle_bounds[1])):
            _record(margins, violations, f"range_of_motion_{name}_max", hi_a - q[:, col], t,
                    q[:, col], hi_a, "rad")
            _record(margins, violations, f"range_of_motion_{name}_min", q[:, col] - lo_a, t,
                    q[:, col], lo_a, "rad")
    dq, ddq, omega = _platform_motion(robot, q, dH, ddH)
    if lim.platform_speed is not None:
        speed = np.linalg.norm(omega, axis=1)
        _record(margins, violations, "platform_speed", lim.platform_speed - speed, t, speed,
                lim.platform_speed, "rad/s")
    force = robot.inverse_dynamics(q, dq, ddq, load=load, t=t)
    lo, hi = (np.asarray(b) for b in lim.force_bounds())
    _record(margins, violations, "force_max", hi - force, t, force, hi, "N")
    _record(margins, violations, "force_min", force - lo, t, force, lo, "N")
    drive = robot.config.drive
    thrust = drive_thrust(drive, force, dH, ddH)  # prs3opt.drive: F + m_r ddH + friction
    if check_thrust:
        _record(margins, violations, "drive_thrust", drive.force_limit - np.abs(thrust), t,
                thrust, drive.force_limit, "N")
    return StreamCheck(q, dq, ddq, force, thrust, margins, violations)


def _cycle_jerk(ddH: np.ndarray, dt: float) -> np.ndarray:
    """The mean jerk of each cycle, (ddH[k+1] - ddH[k]) / dt; the last sample holds 0."""
    out = np.zeros_like(ddH)
    out[:-1] = np.diff(ddH, axis=0) / dt
    return out


# ====================================================================== setpoints
@dataclass(frozen=True)
class Deviation:
    """Deviation of the setpoint stream from the plan, sampled at the stream times.

    Attributes
    ----------
    slider_max, slider_rms : numpy.ndarray, shape (3,)
        Largest and RMS |H_stream - H_plan| per slider, m.
    z_max, z_rms : float
        Largest and RMS platform height deviation, m.
    angle_max, angle_rms : numpy.ndarray, shape (2,)
        Largest and RMS deviation of (alpha, beta), rad.
    extra_time : float
        Time the stream runs past the plan's end to settle, s.
    """

    slider_max: np.ndarray
    slider_rms: np.ndarray
    z_max: float
    z_rms: float
    angle_max: np.ndarray
    angle_rms: np.ndarray
    extra_time: float

    def to_dict(self) -> dict[str, Any]:
        """The deviation in mm and degrees, for report.json."""
        return {
            "slider_max_mm": (1e3 * self.slider_max).tolist(),
            "slider_rms_mm": (1e3 * self.slider_rms).tolist(),
            "z_max_mm": 1e3 * self.z_max,
            "z_rms_mm": 1e3 * self.z_rms,
            "alpha_beta_max_deg": np.degrees(self.angle_max).tolist(),
            "alpha_beta_rms_deg": np.degrees(self.angle_rms).tolist(),
            "extra_time_s": self.extra_time,
        }


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=0))


@dataclass(frozen=True)
class Setpoints:
    """A verified setpoint stream at the control rate.

    Attributes
    ----------
    t : numpy.ndarray, shape (N,)
        Times, s, equally spaced at 1 / rate.
    H, dH, ddH, dddH : numpy.ndarray, shape (N, 3)
        Slider heights (m), velocities (m/s), accelerations (m/s^2) and per-cycle jerks
        (m/s^3).
    F : numpy.ndarray, shape (N, 3)
        Feedforward actuator forces on the sliders (inverse dynamics with the load), N.
    thrust : numpy.ndarray, shape (N, 3)
        Feedforward drive thrust F + m_r ddH + b dH + F_c s(dH), N.
    q, dq, ddq : numpy.ndarray, shape (N, 3)
        Platform pose (z, alpha, beta) from forward kinematics and its derivatives.
    deviation : Deviation
        Deviation from the plan.
    margins : dict of str to float
        Smallest margin of every checked limit (all non-negative).
    rate : float
        Control rate, Hz.
    limits : Limits
        The limits the stream satisfies.
    load : Load or None
        The load the forces were computed with.
    lagging : int
        Cycles in which the stream could not reach the plan's next state (0 for a plan
        within the slider limits).
    """

    t: np.ndarray
    H: np.ndarray
    dH: np.ndarray
    ddH: np.ndarray
    dddH: np.ndarray
    F: np.ndarray
    thrust: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    deviation: Deviation
    margins: dict[str, float]
    rate: float
    limits: Limits
    load: Load | None = field(default=None, repr=False)
    lagging: int = 0

    @property
    def header(self) -> list[str]:
        """Column names of :meth:`to_table`."""
        return [*SETPOINT_HEADER, *_EXTRA_HEADER]

    def to_table(self) -> tuple[list[str], np.ndarray]:
        """The stream as (header, data (N, 22)): the columns of :data:`SETPOINT_HEADER`,
        then dddH1..3 (m/s^3) and the feedforward thrusts u1..3 (N)."""
        data = np.column_stack([self.t, self.H, self.dH, self.ddH, self.F, self.q,
                                self.dddH, self.thrust])
        return self.header, data

    def summary(self) -> dict[str, Any]:
        """Samples, rate, duration, deviation and margins, for report.json."""
        return {
            "samples": int(self.t.size), "rate_hz": self.rate, "lagging_cycles": self.lagging,
            "duration_s": float(self.t[-1] - self.t[0]),
            "deviation": self.deviation.to_dict(),
            "margins": dict(self.margins),
            "peak_force_N": float(np.abs(self.F).max()),
            "peak_thrust_N": float(np.abs(self.thrust).max()),
        }


def _deviation(robot: Robot, t_plan: np.ndarray, plan: tuple[np.ndarray, ...],
               ts: np.ndarray, H: np.ndarray, q: np.ndarray) -> Deviation:
    hp = resample(t_plan, *plan, ts)[0]
    qp = robot.forward_kinematics(hp, seed=q[0], mode="previous").q
    dh, dq = H - hp, q - qp
    return Deviation(
        slider_max=np.abs(dh).max(axis=0), slider_rms=_rms(dh),
        z_max=float(np.abs(dq[:, 0]).max()), z_rms=float(_rms(dq[:, 0])),
        angle_max=np.abs(dq[:, 1:]).max(axis=0), angle_rms=_rms(dq[:, 1:]),
        extra_time=float(max(ts[-1] - t_plan[-1], 0.0)),
    )


def _violation_text(v: dict[str, Any]) -> str:
    slider = f" slider {v['slider']}," if v.get("slider") else ""
    where = f"sample {v['sample']} (t = {v['time']:.6g} s)," if v["sample"] is not None else ""
    return (f"{v['limit']}: {where}{slider} value"
            f" {v['value']:.6g} against {v['bound']:.6g} {v['unit']}, by {v['excess']:.4g}"
            f" ({v['count']} samples)")


def smooth_setpoints(robot: Robot, t: np.ndarray, H: np.ndarray, dH: np.ndarray,
                     ddH: np.ndarray, *, load: Load | None = None, limits: Limits | None = None,
                     rate: float | None = None, seed: np.ndarray | None = None,
                     check_thrust: bool = True, angle_bounds: AngleBounds | None = None,
                     max_deviation: float | None = None) -> Setpoints:
    """Setpoints at the control rate from a dense slider plan, smoothed and verified.

    Parameters
    ----------
    robot : Robot
        The robot.
    t : numpy.ndarray, shape (N,)
        Plan times, s, strictly increasing (e.g. a plan sampled at >= 1 kHz).
    H, dH, ddH : numpy.ndarray, shape (N, 3)
        Plan slider heights (m), velocities (m/s) and accelerations (m/s^2).
    load : Load, optional
        Patient load for the feedforward forces and the force check (None: no load).
    limits : Limits, optional
        Limits (default the robot's); slider velocity, acceleration and jerk are required.
    rate : float, optional
        Control rate, Hz (default ``robot.config.drive.control_rate``).
    seed : numpy.ndarray, shape (3,), optional
        Initial guess (z, alpha, beta) of the first pose for forward kinematics.
    check_thrust : bool
        Also check the drive's peak thrust (default True).
    angle_bounds : tuple, optional
        The patient's range of motion ((alpha_lo, alpha_hi), (beta_lo, beta_hi)), rad.
    max_deviation : float, optional
        Largest slider deviation from the plan accepted, m (default: none; the deviation is
        reported). A plan within the slider limits is reproduced to about 1e-8 m.

    Returns
    -------
    Setpoints
        The verified stream.

    Raises
    ------
    VerificationError
        When the smoothed stream violates a limit; ``violations`` lists every violated limit
        with its first sample.
    ConfigError
        When a slider velocity, acceleration or jerk limit is dropped.

    Examples
    --------
    >>> import numpy as np
    >>> from prs3opt import load_robot, Motion
    >>> from prs3opt.smoothing import smooth_setpoints
    >>> robot = load_robot("paper")
    >>> m = Motion(0, "0.1*sin(pi*t)**3", 0).sample(np.linspace(0, 1, 1001))
    >>> s = robot.slider_motion(m.q, m.dq, m.ddq, m.dddq)
    >>> sp = smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH)
    >>> sp.H.shape
    (1001, 3)
    """
    lim = limits or robot.limits
    rate = float(rate or robot.config.drive.control_rate)
    t = np.asarray(t, dtype=float).reshape(-1)
    if t.size < 2 or not np.all(np.diff(t) > 0):
        raise ValueError("plan times t must be strictly increasing with at least two samples")
    plan = tuple(_as3(a, name, t.size) for a, name in ((H, "H"), (dH, "dH"), (ddH, "ddH")))
    stream = ruckig_stream(t, *plan, slider_limits(lim), rate)
    ts, hs, dhs, ddhs = stream.t, stream.H, stream.dH, stream.ddH
    check = recheck_stream(robot, ts, hs, dhs, ddhs, load=load, limits=lim, seed=seed,
                           check_thrust=check_thrust, angle_bounds=angle_bounds)
    violations = list(check.violations)
    dev = _deviation(robot, t, plan, ts, hs, check.q)
    if max_deviation is not None and dev.slider_max.max() > max_deviation:
        j = int(np.argmax(dev.slider_max))
        violations.append({
            "limit": "max_deviation", "sample": None, "time": None, "slider": j + 1,
            "value": float(dev.slider_max[j]), "bound": float(max_deviation),
            "excess": float(dev.slider_max[j] - max_deviation), "unit": "m",
            "count": int(stream.lagging)})
    if violations:
        raise VerificationError(
            "the smoothed setpoint stream violates "
            + "; ".join(_violation_text(v) for v in violations),
            violations=violations,
        )
    return Setpoints(ts, hs, dhs, ddhs, _cycle_jerk(ddhs, 1.0 / rate), check.F, check.thrust,
                     check.q, check.dq, check.ddq, dev, check.margins, rate, lim, load,
                     lagging=stream.lagging)


def write_setpoints(setpoints: Setpoints, path: str | Path) -> Path:
    """Write setpoints.csv atomically (header: :data:`SETPOINT_HEADER`, then extras)."""
    header, data = setpoints.to_table()
    return write_csv(path, header, data)


# ====================================================================== safe stop
@dataclass(frozen=True)
class StopProfiles:
    """Time-optimal jerk-limited stops to rest (v = a = 0) of independent sliders.

    Every array has the shape of the initial states (e.g. (N, 3)).

    Attributes
    ----------
    duration : numpy.ndarray
        Time to rest, s.
    displacement : numpy.ndarray
        Signed distance travelled until rest, m.
    low, high : numpy.ndarray
        Lowest and highest excursion relative to the start (low <= 0 <= high), m.
    """

    duration: np.ndarray
    displacement: np.ndarray
    low: np.ndarray
    high: np.ndarray


def _stop_phases(v0: np.ndarray, a0: np.ndarray, amax: float, jmax: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Durations (..., 3) and jerks (..., 3) of the three phases of the time-optimal stop."""
    a0 = np.clip(a0, -amax, amax)
    direction = np.where(v0 + a0 * np.abs(a0) / (2 * jmax) >= 0, 1.0, -1.0)
    v, a = direction * v0, direction * a0  # now braking means a negative acceleration
    peak = np.sqrt(np.maximum(jmax * v + 0.5 * a**2, 0.0))  # |a| at the braking peak
    limited = peak > amax
    t1 = np.where(limited, (a + amax) / jmax, (a + peak) / jmax)
    t2 = np.where(limited, (v + (a**2 - 2 * amax**2) / (2 * jmax)) / amax, 0.0)
    t3 = np.where(limited, amax / jmax, peak / jmax)
    tau = np.maximum(np.stack([t1, t2, t3], axis=-1), 0.0)
    jerk = direction[..., None] * np.array([-jmax, 0.0, jmax])
    return tau, jerk


def stop_profiles(v0: np.ndarray, a0: np.ndarray, acceleration: float, jerk: float
                  ) -> StopProfiles:
    """Closed-form time-optimal stops to rest from (v0, a0), vectorised.

    Parameters
    ----------
    v0 : numpy.ndarray
        Initial velocities, m/s.
    a0 : numpy.ndarray
        Initial accelerations, m/s^2 (|a0| <= acceleration).
    acceleration : float
        Largest |acceleration|, m/s^2.
    jerk : float
        Largest |jerk|, m/s^3.

    Returns
    -------
    StopProfiles
        Duration, displacement and excursions of every stop.

    Notes
    -----
    With v_r = v0 + a0 |a0| / (2 j) the velocity reached by ramping the acceleration straight
    to zero, the stop brakes against the sign of v_r: the jerk ramps the acceleration to the
    peak -sqrt(j v0 + a0^2 / 2) (in the braking frame), or to -a_max followed by a constant
    deceleration when that peak exceeds a_max, then back to zero. This is Ruckig's
    velocity-interface profile with target velocity and acceleration zero and no
    synchronisation; excursions come from the zeros of the velocity in each phase.
    """
    v0, a0 = np.broadcast_arrays(np.asarray(v0, float), np.asarray(a0, float))
    tau, jrk = _stop_phases(v0, a0, float(acceleration), float(jerk))
    p, v, a = np.zeros_like(v0), v0.astype(float), np.clip(a0, -acceleration, acceleration)
    low, high = np.zeros_like(p), np.zeros_like(p)
    for i in range(3):
        h, j = tau[..., i], jrk[..., i]
        for s in _velocity_zeros(v, a, j, h):
            ps = p + v * s + a * s**2 / 2 + j * s**3 / 6
            ok = np.isfinite(s)
            low = np.where(ok, np.minimum(low, ps), low)
            high = np.where(ok, np.maximum(high, ps), high)
        p, v, a = (p + v * h + a * h**2 / 2 + j * h**3 / 6, v + a * h + j * h**2 / 2, a + j * h)
        low, high = np.minimum(low, p), np.maximum(high, p)
    return StopProfiles(tau.sum(axis=-1), p, low, high)


def _velocity_zeros(v: np.ndarray, a: np.ndarray, j: np.ndarray, h: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The roots s in (0, h) of v + a s + j s^2 / 2 (NaN where there is none)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = a**2 - 2 * j * v
        root = np.sqrt(np.where(disc >= 0, disc, np.nan))
        quad = j != 0
        r1 = np.where(quad, (-a + root) / j, np.where(a != 0, -v / a, np.nan))
        r2 = np.where(quad, (-a - root) / j, np.nan)
    return tuple(np.where((r > 0) & (r < h), r, np.nan) for r in (r1, r2))


@dataclass(frozen=True)
class SafeStop:
    """A jerk-limited stop to rest computed by Ruckig (velocity interface).

    Attributes
    ----------
    t : numpy.ndarray, shape (M,)
        Times from the stop's start, s, at the control rate; the last sample is the end.
    H, dH, ddH : numpy.ndarray, shape (M, 3)
        Slider heights (m), velocities (m/s), accelerations (m/s^2).
    duration : float
        Time to rest of the slowest slider, s.
    durations : numpy.ndarray, shape (3,)
        Time to rest of each slider, s.
    distance : numpy.ndarray, shape (3,)
        Signed distance each slider travels until rest, m.
    low, high : numpy.ndarray, shape (3,)
        Lowest and highest height each slider reaches during the stop (between samples
        too, from the closed form of :func:`stop_profiles`), m.
    """

    t: np.ndarray
    H: np.ndarray
    dH: np.ndarray
    ddH: np.ndarray
    duration: float
    durations: np.ndarray
    distance: np.ndarray
    low: np.ndarray
    high: np.ndarray

    def within(self, limits: Limits) -> bool:
        """True when the stop stays within the stroke."""
        return bool((self.low >= limits.stroke_min).all()
                    and (self.high <= limits.stroke_max).all())


def safe_stop(H: np.ndarray, dH: np.ndarray, ddH: np.ndarray, limits: Limits,
              rate: float = 1000.0) -> SafeStop:
    """A time-optimal, jerk-limited stop to rest from one state, with Ruckig.

    Parameters
    ----------
    H, dH, ddH : array_like, shape (3,)
        Slider heights (m), velocities (m/s), accelerations (m/s^2) at the stop's start.
    limits : Limits
        Slider acceleration and jerk limits (the velocity limit does not enter a stop).
    rate : float
        Rate of the returned samples, Hz.

    Returns
    -------
    SafeStop
        The sampled stop, its duration, distance and excursions.

    Notes
    -----
    Ruckig's velocity interface with target velocity and acceleration zero and
    ``Synchronization.No``: each slider stops time-optimally on its own, which for a stop is
    also the shortest distance, so the stroke margin is the largest one can have. A
    synchronised stop would stretch the quicker sliders' stops and lengthen their paths.
    """
    lim = slider_limits(limits)
    inp = InputParameter(3)
    inp.control_interface = ControlInterface.Velocity
    inp.synchronization = Synchronization.No
    inp.current_position = np.asarray(H, float).tolist()
    inp.current_velocity = np.asarray(dH, float).tolist()
    inp.current_acceleration = np.clip(ddH, -lim.acceleration, lim.acceleration).tolist()
    inp.target_velocity, inp.target_acceleration = [0.0] * 3, [0.0] * 3
    inp.max_velocity = [lim.velocity] * 3
    inp.max_acceleration = [lim.acceleration] * 3
    inp.max_jerk = [lim.jerk] * 3
    traj = Trajectory(3)
    res = Ruckig(3).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise Prs3Error(f"Ruckig could not compute the safe stop: {res.name}")
    duration = float(traj.duration)
    n = int(math.ceil(duration * rate - 1e-9))
    times = np.append(np.arange(n) / rate, duration)
    states = np.array([np.concatenate(traj.at_time(float(x))[:3]) for x in times])
    h0 = np.asarray(H, float)
    # Excursions between the samples: the closed form's exact extrema (Ruckig's
    # position_extrema are not meaningful for the velocity interface).
    prof = stop_profiles(np.asarray(dH, float), np.asarray(inp.current_acceleration),
                         lim.acceleration, lim.jerk)
    return SafeStop(
        t=times, H=states[:, 0:3], dH=states[:, 3:6], ddH=states[:, 6:9], duration=duration,
        durations=np.asarray(traj.independent_min_durations, float),
        distance=states[-1, 0:3] - h0,
        low=np.minimum(h0 + prof.low, states[:, 0:3].min(axis=0)),
        high=np.maximum(h0 + prof.high, states[:, 0:3].max(axis=0)),
    )


@dataclass(frozen=True)
class SafeStopEnvelope:
    """The worst safe stop over a setpoint stream.

    Attributes
    ----------
    duration : float
        Longest time to rest, s.
    distance : float
        Longest distance a slider travels until rest, m.
    stroke_margin : float
        Smallest distance to the stroke ends reached during any stop, m.
    worst_duration_sample, worst_distance_sample, worst_margin_sample : int
        Stream samples where those occur.
    worst_duration_time, worst_distance_time, worst_margin_time : float
        Their times, s.
    check : SafeStop
        Ruckig's stop from the worst-distance sample (confirms the closed form).
    samples : int
        Number of stream states evaluated (every sample).
    """

    duration: float
    distance: float
    stroke_margin: float
    worst_duration_sample: int
    worst_distance_sample: int
    worst_margin_sample: int
    worst_duration_time: float
    worst_distance_time: float
    worst_margin_time: float
    check: SafeStop = field(repr=False)
    samples: int = 0

    def to_dict(self) -> dict[str, Any]:
        """The worst case for report.json (s, mm)."""
        return {
            "worst_stop_time_s": self.duration,
            "worst_stop_time_at_s": self.worst_duration_time,
            "worst_stop_distance_mm": 1e3 * self.distance,
            "worst_stop_distance_at_s": self.worst_distance_time,
            "smallest_stroke_margin_mm": 1e3 * self.stroke_margin,
            "smallest_stroke_margin_at_s": self.worst_margin_time,
            "ruckig_check_stop_time_s": self.check.duration,
            "ruckig_check_distance_mm": (1e3 * self.check.distance).tolist(),
            "samples_evaluated": self.samples,
            "method": "closed-form time-optimal stop per slider on every sample, confirmed"
                      " by Ruckig (velocity interface) at the worst-distance sample",
        }


def safe_stop_envelope(setpoints: Setpoints, limits: Limits | None = None) -> SafeStopEnvelope:
    """The worst-case safe stop over every sample of a stream.

    Parameters
    ----------
    setpoints : Setpoints
        The stream.
    limits : Limits, optional
        Limits (default the stream's).

    Returns
    -------
    SafeStopEnvelope
        Longest stop time and distance, smallest stroke margin, and Ruckig's stop from the
        worst-distance state.

    Raises
    ------
    VerificationError
        When a stop from some sample would leave the stroke, or Ruckig's stop disagrees with
        the closed form (by more than 1e-9 s or 1e-9 m).
    """
    lim = limits or setpoints.limits
    sl = slider_limits(lim)
    prof = stop_profiles(setpoints.dH, setpoints.ddH, sl.acceleration, sl.jerk)
    lo, hi = setpoints.H + prof.low, setpoints.H + prof.high
    margin = np.minimum(lo - lim.stroke_min, lim.stroke_max - hi).min(axis=1)
    dur, dist = prof.duration.max(axis=1), np.abs(prof.displacement).max(axis=1)
    i_t, i_d, i_m = int(np.argmax(dur)), int(np.argmax(dist)), int(np.argmin(margin))
    check = safe_stop(setpoints.H[i_d], setpoints.dH[i_d], setpoints.ddH[i_d], lim,
                      setpoints.rate)
    gap = max(abs(check.duration - prof.duration[i_d].max()),
              float(np.abs(check.distance - prof.displacement[i_d]).max()))
    if gap > 1e-9:
        raise VerificationError(
            f"safe stop at sample {i_d}: Ruckig and the closed form disagree by {gap:.3g}",
            violations=[{"limit": "safe_stop_consistency", "sample": i_d, "excess": gap}])
    if margin[i_m] < 0:
        raise VerificationError(
            f"safe stop from sample {i_m} (t = {setpoints.t[i_m]:.6g} s) leaves the stroke by"
            f" {-margin[i_m]:.4g} m",
            violations=[{"limit": "safe_stop_stroke", "sample": i_m,
                         "time": float(setpoints.t[i_m]), "excess": float(-margin[i_m])}])
    t = setpoints.t
    return SafeStopEnvelope(
        float(dur[i_t]), float(dist[i_d]), float(margin[i_m]), i_t, i_d, i_m,
        float(t[i_t]), float(t[i_d]), float(t[i_m]), check, int(t.size))
