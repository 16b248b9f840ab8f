"""The clinician's report: figures and margins embedded, warnings shown in plain words."""

from __future__ import annotations

import base64
import json
import re

import pytest

from prs3opt.exercise import PlanningExercise
from prs3opt.outputs import write_exercise_report
from prs3opt.pipeline import prepare
from prs3opt.report import (
    exercise_report,
    plain_warnings,
    render_html,
)

QUICK = PlanningExercise.model_validate({
    "name": "quick", "patient": "default", "mode": "shaped",
    "reference": {"type": "sequence", "parts": [
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.15]},
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
    "ocp": {"intervals": 30}})


def _margin(value: float, bound: float, unit: str = "N", time: float = 1.0) -> dict:
    return {"margin": bound - value, "value": value, "bound": bound, "time": time,
            "unit": unit, "tolerance": 0.0}


def test_warnings_from_margins_notes_and_slowing_down() -> None:
    rep = {"kind": "exercise", "exercise": "x", "mode": "shaped", "duration": 12.0,
           "reference_duration": 10.0, "notes": ["range clipped to 15.5 deg"],
           "clinical": {"side": "right"},
           "margins": {"force_max_2": _margin(249.9, 250.0), "slider_velocity":
                       _margin(0.10, 0.25, "m/s"), "platform_speed": _margin(2.8, 3.0, "rad/s")}}
    w = plain_warnings(rep)
    assert w[0] == "range clipped to 15.5 deg"
    assert any("actuator 2" in x and "within 0.0 %" in x for x in w)
    assert any("angular speed" in x and "within 6.7 %" in x for x in w)
    assert not any("actuator speed" in x for x in w)  # 60 % margin: no warning
    slow = [x for x in w if "slower" in x]
    assert slow and "12.0 s instead of 10.0 s" in slow[0] and "force limit" in slow[0]
    # nothing close, nothing slowed: no warnings
    calm = {**rep, "notes": [], "duration": 10.0,
            "margins": {"force_max_1": _margin(50.0, 250.0)}}
    assert plain_warnings(calm) == []
    assert "No warnings" in render_html(calm, {})


@pytest.fixture(scope="module")
def tight(tmp_path_factory):
    """A plan whose force limit is lowered to within 3 % of its peak force."""
    free = prepare(QUICK)
    peak = float(free.plan.dense.F.max())
    rp = prepare(QUICK, limits={"force_max": 1.03 * peak})
    out = tmp_path_factory.mktemp("report")
    return rp, write_exercise_report(rp, out), out


def test_report_has_the_figures_the_margins_and_the_warning(tight) -> None:
    rp, written, out = tight
    html_text = (out / "report.html").read_text()
    rep = json.loads((out / "report.json").read_text())
    # every figure embedded as a PNG (self-contained: no file references)
    images = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", html_text)
    pngs = [n for n in written if n.endswith(".png")]
    assert len(images) == len(pngs) >= 4
    assert all(base64.b64decode(i)[:8] == b"\x89PNG\r\n\x1a\n" for i in images)
    assert "src='angles.png'" not in html_text
    # every margin of the dense check, by its key
    for key in rep["margins"]:
        assert f"<td>{key}</td>" in html_text
    assert rep["margins"].keys() == rp.plan.verification.margins.keys()
    # one report.json: the robot plan's (setpoints, safe stop) and the clinician's parts
    assert {"setpoints", "safe_stop", "clinical", "sliders", "warnings"} <= rep.keys()
    assert rep["setpoints"]["samples"] == rp.setpoints.t.size
    # the force limit within 3 % shows as a warning, in the HTML too
    warns = [w for w in rep["warnings"] if "pushing force of actuator" in w]
    assert warns
    assert warns[0].replace("'", "&#x27;") in html_text
    assert "class='warnings'" in html_text
    # anatomical terms: plantarflexion of 0.15 rad = 8.6 deg reached
    row = next(r for r in rep["clinical"]["directions"] if r["direction"] == "plantarflexion")
    assert row["reached_deg"] == pytest.approx(8.594, abs=1e-3)
    assert row["working_limit_deg"] == pytest.approx(40.0, abs=1e-3)
    assert "plantarflexion (toes down)" in html_text
    assert (out / "report.pdf").read_bytes()[:5] == b"%PDF-"


def test_exercise_report_without_close_limits_has_no_force_warning() -> None:
    rp = prepare(QUICK)
    rep = exercise_report(rp)
    assert not any("force of actuator" in w for w in rep["warnings"])
    assert len(rep["sliders"]) == 3 and rep["sliders"][0]["force_max"] == 250.0
