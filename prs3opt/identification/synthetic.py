"""A virtual lab: a perturbed MuJoCo prototype with real drives, run under servo control and logged.

The prototype is the MuJoCo model of :func:`prs3opt.oracles.mjcf.build_mjcf` for a robot whose
parameters differ from the nominal ones (:func:`perturbed_robot`), with the drives added on the
slide joints in the MJCF text: ``armature`` = m_r (the reflected rotor inertia adds m_r to the
slider's diagonal of MuJoCo's mass matrix), ``damping`` = b (viscous friction) and
``frictionloss`` = F_c (MuJoCo's dry friction, a soft constraint bounded by F_c: not the
tanh of the identification model, which is one of the model errors the identification
meets). The equality constraints are stiffened to the integration step.

:func:`run_experiment` follows a setpoint stream with the project's servo (feedforward thrust of
the stream, computed with the *nominal* model, plus the designed feedback on the encoder
reading), integrated with MuJoCo's RK4. The current loop is modelled as reaching each command
one control cycle after it is computed, linearly (a first-order hold): the thrust is
continuous, so the thrust logged at t_k is the thrust acting at t_k. The logger rounds the
encoder heights to the encoder's resolution and adds white Gaussian noise to the thrusts.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from prs3opt.config import RobotConfig
from prs3opt.identification.log import Log
from prs3opt.identification.parameters import (
    PARAMETERS,
    config_with_parameters,
    parameter_vector,
)
from prs3opt.oracles.mjcf import build_mjcf
from prs3opt.oracles.prototype import Prototype
from prs3opt.servo import ServoDesign
from prs3opt.stream import Setpoints

__all__ = [
    "perturbed_robot",
    "prototype_mjcf",
    "LabRun",
    "run_experiment",
    "parameter_differences",
    "compare_on_motion",
]

#: Near-rigid equality impedance (solimp) in the lab's simulation.
_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)


def perturbed_robot(config: RobotConfig, *, low: float = 0.10, high: float = 0.30,
                    coulomb: float = 3.0, seed: int = 0) -> RobotConfig:
    """A robot whose dynamic parameters differ from the nominal ones by 10-30 %.

    Every parameter with a non-zero nominal value is multiplied by 1 + s d, d uniform in
    [low, high] and s a random sign; a zero Coulomb friction becomes ``coulomb`` (N). Draws
    that break the platform's triangle inequality are drawn again.

    Parameters
    ----------
    config : RobotConfig
        The nominal robot.
    low, high : float
        Range of the relative change.
    coulomb : float
        Coulomb friction where the nominal has none, N.
    seed : int
        Seed of the random draw.
    """
    rng = np.random.default_rng(seed)
    nominal = parameter_vector(config)
    for _ in range(1000):
        change = rng.uniform(low, high, nominal.size) * rng.choice([-1.0, 1.0], nominal.size)
        theta = nominal * (1.0 + change)
        if nominal[9] == 0.0:
            theta[9] = coulomb
        jx, jy, jz = theta[4:7]
        if jx + jy >= jz and jy + jz >= jx and jz + jx >= jy:
            return config_with_parameters(config, theta, name=f"{config.name}-perturbed")
    raise ValueError("no perturbation satisfying the triangle inequality was drawn")


def prototype_mjcf(config: RobotConfig) -> str:
    """The MJCF of the robot's prototype with its drives on the slide joints.

    ``armature`` = m_r (kg), ``damping`` = b (N s/m), ``frictionloss`` = F_c (N) on
    ``slide1..3``; everything else is :func:`prs3opt.oracles.mjcf.build_mjcf`.
    """
    root = ET.fromstring(build_mjcf(config))
    d = config.drive
    found = 0
    for joint in root.iter("joint"):
        if joint.get("name", "").startswith("slide"):
            joint.set("armature", repr(float(d.reflected_inertia())))
            joint.set("damping", repr(float(d.viscous_friction)))
            joint.set("frictionloss", repr(float(d.coulomb_friction)))
            found += 1
    if found != 3:
        raise ValueError(f"expected three slide joints in the prototype, found {found}")
    return ET.tostring(root, encoding="unicode") + "\n"


@dataclass(frozen=True, eq=False)
class LabRun:
    """One run of the virtual lab.

    Attributes
    ----------
    log : Log
        What the lab records: quantised encoder heights and noisy thrusts.
    thrust : numpy.ndarray, shape (N, 3)
        The thrust actually acting at each sample time (noise-free), N.
    H : numpy.ndarray, shape (N, 3)
        The true slider heights, m.
    robot : RobotConfig
        The prototype's true robot.
    tracking_error : numpy.ndarray, shape (N, 3)
        True H minus the stream's H, m.
    """

    log: Log
    thrust: np.ndarray
    H: np.ndarray
    robot: RobotConfig
    tracking_error: np.ndarray


def _initial_state(config: RobotConfig, q0: np.ndarray, dq0: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    sol = Prototype(config).solve_motion(q0.reshape(1, 3), dq0.reshape(1, 3))
    return sol.qpos[0], sol.qvel[0]


def run_experiment(truth: RobotConfig, setpoints: Setpoints, design: ServoDesign, *,
                   quantum: float = 1e-6, noise: float = 0.5, seed: int = 0,
                   substeps: int = 4) -> LabRun:
    """Run the prototype of ``truth`` along a setpoint stream and log it.

    Parameters
    ----------
    truth : RobotConfig
        The prototype's (true) robot, drives included.
    setpoints : Setpoints
        The stream to follow (its thrusts are the feedforward; they come from the model that
        planned it, not from ``truth``).
    design : ServoDesign
        The feedback gains.
    quantum : float
        Encoder resolution, m (0: exact readings).
    noise : float
        Standard deviation of the thrust measurement noise, N.
    seed : int
        Seed of the noise.
    substeps : int
        RK4 steps per control cycle.

    Returns
    -------
    LabRun
    """
    rng = np.random.default_rng(seed)
    model = mujoco.MjModel.from_xml_string(prototype_mjcf(truth))
    dt = 1.0 / setpoints.rate
    h = dt / substeps
    model.opt.timestep = h
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    model.eq_solref[:] = (2.0 * h, 1.0)
    model.eq_solimp[:] = _SOLIMP
    data = mujoco.MjData(model)
    qpos, qvel = _initial_state(truth, setpoints.q[0], setpoints.dq[0])
    data.qpos[:], data.qvel[:] = qpos, qvel
    slides = [int(model.jnt_qposadr[model.joint(f"slide{i}").id]) for i in range(1, 4)]
    n = setpoints.t.size
    fmax = truth.drive.force_limit
    ff = np.vstack([setpoints.thrust[1:], setpoints.thrust[-1:]])  # thrust wanted at t_k+1
    kp, kv, ki = design.kp, design.kv, design.ki
    heights = np.zeros((n, 3))
    measured = np.zeros((n, 3))
    thrust = np.zeros((n, 3))
    sigma = np.zeros(3)
    acting = np.clip(setpoints.thrust[0], -fmax, fmax)
    err_prev = None
    for k in range(n):
        heights[k] = data.qpos[slides]
        measured[k] = np.round(heights[k] / quantum) * quantum if quantum > 0 else heights[k]
        thrust[k] = acting
        err = measured[k] - setpoints.H[k]
        rate = np.zeros(3) if err_prev is None else (err - err_prev) / dt
        raw = ff[k] - (ki * sigma + kp * err + kv * rate)
        command = np.clip(raw, -fmax, fmax)
        sigma = sigma + dt * err * (np.abs(raw) <= fmax)
        err_prev = err
        if k == n - 1:
            break
        for j in range(substeps):
            data.ctrl[:] = acting + (j + 0.5) / substeps * (command - acting)
            mujoco.mj_step(model, data)
        acting = command
    logged = thrust + noise * rng.standard_normal(thrust.shape) if noise > 0 else thrust.copy()
    log = Log(setpoints.t.copy(), measured, logged, source="<virtual lab>")
    return LabRun(log, thrust, heights, truth, heights - setpoints.H)


def parameter_differences(truth: RobotConfig, nominal: RobotConfig) -> dict[str, float]:
    """Relative difference of each parameter of ``truth`` from ``nominal`` (NaN where the
    nominal is zero)."""
    a, b = parameter_vector(truth), parameter_vector(nominal)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(b != 0, a / b - 1.0, math.nan)
    return {p.name: float(r) for p, r in zip(PARAMETERS, rel, strict=True)}


def compare_on_motion(truth: RobotConfig, candidates: dict[str, RobotConfig], t: np.ndarray,
                      q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> dict[str, Any]:
    """How well robots predict the prototype's forces and thrusts along a motion.

    The reference is independent of the analytic model: the mechanism forces F are the
    prototype's rigid inverse dynamics in MuJoCo
    (:meth:`prs3opt.oracles.prototype.Prototype.inverse_dynamics`) and the thrust adds the
    true drive terms, u = F + m_r ddH + b dH + F_c s(dH), with the prototype's slider motion. Each
    candidate's F and u are its model's
    (:meth:`prs3opt.model.robot.Robot.inverse_dynamics`,
    :meth:`prs3opt.model.robot.Robot.drive_thrust`).

    Returns
    -------
    dict
        Per candidate: ``force`` and ``thrust``, each {rms_N, relative_rms, max_abs_N}
        (relative to the RMS of the reference).
    """
    from prs3opt.drive import drive_thrust
    from prs3opt.identification.workflow import prediction_error
    from prs3opt.model.robot import load_robot

    ref = Prototype(truth).inverse_dynamics(t, q, dq, ddq)
    u_ref = drive_thrust(truth.drive, ref.force, ref.dH, ref.ddH)
    out: dict[str, Any] = {}
    for name, cfg in candidates.items():
        rob = load_robot(cfg)
        out[name] = {"force": prediction_error(rob.inverse_dynamics(q, dq, ddq), ref.force),
                     "thrust": prediction_error(rob.drive_thrust(q, dq, ddq), u_ref)}
    return out
