"""Track mode: force and range-of-motion limits binding, per-slider limits, warm re-planning.

The limits are set from a first plan and the second is checked with the independent dense
verification (every limit on a 1 kHz grid) and against the reference it tracks.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import robot_without

from prs3opt.exercise import PlanningExercise
from prs3opt.plan import plan_exercise

#: The paper's circle with a fade so that it starts and ends at rest (sine on both axes).
CIRCLE = {"type": "circumduction", "center": [0.0, 0.0, 0.0], "semi_axes": [0.2, 0.2],
          "period": 2.0, "cycles": 1, "fade": 0.5}
FAST = {"slider_jerk": None, "slider_acceleration": None}


@pytest.fixture(scope="module")
def robot():
    return robot_without(*FAST)  # the exercises leave these limits out




def _exercise(reference: dict, limits: dict | None = None, patient: str | None = None,
              n: int = 80) -> PlanningExercise:
    return PlanningExercise.model_validate({
        "robot": "paper", "patient": patient, "mode": "track", "reference": reference,
        "limits": {**FAST, **(limits or {})}, "ocp": {"intervals": n}})


@pytest.fixture(scope="module")
def free(robot):
    return plan_exercise(_exercise(CIRCLE), robot=robot)


def _deviation(plan) -> float:
    d = plan.dense
    return float(np.abs(d.q - d.q_ref).max())


def test_free_track_follows_the_reference(free) -> None:
    assert _deviation(free) < 2e-3  # rad: only the start and end at rest cost anything
    assert free.duration == pytest.approx(free.problem.reference.duration)


def test_force_limit_binds_and_deviation_grows(robot, free) -> None:
    fmax = 0.97 * free.dense.F.max()
    tight = plan_exercise(_exercise(CIRCLE, {"force_max": fmax}), robot=robot,
                          warm_start=free)
    got = tight.dense.F.max()
    tol = tight.verification.margins["force_max_1"].tolerance
    assert got <= fmax + tol
    assert got >= fmax * (1 - 0.005)  # the limit is active
    assert _deviation(tight) > _deviation(free)


def test_asymmetric_per_slider_force_limits(robot, free) -> None:
    f = free.dense.F
    hi = [float(v) for v in f.max(axis=0) * np.array([0.99, 0.98, 1.05])]
    lo = [float(v) for v in f.min(axis=0) * np.array([0.9, 1.02, 0.9])]
    tight = plan_exercise(_exercise(CIRCLE, {"force_max": hi, "force_min": lo}), robot=robot,
                          warm_start=free)
    g = tight.dense.F
    for j in range(3):
        m_hi = tight.verification.margins[f"force_max_{j + 1}"]
        m_lo = tight.verification.margins[f"force_min_{j + 1}"]
        assert g[:, j].max() <= hi[j] + m_hi.tolerance
        assert g[:, j].min() >= lo[j] - m_lo.tolerance
    # slider 2's lower bound was raised above the free plan's minimum: it binds
    assert g[:, 1].min() == pytest.approx(lo[1], rel=5e-3)


def test_range_of_motion_binds(robot) -> None:
    """The default patient's eversion limit (15 deg x 0.8 = 0.209 rad, alpha < 0 for a right
    foot) cuts a circle of 0.3 rad: the plan stays inside and deviates where it must."""
    big = {**CIRCLE, "semi_axes": [0.3, 0.1]}
    plan = plan_exercise(_exercise(big, {"spherical_cone": None}, patient="default"),
                         robot=robot_without(*FAST, "spherical_cone"))
    (a_lo, a_hi), _ = plan.problem.rom
    alpha = plan.dense.q[:, 1]
    assert a_lo == pytest.approx(-0.8 * np.radians(15.0), abs=1e-6)  # file: 0.261799 rad
    tol = max(m.tolerance for k, m in plan.verification.margins.items() if "alpha" in k)
    assert tol < 1e-3  # the dense check's stated tolerance (0.2 % of the bound)
    assert alpha.min() >= a_lo - tol
    assert alpha.min() == pytest.approx(a_lo, abs=2e-3)  # it binds
    assert _deviation(plan) > 0.05


def test_warm_restart_agrees_with_a_cold_solve(robot, free) -> None:
    """Re-planning with a lowered limit from the earlier plan's primal and dual solution
    reaches the same plan as a cold start (it is not always fewer iterations: an interior
    point method gains little from a warm start when the active set changes)."""
    fmax = 0.98 * free.dense.F.max()
    cold = plan_exercise(_exercise(CIRCLE, {"force_max": fmax}), robot=robot)
    warm = plan_exercise(_exercise(CIRCLE, {"force_max": fmax}), robot=robot, warm_start=free)
    assert warm.solution.warm and not cold.solution.warm
    np.testing.assert_allclose(warm.dense.q, cold.dense.q, atol=1e-5)
    assert warm.solution.objective == pytest.approx(cold.solution.objective, rel=1e-6)
