"""The paper's experiment: kinematics, inverse dynamics and validation of a prescribed motion."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prs3opt.config import ExerciseConfig, load_exercise_config, load_patient_config
from prs3opt.model.load import Load
from prs3opt.model.robot import InverseKinematics, Robot, SliderMotion, load_robot
from prs3opt.motion import Motion, MotionSamples

__all__ = [
    "KINEMATICS_HEADER",
    "TRAJECTORY_HEADER",
    "Experiment",
    "load_experiment",
    "kinematics_table",
    "trajectory_table",
]

_BASE = ["t", "z", "alpha", "beta", "dz", "dalpha", "dbeta", "ddz", "ddalpha", "ddbeta",
         "x", "y", "gamma", "H1", "H2", "H3", "dH1", "dH2", "dH3", "ddH1", "ddH2", "ddH3"]
#: Columns of kinematics.csv (SI units).
KINEMATICS_HEADER = [*_BASE, "theta1", "theta2", "theta3"]
#: Columns of trajectory.csv (SI units; forces in N).
TRAJECTORY_HEADER = [*_BASE, "F1", "F2", "F3", "theta1", "theta2", "theta3"]


@dataclass(frozen=True)
class Experiment:
    """A prescribed motion on a robot, with an optional patient load, sampled and checked."""

    config: ExerciseConfig
    robot: Robot
    load: Load
    samples: MotionSamples
    ik: InverseKinematics
    sliders: SliderMotion

    @property
    def t(self) -> np.ndarray:
        """Sample times, s."""
        return self.samples.t

    def forces(self, compiled: bool | None = None) -> np.ndarray:
        """Actuator forces along the motion with the patient load, (N, 3), N."""
        s = self.samples
        return self.robot.inverse_dynamics(s.q, s.dq, s.ddq, self.load, s.t, compiled=compiled)


def load_experiment(path: str | Path, *, check: bool = True) -> Experiment:
    """Load an exercise file with a ``motion:`` block, sample it and check the workspace.

    Raises
    ------
    ConfigError
        Invalid file, robot or patient.
    WorkspaceError
        A sample leaves the workspace (names the first bad sample).
    """
    cfg = load_exercise_config(path)
    here = Path(cfg.source).parent
    from prs3opt.config import resolve_config

    robot = load_robot(resolve_config(cfg.robot, "robot", relative_to=here))
    patient = None if cfg.patient is None else load_patient_config(cfg.patient, relative_to=here)
    motion = Motion.from_config(cfg.motion, where=f"{cfg.source}: motion")
    t = np.linspace(0.0, cfg.motion.duration, cfg.motion.samples)
    samples = motion.sample(t)
    if check:
        robot.check_workspace(t, samples.q)
    ik = robot.inverse_kinematics(*samples.q.T)
    sliders = robot.slider_motion(samples.q, samples.dq, samples.ddq, samples.dddq)
    return Experiment(cfg, robot, Load.from_patient(patient), samples, ik, sliders)


def _base_columns(e: Experiment) -> list[np.ndarray]:
    s, k, m = e.samples, e.ik, e.sliders
    return [s.t[:, None], s.q, s.dq, s.ddq, k.x[:, None], k.y[:, None], k.gamma[:, None],
            m.H, m.dH, m.ddH]


def kinematics_table(e: Experiment) -> np.ndarray:
    """The rows of kinematics.csv, (N, len(KINEMATICS_HEADER))."""
    return np.hstack([*_base_columns(e), e.ik.theta])


def trajectory_table(e: Experiment, forces: np.ndarray) -> np.ndarray:
    """The rows of trajectory.csv, (N, len(TRAJECTORY_HEADER))."""
    return np.hstack([*_base_columns(e), forces, e.ik.theta])
