"""The robot's model: the 3-PRS chain, its dynamics, the patient's load and the Robot object.

- :mod:`~prs3opt.model.geometry`: the chain as CasADi expressions (inverse kinematics,
  parasitic motion, Jacobian);
- :mod:`~prs3opt.model.dynamics`: the Lagrangian model (M, h, g, inverse and forward
  dynamics, external wrench);
- :mod:`~prs3opt.model.symbolic`: the named CasADi Functions of one robot config, built once
  and cached; :mod:`~prs3opt.model.cache`: the same compiled to C and cached on disk;
- :mod:`~prs3opt.model.load`: the patient's payload, wrench and passive ankle as load vectors;
- :mod:`~prs3opt.model.robot`: :class:`Robot`, the public object every other layer uses
  (kinematics, workspace margins, dynamics, vectorised over samples).
"""

from prs3opt.model.load import Load, ankle_moment
from prs3opt.model.robot import (
    ForwardKinematics,
    InverseKinematics,
    Robot,
    SliderMotion,
    load_robot,
)
from prs3opt.model.symbolic import SymbolicModel, symbolic_model

__all__ = [
    "ForwardKinematics",
    "InverseKinematics",
    "Load",
    "Robot",
    "SliderMotion",
    "SymbolicModel",
    "ankle_moment",
    "load_robot",
    "symbolic_model",
]
