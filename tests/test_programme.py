"""Programmes: the range grows as configured and never passes the patient's working range.

The caps are typed from the patient files (anatomical range times the working fraction, in
degrees), the growth from the programme's numbers; nothing is taken from prs3opt.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from prs3opt.exceptions import ConfigError
from prs3opt.outputs import write_programme
from prs3opt.programme import load_programme, programme_from_dict
from prs3opt.report import session_report
from prs3opt.session import plan_session

# default patient: dorsiflexion 20, plantarflexion 50, inversion 35, eversion 15 deg; x 0.8
# (the file gives radians to 6 decimals: 1e-6 rad, 6e-5 deg, hence ROUND below)
ROUND = 1e-4
WORKING = {"dorsiflexion": 16.0, "plantarflexion": 40.0, "inversion": 28.0, "eversion": 12.0}

TEMPLATE = {
    "name": "tiny", "patient": "default", "warmup_percent": [], "rest_start_s": 0.3,
    "rest_between_items_s": 0.5, "rest_end_s": 0.3, "speed_limit_deg_s": 30, "intervals": 30,
    "items": [
        {"movement": "dorsiflexion_plantarflexion", "dorsiflexion_deg": 6,
         "plantarflexion_deg": 10, "speed_deg_s": 20, "repetitions": 1},
        {"movement": "inversion_eversion", "inversion_deg": 5, "eversion_deg": 4,
         "speed_deg_s": 20, "repetitions": 1},
    ],
}


@pytest.fixture
def programme(tmp_path):
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(TEMPLATE))
    prog = {"name": "p", "session": str(tmp_path / "tiny.yaml"), "weeks": 2,
            "sessions_per_week": 3, "range_step_deg": 2.0, "speed_step_deg_s": 3.0,
            "speed_max_deg_s": 28.0, "limit_margin_deg": 0.5}
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(prog))
    return load_programme(tmp_path / "p.yaml")


def test_range_grows_as_configured_and_is_clipped_at_the_working_range(programme) -> None:
    sessions = programme.sessions()
    assert len(sessions) == 6
    start = {"dorsiflexion": 6, "plantarflexion": 10, "inversion": 5, "eversion": 4}
    for s in sessions:
        n = s.index
        got = {**s.ranges[0], **s.ranges[1]}
        for d, r0 in start.items():
            want = min(r0 + 2.0 * n, WORKING[d] - 0.5)
            assert math.degrees(got[d]) == pytest.approx(want, abs=ROUND)
            assert math.degrees(got[d]) <= WORKING[d] + ROUND  # never beyond the limit
        # the speed grows by 3 deg/s per session up to 28 deg/s
        for v in s.speeds:
            assert math.degrees(v) == pytest.approx(min(20 + 3 * n, 28), abs=1e-9)
    # eversion 4 + 2n passes 11.5 deg from session 5 on (n = 4): clipped and said so
    assert not [c for c in sessions[3].clipped if "the eversion of" in c]
    notes = [c for c in sessions[4].clipped if "the eversion of" in c]
    assert notes and "clipped to 11.5 deg" in notes[0] and "12.0 deg" in notes[0]
    assert notes[0] in sessions[4].config.notes
    assert any("speed" in c for c in sessions[3].clipped)  # 20 + 9 = 29 > 28


def test_left_foot_caps_are_anatomical(tmp_path, programme) -> None:
    (tmp_path / "left.yaml").write_text(yaml.safe_dump({
        "name": "left", "side": "left",
        "range_of_motion": {"dorsiflexion_deg": 20, "plantarflexion_deg": 50,
                            "inversion_deg": 20, "eversion_deg": 10,
                            "working_fraction": 0.5}}))
    cfg = programme.config.model_copy(update={"patient": str(tmp_path / "left.yaml"),
                                              "source": str(tmp_path / "p.yaml")})
    left = load_programme(cfg)
    last = left.sessions()[-1]
    # caps: inversion 20 x 0.5 - 0.5 = 9.5, eversion 10 x 0.5 - 0.5 = 4.5 deg
    assert math.degrees(last.ranges[1]["inversion"]) == pytest.approx(min(5 + 10, 9.5))
    assert math.degrees(last.ranges[1]["eversion"]) == pytest.approx(4.5)


def test_programme_file_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match=r"p.yaml: range_step_deg: .*\(got -1 deg\)"):
        programme_from_dict({"session": "default", "range_step_deg": -1}, file="p.yaml")
    with pytest.raises(ConfigError, match="weeks"):
        programme_from_dict({"session": "default", "weeks": 0}, file="p.yaml")


def test_shipped_programme_never_exceeds_the_patients_limits() -> None:
    prog = load_programme("three_weeks")
    rows = prog.table()
    assert rows and all(r["range_deg"] <= r["working_limit_deg"] for r in rows)
    first = [r for r in rows if r["session"] == 1]
    last = [r for r in rows if r["session"] == prog.count]
    assert sum(r["range_deg"] for r in last) > sum(r["range_deg"] for r in first)


def test_last_session_plans_within_the_limits_and_reports_the_clipping(programme,
                                                                       tmp_path) -> None:
    last = programme.sessions()[-1]
    sp = plan_session(last.config, progress=False)
    q = sp.dense.q
    # right foot: plantarflexion beta > 0, dorsiflexion beta < 0, inversion alpha > 0
    assert math.degrees(q[:, 2].max()) == pytest.approx(min(10 + 10, 39.5), abs=ROUND)
    assert math.degrees(-q[:, 2].min()) == pytest.approx(15.5, abs=ROUND)
    assert math.degrees(-q[:, 1].min()) == pytest.approx(11.5, abs=ROUND)
    assert np.degrees(q[:, 2]).min() >= -WORKING["dorsiflexion"] - ROUND
    assert np.degrees(q[:, 1]).min() >= -WORKING["eversion"] - ROUND
    rep = session_report(sp)
    assert any("clipped to 11.5 deg" in w for w in rep["warnings"])
    written = write_programme(programme, tmp_path / "prog")
    assert (tmp_path / "prog" / "programme.png").stat().st_size > 1000
    text = written["programme.csv"].read_text().splitlines()
    assert text[0].startswith("session,week,number,item,name,direction,range_deg")
    assert len(text) == 1 + 6 * 4
