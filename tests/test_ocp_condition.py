"""The condition-number limit as a path constraint of the track OCP.

The rows are checked against the condition number from numpy's SVD, and the plans with the
independent dense check (``verify``: the condition number on a 1 kHz grid from the robot's
numeric Jacobian). The tightened limit is set between the reference's value at its ends and
its peak, both measured here with numpy, so the diagnosis before the solve passes (the ends)
and the plan must deviate to keep the limit.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from conftest import robot_without

import prs3opt.ocp as ocp
from prs3opt.exceptions import InfeasiblePlan
from prs3opt.exercise import PlanningExercise
from prs3opt.limits import backed_off
from prs3opt.ocp import condition, screening
from prs3opt.plan import build_problem, plan_exercise

#: A tilt about the diagonal to alpha = beta = 0.25 rad and back, starting at rest at home.
TILT = {"type": "expression", "duration": 2.0, "alpha": "0.25*sin(pi*t/2)**2",
        "beta": "0.25*sin(pi*t/2)**2"}


@pytest.fixture(scope="module")
def robot():
    # without its cone and condition limits: the exercises set them (or leave them out)
    return robot_without("spherical_cone", "condition_max")




def _exercise(limits: dict | None = None, reference: dict | None = None, mode: str = "track",
              **ocp_options) -> PlanningExercise:
    # the spherical cone (0.8 rad) is passed near the peak tilt: dropped, so that only the
    # condition number can bind
    return PlanningExercise.model_validate({
        "robot": "paper", "mode": mode, "reference": reference or TILT,
        "limits": {"spherical_cone": None, "condition_max": 20.0, **(limits or {})},
        "ocp": {"intervals": 60, **ocp_options}})


def _svd_condition(robot, q: np.ndarray) -> np.ndarray:
    s = np.linalg.svd(robot.jacobian(q[:, 0], q[:, 1], q[:, 2]), compute_uv=False)
    return s[:, 0] / s[:, -1]


def _deviation(plan) -> float:
    return float(np.abs(plan.dense.q - plan.dense.q_ref).max())


@pytest.fixture(scope="module")
def c_max(robot) -> float:
    """A limit between the reference's condition number at its ends and its peak."""
    problem, _ = build_problem(_exercise(), robot=robot)
    ref = problem.reference
    cond = _svd_condition(robot, ref.evaluate(np.linspace(0.0, ref.duration, 2001))[0])
    ends = max(cond[0], cond[-1])
    assert cond.max() > ends + 2.0  # the reference tilts far enough to matter
    return float(ends + 0.65 * (cond.max() - ends))


@pytest.fixture(scope="module")
def free(robot):
    """The plan with the robot's limit (20): not binding."""
    return plan_exercise(_exercise(), robot=robot)


@pytest.fixture(scope="module")
def tight(robot, c_max):
    return plan_exercise(_exercise({"condition_max": c_max}), robot=robot)


def _same_plan(a, b, rel: float = 1e-6, atol: float = 1e-6) -> None:
    assert a.solution.objective == pytest.approx(b.solution.objective, rel=rel)
    assert np.max(np.abs(a.dense.q - b.dense.q)) < atol


# ---------------------------------------------------------------------- the rows
def test_rows_hold_for_some_t_exactly_when_the_condition_number_does(robot) -> None:
    problem, _ = build_problem(_exercise({"condition_max": 12.0}), robot=robot)
    rows = ocp.evaluators(problem)["condition_max"]  # the NLP's own rows(s, t, aux, limit)
    scale = condition.ConditionScale.of(robot)
    rng = np.random.default_rng(11)
    # home (two equal singular values) and random poses
    q = np.vstack([np.zeros(3), rng.uniform([-0.03, -0.35, -0.35], [0.03, 0.35, 0.35],
                                            size=(30, 3))])
    cond = _svd_condition(robot, q)
    taus = np.geomspace(1e-4, 1e4, 4001)
    grid = rows.map(taus.size)
    for qi, ci in zip(q, cond, strict=True):
        s = np.r_[qi, np.zeros(9)]
        for c in (ci * 1.001, ci * 1.05, 20.0):  # cond <= c: the guessed t satisfies all rows
            tau = condition.aux_guess(robot, qi[None, :], c, scale)
            assert float(np.min(np.asarray(rows(s, 0.0, tau, c)))) >= -1e-12
        for c in (ci / 1.001, ci / 1.05):  # cond > c: no t satisfies them all
            g = np.asarray(grid(np.repeat(s[:, None], taus.size, axis=1), 0.0, taus[None, :], c))
            assert (g.min(axis=0) < 0).all()


def test_rows_have_finite_derivatives_at_home(robot) -> None:
    # at home the two angle singular values are equal, where eigenvalues in closed form
    # have no derivative
    q, tau, c = ca.SX.sym("q", 3), ca.SX.sym("tau"), ca.SX.sym("c")
    g = condition.condition_rows(robot.function("kinematics")(q)[7], tau, c,
                                 condition.ConditionScale.of(robot))
    jac = ca.Function("drows", [q, tau, c], [ca.jacobian(g, ca.vertcat(q, tau))])
    tau0 = condition.aux_guess(robot, np.zeros((1, 3)), 20.0, condition.ConditionScale.of(robot))
    d = np.asarray(jac(np.zeros(3), tau0, 20.0))
    assert np.isfinite(d).all() and np.abs(d).max() > 0


# ---------------------------------------------------------------------- binding
def test_condition_limit_binds_and_deviation_grows(free, tight, c_max) -> None:
    assert free.dense.condition.max() > c_max * 1.05  # without the limit the plan passes it
    assert "condition_max" in tight.solution.blocks
    peak = float(tight.dense.condition.max())
    tol = tight.verification.margins["condition_max"].tolerance
    assert peak <= c_max + tol
    assert peak >= c_max * (1 - 0.005)  # the limit is active
    assert _deviation(tight) > 2 * _deviation(free)


def test_binding_plan_without_screening_is_the_same(robot, tight, c_max) -> None:
    full = plan_exercise(_exercise({"condition_max": c_max}, screening=False), robot=robot)
    assert set(full.solution.blocks) > set(tight.solution.blocks)
    _same_plan(full, tight)


def test_transcriptions_give_the_same_binding_plan(robot, tight, c_max) -> None:
    ms = plan_exercise(_exercise({"condition_max": c_max},
                                 transcription="multiple_shooting_jerk"), robot=robot)
    assert ms.solution.stats["transcription"] == "multiple_shooting_jerk"
    assert "condition_max" in ms.solution.blocks
    _same_plan(ms, tight)


# ---------------------------------------------------------------------- not binding
def test_default_limit_is_screened_out_with_its_true_margin(robot, free) -> None:
    report = free.report()
    assert "condition_max" not in report["constraint_blocks"]
    margin = report["screened_out"]["condition_max"]
    # the margin is the condition number's own at the nodes, (c - cond) / c, against the
    # OCP's bound: the limit 20 backed off
    c = backed_off("condition_max", 20.0, free.problem.backoff_of("condition_max"))
    assert c < 20.0
    nodes = free.solution.trajectory.sample(np.linspace(0.0, free.duration,
                                                        free.problem.options.intervals + 1))[0]
    assert margin == pytest.approx((c - _svd_condition(robot, nodes).max()) / c, rel=1e-9)
    assert margin > ocp.SCREEN_SOLUTION
    dropped = plan_exercise(_exercise({"condition_max": None}), robot=robot)
    assert "condition_max" not in dropped.solution.screened
    _same_plan(free, dropped, rel=1e-9, atol=1e-9)


# ---------------------------------------------------------------------- warm starts
def test_warm_start_across_a_change_of_the_block_set(robot, free, tight, c_max) -> None:
    warm = plan_exercise(_exercise({"condition_max": c_max}), robot=robot, warm_start=free)
    assert warm.solution.warm
    assert "condition_max" not in free.solution.blocks
    assert "condition_max" in warm.solution.blocks
    _same_plan(warm, tight)
    # and back: the limit dropped, re-planned from the plan that had the block
    back = plan_exercise(_exercise({"condition_max": None}), robot=robot, warm_start=tight)
    assert back.solution.warm and "condition_max" not in back.solution.blocks
    _same_plan(back, free)


def test_block_joining_after_a_solve_gets_its_variables(robot, tight, c_max,
                                                        monkeypatch) -> None:
    # nothing joins at the guess: the block joins after the first solve, and its auxiliary
    # variables are added to the solution to restart from
    monkeypatch.setattr(screening, "SCREEN_GUESS", -np.inf)
    late = plan_exercise(_exercise({"condition_max": c_max}), robot=robot)
    assert late.solution.rounds >= 2 and "condition_max" in late.solution.blocks
    _same_plan(late, tight)


# ---------------------------------------------------------------------- diagnosis
def test_track_diagnoses_the_condition_number_at_the_ends_only(robot, c_max) -> None:
    ramp = {"type": "ramp", "duration": 1.0, "to": [0.0, 0.25, 0.25]}
    with pytest.raises(InfeasiblePlan, match="condition_max: the Jacobian's condition number"
                       " would pass condition_max at t = 1.000 s") as err:
        plan_exercise(_exercise({"condition_max": c_max}, reference=ramp), robot=robot)
    assert err.value.limit == "condition_max"


def test_path_modes_diagnose_the_condition_number_along_the_reference(robot, c_max) -> None:
    with pytest.raises(InfeasiblePlan, match="condition_max") as err:
        plan_exercise(_exercise({"condition_max": c_max}, mode="shaped"), robot=robot)
    assert 0 < err.value.details["sample"] < 2000
    assert err.value.details["value"] > c_max
