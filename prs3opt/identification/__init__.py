"""Identification of the robot's dynamic parameters from its logs, and optimal excitation.

The chain (docs/identification.md): a log (:mod:`~prs3opt.identification.log`) gives the
motion (:mod:`~prs3opt.identification.states`), the exact regressor of the thrust
(:mod:`~prs3opt.identification.regressor`) and a physically consistent fit of the parameters
(:mod:`~prs3opt.identification.fit`, :mod:`~prs3opt.identification.workflow`); the optimal
excitation (:mod:`~prs3opt.identification.excitation`) designs the motion to log; the virtual
lab (:mod:`~prs3opt.identification.synthetic`) makes logs from a perturbed MuJoCo prototype.

Examples
--------
>>> from prs3opt import load_robot  # doctest: +SKIP
>>> from prs3opt.identification import read_log, identify, identification_files, write_files
>>> ident = identify(read_log("log.csv"), load_robot("paper"))  # doctest: +SKIP
>>> write_files(identification_files(ident), "out/identified")  # doctest: +SKIP

The names below are imported from their modules on first use (PEP 562), so that reading
:mod:`prs3opt.identification.options` (the command line does) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Public name -> module of prs3opt.identification that defines it.
_EXPORTS = {
    "BaseParameters": "regressor",
    "CutoffChoice": "states",
    "Excitation": "excitation",
    "ExcitationDesign": "excitation",
    "Fit": "fit",
    "FitError": "fit",
    "FourierMotion": "excitation",
    "Identification": "workflow",
    "LOG_COLUMNS": "log",
    "LabRun": "synthetic",
    "Log": "log",
    "LogError": "log",
    "NAMES": "parameters",
    "PARAMETERS": "parameters",
    "Parameter": "parameters",
    "Regressor": "regressor",
    "States": "states",
    "base_parameters": "regressor",
    "check_log": "log",
    "choose_cutoff": "states",
    "compare_on_motion": "synthetic",
    "condition_number": "excitation",
    "config_with_parameters": "parameters",
    "design_excitation": "excitation",
    "estimate_states": "states",
    "excitation_files": "outputs",
    "fit_parameters": "fit",
    "identification_files": "outputs",
    "identify": "workflow",
    "log_csv_text": "log",
    "log_parquet_bytes": "log",
    "multisine": "excitation",
    "parameter_differences": "synthetic",
    "parameter_scales": "parameters",
    "parameter_vector": "parameters",
    "perturbed_robot": "synthetic",
    "physical_constraints": "parameters",
    "plan_excitation": "excitation",
    "prediction_error": "workflow",
    "prototype_mjcf": "synthetic",
    "read_log": "log",
    "thrust_regressor": "regressor",
    "robot_yaml": "outputs",
    "run_experiment": "synthetic",
    "structural_base": "excitation",
    "write_files": "outputs",
}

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
    "thrust_regressor",
    "robot_yaml",
    "run_experiment",
    "structural_base",
    "write_files",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
