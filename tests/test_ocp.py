"""The exercise-shaping OCP: references, diagnosis, force limits, TOPP agreement, export.

No expected number here is produced by the code under test: limits are set from a first
plan and the second plan is checked against them with the independent dense check; the
time-optimal duration is checked against prs3opt.oracles.topp (reachability analysis, NumPy only).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import robot_without

from prs3opt.exceptions import InfeasiblePlan
from prs3opt.exercise import PlanningExercise
from prs3opt.model.robot import load_robot
from prs3opt.ocp import PiecewiseCubic
from prs3opt.oracles.topp import topp
from prs3opt.outputs import write_plan
from prs3opt.plan import CSV_COLUMNS, plan_exercise
from prs3opt.reference import CircumductionReference, RampReference, SineReference

HEADER = ("t,z,alpha,beta,dz,dalpha,dbeta,ddz,ddalpha,ddbeta,x,y,gamma,H1,H2,H3,dH1,dH2,dH3,"
          "ddH1,ddH2,ddH3,F1,F2,F3")
LINE = {"type": "expression", "duration": 2.0, "alpha": "0.1*t", "beta": "0.15*t"}
FORCE_ONLY = {"slider_jerk": None, "slider_acceleration": None, "slider_velocity": None,
              "platform_speed": None}


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


@pytest.fixture(scope="module")
def force_only_robot():
    return robot_without(*FORCE_ONLY)  # the exercises that leave these limits out




def _exercise(mode: str, reference: dict, limits: dict | None = None, n: int = 100,
              patient: str | None = None) -> PlanningExercise:
    return PlanningExercise.model_validate({
        "robot": "paper", "patient": patient, "mode": mode, "reference": reference,
        "limits": limits or {}, "ocp": {"intervals": n}})


@pytest.mark.parametrize("ref", [
    RampReference((0.0, 0.0, 0.0), (0.01, 0.2, -0.1), 1.5),
    SineReference((0.0, 0.1, 0.0), (0.0, 0.2, 0.1), 2.0, 1.5, 0.3, 0.5),
    CircumductionReference((0.0, 0.05, 0.1), (0.15, 0.2), 3.0, 1.0, 0.0, 0.7),
])
def test_reference_derivatives_match_finite_differences(ref) -> None:
    t = np.linspace(0.2, ref.duration - 0.2, 7)
    e = 1e-5
    out = ref.evaluate(t)
    for k in range(3):
        plus, minus = ref.evaluate(t + e)[k], ref.evaluate(t - e)[k]
        np.testing.assert_allclose(out[k + 1], (plus - minus) / (2 * e), atol=1e-5)


def test_piecewise_cubic_matches_its_nodes() -> None:
    rng = np.random.default_rng(0)
    n, h = 5, 0.1
    x = np.zeros((n + 1, 3))
    u = rng.normal(size=(n, 1))
    for k in range(n):
        p, v, a = x[k]
        x[k + 1] = (p + h * v + h**2 / 2 * a + h**3 / 6 * u[k, 0], v + h * a + h**2 / 2 * u[k, 0],
                    a + h * u[k, 0])
    c = PiecewiseCubic(n * h, x, u)
    s = c.sample(np.arange(n + 1) * h * (1 - 1e-12))
    np.testing.assert_allclose(np.hstack(s[:3]), x, atol=1e-9)


def test_force_max_below_gravity_names_the_limit_and_pose(robot) -> None:
    ex = _exercise("shaped", LINE, {"force_max": 25.0, "force_min": -250.0})
    with pytest.raises(InfeasiblePlan, match=r"force_max: holding the pose at rest .* on slider"
                       r" \d at t = .* s \(.* deg plantarflexion, .* deg inversion \(right foot\);"
                       r" .*to plan: force_max >= \d+\.\d N$") as err:
        plan_exercise(ex, robot=robot)
    assert err.value.limit == "force_max"
    assert err.value.details["excess"] > 0 and len(err.value.details["pose"]) == 3


def test_range_of_motion_leaving_path_is_diagnosed(robot) -> None:
    ref = {"type": "expression", "duration": 2.0, "alpha": "-0.15*t"}
    ex = _exercise("shaped", ref, patient="default")
    with pytest.raises(InfeasiblePlan, match="range_of_motion"):
        plan_exercise(ex, robot=robot)


@pytest.mark.slow
def test_time_optimal_force_limit_binds_and_slows_down(force_only_robot) -> None:
    robot = force_only_robot
    free = plan_exercise(_exercise("time_optimal", LINE, {**FORCE_ONLY, "force_max": 80.0,
                                                          "force_min": -20.0}), robot=robot)
    peak = free.dense.F.max()
    fmax = 0.97 * peak
    tight = plan_exercise(_exercise("time_optimal", LINE, {**FORCE_ONLY, "force_max": fmax,
                                                           "force_min": -20.0}), robot=robot)
    got = tight.dense.F.max()
    tol = tight.verification.margins["force_max_1"].tolerance
    assert got <= fmax + tol
    assert got >= fmax * (1 - 0.005)
    assert tight.duration > free.duration



def test_asymmetric_per_slider_force_limits(force_only_robot) -> None:
    robot = force_only_robot
    free = plan_exercise(_exercise("time_optimal", LINE, {**FORCE_ONLY, "force_max": 80.0,
                                                          "force_min": -20.0}), robot=robot)
    hi = tuple(float(v) for v in 0.97 * free.dense.F.max(axis=0))
    lo = tuple(float(v) - 5.0 for v in free.dense.F.min(axis=0))
    tight = plan_exercise(_exercise("time_optimal", LINE, {**FORCE_ONLY, "force_max": list(hi),
                                                           "force_min": list(lo)}), robot=robot)
    f = tight.dense.F
    for j in range(3):
        m = tight.verification.margins[f"force_max_{j + 1}"]
        assert f[:, j].max() <= hi[j] + m.tolerance
        assert f[:, j].min() >= lo[j] - m.tolerance


def test_patient_load_raises_forces(robot) -> None:
    ref = {"type": "ramp", "duration": 2.0, "to": [0.0, 0.1, 0.1]}
    bare = plan_exercise(_exercise("shaped", ref), robot=robot)
    loaded = plan_exercise(_exercise("shaped", ref, patient="default"), robot=robot)
    assert loaded.dense.F[0].sum() > bare.dense.F[0].sum() + 9.81  # at least 1 kg more
    assert loaded.dense.F.max() > bare.dense.F.max()


def test_speed_limit_binds_in_shaped_mode(robot) -> None:
    ref = {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.3]}
    free = plan_exercise(_exercise("shaped", ref), robot=robot)
    w = np.linalg.norm(free.dense.omega, axis=1).max()
    slow = plan_exercise(_exercise("shaped", ref, {"platform_speed": 0.8 * w}), robot=robot)
    got = np.linalg.norm(slow.dense.omega, axis=1).max()
    assert got <= 0.8 * w * (1 + 2e-3)
    assert got >= 0.8 * w * (1 - 0.005)
    assert slow.duration > free.duration


@pytest.mark.slow
def test_time_optimal_agrees_with_independent_topp() -> None:
    robot = robot_without("slider_jerk")
    limits = {"slider_jerk": None}
    plan = plan_exercise(_exercise("time_optimal", LINE, limits, n=300), robot=robot)
    ref = plan.problem.reference

    def path(s):
        q, d1, d2, _ = ref.evaluate(s * ref.duration)
        return q, d1 * ref.duration, d2 * ref.duration**2

    res = topp(robot, path, plan.problem.limits, samples=2001)
    assert plan.duration == pytest.approx(res.duration, rel=5e-3)


def test_write_plan_outputs(robot, tmp_path: Path) -> None:
    plan = plan_exercise(_exercise("shaped", {"type": "ramp", "duration": 1.0,
                                              "to": [0.0, 0.1, 0.0]}), robot=robot)
    files = write_plan(plan, tmp_path / "out")
    text = (tmp_path / "out" / "plan.csv").read_text().splitlines()
    assert text[0].startswith(HEADER + ",") and text[0].split(",") == CSV_COLUMNS
    assert len(text) - 1 >= 1000 * plan.duration
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    for key in ("mode", "duration", "objective", "solver_status", "iterations", "solve_time",
                "sliders", "margins", "tracking_deviation"):
        assert key in rep
    assert {"angles.png", "forces.png", "sliders.png", "rom_path.png"} <= set(files)
    assert not list((tmp_path / "out").glob("*.tmp"))
