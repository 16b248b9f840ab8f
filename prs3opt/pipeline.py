"""From an exercise to what the robot runs: plan, setpoints, safe stop, servo; written atomically.

This is the one path the ``plan``, ``servo`` and (later) ``session`` commands share:
the plan is solved and verified densely (:mod:`prs3opt.plan`), turned into a Ruckig setpoint
stream that is re-checked against every limit (:mod:`prs3opt.smoothing`), and optionally
followed by a designed servo in closed-loop simulation (:mod:`prs3opt.servo`). Nothing is
written until every step has succeeded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from prs3opt.io import write_csv
from prs3opt.plan import Plan, plan_exercise, write_plan
from prs3opt.stream import (
    SafeStopEnvelope,
    Setpoints,
    safe_stop_envelope,
    smooth_setpoints,
)

__all__ = ["RobotPlan", "prepare", "setpoints_for", "stream_limits", "write_robot_plan"]


@dataclass(frozen=True, eq=False)
class RobotPlan:
    """A verified plan with its verified setpoint stream and safe-stop envelope."""

    plan: Plan
    setpoints: Setpoints
    safe_stop: SafeStopEnvelope
    servo: Any = None  # prs3opt.servo.ServoReport when the servo step ran

    def report(self) -> dict[str, Any]:
        """report.json: the plan's report with the setpoints, the safe stop and the servo."""
        rep = self.plan.report()
        rep["setpoints"] = self.setpoints.summary()
        rep["safe_stop"] = self.safe_stop.to_dict()
        if self.servo is not None:
            rep["servo"] = self.servo.to_dict()
        return rep


def setpoints_for(plan: Plan) -> tuple[Setpoints, SafeStopEnvelope]:
    """The Ruckig setpoint stream of a plan, re-checked, and its worst-case safe stop.

    Raises
    ------
    VerificationError
        When the stream violates a limit (it is then never exported).
    """
    d, p = plan.dense, plan.problem
    limits = stream_limits(plan)
    sp = smooth_setpoints(
        p.robot, d.t, d.H, d.dH, d.ddH, load=p.load, limits=limits, seed=d.q[0],
        angle_bounds=p.rom,
    )
    return sp, safe_stop_envelope(sp, limits=limits)


#: Head-room over the plan's own peak for a slider limit the exercise dropped.
DROPPED_LIMIT_HEADROOM = 1.25


def stream_limits(plan: Plan):
    """The limits for the setpoint stream: the plan's, with every dropped slider velocity,
    acceleration or jerk limit (``null`` in the exercise) replaced by 1.25 times the plan's
    own peak, because Ruckig needs finite limits; the stream is re-checked against these."""
    lim, d = plan.problem.limits, plan.dense
    peaks = {"slider_velocity": d.dH, "slider_acceleration": d.ddH, "slider_jerk": d.dddH}
    fill = {k: DROPPED_LIMIT_HEADROOM * float(np.abs(v).max()) + 1e-9
            for k, v in peaks.items() if getattr(lim, k) is None}
    return lim.merged(fill) if fill else lim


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
    plan = plan_exercise(source, **plan_options)
    sp, stop = setpoints_for(plan)
    study = None
    if servo:
        from prs3opt.servo import servo_study

        study = servo_study(plan.problem.robot, sp, plan.problem.load)
    return RobotPlan(plan, sp, stop, study)


def write_robot_plan(rp: RobotPlan, out_dir: str | Path, *, figures: bool = True
                     ) -> dict[str, Path]:
    """Write plan.csv, setpoints.csv, report.json, the figures and the servo files.

    Everything that can fail is rendered before the first file is written; every file is
    written atomically (temporary file and rename), report.json last, so a folder with a
    report.json holds a complete plan.
    """
    from prs3opt.io import json_text, write_text

    out = Path(out_dir)
    report = json_text(rp.report())
    header, table = rp.setpoints.to_table()
    written = write_plan(rp.plan, out, figures=figures)
    written["setpoints.csv"] = write_csv(out / "setpoints.csv", header, table)
    if rp.servo is not None:
        from prs3opt.servo import write_servo

        written.update(write_servo(rp.servo, out))
    written["report.json"] = write_text(out / "report.json", report)
    return written
