"""The stream re-check: every limit on every setpoint, from the stream itself.

:func:`recheck_stream` re-checks every sample of a setpoint stream, independently of the
plan it came from: the stroke (on the samples and between them with a rigorous jerk bound,
:func:`stroke_envelope`), the slider limits, forward kinematics of every setpoint, workspace
margins, the range of motion, the patient's ankle centre (from the forward-kinematics poses),
platform speed, the actuator forces from inverse dynamics with the patient load, and the
drive thrust. Each limit is judged as the plan's dense verification judges it: its key,
bound, sense and tolerance come from :mod:`prs3opt.limits` (:func:`~prs3opt.limits.margin_of`),
so that the stream and the plan agree on what a limit is, while the quantities are computed
independently, from the stream's own samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from prs3opt.drive import drive_thrust
from prs3opt.limits import AngleBounds, Margin, margin_of, nominal_bounds, slider_key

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
    margins : dict of str to Margin
        Smallest margin of every limit over the stream (positive: met), by the limit's
        report name (:mod:`prs3opt.limits`).
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    F: np.ndarray
    thrust: np.ndarray
    margins: dict[str, Margin]

    @property
    def violations(self) -> list[Margin]:
        """The limits passed by more than floating-point rounding."""
        return [m for m in self.margins.values() if m.violated]

    @property
    def ok(self) -> bool:
        """True when no limit is violated."""
        return not self.violations


def _kinematic_margins(t: np.ndarray, H: np.ndarray, dH: np.ndarray, ddH: np.ndarray,
                       dddH: np.ndarray, bounds: dict[str, Any], jerk: float,
                       dt: float) -> list[Margin]:
    lo, hi = stroke_envelope(H, dH, ddH, jerk, dt)
    out = [margin_of("stroke_min", H, bounds["stroke_min"], t),
           margin_of("stroke_max", H, bounds["stroke_max"], t),
           margin_of("stroke_min_between_samples", lo, bounds["stroke_min"], t),
           margin_of("stroke_max_between_samples", hi, bounds["stroke_max"], t)]
    for key, val in (("slider_velocity", dH), ("slider_acceleration", ddH),
                     ("slider_jerk", dddH)):
        if key in bounds:
            out.append(margin_of(key, val, bounds[key], t))
    return out


def _force_margins(t: np.ndarray, force: np.ndarray, bounds: dict[str, Any]) -> list[Margin]:
    out = []
    for j in range(3):
        for key in ("force_max", "force_min"):
            b = bounds.get(key, (np.inf,) * 3)[j]
            if np.isfinite(b):
                out.append(margin_of(slider_key(key, j + 1), force[:, j], b, t))
    return out


def _platform_motion(robot: Robot, q: np.ndarray, dH: np.ndarray, ddH: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dq = J^-1 dH and ddq = J^-1 (ddH - dJ dq); returns dq, ddq and omega (rad/s)."""
    jac = robot.jacobian(q[:, 0], q[:, 1], q[:, 2])
    dq = np.linalg.solve(jac, dH[:, :, None])[:, :, 0]
    zero = np.zeros_like(q)
    _h, _dh, ddh0, _dddh, omega = robot.tape("derivatives")(q, dq, zero, zero)
    ddq = np.linalg.solve(jac, (ddH - ddh0)[:, :, None])[:, :, 0]
    return dq, ddq, omega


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
    the range of motion; the patient's ankle centre's misalignment (with ``ankle``); the
    platform angular speed; the actuator forces; the drive thrust. The forces are the
    inverse dynamics at the forward-kinematics poses with dq = J^-1 dH and
    ddq = J^-1 (ddH - dJ dq), so they are exact for the stream, not for the plan.
    """
    lim = limits or robot.limits
    t = np.asarray(t, dtype=float).reshape(-1)
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    dddH = cycle_jerk(ddH, dt)
    bounds = nominal_bounds(lim, angle_bounds)
    margins = _kinematic_margins(t, H, dH, ddH, dddH, bounds, lim.slider_jerk or 0.0, dt)
    fk = robot.forward_kinematics(H, seed=seed, mode="previous")
    q = fk.q
    for key, v in robot.workspace_values(q).items():
        if key in bounds and key not in ("stroke_min", "stroke_max"):
            margins.append(margin_of(key, v, bounds[key], t))
    for col, axis in ((1, "alpha"), (2, "beta")):
        for end in ("min", "max"):
            key = f"range_of_motion_{axis}_{end}"
            if key in bounds:
                margins.append(margin_of(key, q[:, col], bounds[key], t))
    if ankle is not None and "ankle_misalignment_max" in bounds:
        from prs3opt.model.ankle import ankle_positions, misalignment_parts

        total = misalignment_parts(ankle_positions(fk.x, fk.y, q, fk.gamma, ankle.centre),
                                   ankle.targets(t))[0]
        margins.append(margin_of("ankle_misalignment_max", total,
                                 bounds["ankle_misalignment_max"], t))
    dq, ddq, omega = _platform_motion(robot, q, dH, ddH)
    if "platform_speed" in bounds:
        margins.append(margin_of("platform_speed", np.linalg.norm(omega, axis=1),
                                 bounds["platform_speed"], t))
    # the model's own tapes, not the compiled libraries the planner used (docs/model.md)
    lv = robot.load_vectors(load, q.shape[0], t, q, dq)
    force = robot.tape("inverse_dynamics")(q, dq, ddq, lv)[0]
    margins += _force_margins(t, force, bounds)
    drive = robot.config.drive
    thrust = drive_thrust(drive, force, dH, ddH)  # prs3opt.drive: F + m_r ddH + friction
    if check_thrust:
        margins.append(margin_of("drive_thrust", thrust, drive.force_limit, t))
    return StreamCheck(q, dq, ddq, force, thrust, {m.name: m for m in margins})


def cycle_jerk(ddH: np.ndarray, dt: float) -> np.ndarray:
    """The mean jerk of each cycle, (ddH[k+1] - ddH[k]) / dt (m/s^3, ``dt`` in s); the last
    sample holds 0."""
    out = np.zeros_like(ddH)
    out[:-1] = np.diff(ddH, axis=0) / dt
    return out
