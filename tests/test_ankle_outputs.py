"""What a clinician sees of the patient's ankle: ankle.png in mm with the limit when near,
the directions in the foot's words for either foot, the report's section in plain words,
and the ankle columns of the data frames with their units.

Independent references: the ankle centre is rebuilt with NumPy from q and MODEL.md's
closed-form parasitic motion (conftest's ``rot_xyz``); the foot's directions from MODEL.md's
frame (x toward the toes, y the right foot's medial side, a left foot its mirror image
across the x-z plane); the limit's words from its one definition (prs3opt.limits.LIMITS).
"""

from __future__ import annotations

import io
import json

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from conftest import PAPER, rot_xyz

from prs3opt.exercise import PlanningExercise
from prs3opt.limits import LIMITS
from prs3opt.outputs import exercise_files
from prs3opt.pipeline import prepare
from prs3opt.plan_plots import plan_figures, plot_ankle
from prs3opt.report_text import ankle_words

CENTRE = (0.015, 0.0, 0.085)  # m: ahead of and above the platform centre, on the midline

PATIENT = """name: p
side: {side}
payload: {{mass: 1.5, centroid: [0.04, 0.0, 0.05], inertia: [0.0012, 0.0065, 0.0060]}}
ankle:
  centre: [{x}, {y}, {z}]
  stiffness: [5.0, 10.0]
  damping: [0.1, 0.2]
"""

#: 0.15 rad of inversion and 0.2 rad of plantarflexion and back, in platform angles: alpha
#: is +0.15 for a right foot and -0.15 for a left one.
INVERSION = 0.15


def _motion(side: str) -> dict:
    a = INVERSION if side == "right" else -INVERSION
    return {"type": "sequence", "parts": [
        {"type": "ramp", "duration": 1.0, "to": [0.0, a, 0.2]},
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]}


def _exercise(tmp_path, side: str, **kw) -> PlanningExercise:
    path = tmp_path / f"{side}.yaml"
    path.write_text(PATIENT.format(side=side, x=CENTRE[0], y=CENTRE[1], z=CENTRE[2]))
    return PlanningExercise.model_validate({
        "name": f"ankle_{side}", "robot": "paper", "patient": str(path), "mode": "shaped",
        "reference": _motion(side), "ocp": {"intervals": 30}, **kw})


def _numpy_ankle(q: np.ndarray, centre) -> np.ndarray:
    """A = p + R c from q alone: MODEL.md's closed-form parasitic motion, NumPy."""
    a, b = q[:, 1], q[:, 2]
    g = np.arctan2(-np.sin(a) * np.sin(b), np.cos(a) + np.cos(b))
    rot = rot_xyz(a, b, g)
    x = 0.5 * PAPER["r"] * (rot[:, 0, 0] - rot[:, 1, 1])
    y = -PAPER["r"] * rot[:, 1, 0]
    return np.column_stack([x, y, q[:, 0]]) + rot @ np.asarray(centre)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """A right and a left foot (mirror images), planned with their report files."""
    tmp = tmp_path_factory.mktemp("ankle_outputs")
    out = {}
    for side in ("right", "left"):
        rp = prepare(_exercise(tmp, side))
        out[side] = (rp, exercise_files(rp, pdf=False))
    return out


def _line(ax, label: str):
    (ln,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return np.asarray(ln.get_ydata(), float)


def _hlines(ax) -> list[float]:
    return [float(ln.get_ydata()[0]) for ln in ax.get_lines()
            if tuple(ln.get_xdata()) == (0.0, 1.0) and ln.get_ydata()[0] == ln.get_ydata()[1]]


def _medial(side: str) -> float:
    """+1 where the platform's y axis is the foot's medial side (right foot), else -1."""
    return 1.0 if side == "right" else -1.0


# ====================================================================== the figure
def test_ankle_figure_is_in_mm_with_the_foots_directions(planned) -> None:
    for side, (rp, _files) in planned.items():
        d = rp.plan.dense
        shift = _numpy_ankle(d.q, CENTRE) - np.asarray(CENTRE)  # no height offset here
        top, bottom = plot_ankle(rp.plan).axes
        assert "[mm]" in top.get_ylabel() and "[mm]" in bottom.get_ylabel()
        np.testing.assert_allclose(_line(top, "in all"), 1e3 * np.linalg.norm(shift, axis=1),
                                   atol=1e-9)
        np.testing.assert_allclose(_line(bottom, "toward the toes + / the heel \u2212"),
                                   1e3 * shift[:, 0], atol=1e-9)
        medial = _line(bottom, "inward (medial) + / outward (lateral) \u2212")
        np.testing.assert_allclose(medial, 1e3 * _medial(side) * shift[:, 1], atol=1e-9)
        # inversion tilts the sole inward about a point below the ankle: the ankle centre,
        # above the plate, swings outward (lateral), for either foot
        i = int(np.argmax(np.abs(d.q[:, 1])))
        assert medial[i] < -0.5 * 1e3 * CENTRE[2] * np.sin(INVERSION)
        assert "no limit set" in " ".join(t.get_text() for t in top.texts)
        assert f"{side} foot" in top.figure.get_suptitle()
    # mirror images: the same distances and directions
    r, left = (planned[s][0].plan for s in ("right", "left"))
    np.testing.assert_allclose(_line(plot_ankle(r).axes[1], "up + / down \u2212"),
                               _line(plot_ankle(left).axes[1], "up + / down \u2212"),
                               atol=1e-6)


def test_ankle_figure_draws_the_limit_when_near_and_names_it_when_far(tmp_path) -> None:
    base = prepare(_exercise(tmp_path, "right")).plan
    worst = base.report()["ankle_misalignment"]["max"]
    near = prepare(_exercise(tmp_path, "right"),
                   limits={"ankle_misalignment_max": 1.05 * worst}).plan
    top = plot_ankle(near).axes[0]
    assert any(y == pytest.approx(1e3 * 1.05 * worst) for y in _hlines(top))
    assert top.get_ylim()[1] > 1e3 * 1.05 * worst
    far = prepare(_exercise(tmp_path, "right"), limits={"ankle_misalignment_max": 0.15}).plan
    top = plot_ankle(far).axes[0]
    assert 150.0 not in _hlines(top) and top.get_ylim()[1] < 100.0
    assert "off the scale: patient's limit 150 mm" in " ".join(t.get_text() for t in top.texts)
    assert "ankle" in plan_figures(far)  # part of every plan's figures with a patient


# ====================================================================== the report
def test_report_section_in_words_for_either_foot(planned) -> None:
    for side, (rp, files) in planned.items():
        rep = json.loads(files["report.json"])
        a = rep["ankle_misalignment"]
        shift = (_numpy_ankle(rp.plan.dense.q, CENTRE) - np.asarray(CENTRE)) \
            * np.array([1.0, _medial(side), 1.0])
        want = {"forward": shift[:, 0].max(), "backward": -shift[:, 0].min(),
                "medial": shift[:, 1].max(), "lateral": -shift[:, 1].min(),
                "up": shift[:, 2].max(), "down": -shift[:, 2].min()}
        for k, v in want.items():
            assert a["directions"][k] == pytest.approx(max(v, 0.0), abs=1e-12), k
        assert a["side"] == side and a["directions"]["lateral"] > 5 * a["directions"]["medial"]
        page = files["report.html"].decode()
        page = page.split("The ankle&#x27;s alignment", 1)[1].split("Actuator forces", 1)[0]
        for words, key in (("outward (lateral)", "lateral"), ("toward the toes", "forward")):
            assert f"<td>{words}</td><td>{1e3 * a['directions'][key]:.1f}</td>" in page
        assert "15 mm toward the toes" in page  # the centre's place in the foot's words
        # no limit: said with the limit's own words and where to set it
        assert f"No limit is set on {LIMITS['ankle_misalignment_max'].words}" in page.replace(
            "&#x27;", "'")
        assert "pivot: platform" in page and "-0.0" not in page


def test_report_names_a_close_limit_in_its_own_words(tmp_path) -> None:
    worst = prepare(_exercise(tmp_path, "left")).plan.report()["ankle_misalignment"]["max"]
    rp = prepare(_exercise(tmp_path, "left"), limits={"ankle_misalignment_max": 1.04 * worst})
    files = exercise_files(rp, pdf=False)
    rep = json.loads(files["report.json"])
    words = LIMITS["ankle_misalignment_max"].words
    close = [w for w in rep["warnings"] if words[0].upper() + words[1:] in w]
    assert len(close) == 1 and f"{1e3 * 1.04 * worst:.1f} mm" in close[0]
    text = " ".join(ankle_words(rep))
    assert f"Limit on {words}: {1e3 * 1.04 * worst:.1f} mm" in text
    page = files["report.html"].decode().replace("&#x27;", "'")
    # the ankle table's "in all" row is yellow, like the safety margins' row
    assert "<tr class=\"close\"><td>in all</td>" in page


def test_mixed_pivots_in_a_session_are_named_per_item() -> None:
    a = {"max": 0.02, "rms": 0.01, "time": 1.0, "horizontal": {"max": 0.02, "rms": 0.01},
         "vertical": {"max": 0.001, "rms": 0.0005}, "centre": [0.0, 0.0, 0.08],
         "pivot": "platform", "limit": None, "side": "left"}
    rep = {"kind": "session", "ankle_misalignment": a,
           "items": [{"item": 1, "pivot": "platform"}, {"item": 2, "pivot": "ankle"}]}
    assert "Item 2 turns about the ankle (pivot: ankle)" in " ".join(ankle_words(rep))
    rep["items"][0]["pivot"] = "ankle"
    text = " ".join(ankle_words(rep))
    assert "the session turns about the ankle" in text and "Item" not in text
    assert ankle_words({"kind": "exercise"}) == []  # no patient, no section


# ====================================================================== data frames
def test_plan_dataframe_has_the_ankle_columns_in_m(planned) -> None:
    rp, files = planned["left"]
    df = rp.plan.to_dataframe()
    csv = pd.read_csv(io.BytesIO(files["plan.csv"]))
    assert list(df.columns) == list(csv.columns)
    assert list(df.columns[-3:]) == ["ankle_x", "ankle_y", "ankle_z"]
    assert all(df.attrs["units"][c] == "m" for c in ("ankle_x", "ankle_y", "ankle_z"))
    got = df[["ankle_x", "ankle_y", "ankle_z"]].to_numpy()
    np.testing.assert_allclose(got, _numpy_ankle(rp.plan.dense.q, CENTRE), atol=1e-12)
    np.testing.assert_allclose(got[0], CENTRE, atol=1e-12)  # at the home pose A = c
    np.testing.assert_allclose(csv[["ankle_x", "ankle_y", "ankle_z"]].to_numpy(), got,
                               rtol=1e-9, atol=1e-12)


def test_anatomical_prescription_is_read_as_written(tmp_path) -> None:
    """An exercise in anatomical angles is prescribed about the ankle's axes: the report's
    prescription gives those angles (here 0.2 rad of inversion about the subtalar axis, for
    a left foot), not the platform tilt that comes closest to them."""
    from prs3opt.report import exercise_report

    ex = _exercise(tmp_path, "left", angles="anatomical", pivot="ankle", reference={
        "type": "sequence", "parts": [
            {"type": "ramp", "duration": 1.0, "to": [0.0, 0.2, 0.0]},
            {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]})
    rp = prepare(ex)
    rep = exercise_report(rp)
    p = rep["prescription"]
    got = {d["direction"]: d["prescribed_deg"] for d in p["directions"]}
    assert p["angles"] == "anatomical"
    assert got["inversion"] == pytest.approx(np.degrees(0.2), abs=1e-9)
    assert got["eversion"] == got["plantarflexion"] == got["dorsiflexion"] == 0.0
    # the platform's tilt: a left foot's inversion is alpha < 0, smaller than the rotation
    # about the inclined subtalar axis (the plate cannot spin about the vertical)
    alpha = rp.plan.dense.q[:, 1]
    assert 0.0 < -alpha.min() < 0.2
    reached = {r["direction"]: r["reached_deg"] for r in rep["clinical"]["directions"]}
    assert reached["inversion"] == pytest.approx(np.degrees(-alpha.min()), abs=1e-9)
    page = exercise_files(rp, pdf=False)["report.html"].decode().replace("&#x27;", "'")
    assert "The angles are about the ankle's own axes" in page
