"""Identification of the robot's dynamic parameters from its logs, and optimal excitation.

The chain (docs/identification.md): a log (:mod:`~prs3opt.identification.log`) gives the
motion (:mod:`~prs3opt.identification.states`), the exact regressor of the thrust
(:mod:`~prs3opt.identification.regressor`) and a physically consistent fit of the parameters
(:mod:`~prs3opt.identification.fit`, :mod:`~prs3opt.identification.identify`); the optimal
excitation (:mod:`~prs3opt.identification.excitation`) designs the motion to log; the virtual
lab (:mod:`~prs3opt.identification.synthetic`) makes logs from a perturbed MuJoCo prototype.

Examples
--------
>>> from prs3opt import load_robot  # doctest: +SKIP
>>> from prs3opt.identification import read_log, identify, identification_files, write_files
>>> ident = identify(read_log("log.csv"), load_robot("paper"))  # doctest: +SKIP
>>> write_files(identification_files(ident), "out/identified")  # doctest: +SKIP
"""

from prs3opt.identification.excitation import (
    Excitation,
    ExcitationDesign,
    FourierMotion,
    condition_number,
    design_excitation,
    multisine,
    plan_excitation,
    structural_base,
)
from prs3opt.identification.fit import Fit, FitError, fit_parameters
from prs3opt.identification.identify import Identification, identify, prediction_error
from prs3opt.identification.log import (
    LOG_COLUMNS,
    Log,
    LogError,
    check_log,
    log_csv_text,
    log_parquet_bytes,
    read_log,
)
from prs3opt.identification.outputs import (
    excitation_files,
    identification_files,
    robot_yaml,
    write_files,
)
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
from prs3opt.identification.states import CutoffChoice, States, choose_cutoff, estimate_states
from prs3opt.identification.synthetic import (
    LabRun,
    compare_on_motion,
    parameter_differences,
    perturbed_robot,
    prototype_mjcf,
    run_experiment,
)

__all__ = [
    "LOG_COLUMNS",
    "NAMES",
    "PARAMETERS",
    "BaseParameters",
    "CutoffChoice",
    "Excitation",
    "ExcitationDesign",
    "Fit",
    "FitError",
    "FourierMotion",
    "Identification",
    "LabRun",
    "Log",
    "LogError",
    "Parameter",
    "Regressor",
    "States",
    "base_parameters",
    "check_log",
    "choose_cutoff",
    "compare_on_motion",
    "condition_number",
    "config_with_parameters",
    "design_excitation",
    "estimate_states",
    "excitation_files",
    "fit_parameters",
    "identification_files",
    "identify",
    "log_csv_text",
    "log_parquet_bytes",
    "multisine",
    "parameter_differences",
    "parameter_scales",
    "parameter_vector",
    "perturbed_robot",
    "physical_constraints",
    "plan_excitation",
    "prediction_error",
    "prototype_mjcf",
    "read_log",
    "regressor",
    "robot_yaml",
    "run_experiment",
    "structural_base",
    "write_files",
]
