"""Matplotlib figures of the setpoint stream, the servo design and the closed loop.

Every function takes ``ax=None`` (a matplotlib Axes, or a sequence of Axes for the
multi-panel figures; None creates a new figure) and returns the figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg", force=False)
import control as ct  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

if TYPE_CHECKING:
    from prs3opt.servo import ServoDesign, Tracking
    from prs3opt.stream import SafeStop, Setpoints

__all__ = [
    "plot_setpoints",
    "plot_safe_stop",
    "plot_step_responses",
    "plot_bode",
    "plot_tracking",
    "plot_thrust",
]

_LEGS = ("slider 1", "slider 2", "slider 3")
_MASS_LABELS = ("min", "mean", "max", "min - u", "max + u")


def _axes(ax: Axes | Sequence[Axes] | None, n: int, figsize: tuple[float, float]
          ) -> tuple[Figure, list[Axes]]:
    if ax is None:
        fig, axes = plt.subplots(n, 1, figsize=figsize, sharex=True, layout="constrained",
                                 squeeze=False)
        return fig, list(axes[:, 0])
    axes = [ax] if isinstance(ax, Axes) else list(ax)
    if len(axes) != n:
        raise ValueError(f"this figure needs {n} axes, got {len(axes)}")
    return axes[0].figure, axes


def _limit_lines(ax: Axes, bound: float | None) -> None:
    if bound is not None and np.isfinite(bound):
        for b in (-bound, bound):
            ax.axhline(b, color="0.3", ls="--", lw=1)


def _label(a: Axes, xlabel: str, ylabel: str, title: str) -> None:
    """Axis labels, title, grid and legend of a single-panel figure."""
    a.set_xlabel(xlabel)
    a.set_ylabel(ylabel)
    a.set_title(title)
    a.grid(True, alpha=0.3)
    a.legend(fontsize=8)


def _mm(bound: float | None) -> float | None:
    return None if bound is None else 1e3 * bound


def plot_setpoints(setpoints: Setpoints, ax: Sequence[Axes] | None = None) -> Figure:
    """Slider velocity (mm/s), acceleration (mm/s^2) and per-cycle jerk (mm/s^3) of a stream,
    with their limits."""
    fig, axes = _axes(ax, 3, (6.4, 6.4))
    lim = setpoints.limits
    rows = ((setpoints.dH, "dH [mm/s]", lim.slider_velocity),
            (setpoints.ddH, "ddH [mm/s$^2$]", lim.slider_acceleration),
            (setpoints.dddH, "dddH [mm/s$^3$]", lim.slider_jerk))
    for a, (val, label, bound) in zip(axes, rows, strict=True):
        for i in range(3):
            a.plot(setpoints.t, 1e3 * val[:, i], lw=1, label=_LEGS[i])
        _limit_lines(a, _mm(bound))
        a.set_ylabel(label)
        a.grid(True, alpha=0.3)
    axes[0].set_title(f"Setpoints at {setpoints.rate:g} Hz (dashed: limits)")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    return fig


def plot_safe_stop(stop: SafeStop, ax: Sequence[Axes] | None = None) -> Figure:
    """Distance travelled (mm) and velocity (mm/s) of each slider during a safe stop."""
    fig, axes = _axes(ax, 2, (6.4, 4.6))
    for i in range(3):
        axes[0].plot(1e3 * stop.t, 1e3 * (stop.H[:, i] - stop.H[0, i]), label=_LEGS[i])
        axes[1].plot(1e3 * stop.t, 1e3 * stop.dH[:, i], label=_LEGS[i])
    axes[0].set_ylabel("H - H(0) [mm]")
    axes[1].set_ylabel("dH [mm/s]")
    axes[1].set_xlabel("time from the stop command [ms]")
    axes[0].set_title(f"Safe stop: {1e3 * stop.duration:.1f} ms,"
                      f" {1e3 * np.abs(stop.distance).max():.2f} mm")
    for a in axes:
        a.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    return fig


def plot_step_responses(design: ServoDesign, ax: Axes | None = None,
                        duration: float = 0.15) -> Figure:
    """Closed-loop responses to a 1 mm position step (feedback only), at every checked mass."""
    fig, (a,) = _axes(ax, 1, (6.4, 4.0))
    t = np.arange(0.0, duration, design.plant.dt)
    for m, label in zip(design.margins, _MASS_LABELS, strict=False):
        resp = ct.step_response(design.closed_loop(m.mass), t)
        a.step(resp.time * 1e3, np.ravel(resp.outputs), where="post",
               label=f"{label}: {m.mass:.2f} kg")
    a.axhline(1.0, color="0.3", ls="--", lw=1)
    _label(a, "t [ms]", "H [mm] (1 mm step)",
           f"Position step, omega = {design.natural_frequency:.1f} rad/s")
    return fig


def plot_bode(design: ServoDesign, ax: Sequence[Axes] | None = None) -> Figure:
    """Bode plot of the loop gain L(z) at every checked mass, with the margins."""
    fig, axes = _axes(ax, 2, (6.4, 5.6))
    dt = design.plant.dt
    w = np.geomspace(2 * np.pi * 0.1, np.pi / dt * 0.999, 1500)
    for m, label in zip(design.margins, _MASS_LABELS, strict=False):
        resp = ct.frequency_response(design.loop(m.mass), w)
        mag = np.ravel(resp.magnitude)
        phase = np.degrees(np.unwrap(np.ravel(resp.phase)))
        at_cross = np.interp(m.crossover, w / (2 * np.pi), phase)
        phase -= 360.0 * np.ceil(at_cross / 360.0)  # crossover phase in (-360, 0] deg
        line, = axes[0].semilogx(w / (2 * np.pi), 20 * np.log10(mag), label=f"{label}:"
                                 f" PM {m.phase_margin:.1f} deg, GM {m.gain_margin:.1f} dB")
        axes[1].semilogx(w / (2 * np.pi), phase, color=line.get_color())
        axes[0].axvline(m.crossover, color=line.get_color(), lw=0.6, ls=":")
    axes[0].axhline(0.0, color="0.3", lw=1)
    axes[1].axhline(-180.0, color="0.3", lw=1)
    axes[0].set_ylabel("|L| [dB]")
    axes[1].set_ylabel("phase [deg]")
    axes[1].set_xlabel("f [Hz]")
    axes[0].set_title("Loop gain (controller, delay, ZOH plant)")
    axes[0].legend(fontsize=7)
    for a in axes:
        a.grid(True, which="both", alpha=0.3)
    return fig


def plot_tracking(tracking: Tracking, ax: Sequence[Axes] | None = None) -> Figure:
    """Slider tracking errors (um) and platform angle errors (mdeg) of the closed loop."""
    fig, axes = _axes(ax, 2, (6.4, 5.0))
    for i in range(3):
        axes[0].plot(tracking.t, 1e6 * tracking.error_H[:, i], lw=1, label=_LEGS[i])
    for j, name in ((1, "alpha"), (2, "beta")):
        axes[1].plot(tracking.t, 1e3 * np.degrees(tracking.error_q[:, j]), lw=1, label=name)
    axes[0].set_ylabel("H - H_ref [um]")
    axes[1].set_ylabel("angle error [mdeg]")
    axes[1].set_xlabel("t [s]")
    sat = " (SATURATED)" if tracking.is_saturated else ""
    axes[0].set_title(f"Closed-loop tracking error{sat}")
    for a in axes:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    return fig


def plot_thrust(tracking: Tracking, ax: Axes | None = None) -> Figure:
    """Commanded drive thrust, the force limit and the saturated cycles."""
    fig, (a,) = _axes(ax, 1, (6.4, 4.0))
    for i in range(3):
        a.plot(tracking.t, tracking.thrust[:, i], lw=1, label=_LEGS[i])
        hit = tracking.saturated[:, i]
        if hit.any():
            a.plot(tracking.t[hit], tracking.thrust[hit, i], "x", ms=3, color="k")
    _limit_lines(a, tracking.force_limit)
    _label(a, "t [s]", "thrust [N]",
           f"Drive thrust ({tracking.saturated_cycles} saturated cycles)")
    return fig
