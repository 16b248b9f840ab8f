"""The CVODES simulator of the model's forward dynamics."""

from __future__ import annotations

import numpy as np
import pytest

from prs3opt.model.robot import load_robot
from prs3opt.simulation import Simulator


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


def test_free_fall_conserves_energy(robot) -> None:
    """With no actuator force the mechanism falls; T + V stays constant (drift < 1e-6)."""
    sim = Simulator(robot)
    t = np.linspace(0.0, 0.08, 41)
    res = sim.run(t, [0.0, 0.08, -0.05], [0.0, 0.3, 0.2], np.zeros((t.size, 3)))
    kin, pot, _ = robot.energy(res.q, res.dq)
    energy = kin + pot
    assert kin[-1] > 10 * kin[0]  # it really moved: kinetic energy grew from the fall
    assert np.abs(energy - energy[0]).max() < 1e-6 * np.abs(kin).max()


def test_simulation_follows_inverse_dynamics(robot) -> None:
    """Forces from inverse dynamics of a smooth motion, applied with a fine zero-order hold,
    reproduce the motion (the hold error is O(dt) in acceleration, O(dt) in position)."""
    sim = Simulator(robot)
    t = np.linspace(0.0, 0.5, 2001)
    q = np.column_stack([0.01 * np.sin(2 * t), 0.1 * np.sin(3 * t), 0.05 * (1 - np.cos(3 * t))])
    dq = np.column_stack([0.02 * np.cos(2 * t), 0.3 * np.cos(3 * t), 0.15 * np.sin(3 * t)])
    mid = 0.5 * (t[1:] + t[:-1])  # forces at interval midpoints: second-order hold error
    qm = np.column_stack([0.01 * np.sin(2 * mid), 0.1 * np.sin(3 * mid),
                          0.05 * (1 - np.cos(3 * mid))])
    dqm = np.column_stack([0.02 * np.cos(2 * mid), 0.3 * np.cos(3 * mid),
                           0.15 * np.sin(3 * mid)])
    ddqm = np.column_stack([-0.04 * np.sin(2 * mid), -0.9 * np.sin(3 * mid),
                            0.45 * np.cos(3 * mid)])
    force = robot.inverse_dynamics(qm, dqm, ddqm)
    res = sim.run(t, q[0], dq[0], np.vstack([force, force[-1]]))
    assert np.abs(res.q - q).max() < 1e-5
    assert np.abs(res.dq - dq).max() < 1e-4
