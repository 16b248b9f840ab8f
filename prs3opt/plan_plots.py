"""Figures of a plan or a session, in the words and units a therapist reads (matplotlib only here).

Every function takes a :class:`~prs3opt.plan.Plan` or a
:class:`~prs3opt.session.SessionPlan` and ``ax=None`` and returns the figure.

* Angles are anatomical and signed the same way on every figure, for either foot:
  plantarflexion (toes down) up, dorsiflexion (toes up) down; inversion (sole inward) up or
  to the right, eversion (sole outward) down or to the left. For a left foot the platform's
  alpha is mirrored (:func:`prs3opt.units.platform_angles`). A plan without a patient is drawn
  in the platform's angles alpha and beta.
* The patient's working range is drawn on the angle figures and the path figure; the robot's
  limits (forces, stroke, slider speed, foot-plate speed, the reachable workspace) on theirs.
* Lengths are in mm, speeds in mm/s and deg/s, like the report's tables.
* The patient's ankle centre moves toward the toes or the heel, the inside (medial) or the
  outside (lateral) of the foot, up or down (:func:`plot_ankle`), for either foot.
* Each axis is fitted to its data (:func:`fit_axis`): a limit line near the data (within the
  data's own span, or within :data:`prs3opt.report_text.CLOSE_TO_LIMIT` of its bound, the
  report's "close" rule) is drawn and kept in view; a limit far from it is named in a note on the
  axes, so that 20..50 N is not squashed by a 250 N limit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from prs3opt.report_text import CLOSE_TO_LIMIT
from prs3opt.units import DEG, platform_angles

__all__ = [
    "PLOT_SAMPLES",
    "NEAR",
    "CLOSE",
    "Foot",
    "foot_of",
    "fit_axis",
    "plot_angles",
    "plot_forces",
    "plot_sliders",
    "plot_rom_path",
    "plot_ankle",
    "plot_timeline",
    "plan_figures",
]

matplotlib.rcParams.setdefault("figure.max_open_warning", 50)

#: Largest number of samples drawn per curve (the dense grid is thinned for drawing only;
#: every number of a report comes from the full grid).
PLOT_SAMPLES = 4000
#: A limit whose distance from the data is at most this many times the data's span is drawn.
NEAR = 1.5
#: A limit whose distance from the data is within this fraction of its bound is drawn (the
#: report's rule: a limit the report calls close is always on the figure).
CLOSE = CLOSE_TO_LIMIT

_LIMIT = {"color": "C3", "ls": "--", "lw": 1.1}
_ANATOMICAL = {"color": "0.45", "ls": ":", "lw": 1.0}
_ROBOT = {"color": "k", "ls": ":", "lw": 1.1}


# ====================================================================== the foot
@dataclass(frozen=True)
class Foot:
    """How a plan's angles read anatomically.

    Attributes
    ----------
    side : {"right", "left"} or None
        The patient's foot; None for a plan without a patient (platform angles).
    sign : float
        inversion (+) / eversion (-) = ``sign * alpha``: +1 for a right foot, -1 for a left.
    working : dict of str to float
        The working limit in each anatomical direction actually planned against, rad (>= 0);
        empty without a patient.
    anatomical : dict of str to float
        The patient's anatomical range in each direction, rad; empty without a patient.
    """

    side: str | None
    sign: float
    working: dict[str, float]
    anatomical: dict[str, float]

    def frontal(self, alpha: np.ndarray) -> np.ndarray:
        """inversion (+) / eversion (-), deg, of platform angles alpha (rad)."""
        return self.sign * np.degrees(alpha)

    @property
    def words(self) -> dict[str, tuple[str, str]]:
        """Axis -> (positive, negative) direction in words."""
        if self.side is None:
            return {"sagittal": ("beta", "beta"), "frontal": ("alpha", "alpha")}
        return {"sagittal": ("plantarflexion (toes down)", "dorsiflexion (toes up)"),
                "frontal": ("inversion (sole inward)", "eversion (sole outward)")}


def foot_of(plan: Any) -> Foot:
    """The :class:`Foot` of a plan or a session (its patient and working range)."""
    from prs3opt.config import load_patient_config

    patient = getattr(plan, "patient", None)
    if patient is None:
        path = plan.exercise.patient_path()
        patient = load_patient_config(path) if path is not None else None
    rom = plan.problem.rom
    if patient is None:
        return Foot(None, 1.0, {}, {})
    side = patient.side
    sign = platform_angles(side, inversion=1.0)[0]
    working: dict[str, float] = {}
    if rom is not None:
        (a_lo, a_hi), (b_lo, b_hi) = rom
        inv, ev = (a_hi, -a_lo) if sign > 0 else (-a_lo, a_hi)
        working = {"plantarflexion": b_hi, "dorsiflexion": -b_lo, "inversion": inv,
                   "eversion": ev}
    r = patient.range_of_motion
    anatomical = {k: getattr(r, k) for k in ("plantarflexion", "dorsiflexion", "inversion",
                                            "eversion")}
    return Foot(side, sign, working, anatomical)


# ====================================================================== fitting
def fit_axis(ax, data: Sequence[np.ndarray], limits: Sequence[tuple[float, str, dict]] = (),
             *, always: Sequence[tuple[float, str, dict]] = (),
             optional: Sequence[tuple[float, str, dict]] = (), unit: str = "",
             floor: float = 1.0) -> list[str]:
    """Fit the y axis of ``ax`` to ``data`` and draw the limits that belong in view.

    Parameters
    ----------
    ax : matplotlib Axes
    data : sequence of arrays
        What is plotted (in the axis' unit).
    limits : sequence of (value, label, style)
        Limit lines (matplotlib line style dict); each is drawn when it is near the data
        (:data:`NEAR`, :data:`CLOSE`), else named in a note on the axes.
    always : sequence of (value, label, style)
        Lines drawn and kept in view whatever their distance (a patient's working range).
    optional : sequence of (value, label, style)
        Lines drawn when near the data, and left out silently otherwise (the anatomical
        range, beyond the working range).
    unit : str
        The axis' unit, for the note.
    floor : float
        Smallest span of the view, in the axis' unit.

    Returns
    -------
    list of str
        The labels of the limits left out of the view.
    """
    values = np.concatenate([np.ravel(d) for d in data if np.size(d)])
    values = values[np.isfinite(values)]
    lo, hi = (float(values.min()), float(values.max())) if values.size else (0.0, 0.0)
    span = max(hi - lo, floor)
    shown, hidden = list(always), []
    for quiet, group in ((False, limits), (True, optional)):
        for value, label, style in group:
            if value is None or not np.isfinite(value):
                continue
            gap = value - hi if value > hi else lo - value if value < lo else 0.0
            if gap <= max(NEAR * span, CLOSE * abs(value)):
                shown.append((value, label, style))
            elif not quiet:
                hidden.append((value, label))
    v_lo = min([lo] + [v for v, _, _ in shown])
    v_hi = max([hi] + [v for v, _, _ in shown])
    if v_hi - v_lo < floor:
        mid = 0.5 * (v_lo + v_hi)
        v_lo, v_hi = mid - 0.5 * floor, mid + 0.5 * floor
    pad = 0.07 * (v_hi - v_lo)
    ax.set_ylim(v_lo - pad, v_hi + pad)
    labelled: set[str] = set()
    for value, label, style in shown:
        ax.axhline(value, **style, label=None if label in labelled else label)
        labelled.add(label)
    if hidden:
        by_label: dict[str, list[float]] = {}
        for value, label in hidden:
            by_label.setdefault(label, []).append(value)
        text = "; ".join(f"{label} {' / '.join(f'{v:.4g}' for v in sorted(vs))} {unit}".strip()
                         for label, vs in by_label.items())
        ax.text(0.01, 0.02, f"off the scale: {text}", transform=ax.transAxes, fontsize=6.5,
                color="0.35", va="bottom", ha="left")
    return [label for _, label in hidden]


# ====================================================================== figures
def _axes(ax, n: int = 1, figsize=(7, 3.6)):
    if ax is None:
        fig, axes = plt.subplots(n, 1, figsize=figsize, sharex=True, layout="constrained",
                                 squeeze=False)
        return fig, list(axes[:, 0])
    axes = [ax] if n == 1 and not isinstance(ax, list | tuple | np.ndarray) else list(ax)
    if len(axes) != n:
        raise ValueError(f"this figure needs {n} axes, got {len(axes)}")
    return axes[0].figure, axes


def _direction_label(positive: str, negative: str, unit: str = "deg") -> str:
    """An axis label naming the direction of each sign: negative first (low end)."""
    return f"\u2190 \u2212 {negative}   [{unit}]   + {positive} \u2192"


def _direction_words(ax, positive: str, negative: str) -> None:
    """The direction of each sign, inside the axes' top and bottom left corners."""
    kw = {"transform": ax.transAxes, "fontsize": 7.5, "color": "0.15", "ha": "left",
          "bbox": {"fc": "white", "ec": "none", "alpha": 0.85, "pad": 1.5}}
    ax.text(0.008, 0.965, f"\u2191 + {positive}", va="top", **kw)
    ax.text(0.008, 0.035, f"\u2193 \u2212 {negative}", va="bottom", **kw)


def _header(ax, title: str) -> None:
    """The figure's title above, the legend in the axes' header row."""
    ax.figure.suptitle(title, fontsize=10)
    ax.legend(fontsize=7, loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=4,
              frameon=False, borderaxespad=0.1)


def _range_lines(foot: Foot, axis: str) -> tuple[list, list]:
    """Working-range lines (always drawn) and anatomical-range lines (when near), deg."""
    if not foot.working:
        return [], []
    pos, neg = (("plantarflexion", "dorsiflexion") if axis == "sagittal"
                else ("inversion", "eversion"))
    always = [(foot.working[pos] / DEG, "patient's working range", _LIMIT),
              (-foot.working[neg] / DEG, "patient's working range", _LIMIT)]
    near = [(foot.anatomical[pos] / DEG, "anatomical range", _ANATOMICAL),
            (-foot.anatomical[neg] / DEG, "anatomical range", _ANATOMICAL)]
    return always, near


def _title_name(plan: Any) -> str:
    return str(plan.exercise.name)


def plot_angles(plan: Any, ax=None, *, foot: Foot | None = None):
    """Foot angles (deg) against the prescription, with the patient's working range, and the
    foot plate's angular speed (deg/s) with its limit, over time (s): three panels.

    ``ax`` is None or a sequence of three axes.
    """
    foot = foot or foot_of(plan)
    fig, axes = _axes(ax, 3, (7, 6.4))
    d = plan.dense
    words = foot.words
    rows = (("sagittal", np.degrees(d.q[:, 2]), np.degrees(d.q_ref[:, 2]), "C1"),
            ("frontal", foot.frontal(d.q[:, 1]), foot.frontal(d.q_ref[:, 1]), "C0"))
    for a, (axis, plan_deg, ref_deg, colour) in zip(axes, rows, strict=False):
        a.plot(d.t, ref_deg, color="k", ls="--", lw=0.9, label="prescribed")
        a.plot(d.t, plan_deg, color=colour, lw=1.4, label="planned")
        always, near = _range_lines(foot, axis)
        fit_axis(a, [plan_deg, ref_deg], optional=near, always=always, unit="deg")
        _direction_words(a, *words[axis])
        a.set_ylabel("angle [deg]")
        a.grid(True, alpha=0.3)
    speed = np.degrees(np.linalg.norm(d.omega, axis=1))
    axes[2].plot(d.t, speed, color="C2", lw=1.2)
    lim = plan.problem.limits.platform_speed
    fit_axis(axes[2], [speed, [0.0]], [(None if lim is None else lim / DEG,
                                        "speed limit", _ROBOT)], unit="deg/s")
    axes[2].set_ylabel("foot plate's speed [deg/s]", fontsize=9)
    axes[2].set_xlabel("t [s]")
    axes[2].grid(True, alpha=0.3)
    if axes[2].get_legend_handles_labels()[0]:
        axes[2].legend(fontsize=7, loc="upper right")
    who = f"{foot.side} foot" if foot.side else "platform angles"
    _header(axes[0], f"{_title_name(plan)}: {who} ({plan.mode})")
    return fig


def _force_limits(plan: Any) -> list[tuple[float, str, dict]]:
    lo, hi = plan.problem.limits.force_bounds()
    out = []
    for bounds, word in ((hi, "upper"), (lo, "lower")):
        same = len({float(b) for b in bounds}) == 1
        for j, b in enumerate(bounds):
            label = f"{word} force limit" if same else f"{word} force limit, actuator {j + 1}"
            out.append((float(b), label, _ROBOT if same else {**_ROBOT, "color": f"C{j}"}))
            if same:
                break
    return out


def plot_forces(plan: Any, ax=None):
    """Actuator forces F1..F3 (N, positive: pushing up) with the force limits near them."""
    fig, (ax,) = _axes(ax)
    d = plan.dense
    for j in range(3):
        ax.plot(d.t, d.F[:, j], color=f"C{j}", lw=1.2, label=f"actuator {j + 1}")
    fit_axis(ax, [d.F], _force_limits(plan), unit="N")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("force [N] (+: pushing up)")
    ax.grid(True, alpha=0.3)
    _header(ax, f"{_title_name(plan)}: actuator forces")
    return fig


def plot_sliders(plan: Any, ax=None):
    """Slider positions H (mm) and speeds dH/dt (mm/s) with the stroke and speed limits.

    ``ax`` is None or a sequence of two axes.
    """
    fig, axes = _axes(ax, 2, (7, 5))
    d, lim = plan.dense, plan.problem.limits
    h, dh = 1e3 * d.H, 1e3 * d.dH
    for j in range(3):
        axes[0].plot(d.t, h[:, j], color=f"C{j}", lw=1.2, label=f"actuator {j + 1}")
        axes[1].plot(d.t, dh[:, j], color=f"C{j}", lw=1.2, label=f"actuator {j + 1}")
    fit_axis(axes[0], [h], [(1e3 * lim.stroke_min, "ends of travel", _ROBOT),
                            (1e3 * lim.stroke_max, "ends of travel", _ROBOT)],
             unit="mm")
    v = lim.slider_velocity
    fit_axis(axes[1], [dh], [] if v is None else [(1e3 * v, "speed limit", _ROBOT),
                                                  (-1e3 * v, "speed limit", _ROBOT)],
             unit="mm/s")
    axes[0].set_ylabel("position H [mm]")
    axes[1].set_ylabel("speed dH/dt [mm/s]")
    axes[1].set_xlabel("t [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
    _header(axes[0], f"{_title_name(plan)}: actuator positions and speeds")
    return fig


def _view(points: list[np.ndarray]) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) around points (deg), padded."""
    xy = np.vstack([np.atleast_2d(p) for p in points])
    x0, y0 = xy.min(axis=0)
    x1, y1 = xy.max(axis=0)
    px, py = max(0.12 * (x1 - x0), 1.0), max(0.12 * (y1 - y0), 1.0)
    return x0 - px, x1 + px, y0 - py, y1 + py


def _box(lo_x: float, hi_x: float, lo_y: float, hi_y: float) -> np.ndarray:
    return np.array([[lo_x, lo_y], [hi_x, lo_y], [hi_x, hi_y], [lo_x, hi_y], [lo_x, lo_y]])


def plot_rom_path(plan: Any, ax=None, *, foot: Foot | None = None, resolution: float = 0.4):
    """The path of the foot (deg) in the patient's working range and the robot's reach.

    x: inversion (+) / eversion (-); y: plantarflexion (+) / dorsiflexion (-), for either
    foot. The region both allowed by the working range and reachable by the robot (every
    limit of the workspace, at the plan's mean height) is shaded; the axes are fitted to the
    path and the working range. ``resolution`` is the workspace grid's step, deg.
    """
    from prs3opt.workspace import workspace_map

    foot = foot or foot_of(plan)
    fig, (ax,) = _axes(ax, 1, (6.4, 6.4))
    d = plan.dense
    ref = np.column_stack([foot.frontal(d.q_ref[:, 1]), np.degrees(d.q_ref[:, 2])])
    path = np.column_stack([foot.frontal(d.q[:, 1]), np.degrees(d.q[:, 2])])
    pts = [ref, path]
    w = foot.working
    box = None
    if w:
        box = _box(-w["eversion"] / DEG, w["inversion"] / DEG, -w["dorsiflexion"] / DEG,
                   w["plantarflexion"] / DEG)
        pts.append(box)
    x0, x1, y0, y1 = _view(pts)
    # the robot's reach over the view, on a grid in the platform's angles
    extent = np.radians(max(abs(x0), abs(x1), abs(y0), abs(y1)))
    points = int(min(241, max(41, 2 * np.degrees(extent) / resolution + 1)))
    z = float(np.mean(d.q[:, 0]))
    ws = workspace_map(plan.problem.robot, z, extent=float(extent), points=points,
                       limits=plan.problem.limits, radius=False)
    fx = foot.frontal(ws.alpha)
    order = np.argsort(fx)
    fx, ok = fx[order], ws.ok[order, :].T.astype(float)  # rows: beta, columns: frontal
    by = np.degrees(ws.beta)
    allowed = ok.copy()
    if box is not None:
        inside = ((fx[None, :] >= box[0, 0]) & (fx[None, :] <= box[1, 0])
                  & (by[:, None] >= box[0, 1]) & (by[:, None] <= box[2, 1]))
        allowed = ok * inside
    ax.contourf(fx, by, allowed, levels=[0.5, 1.5], colors=["#d9f0d9"])
    ax.contour(fx, by, ok, levels=[0.5], colors="C2", linewidths=1.2)
    ax.plot([], [], color="C2", lw=1.2, label="robot's reach (every workspace limit)")
    ax.fill([], [], color="#d9f0d9", label="allowed: reachable and in the working range"
            if box is not None else "reachable")
    if box is not None:
        ax.plot(box[:, 0], box[:, 1], **{**_LIMIT, "ls": "-"}, label="patient's working range")
        a = foot.anatomical
        outer = _box(-a["eversion"] / DEG, a["inversion"] / DEG, -a["dorsiflexion"] / DEG,
                     a["plantarflexion"] / DEG)
        ax.plot(outer[:, 0], outer[:, 1], **_ANATOMICAL, label="anatomical range")
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=0.9, label="prescribed")
    ax.plot(path[:, 0], path[:, 1], color="C0", lw=1.4, label="planned")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    words = foot.words
    ax.set_xlabel(_direction_label(*words["frontal"]), fontsize=8)
    ax.set_ylabel(_direction_label(*words["sagittal"]), fontsize=8)
    who = f"the {foot.side} foot" if foot.side else "the platform"
    ax.set_title(f"{_title_name(plan)}: path of {who}", fontsize=10)
    ax.grid(True, alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="outside lower center",
               ncol=3, frameon=False)
    return fig


def _shade_rests(ax, plan: Any) -> None:
    """A session's rests in grey (nothing for a single exercise)."""
    for seg in getattr(plan, "segments", None) or ():
        if seg.kind == "rest":
            ax.axvspan(seg.start, seg.start + seg.duration, color="0.92", lw=0)


def plot_ankle(plan: Any, ax=None, *, foot: Foot | None = None):
    """How far the patient's ankle centre moves from its place (mm) over time (s): two
    panels.

    The top panel: the distance in all, its horizontal part (toward the toes or the heel,
    and sideways) and its vertical part, with the patient's limit
    ``ankle_misalignment_max`` when it is near (:func:`fit_axis`). The bottom panel: the
    displacement toward the toes (+) / the heel (-), the inside (medial, +) / the outside
    (lateral, -) of the foot and up (+) / down (-), for either foot
    (:func:`prs3opt.model.ankle.ankle_displacement`). ``ax`` is None or a sequence of two
    axes.
    """
    from prs3opt.model.ankle import ankle_displacement, misalignment_parts

    foot = foot or foot_of(plan)
    fig, axes = _axes(ax, 2, (7, 5.4))
    d, target = plan.dense, plan.problem.ankle
    targets = target.targets(d.ankle_offset)
    parts = [1e3 * v for v in misalignment_parts(d.ankle, targets)]
    for v, label, style, colour in zip(
            parts, ("in all", "horizontal (forward, back, sideways)", "vertical (up, down)"),
            ("-", "--", ":"), ("C0", "C8", "C4"), strict=True):
        axes[0].plot(d.t, v, color=colour, ls=style, lw=1.5 if style == "-" else 1.2,
                     label=label)
    bound = plan.problem.limits.ankle_misalignment_max
    fit_axis(axes[0], [*parts, [0.0]],
             [(None if bound is None else 1e3 * bound, "patient's limit", _LIMIT)], unit="mm")
    if bound is None:
        axes[0].text(0.01, 0.97, "no limit set (ankle_misalignment_max)",
                     transform=axes[0].transAxes, fontsize=6.5, color="0.35", va="top")
    axes[0].set_ylabel("distance from its place [mm]", fontsize=9)
    shift = 1e3 * ankle_displacement(d.ankle, targets, target.side)
    for j, (label, colour) in enumerate((("toward the toes + / the heel −", "C1"),
                                         ("inward (medial) + / outward (lateral) −", "C2"),
                                         ("up + / down −", "C4"))):
        axes[1].plot(d.t, shift[:, j], color=colour, lw=1.2, label=label)
    fit_axis(axes[1], [shift, [0.0]], unit="mm")
    axes[1].axhline(0.0, color="0.5", lw=0.6)
    axes[1].set_ylabel("displacement [mm]", fontsize=9)
    axes[1].set_xlabel("t [s]")
    axes[1].legend(fontsize=7, loc="lower right", ncol=3, frameon=False,
                   bbox_to_anchor=(1.0, 1.0), borderaxespad=0.1)
    for a in axes:
        _shade_rests(a, plan)
        a.grid(True, alpha=0.3)
    about = ("the ankle keeps its height" if target.pivot == "ankle"
             else "turning about the foot plate's centre")
    who = f"{foot.side} foot" if foot.side else "the patient's foot"
    rests = ", grey: rests" if getattr(plan, "segments", None) else ""
    _header(axes[0], f"{_title_name(plan)}: the ankle centre, {who} ({about}{rests})")
    return fig


def plot_timeline(session_plan: Any, ax=None, *, foot: Foot | None = None):
    """The whole session over time: both foot angles (deg, signed as on every figure), the
    rests shaded and each item's number over its repetitions."""
    foot = foot or foot_of(session_plan)
    fig, (ax,) = _axes(ax, 1, (7, 3.6))
    d = session_plan.dense
    words = foot.words
    sag, fro = np.degrees(d.q[:, 2]), foot.frontal(d.q[:, 1])
    for values, axis, colour in ((sag, "sagittal", "C1"), (fro, "frontal", "C0")):
        pos, neg = (w.split(" (")[0] for w in words[axis])
        ax.plot(d.t, values, color=colour, lw=1.2, label=f"{pos} + / {neg} -")
    for seg in session_plan.segments:
        if seg.kind == "rest":
            ax.axvspan(seg.start, seg.start + seg.duration, color="0.9", lw=0)
    fit_axis(ax, [sag, fro], unit="deg")
    top = ax.get_ylim()[1]
    items: dict[int, list[float]] = {}
    for seg in session_plan.segments:
        if seg.item is not None:
            span = items.setdefault(seg.item, [seg.start, seg.start + seg.duration])
            span[1] = seg.start + seg.duration
    for k, (t0, t1) in items.items():
        ax.text(0.5 * (t0 + t1), top, f"item {k + 1}", ha="center", va="bottom", fontsize=7)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("foot angle [deg]")
    who = f", {foot.side} foot" if foot.side else ""
    ax.set_title(f"{session_plan.session.name}: the whole session{who} (grey: rests)",
                 pad=14)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return fig


# ====================================================================== the set
class _Thinned:
    """A plan (or session) whose ``dense`` is thinned to at most ``n`` samples for drawing."""

    def __init__(self, plan_like: Any, n: int) -> None:
        self._inner = plan_like
        d = plan_like.dense
        step = max(1, int(np.ceil(d.t.size / n)))
        idx = np.unique(np.r_[np.arange(0, d.t.size, step), d.t.size - 1])
        if hasattr(d, "take"):  # a session assembled from its parts: only these samples
            self.dense = d.take(idx)
            return
        self.dense = dataclasses.replace(d, **{
            f.name: getattr(d, f.name)[idx] for f in dataclasses.fields(d)
            if getattr(d, f.name) is not None})

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def plan_figures(plan: Any, *, samples: int = PLOT_SAMPLES) -> dict:
    """Every figure of a plan (``angles``, ``forces``, ``sliders``, ``rom_path``, and
    ``ankle`` with a patient) or of a session (and ``timeline``), by file stem, drawn from
    at most ``samples`` samples a line."""
    view = _Thinned(plan, samples)
    foot = foot_of(plan)
    figs = {"angles": plot_angles(view, foot=foot), "forces": plot_forces(view),
            "sliders": plot_sliders(view), "rom_path": plot_rom_path(view, foot=foot)}
    if getattr(plan.dense, "ankle", None) is not None and plan.problem.ankle is not None:
        figs["ankle"] = plot_ankle(view, foot=foot)
    if getattr(plan, "segments", None) is not None:
        figs["timeline"] = plot_timeline(view, foot=foot)
    return figs
