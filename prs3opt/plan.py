"""Plan an exercise: load it, diagnose it, solve the OCP, verify it densely, export it.

``plan_exercise`` writes nothing and raises before anything could be written
(InfeasiblePlan, VerificationError, ConfigError); the files of a plan are rendered and
written as a whole folder by :mod:`prs3opt.outputs` (``write_plan``).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from prs3opt.config import load_patient_config, validate_model
from prs3opt.exceptions import ConfigError
from prs3opt.exercise import (
    MODES,
    LimitOverrides,
    OcpOptions,
    PlanningExercise,
    VerifyOptions,
    check_tightens,
    combine_overrides,
    load_exercise,
    validate_overrides,
    with_patient_limits,
)
from prs3opt.model.ankle import ankle_report, ankle_target, platform_reference
from prs3opt.model.load import Load
from prs3opt.model.robot import Robot, load_robot
from prs3opt.ocp import OcpProblem, OcpSolution, check_feasibility, solve_ocp
from prs3opt.verify import Verification, verify

__all__ = ["Plan", "CSV_COLUMNS", "ANKLE_COLUMNS", "dense_csv", "plan_exercise",
           "build_problem", "exercise_reference"]

#: The columns of plan.csv, in order (the first 25 are fixed by the issue).
CSV_COLUMNS = (
    "t,z,alpha,beta,dz,dalpha,dbeta,ddz,ddalpha,ddbeta,x,y,gamma,H1,H2,H3,dH1,dH2,dH3,"
    "ddH1,ddH2,ddH3,F1,F2,F3,dddH1,dddH2,dddH3,omega,z_ref,alpha_ref,beta_ref,progress"
).split(",")


#: The columns plan.csv gains with a patient: the ankle centre's position in G, m (equal to
#: the patient's ``ankle.centre`` at the home pose).
ANKLE_COLUMNS = ("ankle_x", "ankle_y", "ankle_z")


@dataclass(frozen=True, eq=False)
class Plan:
    """A verified plan.

    Attributes
    ----------
    exercise : PlanningExercise
        The exercise planned.
    problem : OcpProblem
        The OCP (robot, reference, limits in force, load).
    solution : OcpSolution
        The solver's result (trajectory, status, iterations, times, multipliers).
    verification : Verification
        The dense check: samples and the margin of every limit.
    """

    exercise: PlanningExercise
    problem: OcpProblem
    solution: OcpSolution
    verification: Verification

    @property
    def mode(self) -> str:
        """track, time_optimal or shaped."""
        return self.problem.mode

    @property
    def duration(self) -> float:
        """Duration of the plan, s."""
        return self.solution.duration

    @property
    def dense(self):
        """The dense samples (:class:`~prs3opt.verify.DenseTrajectory`)."""
        return self.verification.dense

    def deviation(self) -> dict[str, Any]:
        """Tracking deviation from the reference (z m, alpha rad, beta rad).

        For ``track`` against q_ref(t); for the path modes against the reference pose at
        the reached progress sigma(t) (zero up to round-off: the path is kept).
        """
        d = self.dense
        err = d.q - d.q_ref
        return {"max_abs": np.abs(err).max(axis=0).tolist(),
                "rms": np.sqrt((err**2).mean(axis=0)).tolist(),
                "time_stretch": self.duration / self.problem.reference.duration}

    def report(self) -> dict[str, Any]:
        """The content of report.json."""
        s, d = self.solution, self.dense
        lo, hi = self.problem.limits.force_bounds()
        sliders = []
        for j in range(3):
            peak = float(np.abs(d.F[:, j]).max())
            sliders.append({
                "slider": j + 1, "peak_force": float(d.F[np.argmax(np.abs(d.F[:, j])), j]),
                "max_force": float(d.F[:, j].max()), "min_force": float(d.F[:, j].min()),
                "margin_to_force_max": _finite(hi[j] - d.F[:, j].max()),
                "margin_to_force_min": _finite(d.F[:, j].min() - lo[j]),
                "peak_abs_force": peak,
            })
        return {
            "exercise": self.exercise.name, "source": self.exercise.source, "mode": self.mode,
            "duration": self.duration, "reference_duration": self.problem.reference.duration,
            "objective": s.objective, "solver_status": s.status, "iterations": s.iterations,
            "solve_time": s.solve_time, "build_time": s.build_time, "warm_start": s.warm,
            "intervals": self.problem.options.intervals,
            "transcription": s.stats.get("transcription", ""), "solver_rounds": s.rounds,
            "refinements": int(s.stats.get("refinements", 0)),
            "junctions": [float(e[1]) for e in s.extra if e[0] == "junction"],
            "constraint_blocks": list(s.blocks),
            "screened_out": {k: _finite(v) for k, v in s.screened.items()},
            "dense_rate": float((d.t.size - 1) / max(d.t[-1], 1e-12)),
            "sliders": sliders,
            "margins": {k: m.to_dict() for k, m in self.verification.margins.items()},
            "tracking_deviation": self.deviation(),
            "limits": self.problem.limits.model_dump(),
            **ankle_report(self.problem, d),
        }

    def csv_text(self) -> str:
        """plan.csv as text (header then one row per dense sample, :func:`dense_csv`)."""
        return dense_csv(self.dense)


def dense_csv(d: Any) -> str:
    """plan.csv of dense samples: the columns of :data:`CSV_COLUMNS`, one row per sample."""
    cols = [d.t[:, None], d.q, d.dq, d.ddq, d.x[:, None], d.y[:, None], d.gamma[:, None],
            d.H, d.dH, d.ddH, d.F, d.dddH, np.linalg.norm(d.omega, axis=1)[:, None],
            d.q_ref, d.progress[:, None]]
    header = list(CSV_COLUMNS)
    if getattr(d, "ankle", None) is not None:  # the patient's ankle centre, m, in G
        cols.append(d.ankle)
        header += ANKLE_COLUMNS
    table = np.hstack(cols)
    buf = io.StringIO()
    np.savetxt(buf, table, delimiter=",", header=",".join(header), comments="",
               fmt="%.10g")
    return buf.getvalue()


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _structure_key(ex: PlanningExercise, robot: Robot, patient_json: str, mode: str) -> str:
    body = ex.model_dump_json(exclude={"limits", "speed_limit", "verify", "mode", "name",
                                       "description"})
    return "|".join([mode, robot.model.key, patient_json, body])


def build_problem(exercise: PlanningExercise, *, mode: str | None = None,
                  robot: Robot | None = None, limits: dict[str, Any] | None = None,
                  intervals: int | None = None) -> tuple[OcpProblem, PlanningExercise]:
    """The OCP of an exercise, and the exercise with the overrides applied.

    Parameters
    ----------
    exercise : PlanningExercise
        The exercise.
    mode : str, optional
        Override the exercise's mode.
    robot : Robot, optional
        The robot (default: loaded from the exercise's robot config).
    limits : dict, optional
        Further limits (same keys as ``limits:``, SI); they may only tighten the robot's, and
        where the exercise gives the same limit the stricter holds.
    intervals : int, optional
        Override the number of OCP intervals.
    """
    ex = exercise
    if mode is not None and mode not in MODES:
        raise ConfigError(f"mode argument: {mode!r} is not a planning mode; one of"
                          f" {', '.join(MODES)}")
    robot = robot or load_robot(ex.robot_path())
    upd: dict[str, Any] = {}
    if limits is not None:  # the caller's limits: only tightening, the strictest holds
        given = validate_overrides(limits, "limits argument")
        check_tightens(given, robot.limits, file="limits argument", prefix="",
                       robot_file=robot.config.source)
        upd["limits"] = LimitOverrides.model_validate(
            combine_overrides(ex.limits.overrides(), given))
    if intervals is not None:
        upd["ocp"] = validate_model(OcpOptions, {**ex.ocp.model_dump(), "intervals": intervals},
                                    file="intervals argument", prefix="ocp.")
    if upd:
        ex = ex.model_copy(update=upd)
    ex.check_robot(robot.config)
    ppath = ex.patient_path()
    patient = load_patient_config(ppath) if ppath is not None else None
    ex.check_patient(patient)
    mode = mode or ex.mode
    reference = exercise_reference(ex, patient)
    lim = with_patient_limits(ex.limits_for(robot.limits, robot_file=robot.config.source),
                              patient)
    pjson = patient.model_dump_json() if patient is not None else "none"
    return OcpProblem(
        robot=robot, reference=reference, mode=mode, limits=lim,
        rom=patient.angle_bounds() if patient is not None else None,
        load=Load.from_patient(patient),
        options=ex.ocp, key=_structure_key(ex, robot, pjson, mode),
        ankle=ankle_target(patient, ex.pivot, ex.angles == "anatomical"),
    ), ex


def exercise_reference(ex: PlanningExercise, patient: Any) -> Any:
    """The whole reference of an exercise as platform poses: its ``pivot:`` and ``angles:``
    applied with the patient's ankle (:func:`prs3opt.model.ankle.platform_reference`).

    Raises
    ------
    ConfigError
        Where an anatomical pose has no nearest platform pose to round-off.
    """
    try:
        return platform_reference(ex.build_reference(), pivot=ex.pivot, angles=ex.angles,
                                  patient=patient)
    except ValueError as exc:
        raise ConfigError(f"{ex.source}: reference: {exc}") from None


def plan_exercise(source: str | Path | PlanningExercise, *, mode: str | None = None,
                  robot: Robot | None = None, limits: dict[str, Any] | None = None,
                  intervals: int | None = None, warm_start: Plan | None = None,
                  rate: float | None = None) -> Plan:
    """Plan an exercise and verify the plan densely; nothing is written.

    Parameters
    ----------
    source : str, Path or PlanningExercise
        An exercise file (or its name under ``configs/exercises``), or a loaded exercise.
        Motion files (``motion:``) are read as an ``expression`` reference in track mode.
    mode : {"track", "time_optimal", "shaped"}, optional
        Override the exercise's ``mode:``.
    robot : Robot, optional
        Reuse a loaded robot.
    limits : dict, optional
        Further limits (same keys as ``limits:``, SI); they may only tighten the robot's
        (``None`` only where the robot file has no such limit), and where the exercise gives
        the same limit the stricter holds.
    intervals : int, optional
        Number of OCP intervals (default the exercise's ``ocp.intervals``).
    warm_start : Plan, optional
        An earlier plan to start from (same structure: its primal and dual solution;
        otherwise its trajectory).
    rate : float, optional
        Dense verification rate, Hz (default the exercise's ``verify.rate``, >= 1000).

    Returns
    -------
    Plan

    Raises
    ------
    ConfigError
        An invalid exercise, robot or patient file or override.
    InfeasiblePlan
        Diagnosed before the solve (limit, sample, pose, excess) or IPOPT failed
        (status and statistics in ``details``).
    VerificationError
        The solution violates a limit on the dense grid beyond the tolerance.

    Examples
    --------
    >>> from prs3opt.plan import plan_exercise  # doctest: +SKIP
    >>> plan = plan_exercise("circumduction")  # doctest: +SKIP
    >>> round(plan.duration, 1)  # doctest: +SKIP
    """
    ex = source if isinstance(source, PlanningExercise) else load_exercise(source)
    problem, ex = build_problem(ex, mode=mode, robot=robot, limits=limits, intervals=intervals)
    if rate is not None:
        rate = validate_model(VerifyOptions, {"rate": rate}, file="rate argument").rate
    rate = rate or ex.verify.rate
    check_feasibility(problem, rate=rate)
    previous = warm_start.solution if warm_start is not None else None
    solution = solve_ocp(problem, warm_start=previous)
    verification = verify(problem, solution.trajectory, rate)
    return Plan(ex, problem, solution, verification)
