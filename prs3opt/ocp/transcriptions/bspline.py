"""A uniform cubic B-spline with a knot at every node (the default transcription).

Its trajectories are exactly those of multiple shooting
(:class:`~prs3opt.ocp.transcriptions.multiple_shooting.MultipleShootingJerk`: C2 piecewise
cubics with knots at the nodes, piecewise-constant jerk), with the control points as the only
variables and no continuity constraints.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from prs3opt.ocp.transcriptions.multiple_shooting import MultipleShootingJerk

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem

__all__ = ["BSplineJerk", "spline_states"]


def spline_states(c: Any, h: Any, n_int: int) -> tuple[Any, Any]:
    """Nodes (x, dx, ddx stacked) and per-interval jerk of a uniform cubic B-spline.

    ``c`` (n, N + 3) holds the control points (NumPy or CasADi); the spline's segment k
    uses c_k..c_k+3: at its start x = (c_k + 4 c_k+1 + c_k+2) / 6,
    dx = (c_k+2 - c_k) / (2 h), ddx = (c_k - 2 c_k+1 + c_k+2) / h^2, and its jerk is
    (c_k+3 - 3 c_k+2 + 3 c_k+1 - c_k) / h^3.
    """
    c0, c1, c2 = c[:, 0:n_int + 1], c[:, 1:n_int + 2], c[:, 2:n_int + 3]
    x = (c0 + 4 * c1 + c2) / 6
    v = (c2 - c0) / (2 * h)
    a = (c0 - 2 * c1 + c2) / h**2
    u = (c[:, 3:n_int + 3] - 3 * c[:, 2:n_int + 2] + 3 * c[:, 1:n_int + 1] - c[:, 0:n_int]) / h**3
    if isinstance(c, ca.MX):
        return ca.vertcat(x, v, a), u
    return np.vstack([x, v, a]), u


class BSplineJerk(MultipleShootingJerk):
    """A uniform cubic B-spline with a knot at every node.

    Its trajectories are exactly those of :class:`MultipleShootingJerk` (C2 piecewise
    cubics with knots at the nodes: piecewise-constant jerk), with control points as the
    only variables and no continuity constraints. Three equal control points at each end
    make the spline start and end at rest on the end pose (the reference's in ``track``,
    sigma = 0 and T_ref in the path modes), so the N - 3 interior control points per
    coordinate are free: n (N - 3) + 1 variables against 4 n N + 3 n + 1. The path
    constraints, objective and mode constraints are the same expressions, applied to the
    nodes and jerks the control points define.
    """

    name = "bspline"

    def _ends(self, problem: OcpProblem, ref: Any = None) -> tuple[Any, Any]:
        """The end control points (n,): the reference's end poses, or sigma's 0 and T_ref."""
        if problem.is_path_mode:
            return np.zeros(1), np.full(1, problem.reference.duration)
        if ref is not None:
            return ref[0:3, 0], ref[0:3, -1]
        q = problem.reference.evaluate(np.array([0.0, problem.reference.duration]))[0]
        return q[0], q[1]

    def main_size(self, problem: OcpProblem) -> int:  # noqa: D102
        n_int, n = self._sizes(problem)
        return n * (n_int - 3) + 1

    def _decision(self, problem: OcpProblem, opti: ca.Opti, ref: ca.MX, w: ca.MX) -> tuple:  # noqa: D102
        n_int, n = self._sizes(problem)
        start, end = (ca.DM(e) if isinstance(e, np.ndarray) else e
                      for e in self._ends(problem, ref))
        c = ca.horzcat(ca.repmat(start, 1, 3), ca.reshape(w[:-1], n, n_int - 3),
                       ca.repmat(end, 1, 3))
        duration = w[-1]
        h = self._step(problem, duration)
        nodes, jerk = spline_states(c, h, n_int)
        return nodes, jerk, duration, h

    def _boundary(self, problem: OcpProblem, opti: ca.Opti, x: ca.MX, v: ca.MX, a: ca.MX,
                  ref: ca.MX, duration: ca.MX, t_ref: float) -> None:
        # the ends hold by construction; the mode's constraints at the interior nodes
        self._mode_constraints(problem, opti, x, v[:, 1:-1], duration, t_ref)

    def _control_points(self, problem: OcpProblem, w: np.ndarray) -> np.ndarray:
        n_int, n = self._sizes(problem)
        start, end = self._ends(problem)
        inner = np.asarray(w, dtype=float).ravel()[:-1].reshape(n, n_int - 3, order="F")
        return np.hstack([np.repeat(np.reshape(start, (n, 1)), 3, axis=1), inner,
                          np.repeat(np.reshape(end, (n, 1)), 3, axis=1)])

    def unpack(self, problem: OcpProblem, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:  # noqa: D102
        n_int, _ = self._sizes(problem)
        w = np.asarray(w, dtype=float).ravel()[: self.main_size(problem)]
        duration = float(w[-1])
        h = (problem.reference.duration if problem.mode == "track" else duration) / n_int
        nodes, jerk = spline_states(self._control_points(problem, w), h, n_int)
        return nodes, jerk, duration

    def initial_guess(self, problem: OcpProblem, previous: Any = None) -> np.ndarray:
        """The interior control points whose x, dx, ddx at the nodes fit the
        multiple-shooting guess best in least squares (dx, ddx weighted by h, h^2)."""
        nodes, _jerk, duration = self.guess_states(problem, previous)
        n_int, n = self._sizes(problem)
        k = np.arange(n_int + 1)
        rows = np.zeros((3, n_int + 1, n_int + 3))
        for i, stencil in enumerate(([1 / 6, 4 / 6, 1 / 6], [-0.5, 0.0, 0.5], [1.0, -2.0, 1.0])):
            for j, value in enumerate(stencil):
                rows[i, k, k + j] = value
        rows = rows.reshape(3 * (n_int + 1), n_int + 3)
        h = (problem.reference.duration if problem.mode == "track" else duration) / n_int
        scale = (1.0, h, h**2)
        target = np.vstack([nodes[i * n:(i + 1) * n].T * scale[i] for i in range(3)])
        start, end = (np.reshape(e, (1, n)) for e in self._ends(problem))
        fixed = rows[:, :3].sum(axis=1, keepdims=True) * start + rows[:, -3:].sum(
            axis=1, keepdims=True) * end
        inner = np.linalg.lstsq(rows[:, 3:-3], target - fixed, rcond=None)[0]
        return np.concatenate([inner.T.ravel(order="F"), [duration]])
