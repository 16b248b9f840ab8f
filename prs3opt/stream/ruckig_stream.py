"""The Ruckig stream: a dense slider plan followed online, cycle by cycle, at the control rate.

:func:`ruckig_stream` runs Ruckig (community edition, position interface) online, cycle by
cycle at the control rate, with the plan's state one cycle ahead as the moving target and
``minimum_duration`` set to one cycle. Where the plan respects the slider velocity,
acceleration and jerk limits (:class:`SliderLimits`) Ruckig reaches the target in exactly one
cycle and the stream reproduces the plan (the setpoint is then the target itself, not
Ruckig's rounding of it); where it does not, the stream lags behind within the limits. The
plan between its samples is the quintic Hermite interpolant of :func:`resample`. When Ruckig
cannot make the stream, :class:`~prs3opt.exceptions.SetpointError` names the slider limit
that makes it fail (:func:`stream_failure`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from ruckig import (
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from prs3opt.exceptions import ConfigError, SetpointError
from prs3opt.limits import margin_of

if TYPE_CHECKING:
    from prs3opt.config import Limits

__all__ = [
    "RUCKIG_SCALE",
    "SETTLE_MAX",
    "SETTLE_TOLERANCE",
    "SliderLimits",
    "Stream",
    "slider_limits",
    "resample",
    "stream_failure",
    "ruckig_stream",
]


#: The slider limits Ruckig is given, relative to the true ones, so that its round-off (about
#: 1e-9 relative) can never put a sample beyond the true limit the re-check applies.
RUCKIG_SCALE = 1.0 - 1e-8

#: Largest time the stream may take after the plan's end to settle on its final state, s.
SETTLE_MAX = 5.0

#: Distance to the plan's final state below which the stream counts as settled (m, m/s,
#: m/s^2): Ruckig matches target positions to its precision of about 1e-8.
SETTLE_TOLERANCE = 1e-8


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
            raise _RuckigFailed(self.now, "Ruckig found no jerk-limited step (an error)") from exc
        if res not in (Result.Working, Result.Finished):
            raise _RuckigFailed(self.now, f"Ruckig found no jerk-limited step ({res.name})")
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
        """Advance one cycle from time ``now`` towards the plan; returns (p, v, a) (9,).

        When Ruckig reaches the target within the cycle, the new state is the target
        itself: Ruckig's profile ends there, and its round-off (up to about 1e-9 m) would
        otherwise accumulate cycle by cycle and make a later cycle's problem ill-posed.
        """
        dt = self.dt
        self.now = now
        if self._update(target, dt) > dt * (1 + 1e-9):
            self.lagging += 1
            self.tau, target = self.intercept()
            self._update(target, self.tau)
            out = self.out
            state = np.concatenate([out.new_position, out.new_velocity, out.new_acceleration])
            out.pass_to_input(self.inp)
            return state
        self.tau = 0.0
        inp = self.inp
        inp.current_position = target[0:3].tolist()
        inp.current_velocity = target[3:6].tolist()
        inp.current_acceleration = target[6:9].tolist()
        return np.array(target, dtype=float)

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


class _RuckigFailed(Exception):
    """Ruckig gave no trajectory at stream time ``time`` (s); :func:`ruckig_stream` turns it
    into a :class:`SetpointError` naming the limit."""

    def __init__(self, time: float, what: str) -> None:
        super().__init__(what)
        self.time, self.what = time, what


def stream_failure(t: np.ndarray, H: np.ndarray, dH: np.ndarray, ddH: np.ndarray,
                   limits: SliderLimits, rate: float, time: float, what: str
                   ) -> SetpointError:
    """The error of a stream Ruckig cannot make, naming the slider limit that makes it fail.

    The plan is resampled at the control rate (:func:`resample`) and its slider velocity,
    acceleration and per-cycle jerk are judged against the limits Ruckig is given
    (:func:`prs3opt.limits.margin_of`): the limit the plan passes furthest, relative to its
    bound, is the one the stream cannot follow (it lags and cannot catch the plan up). When
    the plan keeps every slider limit, the limit it comes closest to is named, as the one
    Ruckig was working against.

    Parameters
    ----------
    t, H, dH, ddH : numpy.ndarray
        The plan (s; (N, 3) m, m/s, m/s^2).
    limits : SliderLimits
        The slider limits of the stream.
    rate : float
        Control rate, Hz.
    time : float
        Stream time at which Ruckig failed, s.
    what : str
        What failed (Ruckig's result, or that the stream did not settle).

    Returns
    -------
    SetpointError
        One line, with ``violations`` holding the limit's record.
    """
    dt = 1.0 / float(rate)
    ts = t[0] + dt * np.arange(int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
    _p, v, a = resample(t, H, dH, ddH, ts)
    jerk = np.vstack([np.diff(a, axis=0) / dt, np.zeros((1, 3))])
    margins = [margin_of(key, x, bound, ts) for key, x, bound in (
        ("slider_velocity", v, limits.velocity), ("slider_acceleration", a, limits.acceleration),
        ("slider_jerk", jerk, limits.jerk))]
    worst = min(margins, key=lambda m: m.margin / abs(m.bound))
    if worst.violated:
        why = (f"the plan passes {worst.describe()}; the stream, held to the limit, lags and"
               f" cannot catch it up (a plan must keep limits.{worst.name})")
    else:
        why = (f"the plan keeps the slider limits, closest to {worst.name}"
               f" ({worst.value:.6g} against {worst.bound:.6g} {worst.unit} at"
               f" t = {worst.time:.4g} s)")
    return SetpointError(
        f"the setpoint stream could not be made: {what} at t = {time:.6g} s: {why}",
        violations=[{**worst.violation(), "stream_time": float(time)}])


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
    SetpointError
        When Ruckig reports an error, or the stream does not settle; the message names the
        slider limit that makes it fail (:func:`stream_failure`), in one line.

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
    try:
        for k in range(1, n_plan + settle):
            state = follower.step(t[0] + (k - 1) * dt, targets[k] if k < n_plan else final)
            rows.append(state)
            if k >= n_plan - 1 and at_rest and np.abs(state - final).max() <= SETTLE_TOLERANCE:
                break
        else:
            if at_rest and np.abs(rows[-1] - final).max() > SETTLE_TOLERANCE:
                raise _RuckigFailed(float(t[-1]) + SETTLE_MAX,
                                    f"the stream did not settle on the plan's final state"
                                    f" within {SETTLE_MAX:g} s after its end")
    except _RuckigFailed as exc:
        raise stream_failure(t, H, dH, ddH, limits, rate, exc.time, exc.what) from exc
    s = np.asarray(rows)
    ts = t[0] + dt * np.arange(s.shape[0])
    return Stream(ts, s[:, 0:3], s[:, 3:6], s[:, 6:9], follower.lagging)
