"""Dense verification of a plan: every limit on a grid of at least 1 kHz.

The trajectory is sampled exactly as the transcription integrates it (the piecewise cubic of
:class:`~prs3opt.ocp.trajectories.PiecewiseCubic`, mapped through the reference's path in the
path modes), and every quantity is recomputed with the robot's numeric model
(:meth:`Robot.evaluate`), independently of the OCP's constraint functions.

Tolerance: a limit counts as violated when the value passes the bound by more than
``RELATIVE_TOLERANCE`` times the bound's magnitude plus a small absolute tolerance of the
quantity's unit (:data:`ABSOLUTE_TOLERANCE`). The OCP itself enforces its bounds with a
relative back-off of 1e-4 at nodes and interval midpoints, so a correct plan passes with room.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from prs3opt.exceptions import VerificationError

if TYPE_CHECKING:
    from prs3opt.config import Limits
    from prs3opt.ocp.problem import OcpProblem

__all__ = [
    "RELATIVE_TOLERANCE",
    "ABSOLUTE_TOLERANCE",
    "Margin",
    "DenseTrajectory",
    "Verification",
    "dense_grid",
    "sample_dense",
    "with_ankle",
    "verify",
]

#: Relative tolerance of the dense check (0.2 % of the bound's magnitude).
RELATIVE_TOLERANCE = 2e-3
#: Absolute tolerances by unit.
ABSOLUTE_TOLERANCE = {"N": 0.01, "m": 1e-6, "m/s": 1e-6, "m/s^2": 1e-5, "m/s^3": 1e-4,
                      "rad": 1e-6, "rad/s": 1e-6, "m^2": 1e-9, "": 1e-6}


@dataclass(frozen=True)
class Margin:
    """The smallest margin of one limit on the dense grid (positive: satisfied).

    Attributes
    ----------
    name : str
        The limit (``force_max``, ``slider_velocity``, ``range_of_motion_alpha_max``, ...).
    margin : float
        bound - value (upper bounds) or value - bound (lower bounds), in ``unit``.
    value, bound : float
        The value at the worst sample and the bound there.
    time : float
        Time of the worst sample, s.
    index : int
        Index of the worst sample on the dense grid.
    unit : str
        The unit of margin, value and bound.
    tolerance : float
        The allowed violation, in ``unit``.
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
        """True when the limit is passed by more than the tolerance."""
        return not self.margin >= -self.tolerance

    def to_dict(self) -> dict:
        """A JSON-ready dict."""
        return {"margin": self.margin, "value": self.value, "bound": self.bound,
                "time": self.time, "unit": self.unit, "tolerance": self.tolerance}


@dataclass(frozen=True)
class DenseTrajectory:
    """A plan sampled on the dense grid; (N,) or (N, 3) arrays, SI units."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    dddq: np.ndarray
    x: np.ndarray
    y: np.ndarray
    gamma: np.ndarray
    H: np.ndarray
    dH: np.ndarray
    ddH: np.ndarray
    dddH: np.ndarray
    omega: np.ndarray
    F: np.ndarray
    theta: np.ndarray
    cone: np.ndarray
    root_argument: np.ndarray
    condition: np.ndarray
    q_ref: np.ndarray
    progress: np.ndarray
    #: The patient's ankle centre in G, (N, 3), m (None without a patient;
    #: :func:`with_ankle`).
    ankle: np.ndarray | None = None
    #: The reference's height offset z_off at the reached progress, (N,), m: the ankle
    #: centre belongs at its home position raised by it.
    ankle_offset: np.ndarray | None = None


@dataclass(frozen=True)
class Verification:
    """The result of a dense check: the samples and every limit's margin."""

    dense: DenseTrajectory
    margins: dict[str, Margin] = field(default_factory=dict)

    @property
    def violations(self) -> list[Margin]:
        """The limits passed beyond their tolerance."""
        return [m for m in self.margins.values() if m.violated]

    @property
    def ok(self) -> bool:
        """True when no limit is violated beyond its tolerance."""
        return not self.violations


def dense_grid(duration: float, rate: float = 1000.0) -> np.ndarray:
    """Uniform times on [0, duration] at no less than ``rate`` Hz (both ends included), s."""
    if rate < 1000.0:
        raise ValueError(f"the dense grid needs at least 1 kHz, got {rate:g} Hz")
    n = int(np.ceil(duration * rate)) + 1
    return np.linspace(0.0, duration, max(n, 2))


def sample_dense(problem: OcpProblem, trajectory, rate: float = 1000.0) -> DenseTrajectory:
    """Sample a trajectory and recompute every model quantity on the dense grid."""
    robot = problem.robot
    t = dense_grid(trajectory.duration, rate)
    q, dq, ddq, dddq = trajectory.sample(t)
    progress = trajectory.progress(t)
    q_ref = problem.reference.evaluate(progress)[0]
    x, y, gamma, _h, theta, root, cone, jac = robot.evaluate("kinematics", q)
    h, dh, ddh, dddh, omega = robot.evaluate("derivatives", q, dq, ddq, dddq)
    n = t.size
    lv = np.asarray(problem.load.function().map(n)(t[None, :], q.T, dq.T)).T
    force = robot.evaluate("inverse_dynamics", q, dq, ddq, lv)[0]
    cond = robot.condition_number(jac.reshape(-1, 3, 3))
    return DenseTrajectory(t, q, dq, ddq, dddq, x[:, 0], y[:, 0], gamma[:, 0], h, dh, ddh, dddh,
                           omega, force, theta, cone, root, cond, q_ref, progress)


def with_ankle(problem: OcpProblem, d: DenseTrajectory) -> DenseTrajectory:
    """The dense samples with the patient's ankle centre A = p + R c (NumPy, from the sampled
    pose and parasitic motion, :func:`prs3opt.model.ankle.ankle_positions`) and the
    reference's height offset at the reached progress; unchanged without an ankle."""
    if problem.ankle is None:
        return d
    from prs3opt.model.ankle import ankle_positions

    ankle = ankle_positions(d.x, d.y, d.q, d.gamma, problem.ankle.centre)
    offset = np.asarray(problem.reference.height_offset(d.progress), dtype=float).reshape(-1)
    return dataclasses.replace(d, ankle=ankle, ankle_offset=offset)


def _ankle_margins(d: DenseTrajectory, problem: OcpProblem) -> list[Margin]:
    bound = problem.limits.ankle_misalignment_max
    if problem.ankle is None or bound is None or d.ankle is None:
        return []
    from prs3opt.model.ankle import misalignment_parts

    total = misalignment_parts(d.ankle, problem.ankle.targets(d.ankle_offset))[0]
    return [_margin("ankle_misalignment_max", total, bound, True, "m", d.t)]


def _margin(name: str, values: np.ndarray, bound: np.ndarray | float, upper: bool, unit: str,
            t: np.ndarray) -> Margin:
    values = np.asarray(values, dtype=float)
    bound_arr = np.broadcast_to(np.asarray(bound, dtype=float), values.shape)
    m = bound_arr - values if upper else values - bound_arr
    m = np.where(np.isnan(m), -np.inf, m)
    flat = int(np.argmin(m))
    idx = np.unravel_index(flat, m.shape)
    b = float(bound_arr[idx])
    tol = RELATIVE_TOLERANCE * abs(b) + ABSOLUTE_TOLERANCE[unit]
    return Margin(name, float(m[idx]), float(values[idx]), b, float(t[idx[0]]), int(idx[0]),
                  unit, tol)


def _force_margins(d: DenseTrajectory, limits: Limits) -> list[Margin]:
    lo, hi = (np.asarray(b) for b in limits.force_bounds())
    out = []
    for j in range(3):
        if np.isfinite(hi[j]):
            out.append(_margin(f"force_max_{j + 1}", d.F[:, j], hi[j], True, "N", d.t))
        if np.isfinite(lo[j]):
            out.append(_margin(f"force_min_{j + 1}", d.F[:, j], lo[j], False, "N", d.t))
    return out


def _steps(d: DenseTrajectory, lower: np.ndarray) -> np.ndarray:
    """|difference quotient| of ``lower`` over each step of the grid, at the step's first
    sample (the last sample gets 0), (N, 3).

    It is the mean of the next derivative over the step, so it never passes a bound that
    the derivative keeps; where ``lower`` jumps (e.g. the slider acceleration of a path-mode
    plan that crosses a jump of the reference's acceleration at speed), it does, although
    the derivative sampled on either side of the jump may be small.
    """
    q = np.abs(np.diff(lower, axis=0)) / np.diff(d.t)[:, None]
    return np.vstack([q, np.zeros((1, lower.shape[1]))])


def _rate_margins(d: DenseTrajectory, limits: Limits) -> list[Margin]:
    out = []
    for key, arr, lower, unit in (("slider_velocity", d.dH, d.H, "m/s"),
                                  ("slider_acceleration", d.ddH, d.dH, "m/s^2"),
                                  ("slider_jerk", d.dddH, d.ddH, "m/s^3")):
        bound = getattr(limits, key)
        if bound is not None:
            # the sampled derivative and the difference quotients of the one below it
            value = np.maximum(np.abs(arr), _steps(d, lower))
            out.append(_margin(key, value, bound, True, unit, d.t))
    if limits.platform_speed is not None:
        speed = np.linalg.norm(d.omega, axis=1)
        out.append(_margin("platform_speed", speed, limits.platform_speed, True, "rad/s", d.t))
    return out


def _workspace_margins(d: DenseTrajectory, limits: Limits) -> list[Margin]:
    out = [
        _margin("stroke_min", d.H, limits.stroke_min, False, "m", d.t),
        _margin("stroke_max", d.H, limits.stroke_max, True, "m", d.t),
        _margin("reachability", d.root_argument, 0.0, False, "m^2", d.t),
    ]
    if limits.link_angle_max is not None:
        out.append(_margin("link_angle_max", np.abs(d.theta), limits.link_angle_max, True, "rad",
                           d.t))
    if limits.spherical_cone is not None:
        out.append(_margin("spherical_cone", d.cone, limits.spherical_cone, True, "rad", d.t))
    if limits.condition_max is not None:
        out.append(_margin("condition_max", d.condition, limits.condition_max, True, "", d.t))
    return out


def _rom_margins(d: DenseTrajectory, rom) -> list[Margin]:
    if rom is None:
        return []
    out = []
    for col, name, (lo, hi) in ((1, "alpha", rom[0]), (2, "beta", rom[1])):
        out.append(_margin(f"range_of_motion_{name}_min", d.q[:, col], lo, False, "rad", d.t))
        out.append(_margin(f"range_of_motion_{name}_max", d.q[:, col], hi, True, "rad", d.t))
    return out


def _rest_margins(d: DenseTrajectory) -> list[Margin]:
    ends = np.abs(np.vstack([d.dq[[0, -1]], d.ddq[[0, -1]]]))
    return [_margin("rest_at_ends", ends.max(axis=1), 0.0, True, "", d.t[[0, -1, 0, -1]])]


def verify(problem: OcpProblem, trajectory, rate: float = 1000.0, *,
           raise_on_violation: bool = True) -> Verification:
    """Check every limit of a planned trajectory on a dense grid.

    Parameters
    ----------
    problem : OcpProblem
        The problem the trajectory was planned for (limits, range of motion, load).
    trajectory : JointTrajectory or PathTrajectory
        The plan, sampled as the transcription integrates it.
    rate : float
        Sampling rate, Hz (at least 1000).
    raise_on_violation : bool
        Raise VerificationError on a violation (default) or only report it.

    Returns
    -------
    Verification
        The dense samples and the smallest margin of every limit.

    Raises
    ------
    VerificationError
        When a limit is passed by more than its tolerance; the message names every
        violated limit with its value, bound, time and excess.
    """
    d = with_ankle(problem, sample_dense(problem, trajectory, rate))
    lim = problem.limits
    margins = (_force_margins(d, lim) + _rate_margins(d, lim) + _workspace_margins(d, lim)
               + _rom_margins(d, problem.rom) + _ankle_margins(d, problem)
               + _rest_margins(d))
    result = Verification(d, {m.name: m for m in margins})
    bad = result.violations
    if bad and raise_on_violation:
        parts = [f"{m.name} at t = {m.time:.4g} s: {m.value:.6g} {m.unit} against"
                 f" {m.bound:.6g} {m.unit}, beyond it by {-m.margin:.4g} {m.unit}"
                 f" (tolerance {m.tolerance:.3g})" for m in bad]
        raise VerificationError(
            f"the plan fails the dense check at {rate:g} Hz and is not exported: "
            + "; ".join(parts),
            violations=[{"limit": m.name, **m.to_dict()} for m in bad],
        )
    return result
