"""The Python API's views of a plan: pandas data frames that are plan.csv and setpoints.csv,
with their units, and short reprs.

The units are checked by what they mean, independently of the table that states them: a rate
column is the finite difference of its coordinate over ``t`` in s, the sliders stand at
H = 229.1 mm at the home pose (MODEL.md) and the forces are the robot's inverse dynamics in N.
"""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest

from prs3opt.exercise import PlanningExercise
from prs3opt.outputs import robot_plan_files
from prs3opt.pipeline import prepare
from prs3opt.session import plan_session, session_from_dict

QUICK = PlanningExercise.model_validate({
    "name": "quick", "patient": "default", "mode": "shaped",
    "reference": {"type": "sequence", "parts": [
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.1, 0.15]},
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
    "ocp": {"intervals": 30}})


@pytest.fixture(scope="module")
def planned():
    rp = prepare(QUICK)
    files = robot_plan_files(rp, figures=False)
    return rp, files


def _csv(files: dict, name: str) -> pd.DataFrame:
    return pd.read_csv(io.BytesIO(files[name]))


def test_plan_dataframe_is_plan_csv_with_units(planned) -> None:
    rp, files = planned
    df = rp.plan.to_dataframe()
    csv = _csv(files, "plan.csv")
    assert list(df.columns) == list(csv.columns)
    np.testing.assert_allclose(df.to_numpy(), csv.to_numpy(), rtol=1e-9, atol=1e-12)
    units = df.attrs["units"]
    assert set(units) == set(df.columns)
    # the units mean what they say
    assert units["t"] == "s" and units["alpha"] == "rad" and units["dalpha"] == "rad/s"
    dt = np.diff(df["t"].to_numpy())
    fd = np.diff(df["alpha"].to_numpy()) / dt
    mid = 0.5 * (df["dalpha"].to_numpy()[1:] + df["dalpha"].to_numpy()[:-1])
    assert np.abs(fd - mid).max() < 1e-3 * np.abs(mid).max()
    assert units["H1"] == "m" and df["H1"].iloc[0] == pytest.approx(0.2291, abs=1e-4)
    assert units["dH1"] == "m/s" and units["ddH1"] == "m/s^2" and units["dddH1"] == "m/s^3"
    assert units["F1"] == "N"
    d = rp.plan.dense
    F = rp.plan.problem.robot.inverse_dynamics(d.q, d.dq, d.ddq, rp.plan.problem.load, t=d.t)
    np.testing.assert_allclose(df[["F1", "F2", "F3"]].to_numpy(), F, rtol=1e-6, atol=1e-6)
    assert df.attrs["exercise"] == "quick" and df.attrs["mode"] == "shaped"


def test_setpoints_dataframe_is_setpoints_csv_with_units(planned) -> None:
    rp, files = planned
    df = rp.setpoints.to_dataframe()
    csv = _csv(files, "setpoints.csv")
    assert list(df.columns) == list(csv.columns)
    np.testing.assert_allclose(df.to_numpy(), csv.to_numpy(), rtol=1e-9, atol=1e-12)
    units = df.attrs["units"]
    assert set(units) == set(df.columns)
    assert units["t"] == "s" and df.attrs["rate_hz"] == rp.setpoints.rate
    assert np.diff(df["t"].to_numpy()) == pytest.approx(1.0 / df.attrs["rate_hz"])
    assert units["H1"] == "m" and units["dH1"] == "m/s" and units["u1"] == "N"
    fd = np.diff(df["H1"].to_numpy()) * df.attrs["rate_hz"]
    mid = 0.5 * (df["dH1"].to_numpy()[1:] + df["dH1"].to_numpy()[:-1])
    assert np.abs(fd - mid).max() < 1e-2 * np.abs(mid).max()


def test_reprs_are_short_and_say_what_matters(planned) -> None:
    rp, _ = planned
    text = repr(rp.plan)
    assert len(text) < 300 and "\n" not in text
    assert "'quick'" in text and "shaped" in text and f"{rp.plan.duration:.2f} s" in text
    assert "patient default" in text and str(rp.plan.dense.t.size) in text
    tightest = min(rp.plan.verification.margins.items(),
                   key=lambda kv: kv[1].margin / abs(kv[1].bound) if kv[1].bound else np.inf)
    assert f"tightest limit {tightest[0]}" in text
    assert len(repr(rp.setpoints)) < 250 and str(rp.setpoints.t.size) in repr(rp.setpoints)
    assert len(repr(rp)) < 600 and text in repr(rp)


@pytest.fixture(scope="module")
def session():
    cfg = session_from_dict({
        "name": "frames", "patient": "default", "rest_start_s": 0.5,
        "rest_between_items_s": 0.5, "rest_end_s": 0.5, "intervals": 30,
        "warmup_percent": [50], "items": [
            {"movement": "dorsiflexion_plantarflexion", "dorsiflexion_deg": 8,
             "plantarflexion_deg": 12, "speed_deg_s": 30, "hold_s": 0.2, "repetitions": 3,
             "rest_between_s": 0.25},
            {"movement": "inversion_eversion", "inversion_deg": 10, "eversion_deg": 5,
             "speed_deg_s": 30, "hold_s": 0.2, "repetitions": 1}]}, file="frames.yaml")
    return plan_session(cfg, progress=False)


def test_session_dataframe_places_every_sample_on_the_timeline(session) -> None:
    sp = session
    df = sp.to_dataframe()
    header = _csv_header(sp)
    assert list(df.columns) == [*header, "part", "item", "repetition", "amplitude_percent"]
    assert len(df) == sp.dense.t.size
    assert df.attrs["units"]["amplitude_percent"] == "%" and df.attrs["side"] == "right"
    for seg in sp.segments:
        inside = (df["t"] > seg.start + 1e-6) & (df["t"] < seg.start + seg.duration - 1e-6)
        part = df.loc[inside]
        assert (part["part"] == seg.kind).all()
        if seg.kind == "rest":
            assert part["item"].isna().all() and part["amplitude_percent"].isna().all()
        else:
            assert (part["item"] == seg.item + 1).all()
            assert (part["repetition"] == seg.repetition + 1).all()
            np.testing.assert_allclose(part["amplitude_percent"], 100 * seg.scale)
    # the warm-up repetition at 50 % reaches half of the 12 deg of plantarflexion
    first = df[(df["item"] == 1) & (df["repetition"] == 1)]
    assert np.degrees(first["beta"].max()) == pytest.approx(6.0, abs=1e-3)
    full = df[(df["item"] == 1) & (df["repetition"] == 3)]
    assert np.degrees(full["beta"].max()) == pytest.approx(12.0, abs=1e-3)
    reps = df.dropna(subset=["item"]).groupby(["item", "repetition"]).size()
    assert len(reps) == 4  # 3 + 1 repetitions


def _csv_header(sp) -> list[str]:
    from prs3opt.plan import dense_csv

    return dense_csv(sp.dense).splitlines()[0].split(",")


def test_session_repr_counts_what_the_timeline_holds(session) -> None:
    text = repr(session)
    assert len(text) < 300 and "\n" not in text
    assert "'frames'" in text and "patient default (right foot)" in text
    assert "2 items, 4 repetitions (3 distinct plans)" in text
