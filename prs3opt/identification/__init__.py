"""Identification of the robot's dynamic parameters from its logs, and optimal excitation."""

from prs3opt.identification.parameters import (
    NAMES,
    PARAMETERS,
    Parameter,
    config_with_parameters,
    parameter_scales,
    parameter_vector,
    physical_constraints,
)
from prs3opt.identification.regressor import (
    BaseParameters,
    Regressor,
    base_parameters,
    regressor,
)

__all__ = [
    "NAMES",
    "PARAMETERS",
    "Parameter",
    "BaseParameters",
    "Regressor",
    "base_parameters",
    "config_with_parameters",
    "parameter_scales",
    "parameter_vector",
    "physical_constraints",
    "regressor",
]
