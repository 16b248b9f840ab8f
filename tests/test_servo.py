"""Servo design and closed loop: margins rebuilt independently with python-control, the
drive model against the robot's dynamics, tracking, saturation reported.

The design target is the one of docs/control.md: phase margin >= 45 deg and gain margin
>= 6 dB over the reflected-mass range of the exercise.
"""

from __future__ import annotations

import json
import warnings

import control as ct
import matplotlib.pyplot as plt
import numpy as np
import pytest

from prs3opt.config import load_patient_config
from prs3opt.model.load import Load
from prs3opt.model.robot import load_robot
from prs3opt.motion import Motion
from prs3opt.outputs import write_servo
from prs3opt.servo import (
    design_gains,
    design_servo,
    drive_dynamics,
    plant_model,
    servo_study,
    simulate_servo,
)
from prs3opt.stream import smooth_setpoints

DT = 1e-3
PM_TARGET, GM_TARGET = 45.0, 6.0


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def load() -> Load:
    return Load.from_patient(load_patient_config("default"))


@pytest.fixture(scope="module")
def setpoints(robot, load):
    """A minimum-jerk tilt to beta = 0.2 rad and back with alpha = 0.1 rad, 2 s, at rest at
    both ends: beta = 0.2 s(t), s the quintic 'smootherstep' of sin^2(pi t / 2)."""
    u = "sin(pi*t/2)**2"
    s_expr = f"(10*({u})**3 - 15*({u})**4 + 6*({u})**5)"
    m = Motion(0, f"0.1*{s_expr}", f"0.2*{s_expr}").sample(np.linspace(0.0, 2.0, 2001))
    s = robot.slider_motion(m.q, m.dq, m.ddq, m.dddq)
    return smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH, load=load, seed=m.q[0])


@pytest.fixture(scope="module")
def design(robot, setpoints, load):
    return design_servo(plant_model(robot, setpoints.q, load))


def test_reflected_inertia_from_the_drive_data(robot, setpoints, load):
    plant = plant_model(robot, setpoints.q, load)
    # (1.8e-5 + 0.8e-5) kg m^2 (2 pi / 0.010 m)^2, configs/robot/paper.yaml
    assert plant.reflected_inertia == pytest.approx(2.6e-5 * (2 * np.pi / 0.010) ** 2)
    mm = plant.mechanism_mass
    # at least the slider's own 0.22 kg, at most the whole moving mass with the payload
    total = 5.514 + 3 * (0.624 + 0.22) + 1.5
    assert (mm > 0.22).all() and (mm < total).all()
    assert (mm[:, 0] <= mm[:, 1]).all() and (mm[:, 1] <= mm[:, 2]).all()


def test_gains_place_a_triple_pole():
    m, b, w = 12.0, 40.0, 80.0
    kp, kv, ki = design_gains(m, b, w)
    assert kv == pytest.approx(3 * m * w - b)
    assert kp == pytest.approx(3 * m * w**2)
    assert ki == pytest.approx(m * w**3)


def _independent_loop(kp, kv, ki, mass, friction):
    """L(z) built here from python-control blocks: PID on the error with the integral by
    forward Euler and the rate by backward difference, one sample of delay, ZOH plant."""
    z = ct.tf([1, 0], [1], DT)
    controller = kp + ki * DT / (z - 1) + kv * (1 - z**-1) / DT
    plant = ct.c2d(ct.tf([1], [mass, friction, 0]), DT, "zoh")
    return controller * plant * z**-1


def test_design_meets_margins_over_the_mass_range(design, robot):
    assert design.meets_target
    b = robot.config.drive.viscous_friction
    for m in design.plant.masses:
        loop = _independent_loop(design.kp, design.kv, design.ki, m, b)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm, pm, _, _, _, _ = ct.stability_margins(loop, returnall=True)
        gm_db = 20 * np.log10(np.atleast_1d(gm))
        assert np.min(np.atleast_1d(pm)) >= PM_TARGET
        assert gm_db[gm_db > 0].min() >= GM_TARGET  # gain increase
        assert gm_db[gm_db < 0].max() <= -GM_TARGET  # gain decrease (integral action)
        closed = ct.feedback(loop, 1)
        assert np.abs(closed.poles()).max() < 1.0
    bw = [m.bandwidth for m in design.margins]
    assert all(5.0 < x < 500.0 for x in bw)


def test_drive_dynamics_against_the_robot(robot, rng):
    """With m_r = b = 0 the drive model is the robot's forward dynamics; with them, the
    force reaching the mechanism, u - b dH - m_r ddH, satisfies the inverse dynamics."""
    f = drive_dynamics(robot)
    q = rng.uniform([-0.02, -0.2, -0.2], [0.02, 0.2, 0.2], (5, 3))
    dq = rng.uniform(-0.5, 0.5, (5, 3))
    u = rng.uniform(10.0, 60.0, (5, 3))
    load = Load.from_patient(load_patient_config("default"))
    for i in range(5):
        # the ankle's passive moment depends on the state: the load vector at this state
        lv = robot.load_vectors(load, 1, None, q[i:i + 1], dq[i:i + 1])[0]
        ddq0 = f(q[i], dq[i], u[i], lv, 0.0, 0.0, 0.0).full().ravel()
        ref = robot.forward_dynamics(q[i], dq[i], u[i],
                                     load=Load.from_patient(load_patient_config("default")))
        np.testing.assert_allclose(ddq0, ref[0], rtol=1e-9, atol=1e-9)
        m_r, b = 10.0, 40.0
        ddq = f(q[i], dq[i], u[i], lv, m_r, b, 0.0).full().ravel()
        sm = robot.slider_motion(q[i], dq[i], ddq)
        force = robot.inverse_dynamics(q[i], dq[i], ddq,
                                       load=Load.from_patient(load_patient_config("default")))
        np.testing.assert_allclose(force[0], u[i] - b * sm.dH[0] - m_r * sm.ddH[0],
                                   rtol=1e-9, atol=1e-8)


def test_closed_loop_tracks_with_exact_feedforward(robot, setpoints, design):
    tr = simulate_servo(robot, setpoints, design)
    assert not tr.is_saturated
    # the model, feedforward and plant are the same: only the RK4 and ZOH errors remain
    assert np.abs(tr.error_H).max() < 1e-6  # 1 um
    assert np.abs(tr.error_q[:, 1:]).max() < 1e-5  # rad


def test_closed_loop_rejects_a_load_mismatch(robot, setpoints, design):
    """Feedforward computed with the patient's foot, the simulated robot carries none:
    the feedback alone absorbs a 1.5 kg (15 N) difference in weight. Stated bound:
    0.1 mm at the sliders, 0.02 deg on the platform angles."""
    tr = simulate_servo(robot, setpoints, design, load=Load())
    stats = tr.stats()
    assert max(stats["slider_error_max_mm"]) < 0.1
    assert max(stats["alpha_beta_error_max_deg"]) < 0.02
    assert max(stats["slider_error_max_mm"]) > 1e-4  # the mismatch is felt
    # integral action: the error decays to zero once the motion is over
    assert np.abs(tr.error_H[-1]).max() < 0.02 * np.abs(tr.error_H).max()


def test_rk4_substeps_converged(robot, setpoints, design):
    coarse = simulate_servo(robot, setpoints, design, load=Load(), substeps=1)
    fine = simulate_servo(robot, setpoints, design, load=Load(), substeps=4)
    assert np.abs(coarse.H - fine.H).max() < 1e-9


def test_saturation_is_reported(robot, setpoints, load, tmp_path):
    """With the peak thrust lowered below the feedforward's peak the drives saturate:
    the study reports it (flag and count), it does not raise and does not hide it."""
    peak = np.abs(setpoints.thrust).max()
    cfg = robot.config.model_copy(update={
        "drive": robot.config.drive.model_copy(update={"force_limit": 0.95 * peak})})
    weak = load_robot(cfg, compiled=False)
    report = servo_study(weak, setpoints, load)
    assert report.tracking.is_saturated
    assert report.tracking.saturated_cycles > 0
    assert not report.ok
    assert np.abs(report.tracking.thrust).max() <= 0.95 * peak + 1e-9
    files = write_servo(report, tmp_path)
    data = json.loads(files["servo.json"].read_text())
    assert data["tracking"]["saturated"] is True
    assert data["tracking"]["saturated_cycles"] == report.tracking.saturated_cycles
    assert data["design"]["meets_target"] is True
    for key in ("step", "bode", "tracking", "thrust"):
        assert files[f"servo_{key}.png"].stat().st_size > 1000
