"""prs3opt: safe, optimal exercise trajectories for a 3-PRS ankle rehabilitation robot.

The public API for scripts::

    from prs3opt import load_robot, load_exercise
    robot = load_robot("paper")
    k = robot.inverse_kinematics(0.0, 0.1, -0.05)
"""

from importlib.metadata import version

from prs3opt.config import (
    ExerciseConfig,
    Limits,
    PatientConfig,
    RobotConfig,
    load_exercise_config,
    load_patient_config,
    load_robot_config,
)
from prs3opt.exceptions import (
    ConfigError,
    InfeasiblePlan,
    KinematicsError,
    Prs3Error,
    VerificationError,
    WorkspaceError,
)
from prs3opt.experiment import Experiment, load_experiment
from prs3opt.model.load import Load
from prs3opt.model.robot import Robot, load_robot
from prs3opt.motion import Motion
from prs3opt.outputs import write_plan, write_robot_plan
from prs3opt.pipeline import RobotPlan, prepare
from prs3opt.plan import Plan, plan_exercise
from prs3opt.tables import read_plan, read_setpoints

#: The installed distribution's version (pyproject.toml).
__version__ = version("prs3opt")

#: Load an exercise file with a motion: block, sampled and workspace-checked.
load_exercise = load_experiment

__all__ = [
    "__version__",
    "ConfigError",
    "Experiment",
    "ExerciseConfig",
    "InfeasiblePlan",
    "KinematicsError",
    "Limits",
    "Load",
    "Motion",
    "Plan",
    "RobotPlan",
    "PatientConfig",
    "Prs3Error",
    "Robot",
    "RobotConfig",
    "VerificationError",
    "WorkspaceError",
    "load_exercise",
    "load_exercise_config",
    "load_experiment",
    "load_patient_config",
    "load_robot",
    "load_robot_config",
    "plan_exercise",
    "prepare",
    "read_plan",
    "read_setpoints",
    "write_plan",
    "write_robot_plan",
]
