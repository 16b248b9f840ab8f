"""The clinician's report: figures and margins embedded, warnings and values in plain words,
anatomical terms for the patient's foot that agree with the figures.

Expected values are typed from the files' numbers (degrees, newtons) and from MODEL.md's sign
conventions (a left foot mirrors alpha), never taken from the code under test.
"""

from __future__ import annotations

import base64
import html
import json
import re

import numpy as np
import pytest

from prs3opt.exercise import PlanningExercise
from prs3opt.outputs import session_files, write_exercise_report
from prs3opt.pipeline import prepare
from prs3opt.plan_plots import plot_angles, plot_rom_path, plot_timeline
from prs3opt.report import exercise_report, plain_warnings, render_html, session_report
from prs3opt.session import plan_session, session_from_dict

QUICK = PlanningExercise.model_validate({
    "name": "quick", "patient": "default", "mode": "shaped",
    "reference": {"type": "sequence", "parts": [
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.15]},
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
    "ocp": {"intervals": 30}})

LEFT_PATIENT = """\
name: lefty
side: left
payload: {mass: 1.5, centroid: [0.04, 0.0, 0.05], inertia: [0.0012, 0.0065, 0.0060]}
range_of_motion:
  dorsiflexion_deg: 20
  plantarflexion_deg: 50
  inversion_deg: 35
  eversion_deg: 15
  working_fraction: 0.8
"""


def _margin(value: float, bound: float, unit: str = "N", time: float = 1.0) -> dict:
    return {"margin": bound - value, "value": value, "bound": bound, "time": time,
            "unit": unit, "tolerance": 0.0}


def _text(page: str) -> str:
    """The visible text of an HTML page, table cells separated by ' | ', one line a row."""
    page = re.sub(r"<(style|script)[^>]*>.*?</\1>", "", page, flags=re.S)
    page = re.sub(r"</t[dh]>", " | ", page)
    page = re.sub(r"</(tr|p|h1|h2|li|div)>", "\n", page)
    return html.unescape(re.sub(r"<[^>]+>", "", page))


def _row(text: str, first: str) -> list[str]:
    """The cells of the table row whose first cell is ``first``."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.split(" | ")]
        if cells and cells[0] == first:
            return cells
    raise AssertionError(f"no row {first!r}")


# ---------------------------------------------------------------------- plain words
def test_warnings_from_margins_notes_and_slowing_down() -> None:
    rep = {"kind": "exercise", "exercise": "x", "mode": "shaped", "duration": 12.0,
           "reference_duration": 10.0, "notes": ["range clipped to 15.5 deg"],
           "clinical": {"side": "right"},
           "margins": {"force_max_2": _margin(249.9, 250.0), "slider_velocity":
                       _margin(0.10, 0.25, "m/s"), "platform_speed": _margin(2.8, 3.0, "rad/s")}}
    w = plain_warnings(rep)
    assert w[0] == "range clipped to 15.5 deg"
    assert any("Actuator 2 pushes 249.9 N, within 0.0 % of its upper force limit" in x
               for x in w)
    assert any("angular speed" in x and "within 6.7 %" in x for x in w)
    assert not any("actuator speed" in x for x in w)  # 60 % margin: no warning
    slow = [x for x in w if "slower" in x]
    assert slow and "12.0 s instead of 10.0 s" in slow[0] and "force limit" in slow[0]
    # nothing close, nothing slowed: no warnings, and the green box
    calm = {**rep, "notes": [], "duration": 10.0,
            "margins": {"force_max_1": _margin(50.0, 250.0)}}
    assert plain_warnings(calm) == []
    assert "No warnings" in render_html(calm, {})


def test_a_positive_force_at_its_lower_limit_pushes() -> None:
    """force_min bounds the force from below: a 20 N force against a 19.5 N lower limit is
    a pushing force, not a pulling one; a negative one pulls."""
    rep = {"kind": "exercise", "clinical": {"side": "right"},
           "margins": {"force_min_1": {**_margin(20.0, 19.5), "margin": 0.5},
                       "force_min_2": {**_margin(-240.0, -250.0), "margin": 10.0}}}
    w = plain_warnings(rep)
    assert any(x.startswith("Actuator 1 pushes 20.0 N") and "19.5 N pushing" in x for x in w)
    assert any(x.startswith("Actuator 2 pulls 240.0 N") and "250.0 N pulling" in x for x in w)
    text = _text(render_html(rep, {}))
    assert "pushes 20.0 N" in _row(text, "the lower force limit of actuator 1")
    assert not re.search(r"pulls 20\.0|pulling force", text)


def test_no_negative_zero_and_no_green_box_above_a_warning() -> None:
    """A margin a hair below zero (within the check's rounding) reads 0.0 %, never -0.0 %;
    a yellow row, a warning or a message from the software each keep the green box away."""
    at_limit = {"margin": -1e-12, "value": 1.0 + 1e-12, "bound": 1.0, "time": 2.0,
                "unit": "rad/s", "tolerance": 1e-9}
    rep = {"kind": "exercise", "clinical": {"side": "right"}, "warnings": [],
           "margins": {"platform_speed": at_limit}}
    page = render_html(rep, {})
    assert "-0.0" not in _text(page) and "0.0 %" in _row(_text(page),
                                                      "the foot plate's angular speed")
    assert "class='close'" in page or 'class="close"' in page
    assert "No warnings" not in page  # the row is yellow: no green box above it
    calm = {"kind": "exercise", "clinical": {"side": "right"}, "warnings": [],
            "margins": {"force_max_1": _margin(50.0, 250.0)}}
    assert "No warnings" in render_html(calm, {})
    said = render_html(calm, {}, messages=["UserWarning: Glyph 129462 missing"])
    assert "No warnings" not in said and "Glyph 129462" in said


# ---------------------------------------------------------------------- a single exercise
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
    # the force limit within 3 % shows as a warning, in the HTML too, and not the green box
    warns = [w for w in rep["warnings"] if "of its upper force limit" in w]
    assert warns
    assert html.escape(warns[0]) in html_text
    assert "class='warnings'" in html_text and "No warnings" not in html_text
    # anatomical terms: plantarflexion of 0.15 rad = 8.6 deg reached
    row = next(r for r in rep["clinical"]["directions"] if r["direction"] == "plantarflexion")
    assert row["reached_deg"] == pytest.approx(8.594, abs=1e-3)
    assert row["working_limit_deg"] == pytest.approx(40.0, abs=1e-3)
    assert "plantarflexion (toes down)" in html_text
    assert (out / "report.pdf").read_bytes()[:5] == b"%PDF-"


def test_a_single_exercise_is_described_in_anatomical_terms(tight) -> None:
    """The section is filled for a single exercise: the prescription's end range in each
    direction (QUICK ramps to beta = 0.15 rad = 8.59 deg of plantarflexion and back), its
    repetition and durations."""
    rp, _written, out = tight
    text = _text((out / "report.html").read_text())
    section = text.split("The exercise in anatomical terms")[1].split("Range of motion")[0]
    assert "quick for the right foot: 1 repetition, 2.0 s as prescribed" in section
    assert _row(section, "plantarflexion (toes down)")[1] == "8.6"
    assert _row(section, "dorsiflexion (toes up)")[1] == "0.0"
    assert f"planned in {rp.plan.duration:.1f} s" in section


def test_exercise_report_without_close_limits_has_no_force_warning() -> None:
    rp = prepare(QUICK)
    rep = exercise_report(rp)
    assert not any("force limit" in w for w in rep["warnings"])
    assert len(rep["sliders"]) == 3 and rep["sliders"][0]["force_max"] == 250.0


# ---------------------------------------------------------------------- a left foot
@pytest.fixture(scope="module")
def left(tmp_path_factory):
    """A session for a left foot: 2 repetitions of inversion 12 / eversion 6 deg, then one of
    dorsiflexion 8 / plantarflexion 14 deg (no warm-up: 3 repetitions, 2 distinct plans)."""
    folder = tmp_path_factory.mktemp("left")
    patient = folder / "lefty.yaml"
    patient.write_text(LEFT_PATIENT)
    cfg = session_from_dict({
        "name": "left", "patient": str(patient), "rest_start_s": 0.5,
        "rest_between_items_s": 0.5, "rest_end_s": 0.5, "intervals": 30,
        "warmup_percent": [], "items": [
            {"movement": "inversion_eversion", "inversion_deg": 12, "eversion_deg": 6,
             "speed_deg_s": 30, "hold_s": 0.3, "repetitions": 2, "rest_between_s": 0.3},
            {"movement": "dorsiflexion_plantarflexion", "dorsiflexion_deg": 8,
             "plantarflexion_deg": 14, "speed_deg_s": 30, "hold_s": 0.3,
             "repetitions": 1}]}, file=str(folder / "left.yaml"))
    sp = plan_session(cfg, progress=False)
    files = session_files(sp, pdf=False)
    return sp, files


def test_left_foot_report_speaks_anatomically_with_the_figures_signs(left) -> None:
    sp, files = left
    text = _text(files["report.html"].decode())
    rep = json.loads(files["report.json"])
    assert "Patient: lefty, left foot." in text
    # the movement as prescribed, in the items table
    assert "left foot: inversion 12.0 deg, eversion 6.0 deg" in text
    # the range reached, typed from the file: the left foot's inversion is alpha < 0
    assert _row(text, "inversion (sole inward)")[1:3] == ["12.0", "28.0"]
    assert _row(text, "eversion (sole outward)")[1:3] == ["6.0", "12.0"]
    assert _row(text, "dorsiflexion (toes up)")[1:3] == ["8.0", "16.0"]
    assert _row(text, "plantarflexion (toes down)")[1:3] == ["14.0", "40.0"]
    assert np.degrees(sp.dense.q[:, 1].min()) == pytest.approx(-12.0, abs=1e-3)
    inv = _row(text, "the patient's working range in inversion (sole inward)")
    assert inv[1:4] == ["range_of_motion_alpha_min", "12.0 deg of inversion", "28.0 deg"]
    # counts that add up: 2 + 1 repetitions, the two of item 1 share one plan
    assert "3 repetitions (2 distinct plans)" in text
    assert [i["repetitions"] for i in rep["items"]] == [2, 1]
    # units of the rest: mm and its rates, no SI leftovers, no -0.0
    assert _row(text, "the actuator jerk")[2].endswith(" mm/s³")
    assert not re.search(r"m\^2|m/s\^3|-0\.0\b", text)
    assert "links at" in _row(text, "the links' reach (the pose can be assembled)")[2]
    # every force pushes (they stay positive): no row says pulls for them
    assert sp.dense.F.min() > 0
    for j in (1, 2, 3):
        assert _row(text, f"the lower force limit of actuator {j}")[2].startswith("pushes")

    # the figures draw the same signs: inversion +, eversion -, plantarflexion +
    def planned(ax) -> np.ndarray:
        (line,) = [ln for ln in ax.get_lines() if ln.get_label() == "planned"]
        return np.asarray(line.get_ydata())

    fig = plot_angles(sp)
    sag, fro = planned(fig.axes[0]), planned(fig.axes[1])
    assert fro.max() == pytest.approx(12.0, abs=1e-3) and fro.min() == pytest.approx(-6.0,
                                                                                    abs=1e-3)
    assert sag.max() == pytest.approx(14.0, abs=1e-3) and sag.min() == pytest.approx(-8.0,
                                                                                    abs=1e-3)
    reached = {r["direction"]: r["reached_deg"] for r in rep["clinical"]["directions"]}
    assert fro.max() == pytest.approx(reached["inversion"], abs=1e-6)
    assert -fro.min() == pytest.approx(reached["eversion"], abs=1e-6)
    timeline = plot_timeline(sp).axes[0]
    inv_line = next(ln for ln in timeline.get_lines() if ln.get_label().startswith("inversion"))
    assert np.max(inv_line.get_ydata()) == pytest.approx(12.0, abs=1e-3)
    rom = plot_rom_path(sp).axes[0]
    (path,) = [ln for ln in rom.get_lines() if ln.get_label() == "planned"]
    assert np.max(path.get_xdata()) == pytest.approx(12.0, abs=1e-3)
    assert np.max(path.get_ydata()) == pytest.approx(14.0, abs=1e-3)
    assert "inversion" in rom.get_xlabel() and "plantarflexion" in rom.get_ylabel()


def test_session_report_json_is_what_the_page_shows(left) -> None:
    sp, files = left
    rep = session_report(sp)
    assert json.loads(files["report.json"])["warnings"] == rep["warnings"]
    assert rep["robot"]["link_length_m"] == pytest.approx(0.25)  # MODEL.md, Table 1
    # each item's end ranges as prescribed (the file's degrees) and as reached at 100 %
    first, second = rep["items"]
    assert first["prescribed_deg"] == pytest.approx({"inversion": 12.0, "eversion": 6.0})
    assert first["reached_deg"]["inversion"] == pytest.approx(12.0, abs=1e-3)
    assert second["reached_deg"]["plantarflexion"] == pytest.approx(14.0, abs=1e-3)
    assert not any("reaches" in w for w in rep["warnings"])
    text = _text(files["report.html"].decode())
    assert "inversion 12.0 of 12.0, eversion 6.0 of 6.0" in text


def test_an_item_that_falls_short_of_its_prescription_is_a_warning() -> None:
    """A movement whose full-range repetitions reach 3.1 of the 12 deg it prescribes (the
    default session's one-turn circumduction, faded in and out over half a turn each)."""
    item = {"item": 3, "name": "circumduction",
            "prescribed_deg": {"plantarflexion": 12.0, "dorsiflexion": 8.0},
            "reached_deg": {"plantarflexion": 3.1, "dorsiflexion": 8.0, "inversion": 0.0,
                            "eversion": 0.0}}
    w = plain_warnings({"kind": "session", "items": [item]})
    assert w == ["Item 3 (circumduction) reaches 3.1 deg of plantarflexion at full range, of"
                 " the 12.0 deg prescribed."]


def test_time_optimal_rides_its_limits_in_one_plain_line() -> None:
    # at its limits by design: one line naming them, no "within 0.0 %" warning per limit;
    # a limit merely close (6.7 %) keeps its own warning, and shaped keeps them all
    margins = {"force_max_2": _margin(249.99, 250.0), "force_max_3": _margin(249.999, 250.0),
               "slider_jerk": _margin(59.999, 60.0, "m/s^3"),
               "platform_speed": _margin(2.8, 3.0, "rad/s")}
    rep = {"kind": "exercise", "exercise": "x", "mode": "time_optimal", "duration": 2.0,
           "reference_duration": 4.0, "clinical": {"side": "right"}, "margins": margins}
    w = plain_warnings(rep)
    ride = [x for x in w if "rides its limits by design" in x]
    assert len(ride) == 1 and "actuator 2" in ride[0] and "actuator 3" in ride[0]
    assert "jerk" in ride[0] and "angular speed" not in ride[0]
    assert not any("within 0.0 %" in x for x in w)
    assert any("angular speed" in x and "within 6.7 %" in x for x in w)
    shaped = plain_warnings({**rep, "mode": "shaped"})
    assert not any("by design" in x for x in shaped)
    assert sum("within 0.0 %" in x for x in shaped) == 3
