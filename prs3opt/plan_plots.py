"""Figures of a plan (matplotlib only here). Every function takes ``ax=None`` and returns
the figure."""

from __future__ import annotations

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_angles", "plot_forces", "plot_sliders", "plot_rom_path", "plot_ankle",
           "plan_figures"]

matplotlib.rcParams.setdefault("figure.max_open_warning", 50)


def _axes(ax):
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
        return fig, ax
    return ax.figure, ax


def plot_angles(plan, ax=None):
    """Platform angles alpha, beta (deg) against the reference, over time (s)."""
    fig, ax = _axes(ax)
    d = plan.dense
    for col, name, colour in ((1, "alpha", "C0"), (2, "beta", "C1")):
        ax.plot(d.t, np.degrees(d.q[:, col]), color=colour, label=f"{name} (plan)")
        ax.plot(d.t, np.degrees(d.q_ref[:, col]), color=colour, ls="--", lw=1,
                label=f"{name} (reference at the reached progress)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("angle [deg]")
    ax.set_title(f"{plan.exercise.name}: angles ({plan.mode})")
    ax.legend(fontsize=7)
    return fig


def plot_forces(plan, ax=None):
    """Slider forces F1..F3 (N) with the force limits."""
    fig, ax = _axes(ax)
    d = plan.dense
    lo, hi = plan.problem.limits.force_bounds()
    for j in range(3):
        ax.plot(d.t, d.F[:, j], color=f"C{j}", label=f"F{j + 1}")
        for b in (lo[j], hi[j]):
            if np.isfinite(b):
                ax.axhline(b, color=f"C{j}", ls=":", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("force [N]")
    ax.set_title("slider forces (dotted: limits)")
    ax.legend(fontsize=7)
    return fig


def plot_sliders(plan, ax=None):
    """Slider positions H (m) and velocities dH (m/s) with their limits (two panels).

    ``ax`` is None or a sequence of two axes.
    """
    if ax is None:
        fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True, layout="constrained")
    else:
        fig = ax[0].figure
    d, lim = plan.dense, plan.problem.limits
    for j in range(3):
        ax[0].plot(d.t, d.H[:, j], color=f"C{j}", label=f"H{j + 1}")
        ax[1].plot(d.t, d.dH[:, j], color=f"C{j}", label=f"dH{j + 1}")
    for b in (lim.stroke_min, lim.stroke_max):
        ax[0].axhline(b, color="k", ls=":", lw=1)
    if lim.slider_velocity is not None:
        for b in (-lim.slider_velocity, lim.slider_velocity):
            ax[1].axhline(b, color="k", ls=":", lw=1)
    ax[0].set_ylabel("H [m]")
    ax[1].set_ylabel("dH/dt [m/s]")
    ax[1].set_xlabel("t [s]")
    ax[0].legend(fontsize=7)
    ax[0].set_title("slider positions and velocities (dotted: limits)")
    return fig


def plot_rom_path(plan, ax=None):
    """The (alpha, beta) path (deg) inside the patient's working range of motion."""
    fig, ax = _axes(ax)
    d = plan.dense
    ax.plot(np.degrees(d.q_ref[:, 1]), np.degrees(d.q_ref[:, 2]), "k--", lw=1, label="reference")
    ax.plot(np.degrees(d.q[:, 1]), np.degrees(d.q[:, 2]), color="C0", label="plan")
    rom = plan.problem.rom
    if rom is not None:
        (a0, a1), (b0, b1) = np.degrees(rom[0]), np.degrees(rom[1])
        ax.plot([a0, a1, a1, a0, a0], [b0, b0, b1, b1, b0], color="C3", label="range of motion")
    _workspace_outline(plan, ax)
    ax.set_xlabel("alpha [deg]")
    ax.set_ylabel("beta [deg]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("path in the range of motion")
    ax.legend(fontsize=7)
    return fig


def _workspace_outline(plan, ax) -> None:
    """The robot's reachable (alpha, beta) region at the plan's mean height, every limit."""
    from prs3opt.workspace import workspace_map

    z = float(np.mean(plan.dense.q[:, 0]))
    w = workspace_map(plan.problem.robot, z, extent=0.8, points=81,
                      limits=plan.problem.limits, radius=False)
    ax.contour(np.degrees(w.alpha), np.degrees(w.beta), w.ok.T.astype(float), levels=[0.5],
               colors="C2", linewidths=1)
    ax.plot([], [], color="C2", lw=1, label="robot workspace")


def plot_ankle(plan, ax=None):
    """How far the patient's ankle centre moves from its place (mm) over time (s): in all,
    forward-backward and sideways (horizontal), and up-down (vertical), with the limit."""
    from prs3opt.model.ankle import misalignment_parts

    fig, ax = _axes(ax)
    d, target = plan.dense, plan.problem.ankle
    parts = misalignment_parts(d.ankle, target.targets(d.ankle_offset))
    for v, label, style in zip(parts, ("in all", "forward-backward and sideways",
                                       "up-down"), ("-", "--", ":"), strict=True):
        ax.plot(d.t, 1e3 * v, ls=style, label=label)
    bound = plan.problem.limits.ankle_misalignment_max
    if bound is not None:
        ax.axhline(1e3 * bound, color="C3", lw=1, label="limit")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ankle centre from its place [mm]")
    ax.set_title(f"the ankle centre's movement (pivot: {target.pivot})")
    ax.legend(fontsize=7)
    return fig


def plan_figures(plan) -> dict:
    """Every figure of a plan, by file stem (``ankle`` with a patient)."""
    figs = {"angles": plot_angles(plan), "forces": plot_forces(plan),
            "sliders": plot_sliders(plan), "rom_path": plot_rom_path(plan)}
    if getattr(plan.dense, "ankle", None) is not None and plan.problem.ankle is not None:
        figs["ankle"] = plot_ankle(plan)
    return figs
