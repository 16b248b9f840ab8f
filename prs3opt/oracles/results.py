"""The virtual prototype's results: poses, motions, inverse dynamics and simulations.

Every array is SI (m, rad, s, N); MuJoCo's generalized coordinates are those of
:mod:`prs3opt.oracles.prototype` (per leg the slide ``slide{i}`` and the hinge ``hinge{i}``,
then the platform's free joint).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["PoseSolution", "MotionSolution", "PrototypeResult", "SimulationResult"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PoseSolution:
    """Joint configuration of the tree for N platform poses.

    Attributes
    ----------
    qpos : ndarray, (N, nq)
        MuJoCo generalized positions.
    H : ndarray, (N, 3)
        Slider heights H_i, m.
    theta : ndarray, (N, 3)
        Link angles theta_i, rad.
    parasitic : ndarray, (N, 3)
        Parasitic motions (x, y, gamma) of the platform: m, m, rad.
    residual : ndarray, (N,)
        Largest connect-constraint residual component at the solution, m.
    """

    qpos: FloatArray
    H: FloatArray
    theta: FloatArray
    parasitic: FloatArray
    residual: FloatArray


@dataclass(frozen=True, eq=False)
class MotionSolution(PoseSolution):
    """Positions, velocities and accelerations of the tree along a platform motion.

    Attributes
    ----------
    qvel, qacc : ndarray, (N, nv)
        MuJoCo generalized velocities and accelerations (free joint: linear in G, angular in D).
    dH, ddH : ndarray, (N, 3)
        Slider velocities (m/s) and accelerations (m/s^2).
    dtheta, ddtheta : ndarray, (N, 3)
        Link angular rates (rad/s) and accelerations (rad/s^2).
    dparasitic, ddparasitic : ndarray, (N, 3)
        Rates and second derivatives of (x, y, gamma): m/s, m/s, rad/s and m/s^2, m/s^2, rad/s^2.
    """

    qvel: FloatArray
    qacc: FloatArray
    dH: FloatArray
    ddH: FloatArray
    dtheta: FloatArray
    ddtheta: FloatArray
    dparasitic: FloatArray
    ddparasitic: FloatArray


@dataclass(frozen=True, eq=False)
class PrototypeResult(MotionSolution):
    """Inverse dynamics of the prototype along a motion (the exact rigid solution).

    Attributes
    ----------
    t : ndarray, (N,)
        Sample times, s.
    force : ndarray, (N, 3)
        Actuator forces F_i on the sliders along +e_z, N.
    reaction : ndarray, (N, 9)
        Spherical-joint reactions: columns 3(i-1) .. 3(i-1)+2 hold the force the platform applies
        on link i at N_i, in G, N (the link applies the opposite force on the platform).
    qfrc_ext : ndarray, (N, nv)
        Generalized force of the external wrench, N or N m.
    """

    t: FloatArray
    force: FloatArray
    reaction: FloatArray
    qfrc_ext: FloatArray


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """A forward simulation of the prototype, sampled at the requested times.

    Attributes
    ----------
    t : ndarray, (N,)
        Sample times, s.
    q : ndarray, (N, 3)
        Simulated platform pose (z, alpha, beta): m, rad, rad.
    parasitic : ndarray, (N, 3)
        Simulated (x, y, gamma): m, m, rad.
    qpos, qvel : ndarray, (N, nq) and (N, nv)
        Simulated MuJoCo state.
    violation : ndarray, (N,)
        Largest distance between the two points of a spherical joint, m.
    timestep : float
        Largest integration step used, s.
    steps : int
        Number of integration steps.
    """

    t: FloatArray
    q: FloatArray
    parasitic: FloatArray
    qpos: FloatArray
    qvel: FloatArray
    violation: FloatArray
    timestep: float
    steps: int
