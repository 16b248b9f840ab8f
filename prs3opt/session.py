"""Therapy sessions: a sequence of exercises planned into one continuous, verified plan.

A session file (``configs/sessions/*.yaml``) names a robot and a patient and lists its
items in order. An item is either an exercise file (or an inline exercise, SI units) or a
*movement* given in anatomical terms and therapist units::

    - movement: dorsiflexion_plantarflexion
      dorsiflexion_deg: 10        # toes up, deg
      plantarflexion_deg: 15      # toes down, deg
      speed_deg_s: 20             # peak angular speed, deg/s
      hold_s: 1                   # hold at each end range, s
      repetitions: 4
      rest_between_s: 1           # between repetitions, s
      rest_after_s: 4             # before the next item, s

Values in therapist units are converted to SI once, at loading (:mod:`prs3opt.units`); the
file's models and its loading are in :mod:`prs3opt.session_config` (re-exported here).

Warm-up: the first repetitions of an item may be made smaller (``warmup_percent: [50, 75]``
gives 50 %, 75 %, then 100 % for the remaining repetitions), as continuous passive motion
devices do. A movement's end ranges are scaled (its speed is kept); an exercise file's
reference is scaled about its rest pose (its timing is kept).

Planning (:func:`plan_session`): every distinct repetition (item and amplitude) is planned
once with :func:`prs3opt.plan.plan_exercise` (each starts and ends at rest at the session's
common pose, and is verified densely on its own); identical repetitions reuse that plan
when the patient's load does not depend on time. The repetitions and the rests between them
are joined at rest into one trajectory (:mod:`prs3opt.session_trajectory`), every
repetition starting on a control cycle, which is verified *as a whole* on a dense grid
against the session's limits (:func:`prs3opt.verify.dense_margins`, the same checks as every
plan) and turned into one Ruckig setpoint stream with its safe-stop envelope by the same
function as an exercise's (:func:`prs3opt.pipeline.stream_for`). Both are made from the
session's distinct parts, each sampled, checked and streamed once and copied where it
recurs, the joins checked (:mod:`prs3opt.session_assembly`): a session costs its distinct
content, not its length. The report data is made by
:func:`prs3opt.report.session_report`; :func:`prs3opt.outputs.write_session_plan` writes
plan.csv, setpoints.csv, report.json, the figures, report.html and report.pdf as one folder,
only after every check has passed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prs3opt.budgets import check_duration, check_samples
from prs3opt.config import (
    PatientConfig,
    RobotConfig,
    load_patient_config,
    load_robot_config,
    resolve_config,
    validate_model,
)
from prs3opt.config_errors import validate_value
from prs3opt.exceptions import ConfigError, InfeasiblePlan, VerificationError
from prs3opt.exercise import (
    CircumductionSpec,
    ExpressionSpec,
    HoldSpec,
    Intervals,
    LimitOverrides,
    OcpOptions,
    PlanningExercise,
    RampSpec,
    Rest,
    SequenceSpec,
    SineSpec,
    VerifyOptions,
    check_tightens,
    combine_overrides,
    load_exercise,
    with_patient_limits,
)
from prs3opt.limits import Margin, passed
from prs3opt.model.ankle import ankle_target
from prs3opt.model.load import Load
from prs3opt.model.robot import Robot, load_robot
from prs3opt.ocp import OcpProblem, time_invariant_load
from prs3opt.ocp.feasibility import diagnose
from prs3opt.pipeline import stream_for
from prs3opt.plan import (
    Plan,
    build_problem,
    dense_dataframe,
    plan_exercise,
    raised_backoff,
    solve_within_limits,
)
from prs3opt.progress import phase, scope, steps
from prs3opt.session_assembly import (
    direct_dense,
    on_cycle,
    session_ankle_report,
    session_dense,
    session_margins,
    session_slots,
    session_stream,
)
from prs3opt.session_config import (
    MOVEMENTS,
    SessionConfig,
    SessionItem,
    check_session,
    load_session,
    session_from_dict,
)
from prs3opt.session_diagnosis import item_infeasible
from prs3opt.session_trajectory import (
    JoinedReference,
    Segment,
    SessionTrajectory,
    segment_trajectory,
)
from prs3opt.units import platform_angles, to_deg
from prs3opt.verify import Verification, dense_margins, verification_error

__all__ = [
    "MOVEMENTS",
    "JOIN_TOLERANCE",
    "SessionItem",
    "SessionConfig",
    "Segment",
    "RepetitionPlan",
    "SessionPlan",
    "load_session",
    "session_from_dict",
    "check_session",
    "movement_reference",
    "scale_reference",
    "plan_session",
]

#: Largest position gap (m, rad) and rest-state residual (m/s, rad/s, m/s^2, rad/s^2)
#: accepted where two parts of a session are joined.
JOIN_TOLERANCE = 1e-6

#: Peak speed of a minimum-jerk ramp as a multiple of its mean speed (15/8).
_RAMP_PEAK = 1.875
#: Shortest ramp, s.
_RAMP_MIN = 0.4

# ====================================================================== references
def movement_reference(item: SessionItem, side: str, scale: float = 1.0, *,
                       anatomical: bool = False) -> SequenceSpec:
    """One repetition of a movement as a reference spec (SI), from and back to neutral.

    dorsiflexion_plantarflexion and inversion_eversion: minimum-jerk ramps neutral -> first
    end range -> hold -> other end range -> hold -> neutral, each ramp timed so that its
    peak speed is ``item.speed``. circumduction: a ramp to the ellipse's centre, ``turns``
    full turns of the ellipse through the four end ranges, with a half-turn fade in before
    and a half-turn fade out after them (``turns + 1`` cycles), and a ramp back. ``scale``
    multiplies the end ranges (warm-up); the speed is kept. ``anatomical``: anatomical
    angles (inversion, plantarflexion; either foot's signs).
    """
    side = "right" if anatomical else side
    v = float(item.speed or 1.0)
    r = {k: scale * x for k, x in item.ranges().items()}
    parts: list[Any] = []
    here = np.zeros(2)  # (alpha, beta)

    def ramp_to(alpha: float, beta: float) -> None:
        nonlocal here
        target = np.array([alpha, beta])
        dist = float(np.abs(target - here).max())
        if dist <= 1e-12:
            return
        parts.append(RampSpec(duration=max(_RAMP_PEAK * dist / v, _RAMP_MIN),
                              to=(0.0, float(alpha), float(beta))))
        here = target

    def hold() -> None:
        if item.hold_s > 0:
            parts.append(HoldSpec(duration=item.hold_s))

    if item.movement == "circumduction":
        a_lo, b_lo = platform_angles(side, eversion=r["eversion"], dorsiflexion=r["dorsiflexion"])
        a_hi, b_hi = platform_angles(side, inversion=r["inversion"],
                                     plantarflexion=r["plantarflexion"])
        a_lo, a_hi = sorted((a_lo, a_hi))
        ca_, cb_ = 0.5 * (a_lo + a_hi), 0.5 * (b_lo + b_hi)
        sa, sb = max(0.5 * (a_hi - a_lo), 1e-4), max(0.5 * (b_hi - b_lo), 1e-4)
        period = max(2 * np.pi * max(sa, sb) / v, 1.0)
        ramp_to(ca_, cb_)
        # the fades (half a turn each) come on top of the prescribed turns, which are all
        # at the full range: turns + 1 cycles
        parts.append(CircumductionSpec(center=(0.0, ca_, cb_), semi_axes=(sa, sb),
                                       period=period, cycles=item.turns + 1, fade=period / 2))
        ramp_to(0.0, 0.0)
    else:
        if item.movement == "dorsiflexion_plantarflexion":
            first = platform_angles(side, plantarflexion=r["plantarflexion"])
            second = platform_angles(side, dorsiflexion=r["dorsiflexion"])
        else:
            first = platform_angles(side, inversion=r["inversion"])
            second = platform_angles(side, eversion=r["eversion"])
        for pose in (first, second):
            if max(abs(pose[0]), abs(pose[1])) > 0:
                ramp_to(*pose)
                hold()
        ramp_to(0.0, 0.0)
    return SequenceSpec(parts=parts)


def scale_reference(spec: Any, scale: float, origin: tuple[float, float, float]) -> Any:
    """A reference spec scaled about a pose: q -> origin + scale (q - origin), same timing."""
    o = tuple(float(v) for v in origin)

    def pose(p: Any) -> Any:
        if p is None:
            return None
        return tuple(oi + scale * (float(pi) - oi) for pi, oi in zip(p, o, strict=True))

    if scale == 1.0:
        return spec
    if isinstance(spec, SineSpec):
        return spec.model_copy(update={"center": pose(spec.center),
                                       "amplitude": tuple(scale * a for a in spec.amplitude)})
    if isinstance(spec, CircumductionSpec):
        return spec.model_copy(update={"center": pose(spec.center),
                                       "semi_axes": tuple(scale * a for a in spec.semi_axes)})
    if isinstance(spec, HoldSpec):
        return spec.model_copy(update={"pose": pose(spec.pose)})
    if isinstance(spec, RampSpec):
        return spec.model_copy(update={"to": pose(spec.to), "from_": pose(spec.from_)})
    if isinstance(spec, SequenceSpec):
        return spec.model_copy(update={"parts": [scale_reference(p, scale, origin)
                                                 for p in spec.parts]})
    if isinstance(spec, ExpressionSpec):
        upd = {}
        for k, oi in zip(("z", "alpha", "beta"), o, strict=True):
            e = getattr(spec, k)
            upd[k] = (oi + scale * (float(e) - oi) if isinstance(e, int | float)
                      else f"{oi!r} + {scale!r}*(({e}) - {oi!r})")
        return spec.model_copy(update=upd)
    raise TypeError(f"cannot scale a reference of type {type(spec).__name__}")


# ====================================================================== the plan
@dataclass(frozen=True, eq=False)
class RepetitionPlan:
    """A distinct planned repetition: item, amplitude scale and its verified plan."""

    item: int
    scale: float
    plan: Plan


@dataclass(frozen=True, eq=False)
class SessionPlan:
    """A session planned as one continuous trajectory, verified as a whole.

    Attributes
    ----------
    session : SessionConfig
        The session.
    patient : PatientConfig
        The patient.
    segments : tuple of Segment
        The timeline: repetitions and rests, joined at rest.
    repetitions : tuple of RepetitionPlan
        The distinct repetitions planned (each verified on its own).
    problem : OcpProblem
        The session's limits, range of motion and load (what the whole is verified against).
    verification : Verification
        The dense check of the whole session.
    setpoints, safe_stop
        The verified setpoint stream and its safe-stop envelope.
    planning_time : float
        Wall time of planning, verification and smoothing, s.
    """

    session: SessionConfig
    patient: PatientConfig
    segments: tuple[Segment, ...]
    repetitions: tuple[RepetitionPlan, ...]
    problem: OcpProblem
    verification: Verification
    setpoints: Any
    safe_stop: Any
    planning_time: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)
    #: The session's parts between control cycles (``slots``) and how many of them were
    #: sampled and streamed (the distinct ones; :mod:`prs3opt.session_assembly`).
    parts: dict[str, int] = field(default_factory=dict)

    @property
    def exercise(self) -> SessionConfig:
        """The session (for the plan figure functions, which read ``.exercise.name``)."""
        return self.session

    @property
    def mode(self) -> str:
        """The session's planning mode."""
        return self.session.mode

    @property
    def duration(self) -> float:
        """Duration of the whole session, s."""
        return self.segments[-1].start + self.segments[-1].duration

    @property
    def dense(self):
        """The whole session on the dense grid (:class:`~prs3opt.verify.DenseTrajectory`)."""
        return self.verification.dense

    def joins(self) -> list[dict[str, float]]:
        """Every join between two segments: time, position gap and rest residuals."""
        return _joins(self.segments)

    def to_dataframe(self) -> Any:
        """The whole session on its dense grid as a :class:`pandas.DataFrame`: the columns
        of plan.csv (SI), then each sample's ``part`` (``repetition`` or ``rest``), ``item``
        and ``repetition`` (from 1) and ``amplitude_percent`` (missing in a rest);
        ``df.attrs["units"]`` maps every column to its unit
        (:func:`prs3opt.plan.dense_dataframe`)."""
        df = dense_dataframe(self.dense, self.segments)
        df.attrs.update({"session": self.session.name, "patient": self.patient.name,
                         "side": self.patient.side, "mode": self.mode})
        return df

    def __repr__(self) -> str:
        """One line: session, patient, items, repetitions, duration and tightest limit."""
        reps = sum(1 for s in self.segments if s.kind == "repetition")
        rel = [(m.margin / abs(m.bound), k) for k, m in self.verification.margins.items()
               if m.bound]
        tight = f", tightest limit {min(rel)[1]} ({100 * min(rel)[0]:.1f} % margin)" if rel \
            else ""
        return (f"<SessionPlan {self.session.name!r}: patient {self.patient.name}"
                f" ({self.patient.side} foot), {len(self.session.items)} items, {reps}"
                f" repetitions ({len(self.repetitions)} distinct plans), {self.duration:.1f} s,"
                f" {self.mode}, {self.dense.t.size} samples, {self.setpoints.t.size}"
                f" setpoints{tight}>")

    def summary(self) -> dict[str, Any]:
        """The session's own part of report.json: items, joins, timings, margins, limits,
        setpoints and safe stop (:func:`prs3opt.report.session_report` adds the force and
        clinical summaries and the warnings)."""
        d = self.dense
        items = []
        for k, item in enumerate(self.session.items):
            segs = [s for s in self.segments if s.item == k]
            reps = [r for r in self.repetitions if r.item == k]
            items.append({
                "item": k + 1, "name": item.label(), "kind": "movement" if item.movement
                else "exercise", "movement": item.movement, "description": _describe(
                    item, self.patient.side),
                "repetitions": len(segs), "amplitudes_percent": [100 * s.scale for s in segs],
                "start_s": segs[0].start, "end_s": segs[-1].start + segs[-1].duration,
                "pivot": reps[0].plan.exercise.pivot if reps else None,
                "plans": [{
                    "amplitude_percent": 100 * r.scale, "duration": r.plan.duration,
                    "reference_duration": r.plan.problem.reference.duration,
                    "mode": r.plan.mode, "solver_status": r.plan.solution.status,
                    "iterations": r.plan.solution.iterations,
                    "solve_time": r.plan.solution.solve_time,
                    "intervals": r.plan.problem.options.intervals,
                    "tightest_margin": _tightest(r.plan.verification),
                    "backoff": r.plan.backoff.to_dict(r.plan.problem, r.plan.verification.margins),
                } for r in reps],
            })
        rep: dict[str, Any] = {
            "kind": "session", "session": self.session.name, "source": self.session.source,
            "description": self.session.description, "mode": self.mode,
            "patient": {"name": self.patient.name, "source": self.patient.source,
                        "side": self.patient.side},
            "duration": self.duration, "planning_time_s": self.planning_time,
            "timings_s": dict(self.timings), "parts": dict(self.parts),
            "dense_rate": float((d.t.size - 1) / max(d.t[-1], 1e-12)),
            "items": items,
            "joins": self.joins(),
            "margins": {k: m.to_dict() for k, m in self.verification.margins.items()},
            "limits": self.problem.limits.model_dump(),
            **session_ankle_report(self.problem, d),
            "notes": list(self.session.notes),
            "setpoints": self.setpoints.summary(),
            "safe_stop": self.safe_stop.to_dict(),
        }
        return rep


def _joins(segments: tuple[Segment, ...]) -> list[dict[str, float]]:
    out = []
    for a, b in zip(segments[:-1], segments[1:], strict=True):
        qa, dqa, ddqa, _ = (x[0] for x in segment_trajectory(a).sample(np.array([a.duration])))
        qb, dqb, ddqb, _ = (x[0] for x in segment_trajectory(b).sample(np.array([0.0])))
        out.append({"time": b.start, "position_gap": float(np.abs(qa - qb).max()),
                    "velocity": float(max(np.abs(dqa).max(), np.abs(dqb).max())),
                    "acceleration": float(max(np.abs(ddqa).max(), np.abs(ddqb).max()))})
    return out


def _tightest(v: Verification) -> dict[str, Any] | None:
    rel = [(m.margin / abs(m.bound), k) for k, m in v.margins.items() if m.bound]
    if not rel:
        return None
    r, k = min(rel)
    return {"limit": k, "relative_margin": float(r)}


def _describe(item: SessionItem, side: str) -> str:
    if item.movement is None:
        ref = item.exercise if isinstance(item.exercise, str) else "inline exercise"
        return f"exercise {ref}"
    parts = [f"{k} {to_deg(v):.1f} deg" for k, v in item.ranges().items() if v > 0]
    text = ", ".join(parts) + f"; peak speed {to_deg(item.speed or 0):.1f} deg/s"
    if item.hold_s:
        text += f"; hold {item.hold_s:g} s at each end range"
    if item.movement == "circumduction":
        text += f"; {item.turns} turn{'' if item.turns == 1 else 's'} per repetition"
    return f"{side} foot: {text}"


# ====================================================================== planning
def _intervals(session: SessionConfig, duration: float, override: int | None) -> int:
    if override:
        return int(override)
    if session.intervals:
        return int(session.intervals)
    return int(min(200, max(30, math.ceil(5.0 * duration))))


def _item_exercise(session: SessionConfig, k: int, item: SessionItem, patient: PatientConfig,
                   robot_file: str, patient_file: str) -> tuple[PlanningExercise, int, float]:
    """The item's exercise for one repetition at 100 %, its repetitions and rest between.

    The item's exercise's limits and the session's may only tighten the session robot's;
    where both give a limit, the stricter holds (and the lower speed limit). A movement is
    in anatomical angles when the patient file has ``ankle.axes``; the item's or the
    session's ``pivot`` replaces an exercise's.
    """
    side = patient.side
    anatomical = patient.ankle.axes is not None
    file = session.source
    where = f"items[{k}]"
    robot_cfg = load_robot_config(robot_file)
    limits_at = (file, f"{where}.exercise.limits.")
    if item.movement is not None:
        spec = movement_reference(item, side, anatomical=anatomical)
        ex = PlanningExercise(name=item.label(), reference=spec, source=file,
                              angles="anatomical" if anatomical else "platform")
        reps, between = item.repetitions or 1, item.rest_between_s or 0.0
    elif isinstance(item.exercise, str):
        try:
            path = resolve_config(item.exercise, "exercises", relative_to=session.folder())
            ex = load_exercise(path)
        except ConfigError as exc:
            raise ConfigError(f"{file}: {where}.exercise: {exc}") from None
        limits_at = (ex.source, "limits.")
        reps = item.repetitions or ex.repetitions
        between = ex.rest.between if item.rest_between_s is None else item.rest_between_s
    else:
        ex = validate_model(PlanningExercise, item.exercise, file=file,
                            prefix=f"{where}.exercise.")
        ex = ex.model_copy(update={"source": file})
        reps = item.repetitions or ex.repetitions
        between = ex.rest.between if item.rest_between_s is None else item.rest_between_s
    check_tightens(ex.limits.overrides(), robot_cfg.limits, file=limits_at[0],
                   prefix=limits_at[1], robot_file=robot_cfg.source)
    check_tightens(session.limits.overrides(), robot_cfg.limits, file=file,
                   robot_file=robot_cfg.source)
    limits = LimitOverrides.model_validate(combine_overrides(ex.limits.overrides(),
                                                             session.limits.overrides()))
    speeds = [s for s in (ex.speed_limit, session.speed_limit) if s is not None]
    pivot = item.pivot or session.pivot or ex.pivot
    ex = ex.model_copy(update={
        "robot": robot_file, "patient": patient_file, "mode": item.mode or session.mode,
        "pivot": pivot, "repetitions": 1, "rest": Rest(), "limits": limits,
        "speed_limit": min(speeds) if speeds else None,
        "verify": VerifyOptions(rate=session.rate)})
    return ex, reps, between


def _repetition(session: SessionConfig, ex: PlanningExercise, scale: float,
                pose0: np.ndarray, intervals: int | None) -> tuple[PlanningExercise, int]:
    """One repetition of an item's exercise at an amplitude ``scale`` about ``pose0``, with
    its OCP intervals (:func:`_intervals`, from its own duration), as it is planned."""
    rex = ex.model_copy(update={"reference": scale_reference(ex.reference, scale, tuple(pose0)),
                                "name": f"{ex.name} ({100 * scale:.0f} %)"})
    n = _intervals(session, rex.build_reference().duration, intervals)
    return rex.model_copy(update={"ocp": ex.ocp.model_copy(update={"intervals": n})}), n


def _speed_check(session: SessionConfig, k: int, patient: PatientConfig,
                 ex: PlanningExercise, scale: float, pose0: np.ndarray, robot: Robot,
                 intervals: int | None) -> tuple[Callable[[float], bool], ...]:
    """Whether item ``k``'s movement at a peak speed (rad/s) passes the speed check of the
    pre-solve diagnosis, and whether it plans (its repetition at ``scale``, planned and
    verified as the session plans it, ``ex`` the item's exercise at 100 %)."""

    def at(speed: float) -> PlanningExercise:
        item = session.items[k].model_copy(update={"speed": speed})
        spec = movement_reference(item, patient.side, anatomical=patient.ankle.axes is not None)
        return _repetition(session, ex.model_copy(update={"reference": spec}), scale, pose0,
                           intervals)[0]

    def fits(speed: float) -> bool:
        found = diagnose(build_problem(at(speed), robot=robot)[0], session.rate)
        return not any(r.limit in ("platform_speed", "slider_velocity") for r in found)

    def plans(speed: float) -> bool:
        try:
            plan_exercise(at(speed), robot=robot)
        except (InfeasiblePlan, VerificationError):
            return False
        return True

    return fits, plans


def _check_budget(session: SessionConfig, items: list[tuple[PlanningExercise, int, float]],
                  robot: RobotConfig, patient: PatientConfig) -> None:
    """The whole session (every repetition at full range, every rest) within the duration
    budget, its dense check and setpoint stream within the samples budget, and the patient's
    wrench finite over each item's repetition (the repetitions are planned on their own
    clocks)."""
    total = session.rest_start_s + session.rest_end_s
    for k, (ex, reps, between) in enumerate(items):
        total += reps * ex.duration() + (reps - 1) * between
        if k < len(items) - 1:
            after = session.items[k].rest_after_s
            total += session.rest_between_items_s if after is None else after
    n = sum(reps for _, reps, _ in items)
    what = f"the session ({len(items)} items, {n} repetitions, with their rests)"
    check_duration(total, f"{session.source}: items", what)
    check_samples(total, session.rate, f"{session.source}: rate", "its dense check")
    check_samples(total, robot.drive.control_rate, f"{session.source}: items",
                  f"its setpoint stream ({robot.source}: drive.control_rate)")
    for ex, _, _ in items:
        ex.check_patient(patient)
    if patient.wrench is not None:  # and on the session's clock, for the whole-session check
        n = min(int(np.ceil(total * 1000.0)) + 1, 2_000_000)
        patient.wrench.check_finite(np.linspace(0.0, total, n), patient.source)


def plan_session(source: str | Path | SessionConfig, *, intervals: int | None = None,
                 robot: Robot | None = None, progress: bool = True) -> SessionPlan:
    """Plan a session into one continuous plan, verify it as a whole and make its setpoints.

    Parameters
    ----------
    source : str, Path or SessionConfig
        A session file (or its name under ``configs/sessions``) or a loaded session.
    intervals : int, optional
        OCP intervals of every planned repetition (default the session's, or 5 per second
        of the repetition's reference, between 30 and 200).
    robot : Robot, optional
        Reuse a loaded robot.
    progress : bool
        Report every phase to the installed :class:`~prs3opt.progress.Progress` (the
        command line's), or, when none is installed, to a live bar on a terminal (stdout);
        False: report nothing.

    Returns
    -------
    SessionPlan

    Raises
    ------
    ConfigError
        An invalid session, item, exercise, robot or patient; an item that does not start and
        end at the session's rest pose.
    InfeasiblePlan
        A repetition cannot be planned within the limits (the message names the item).
    VerificationError
        A repetition, a join or the whole session fails the dense check, or the setpoint
        stream fails its re-check. Nothing is written.
    """
    with scope("session", progress):
        return _plan_session(source, intervals=intervals, robot=robot)


def _plan_session(source: str | Path | SessionConfig, *, intervals: int | None,
                  robot: Robot | None) -> SessionPlan:
    """:func:`plan_session`, reporting its phases to the installed progress."""
    t_start = time.perf_counter()
    session = source if isinstance(source, SessionConfig) else load_session(source)
    phase(f"checking session {session.name}, its robot and its patient")
    if intervals is not None:
        intervals = validate_value(Intervals, intervals, where="intervals argument")
    robot_file, patient_file = str(session.robot_path()), str(session.patient_path())
    robot = robot or load_robot(robot_file)
    patient = load_patient_config(patient_file)
    check_session(session, robot.config, patient)

    # the repetitions, item by item: (item, rep, scale, exercise)
    jobs: list[tuple[int, list[float], float, PlanningExercise]] = []
    for k, item in enumerate(session.items):
        ex, reps, between = _item_exercise(session, k, item, patient, robot_file,
                                           patient_file)
        warm = session.warmup if item.warmup is None else item.warmup
        warm = list(warm)[: max(reps - 1, 0)]
        scales = warm + [1.0] * (reps - len(warm))
        jobs.append((k, scales, between, ex))
    _check_budget(session, [(ex, len(sc), between) for _, sc, between, ex in jobs],
                  robot.config, patient)

    pose0: np.ndarray | None = None
    planned: dict[tuple[int, float], Plan] = {}
    distinct = [(k, s) for k, scales, _, _ in jobs for s in dict.fromkeys(scales)]
    load = Load.from_patient(patient)
    t0 = time.perf_counter()
    with steps("planning repetitions", len(distinct)) as bar:
        for k, scales, _between, ex in jobs:
            body = ex.build_reference()
            start, end = body.start, body.end
            if pose0 is None:
                pose0 = start
            for what, p in (("starts", start), ("ends", end)):
                if np.abs(p - pose0).max() > JOIN_TOLERANCE:
                    raise ConfigError(
                        f"{session.source}: items[{k}]: the exercise {what} at"
                        f" {np.round(p, 6).tolist()} (z m, alpha rad, beta rad); a session"
                        f" joins its items at rest at one pose, {np.round(pose0, 6).tolist()}"
                        f" (where the first item starts): make every item start and end there")
            for s in dict.fromkeys(scales):
                rex, n = _repetition(session, ex, s, pose0, intervals)
                bar.begin(f"item {k + 1} ({session.items[k].label()}) at {100 * s:.0f} %")
                try:
                    plan = plan_exercise(rex, robot=robot)
                except InfeasiblePlan as exc:
                    raise item_infeasible(session, k, scales, s, exc, *_speed_check(
                        session, k, patient, ex, s, pose0, robot, intervals), n) from exc
                except VerificationError as exc:
                    raise VerificationError(
                        f"{session.source}: items[{k}] ({session.items[k].label()}): {exc}",
                        violations=exc.violations) from exc
                planned[(k, s)] = plan
    t_plan = time.perf_counter() - t0
    if pose0 is None:  # cannot happen: a session has at least one item (validated)
        raise ConfigError(f"{session.source}: items: a session needs at least one item")
    pose = tuple(float(v) for v in pose0)

    # the whole, verified against the session's limits, and its stream (see _replans)
    session_ex = planned[(jobs[0][0], jobs[0][1][0])].exercise.model_copy(update={
        "limits": LimitOverrides.model_validate(session.limits.overrides()),
        "speed_limit": session.speed_limit})
    limits = with_patient_limits(session_ex.limits_for(robot.limits), patient)
    ankle = ankle_target(patient, session.pivot or "platform", patient.ankle.axes is not None)
    t_verify = t_smooth = 0.0
    n_stream = 0
    phase("joining the repetitions and the rests at rest")
    for rnd in range(SESSION_ROUNDS + 1):
        segs = _timeline(session, jobs, planned, pose, robot.config.drive.control_rate)
        problem = OcpProblem(
            robot=robot, reference=JoinedReference(segs), mode="track", limits=limits,
            rom=patient.angle_bounds(), load=load, stiffness=patient.ankle.stiffness,
            damping=patient.ankle.damping, options=OcpOptions(), key=f"session|{session.name}",
            ankle=ankle)
        _check_joins(segs, session)
        phase(f"verifying the whole session ({segs[-1].start + segs[-1].duration:.1f} s) at"
              f" {session.rate / 1e3:g} kHz against every limit")
        t1 = time.perf_counter()
        slots = session_slots(segs, robot.config.drive.control_rate)
        reuse = time_invariant_load(problem)  # else nothing recurs: the direct way
        if reuse:
            dense, n_dense = session_dense(problem, segs, slots, session.rate)
        else:
            dense, n_dense = direct_dense(problem, segs, slots, session.rate), len(slots)
        margins = session_margins(problem, dense) if reuse else None
        if margins is None:  # the whole, sample by sample
            margins = dense_margins(dense, problem.limits, problem.rom, problem.ankle)
        verification = Verification(dense, margins)
        t_verify += time.perf_counter() - t1
        failure = (verification_error(verification.violations, session.rate,
                                      "the whole session") if verification.violations else None)
        if failure is None:
            t2 = time.perf_counter()
            phase("making the setpoint stream (Ruckig), re-checking it, and its safe stop")
            try:
                sp = stop = None
                if reuse:
                    sp, stop, n_stream = session_stream(problem, dense, segs, slots,
                                                        stream=stream_for)
                if sp is None or stop is None:
                    sp, stop = stream_for(problem, dense, SessionTrajectory(segs))
                    n_stream = len(slots)
            except VerificationError as exc:
                failure = exc
            t_smooth += time.perf_counter() - t2
        if failure is None:
            break
        replans = _replans(segs, failure) if rnd < SESSION_ROUNDS else None
        if not replans:
            raise _item_error(session, segs, failure) from failure
        for key, (backoff, records) in replans.items():
            old = planned[key]
            history = dataclasses.replace(old.backoff, raised=(*old.backoff.raised, *records))
            planned[key] = solve_within_limits(old.exercise, old.problem, old.rate,
                                               old.solution, backoff, history)
    return SessionPlan(session, patient, segs,
                       tuple(RepetitionPlan(k, s, p) for (k, s), p in planned.items()),
                       problem, verification, sp, stop, time.perf_counter() - t_start,
                       {"plan_repetitions": t_plan, "verify_session": t_verify,
                        "setpoints": t_smooth},
                       parts={"slots": len(slots), "sampled": n_dense, "streamed": n_stream})


#: Most re-plans of a session whose whole plan or stream passes a limit that its
#: repetitions meet (see :func:`plan_session`).
SESSION_ROUNDS = 2


def _timeline(session: SessionConfig, jobs: list, planned: dict[tuple[int, float], Plan],
              pose: tuple[float, float, float], rate: float) -> tuple[Segment, ...]:
    """The session's repetitions and rests, in order, joined at the rest pose.

    Every rest ends on a control cycle (``rate``, Hz; it is lengthened by less than one
    cycle, and a rest of less than one cycle follows a repetition that would otherwise end
    off the cycle), so that every repetition starts on a cycle: its setpoints are then the
    same wherever it falls (:mod:`prs3opt.session_assembly`)."""
    segments: list[Segment] = []
    clock = ref_clock = 0.0

    def rest(duration: float) -> None:
        nonlocal clock, ref_clock
        duration = on_cycle(clock + duration, rate) - clock
        if duration > 0:
            segments.append(Segment("rest", clock, duration, ref_clock, duration, pose=pose))
            clock += duration
            ref_clock += duration
        clock = on_cycle(clock, rate)

    rest(session.rest_start_s)
    for idx, (k, scales, between, _ex) in enumerate(jobs):
        for r, s in enumerate(scales):
            plan = planned[(k, s)]
            if r > 0:
                if not time_invariant_load(plan.problem):
                    raise ConfigError(
                        f"{session.source}: items[{k}]: the patient's load depends on time, so"
                        " repetitions cannot share one plan; plan the exercise on its own")
            rest(between if r > 0 else 0.0)
            segments.append(Segment("repetition", clock, plan.duration, ref_clock,
                                    plan.problem.reference.duration, item=k, repetition=r,
                                    scale=s, plan=plan, pose=pose))
            clock += plan.duration
            ref_clock += plan.problem.reference.duration
        if idx < len(jobs) - 1:
            after = session.items[k].rest_after_s
            rest(session.rest_between_items_s if after is None else after)
    rest(session.rest_end_s)
    return tuple(segments)


def _segment_at(segments: tuple[Segment, ...], time: float) -> Segment:
    """The segment of the timeline a session time (s) falls in (the last at its end)."""
    return next((g for g in segments if time < g.start + g.duration), segments[-1])


def _replans(segments: tuple[Segment, ...], exc: VerificationError
             ) -> dict[tuple[int, float], tuple[dict[str, float], list[dict[str, Any]]]] | None:
    """The repetitions to re-plan, with their raised back-off, for the limits a check of
    the whole session (or its stream) found passed; None where one cannot be backed off
    (it falls in a rest, or the OCP has no rows for it)."""
    groups: dict[tuple[int, float], tuple[Plan, list[Margin]]] = {}
    for m in passed(exc.violations):
        seg = _segment_at(segments, m.time)
        if seg.plan is None or seg.item is None:
            return None
        groups.setdefault((seg.item, seg.scale), (seg.plan, []))[1].append(m)
    out = {key: raised_backoff(plan.problem, ms, "session", plan.backoff.rounds,
                               plan.verification.margins) for key, (plan, ms) in groups.items()}
    return None if not out or None in out.values() else out  # type: ignore[return-value]


def _item_error(session: SessionConfig, segments: tuple[Segment, ...],
                exc: VerificationError) -> VerificationError:
    """The error of a session that fails a check of the whole (or of its stream), naming
    the item, the repetition and the time within it where the first limit is passed."""
    times = [v["time"] for v in exc.violations if v.get("time") is not None]
    where, seg = "", _segment_at(segments, min(times)) if times else None
    if seg is not None and seg.item is not None:
        where = (f"items[{seg.item}] ({session.items[seg.item].label()}, repetition"
                 f" {seg.repetition + 1} at {100 * seg.scale:.0f} %,"
                 f" {min(times) - seg.start:.3f} s into it): ")
    elif seg is not None:
        where = f"the rest from {seg.start:.3f} s to {seg.start + seg.duration:.3f} s: "
    return type(exc)(f"{session.source}: session {session.name}: {where}{exc}",
                     violations=exc.violations)


def _check_joins(segments: tuple[Segment, ...], session: SessionConfig) -> None:
    for j in _joins(segments):
        worst = max(j["position_gap"], j["velocity"], j["acceleration"])
        if worst > JOIN_TOLERANCE:
            raise VerificationError(
                f"{session.source}: the session is not at rest where two parts meet at"
                f" t = {j['time']:.4g} s (position gap {j['position_gap']:.3g}, velocity"
                f" {j['velocity']:.3g}, acceleration {j['acceleration']:.3g}; tolerance"
                f" {JOIN_TOLERANCE:g})", violations=[{"limit": "join_at_rest", **j}])
