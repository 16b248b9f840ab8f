"""Plan one exercise for a patient and write the clinician's report.

The default patient (configs/patients/default.yaml, right foot) does the
dorsiflexion / plantarflexion exercise (configs/exercises/dorsiflexion_plantarflexion.yaml).
The script plans it within every limit, checks it densely, makes the robot's setpoints and
writes plan.csv, setpoints.csv, report.json, report.html and report.pdf.

Run:  python examples/plan_exercise.py [--out FOLDER]
"""

from __future__ import annotations

from _common import output_folder

from prs3opt.exercise import load_exercise
from prs3opt.outputs import write_exercise_report
from prs3opt.pipeline import prepare
from prs3opt.report import exercise_report

if __name__ == "__main__":
    out = output_folder("plan_exercise", __doc__)
    exercise = load_exercise("dorsiflexion_plantarflexion").model_copy(
        update={"patient": "default"})
    rp = prepare(exercise, intervals=40)          # few intervals: quick; the default is 100
    written = write_exercise_report(rp, out)
    report = exercise_report(rp)
    print(f"{report['exercise']} for patient {report['patient']['name']}"
          f" ({report['patient']['side']} foot): {report['duration']:.1f} s")
    for row in report["clinical"]["directions"]:
        if row["reached_deg"] > 0:
            print(f"  {row['direction']:<15} {row['reached_deg']:5.1f} deg of a working limit"
                  f" of {row['working_limit_deg']:.1f} deg")
    for s in report["sliders"]:
        print(f"  actuator {s['slider']}: {s['min_force']:.1f} .. {s['max_force']:.1f} N")
    for w in report["warnings"] or ["no warnings"]:
        print(f"  warning: {w}" if report["warnings"] else f"  {w}")
    print(f"wrote {len(written)} files into {out}; open {out / 'report.html'}")
