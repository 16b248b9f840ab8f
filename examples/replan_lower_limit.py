"""Re-plan an exercise when a limit is lowered, starting from the earlier plan.

A brisk plantarflexion to 17 deg and back is planned for the default patient. The
therapist then lowers the largest foot-plate speed to 80 % of the plan's peak speed (the
patient found the movement too brisk). The exercise is re-planned with
``warm_start=`` the earlier plan: the solver starts from the earlier solution, so the
re-plan is quick, and the plan slows down exactly where the lowered limit binds; the path
(the range of motion) is kept.

Run:  python examples/replan_lower_limit.py [--out FOLDER]
"""

from __future__ import annotations

import numpy as np
from _common import output_folder

from prs3opt.exercise import PlanningExercise
from prs3opt.outputs import write_exercise_report
from prs3opt.pipeline import prepare

#: Plantarflexion to 0.3 rad (17 deg) in 1.2 s and back (minimum-jerk ramps), SI units.
BRISK = PlanningExercise.model_validate({
    "name": "brisk_plantarflexion", "patient": "default", "mode": "shaped",
    "reference": {"type": "sequence", "parts": [
        {"type": "ramp", "duration": 1.2, "to": [0.0, 0.0, 0.3]},
        {"type": "ramp", "duration": 1.2, "to": [0.0, 0.0, 0.0]}]},
    "rest": {"start": 0.3, "end": 0.3}})

if __name__ == "__main__":
    out = output_folder("replan_lower_limit", __doc__)
    first = prepare(BRISK, intervals=80)
    speed = float(np.linalg.norm(first.plan.dense.omega, axis=1).max())
    lowered = round(0.8 * speed, 4)
    second = prepare(BRISK, intervals=80,
                     limits={"platform_speed": lowered}, warm_start=first.plan)
    s1, s2 = first.plan.solution, second.plan.solution
    new_peak = float(np.linalg.norm(second.plan.dense.omega, axis=1).max())
    print(f"first plan : {first.plan.duration:.2f} s, peak foot-plate speed"
          f" {np.degrees(speed):.1f} deg/s, solved in {s1.solve_time:.2f} s ({s1.iterations} it)")
    print(f"speed limit lowered to {np.degrees(lowered):.1f} deg/s")
    print(f"re-plan    : {second.plan.duration:.2f} s, peak foot-plate speed"
          f" {np.degrees(new_peak):.1f} deg/s, solved in {s2.solve_time:.2f} s"
          f" ({s2.iterations} it, warm start: {s2.warm})")
    print(f"the exercise takes {second.plan.duration - first.plan.duration:.2f} s longer")
    write_exercise_report(second, out, pdf=False)
    print(f"wrote the re-planned exercise and its report into {out}")
