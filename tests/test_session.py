"""Sessions: therapist units at loading, movements, warm-up, joins at rest, whole-session check.

Expected values are typed from the files' numbers (degrees converted with math.radians here)
and from MODEL.md's sign conventions, never taken from prs3opt.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from prs3opt.exceptions import ConfigError, InfeasiblePlan
from prs3opt.exercise import PlanningExercise
from prs3opt.outputs import write_session_plan
from prs3opt.session import (
    SessionItem,
    load_session,
    movement_reference,
    plan_session,
    scale_reference,
    session_from_dict,
)
from prs3opt.units import to_si

QUICK = {"name": "quick", "robot": "paper", "mode": "shaped",
         "reference": {"type": "sequence", "parts": [
             {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.15]},
             {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]}}

SMALL = {
    "name": "small", "patient": "default", "warmup_percent": [50],
    "rest_start_s": 0.5, "rest_between_items_s": 1.0, "rest_end_s": 0.5,
    "speed_limit_deg_s": 40, "intervals": 30,
    "items": [
        {"movement": "dorsiflexion_plantarflexion", "dorsiflexion_deg": 8,
         "plantarflexion_deg": 12, "speed_deg_s": 25, "hold_s": 0.5, "repetitions": 3,
         "rest_between_s": 0.25},
        {"exercise": QUICK, "repetitions": 2, "rest_between_s": 0.5},
    ],
}


# ---------------------------------------------------------------------- units and loading
def test_therapist_units_are_converted_once_at_loading() -> None:
    cfg = session_from_dict(SMALL)
    item = cfg.items[0]
    assert item.plantarflexion == pytest.approx(math.radians(12))
    assert item.dorsiflexion == pytest.approx(math.radians(8))
    assert item.speed == pytest.approx(math.radians(25))
    assert cfg.speed_limit == pytest.approx(math.radians(40))
    assert cfg.warmup == [pytest.approx(0.5)]
    assert item.hold_s == 0.5 and item.repetitions == 3
    # the inline exercise is SI and left alone
    assert cfg.items[1].exercise["reference"]["parts"][0]["to"] == [0.0, 0.0, 0.15]


def test_units_converter_refuses_text_and_double_keys() -> None:
    with pytest.raises(ConfigError, match=r"f.yaml: items\[0\].speed_deg_s: expected a finite"
                       r" number of degrees per second"):
        to_si({"items": [{"speed_deg_s": "fast"}]}, file="f.yaml")
    with pytest.raises(ConfigError, match="give speed_rad_s or speed_deg_s, not both"):
        to_si({"speed_rad_s": 0.3, "speed_deg_s": 20})


def test_validation_error_names_the_key_path_in_the_files_units() -> None:
    bad = {**SMALL, "items": [{**SMALL["items"][0], "plantarflexion_deg": 120}]}
    with pytest.raises(ConfigError, match=r"s.yaml: items\[0\].plantarflexion_deg: .*"
                       r"\(got 120 deg\)"):
        session_from_dict(bad, file="s.yaml")
    unknown = {**SMALL, "items": [{**SMALL["items"][0], "hold_deg": 3}]}
    with pytest.raises(ConfigError, match=r"items\[0\].hold_deg: unknown key"):
        session_from_dict(unknown, file="s.yaml")
    with pytest.raises(ConfigError, match="either exercise: .* or movement:"):
        session_from_dict({**SMALL, "items": [{"repetitions": 2}]})
    with pytest.raises(ConfigError, match="apply to a movement"):
        session_from_dict({**SMALL, "items": [{"exercise": "circumduction",
                                               "hold_s": 2}]})


def test_default_session_loads() -> None:
    cfg = load_session("default")
    assert len(cfg.items) >= 3
    assert cfg.items[0].plantarflexion == pytest.approx(math.radians(15))


# ---------------------------------------------------------------------- references
@pytest.mark.parametrize("side, sign", [("right", 1.0), ("left", -1.0)])
def test_movement_reaches_its_end_ranges_at_its_speed(side: str, sign: float) -> None:
    item = SessionItem(movement="inversion_eversion", inversion=math.radians(12),
                       eversion=math.radians(6), speed=math.radians(20), hold_s=1.0)
    ref = PlanningExercise(reference=movement_reference(item, side)).build_reference()
    t = np.linspace(0.0, ref.duration, 20001)
    q, dq = ref.evaluate(t)[:2]
    alpha = q[:, 1]
    # MODEL.md: right foot inversion is alpha > 0; a left foot mirrors alpha
    inv = alpha.max() if sign > 0 else -alpha.min()
    ev = -alpha.min() if sign > 0 else alpha.max()
    assert inv == pytest.approx(math.radians(12), abs=1e-9)
    assert ev == pytest.approx(math.radians(6), abs=1e-9)
    assert np.abs(q[:, 2]).max() == 0.0
    assert np.abs(dq[:, 1]).max() == pytest.approx(math.radians(20), rel=1e-3)
    # the holds: 1 s at each end range
    at_inv = np.abs(alpha - sign * math.radians(12)) < 1e-12
    assert at_inv.sum() * (t[1] - t[0]) == pytest.approx(1.0, abs=2e-3)
    np.testing.assert_allclose(q[[0, -1]], 0.0, atol=1e-12)


def test_scaling_a_reference_scales_about_the_origin() -> None:
    ex = PlanningExercise.model_validate({"reference": {"type": "sequence", "parts": [
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.05, 0.1]},
        {"type": "circumduction", "center": [0.0, 0.05, 0.1], "semi_axes": [0.1, 0.2],
         "period": 2.0, "fade": 0.5},
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]}})
    origin = (0.0, 0.0, 0.0)
    full = ex.build_reference()
    half = ex.model_copy(update={"reference": scale_reference(ex.reference, 0.5, origin)}
                         ).build_reference()
    t = np.linspace(0.0, full.duration, 501)
    np.testing.assert_allclose(half.evaluate(t)[0], 0.5 * full.evaluate(t)[0], atol=1e-12)


# ---------------------------------------------------------------------- planning
@pytest.fixture(scope="module")
def small_plan():
    return plan_session(session_from_dict(SMALL, file="small.yaml"), progress=False)


def test_session_timeline_has_the_warmup_and_the_rests(small_plan) -> None:
    sp = small_plan
    reps = [s for s in sp.segments if s.kind == "repetition"]
    assert [(s.item, s.scale) for s in reps] == [(0, 0.5), (0, 1.0), (0, 1.0), (1, 0.5),
                                                 (1, 1.0)]
    # 4 distinct repetitions planned, identical ones share a plan
    assert len(sp.repetitions) == 4
    assert reps[1].plan is reps[2].plan
    rests = sum(s.duration for s in sp.segments if s.kind == "rest")
    # each rest after a repetition ends on the next control cycle (1 ms): lengthened by
    # less than a cycle
    written = 0.5 + 0.25 + 0.25 + 1.0 + 0.5 + 0.5
    assert written <= rests < written + len(reps) * 1e-3
    assert sp.duration == pytest.approx(rests + sum(s.plan.duration for s in reps))
    # the warm-up repetition of item 1 reaches half its plantarflexion (12 deg)
    d = sp.dense
    for seg, want in ((reps[0], 6.0), (reps[1], 12.0)):
        m = (d.t >= seg.start) & (d.t <= seg.start + seg.duration)
        assert np.degrees(d.q[m, 2].max()) == pytest.approx(want, abs=1e-6)


def test_session_joins_at_rest_and_is_continuous(small_plan) -> None:
    sp = small_plan
    d = sp.dense
    dt = d.t[1] - d.t[0]
    for seg in sp.segments[1:]:
        k = int(np.argmin(np.abs(d.t - seg.start)))
        assert np.abs(d.dq[k]).max() < 1e-3  # at rest where two parts meet
        assert np.abs(d.ddq[k]).max() < 0.5
    # no jump anywhere: successive samples differ by at most the peak speed times dt
    step = np.abs(np.diff(d.q, axis=0)).max()
    assert step <= np.abs(d.dq).max() * dt * 1.01 + 1e-12
    for j in sp.joins():
        assert j["position_gap"] < 1e-6 and j["velocity"] < 1e-6
    # rests hold the rest pose exactly
    for seg in (s for s in sp.segments if s.kind == "rest"):
        m = (d.t > seg.start + 1e-9) & (d.t < seg.start + seg.duration - 1e-9)
        np.testing.assert_array_equal(d.dq[m], 0.0)


def test_whole_session_within_every_limit_on_the_dense_grid(small_plan) -> None:
    sp = small_plan
    d = sp.dense
    assert (d.t.size - 1) / d.t[-1] >= 1000.0
    assert d.t[-1] == pytest.approx(sp.duration)
    assert sp.verification.ok
    # the paper robot's limits (configs/robot/paper.yaml) and the default patient's working
    # range (20 deg dorsi, 50 deg plantar, 35 deg inversion, 15 deg eversion, times 0.8)
    tol = 1.003
    assert np.abs(d.F).max() <= 250.0 * tol
    assert np.abs(d.dH).max() <= 0.25 * tol
    assert np.abs(d.ddH).max() <= 3.0 * tol
    assert np.linalg.norm(d.omega, axis=1).max() <= math.radians(40) * tol
    assert -d.q[:, 2].min() <= 0.8 * math.radians(20) + 1e-9
    assert d.q[:, 2].max() <= 0.8 * math.radians(50) + 1e-9
    assert set(sp.verification.margins) >= {"force_max_1", "slider_velocity",
                                            "platform_speed", "range_of_motion_beta_min"}
    # the setpoint stream covers the whole session
    assert sp.setpoints.t[-1] >= sp.duration - 1.0 / sp.setpoints.rate


def test_session_writes_its_files(small_plan, tmp_path) -> None:
    written = write_session_plan(small_plan, tmp_path, pdf=False)
    assert {"plan.csv", "setpoints.csv", "report.json", "report.html"} <= set(written)
    header = (tmp_path / "plan.csv").read_text().splitlines()[0]
    assert header.startswith("t,z,alpha,beta,dz,dalpha,dbeta")
    import json

    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["kind"] == "session" and len(rep["items"]) == 2
    assert rep["items"][0]["amplitudes_percent"] == [50.0, 100.0, 100.0]


# ---------------------------------------------------------------------- failures
def test_items_must_meet_at_a_common_pose() -> None:
    off = {**QUICK, "reference": {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.1]}}
    cfg = session_from_dict({**SMALL, "items": [SMALL["items"][0], {"exercise": off}]},
                            file="s.yaml")
    with pytest.raises(ConfigError, match=r"s.yaml: items\[1\]: the exercise ends at"):
        plan_session(cfg, progress=False)


def test_an_infeasible_item_is_named() -> None:
    cfg = session_from_dict({**SMALL, "limits": {"force_max": 10.0}}, file="s.yaml")
    with pytest.raises(InfeasiblePlan, match=r"s.yaml: items\[0\] .*force_max"):
        plan_session(cfg, progress=False)


def test_an_item_may_not_loosen_the_robots_limits() -> None:
    # the exercise file would loosen the slider speed (1 m/s against the paper robot's
    # 0.25 m/s, configs/robot/paper.yaml): refused before anything is planned
    fast = {**QUICK, "limits": {"slider_velocity": 1.0}}
    cfg = session_from_dict({"name": "fast", "patient": "default", "intervals": 40,
                             "items": [{"exercise": fast}]}, file="fast.yaml")
    with pytest.raises(ConfigError, match=r"fast.yaml: items\[0\].exercise.limits."
                       r"slider_velocity: 1 m/s would loosen .* = 0.25 m/s"):
        plan_session(cfg, progress=False)
