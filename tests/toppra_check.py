"""toppra (Pham & Pham's own library) on a run of an exercise's path, for checking
:mod:`prs3opt.reachability` (tests) and timing it against toppra (benchmarks/bench_topp.py).

The constraint coefficients come from the robot's numeric model (``Robot.evaluate`` of the
inverse dynamics and the slider derivatives along q(sigma)) with the patient's load vectors,
not from :func:`prs3opt.ocp.path_coefficients`; toppra's canonical linear constraints cannot
hold the ankle's damping (a term in sqrt(b)), so the problems checked here have none.
"""

from __future__ import annotations

import numpy as np
import toppra
from toppra.constraint import DiscretizationType, LinearConstraint
from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate
from toppra.interpolator import AbstractGeometricPath

__all__ = ["ReferencePath", "PathLimits", "toppra_duration"]


class ReferencePath(AbstractGeometricPath):
    """The reference's path between two reference times, s (exact derivatives)."""

    def __init__(self, reference, start: float, end: float) -> None:
        self.reference = reference
        self.interval = np.array([float(start), float(end)])

    def __call__(self, path_positions, order: int = 0) -> np.ndarray:  # noqa: D102
        s = np.atleast_1d(np.asarray(path_positions, dtype=float))
        out = self.reference.evaluate(s)[order]
        return out if np.ndim(path_positions) else out[0]

    @property
    def dof(self) -> int:  # noqa: D102
        return 3

    @property
    def path_interval(self) -> np.ndarray:  # noqa: D102
        return self.interval


class PathLimits(LinearConstraint):
    """Forces, slider velocity and acceleration, platform speed as one toppra constraint,
    interpolation discretisation (the limits at both ends of every grid interval)."""

    def __init__(self, problem) -> None:
        super().__init__()
        self.problem = problem
        self.set_discretization_type(DiscretizationType.Interpolation)
        self._format_string = "    prs3opt path limits\n"

    def compute_constraint_params(self, path, gridpoints):  # noqa: D102
        pb, robot, lim = self.problem, self.problem.robot, self.problem.limits
        s = np.asarray(gridpoints, dtype=float)
        q, p1, p2 = path(s, 0), path(s, 1), path(s, 2)
        zero = np.zeros_like(q)

        def force(dq, ddq):
            lv = pb.load.vectors(np.zeros(s.size), q, dq)
            return robot.evaluate("inverse_dynamics", q, dq, ddq, lv)[0]

        f0 = force(zero, zero)
        fa = force(zero, p1) - f0
        fb = force(p1, p2) - f0
        _h, dh, ddh, _j, omega = robot.evaluate("derivatives", q, p1, p2, zero)
        lo, hi = (np.asarray(x, dtype=float) for x in lim.force_bounds())
        acc = np.inf if lim.slider_acceleration is None else lim.slider_acceleration
        # w = (F, dH/dt-free acceleration rows): F = fa u + fb x + f0; ddH = dh u + ddh x
        a, b, c = np.hstack([fa, dh]), np.hstack([fb, ddh]), np.hstack([f0, zero])
        bounds_hi = np.concatenate([hi, np.full(3, acc)])
        bounds_lo = np.concatenate([lo, np.full(3, -acc)])
        keep_hi, keep_lo = np.isfinite(bounds_hi), np.isfinite(bounds_lo)
        # toppra's seidel solver fails (NaN) on rows of very different sizes, and on a row
        # with all-zero coefficients (the slider acceleration where q' and q'' vanish):
        # each component of w is scaled to coefficients of order one at every grid point,
        # which leaves the constraint F w <= g unchanged
        scale = np.maximum(np.abs(a), np.abs(b))
        scale = 1.0 / np.where(scale > 0, scale, 1.0)
        dead = (a == 0) & (b == 0)
        a, b, c = a * scale, np.where(dead, 1e-9, b * scale), c * scale
        eye = np.eye(6)
        big_f = np.broadcast_to(np.vstack([eye[keep_hi], -eye[keep_lo]]),
                                (s.size, int(keep_hi.sum() + keep_lo.sum()), 6)).copy()
        g = np.hstack([bounds_hi[keep_hi] * scale[:, keep_hi],
                       -bounds_lo[keep_lo] * scale[:, keep_lo]])
        xmax = np.full(s.size, 1e6)
        with np.errstate(divide="ignore"):
            if lim.slider_velocity is not None:
                xmax = np.minimum(xmax, lim.slider_velocity**2 / (dh**2).max(axis=1))
            if lim.platform_speed is not None:
                xmax = np.minimum(xmax, lim.platform_speed**2 / (omega**2).sum(axis=1))
        xbound = np.column_stack([np.zeros(s.size), xmax])
        a, b, c, big_f, g, _x, _u = canlinear_colloc_to_interpolate(
            a, b, c, big_f, g, None, None, s, identical=False)
        return a, b, c, big_f, g, None, xbound  # toppra's order: ..., ubound, xbound


def toppra_duration(problem, sigma: np.ndarray, sd_start: float = 0.0,
                    sd_end: float = 0.0) -> tuple[float, np.ndarray]:
    """toppra's time-optimal duration (s) and sd at the grid ``sigma`` of one run of the
    problem's path (seidel solver, interpolation discretisation)."""
    path = ReferencePath(problem.reference, sigma[0], sigma[-1])
    algo = toppra.algorithm.TOPPRA([PathLimits(problem)], path, gridpoints=sigma,
                                   solver_wrapper="seidel")
    _sdd, sd, _v = algo.compute_parameterization(sd_start, sd_end)
    if sd is None:
        raise RuntimeError("toppra found no parametrisation")
    return float(np.sum(2 * np.diff(sigma) / (sd[:-1] + sd[1:]))), sd
