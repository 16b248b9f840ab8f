"""Figures of an identification and of an excitation (matplotlib only here).

Every function takes ``ax=None`` (an Axes, or a sequence of Axes for multi-panel figures;
None makes a new figure) and returns the figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from prs3opt.identification.parameters import PARAMETERS  # noqa: E402

if TYPE_CHECKING:
    from prs3opt.identification.excitation import Excitation
    from prs3opt.identification.workflow import Identification

__all__ = ["plot_thrust_fit", "plot_residuals", "plot_parameters", "plot_excitation"]

#: Most points drawn per line (longer series are drawn every k-th sample).
MAX_POINTS = 4000


def _every(n: int) -> slice:
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def _panels(ax: Axes | Sequence[Axes] | None, n: int, size: tuple[float, float]
            ) -> tuple[Figure, list[Axes]]:
    if ax is None:
        fig, axes = plt.subplots(n, 1, figsize=size, sharex=True, layout="constrained",
                                 squeeze=False)
        return fig, list(axes[:, 0])
    axes = [ax] if isinstance(ax, Axes) else list(ax)
    return axes[0].figure, axes


def plot_thrust_fit(ident: Identification, ax: Sequence[Axes] | None = None) -> Figure:
    """Measured thrust against the identified and the nominal robot's prediction (N), per
    slider, over time (s); the held-out part is shaded (at most :data:`MAX_POINTS` points a
    line)."""
    fig, axes = _panels(ax, 3, (8, 6.5))
    t = ident.states.t
    k = _every(t.size)
    for j, a in enumerate(axes):
        a.plot(t[k], ident.measured[k, j], color="0.6", lw=0.6, label="measured")
        a.plot(t[k], ident.nominal_predicted[k, j], color="C1", lw=1, label="nominal model")
        a.plot(t[k], ident.predicted[k, j], color="C0", lw=1, label="identified model")
        if ident.test.size:
            a.axvspan(t[ident.test[0]], t[-1], color="C2", alpha=0.08, lw=0)
        a.set_ylabel(f"u{j + 1} [N]")
    axes[0].set_title("Drive thrust: measured and predicted (shaded: held out of the fit)")
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    return fig


def plot_residuals(ident: Identification, ax: Sequence[Axes] | None = None) -> Figure:
    """Thrust residual (measured - identified) over time (N) and its histogram."""
    if ax is None:
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), layout="constrained",
                                 width_ratios=(3, 1))
    else:
        axes = list(ax)
        fig = axes[0].figure
    res = ident.measured - ident.predicted
    t = ident.states.t
    k = _every(t.size)
    for j in range(3):
        axes[0].plot(t[k], res[k, j], lw=0.5, color=f"C{j}", label=f"slider {j + 1}")
    if ident.test.size:
        axes[0].axvspan(t[ident.test[0]], t[-1], color="C2", alpha=0.08, lw=0)
    axes[0].set_xlabel("t [s]")
    axes[0].set_ylabel("residual [N]")
    axes[0].set_title(f"Residual (RMS {ident.fit.residual_rms:.3g} N on the fitted part)")
    axes[0].legend(fontsize=7)
    axes[1].hist(res.ravel(), bins=60, orientation="horizontal", color="0.4")
    axes[1].set_xlabel("samples")
    return fig


def plot_parameters(ident: Identification, ax: Axes | None = None) -> Figure:
    """Identified over nominal value of each parameter, with two standard errors."""
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 3.6), layout="constrained")
    else:
        fig = ax.figure
    f = ident.fit
    scale = np.where(f.nominal != 0, f.nominal, f.scales)
    ratio = f.theta / scale
    err = 2 * np.nan_to_num(f.standard_errors / np.abs(scale))
    x = np.arange(len(PARAMETERS))
    colours = ["C0" if ok else "0.6" for ok in f.identified]
    ax.bar(x, ratio, color=colours, yerr=err, capsize=3)
    ax.axhline(1.0, color="k", lw=0.8, ls=":")
    ax.set_xticks(x, [p.symbol for p in PARAMETERS])
    ax.set_ylabel("identified / nominal")
    ax.set_title("Parameters (grey: kept nominal; F_c, b with a zero nominal: per 1 N, 1 N s/m)")
    return fig


def plot_excitation(exc: Excitation, ax: Sequence[Axes] | None = None) -> Figure:
    """One period of the designed motion against the multi-sine (z mm, alpha and beta deg)."""
    fig, axes = _panels(ax, 3, (8, 6))
    period = exc.design.motion.period
    t = np.linspace(0.0, period, 1000)
    qd = exc.design.motion.sample(t)[0]
    qm = exc.multisine.sample(t)[0]
    units = ((1e3, "z [mm]"), (np.degrees(1.0), "alpha [deg]"), (np.degrees(1.0), "beta [deg]"))
    for c, (a, (k, label)) in enumerate(zip(axes, units, strict=True)):
        a.plot(t, k * qd[:, c], color="C0", label=f"designed (cond {exc.condition:.3g})")
        a.plot(t, k * qm[:, c], color="C1", ls="--",
               label=f"multi-sine (cond {exc.multisine_condition:.3g})")
        a.set_ylabel(label)
    axes[0].set_title("Excitation: one period")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    return fig
