"""The two transcriptions and the screening of constraint blocks.

The B-spline and the multiple-shooting transcriptions span the same trajectories (C2
piecewise cubics with knots at the nodes), so with the same objective and limits they must
find the same plan; the B-spline's nodes must satisfy the exact flow of the triple
integrator that multiple shooting imposes as constraints; and a solve that leaves blocks
out of the NLP must find the plan of the solve that keeps them all.
"""

from __future__ import annotations

import numpy as np
import pytest

import prs3opt.ocp as ocp
from prs3opt.config import load_robot_config
from prs3opt.exercise import PlanningExercise
from prs3opt.model.robot import load_robot
from prs3opt.ocp import screening
from prs3opt.plan import build_problem, plan_exercise

CIRCLE = {"type": "expression", "duration": 2.0, "alpha": "0.1*sin(pi*t)",
          "beta": "0.1*cos(pi*t) - 0.1"}


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


def _exercise(mode: str, limits: dict | None = None, **ocp_options) -> PlanningExercise:
    return PlanningExercise.model_validate({
        "robot": "paper", "patient": "default", "mode": mode, "reference": CIRCLE,
        "limits": limits or {}, "ocp": {"intervals": 60, **ocp_options}})


@pytest.fixture(scope="module")
def peak(robot) -> float:
    return float(plan_exercise(_exercise("track"), robot=robot).dense.F.max())


def _dense_q(plan) -> np.ndarray:
    return plan.dense.q


def test_bspline_nodes_follow_the_exact_flow(robot) -> None:
    problem, _ = build_problem(_exercise("track"), robot=robot)
    tr = ocp.BSplineJerk()
    rng = np.random.default_rng(3)
    w = tr.initial_guess(problem) + 1e-3 * rng.standard_normal(tr.initial_guess(problem).size)
    nodes, jerk, _ = tr.unpack(problem, w)
    h = problem.reference.duration / problem.options.intervals
    x, v, a = nodes[:3], nodes[3:6], nodes[6:]
    flow = ocp.flow(x[:, :-1], v[:, :-1], a[:, :-1], jerk, h)
    for got, want in zip(flow, (x[:, 1:], v[:, 1:], a[:, 1:]), strict=True):
        assert np.max(np.abs(got - want)) <= 1e-9 * (1 + np.max(np.abs(want)))
    # at rest on the reference's end poses by construction
    q_ends = problem.reference.evaluate(np.array([0.0, problem.reference.duration]))[0]
    assert np.allclose(x[:, [0, -1]].T, q_ends, atol=1e-12)
    assert np.allclose(v[:, [0, -1]], 0.0, atol=1e-12)
    assert np.allclose(a[:, [0, -1]], 0.0, atol=1e-12)


@pytest.mark.parametrize("mode", ["track", "shaped"])
def test_transcriptions_find_the_same_plan(robot, peak, mode) -> None:
    limits = {"force_max": 0.98 * peak} if mode == "track" else {}
    plans = [plan_exercise(_exercise(mode, limits, transcription=name), robot=robot)
             for name in ("bspline", "multiple_shooting_jerk")]
    a, b = plans
    assert a.solution.objective == pytest.approx(b.solution.objective, rel=1e-5)
    assert a.duration == pytest.approx(b.duration, rel=1e-5)
    t = np.linspace(0.0, a.duration, 400)
    qa = a.solution.trajectory.sample(t)[0]
    qb = b.solution.trajectory.sample(t)[0]
    assert np.max(np.abs(qa - qb)) < 1e-5


def test_screening_finds_the_plan_of_the_full_nlp(robot, peak) -> None:
    limits = {"force_max": 0.98 * peak}
    full = plan_exercise(_exercise("track", limits, screening=False), robot=robot)
    screened = plan_exercise(_exercise("track", limits), robot=robot)
    assert set(full.solution.blocks) > set(screened.solution.blocks)
    assert "force" in screened.solution.blocks
    for name, margin in screened.solution.screened.items():
        assert name not in screened.solution.blocks
        assert margin >= ocp.SCREEN_SOLUTION
    assert screened.solution.objective == pytest.approx(full.solution.objective, rel=1e-6)
    assert np.max(np.abs(_dense_q(screened) - _dense_q(full))) < 1e-6
    report = screened.report()
    assert report["constraint_blocks"] == list(screened.solution.blocks)
    assert set(report["screened_out"]) == set(screened.solution.screened)
    assert report["transcription"] == "bspline"


def test_a_block_left_out_joins_when_its_limit_comes_near(robot, peak, monkeypatch) -> None:
    # nothing joins at the guess: the first NLP has no path constraint at all, the force
    # block must join after the first solve, and the plan must equal the full NLP's
    monkeypatch.setattr(screening, "SCREEN_GUESS", -np.inf)
    ocp.clear_cache()
    limits = {"force_max": 0.98 * peak}
    plan = plan_exercise(_exercise("track", limits), robot=robot)
    assert plan.solution.rounds >= 2
    assert "force" in plan.solution.blocks
    assert plan.dense.F.max() <= 0.98 * peak * (1 + 2e-3)
    monkeypatch.undo()
    ocp.clear_cache()
    full = plan_exercise(_exercise("track", limits, screening=False), robot=robot)
    assert plan.solution.objective == pytest.approx(full.solution.objective, rel=1e-6)


def test_time_optimal_with_every_limit_passes_the_dense_check(robot) -> None:
    # the paper's circle with the robot's limits, jerk and acceleration included: the
    # limits bind over stretches of the path, where check points at the interval quarters
    # keep the rows from bulging past them between check points
    ex = PlanningExercise.model_validate({
        "robot": "paper", "mode": "time_optimal",
        "reference": {"type": "expression", "duration": 4.0, "alpha": "0.2*sin(pi*t)",
                      "beta": "0.2*cos(pi*t)"}})
    plan = plan_exercise(ex, robot=robot)
    assert plan.duration < 4.0
    assert plan.verification.ok


@pytest.mark.parametrize("transcription", ["bspline", "multiple_shooting_jerk"])
def test_assembled_constraint_jacobian_matches_casadis(peak, transcription) -> None:
    import casadi as ca

    # the paper robot without its condition limit (an exercise may only tighten it)
    cfg = load_robot_config("paper")
    robot = load_robot(cfg.model_copy(update={
        "limits": cfg.limits.model_copy(update={"condition_max": None})}))

    # every block of track mode (screening off), the condition number dropped: all affine
    ex = _exercise("track", {"force_max": 0.97 * peak, "condition_max": None},
                   transcription=transcription, screening=False)
    problem, _ = build_problem(ex, robot=robot)
    tr = ocp.transcription_for(problem)
    blocks = ocp.blocks_in_force(problem)
    built, _ = ocp.built_nlp(problem, tr, blocks)
    assert built.jac_g is not None
    x, g = built.nlp["x"], built.nlp["g"]
    auto = ca.Function("auto", [x, built.nlp["p"]], [g, ca.jacobian(g, x)])
    p = tr.parameters(problem, blocks)
    rng = np.random.default_rng(7)
    w0 = tr.initial_guess(problem)
    for _ in range(3):
        w = w0 + 1e-3 * rng.standard_normal(w0.size)
        g_a, j_a = (np.asarray(ca.DM(v).full()) for v in auto(w, p))
        g_b, j_b = (np.asarray(ca.DM(v).full()) for v in built.jac_g(w, p))
        np.testing.assert_allclose(g_b, g_a, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(j_b, j_a, rtol=1e-10, atol=1e-8 * np.abs(j_a).max())
    # with the condition number (auxiliary variables) CasADi's own Jacobian is kept
    with_cond, _ = build_problem(_exercise("track", {"condition_max": 30.0},
                                           screening=False), robot=robot)
    built_c, _ = ocp.built_nlp(with_cond, ocp.transcription_for(with_cond),
                            ocp.blocks_in_force(with_cond))
    assert built_c.jac_g is None
