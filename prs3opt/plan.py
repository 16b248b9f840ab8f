"""Plan an exercise: load it, diagnose it, solve the OCP, verify it densely, export it.

``plan_exercise`` writes nothing and raises before anything could be written
(InfeasiblePlan, VerificationError, ConfigError); the files of a plan are rendered and
written as a whole folder by :mod:`prs3opt.outputs` (``write_plan``).

The nominal limit is the limit: the OCP imposes every bound backed off by a small relative
amount (:data:`prs3opt.limits.DEFAULT_BACKOFF`), the dense check then judges the plan
against the bound as written, with nothing beyond floating-point rounding, and where it finds
a limit passed (between the OCP's check points), that limit's back-off is raised by the
measured excess (:func:`raised_backoff`) and the plan solved again, warm, at most
:data:`BACKOFF_ROUNDS` solves in all (:class:`Backoff`, in report.json).
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prs3opt.config import load_patient_config, validate_model
from prs3opt.exceptions import ConfigError, InfeasiblePlan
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
from prs3opt.limits import DEFAULT_BACKOFF, LIMITS, Margin, nominal_bounds, spec
from prs3opt.model.ankle import ankle_report, ankle_target, platform_reference
from prs3opt.model.load import Load
from prs3opt.model.robot import Robot, load_robot
from prs3opt.ocp import OcpProblem, OcpSolution, all_blocks, check_feasibility, solve_ocp
from prs3opt.progress import phase
from prs3opt.schedule import departures, solve_time_optimal, solver_words
from prs3opt.verify import Verification, verification_error, verify

__all__ = ["Plan", "Backoff", "BACKOFF_ROUNDS", "BACKOFF_SAFETY", "LOAD_BACKOFF_MAX", "CSV_COLUMNS",
           "CSV_UNITS",
           "ANKLE_COLUMNS", "dense_columns", "dense_table", "dense_csv", "dense_dataframe",
           "backoff_limits", "raised_backoff", "plan_exercise", "solve_within_limits",
           "build_problem", "exercise_reference", "in_exercise_terms"]

#: Most solves of one plan: the first, and the re-solves with a raised back-off.
BACKOFF_ROUNDS = 4
#: A limit's back-off is raised by this factor times the excess the check measured.
BACKOFF_SAFETY = 2.0
#: The largest back-off that a force passed between the dense samples (a peak of the
#: patient's wrench the OCP's points do not see, :mod:`prs3opt.between_samples`) may ask;
#: a larger peak is refused (exit 3, naming the limit, time and value), not planned around.
LOAD_BACKOFF_MAX = 0.05


@dataclass(frozen=True)
class Backoff:
    """The back-off a plan was solved with, and how it got there.

    Attributes
    ----------
    relative : mapping of str to float
        The relative back-off of every limit the OCP holds (:func:`backoff_limits`), by key
        (:func:`prs3opt.limits.backed_off`).
    rounds : int
        Solves of the plan (1: the first back-off sufficed).
    raised : tuple of dict
        Every raise: the round after which it was made, the limit (key), the check that
        found it passed (``dense``: the plan's; ``stream``: its setpoints'; ``session``: a
        session's whole plan or stream), the name it was reported under, the excess measured
        (in the limit's unit) and the new relative back-off.
    """

    relative: Mapping[str, float]
    rounds: int = 1
    raised: tuple[dict[str, Any], ...] = ()

    def to_dict(self, problem: OcpProblem,
                margins: Mapping[str, Margin] | None = None) -> dict[str, Any]:
        """report.json's ``backoff``: per limit the relative back-off, the amount in the
        limit's unit, and how close the plan came to the nominal bound on the dense grid
        (its smallest margin, absolute and relative to the bound), with the rounds."""
        bounds = nominal_bounds(problem.limits, problem.rom)
        per: dict[str, Any] = {}
        for key, rel in self.relative.items():
            s = LIMITS[key]
            ref = _scale(key, bounds[key])
            near = [m for m in (margins or {}).values() if spec(m.name).key == key]
            closest = min(near, key=lambda m: m.margin) if near else None
            per[key] = {"relative": rel, "amount": rel * ref, "unit": s.unit,
                        "margin": None if closest is None else closest.margin,
                        "relative_margin": None if closest is None
                        else closest.margin / ref}
        return {"default": DEFAULT_BACKOFF, "rounds": self.rounds, "limits": per,
                "raised": [dict(r) for r in self.raised]}


def _scale(key: str, bound: Any) -> float:
    """The magnitude a relative back-off of ``key`` is relative to (as
    :func:`prs3opt.limits.backed_off`): max(|bound|, the quantity's scale), the largest
    over a per-slider bound's finite values."""
    b = np.abs(np.asarray(bound, dtype=float))
    b = b[np.isfinite(b)]
    return max(float(b.max()) if b.size else 0.0, LIMITS[key].scale)


def backoff_limits(problem: OcpProblem) -> tuple[str, ...]:
    """The limits in force that the OCP holds with rows, so that backing them off moves the
    plan (in the path modes only the forces, the slider rates and the platform speed: the
    poses are the reference's)."""
    bounds = nominal_bounds(problem.limits, problem.rom)
    return tuple(k for b in all_blocks(problem) for k in b.limits if k in bounds)


def raised_backoff(problem: OcpProblem, passed: Iterable[Margin], check: str, after: int,
                   plan_margins: Mapping[str, Margin] | None = None
                   ) -> tuple[dict[str, float], list[dict[str, Any]]] | None:
    """The back-off that should make a plan meet the limits a check found passed.

    Each passed limit's back-off (of the limit whose bound it uses,
    :attr:`LimitSpec.bound_key <prs3opt.limits.LimitSpec.bound_key>`) rises by
    :data:`BACKOFF_SAFETY` times the excess, and at least by
    :data:`~prs3opt.limits.DEFAULT_BACKOFF`. For a check of the stream (``plan_margins``
    given: the plan's own margins), the plan must also leave the room by which the stream
    passed the plan's own peak: the new amount is at least :data:`BACKOFF_SAFETY` times the
    stream's excess plus the plan's margin. Several checks of one limit (per slider) raise
    it to the largest of their needs.

    Returns
    -------
    tuple or None
        (the new back-off by key, the records of the raises), or None when a passed limit is
        not one the OCP can back off (:func:`backoff_limits`), or is a force passed between
        the dense samples by more than :data:`LOAD_BACKOFF_MAX` would cover.
    """
    bounds = nominal_bounds(problem.limits, problem.rom)
    allowed = backoff_limits(problem)
    new = {k: problem.backoff_of(k) for k in allowed}
    records: list[dict[str, Any]] = []
    for m in passed:
        key = spec(m.name).bound_key
        if key not in allowed:
            return None
        ref = _scale(key, bounds[key])
        if spec(m.name).source == "load" and BACKOFF_SAFETY * m.excess / ref > LOAD_BACKOFF_MAX:
            return None
        rel = problem.backoff_of(key) + max(BACKOFF_SAFETY * m.excess / ref, DEFAULT_BACKOFF)
        mine = (plan_margins or {}).get(m.name)
        if mine is not None:
            rel = max(rel, BACKOFF_SAFETY * (m.excess + max(mine.margin, 0.0)) / ref)
        if rel > new[key]:
            new[key] = rel
            records.append({"after_round": after, "limit": key, "check": check,
                            "name": m.name, "excess": m.excess, "unit": m.unit,
                            "relative": rel})
    return new, records

#: The columns of plan.csv, in order (the first 25 are fixed by the issue).
CSV_COLUMNS = (
    "t,z,alpha,beta,dz,dalpha,dbeta,ddz,ddalpha,ddbeta,x,y,gamma,H1,H2,H3,dH1,dH2,dH3,"
    "ddH1,ddH2,ddH3,F1,F2,F3,dddH1,dddH2,dddH3,omega,z_ref,alpha_ref,beta_ref,progress"
).split(",")

#: The SI unit of every column of plan.csv (and of :meth:`Plan.to_dataframe`).
CSV_UNITS: dict[str, str] = {
    "t": "s", "z": "m", "alpha": "rad", "beta": "rad", "dz": "m/s", "dalpha": "rad/s",
    "dbeta": "rad/s", "ddz": "m/s^2", "ddalpha": "rad/s^2", "ddbeta": "rad/s^2", "x": "m",
    "y": "m", "gamma": "rad", **{f"H{i}": "m" for i in (1, 2, 3)},
    **{f"dH{i}": "m/s" for i in (1, 2, 3)}, **{f"ddH{i}": "m/s^2" for i in (1, 2, 3)},
    **{f"F{i}": "N" for i in (1, 2, 3)}, **{f"dddH{i}": "m/s^3" for i in (1, 2, 3)},
    "omega": "rad/s", "z_ref": "m", "alpha_ref": "rad", "beta_ref": "rad", "progress": "s",
    "ankle_x": "m", "ankle_y": "m", "ankle_z": "m",
}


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
    backoff : Backoff
        The back-off the OCP was solved with (``problem.backoff``) and its rounds.
    rate : float
        The dense check's rate, Hz.
    """

    exercise: PlanningExercise
    problem: OcpProblem
    solution: OcpSolution
    verification: Verification
    backoff: Backoff = field(default_factory=lambda: Backoff({}))
    rate: float = 1000.0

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
            "backoff": self.backoff.to_dict(self.problem, self.verification.margins),
            "tracking_deviation": self.deviation(),
            "limits": self.problem.limits.model_dump(),
            **ankle_report(self.problem, d),
            "schedule": list(s.stats.get("schedule", [])),
            "departures": departures(self.mode, s.stats.get("schedule", [])),
            "time_optimal": s.stats.get("time_optimal"),
        }

    def csv_text(self) -> str:
        """plan.csv as text (header then one row per dense sample, :func:`dense_csv`)."""
        return dense_csv(self.dense)

    def to_dataframe(self) -> Any:
        """The plan on its dense grid as a :class:`pandas.DataFrame`.

        Returns
        -------
        pandas.DataFrame
            One row per dense sample with the columns of plan.csv (:func:`dense_columns`) in
            SI units: the time ``t`` (s), the pose, its rates, the parasitic motion, the
            sliders and their forces (N), the foot plate's angular speed, the reference and,
            with a patient, the ankle centre ``ankle_x, ankle_y, ankle_z`` (m, in G).
            ``df.attrs["units"]`` maps every column to its unit (:data:`CSV_UNITS`).

        Examples
        --------
        >>> from prs3opt import plan_exercise  # doctest: +SKIP
        >>> df = plan_exercise("circumduction").to_dataframe()  # doctest: +SKIP
        >>> df.attrs["units"]["F1"], df["F1"].max()  # doctest: +SKIP
        ('N', 39.4...)
        """
        df = dense_dataframe(self.dense)
        df.attrs.update({"exercise": self.exercise.name, "mode": self.mode})
        return df

    def __repr__(self) -> str:
        """One line: exercise, mode, durations, patient, solver and tightest limit."""
        s, d = self.solution, self.dense
        rate = (d.t.size - 1) / max(float(d.t[-1]), 1e-12)
        rel = [(m.margin / abs(m.bound), k) for k, m in self.verification.margins.items()
               if m.bound]
        tight = f", tightest limit {min(rel)[1]} ({100 * min(rel)[0]:.1f} % margin)" if rel \
            else ""
        who = (f", patient {Path(str(self.exercise.patient)).stem}"
               if self.exercise.patient else "")
        return (f"<Plan {self.exercise.name!r}: {self.mode}, {self.duration:.2f} s (prescribed"
                f" {self.problem.reference.duration:.2f} s){who},"
                f" {solver_words(s.status, s.iterations)}, {d.t.size} samples at"
                f" {rate:.0f} Hz{tight}>")


def dense_table(d: Any) -> np.ndarray:
    """The dense samples as one array, a column per name of :func:`dense_columns` (SI)."""
    cols = [d.t[:, None], d.q, d.dq, d.ddq, d.x[:, None], d.y[:, None], d.gamma[:, None],
            d.H, d.dH, d.ddH, d.F, d.dddH, np.linalg.norm(d.omega, axis=1)[:, None],
            d.q_ref, d.progress[:, None]]
    if getattr(d, "ankle", None) is not None:  # the patient's ankle centre, m, in G
        cols.append(d.ankle)
    return np.hstack(cols)


def dense_columns(d: Any) -> list[str]:
    """The column names of :func:`dense_table` for these samples: :data:`CSV_COLUMNS`, then
    :data:`ANKLE_COLUMNS` when the samples carry the patient's ankle centre."""
    return [*CSV_COLUMNS, *(ANKLE_COLUMNS if getattr(d, "ankle", None) is not None else ())]


def dense_dataframe(d: Any, segments: Any = None) -> Any:
    """The dense samples as a :class:`pandas.DataFrame` (pandas is imported here only).

    Parameters
    ----------
    d : DenseTrajectory
        The samples.
    segments : sequence of Segment, optional
        A session's timeline (:class:`prs3opt.session.Segment`: ``kind``, ``start``,
        ``item``, ``repetition``, ``scale``): adds each sample's ``part`` (``repetition`` or
        ``rest``), ``item`` and ``repetition`` (counted from 1, missing in a rest) and
        ``amplitude_percent`` (missing in a rest).

    Returns
    -------
    pandas.DataFrame
        The columns of plan.csv (:func:`dense_columns`, SI), then the timeline's;
        ``attrs["units"]`` maps every column to its unit (:data:`CSV_UNITS`).
    """
    import pandas as pd

    columns = dense_columns(d)
    df = pd.DataFrame(dense_table(d), columns=columns)
    df.attrs["units"] = {c: CSV_UNITS[c] for c in columns}
    if segments:
        starts = np.array([s.start for s in segments])
        k = np.clip(np.searchsorted(starts, d.t, side="right") - 1, 0, len(segments) - 1)
        rep = np.array([s.kind == "repetition" for s in segments])[k]
        df["part"] = pd.Categorical(np.where(rep, "repetition", "rest"),
                                    categories=["repetition", "rest"])
        for name in ("item", "repetition"):
            v = np.array([0 if getattr(s, name) is None else getattr(s, name) + 1
                          for s in segments])[k]
            df[name] = pd.Series(v, dtype="Int64").where(rep)
        amp = np.array([100.0 * s.scale for s in segments])[k]
        df["amplitude_percent"] = np.where(rep, amp, np.nan)
        df.attrs["units"].update({"part": "", "item": "", "repetition": "",
                                  "amplitude_percent": "%"})
    return df


def dense_csv(d: Any) -> str:
    """plan.csv of dense samples: the columns of :func:`dense_columns`, one row per sample."""
    table, header = dense_table(d), dense_columns(d)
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
        side=patient.side if patient is not None else "right",
    ), ex


def exercise_reference(ex: PlanningExercise, patient: Any) -> Any:
    """The whole reference of an exercise as platform poses: its ``pivot:`` and ``angles:``
    applied with the patient's ankle (:func:`prs3opt.model.ankle.platform_reference`).

    Raises
    ------
    ConfigError
        Where an anatomical pose has no nearest platform pose to round-off.
    """
    work = [w for w, on in (("mapping the foot's anatomical angles to platform poses",
                             ex.angles == "anatomical"),
                            ("keeping the ankle centre's height (pivot: ankle)",
                             ex.pivot == "ankle")) if on]
    if work and patient is not None:
        phase(" and ".join(work))
    try:
        return platform_reference(ex.build_reference(), pivot=ex.pivot, angles=ex.angles,
                                  patient=patient)
    except ValueError as exc:
        raise ConfigError(f"{ex.source}: reference: {exc}") from None


def plan_exercise(source: str | Path | PlanningExercise, *, mode: str | None = None,
                  robot: Robot | None = None, limits: dict[str, Any] | None = None,
                  intervals: int | None = None, warm_start: Plan | None = None,
                  rate: float | None = None,
                  backoff: Mapping[str, float] | None = None) -> Plan:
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
    backoff : mapping of str to float, optional
        The relative back-off to start from, by limit key (default: that of ``warm_start``,
        else :data:`~prs3opt.limits.DEFAULT_BACKOFF` for every limit); raised where the
        dense check finds a limit passed (see the module's docstring).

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
        The plan passes a limit on the dense grid (beyond floating-point rounding) after
        :data:`BACKOFF_ROUNDS` solves, or passes one the OCP cannot back off.

    Examples
    --------
    >>> from prs3opt.plan import plan_exercise  # doctest: +SKIP
    >>> plan = plan_exercise("circumduction")  # doctest: +SKIP
    >>> round(plan.duration, 1)  # doctest: +SKIP
    """
    ex = source if isinstance(source, PlanningExercise) else load_exercise(source)
    phase(f"setting up {ex.name}")
    problem, ex = build_problem(ex, mode=mode, robot=robot, limits=limits, intervals=intervals)
    if rate is not None:
        rate = validate_model(VerifyOptions, {"rate": rate}, file="rate argument").rate
    rate = rate or ex.verify.rate
    phase(f"checking that {problem.mode} planning can meet every limit")
    try:
        check_feasibility(problem, rate=rate)
    except InfeasiblePlan as exc:
        raise in_exercise_terms(exc, ex, problem) from None
    if backoff is None and warm_start is not None:
        backoff = warm_start.backoff.relative
    previous = warm_start.solution if warm_start is not None else None
    return solve_within_limits(ex, problem, rate, previous, backoff)


def in_exercise_terms(exc: InfeasiblePlan, ex: PlanningExercise,
                      problem: OcpProblem) -> InfeasiblePlan:
    """The diagnosis in the exercise file's keys: a platform speed suggestion names
    ``speed_limit`` where the exercise's ``speed_limit`` is the bound in force."""
    speed = problem.limits.platform_speed
    if ex.speed_limit is None or speed is None or ex.speed_limit > speed:
        return exc

    def rename(text: str) -> str:
        return text.replace("platform_speed >= ", "speed_limit >= ")

    return InfeasiblePlan(rename(str(exc)), limit=exc.limit, required=exc.required,
                          suggestions=[rename(x) for x in exc.suggestions],
                          details=exc.details)


def _totals(solves: list[OcpSolution]) -> OcpSolution:
    """The last solution with the effort of every back-off round in it: IPOPT iterations,
    solve and build times, NLP solves and refinements summed; ``warm`` as the first solve
    started (from the caller's warm start, or not)."""
    last = solves[-1]
    if len(solves) == 1:
        return last
    stats = {**last.stats, "refinements": sum(int(s.stats.get("refinements", 0))
                                               for s in solves)}
    return dataclasses.replace(
        last, iterations=sum(s.iterations for s in solves),
        solve_time=sum(s.solve_time for s in solves),
        build_time=sum(s.build_time for s in solves), warm=solves[0].warm,
        rounds=sum(s.rounds for s in solves), stats=stats)


def solve_within_limits(exercise: PlanningExercise, problem: OcpProblem, rate: float,
                        previous: OcpSolution | None = None,
                        backoff: Mapping[str, float] | None = None,
                        history: Backoff | None = None) -> Plan:
    """Solve, verify densely, and raise the back-off of any limit passed, until the plan
    meets every nominal limit (at most :data:`BACKOFF_ROUNDS` solves, each warm-started
    from the last).

    Parameters
    ----------
    exercise : PlanningExercise
        The exercise (with its overrides applied, as :func:`build_problem` returns it).
    problem : OcpProblem
        Its OCP.
    rate : float
        The dense check's rate, Hz.
    previous : OcpSolution, optional
        The solution to start the first solve from.
    backoff : mapping of str to float, optional
        The relative back-off to start from, by limit key (default
        :data:`~prs3opt.limits.DEFAULT_BACKOFF` for every limit).
    history : Backoff, optional
        The rounds and raises of an earlier plan this one re-plans (its stream's re-check,
        :mod:`prs3opt.pipeline`), counted on in the result's :class:`Backoff`.

    Raises
    ------
    VerificationError
        A limit is still passed after the last round, or the OCP cannot back it off.
    """
    allowed = backoff_limits(problem)
    start = {k: float((backoff or {}).get(k, DEFAULT_BACKOFF)) for k in allowed}
    problem = dataclasses.replace(problem, backoff=start)
    before = history.rounds if history is not None else 0
    raised: list[dict[str, Any]] = list(history.raised) if history is not None else []
    solves: list[OcpSolution] = []
    for rnd in range(1, BACKOFF_ROUNDS + 1):
        solver = solve_time_optimal if problem.mode == "time_optimal" else solve_ocp
        solves.append(solver(problem, warm_start=previous))
        solution = solves[-1]
        phase(f"verifying every limit at {rate / 1e3:g} kHz ({solution.duration:.1f} s of"
              " motion)")
        verification = verify(problem, solution.trajectory, rate, raise_on_violation=False)
        bad = verification.violations
        if not bad:
            return Plan(exercise, problem, _totals(solves), verification,
                        Backoff(dict(problem.backoff), before + rnd, tuple(raised)), rate)
        more = raised_backoff(problem, bad, "dense", before + rnd)
        if more is None or rnd == BACKOFF_ROUNDS:
            break
        problem = dataclasses.replace(problem, backoff=more[0])
        raised += more[1]
        previous = solution
    raise verification_error(bad, rate)
