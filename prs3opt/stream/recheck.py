"""The stream re-check: every limit on every setpoint, from the stream itself.

:func:`recheck_stream` re-checks every sample of a setpoint stream, independently of the
plan it came from: the stroke (on the samples and between them with a rigorous jerk bound,
:func:`stroke_envelope`), the slider limits, forward kinematics of every setpoint, workspace
margins, platform speed, the actuator forces from inverse dynamics with the patient load, and
the drive thrust, with the tolerances of the plan's dense verification (:mod:`prs3opt.verify`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from prs3opt.drive import drive_thrust
from prs3opt.verify import ABSOLUTE_TOLERANCE, RELATIVE_TOLERANCE

if TYPE_CHECKING:
    from prs3opt.config import Limits
    from prs3opt.model.ankle import AnkleTrack
    from prs3opt.model.load import Load
    from prs3opt.model.robot import Robot

__all__ = ["AngleBounds", "StreamCheck", "stroke_envelope", "recheck_stream", "cycle_jerk"]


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
                   angle_bounds: AngleBounds | None = None,
                   ankle: AnkleTrack | None = None) -> StreamCheck:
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
    ankle : AnkleTrack, optional
        The patient's ankle centre and its target along the plan: with a limit
        ``ankle_misalignment_max``, the ankle centre p + R c of every forward-kinematics pose
        is checked against it.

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
    dddH = cycle_jerk(ddH, dt)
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
    if ankle is not None and lim.ankle_misalignment_max is not None:
        from prs3opt.model.ankle import ankle_positions, misalignment_parts

        total = misalignment_parts(ankle_positions(fk.x, fk.y, q, fk.gamma, ankle.centre),
                                   ankle.targets(t))[0]
        _record(margins, violations, "ankle_misalignment_max",
                lim.ankle_misalignment_max - total, t, total, lim.ankle_misalignment_max, "m")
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


def cycle_jerk(ddH: np.ndarray, dt: float) -> np.ndarray:
    """The mean jerk of each cycle, (ddH[k+1] - ddH[k]) / dt (m/s^3, ``dt`` in s); the last
    sample holds 0."""
    out = np.zeros_like(ddH)
    out[:-1] = np.diff(ddH, axis=0) / dt
    return out
