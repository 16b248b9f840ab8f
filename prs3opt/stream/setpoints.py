"""Slider setpoints at the control rate: the Ruckig stream, re-checked, as one verified object.

:func:`smooth_setpoints` turns a dense slider trajectory (a plan, t and H, dH, ddH) into the
stream a slider servo consumes: the Ruckig stream (:mod:`prs3opt.stream.ruckig_stream`),
re-checked sample by sample (:func:`~prs3opt.stream.recheck.recheck_stream`), assembled
into :class:`Setpoints`, or :class:`~prs3opt.exceptions.VerificationError`: a violating
stream is never returned. :func:`write_setpoints` writes setpoints.csv.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from prs3opt.exceptions import VerificationError
from prs3opt.io import write_csv
from prs3opt.limits import Margin, margin_of
from prs3opt.stream.recheck import AngleBounds, cycle_jerk, recheck_stream
from prs3opt.stream.ruckig_stream import resample, ruckig_stream, slider_limits

if TYPE_CHECKING:
    from prs3opt.config import Limits
    from prs3opt.model.load import Load
    from prs3opt.model.robot import Robot

__all__ = ["SETPOINT_HEADER", "SETPOINT_UNITS", "Deviation", "Setpoints", "smooth_setpoints",
           "write_setpoints"]


SETPOINT_HEADER: tuple[str, ...] = (
    "t", "H1", "H2", "H3", "dH1", "dH2", "dH3", "ddH1", "ddH2", "ddH3",
    "F1", "F2", "F3", "z", "alpha", "beta",
)
_EXTRA_HEADER: tuple[str, ...] = ("dddH1", "dddH2", "dddH3", "u1", "u2", "u3")
#: The SI unit of every column of setpoints.csv (and of :meth:`Setpoints.to_dataframe`).
SETPOINT_UNITS: dict[str, str] = {
    "t": "s", **{f"H{i}": "m" for i in (1, 2, 3)}, **{f"dH{i}": "m/s" for i in (1, 2, 3)},
    **{f"ddH{i}": "m/s^2" for i in (1, 2, 3)}, **{f"F{i}": "N" for i in (1, 2, 3)},
    "z": "m", "alpha": "rad", "beta": "rad", **{f"dddH{i}": "m/s^3" for i in (1, 2, 3)},
    **{f"u{i}": "N" for i in (1, 2, 3)},
}


def _as3(a: Any, name: str, n: int) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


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
    margins : dict of str to Margin
        Smallest margin of every checked limit (none violated), by the limit's report
        name (:mod:`prs3opt.limits`).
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
    margins: dict[str, Margin]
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

    def to_dataframe(self) -> Any:
        """The stream as a :class:`pandas.DataFrame`: the columns of setpoints.csv
        (:meth:`to_table`) in SI units, with ``df.attrs["units"]`` mapping every column to
        its unit (:data:`SETPOINT_UNITS`) and ``df.attrs["rate_hz"]`` the control rate."""
        import pandas as pd

        header, data = self.to_table()
        df = pd.DataFrame(data, columns=header)
        df.attrs.update({"units": {h: SETPOINT_UNITS[h] for h in header},
                         "rate_hz": self.rate})
        return df

    def __repr__(self) -> str:
        """One line: samples, rate, duration, lag and peak force and thrust."""
        dev = 1e3 * float(self.deviation.slider_max.max())
        return (f"<Setpoints: {self.t.size} at {self.rate:g} Hz,"
                f" {float(self.t[-1] - self.t[0]):.2f} s, {self.lagging} lagging cycles,"
                f" largest deviation from the plan {dev:.3g} mm, peak force"
                f" {float(np.abs(self.F).max()):.1f} N, peak thrust"
                f" {float(np.abs(self.thrust).max()):.1f} N>")

    def summary(self) -> dict[str, Any]:
        """Samples, rate, duration, deviation and margins, for report.json."""
        return {
            "samples": int(self.t.size), "rate_hz": self.rate, "lagging_cycles": self.lagging,
            "duration_s": float(self.t[-1] - self.t[0]),
            "deviation": self.deviation.to_dict(),
            "margins": {k: m.to_dict() for k, m in self.margins.items()},
            "peak_force_N": float(np.abs(self.F).max()),
            "peak_thrust_N": float(np.abs(self.thrust).max()),
        }


def _deviation(robot: Robot, t_plan: np.ndarray, plan: tuple[np.ndarray, ...],
               ts: np.ndarray, H: np.ndarray, q: np.ndarray) -> tuple[Deviation, np.ndarray]:
    """The deviation summary and the slider deviations H_stream - H_plan (N, 3), m."""
    hp = resample(t_plan, *plan, ts)[0]
    qp = robot.forward_kinematics(hp, seed=q[0], mode="previous").q
    dh, dq = H - hp, q - qp
    return Deviation(
        slider_max=np.abs(dh).max(axis=0), slider_rms=_rms(dh),
        z_max=float(np.abs(dq[:, 0]).max()), z_rms=float(_rms(dq[:, 0])),
        angle_max=np.abs(dq[:, 1:]).max(axis=0), angle_rms=_rms(dq[:, 1:]),
        extra_time=float(max(ts[-1] - t_plan[-1], 0.0)),
    ), dh


def smooth_setpoints(robot: Robot, t: np.ndarray, H: np.ndarray, dH: np.ndarray,
                     ddH: np.ndarray, *, load: Load | None = None, limits: Limits | None = None,
                     rate: float | None = None, seed: np.ndarray | None = None,
                     check_thrust: bool = True, angle_bounds: AngleBounds | None = None,
                     max_deviation: float | None = None, ankle: Any = None) -> Setpoints:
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
    ankle : AnkleTrack, optional
        The patient's ankle centre and its target along the plan
        (:class:`~prs3opt.model.ankle.AnkleTrack`), for the ankle misalignment limit.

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
    >>> from prs3opt.stream import smooth_setpoints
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
                           check_thrust=check_thrust, angle_bounds=angle_bounds,
                           ankle=ankle)
    margins = dict(check.margins)
    dev, gap = _deviation(robot, t, plan, ts, hs, check.q)
    if max_deviation is not None:
        margins["max_deviation"] = margin_of("max_deviation", gap, max_deviation, ts)
    violations = [m for m in margins.values() if m.violated]
    if violations:
        lag = f" (the stream lags the plan in {stream.lagging} cycles)" if stream.lagging else ""
        raise VerificationError(
            "the smoothed setpoint stream violates "
            + "; ".join(m.describe() for m in violations) + lag,
            violations=[m.violation() for m in violations],
        )
    return Setpoints(ts, hs, dhs, ddhs, cycle_jerk(ddhs, 1.0 / rate), check.F, check.thrust,
                     check.q, check.dq, check.ddq, dev, margins, rate, lim, load,
                     lagging=stream.lagging)


def write_setpoints(setpoints: Setpoints, path: str | Path) -> Path:
    """Write setpoints.csv atomically (header: :data:`SETPOINT_HEADER`, then extras)."""
    header, data = setpoints.to_table()
    return write_csv(path, header, data)
