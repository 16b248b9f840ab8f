"""The analytic model against the independent MuJoCo virtual prototype (below 1e-6 relative)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from prs3opt.cli import main
from prs3opt.config import Payload, Wrench
from prs3opt.model.load import Load
from prs3opt.model.robot import load_robot
from prs3opt.motion import Motion
from prs3opt.oracles.prototype import Prototype

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-6

MOTIONS = {
    "paper": ("0", "0.2*sin(pi*t)", "0.2*cos(pi*t)", 4.0, 81),
    # fast: 3 Hz tilts, accelerations of about 40 rad/s^2
    "fast": ("0", "0.12*sin(6*pi*t)", "0.1*sin(4*pi*t + 0.3)", 1.0, 61),
    # moving z and tilting together, not symmetric
    "heave": ("0.03*sin(2*pi*t)", "0.15*sin(pi*t)**2", "-0.1*t + 0.05*cos(3*t)", 2.0, 61),
}

PAYLOAD = Payload(mass=2.8, centroid=(0.06, -0.01, 0.07), inertia=(0.012, 0.035, 0.03))
WRENCH = Wrench(force=("12*sin(2*t)", "-4", "-30 - 5*cos(t)"), moment=("1.5", "0.8*sin(t)", "0"),
                point=(0.1, 0.02, 0.08), frame="platform")
WRENCH_WORLD = Wrench(force=("3", "2*t", "-25"), moment=("0", "-2", "0.3*t"),
                      point=(-0.05, 0.04, 0.1), frame="world")


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


def _compare(robot, name: str, load: Load) -> float:
    z, a, b, duration, n = MOTIONS[name]
    s = Motion(z, a, b).sample(np.linspace(0.0, duration, n))
    robot.check_workspace(s.t, s.q)
    model = robot.inverse_dynamics(s.q, s.dq, s.ddq, load, s.t)
    proto = Prototype(robot.config, load.payload)
    ref = proto.inverse_dynamics(s.t, s.q, s.dq, s.ddq, wrench=load.wrench).force
    return float(np.abs(model - ref).max() / np.abs(ref).max())


@pytest.mark.parametrize("name", sorted(MOTIONS))
def test_model_matches_prototype(robot, name: str) -> None:
    assert _compare(robot, name, Load()) < TOL


@pytest.mark.parametrize("name", sorted(MOTIONS))
@pytest.mark.parametrize("wrench", [WRENCH, WRENCH_WORLD], ids=["platform", "world"])
def test_model_matches_prototype_with_patient_load(robot, name: str, wrench: Wrench) -> None:
    assert _compare(robot, name, Load(payload=PAYLOAD, wrench=wrench)) < TOL


def test_the_comparison_can_fail(robot) -> None:
    """A prototype with a different payload disagrees far beyond the tolerance."""
    z, a, b, duration, n = MOTIONS["fast"]
    s = Motion(z, a, b).sample(np.linspace(0.0, duration, n))
    model = robot.inverse_dynamics(s.q, s.dq, s.ddq, Load(payload=PAYLOAD), s.t)
    heavier = PAYLOAD.model_copy(update={"mass": PAYLOAD.mass * 1.001})
    ref = Prototype(robot.config, heavier).inverse_dynamics(s.t, s.q, s.dq, s.ddq).force
    assert np.abs(model - ref).max() / np.abs(ref).max() > 100 * TOL


def test_validate_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "val"
    assert main(["validate", str(ROOT / "configs/exercises/paper_eq24.yaml"), "--out",
                 str(out)]) == 0
    text = capsys.readouterr().out
    assert "largest relative difference" in text and "passed" in text
    data = np.loadtxt(out / "validation.csv", delimiter=",", skiprows=1)
    assert data.shape == (401, 10)
    np.testing.assert_allclose(data[:, 7:10], data[:, 1:4] - data[:, 4:7], atol=1e-12)
    assert (out / "validation.png").stat().st_size > 1000


def test_export_mjcf_command(tmp_path: Path) -> None:
    import mujoco

    out = tmp_path / "sub" / "paper.xml"
    assert main(["export-mjcf", "paper", "--out", str(out)]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.neq == 3 and m.nu == 3
    np.testing.assert_allclose(m.body_mass.sum(), 5.514 + 3 * (0.624 + 0.22), rtol=1e-12)


ANKLE = ((5.0, 10.0), (0.1, 0.2))


def test_model_matches_prototype_with_the_passive_ankle(robot) -> None:
    """The ankle's spring and damper (a moment following the pose and rates) enter both the
    model (through the Load) and the prototype (mj_applyFT per sample) alike."""
    z, a, b, duration, n = MOTIONS["heave"]
    s = Motion(z, a, b).sample(np.linspace(0.0, duration, n))
    load = Load(payload=PAYLOAD, wrench=WRENCH, stiffness=ANKLE[0], damping=ANKLE[1])
    model = robot.inverse_dynamics(s.q, s.dq, s.ddq, load, s.t)
    proto = Prototype(robot.config, PAYLOAD)
    ref = proto.inverse_dynamics(s.t, s.q, s.dq, s.ddq, wrench=WRENCH, ankle=ANKLE).force
    scale = np.abs(ref).max()
    assert np.abs(model - ref).max() / scale < TOL
    without = proto.inverse_dynamics(s.t, s.q, s.dq, s.ddq, wrench=WRENCH).force
    assert np.abs(model - without).max() / scale > 1e3 * TOL  # the ankle matters


def test_prototype_driven_by_the_model_follows_with_the_whole_load(robot) -> None:
    """Driven by the model's forces for the full patient load, the prototype (with the same
    load applied in its simulation) stays on the motion; leaving the load out it does not."""
    z, a, b, duration, _ = MOTIONS["heave"]
    s = Motion(z, a, b).sample(np.linspace(0.0, 1.0, 1001))
    load = Load(payload=PAYLOAD, wrench=WRENCH, stiffness=ANKLE[0], damping=ANKLE[1])
    force = robot.inverse_dynamics(s.q, s.dq, s.ddq, load, s.t)
    proto = Prototype(robot.config, PAYLOAD)
    sim = proto.simulate(s.t, force, s.q[0], s.dq[0], wrench=WRENCH, ankle=ANKLE)
    drift = np.abs(sim.q - s.q)[:, 1:].max()
    # open loop, the mechanism amplifies small step errors (the load is held over each
    # 0.1 ms step): a drift of 1e-3 rad over 1 s is the bound a whole-load error would pass
    assert drift < 1e-3
    for kwargs in ({}, {"wrench": WRENCH}, {"ankle": ANKLE}):  # any part of the load left out
        part = proto.simulate(s.t, force, s.q[0], s.dq[0], **kwargs)
        assert np.abs(part.q - s.q)[:, 1:].max() > 100 * drift
