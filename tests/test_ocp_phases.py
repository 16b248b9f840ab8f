"""time_optimal on phases (``ocp.transcription: phased_bspline``): pieces, rests, junctions.

The expected pieces come from the exercise's own numbers (durations, fades, rests); the
plans are judged by the independent dense check and by the exact reference poses.
"""

from __future__ import annotations

import numpy as np
import pytest

from prs3opt.exercise import PlanningExercise
from prs3opt.model.robot import load_robot
from prs3opt.ocp import PiecewiseCubic, transcription_for
from prs3opt.ocp.transcriptions.phased import HOLD_INTERVALS, phases_of
from prs3opt.plan import build_problem, plan_exercise

RAMP = {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.1]}


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


def _exercise(reference: dict, rest: dict | None = None, mode: str = "time_optimal",
              transcription: str = "phased_bspline") -> PlanningExercise:
    return PlanningExercise.model_validate({
        "robot": "paper", "mode": mode, "reference": reference, "rest": rest or {},
        "ocp": {"transcription": transcription}})


def test_reference_pieces_follow_the_exercise() -> None:
    ex = _exercise({"type": "sequence", "parts": [
        RAMP, {"type": "sine", "center": [0.0, 0.0, 0.1], "amplitude": [0.0, 0.0, 0.2],
               "period": 2.0, "cycles": 2, "fade": 0.5}]}, {"start": 0.25, "end": 0.75})
    got = [(g.start, g.end, g.hold) for g in ex.build_reference().segments()]
    want = [(0.0, 0.25, True), (0.25, 1.25, False), (1.25, 1.75, False), (1.75, 4.75, False),
            (4.75, 5.25, False), (5.25, 6.0, True)]
    assert len(got) == len(want)
    for (a, b, hold), (c, d, held) in zip(got, want, strict=True):
        assert (a, b, hold) == pytest.approx((c, d, held), abs=1e-12)


def test_phases_split_the_intervals_and_flag_acceleration_jumps(robot) -> None:
    # a sine that starts at its peak after a rest: zero velocity, but q'' jumps from 0
    sine = {"type": "sine", "center": [0.0, 0.0, 0.0], "amplitude": [0.0, 0.0, 0.1],
            "period": 2.0, "cycles": 1, "phase": float(np.pi / 2)}
    problem, _ = build_problem(_exercise(sine, {"start": 0.5}), robot=robot)
    phs = phases_of(problem)
    assert [ph.hold for ph in phs] == [True, False]
    assert phs[0].intervals == HOLD_INTERVALS
    assert phs[1].intervals == problem.options.intervals - HOLD_INTERVALS
    assert phs[1].stop and not phs[0].stop
    ramp, _ = build_problem(_exercise(RAMP, {"start": 0.5}), robot=robot)
    assert not any(ph.stop for ph in phases_of(ramp))  # a ramp starts with q'' = 0


def test_piecewise_cubic_with_breaks_matches_its_nodes() -> None:
    rng = np.random.default_rng(1)
    breaks = np.cumsum(np.r_[0.0, rng.uniform(0.05, 0.3, 6)])
    u = rng.normal(size=(6, 1))
    x = np.zeros((7, 3))
    for k, h in enumerate(np.diff(breaks)):
        p, v, a = x[k]
        x[k + 1] = (p + h * v + h**2 / 2 * a + h**3 / 6 * u[k, 0], v + h * a + h**2 / 2 * u[k, 0],
                    a + h * u[k, 0])
    c = PiecewiseCubic(float(breaks[-1]), x, u, breaks)
    s = c.sample(breaks[1:] * (1 - 1e-12))
    np.testing.assert_allclose(np.hstack(s[:3]), x[1:], atol=1e-9)
    np.testing.assert_allclose(c.times, breaks)


def test_rests_are_kept_and_the_jerk_limit_holds(robot) -> None:
    rest = {"start": 0.5, "end": 0.5}
    plan = plan_exercise(_exercise(RAMP, rest), robot=robot)
    assert plan.verification.ok
    assert plan.solution.stats["transcription"] == "phased_bspline"
    ref = plan.problem.reference
    t = np.linspace(0.0, plan.duration, 4001)
    q = plan.solution.trajectory.sample(t)[0]
    start, end = ref.evaluate(np.array([0.0, ref.duration]))[0]
    assert np.abs(q[t <= 0.5] - start).max() < 1e-12
    assert np.abs(q[t >= plan.duration - 0.5] - end).max() < 1e-12
    assert np.abs(q[(t > 0.5) & (t < plan.duration - 0.5)] - start).max() > 0.0
    # the ramp itself is faster than its reference second, and the jerk limit binds
    assert 1.0 < plan.duration < 2.0
    jerk = np.abs(plan.dense.dddH).max()
    assert jerk == pytest.approx(plan.problem.limits.slider_jerk, rel=5e-3)
    # the single B-spline keeps them too (time_optimal's schedule: the rests are not part of
    # the path its NLP hurries); it stops sigma at the ramp's ends, phased need not
    uniform = plan_exercise(_exercise(RAMP, rest, transcription="bspline"), robot=robot)
    holds = [s["t_end"] - s["t_start"] for s in uniform.report()["schedule"]
             if s["kind"] == "hold"]
    assert holds == pytest.approx([0.5, 0.5], abs=1e-12)
    assert plan.duration <= uniform.duration < 1.05 * plan.duration


def test_phased_is_for_time_optimal_only(robot) -> None:
    problem, _ = build_problem(_exercise(RAMP, mode="shaped"), robot=robot)
    with pytest.raises(ValueError, match="time_optimal only"):
        transcription_for(problem)

