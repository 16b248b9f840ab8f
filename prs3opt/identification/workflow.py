"""From a log to an identified robot: states, regressor, fit, held-out prediction.

``identify(log, robot)`` runs the whole chain on a log of a robot whose platform carries no
load: the log is checked against the robot (:func:`~prs3opt.identification.log.check_log`),
the motion is estimated from the encoder heights (:mod:`~prs3opt.identification.states`), the
regressor is evaluated at every kept sample (:mod:`~prs3opt.identification.regressor`), the
parameters are fitted on the first part of the log (:mod:`~prs3opt.identification.fit`), and
the identified robot predicts the held-out last part, next to the nominal robot's prediction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from prs3opt.config import RobotConfig
from prs3opt.identification.fit import Fit, fit_parameters
from prs3opt.identification.log import Log, LogError, check_log
from prs3opt.identification.options import DEFAULT_HOLDOUT, MAX_RELATIVE_ERROR
from prs3opt.identification.parameters import (
    PARAMETERS,
    config_with_parameters,
    parameter_scales,
    parameter_vector,
)
from prs3opt.identification.regressor import thrust_regressor
from prs3opt.identification.states import States, estimate_states
from prs3opt.model.robot import Robot

__all__ = ["Identification", "identify", "prediction_error"]



def prediction_error(predicted: np.ndarray, measured: np.ndarray) -> dict[str, float]:
    """RMS error (N) and RMS error relative to the RMS of ``measured`` (1)."""
    err = np.asarray(predicted) - np.asarray(measured)
    rms = float(np.sqrt(np.mean(err**2)))
    scale = float(np.sqrt(np.mean(np.asarray(measured) ** 2)))
    return {"rms_N": rms, "relative_rms": rms / scale if scale > 0 else float("nan"),
            "max_abs_N": float(np.abs(err).max())}


@dataclass(frozen=True, eq=False)
class Identification:
    """The result of :func:`identify`.

    Attributes
    ----------
    log : Log
        The log.
    nominal : RobotConfig
        The robot it was identified from.
    robot : RobotConfig
        The identified robot (same schema; loads with :func:`prs3opt.load_robot`).
    states : States
        The estimated motion at the kept samples.
    fit : Fit
        Parameters, standard errors, base parameters.
    train : numpy.ndarray of int
        Positions (into ``states``) of the fitted samples.
    test : numpy.ndarray of int
        Positions of the held-out samples (may be empty).
    predicted, nominal_predicted : numpy.ndarray, shape (M, 3)
        Thrust predicted by the identified and by the nominal robot at every kept sample, N.
    measured : numpy.ndarray, shape (M, 3)
        The logged thrust at the kept samples, N.
    wall_time : float
        Seconds taken.
    """

    log: Log
    nominal: RobotConfig
    robot: RobotConfig
    states: States
    fit: Fit
    train: np.ndarray
    test: np.ndarray
    predicted: np.ndarray
    nominal_predicted: np.ndarray
    measured: np.ndarray
    wall_time: float

    def errors(self) -> dict[str, Any]:
        """Prediction errors of both robots on the fitted and the held-out samples."""
        out: dict[str, Any] = {}
        for part, idx in (("fit", self.train), ("held_out", self.test)):
            if idx.size:
                out[part] = {
                    "samples": int(idx.size),
                    "identified": prediction_error(self.predicted[idx], self.measured[idx]),
                    "nominal": prediction_error(self.nominal_predicted[idx],
                                                self.measured[idx]),
                }
        return out

    def report(self) -> dict[str, Any]:
        """The content of report.json."""
        f = self.fit
        params = []
        for k, p in enumerate(PARAMETERS):
            params.append({
                "name": p.name, "symbol": p.symbol, "unit": p.unit, "robot_file_key": p.key,
                "nominal": float(f.nominal[k]), "identified": float(f.theta[k]),
                "standard_error": float(f.standard_errors[k]),
                "relative_standard_error": float(f.relative_errors()[k]),
                "change": (float(f.theta[k] / f.nominal[k] - 1.0) if f.nominal[k] else None),
                "estimated": bool(f.identified[k]),
                "kept_nominal_because": f.reasons.get(p.name),
            })
        b = f.base
        return {
            "log": {"source": self.log.source, "rows": int(self.log.t.size),
                    "rate_hz": self.log.rate, "duration_s": self.log.duration,
                    "kept_rows": int(self.states.t.size),
                    "first_kept_row": int(self.states.index[0]) + 1,
                    "last_kept_row": int(self.states.index[-1]) + 1,
                    "load": "none: identification logs are taken with an empty platform"},
            "nominal_robot": self.nominal.name,
            "identified_robot": self.robot.name,
            "filter": self.states.cutoff.to_dict(),
            "parameters": params,
            "not_excited": list(f.unexcited),
            "base_parameters": {
                "rank": b.rank,
                "combinations": b.describe(),
                "values": b.values(f.theta).tolist(),
                "column_norms_after_pivoting_N": b.diagonal.tolist(),
                "method": "QR with column pivoting of the stacked regressor, columns scaled"
                          " by the nominal parameters (scipy.linalg.qr)",
            },
            "fit": {"rows": f.rows, "residual_rms_N": f.residual_rms,
                    "physically_consistent_by": ("IPOPT QP (least squares broke a physical"
                                                 " constraint)" if f.constrained
                                                 else "least squares (already consistent)"),
                    "active_constraints": list(f.active),
                    "max_relative_standard_error": f.max_relative_error},
            "prediction": self.errors(),
            "wall_time_s": self.wall_time,
        }


def identify(log: Log, robot: Robot, *, holdout: float = DEFAULT_HOLDOUT,
             cutoff: float | None = None, max_relative_error: float = MAX_RELATIVE_ERROR,
             name: str | None = None) -> Identification:
    """Identify a robot's dynamic parameters from a log.

    Parameters
    ----------
    log : Log
        The log (no load on the platform).
    robot : Robot
        The nominal robot: geometry, gravity and limits, and the values kept for the
        parameters the log does not excite.
    holdout : float
        Fraction of the kept samples, at the log's end, held out of the fit (0 <= . < 0.9).
    cutoff : float, optional
        The filter's cut-off, Hz (default: chosen from the data).
    max_relative_error : float
        Largest relative standard error of an identified parameter.
    name : str, optional
        Name of the identified robot (default ``<nominal>-identified``).

    Returns
    -------
    Identification

    Raises
    ------
    LogError
        A log that leaves the stroke or the drive's thrust, or whose heights have no pose.
    ConfigError
        A bad option.
    """
    started = time.perf_counter()
    if not 0.0 <= holdout < 0.9:
        raise LogError(f"--holdout {holdout:g}: allowed 0 <= holdout < 0.9")
    check_log(log, robot.config)
    states = estimate_states(log, robot, cutoff=cutoff)
    Y = thrust_regressor(robot).evaluate(states.q, states.dq, states.ddq)
    measured = log.u[states.index]
    m = states.t.size
    split = m - int(round(holdout * m))
    train, test = np.arange(split), np.arange(split, m)
    if train.size < 50:
        raise LogError(f"{log.source}: {train.size} samples left to fit; need at least 50")
    nominal = parameter_vector(robot.config)
    fit = fit_parameters(Y[train], measured[train], nominal, parameter_scales(robot.config),
                         max_relative_error=max_relative_error)
    identified = config_with_parameters(robot.config, fit.theta,
                                        name=name or f"{robot.config.name}-identified")
    return Identification(log, robot.config, identified, states, fit, train, test,
                          Y @ fit.theta, Y @ nominal, measured, time.perf_counter() - started)
