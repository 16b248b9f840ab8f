"""The patient's ankle in the OCP: the misalignment rows, the track objective's term and the
pre-solve check of the path modes.

The ankle centre A(q) = p + R c (:mod:`prs3opt.model.ankle`) belongs at
T(t) = c + (0, 0, z_off(t)), z_off the reference's height offset. The limit
``ankle_misalignment_max`` bounds |A - T|:

- in ``track`` as one row per check point, |A(q) - T(t)|^2 <= m_b^2 (smooth), m_b the bound
  backed off as every limit's (:func:`prs3opt.limits.backed_off`, the problem's back-off for
  ``ankle_misalignment_max``, raised where the dense check or the stream finds it passed,
  :mod:`prs3opt.plan`), at the nodes and every eighth of an interval (the block
  ``ankle_misalignment_max`` of :mod:`prs3opt.ocp.rows`); the plan may leave the reference
  to meet it, by lowering the tilt (the horizontal part) or moving z (the vertical part);
- in the path modes the path is kept, so A(t) is the path's: it is checked along the whole
  reference before the solve (:func:`check_ankle`), and a path that needs more is refused
  with what it needs.

With ``pivot: ankle`` the track objective measures the deviation of the ankle centre from
the reference's ankle centre, |A(q) - A(q_ref)|, in place of the platform height's
(:func:`tracking_deviation`), so a plan that must leave the reference's tilt keeps the ankle
where the reference puts it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from prs3opt.exceptions import InfeasiblePlan
from prs3opt.model.ankle import ankle_function, ankle_positions, misalignment_parts

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem

__all__ = ["BLOCK", "misalignment_rows", "tracking_deviation", "reference_misalignment",
           "check_ankle"]

#: The name of the misalignment's block of rows (the limit's key).
BLOCK = "ankle_misalignment_max"


def misalignment_rows(problem: OcpProblem, q: Any, t: Any) -> Any:
    """|A(q) - T(t)|^2 (m^2) at one point of a joint-space motion (SX); 0 without an ankle.

    T(t) = c + (0, 0, z_off(t)) with z_off the reference's height offset at the time t: the
    rows depend on the reference, unlike the other blocks (they are not compiled)."""
    if problem.ankle is None:
        return 0 * q[0]
    c = ca.DM(np.asarray(problem.ankle.centre, dtype=float))
    target = c + ca.vertcat(0, 0, problem.reference.height_offset_expression(t))
    return ca.sumsqr(ankle_function(problem.robot)(q, c) - target)


def tracking_deviation(problem: OcpProblem, x: Any, q_ref: Any) -> Any | None:
    """|A(x) - A(q_ref)|^2 per node (1, n), m^2, for ``track`` with ``pivot: ankle``; None
    otherwise (the objective then measures the platform's height)."""
    if problem.ankle is None or problem.ankle.pivot != "ankle":
        return None
    n = x.shape[1]
    c = ca.repmat(ca.DM(np.asarray(problem.ankle.centre, dtype=float)), 1, n)
    f = ankle_function(problem.robot).map(n)
    return ca.sum1((f(x, c) - f(q_ref, c)) ** 2)


def _up(v: float) -> float:
    """``v`` rounded up to 4 significant digits (a suggested bound that holds)."""
    e = 10.0 ** (np.floor(np.log10(abs(v))) - 3) if v else 1.0
    return float(np.ceil(v / e) * e)


def reference_misalignment(problem: OcpProblem, t: np.ndarray, q: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The misalignment of poses of the reference (NumPy): (total, horizontal, vertical),
    (N,) each, m, at reference times t (s, (N,)) and poses q ((N, 3)), the ankle centre
    from the robot's parasitic motion there and its target from the reference's height
    offset (zeros without an ankle)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    if problem.ankle is None:
        return (np.zeros(t.size),) * 3
    k = problem.robot.inverse_kinematics(q[:, 0], q[:, 1], q[:, 2])
    ankle = ankle_positions(k.x, k.y, q, k.gamma, problem.ankle.centre)
    return misalignment_parts(ankle, problem.ankle.targets(problem.reference.height_offset(t)))


def check_ankle(problem: OcpProblem, t: np.ndarray, q: np.ndarray) -> None:
    """Refuse a reference whose ankle centre must pass ``ankle_misalignment_max``: along the
    whole path in the path modes (the path is kept), at the start and end poses in ``track``
    (where the plan rests).

    Parameters
    ----------
    t : numpy.ndarray, shape (N,)
        Reference times, s.
    q : numpy.ndarray, shape (N, 3)
        The reference's poses there.

    Raises
    ------
    InfeasiblePlan
        ``limit == "ankle_misalignment_max"``, naming where, by how much and what the path
        needs (``details["required"]``, m: the path's largest misalignment, and
        ``details["required_pivot_ankle"]``, its horizontal part, what ``pivot: ankle``
        would need).
    """
    bound = problem.limits.ankle_misalignment_max
    if problem.ankle is None or bound is None:
        return
    idx = np.arange(t.size) if problem.is_path_mode else np.array([0, t.size - 1])
    total, horizontal, vertical = reference_misalignment(problem, t[idx], q[idx])
    if not (total > bound).any():
        return
    w = int(np.argmax(total))
    i = int(idx[w])
    need, need_h = float(total[w]), float(horizontal.max())
    what = "path" if problem.is_path_mode else "exercise"
    where = "the path moves" if problem.is_path_mode else "the exercise rests with"
    pivot = ("" if problem.ankle.pivot == "ankle" else
             f"; with pivot: ankle (no vertical part) it would need {1e3 * need_h:.1f} mm")
    raise InfeasiblePlan(
        f"ankle_misalignment_max: {where} the patient's ankle centre up to {1e3 * need:.1f} mm"
        f" from its place ({1e3 * horizontal[w]:.1f} mm horizontally, {1e3 * vertical[w]:.1f}"
        f" mm vertically) at t = {t[i]:.3f} s, beyond the limit of"
        f" {1e3 * bound:.1f} mm by {1e3 * (need - bound):.2f} mm; this {what} needs"
        f" ankle_misalignment_max >= {1e3 * _up(need):.4g} mm{pivot}",
        limit="ankle_misalignment_max",
        details={"sample": i, "time": float(t[i]), "pose": q[i].tolist(), "value": need,
                 "bound": float(bound), "excess": need - float(bound), "required": need,
                 "required_pivot_ankle": need_h, "horizontal": float(horizontal[w]),
                 "vertical": float(vertical[w])},
    )
