"""The plan figures: axes fitted to their data with the near limits drawn, lengths in mm,
anatomical signs for either foot, the path figure fitted to the working range.

Expected values come from the plan's own samples converted by hand (1e3 for mm, degrees),
from the robot file's limits (configs/robot/paper.yaml: 250 N, 100..350 mm, 250 mm/s) and
from MODEL.md's conventions, not from the plotting code.
"""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest

from prs3opt.exercise import PlanningExercise
from prs3opt.pipeline import prepare
from prs3opt.plan_plots import (
    fit_axis,
    plan_figures,
    plot_angles,
    plot_forces,
    plot_rom_path,
    plot_sliders,
)

#: Toes down to 0.15 rad, an inversion (right foot) of 0.1 rad, and back, for the default patient.
QUICK = PlanningExercise.model_validate({
    "name": "quick", "patient": "default", "mode": "shaped",
    "reference": {"type": "sequence", "parts": [
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.1, 0.15]},
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
    "ocp": {"intervals": 30}})


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def plan():
    return prepare(QUICK).plan


def _hlines(ax) -> list[float]:
    """The y of every horizontal line drawn across the axes."""
    out = []
    for ln in ax.get_lines():
        x, y = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
        if y.size == 2 and y[0] == y[1] and tuple(x) == (0.0, 1.0):
            out.append(float(y[0]))
    return out


def _notes(ax) -> str:
    return " ".join(t.get_text() for t in ax.texts)


def test_fit_axis_keeps_the_data_readable_and_names_the_far_limits() -> None:
    fig, ax = plt.subplots()
    data = np.linspace(20.0, 45.0, 50)
    ax.plot(data)
    style = {"color": "k", "ls": ":"}
    hidden = fit_axis(ax, [data], [(250.0, "upper force limit", style),
                                   (-250.0, "lower force limit", style)], unit="N")
    lo, hi = ax.get_ylim()
    assert lo <= 20.0 and hi >= 45.0 and hi - lo < 2 * 25.0  # 20..45 N fills the axes
    assert sorted(hidden) == ["lower force limit", "upper force limit"]
    assert "250 N" in _notes(ax) and _hlines(ax) == []
    # a limit near the data (46 N: 1 N above a 25 N span) is drawn and kept in view
    fig, ax = plt.subplots()
    assert fit_axis(ax, [data], [(46.0, "upper force limit", style)], unit="N") == []
    assert _hlines(ax) == [46.0] and ax.get_ylim()[1] > 46.0
    # always-drawn lines stay in view however far; optional ones are left out silently
    fig, ax = plt.subplots()
    fit_axis(ax, [data], always=[(300.0, "working range", style)],
             optional=[(-900.0, "anatomical range", style)])
    assert _hlines(ax) == [300.0] and ax.get_ylim()[1] > 300.0 and _notes(ax) == ""


def test_forces_figure_is_fitted_and_shows_a_binding_limit(plan) -> None:
    F = plan.dense.F
    ax = plot_forces(plan).axes[0]
    lo, hi = ax.get_ylim()
    assert lo <= F.min() and hi >= F.max()
    assert hi - lo < 1.5 * (F.max() - F.min()) + 2.0  # not stretched to +-250 N
    assert 250.0 not in _hlines(ax) and "250" in _notes(ax)
    # with the upper limit 3 % above the peak force, its line is drawn in view
    bound = 1.03 * float(F.max())
    tight = prepare(QUICK, limits={"force_max": bound}).plan
    ax = plot_forces(tight).axes[0]
    assert any(math.isclose(y, bound) for y in _hlines(ax))
    assert ax.get_ylim()[1] > bound


def test_slider_figure_is_in_mm(plan) -> None:
    top, bottom = plot_sliders(plan).axes
    assert "[mm]" in top.get_ylabel() and "[mm/s]" in bottom.get_ylabel()
    h1 = next(ln for ln in top.get_lines() if ln.get_label() == "actuator 1")
    np.testing.assert_allclose(h1.get_ydata(), 1e3 * plan.dense.H[:, 0])
    # the home pose: H = L cos(theta) = 229.1 mm (MODEL.md), at rest at the start
    assert h1.get_ydata()[0] == pytest.approx(229.1, abs=0.1)
    # the paper robot's stroke, 100 .. 350 mm, lies within 1.5 spans of this motion or not
    span = np.ptp(1e3 * plan.dense.H)
    for end in (100.0, 350.0):
        gap = min(abs(end - 1e3 * plan.dense.H.min()), abs(end - 1e3 * plan.dense.H.max()))
        assert (end in _hlines(top)) == (gap <= max(1.5 * span, 0.1 * end))


def test_angle_figure_names_the_directions_and_draws_the_working_range(plan) -> None:
    fig = plot_angles(plan)
    sag, fro, speed = fig.axes
    words = " ".join(t.get_text() for t in sag.texts + fro.texts)
    for w in ("plantarflexion", "dorsiflexion", "inversion", "eversion"):
        assert w in words
    # default patient: working range 0.8 x (50, 20) deg plantar/dorsi, (35, 15) inv/ev
    assert {40.0, -16.0} <= {round(y, 6) for y in _hlines(sag)}
    assert {28.0, -12.0} <= {round(y, 6) for y in _hlines(fro)}
    # right foot: inversion is +alpha (0.1 rad = 5.73 deg)
    (line,) = [ln for ln in fro.get_lines() if ln.get_label() == "planned"]
    assert np.max(line.get_ydata()) == pytest.approx(math.degrees(0.1), abs=1e-3)
    # the foot plate's speed in deg/s
    (w,) = speed.get_lines()[:1]
    np.testing.assert_allclose(w.get_ydata(),
                               np.degrees(np.linalg.norm(plan.dense.omega, axis=1)))


def test_path_figure_is_fitted_to_the_working_range(plan) -> None:
    ax = plot_rom_path(plan).axes[0]
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    # the working box (-12..28 deg eversion/inversion, -16..40 deg dorsi/plantar) in view,
    # with a margin, and not the +-100 deg of the whole map
    assert x0 < -12.0 and x1 > 28.0 and y0 < -16.0 and y1 > 40.0
    assert x1 - x0 < 1.5 * 40.0 and y1 - y0 < 1.5 * 56.0


def test_plan_figures_thin_long_plans_for_drawing(plan) -> None:
    figs = plan_figures(plan, samples=100)
    assert set(figs) == {"angles", "forces", "sliders", "rom_path", "ankle"}  # a patient
    line = figs["forces"].axes[0].get_lines()[0]
    assert len(line.get_xdata()) <= 101 < plan.dense.t.size
    assert line.get_xdata()[-1] == plan.dense.t[-1]  # the last sample is kept
