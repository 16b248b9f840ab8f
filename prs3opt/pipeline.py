"""From a verified plan to what the robot runs: setpoints, safe stop and, optionally, the servo.

This is the one setpoint path of every command that exports setpoints (``plan``, ``servo``,
``session``, ``batch``): a plan that passed the dense check (:mod:`prs3opt.plan`, or a whole
session, :mod:`prs3opt.session`) is turned into a Ruckig setpoint stream that is re-checked
against every limit (:mod:`prs3opt.stream`), with its worst-case safe stop, and optionally
followed by a designed servo in closed-loop simulation (:mod:`prs3opt.servo`). Nothing here
writes: the files are rendered and written by :mod:`prs3opt.outputs`.

The data path runs one way: plan -> verify -> setpoints and safe stop -> [servo] -> report
data -> the writer.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from prs3opt.exceptions import Prs3Error, SetpointError, VerificationError
from prs3opt.interrupts import checkpoint
from prs3opt.limits import passed
from prs3opt.model.ankle import AnkleTrack
from prs3opt.plan import Plan, plan_exercise, raised_backoff, solve_within_limits
from prs3opt.progress import phase
from prs3opt.stream import (
    SafeStopEnvelope,
    Setpoints,
    safe_stop_envelope,
    smooth_setpoints,
)

__all__ = ["DROPPED_LIMIT_HEADROOM", "STREAM_ROUNDS", "RobotPlan", "ankle_track", "prepare",
           "setpoints_for", "control_samples", "stream_for", "stream_limits", "stream_backoff",
           "stream_within_limits"]


@dataclass(frozen=True, eq=False)
class RobotPlan:
    """A verified plan with its verified setpoint stream and safe-stop envelope."""

    plan: Plan
    setpoints: Setpoints
    safe_stop: SafeStopEnvelope
    servo: Any = None  # prs3opt.servo.ServoReport when the servo step ran

    def __repr__(self) -> str:
        """The plan's and the stream's one-line reprs, the worst safe stop and the servo."""
        stop = self.safe_stop
        servo = "" if self.servo is None else (
            f", servo {'meets' if self.servo.ok else 'MISSES'} its target")
        return (f"<RobotPlan {self.plan!r}, {self.setpoints!r}, worst safe stop"
                f" {1e3 * stop.duration:.0f} ms over {1e3 * stop.distance:.2f} mm{servo}>")

    def report(self) -> dict[str, Any]:
        """report.json: the plan's report with the setpoints, the safe stop and the servo."""
        rep = self.plan.report()
        rep["setpoints"] = self.setpoints.summary()
        rep["safe_stop"] = self.safe_stop.to_dict()
        if self.servo is not None:
            rep["servo"] = self.servo.to_dict()
        return rep


#: Head-room over the plan's own peak for a slider limit the exercise dropped.
DROPPED_LIMIT_HEADROOM = 1.25


def stream_limits(limits: Any, dense: Any) -> Any:
    """The limits for the setpoint stream: ``limits`` with every dropped slider velocity,
    acceleration or jerk limit (``null`` in the exercise) replaced by 1.25 times the dense
    plan's own peak, because Ruckig needs finite limits; the stream is re-checked against
    these."""
    peaks = {"slider_velocity": dense.dH, "slider_acceleration": dense.ddH,
             "slider_jerk": dense.dddH}
    fill = {k: DROPPED_LIMIT_HEADROOM * float(np.abs(v).max()) + 1e-9
            for k, v in peaks.items() if getattr(limits, k) is None}
    return limits.merged(fill) if fill else limits


def control_samples(problem: Any, trajectory: Any, rate: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A trajectory's slider states at the stream's own cycle times k / rate (and at its
    end), from the trajectory itself: t (s) and H, dH, ddH (m, m/s, m/s^2), (N, 3).

    Ruckig then follows the plan's own states, not an interpolation between the dense
    check's samples (which lie on another grid and, across the jumps of a bang-bang jerk,
    would ask for more jerk than the plan has)."""
    duration = float(trajectory.duration)
    n = int(np.floor(duration * rate + 1e-9)) + 1
    t = np.arange(n) / rate
    if duration - t[-1] > 1e-12:
        t = np.append(t, duration)
    q, dq, ddq, dddq = trajectory.sample(t)
    h, dh, ddh, _dddh, _omega = problem.robot.evaluate("derivatives", q, dq, ddq, dddq)
    return t, h, dh, ddh


def stream_for(problem: Any, dense: Any, trajectory: Any = None, *, limits: Any = None,
               safe_stop: bool = True) -> tuple[Setpoints, SafeStopEnvelope | None]:
    """The Ruckig setpoint stream of a densely verified trajectory, re-checked against the
    limits, and its worst-case safe stop.

    Parameters
    ----------
    problem : OcpProblem
        The robot, limits, range of motion and load the trajectory was verified against.
    dense : DenseTrajectory
        The verified dense samples (t s, H m, dH m/s, ddH m/s^2, q).
    trajectory : JointTrajectory, PathTrajectory or SessionTrajectory, optional
        The trajectory itself: the stream then follows its states at the control rate's
        cycle times (:func:`control_samples`); default: the dense samples, interpolated.
    limits : Limits, optional
        The stream's limits (default :func:`stream_limits` of the problem's and ``dense``).
    safe_stop : bool
        Also compute the safe-stop envelope (default); False: None in its place (for a part
        of a stream whose envelope is computed over the whole).

    Raises
    ------
    SetpointError
        When Ruckig cannot make the stream or its safe stop.
    VerificationError
        When the stream violates a limit (it is then never exported).
    """
    limits = stream_limits(problem.limits, dense) if limits is None else limits
    robot = problem.robot
    if trajectory is not None:
        t, h, dh, ddh = control_samples(problem, trajectory, robot.config.drive.control_rate)
    else:
        t, h, dh, ddh = dense.t, dense.H, dense.dH, dense.ddH
    try:
        sp = smooth_setpoints(robot, t, h, dh, ddh, load=problem.load, limits=limits,
                              seed=dense.q[0], angle_bounds=problem.rom,
                              ankle=ankle_track(problem, dense, trajectory, t))
        stop = safe_stop_envelope(sp, limits=limits) if safe_stop else None
    except Prs3Error as exc:
        if type(exc) is not Prs3Error:
            raise
        reason = str(exc).strip().rstrip(":") or "Ruckig failed"
        raise SetpointError(f"the setpoint stream could not be made: {reason}") from exc
    return sp, stop


def ankle_track(problem: Any, dense: Any, trajectory: Any = None,
                t: np.ndarray | None = None) -> AnkleTrack | None:
    """The patient's ankle centre and its target along a verified plan, for the stream's
    re-check (None without a patient).

    With the ``trajectory`` and the stream's cycle times ``t`` (s, :func:`control_samples`)
    the target's height offset is the reference's at the trajectory's progress there, exact
    at the stream's own times; otherwise the dense samples' (interpolated between them).
    """
    if problem.ankle is None or getattr(dense, "ankle_offset", None) is None:
        return None
    centre = np.asarray(problem.ankle.centre, dtype=float)
    if trajectory is None or t is None:
        return AnkleTrack(centre, dense.t, dense.ankle_offset)
    offset = np.asarray(problem.reference.height_offset(trajectory.progress(t)),
                        dtype=float).reshape(-1)
    return AnkleTrack(centre, np.asarray(t, dtype=float), offset)


def setpoints_for(plan: Plan) -> tuple[Setpoints, SafeStopEnvelope]:
    """The setpoint stream and safe stop of a plan (:func:`stream_for`, following the plan's
    trajectory at the control rate)."""
    return stream_for(plan.problem, plan.dense, plan.solution.trajectory)


#: Most re-plans of one plan whose stream passes a limit the plan meets.
STREAM_ROUNDS = 2


def stream_backoff(plan: Plan, exc: VerificationError
                   ) -> tuple[dict[str, float], list[dict[str, Any]]] | None:
    """The raised back-off that should make a plan's stream meet the limits its re-check
    found passed (:func:`prs3opt.plan.raised_backoff` with the plan's own margins), or None
    when a passed limit is not one the OCP can back off (the stream's own checks: the drive
    thrust, the deviation; the poses in the path modes) or the error names no limit."""
    over = passed(exc.violations)
    if not over:
        return None
    return raised_backoff(plan.problem, over, "stream", plan.backoff.rounds,
                          plan.verification.margins)


def stream_within_limits(plan: Plan) -> tuple[Plan, Setpoints, SafeStopEnvelope]:
    """A plan's stream and safe stop; where the stream passes a limit the plan meets (it
    lags the plan, or rounds differently), the plan is solved again with that limit's
    back-off raised by the stream's excess (:func:`stream_backoff`, warm, at most
    :data:`STREAM_ROUNDS` times), so that the stream and the plan agree on the limit.

    Returns
    -------
    tuple
        The plan (re-planned or not), its setpoints and its safe-stop envelope.

    Raises
    ------
    SetpointError, VerificationError
        As :func:`stream_for`, when re-planning cannot make the stream meet the limits.
    """
    rounds = 0
    while True:
        try:
            sp, stop = setpoints_for(plan)
            return plan, sp, stop
        except VerificationError as exc:
            more = stream_backoff(plan, exc) if rounds < STREAM_ROUNDS else None
            if more is None:
                raise
        rounds += 1
        history = dataclasses.replace(plan.backoff, raised=(*plan.backoff.raised, *more[1]))
        plan = solve_within_limits(plan.exercise, plan.problem, plan.rate, plan.solution,
                                   more[0], history)


def prepare(source: Any, *, servo: bool = False, **plan_options: Any) -> RobotPlan:
    """Plan an exercise, make its setpoints and safe stop, and optionally study the servo.

    Parameters
    ----------
    source : str, Path or PlanningExercise
        The exercise (see :func:`prs3opt.plan.plan_exercise`).
    servo : bool
        Also design the servo and simulate the closed loop.
    **plan_options
        Passed to :func:`prs3opt.plan.plan_exercise` (mode, limits, warm_start, ...).

    Raises
    ------
    ConfigError, InfeasiblePlan, VerificationError
        Before anything is written.
    """
    checkpoint("plan")
    plan = plan_exercise(source, **plan_options)
    checkpoint("setpoints")
    phase("making the setpoint stream (Ruckig), re-checking it, and its safe stop")
    plan, sp, stop = stream_within_limits(plan)
    study = None
    if servo:
        from prs3opt.servo import servo_study

        phase("designing the servo and simulating the closed loop")
        study = servo_study(plan.problem.robot, sp, plan.problem.load)
    checkpoint("planned")
    return RobotPlan(plan, sp, stop, study)
