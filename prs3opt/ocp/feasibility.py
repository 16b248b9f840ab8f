"""The pre-solve diagnosis: limits a reference cannot meet, named before the optimiser runs.

:func:`check_feasibility` samples the reference and raises
:class:`~prs3opt.exceptions.InfeasiblePlan` naming the limit, the sample, its time and pose,
the value and by how much, where no plan could pass: an unreachable pose, a pose outside the
patient's range of motion, or static forces beyond the force limits.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from prs3opt.exceptions import InfeasiblePlan
from prs3opt.ocp.ankle import check_ankle
from prs3opt.ocp.problem import load_function

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem

__all__ = ["check_feasibility"]


_WORKSPACE_NAMES = {
    "reachability": ("reachability", "the link cannot reach the platform joint", "m^2"),
    "stroke_min": ("stroke_min", "a slider would go below stroke_min", "m"),
    "stroke_max": ("stroke_max", "a slider would go above stroke_max", "m"),
    "link_angle_max": ("link_angle_max", "a link angle would pass link_angle_max", "rad"),
    "spherical_cone": ("spherical_cone", "a spherical joint would pass its cone", "rad"),
    "condition_max": ("condition_max", "the Jacobian's condition number would pass"
                      " condition_max", ""),
}


def _pose(q: np.ndarray) -> str:
    return f"z = {q[0]:.4g} m, alpha = {q[1]:.4g} rad, beta = {q[2]:.4g} rad"


def _raise_at(limit: str, what: str, t: np.ndarray, q: np.ndarray, i: int, value: float,
              bound: float, excess: float, unit: str) -> None:
    raise InfeasiblePlan(
        f"{limit}: {what} at reference sample {i} (t = {t[i]:.4g} s, {_pose(q[i])}):"
        f" {value:.6g} against the limit {bound:.6g}, by {excess:.4g} {unit}".rstrip(),
        limit=limit,
        details={"sample": i, "time": float(t[i]), "pose": q[i].tolist(), "value": value,
                 "bound": bound, "excess": excess},
    )


def check_feasibility(problem: OcpProblem, rate: float = 1000.0) -> None:
    """Diagnose infeasibility before the optimiser runs.

    Along the reference, sampled at ``rate`` Hz: every pose must be reachable within the
    workspace limits (in ``track`` the condition number at the start and end poses only:
    between them the plan may deviate, and the NLP bounds it); for ``time_optimal`` and
    ``shaped`` (the path is kept) every pose must lie in the patient's range of motion,
    and for ``track`` the start and end poses must; and the static forces (gravity, the
    patient load and the ankle's stiffness, at rest) must lie within the force limits: at
    every pose for the path modes, because a plan that keeps the path must be able to stop
    and hold anywhere on it, and at the start and end poses for ``track`` (where the plan
    rests; between them it may deviate).

    Raises
    ------
    InfeasiblePlan
        Naming the limit, the sample, its time and pose, the value and by how much.
    """
    ref = problem.reference
    n = max(int(np.ceil(ref.duration * rate)) + 1, 2)
    t = np.linspace(0.0, ref.duration, n)
    q = ref.evaluate(t)[0]
    _check_workspace(problem, t, q)
    _check_rom(problem, t, q)
    check_ankle(problem, t, q)
    ends = slice(None) if problem.is_path_mode else [0, -1]
    _check_static_forces(problem, t[ends], q[ends])


def _check_workspace(problem: OcpProblem, t: np.ndarray, q: np.ndarray) -> None:
    margins = problem.robot.workspace_margins(q, problem.limits)
    if not problem.is_path_mode and "condition_max" in margins:
        ends = np.full(q.shape[0], np.inf)
        ends[[0, -1]] = margins["condition_max"][[0, -1]]
        margins["condition_max"] = ends
    for key, m in margins.items():
        bad = np.flatnonzero(~(m >= 0))
        if bad.size:
            i = int(bad[0])
            limit, what, unit = _WORKSPACE_NAMES[key]
            bound = 0.0 if key == "reachability" else float(getattr(problem.limits, key))
            value = bound - float(m[i]) if key != "reachability" else float(m[i])
            if key == "stroke_min":
                value = bound + float(m[i])
            _raise_at(limit, what, t, q, i, value, bound, -float(m[i]), unit)


def _check_rom(problem: OcpProblem, t: np.ndarray, q: np.ndarray) -> None:
    if problem.rom is None:
        return
    idx = np.arange(q.shape[0]) if problem.is_path_mode else np.array([0, q.shape[0] - 1])
    for col, name, (lo, hi) in ((1, "alpha", problem.rom[0]), (2, "beta", problem.rom[1])):
        v = q[idx, col]
        for bound, excess in ((lo, lo - v), (hi, v - hi)):
            bad = np.flatnonzero(excess > 1e-9)
            if bad.size:
                i = int(idx[bad[0]])
                where = "the path leaves" if problem.is_path_mode else "the reference ends outside"
                _raise_at("range_of_motion", f"{where} the patient's range of motion ({name})",
                          t, q, i, float(q[i, col]), float(bound), float(excess[bad[0]]), "rad")


def _check_static_forces(problem: OcpProblem, t: np.ndarray, q: np.ndarray) -> None:
    lo, hi = (np.asarray(b) for b in problem.limits.force_bounds())
    zeros = np.zeros_like(q)
    lv = np.asarray(load_function(problem).map(q.shape[0])(t[None, :], q.T, zeros.T)).T
    force = problem.robot.evaluate("inverse_dynamics", q, zeros, zeros, lv)[0]
    for name, excess, bound in (("force_max", force - hi, hi), ("force_min", lo - force, lo)):
        bad = np.argwhere(excess > 0)
        if bad.size:
            i, j = (int(v) for v in bad[0])
            raise InfeasiblePlan(
                f"{name}: holding the pose at reference sample {i} (t = {t[i]:.4g} s,"
                f" {_pose(q[i])}) needs {force[i, j]:.5g} N on slider {j + 1} against gravity"
                f" and the patient load alone, beyond {name} = {bound[j]:.5g} N by"
                f" {excess[i, j]:.4g} N",
                limit=name,
                details={"sample": i, "time": float(t[i]), "pose": q[i].tolist(), "slider": j + 1,
                         "value": float(force[i, j]), "bound": float(bound[j]),
                         "excess": float(excess[i, j])},
            )
