"""Shared fixtures: the paper robot, a seeded generator, and numpy references typed from MODEL.md.

Nothing here calls prs3opt to obtain an expected value: the numbers are MODEL.md's table and
the helpers rebuild the geometry with numpy from the conventions written out below.
"""

from __future__ import annotations

import numpy as np
import pytest

from prs3opt.config import load_robot_config
from prs3opt.model.robot import Robot, load_robot

# MODEL.md, "Parameters of the paper's robot (Table 1 in SI)", typed by hand.
PAPER = {
    "r": 0.150, "R": 0.250, "L": 0.250,
    "m_N": 5.514, "m_L": 0.624, "m_h": 0.22,
    "J_L": 1.150e-3, "J_N": (3.110e-3, 3.110e-3, 6.200e-3), "g": 9.81,
}
PHI = np.deg2rad([0.0, 120.0, 240.0])  # rail angles
E_R = np.stack([np.cos(PHI), np.sin(PHI), np.zeros(3)], axis=1)  # (3, 3): row i = radial unit
U_T = np.stack([-np.sin(PHI), np.cos(PHI), np.zeros(3)], axis=1)  # row i = revolute axis u_i

# Coefficients of the 8th-order central first difference, f'(t) ~ sum_k c_k f(t + k h) / h.
FD8 = {1: 4 / 5, 2: -1 / 5, 3: 4 / 105, 4: -1 / 280}


def rot_xyz(a, b, g) -> np.ndarray:
    """R = Rx(a) Ry(b) Rz(g) written out element by element, shape (N, 3, 3)."""
    a, b, g = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (a, b, g))
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    out = np.empty(a.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = cb * cg, -cb * sg, sb
    out[..., 1, 0] = ca * sg + sa * sb * cg  # MODEL.md: the paper prints a minus here
    out[..., 1, 1] = ca * cg - sa * sb * sg
    out[..., 1, 2] = -sa * cb
    out[..., 2, 0] = sa * sg - ca * sb * cg
    out[..., 2, 1] = sa * cg + ca * sb * sg
    out[..., 2, 2] = ca * cb
    return out


def d_dt(f, t: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """8th-order central difference of an array-valued f(t) (first axis: samples)."""
    return sum(c * (f(t + k * h) - f(t - k * h)) for k, c in FD8.items()) / h


def bodies(robot: Robot, q: np.ndarray) -> dict[str, np.ndarray]:
    """Points of every body at poses q (N, 3), rebuilt with numpy from the IK's x, y, gamma, H.

    Returns p (N,3), R (N,3,3), N and Q (N,3 legs,3), link centroids C, H (N,3), theta (N,3).
    """
    q = np.atleast_2d(q)
    k = robot.inverse_kinematics(q[:, 0], q[:, 1], q[:, 2])
    rot = rot_xyz(q[:, 1], q[:, 2], k.gamma)
    p = np.column_stack([k.x, k.y, q[:, 0]])
    n = p[:, None, :] + PAPER["r"] * np.einsum("nij,kj->nki", rot, E_R)
    big_q = PAPER["R"] * E_R[None, :, :] + k.H[:, :, None] * np.array([0.0, 0.0, 1.0])
    return {"p": p, "R": rot, "N": n, "Q": big_q, "C": 0.5 * (n + big_q), "H": k.H,
            "theta": k.theta, "k": k}


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """Poses (z, alpha, beta) uniform in |z| <= 0.04 m, |alpha|, |beta| <= 0.3 rad."""
    return rng.uniform([-0.04, -0.3, -0.3], [0.04, 0.3, 0.3], size=(n, 3))


@pytest.fixture(scope="session")
def robot() -> Robot:
    """The paper's robot on the CasADi virtual machine (no compilation needed)."""
    return load_robot("paper", compiled=False)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


def robot_without(*keys: str, compiled: bool = True) -> Robot:
    """The paper robot with some hardware limits left out, as a robot file may leave them out
    (an exercise may only tighten the robot's limits, never drop one)."""
    cfg = load_robot_config("paper")
    limits = cfg.limits.model_copy(update=dict.fromkeys(keys))
    return load_robot(cfg.model_copy(update={"limits": limits}), compiled=compiled)
