"""Plan a programme of weeks and show how the range of motion grows.

configs/programmes/three_weeks.yaml repeats the default session three times a week for
three weeks; every end range grows by 1.5 deg per session and every speed by 1 deg/s, but
never beyond the patient's working range (clipped, and said so in the report). The script
prints the ranges per session, draws programme.png, and plans the last (largest) session.

Run:  python examples/programme_weeks.py [--out FOLDER]
"""

from __future__ import annotations

from _common import output_folder

from prs3opt.outputs import write_programme, write_session_plan
from prs3opt.programme import load_programme
from prs3opt.report import session_report
from prs3opt.session import plan_session

if __name__ == "__main__":
    out = output_folder("programme_weeks", __doc__)
    programme = load_programme("three_weeks")
    sessions = programme.sessions()
    print(f"programme {programme.config.name}: {len(sessions)} sessions for patient"
          f" {programme.patient.name}")
    print("session  week  dorsiflexion  plantarflexion  inversion  eversion  (item 1 and 2,"
          " deg)")
    for s in sessions:
        r1, r2 = s.ranges[0], s.ranges[1]
        print(f"{s.index + 1:7d} {s.week:5d} {r1['dorsiflexion'] * 57.29578:13.1f}"
              f" {r1['plantarflexion'] * 57.29578:15.1f} {r2['inversion'] * 57.29578:10.1f}"
              f" {r2['eversion'] * 57.29578:9.1f}{'  (clipped)' if s.clipped else ''}")
    write_programme(programme, out)
    last = sessions[-1]
    plan = plan_session(last.config, intervals=30)
    write_session_plan(plan, out / "last_session", pdf=False)
    rep = session_report(plan)
    reached = {r["direction"]: r["reached_deg"] for r in rep["clinical"]["directions"]}
    print(f"last session ({last.label}) planned: {plan.duration:.1f} s; reached"
          + ", ".join(f" {k} {v:.1f} deg" for k, v in reached.items()))
    print(f"{len(rep['warnings'])} warnings in its report, e.g.: {rep['warnings'][0]}"
          if rep["warnings"] else "no warnings")
    print(f"wrote {out / 'programme.csv'}, {out / 'programme.png'} and {out / 'last_session'}")
