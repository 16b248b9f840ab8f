"""End to end on the virtual lab: perturbed MuJoCo prototype, servo, logger, identify.

The excitation here is a hand-written 6 s multi-axis motion (the optimal one is designed in
tests/test_identification_excitation.py and run at full length in benchmarks/).
"""

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from prs3opt import Motion, load_robot
from prs3opt.cli import main
from prs3opt.exercise import PlanningExercise
from prs3opt.identification import (
    compare_on_motion,
    identify,
    log_csv_text,
    parameter_differences,
    perturbed_robot,
    prototype_mjcf,
    read_log,
    run_experiment,
)
from prs3opt.oracles.prototype import Prototype
from prs3opt.pipeline import prepare
from prs3opt.servo import design_servo, plant_model
from prs3opt.stream import smooth_setpoints


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


@pytest.fixture(scope="module")
def truth(robot):
    return perturbed_robot(robot.config, seed=1)


def _stream(robot, duration, expressions):
    t = np.arange(0.0, duration + 1e-9, 1e-3)
    m = Motion(*expressions).sample(t)
    s = robot.slider_motion(m.q, m.dq, m.ddq, m.dddq)
    return smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH, seed=m.q[0])


@pytest.fixture(scope="module")
def lab(robot, truth):
    env = "sin(pi*t/6)**3"
    sp = _stream(robot, 6.0, (f"0.02*{env}*sin(2*pi*0.9*t)",
                              f"0.25*{env}*sin(2*pi*0.6*t+0.3)+0.05*{env}*sin(2*pi*1.7*t)",
                              f"0.25*{env}*sin(2*pi*0.5*t+1)+0.05*{env}*sin(2*pi*1.3*t)"))
    design = design_servo(plant_model(robot, sp.q))
    return sp, design, run_experiment(truth, sp, design, quantum=1e-6, noise=0.5, seed=3)


@pytest.fixture(scope="module")
def identified(robot, lab, tmp_path_factory):
    path = tmp_path_factory.mktemp("lab") / "log.csv"
    path.write_text(log_csv_text(lab[2].log))
    return path, identify(read_log(path), robot)


def test_perturbation_and_prototype_drives(robot, truth):
    diffs = parameter_differences(truth, robot.config)
    finite = [abs(v) for v in diffs.values() if math.isfinite(v)]
    assert len(finite) == 9 and 0.1 <= min(finite) and max(finite) <= 0.3
    assert truth.drive.coulomb_friction == 3.0
    root = ET.fromstring(prototype_mjcf(truth))
    slides = [j for j in root.iter("joint") if j.get("name", "").startswith("slide")]
    assert len(slides) == 3
    for j in slides:
        assert float(j.get("armature")) == pytest.approx(truth.drive.reflected_inertia())
        assert float(j.get("damping")) == truth.drive.viscous_friction
        assert float(j.get("frictionloss")) == 3.0


def test_the_lab_logs_what_the_encoder_and_drive_see(lab):
    sp, _, run = lab
    log = run.log
    assert np.all(np.abs(np.round(log.H / 1e-6) - log.H / 1e-6) < 1e-6)  # 1 um steps
    assert np.abs(log.H - run.H).max() <= 0.5e-6 + 1e-12
    noise = log.u - run.thrust
    assert noise.std() == pytest.approx(0.5, rel=0.05) and abs(noise.mean()) < 0.02
    assert np.abs(run.tracking_error).max() < 1e-4  # the servo follows the stream


def test_identified_robot_predicts_an_unseen_motion(robot, truth, identified):
    """Issue 18's target: within 2 % RMS on mechanism forces and drive thrust on a motion
    not in the log; the nominal robot is off by 10-20 % there."""
    _, ident = identified
    t = np.linspace(0.0, 6.0, 301)
    m = Motion("0.015*sin(pi*t/6)**2*sin(2*pi*t/1.5)", "0.22*sin(pi*t/6)**2*sin(2*pi*t/2)",
               "0.22*sin(pi*t/6)**2*cos(2*pi*t/2)").sample(t)
    out = compare_on_motion(truth, {"identified": ident.robot, "nominal": robot.config},
                            m.t, m.q, m.dq, m.ddq)
    for kind in ("force", "thrust"):
        assert out["identified"][kind]["relative_rms"] < 0.02
        assert 0.10 < out["nominal"][kind]["relative_rms"] < 0.25
    held = ident.errors()["held_out"]
    assert held["identified"]["rms_N"] < 0.5 * held["nominal"]["rms_N"]


def test_identified_robot_file_loads_plans_and_validates(robot, truth, identified, tmp_path):
    """robot.yaml from the command loads, plans an exercise through the pipeline, and its
    model agrees with its own MuJoCo prototype to round-off (the ``validate`` check) and
    with the perturbed prototype within 2 %."""
    path, _ = identified
    out = tmp_path / "id"
    assert main(["identify", str(path), "--robot", "paper", "--out", str(out)]) == 0
    for name in ("robot.yaml", "report.json", "thrust.png", "residuals.png",
                 "parameters.png"):
        assert (out / name).is_file()
    rep = json.loads((out / "report.json").read_text())
    assert rep["filter"]["method"] == "spectrum" and 2.0 < rep["filter"]["cutoff_hz"] < 200.0
    assert "link_inertia" in rep["not_excited"]
    assert rep["base_parameters"]["rank"] == 9
    assert rep["prediction"]["held_out"]["samples"] > 0
    ident_robot = load_robot(out / "robot.yaml")
    assert ident_robot.config.name == "paper-identified"
    ex = PlanningExercise.model_validate({
        "robot": str(out / "robot.yaml"), "mode": "track",
        "reference": {"type": "expression", "duration": 2.0,
                      "alpha": "0.15*sin(pi*t)**2", "beta": "0.1*sin(pi*t)"}})
    rp = prepare(ex, intervals=40)
    assert rp.plan.problem.robot.config == ident_robot.config
    d = rp.plan.dense
    k = slice(None, None, 50)
    model = ident_robot.inverse_dynamics(d.q[k], d.dq[k], d.ddq[k])
    own = Prototype(ident_robot.config).inverse_dynamics(d.t[k], d.q[k], d.dq[k], d.ddq[k])
    assert np.abs(model - own.force).max() <= 1e-6 * np.abs(own.force).max()
    true = Prototype(truth).inverse_dynamics(d.t[k], d.q[k], d.dq[k], d.ddq[k]).force
    err = np.sqrt(np.mean((model - true) ** 2)) / np.sqrt(np.mean(true**2))
    assert err < 0.02
