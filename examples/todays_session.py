"""Plan today's session (configs/sessions/default.yaml) into one verified plan and report.

Three movements with a warm-up (50 %, 75 %, then the full range), holds at the end ranges
and rests, planned as one continuous motion that is checked as a whole against every limit.

Run:  python examples/todays_session.py [--out FOLDER]
"""

from __future__ import annotations

from _common import output_folder

from prs3opt.outputs import write_session_plan
from prs3opt.report import session_report
from prs3opt.session import load_session, plan_session

if __name__ == "__main__":
    out = output_folder("todays_session", __doc__)
    session = load_session("default")
    plan = plan_session(session)
    written = write_session_plan(plan, out)
    report = session_report(plan)
    print(f"session {report['session']}: {plan.duration:.1f} s for patient"
          f" {report['patient']['name']}, planned in {plan.planning_time:.1f} s")
    for item in report["items"]:
        amps = ", ".join(f"{a:.0f} %" for a in item["amplitudes_percent"])
        print(f"  {item['item']}. {item['name']} ({item['description']}): {amps}")
    worst = max(s["peak_abs_force"] for s in report["sliders"])
    print(f"  largest actuator force {worst:.1f} N; joins at rest: {len(report['joins'])}")
    for w in report["warnings"]:
        print(f"  warning: {w}")
    print(f"wrote {len(written)} files into {out}; open {out / 'report.html'}")
