"""The limits table: one definition per limit, consistent with the robot file's schema."""

from __future__ import annotations

import math

import numpy as np
import pytest

from prs3opt.config import Limits
from prs3opt.limits import (
    LIMITS,
    RELATIVE_TOLERANCE,
    ROBOT_LIMIT_KEYS,
    Margin,
    backed_off,
    margin_of,
    nominal_bounds,
    passed,
    spec,
    tightens,
    tolerance,
)


def test_every_robot_limit_key_is_defined_once():
    patient = {k for k, s in LIMITS.items() if s.source == "patient"}
    assert set(ROBOT_LIMIT_KEYS) == set(Limits.model_fields) - patient
    assert len(set(LIMITS)) == len(LIMITS)


@pytest.mark.parametrize("key", list(LIMITS))
def test_each_limit_has_a_unit_sense_and_words(key):
    s = LIMITS[key]
    assert s.sense in ("upper", "lower")
    assert s.words and s.quantity
    assert s.scale > 0


def test_per_slider_report_names_resolve():
    assert spec("force_max_2") is LIMITS["force_max"]
    assert spec("force_min_3") is LIMITS["force_min"]
    with pytest.raises(KeyError, match="no limit named"):
        spec("slider_velocity_2")
    with pytest.raises(KeyError):
        spec("force_max_4")


@pytest.mark.parametrize(("key", "value", "hardware", "expected"), [
    ("force_max", 120.0, 250.0, True), ("force_max", 250.0, 250.0, True),
    ("force_max", 250.0000001, 250.0, False), ("force_min", -100.0, -250.0, True),
    ("force_min", -300.0, -250.0, False), ("stroke_min", 0.11, 0.10, True),
    ("stroke_min", 0.09, 0.10, False), ("stroke_max", 0.36, 0.35, False),
    ("stroke_min", -1.0e308, 0.10, False), ("slider_jerk", None, 60.0, False),
    ("slider_jerk", 30.0, None, True), ("condition_max", None, None, True),
    ("force_max", [100.0, 260.0, 100.0], 250.0, False),
    ("force_max", [100.0, 250.0, 100.0], [100.0, 250.0, 200.0], True),
    ("force_max", 150.0, [100.0, 250.0, 200.0], False),
])
def test_tightens(key, value, hardware, expected):
    assert tightens(key, value, hardware) is expected


def test_tolerance_is_rounding_only():
    assert tolerance("force_max", 250.0) == pytest.approx(250.0 * RELATIVE_TOLERANCE)
    # a zero bound falls back to the quantity's scale, never to zero
    assert 0 < tolerance("reachability", 0.0) <= 1e-9
    assert tolerance("force_max", math.inf) == RELATIVE_TOLERANCE


def test_margin_sense_and_violation():
    up, low = LIMITS["force_max"], LIMITS["stroke_min"]
    assert up.margin(40.0, 45.0) == 5.0 and low.margin(0.2, 0.1) == pytest.approx(0.1)
    m = Margin("force_max_1", -1e-12, 45.0 + 1e-12, 45.0, 1.0, 3, "N", tolerance("force_max", 45))
    assert not m.violated
    m2 = Margin("force_max_1", -1e-6, 45.0 + 1e-6, 45.0, 1.0, 3, "N", tolerance("force_max", 45))
    assert m2.violated
    nan = Margin("force_max_1", math.nan, math.nan, 45.0, 1.0, 3, "N", 1e-9)
    assert nan.violated


# ---------------------------------------------------------------------- one margin rule
def test_margin_of_takes_the_worst_sample_and_slider() -> None:
    t = np.linspace(0.0, 1.0, 5)
    f = np.array([[10.0, 20, 30], [10, 20, 46], [10, 45.5, 30], [10, 20, 30], [10, 20, 30]])
    m = margin_of("force_max_3", f[:, 2], 45.0, t)
    assert (m.margin, m.value, m.bound, m.index, m.time) == (-1.0, 46.0, 45.0, 1, 0.25)
    assert m.violated and m.count == 1 and m.slider is None
    # one value per slider: the worst slider is recorded, and every sample beyond is counted
    m = margin_of("force_max", f, 45.0, t)
    assert (m.slider, m.index, m.count) == (3, 1, 2)
    # a symmetric limit bounds the magnitude; a lower one the value from below
    v = margin_of("slider_velocity", np.array([0.1, -0.3, 0.2]), 0.25, t[:3])
    assert v.value == 0.3 and v.margin == pytest.approx(-0.05)
    s = margin_of("stroke_min", np.array([0.2, 0.1 - 1e-12, 0.15]), 0.1, t[:3])
    assert s.margin == pytest.approx(-1e-12) and not s.violated  # rounding only
    s = margin_of("stroke_min", np.array([0.2, 0.1 - 1e-9, 0.15]), 0.1, t[:3])
    assert s.violated and s.excess == pytest.approx(1e-9)
    # NaN (an unreachable pose) is beyond any bound
    n = margin_of("reachability", np.array([0.01, np.nan]), 0.0, t[:2])
    assert n.violated and n.index == 1 and n.margin == -math.inf


def test_a_violation_record_round_trips() -> None:
    m = margin_of("force_min_2", np.array([3.0, -251.0, 2.0]), -250.0, np.array([0, 1, 2.0]))
    rec = m.violation()
    assert rec["limit"] == "force_min_2" and rec["excess"] == pytest.approx(1.0)
    assert Margin.from_violation(rec) == m
    assert passed([rec, {"limit": "join_at_rest", "time": 1.0}]) == [m]
    ok = margin_of("force_min_2", np.array([3.0]), -250.0, np.array([0.0]))
    assert passed([ok.violation()]) == []
    assert "force_min_2 at t = 1 s" in m.describe() and "beyond it by 1" in m.describe()


@pytest.mark.parametrize(("key", "bound", "expected"), [
    ("force_max", 250.0, 250.0 - 2.5e-3), ("force_min", -250.0, -250.0 + 2.5e-3),
    ("stroke_min", 0.1, 0.1 + 1e-6), ("stroke_max", 0.35, 0.35 - 3.5e-6),
    ("reachability", 0.0, 1e-7),  # a zero bound: relative to the quantity's scale
    ("slider_velocity", 0.04, 0.04 - 1e-6), ("force_max", math.inf, math.inf),
])
def test_backed_off_moves_a_bound_inwards(key, bound, expected) -> None:
    assert backed_off(key, bound, 1e-5) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_nominal_bounds_are_the_limits_as_written(robot) -> None:
    lim = robot.limits.merged({"force_max": [100.0, 120.0, 250.0], "slider_jerk": None})
    rom = ((-0.2, 0.4), (-0.3, 0.7))
    b = nominal_bounds(lim, rom)
    assert b["force_max"] == (100.0, 120.0, 250.0) and b["force_min"] == (-250.0,) * 3
    assert "slider_jerk" not in b and b["reachability"] == 0.0
    assert b["range_of_motion_beta_max"] == 0.7 and b["stroke_min"] == lim.stroke_min
    assert set(b) <= set(LIMITS)


def test_every_checker_reports_under_the_tables_names(robot) -> None:
    """The margins of the workspace, the dense check, the stream's re-check and the safe
    stop, and the OCP's row blocks, all name limits of the table."""
    from prs3opt.exercise import PlanningExercise
    from prs3opt.ocp import all_blocks
    from prs3opt.pipeline import setpoints_for
    from prs3opt.plan import plan_exercise

    q = np.array([[0.0, 0.1, -0.1], [0.01, 0.0, 0.2]])
    assert set(robot.workspace_margins(q)) <= set(LIMITS)
    ex = PlanningExercise.model_validate({
        "robot": "paper", "patient": "default", "mode": "track", "ocp": {"intervals": 20},
        "reference": {"type": "ramp", "duration": 0.5, "to": [0.0, 0.05, 0.05]}})
    plan = plan_exercise(ex, robot=robot)
    sp, stop = setpoints_for(plan)
    names = [*plan.verification.margins, *sp.margins, *stop.margins]
    for name in names:
        spec(name)  # raises KeyError for a name the table does not know
    assert {"force_max_1", "range_of_motion_beta_max", "rest_at_ends"} <= set(
        plan.verification.margins)
    assert {"force_max_1", "stroke_max_between_samples", "drive_thrust"} <= set(sp.margins)
    assert set(stop.margins) == {"safe_stop_stroke_min", "safe_stop_stroke_max"}
    for block in all_blocks(plan.problem):
        assert set(block.limits) <= set(LIMITS), block.name
    # the report's back-off names them too, with how close the plan came
    back = plan.report()["backoff"]
    assert set(back["limits"]) <= set(LIMITS) and back["rounds"] >= 1
    assert all(v["relative_margin"] is None or v["relative_margin"] >= -1e-9
               for v in back["limits"].values())
