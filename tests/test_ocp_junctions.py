"""Junctions of the path (where the reference's pieces meet) in the B-spline path modes.

The junctions expected come from the exercise's own numbers; the rows are compared with the
chain rule evaluated in NumPy next to the junction; the plans are judged by the independent
dense check.
"""

from __future__ import annotations

import numpy as np
import pytest

import prs3opt.plan as plan_module
from prs3opt import ocp, schedule
from prs3opt.exceptions import VerificationError
from prs3opt.exercise import PlanningExercise
from prs3opt.model.robot import load_robot
from prs3opt.ocp import PathTrajectory, PiecewiseCubic, solve
from prs3opt.ocp.transcriptions.junctions import crossing, junction_rows, junctions_of
from prs3opt.plan import build_problem, plan_exercise
from prs3opt.verify import verify

UP = {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.1]}
DOWN = {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}
#: A sine that starts at its peak: zero velocity, but q'' jumps from 0 where a rest ends.
PEAK = {"type": "sine", "center": [0.0, 0.0, 0.0], "amplitude": [0.0, 0.0, 0.1],
        "period": 2.0, "cycles": 1, "phase": float(np.pi / 2)}


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


def _exercise(reference: dict, rest: dict | None = None, mode: str = "time_optimal",
              intervals: int = 40) -> PlanningExercise:
    return PlanningExercise.model_validate({
        "robot": "paper", "mode": mode, "reference": reference, "rest": rest or {},
        "ocp": {"intervals": intervals}})


def test_junctions_follow_the_exercise(robot) -> None:
    # rest 0.5 s, ramp 1 s, sine with 0.5 s fades over 2 periods of 2 s, rest 0.25 s
    sine = {"type": "sine", "center": [0.0, 0.0, 0.1], "amplitude": [0.0, 0.0, 0.2],
            "period": 2.0, "cycles": 2, "fade": 0.5}
    ex = _exercise({"type": "sequence", "parts": [UP, sine]}, {"start": 0.5, "end": 0.25})
    got = junctions_of(ex.build_reference())
    # every junction is C2 (minimum-jerk ramp and fades), the jerk jumps at each
    assert [j.sigma for j in got] == pytest.approx([0.5, 1.5, 2.0, 5.0, 5.5])
    assert not any(j.stop for j in got)
    assert all(j.jerk_jump for j in got)
    # the sine at its peak after a rest: q'' jumps there
    peak = junctions_of(_exercise(PEAK, {"start": 0.5}).build_reference())
    assert [(j.sigma, j.stop) for j in peak] == [(pytest.approx(0.5), True)]


def test_crossing_matches_a_fine_sampling() -> None:
    rng = np.random.default_rng(3)
    n, h = 12, 0.1
    jerk = rng.uniform(-5.0, 5.0, size=(1, n))
    x = np.zeros((n + 1, 3))
    x[0] = (0.0, 1.0, 0.0)
    for k in range(n):
        p, v, a = x[k]
        u = jerk[0, k]
        x[k + 1] = (p + h * v + h**2 / 2 * a + h**3 / 6 * u, v + h * a + h**2 / 2 * u,
                    a + h * u)
    cubic = PiecewiseCubic(n * h, x, jerk.T)
    t = np.linspace(0.0, n * h, 200001)
    s = cubic.sample(t)[0][:, 0]
    assert np.all(np.diff(s) > 0)  # sigma increasing: one crossing per value
    for target in rng.uniform(s[1], s[-2], size=8):
        k, u = crossing(x.T, jerk, h, float(target))
        assert (k + u) * h == pytest.approx(np.interp(target, s, t), abs=1e-5)


def test_junction_rows_are_the_one_sided_jerks(robot) -> None:
    problem, _ = build_problem(_exercise({"type": "sequence", "parts": [UP, DOWN]}),
                               robot=robot)
    (junction,) = junctions_of(problem.reference)
    assert junction.sigma == pytest.approx(1.0) and junction.jerk_jump
    rates = np.array([1.7, -0.8, 3.0])  # sd, sdd, sddd
    rows = np.asarray(junction_rows(problem, junction)(rates, 0.0)).ravel()
    sd, sdd, sddd = rates
    for side, d in ((rows[:3], -1e-7), (rows[3:], 1e-7)):
        q, q1, q2, q3 = problem.reference.evaluate(np.array([junction.sigma + d]))
        dddh = problem.robot.evaluate("derivatives", q, q1 * sd, q2 * sd**2 + q1 * sdd,
                                      q3 * sd**3 + 3 * q2 * sd * sdd + q1 * sddd)[3]
        np.testing.assert_allclose(side, dddh[0], rtol=1e-5, atol=1e-9)
    assert np.abs(rows[:3] - rows[3:]).max() > 1.0  # the jerk does jump there


def test_time_optimal_checks_the_jerk_where_two_ramps_meet(robot, monkeypatch) -> None:
    """The OCP of a run (the path grid's fallback, schedule.PATH_GRID off)."""
    ex = _exercise({"type": "sequence", "parts": [UP, DOWN]})
    monkeypatch.setattr(schedule, "PATH_GRID", False)
    # without refinement sigma passes the junction too fast: the jerk jumps past its limit
    # (with one solve: no back-off round to absorb it)
    with monkeypatch.context() as m:
        m.setattr(solve, "MAX_REFINEMENTS", 0)
        m.setattr(plan_module, "BACKOFF_ROUNDS", 1)
        with pytest.raises(VerificationError, match="slider_jerk"):
            plan_exercise(ex, robot=robot)
    plan = plan_exercise(ex, robot=robot)
    assert plan.verification.ok
    assert any(e[0] == "junction" and e[1] == pytest.approx(1.0) for e in plan.solution.extra)
    jerk = np.abs(plan.dense.dddH).max()
    assert jerk == pytest.approx(plan.problem.limits.slider_jerk, rel=5e-3)  # it binds
    # the path is kept
    np.testing.assert_allclose(plan.dense.q, plan.dense.q_ref, atol=1e-12)


def test_the_path_grid_crosses_where_two_ramps_meet(robot) -> None:
    """On the path grid the joint of the two ramps is a grid point: the plan is verified
    within every limit, the jerk binds, and the path is kept."""
    plan = plan_exercise(_exercise({"type": "sequence", "parts": [UP, DOWN]}), robot=robot)
    assert plan.solution.stats["transcription"] == schedule.JERK_TRANSCRIPTION
    assert plan.verification.ok
    jerk = np.abs(plan.dense.dddH).max()
    assert jerk == pytest.approx(plan.problem.limits.slider_jerk, rel=5e-3)
    np.testing.assert_allclose(plan.dense.q, plan.dense.q_ref, atol=1e-12)


def test_the_dense_check_sees_an_acceleration_jump_at_the_reference_timing(robot) -> None:
    # the reference's own timing (sigma = t) passes the junction at speed: the slider
    # acceleration jumps there while the jerk sampled on either side stays small, and the
    # difference quotients of the acceleration catch it
    problem, _ = build_problem(_exercise(PEAK, {"start": 0.5, "end": 0.5}, mode="shaped"),
                               robot=robot)
    n = 200
    dur = problem.reference.duration
    nodes = np.column_stack([np.linspace(0.0, dur, n + 1), np.ones(n + 1), np.zeros(n + 1)])
    own = PathTrajectory(PiecewiseCubic(dur, nodes, np.zeros((n, 1))), problem.reference)
    with pytest.raises(VerificationError, match="slider_jerk"):
        verify(problem, own)


def test_shaped_stops_where_the_acceleration_jumps(robot) -> None:
    plan = plan_exercise(_exercise(PEAK, {"start": 0.5, "end": 0.5}, mode="shaped"),
                         robot=robot)
    assert plan.verification.ok
    # the sine starts and ends at its peak: both ends of it stop sigma
    stops = [e[1] for e in plan.solution.extra if e[0] == "junction"]
    assert stops == pytest.approx([0.5, 2.5])
    t = np.linspace(0.0, plan.duration, 200001)
    sigma = plan.solution.trajectory.progress(t)
    sd = plan.solution.trajectory.cubic.sample(np.interp(stops, sigma, t))[1][:, 0]
    assert np.abs(sd).max() < 1e-3


def test_refinement_leaves_far_blocks_out_without_changing_the_plan(robot, monkeypatch
                                                                  ) -> None:
    """The OCP of a run (schedule.PATH_GRID off): screening changes its blocks, not its
    plan."""
    monkeypatch.setattr(schedule, "PATH_GRID", False)
    ref = {"type": "sequence", "parts": [UP, DOWN]}
    screened = plan_exercise(_exercise(ref), robot=robot)
    every = PlanningExercise.model_validate({
        "robot": "paper", "mode": "time_optimal", "reference": ref,
        "ocp": {"intervals": 40, "screening": False}})
    full = plan_exercise(every, robot=robot)
    assert full.verification.ok and screened.verification.ok
    # the first solve has every block; the refined NLPs leave the far ones out
    assert "force" not in screened.solution.blocks
    assert screened.solution.screened["force"] > ocp.SCREEN_SOLUTION
    assert set(full.solution.blocks) == set(ocp.blocks_in_force(full.problem))
    assert screened.duration == pytest.approx(full.duration, rel=1e-6)


def test_piece_rows_are_exact_next_to_a_junction(robot) -> None:
    from prs3opt.ocp.transcriptions.junctions import piece_of, piece_rows, pieces_of

    problem, _ = build_problem(_exercise({"type": "sequence", "parts": [UP, DOWN]}),
                               robot=robot)
    assert pieces_of(problem.reference) == ((0.0, 1.0), (1.0, 2.0))
    sigma = np.array([0.2, 1.0 - 5e-4, 1.0 + 5e-4, 1.9])
    np.testing.assert_array_equal(piece_of(problem.reference, sigma), [0, 0, 1, 1])
    rows = piece_rows(problem)
    sd, sdd, sddd = 1.3, 0.4, -2.0
    for s, k in zip(sigma, piece_of(problem.reference, sigma), strict=True):
        # within a table step of the junction, where a table over the whole path smooths
        got = np.asarray(rows[k]["slider_jerk"](np.array([s, sd, sdd, sddd]), 0.0)).ravel()
        q, q1, q2, q3 = problem.reference.evaluate(np.array([s]))
        want = problem.robot.evaluate("derivatives", q, q1 * sd, q2 * sd**2 + q1 * sdd,
                                      q3 * sd**3 + 3 * q2 * sd * sdd + q1 * sddd)[3][0]
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())
