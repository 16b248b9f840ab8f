"""time_optimal as a schedule (prs3opt.schedule): holds and rests keep their prescribed
lengths, the runs are hurried, and the plan is certified against the jerk-free optimum.

Checked independently: the holds on the plan's own dense samples (the pose, from the robot's
sampled trajectory, constant over at least the prescribed length), the jerk-free plan against
toppra (Pham & Pham's library, tests/toppra_check.py: coefficients from ``Robot.evaluate``) on
a fine grid, the window of a reference against the reference itself.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import robot_without

from prs3opt.exercise import load_exercise
from prs3opt.plan import build_problem, plan_exercise, solve_within_limits
from prs3opt.reachability import reachability_profile, run_grid, stretches
from prs3opt.reference import RampReference, SineReference, sequence, window
from prs3opt.report import exercise_report, render_html
from prs3opt.schedule import PLAN_STATUS, profile_cubic


def _write(tmp_path: Path, name: str, data: dict) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _ramps(tmp_path: Path) -> Path:
    """Invented: a ramp out, a 2 s hold and a ramp back, between rests of 0.3 and 0.4 s."""
    return _write(tmp_path, "ramps", {
        "name": "ramps", "patient": "default", "mode": "time_optimal",
        "reference": {"type": "sequence", "parts": [
            {"type": "ramp", "duration": 1.0, "to": [0.0, 0.15, -0.1]},
            {"type": "hold", "duration": 2.0},
            {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
        "rest": {"start": 0.3, "end": 0.4}})


def _still_spans(t: np.ndarray, q: np.ndarray, pose: np.ndarray) -> list[float]:
    """Lengths (s) of the runs of consecutive samples at ``pose`` within 1e-12."""
    at = np.abs(q - pose).max(axis=1) <= 1e-12
    edges = np.diff(np.concatenate([[0], at.astype(int), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [float(t[b] - t[a]) for a, b in zip(starts, ends, strict=True)]


def test_holds_and_rests_keep_their_lengths(tmp_path) -> None:
    """Every limit of the robot (the jerk too): the rests (0.3, 0.4 s) and the 2 s hold keep
    their lengths; the plan's pose stands still over each for at least that long (on its
    dense samples), the motions are hurried and listed as the only departures."""
    plan = plan_exercise(_ramps(tmp_path))
    rep = plan.report()
    d = plan.dense
    holds = [s for s in rep["schedule"] if s["kind"] == "hold"]
    assert [round(s["end"] - s["start"], 12) for s in holds] == [0.3, 2.0, 0.4]
    for s in holds:
        assert s["t_end"] - s["t_start"] == pytest.approx(s["end"] - s["start"], abs=1e-12)
        inside = (d.t >= s["t_start"] - 1e-12) & (d.t <= s["t_end"] + 1e-12)
        pose = plan.problem.reference.evaluate(np.array([s["start"]]))[0][0]
        assert np.abs(d.q[inside] - pose).max() <= 1e-12
        # on the samples alone: the pose stands still at least the prescribed length, less
        # the sampling (the first and the last sample inside the hold are each up to one
        # period from its ends: a run may arrive and leave at speed where the path itself
        # stands still, so the samples outside need not be still)
        longest = max(_still_spans(d.t, d.q, pose))
        assert longest >= s["end"] - s["start"] - 2.01 / plan.rate
    moving = sum(s["t_end"] - s["t_start"] for s in rep["schedule"] if s["kind"] == "motion")
    assert plan.duration == pytest.approx(0.3 + 2.0 + 0.4 + moving, abs=1e-12)
    assert moving < 0.6  # the two 1 s ramps are hurried
    assert [x["kind"] for x in rep["departures"]] == ["motion", "motion"]
    assert all("time_optimal" in x["reason"] for x in rep["departures"])
    cert = rep["time_optimal"]
    assert plan.duration >= cert["lower_bound_s"]
    assert cert["gap"] == pytest.approx((plan.duration - cert["lower_bound_s"])
                                        / cert["lower_bound_s"], rel=1e-12)
    assert cert["duration_s"] == pytest.approx(plan.duration, rel=1e-15)
    # the clinician's report says so, in words
    html = render_html(exercise_report(plan), {})
    assert "Every hold and rest keeps its prescribed length (0.3 s, 2.0 s, 0.4 s)" in html
    assert "The movements are hurried to the limits: 1.0 s as 0.3 s, 1.0 s as 0.3 s" in html
    assert f"({cert['lower_bound_s']:.1f} s)" in html


def test_ramp_with_short_rests_plans(tmp_path) -> None:
    """The simple 1 s ramp between 0.2 s rests, default patient, every limit (before the
    schedule: IPOPT Maximum_Iterations_Exceeded after 15 s): it plans, the rests are kept,
    and the plan is never faster than the jerk-free bound."""
    path = _write(tmp_path, "ramp", {
        "name": "ramp", "patient": "default", "mode": "time_optimal",
        "reference": {"type": "ramp", "duration": 1.0, "to": [0.0, 0.2, 0.0]},
        "rest": {"start": 0.2, "end": 0.2}})
    plan = plan_exercise(path)
    rep = plan.report()
    assert rep["solver_status"] == "Solve_Succeeded"
    assert [s["t_end"] - s["t_start"] for s in rep["schedule"] if s["kind"] == "hold"] == \
        pytest.approx([0.2, 0.2], abs=1e-12)
    assert rep["time_optimal"]["lower_bound_s"] <= plan.duration < 1.4


def _undamped_problem(name: str):
    ex = load_exercise(name)
    pb, ex = build_problem(ex, mode="time_optimal", robot=robot_without("slider_jerk"))
    return dataclasses.replace(pb, load=dataclasses.replace(pb.load, damping=(0.0, 0.0))), ex


@pytest.mark.parametrize("name", ["circumduction", "dorsiflexion_plantarflexion"])
def test_jerk_free_plan_against_toppra(name) -> None:
    """No jerk limit: the plan is the reachability profile (no NLP), verified densely; each
    run's duration is within 0.5 % of toppra's on a grid of about 2000 points from the same
    end speeds, never below the certificate's bound, and the bound within 0.2 % of toppra's."""
    toppra_check = pytest.importorskip("toppra_check")
    pb, ex = _undamped_problem(name)
    plan = solve_within_limits(ex, pb, 1000.0)
    rep = plan.report()
    assert rep["solver_status"] == PLAN_STATUS and rep["iterations"] == 0
    assert "the jerk-free TOPP-RA profile (no NLP)" in repr(plan)
    cubic = plan.solution.trajectory.cubic
    holds = sum(s.end - s.start for s in stretches(pb.reference) if s.hold)
    theirs = holds
    for st in rep["schedule"]:
        if st["kind"] != "motion":
            continue
        run = next(s for s in stretches(pb.reference) if s.start == st["start"])
        sd = cubic.sample(np.array([st["t_start"], st["t_end"] - 1e-12]))[1][:, 0]
        grid = run_grid(run, (run.end - run.start) / 2000)[0]
        t_run, _sd = toppra_check.toppra_duration(pb, grid, sd[0] * (1 - 1e-6),
                                                  sd[1] * (1 - 1e-6))
        assert st["t_end"] - st["t_start"] == pytest.approx(t_run, rel=5e-3)
        theirs += t_run
    cert = rep["time_optimal"]
    assert cert["lower_bound_s"] <= plan.duration
    assert cert["lower_bound_s"] == pytest.approx(theirs, rel=2e-3)
    assert 0 <= cert["gap"] < 5e-3


def test_profile_cubic_reproduces_the_profile() -> None:
    """The jerk-free plan's sigma(t) is the profile's own, at every time."""
    pb, _ex = _undamped_problem("circumduction")
    prof = reachability_profile(pb, step=0.02)
    cubic = profile_cubic(prof)
    t = np.linspace(0.0, prof.duration, 4001)
    s, sd, sdd, sddd = cubic.sample(t)
    ps, psd, psdd = prof.sample(t)
    np.testing.assert_allclose(s[:, 0], ps, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sd[:, 0], psd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sdd[:, 0], psdd, rtol=0, atol=1e-12)
    assert not sddd.any()


def test_window_of_a_reference() -> None:
    """A window is the reference shifted to a local time from 0: the same q and derivatives,
    its pieces clipped; a window of a window is one window of the base."""
    ref = sequence([RampReference((0, 0, 0), (0, 0.1, 0), 1.0),
                    SineReference((0, 0.1, 0), (0, 0.05, 0.05), 2.0, cycles=2, fade=0.5)])
    w = window(ref, 0.6, 3.1)
    t = np.linspace(0.0, w.duration, 101)
    for a, b in zip(w.evaluate(t), ref.evaluate(t + 0.6), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
    assert [(round(g.start, 12), round(g.end, 12)) for g in w.segments()] == \
        [(0.0, 0.4), (0.4, 0.9), (0.9, 2.5)]
    ww = window(w, 0.4, 1.0)
    assert (ww.base is ref, ww.offset, ww.duration) == (True, pytest.approx(1.0),
                                                        pytest.approx(0.6))
    with pytest.raises(ValueError, match="not within"):
        window(ref, 4.0, 6.0)


def test_plan_profile_meets_the_limits_between_grid_points() -> None:
    """circumduction, no jerk limit: the bound's profile (rows at the grid points only)
    passes the slider acceleration far between them next to the points where the path
    stands still; with the midpoint rows and b monotone towards those points it meets it
    on the dense grid, and a back-off of the platform speed moves its peak inwards."""
    from prs3opt.ocp.trajectories import PathTrajectory
    from prs3opt.verify import verify

    pb, _ex = _undamped_problem("circumduction")
    bare = reachability_profile(pb)
    v = verify(pb, PathTrajectory(profile_cubic(bare), pb.reference), raise_on_violation=False)
    assert v.margins["slider_acceleration"].margin < -1.0  # m/s^2, against 3 m/s^2
    pb = dataclasses.replace(pb, backoff={"platform_speed": 1e-2, "slider_acceleration": 1e-5})
    plan = reachability_profile(pb, backoff=True, inner=1, settle=True)
    v = verify(pb, PathTrajectory(profile_cubic(plan), pb.reference), raise_on_violation=False)
    assert v.margins["slider_acceleration"].margin >= 0.0
    omega = v.margins["platform_speed"].value
    assert 0.985 < omega <= 0.99 * (1 + 1e-4)
    assert plan.duration > bare.duration


@pytest.mark.slow
def test_wrench_that_depends_on_time(tmp_path) -> None:
    """A wrench of time: no bound (the stage does not apply), each run's NLP sees the load at
    its own plan times (Load.time_offset: the load of a part of a plan that starts later is
    the whole plan's load there), and the holds are kept (about 2 min: the rows of a
    time-dependent load are symbolic, without the path tables)."""
    from prs3opt.config import Wrench
    from prs3opt.model.load import Load

    load = Load(wrench=Wrench(force=("3*sin(t)", 0.0, "-20 - 5*t"), moment=(0.0, "cos(2*t)", 0.0)))
    t = np.linspace(0.0, 2.0, 9)
    np.testing.assert_allclose(dataclasses.replace(load, time_offset=1.25).vectors(t),
                               load.vectors(t + 1.25), rtol=0, atol=1e-12)
    ex = load_exercise(_ramps(tmp_path))
    pb, ex = build_problem(ex, mode="time_optimal")
    pb = dataclasses.replace(pb, load=dataclasses.replace(pb.load, wrench=load.wrench))
    plan = solve_within_limits(ex, pb, 1000.0)
    rep = plan.report()
    assert rep["time_optimal"] is None
    holds = [s for s in rep["schedule"] if s["kind"] == "hold"]
    assert [s["t_end"] - s["t_start"] for s in holds] == pytest.approx([0.3, 2.0, 0.4],
                                                                        abs=1e-12)
    assert not [x for x in rep["departures"] if x["kind"] == "hold"]
