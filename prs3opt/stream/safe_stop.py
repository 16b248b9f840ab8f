"""The safe stop: a jerk-limited stop to rest from any setpoint, and its worst case.

:func:`safe_stop` is a jerk-limited stop to rest through Ruckig's velocity interface, each
slider independently time-optimal; the envelope over a whole stream
(:func:`safe_stop_envelope`) uses the closed form of that profile (:func:`stop_profiles`),
which the tests prove equal to Ruckig.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization, Trajectory

from prs3opt.exceptions import SetpointError, VerificationError
from prs3opt.limits import Margin, margin_of
from prs3opt.stream.ruckig_stream import slider_limits

if TYPE_CHECKING:
    from prs3opt.config import Limits
    from prs3opt.stream.setpoints import Setpoints

__all__ = ["StopProfiles", "SafeStop", "SafeStopEnvelope", "stop_profiles", "safe_stop",
           "safe_stop_envelope"]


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
        state = ", ".join(f"{h:.6g} m at {v:.6g} m/s" for h, v in zip(
            inp.current_position, inp.current_velocity, strict=True))
        raise SetpointError(
            f"Ruckig could not compute the safe stop ({res.name}) from the sliders at {state}"
            f" within slider_acceleration = {lim.acceleration:g} m/s^2 and slider_jerk ="
            f" {lim.jerk:g} m/s^3")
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
    margins : dict of str to Margin
        ``safe_stop_stroke_min`` and ``safe_stop_stroke_max``: the lowest and highest height
        of any stop against the stroke (:mod:`prs3opt.limits`), at the sample it starts from.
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
    margins: dict[str, Margin] = field(default_factory=dict)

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
            "margins": {k: m.to_dict() for k, m in self.margins.items()},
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
        When a stop from some sample would leave the stroke (``safe_stop_stroke_min``,
        ``safe_stop_stroke_max``, judged as every limit, :func:`prs3opt.limits.margin_of`),
        or Ruckig's stop disagrees with the closed form (by more than 1e-9 s or 1e-9 m).
    """
    lim = limits or setpoints.limits
    sl = slider_limits(lim)
    prof = stop_profiles(setpoints.dH, setpoints.ddH, sl.acceleration, sl.jerk)
    lo, hi = setpoints.H + prof.low, setpoints.H + prof.high
    t = setpoints.t
    margins = {m.name: m for m in (margin_of("safe_stop_stroke_min", lo, lim.stroke_min, t),
                                   margin_of("safe_stop_stroke_max", hi, lim.stroke_max, t))}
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
    bad = [m for m in margins.values() if m.violated]
    if bad:
        raise VerificationError(
            "a safe stop would leave the stroke: " + "; ".join(
                f"{m.describe()} (the stop starting from sample {m.index})" for m in bad),
            violations=[m.violation() for m in bad])
    return SafeStopEnvelope(
        float(dur[i_t]), float(dist[i_d]), float(margin[i_m]), i_t, i_d, i_m,
        float(t[i_t]), float(t[i_d]), float(t[i_m]), check, int(t.size), margins)
