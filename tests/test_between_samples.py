"""The forces between the dense check's samples where the patient's wrench varies in time.

References are independent of :mod:`prs3opt.between_samples` and of its tapes: the plan's
trajectory sampled by brute force (up to 6e4 points about a spike or a peak) with the
robot's inverse dynamics on CasADi's virtual machine (``compiled=False``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from prs3opt.between_samples import RESOLUTION, between_samples_margins, fine_forces
from prs3opt.config import Wrench
from prs3opt.exceptions import VerificationError
from prs3opt.limits import Margin, margin_of
from prs3opt.model.robot import load_robot
from prs3opt.outputs import report_json
from prs3opt.plan import LOAD_BACKOFF_MAX, plan_exercise, raised_backoff
from prs3opt.verify import sample_dense, verify

ROOT = Path(__file__).resolve().parents[1]

PATIENT = {
    "name": "wrench", "side": "right",
    "payload": {"mass": 1.5, "centroid": [0.04, 0.0, 0.05], "inertia": [0.0012, 0.0065, 0.006]},
    "wrench": {"force": [0.0, 0.0, -20.0], "point": [0.1, 0.0, 0.0]},
    "range_of_motion": {"dorsiflexion_deg": 20, "plantarflexion_deg": 50,
                        "inversion_deg": 35, "eversion_deg": 15},
}
#: The issue's example: a 0.1 ms spike at t = 0.7005 s that needs about 370 N of slider 1.
SPIKE = "-20 - 420*exp(-((t - 0.7005)/3e-5)**2)"
SMOOTH = "-20 - 15*sin(2*pi*t)*cos(3*t) + 5*abs(sin(7*t))"


def _files(folder: Path, force_z: str | float) -> Path:
    patient = dict(PATIENT, wrench={**PATIENT["wrench"], "force": [0.0, 0.0, force_z]})
    (folder / "patient.yaml").write_text(yaml.safe_dump(patient))
    ex = yaml.safe_load((ROOT / "configs/exercises/dorsiflexion_plantarflexion.yaml")
                        .read_text())
    ex["patient"] = "patient.yaml"
    (folder / "exercise.yaml").write_text(yaml.safe_dump(ex))
    return folder / "exercise.yaml"


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


@pytest.fixture(scope="module")
def smooth_plan(tmp_path_factory, robot):
    return plan_exercise(str(_files(tmp_path_factory.mktemp("smooth"), SMOOTH)), robot=robot)


def _with_wrench(problem, force_z: str):
    wrench = Wrench(force=(0.0, 0.0, force_z), point=(0.1, 0.0, 0.0))
    return dataclasses.replace(problem, load=dataclasses.replace(problem.load, wrench=wrench))


def _brute_force(problem, trajectory, t: np.ndarray) -> np.ndarray:
    q, dq, ddq, _ = trajectory.sample(t)
    return problem.robot.inverse_dynamics(q, dq, ddq, problem.load, t, compiled=False)


def test_spike_is_refused_on_the_command_line(tmp_path):
    exercise = _files(tmp_path, SPIKE)
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "prs3opt.cli", "plan", str(exercise), "--out",
                          str(out), "--no-progress"], capture_output=True, text=True,
                         check=False, timeout=600, env={**os.environ, "MPLBACKEND": "Agg"})
    assert run.returncode == 3, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr
    assert "force_max_between_samples_1 at t = 0.7005" in lines[0]
    assert "against 250 N" in lines[0]
    assert not out.exists()


def test_spike_refusal_names_time_and_value(tmp_path, robot):
    with pytest.raises(VerificationError) as info:
        plan_exercise(str(_files(tmp_path, SPIKE)), robot=robot)
    (rec,) = [r for r in info.value.violations if r["limit"].startswith("force_max_between")]
    assert abs(rec["time"] - 0.7005) < 1e-4
    assert 360.0 < rec["value"] < 380.0 and rec["bound"] == 250.0
    # every violation is a between-samples one: the grid never sees the spike
    assert all("between_samples" in r["limit"] for r in info.value.violations)


def test_smooth_wrench_still_plans_and_bounds_from_above(smooth_plan):
    plan = smooth_plan
    m = plan.verification.margins
    t = np.linspace(0.0, plan.duration, int(plan.duration * 10_000) + 1)  # 10 kHz
    ref = _brute_force(plan.problem, plan.solution.trajectory, t)
    traj = plan.solution.trajectory
    for j in range(3):
        up, low = m[f"force_max_between_samples_{j + 1}"], m[f"force_min_between_samples_{j + 1}"]
        assert up.value >= ref[:, j].max() - 1e-9
        assert low.value <= ref[:, j].min() + 1e-9
        # about the reported times, 2e-8 s apart: the extremes (a kink of |sin 7t| is one)
        window = np.linspace(-6e-4, 6e-4, 60_001)  # the reported time is inside a step
        near_up = _brute_force(plan.problem, traj, up.time + window)
        near_low = _brute_force(plan.problem, traj, low.time + window)
        assert up.value >= near_up[:, j].max() - 1e-9
        assert up.value <= max(near_up[:, j].max(), ref[:, j].max()) + RESOLUTION + 1e-9
        assert low.value <= near_low[:, j].min() + 1e-9
        assert low.value >= min(near_low[:, j].min(), ref[:, j].min()) - RESOLUTION - 1e-9
        # never better than the grid's own check
        assert up.margin <= m[f"force_max_{j + 1}"].margin + 1e-12


def test_constant_wrench_adds_nothing(smooth_plan):
    problem = _with_wrench(smooth_plan.problem, "-20")
    traj = smooth_plan.solution.trajectory
    d = sample_dense(problem, traj)
    assert fine_forces(problem, traj, d) is None
    assert between_samples_margins(problem, traj, d) == []


@pytest.mark.parametrize("seed", range(6))
def test_spikes_narrower_than_the_grid_step_are_caught(smooth_plan, seed):
    rng = np.random.default_rng(seed)
    centre = float(rng.uniform(0.5, smooth_plan.duration - 0.5))
    width = float(rng.uniform(5e-6, 2e-4))  # 1 kHz grid: 1 ms steps
    amp = float(rng.uniform(50.0, 500.0))
    shape = ("exp(-((t - {c!r})/{w!r})**2)" if seed % 2 == 0
             else "max(0, 1 - abs(t - {c!r})/{w!r})")  # a triangle: max, abs on the tape
    problem = _with_wrench(smooth_plan.problem,
                           f"-20 - {amp!r}*" + shape.format(c=centre, w=width))
    traj = smooth_plan.solution.trajectory
    d = sample_dense(problem, traj)
    fine = fine_forces(problem, traj, d)
    assert fine is not None and fine.samples < 2000
    t = np.sort(np.append(np.linspace(centre - 4 * width, centre + 4 * width, 40_001), centre))
    ref = _brute_force(problem, traj, t)
    for j in range(3):
        true_max = max(ref[:, j].max(), d.F[:, j].max())
        got = max(fine.upper[:, j].max(), d.F[:, j].max())
        assert true_max - 1e-9 <= got <= true_max + RESOLUTION + 1e-9
    j = int(np.argmax(ref.max(axis=0) - d.F.max(axis=0)))
    k = int(np.argmax(fine.upper[:, j]))
    assert abs(fine.t[k] - t[np.argmax(ref[:, j])]) <= width / 100 + fine.width[k]


def test_a_wrench_that_vanishes_at_every_sample(smooth_plan):
    """sin(pi f t)**2 with f the grid's rate is (nearly) zero at every sample and peaks
    between them: the grid sees ~nothing, the check bounds the whole train of peaks."""
    traj = smooth_plan.solution.trajectory
    n = int(np.ceil(traj.duration * 1000.0)) + 1
    rate = (n - 1) / traj.duration
    problem = _with_wrench(smooth_plan.problem, f"-20 - 400*sin(pi*{rate!r}*t)**2")
    with pytest.raises(VerificationError) as info:
        verify(problem, traj)
    rec = info.value.violations[0]
    assert rec["limit"].startswith("force_max_between_samples")
    j = int(rec["limit"][-1]) - 1
    t = np.linspace(rec["time"] - 1e-3, rec["time"] + 1e-3, 20_001)
    ref = _brute_force(problem, traj, t)[:, j].max()
    assert ref - 1e-9 <= rec["value"] <= ref + RESOLUTION + 1e-6
    assert sample_dense(problem, traj).F[:, j].max() < 100.0


def test_what_cannot_be_bounded_is_refused(smooth_plan):
    """tan(t) has poles at pi/2 + k pi inside the plan: no finite bound, refused there."""
    traj = smooth_plan.solution.trajectory
    problem = _with_wrench(smooth_plan.problem, "-20 - 0.001*tan(t)")
    result = verify(problem, traj, raise_on_violation=False)
    bad = {v.name: v for v in result.violations}
    assert any(k.startswith("force_max_between_samples") for k in bad)
    worst = max((v for k, v in bad.items() if "between" in k), key=lambda v: v.value)
    poles = np.pi / 2 + np.pi * np.arange(5)
    assert worst.value == np.inf and np.abs(worst.time - poles).min() < 1e-6


def test_report_json_has_the_between_samples_margins(smooth_plan):
    report = json.loads(report_json(smooth_plan.report()))
    keys = {k for k in report["margins"] if "between_samples" in k}
    assert keys == {f"force_{e}_between_samples_{j}" for e in ("max", "min") for j in (1, 2, 3)}
    assert all(report["margins"][k]["bound"] in (250.0, -250.0) for k in keys)


def test_backoff_covers_small_peaks_and_refuses_large_ones(smooth_plan):
    problem = smooth_plan.problem

    def passed(excess: float) -> Margin:
        return margin_of("force_max_between_samples_2", [250.0 + excess], 250.0, [1.0])

    small = raised_backoff(problem, [passed(0.5)], "dense", 1)
    assert small is not None
    assert small[0]["force_max"] == pytest.approx(problem.backoff_of("force_max")
                                                  + 2 * 0.5 / 250.0)
    assert small[1][0]["name"] == "force_max_between_samples_2"
    limit = LOAD_BACKOFF_MAX * 250.0 / 2  # the largest excess the back-off may cover
    assert raised_backoff(problem, [passed(0.99 * limit)], "dense", 1) is not None
    assert raised_backoff(problem, [passed(1.01 * limit)], "dense", 1) is None
    # the same excess on the grid itself is backed off as ever
    grid = margin_of("force_max_2", [250.0 + 1.01 * limit], 250.0, [1.0])
    assert raised_backoff(problem, [grid], "dense", 1) is not None


def test_a_wrench_undefined_between_the_samples_is_refused(smooth_plan):
    """A wrench NaN only within 10 us of t = 0.7005 s (no sample there), its effect a
    bounded 1e-3 N where it is defined: the gap is unbounded, never passed (a tanh of a
    domain left bounded it to 1e-3 N and the plan was exported)."""
    traj = smooth_plan.solution.trajectory
    expr = "-20 + 1e-3*tanh(sqrt((t - 0.7005)**2 - 1e-10))"
    problem = _with_wrench(smooth_plan.problem, expr)
    dense = sample_dense(problem, traj)
    assert np.isfinite(dense.F).all()  # the grid sees a defined load everywhere
    t = np.linspace(0.7005 - 2e-5, 0.7005 + 2e-5, 4001)
    assert np.isnan(_brute_force(problem, traj, t)).any()  # it is not, between samples
    result = verify(problem, traj, raise_on_violation=False)
    between = [v for v in result.violations if "between_samples" in v.name]
    assert between and all(abs(v.time - 0.7005) < 1e-4 for v in between)


def test_a_wrench_undefined_at_a_plan_sample_reads_undefined(tmp_path, smooth_plan, capsys):
    """A wrench NaN within 1 us of one of the plan's samples, none of the 1 kHz samples the
    exercise's wrench is checked finite at before planning: the dense check refuses it in
    one line that says the forces are undefined there (not "nan N ... by inf N"), exit 3."""
    from prs3opt.cli import main
    from prs3opt.exercise import load_exercise
    from prs3opt.verify import verification_error

    ex = load_exercise(str(_files(tmp_path, SMOOTH)))
    span = ex.duration() * ex.ocp.max_stretch
    check = np.linspace(0.0, span, int(np.ceil(span * 1000.0)) + 1)
    t = smooth_plan.dense.t
    gap = np.abs(t[:, None] - check[None, :]).min(axis=1)
    k = int(np.argmax(gap[100:-100] > 3e-6)) + 100
    assert gap[k] > 3e-6
    tk = float(t[k])
    exercise = _files(tmp_path, f"{SMOOTH} + 1e-12*tanh(sqrt((t - {tk!r})**2 - 1e-12))")
    out = tmp_path / "out"
    assert main(["plan", str(exercise), "--out", str(out), "--no-progress"]) == 3
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert f"the forces are undefined (NaN) at t = {tk:.6g} s on sliders 1, 2, 3" in lines[0]
    assert "nan" not in lines[0] and "inf" not in lines[0] and "give a load defined" in lines[0]
    assert not out.exists()
    # a finite violation beside it keeps its own words
    err = verification_error([margin_of("force_max_1", [np.nan, 1.0], 250.0, [0.5, 0.6]),
                              margin_of("force_max_2", [260.0, 1.0], 250.0, [0.5, 0.6])])
    assert "the forces are undefined (NaN) at t = 0.5 s on slider 1 (force_max" in str(err)
    assert "force_max_2 at t = 0.5 s: 260 N against 250 N, beyond it by 10 N" in str(err)
    assert [v["limit"] for v in err.violations] == ["force_max_1", "force_max_2"]
