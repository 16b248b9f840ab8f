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

from dataclasses import dataclass
from typing import Any

import numpy as np

from prs3opt.exceptions import Prs3Error, SetpointError
from prs3opt.interrupts import checkpoint
from prs3opt.plan import Plan, plan_exercise
from prs3opt.progress import phase
from prs3opt.stream import (
    SafeStopEnvelope,
    Setpoints,
    safe_stop_envelope,
    smooth_setpoints,
)

__all__ = ["DROPPED_LIMIT_HEADROOM", "RobotPlan", "prepare", "setpoints_for", "stream_for",
           "stream_limits"]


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


def stream_for(problem: Any, dense: Any) -> tuple[Setpoints, SafeStopEnvelope]:
    """The Ruckig setpoint stream of a densely verified trajectory, re-checked against the
    limits, and its worst-case safe stop.

    Parameters
    ----------
    problem : OcpProblem
        The robot, limits, range of motion and load the trajectory was verified against.
    dense : DenseTrajectory
        The verified dense samples (t s, H m, dH m/s, ddH m/s^2, q).

    Raises
    ------
    SetpointError
        When Ruckig cannot make the stream or its safe stop.
    VerificationError
        When the stream violates a limit (it is then never exported).
    """
    limits = stream_limits(problem.limits, dense)
    try:
        sp = smooth_setpoints(problem.robot, dense.t, dense.H, dense.dH, dense.ddH,
                              load=problem.load, limits=limits, seed=dense.q[0],
                              angle_bounds=problem.rom)
        stop = safe_stop_envelope(sp, limits=limits)
    except Prs3Error as exc:
        if type(exc) is not Prs3Error:
            raise
        reason = str(exc).strip().rstrip(":") or "Ruckig failed"
        raise SetpointError(f"the setpoint stream could not be made: {reason}") from exc
    return sp, stop


def setpoints_for(plan: Plan) -> tuple[Setpoints, SafeStopEnvelope]:
    """The setpoint stream and safe stop of a plan (:func:`stream_for`)."""
    return stream_for(plan.problem, plan.dense)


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
    sp, stop = setpoints_for(plan)
    study = None
    if servo:
        from prs3opt.servo import servo_study

        phase("designing the servo and simulating the closed loop")
        study = servo_study(plan.problem.robot, sp, plan.problem.load)
    checkpoint("planned")
    return RobotPlan(plan, sp, stop, study)
