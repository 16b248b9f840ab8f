"""The limits table: one definition per limit, consistent with the robot file's schema."""

from __future__ import annotations

import math

import pytest

from prs3opt.config import Limits
from prs3opt.limits import (
    LIMITS,
    RELATIVE_TOLERANCE,
    ROBOT_LIMIT_KEYS,
    Margin,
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
