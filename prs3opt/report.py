"""The clinician's report: one self-contained HTML file (figures embedded) and a PDF.

Everything the report shows comes from the plan's report.json content (a dict), so the
HTML, the PDF and report.json never disagree:

* the exercise or session in anatomical terms (dorsi/plantarflexion, inversion/eversion in
  degrees, for the patient's side);
* the range of motion reached against the patient's working and anatomical limits;
* the duration; the peak actuator forces against their limits;
* every safety margin of the dense check;
* warnings in plain language (:func:`plain_warnings`): a limit within 10 % of binding, a
  range clipped to the patient's limit, a plan slowed down by a force or speed limit, a
  setpoint stream lagging behind the plan, a tracking deviation;
* the figures, as base64 PNG images inside the HTML file.

The PDF (matplotlib's PdfPages) has a summary page and the same figures.

This module renders: it plans nothing and writes nothing. :mod:`prs3opt.outputs` puts a
command's rendered files together and hands them to the one writer (:mod:`prs3opt.io`).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
from typing import Any

import numpy as np

from prs3opt.config import PatientConfig
from prs3opt.units import DEG

__all__ = [
    "CLOSE_TO_LIMIT",
    "BINDING",
    "FOOT_RESIDUAL",
    "limit_description",
    "clinical_summary",
    "slider_summary",
    "plain_warnings",
    "ankle_words",
    "ankle_section",
    "figure_images",
    "render_html",
    "render_pdf",
    "render_outputs",
    "exercise_report",
    "session_report",
]

#: A limit whose margin is below this fraction of its bound is reported as close.
CLOSE_TO_LIMIT = 0.10
#: A limit whose margin is below this fraction of its bound counts as binding.
BINDING = 0.01
#: A setpoint stream lagging behind the plan by more than this (mm) is reported.
LAG_DEVIATION_MM = 0.05
#: Slower than the reference by more than this fraction counts as slowed down.
SLOWED = 0.02
#: A foot orientation that differs from the prescribed (anatomical) one by more than this
#: (deg) is reported.
FOOT_RESIDUAL = 2.0

_DIRECTIONS = ("dorsiflexion", "plantarflexion", "inversion", "eversion")
_PLAIN = {
    "dorsiflexion": "dorsiflexion (toes up)", "plantarflexion": "plantarflexion (toes down)",
    "inversion": "inversion (sole inward)", "eversion": "eversion (sole outward)",
}


# ====================================================================== words
def _rom_direction(name: str, side: str) -> str:
    axis, end = name.removeprefix("range_of_motion_").split("_")
    if axis == "beta":
        return "plantarflexion" if end == "max" else "dorsiflexion"
    right = side == "right"
    return ("inversion" if (end == "max") == right else "eversion")


def limit_description(name: str, side: str = "right") -> str:
    """A limit's name in plain words."""
    if name.startswith("force_max_"):
        return f"the pushing force of actuator {name[-1]}"
    if name.startswith("force_min_"):
        return f"the pulling force of actuator {name[-1]}"
    if name.startswith("range_of_motion_"):
        return f"the patient's {_PLAIN[_rom_direction(name, side)]} range"
    return {
        "slider_velocity": "the actuator speed", "slider_acceleration":
        "the actuator acceleration", "slider_jerk": "the actuator jerk",
        "platform_speed": "the foot plate's angular speed",
        "stroke_min": "the lower end of the actuator travel",
        "stroke_max": "the upper end of the actuator travel",
        "reachability": "the reach of the mechanism", "link_angle_max": "the link angle",
        "spherical_cone": "the ball-joint angle", "condition_max":
        "the distance from a singular (badly conditioned) pose",
        "rest_at_ends": "being at rest at the start and the end",
        "ankle_misalignment_max": "the distance the ankle centre moves from its place",
    }.get(name, name.replace("_", " "))


def _shown(value: float, unit: str) -> str:
    """A value in the units a clinician or engineer reads: deg, mm, N."""
    if unit == "rad":
        return f"{value / DEG:.1f} deg"
    if unit == "rad/s":
        return f"{value / DEG:.1f} deg/s"
    if unit == "m":
        return f"{1e3 * value:.1f} mm"
    if unit in ("m/s", "m/s^2", "m/s^3"):
        return f"{1e3 * value:.1f} mm{unit[1:]}"
    if unit == "N":
        return f"{value:.1f} N"
    return f"{value:.3g} {unit}".strip()


# ====================================================================== content
def clinical_summary(q: np.ndarray, patient: PatientConfig | None) -> dict[str, Any]:
    """The range of motion reached by poses q (N, 3) against the patient's limits, in deg."""
    side = patient.side if patient is not None else "right"
    a, b = q[:, 1], q[:, 2]
    inv, ev = (a.max(), -a.min()) if side == "right" else (-a.min(), a.max())
    reached = {"plantarflexion": max(float(b.max()), 0.0),
               "dorsiflexion": max(float(-b.min()), 0.0),
               "inversion": max(float(inv), 0.0), "eversion": max(float(ev), 0.0)}
    rows = []
    working: dict[str, float] = {}
    anatomical: dict[str, float] = {}
    if patient is not None:
        (a_lo, a_hi), (b_lo, b_hi) = patient.angle_bounds()
        working = {"plantarflexion": b_hi, "dorsiflexion": -b_lo,
                   "inversion": a_hi if side == "right" else -a_lo,
                   "eversion": -a_lo if side == "right" else a_hi}
        rom = patient.range_of_motion
        anatomical = {k: getattr(rom, k) for k in _DIRECTIONS}
    for k in _DIRECTIONS:
        w = working.get(k)
        rows.append({
            "direction": k, "reached_deg": reached[k] / DEG,
            "working_limit_deg": None if w is None else w / DEG,
            "anatomical_limit_deg": None if k not in anatomical else anatomical[k] / DEG,
            "percent_of_working": None if not w else 100.0 * reached[k] / w,
        })
    return {"patient": None if patient is None else patient.name, "side": side,
            "working_fraction": None if patient is None
            else patient.range_of_motion.working_fraction, "directions": rows}


def slider_summary(dense: Any, limits: Any) -> list[dict[str, Any]]:
    """Per slider: peak, largest and smallest force and their margins to the limits, N."""
    lo, hi = limits.force_bounds()
    out = []
    for j in range(3):
        f = dense.F[:, j]
        out.append({
            "slider": j + 1, "peak_force": float(f[np.argmax(np.abs(f))]),
            "max_force": float(f.max()), "min_force": float(f.min()),
            "margin_to_force_max": float(hi[j] - f.max()) if np.isfinite(hi[j]) else None,
            "margin_to_force_min": float(f.min() - lo[j]) if np.isfinite(lo[j]) else None,
            "peak_abs_force": float(np.abs(f).max()),
            "force_max": float(hi[j]) if np.isfinite(hi[j]) else None,
            "force_min": float(lo[j]) if np.isfinite(lo[j]) else None,
        })
    return out


def _relative(m: dict[str, Any]) -> float | None:
    if m.get("margin") is None or not m.get("bound"):
        return None
    return float(m["margin"]) / abs(float(m["bound"]))


def _binding(margins: dict[str, Any]) -> list[str]:
    rel = [(r, k) for k, m in margins.items() if (r := _relative(m)) is not None]
    return [k for r, k in sorted(rel) if r < BINDING]


def plain_warnings(report: dict[str, Any]) -> list[str]:
    """Warnings in plain language from a report dict (report.json content).

    The notes (e.g. a programme's clipped ranges) come first, then every limit within
    :data:`CLOSE_TO_LIMIT` of binding, a plan slowed down by a binding force or speed
    limit, a setpoint stream lagging behind the plan, and a tracking deviation.
    """
    side = (report.get("clinical") or {}).get("side", "right")
    out = [str(n) for n in report.get("notes", [])]
    margins = report.get("margins", {})
    for name, m in sorted(margins.items(), key=lambda kv: _relative(kv[1]) or np.inf):
        r = _relative(m)
        if r is None or r >= CLOSE_TO_LIMIT or name == "condition_max" and r > BINDING:
            continue
        out.append(
            f"{limit_description(name, side).capitalize()} comes within {100 * r:.1f} % of its"
            f" limit: {_shown(m['value'], m['unit'])} against {_shown(m['bound'], m['unit'])}"
            f" at {m['time']:.1f} s into the plan.")
    plans = []
    if report.get("kind") == "exercise":
        plans.append((report.get("exercise", "the exercise"), report.get("mode"),
                      report.get("duration"), report.get("reference_duration"),
                      _binding(margins)))
    for item in report.get("items", []):
        for p in item.get("plans", []):
            tight = p.get("tightest_margin") or {}
            binding = ([tight["limit"]] if tight and tight["relative_margin"] < BINDING else [])
            plans.append((f"{item['name']} at {p['amplitude_percent']:.0f} %", p["mode"],
                          p["duration"], p["reference_duration"], binding))
    for name, mode, dur, ref, binding in plans:
        if mode == "track" or not dur or not ref or dur <= (1 + SLOWED) * ref:
            continue
        force = [b for b in binding if b.startswith("force_")]
        speed = [b for b in binding if b in ("platform_speed", "slider_velocity",
                                             "slider_acceleration", "slider_jerk")]
        cause = force or speed or binding
        if cause:
            out.append(
                f"{name}: the robot moves slower than the exercise asks ({dur:.1f} s instead of"
                f" {ref:.1f} s) because {limit_description(cause[0], side)} limits it"
                f"{' (a force limit)' if force else ''}.")
    sp = report.get("setpoints") or {}
    dev = max((sp.get("deviation") or {}).get("slider_max_mm", [0.0]) or [0.0])
    if sp.get("lagging_cycles") and dev > LAG_DEVIATION_MM:
        out.append(f"The setpoint stream lags behind the plan in {sp['lagging_cycles']} control"
                   f" cycles (largest actuator deviation {dev:.2f} mm).")
    foot = report.get("foot_orientation") or {}
    if foot.get("max", 0.0) > FOOT_RESIDUAL * DEG:
        out.append(f"The robot cannot turn the foot exactly as the exercise asks about the"
                   f" ankle's axes (the foot plate cannot turn about the vertical): the foot's"
                   f" orientation differs from the prescribed one by up to"
                   f" {foot['max'] / DEG:.1f} deg, at {foot['time']:.1f} s.")
    dev = report.get("tracking_deviation") or {}
    if report.get("mode") == "track" and dev.get("max_abs"):
        worst = max(dev["max_abs"][1:])
        if worst > 0.5 * DEG:
            out.append(f"The motion departs from the exercise by up to {worst / DEG:.1f} deg"
                       " because a limit binds.")
    return out


# ====================================================================== rendering
#: Largest number of samples drawn per curve (the dense grid is thinned for drawing only;
#: every number in the report comes from the full grid).
PLOT_SAMPLES = 4000


class _PlotView:
    """A plan (or session) whose ``dense`` is thinned to at most PLOT_SAMPLES samples."""

    def __init__(self, plan_like: Any) -> None:
        import dataclasses

        self._inner = plan_like
        d = plan_like.dense
        step = max(1, int(np.ceil(d.t.size / PLOT_SAMPLES)))
        idx = np.unique(np.r_[np.arange(0, d.t.size, step), d.t.size - 1])
        self.dense = dataclasses.replace(d, **{
            f.name: getattr(d, f.name)[idx] for f in dataclasses.fields(d)
            if getattr(d, f.name) is not None})

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def figure_images(plan_like: Any) -> dict[str, Any]:
    """The plan's figures (matplotlib Figures) by file stem, drawn from a thinned grid."""
    from prs3opt.plan_plots import plan_figures

    view = _PlotView(plan_like)
    figs = plan_figures(view)
    if getattr(plan_like, "segments", None) is not None:
        figs["timeline"] = _timeline_figure(view)
    return figs


def _timeline_figure(sp: Any):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
    d = sp.dense
    side = sp.patient.side
    sign = 1.0 if side == "right" else -1.0
    ax.plot(d.t, np.degrees(d.q[:, 2]), color="C1", label="plantarflexion + / dorsiflexion -")
    ax.plot(d.t, sign * np.degrees(d.q[:, 1]), color="C0", label="inversion + / eversion -")
    for seg in sp.segments:
        if seg.kind == "rest":
            ax.axvspan(seg.start, seg.start + seg.duration, color="0.9", lw=0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("foot angle [deg]")
    ax.set_title(f"{sp.session.name}: the whole session (grey: rests)")
    ax.legend(fontsize=7)
    return fig


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def _table(head: list[str], rows: list[list[Any]], classes: list[str] | None = None) -> str:
    h = "".join(f"<th>{html.escape(str(x))}</th>" for x in head)
    body = []
    for i, r in enumerate(rows):
        cls = f' class="{classes[i]}"' if classes and classes[i] else ""
        body.append(f"<tr{cls}>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in r)
                    + "</tr>")
    return f"<table><thead><tr>{h}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _f(v: Any, fmt: str = ".1f") -> str:
    return "-" if v is None else format(v, fmt)


_CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;max-width:60em;margin:2em auto;
color:#222;line-height:1.4}h1{font-size:1.6em}h2{font-size:1.2em;margin-top:1.6em;
border-bottom:1px solid #ccc}table{border-collapse:collapse;margin:.5em 0}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left}th{background:#f3f3f3}
tr.close td{background:#fff4d6}.warnings{background:#fff4d6;border:1px solid #e0b000;
padding:.6em 1em}.ok{background:#e8f6e8;border:1px solid #7cbf7c;padding:.6em 1em}
figure{margin:1em 0}figcaption{font-size:.9em;color:#555}img{max-width:100%}
"""


def render_html(report: dict[str, Any], images: dict[str, bytes]) -> str:
    """The report as one self-contained HTML page (figures embedded as base64 PNG)."""
    kind = report.get("kind", "exercise")
    name = report.get("session") if kind == "session" else report.get("exercise")
    clinical = report.get("clinical") or {}
    side = clinical.get("side", "right")
    esc = html.escape
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>{esc(str(name))}: {kind} plan</title><style>{_CSS}</style></head><body>",
             f"<h1>{esc(kind.capitalize())} plan: {esc(str(name))}</h1>"]
    patient = report.get("patient") or {}
    who = patient.get("name") or clinical.get("patient") or "-"
    parts.append(
        f"<p>Patient: <b>{esc(str(who))}</b>, {esc(side)} foot. Duration:"
        f" <b>{report.get('duration', 0):.1f} s</b>. Planning mode: {esc(str(report.get('mode')))}."
        f" Generated {_dt.datetime.now().strftime('%Y-%m-%d %H:%M')} from"
        f" <code>{esc(str(report.get('source', '')))}</code>.</p>")
    if report.get("description"):
        parts.append(f"<p>{esc(str(report['description']))}</p>")
    warnings = report.get("warnings", [])
    parts.append("<h2>Warnings</h2>")
    if warnings:
        parts.append("<div class='warnings'><ul>" + "".join(
            f"<li>{esc(w)}</li>" for w in warnings) + "</ul></div>")
    else:
        parts.append("<div class='ok'>No warnings: every limit holds with more than"
                     f" {100 * CLOSE_TO_LIMIT:.0f} % to spare.</div>")

    parts.append("<h2>The exercise in anatomical terms</h2>")
    parts.append("<p>Plantarflexion is toes down, dorsiflexion toes up; inversion turns the"
                 " sole inward, eversion outward. Angles in degrees.</p>")
    if kind == "session":
        rows = [[it["item"], it["name"], it["description"], it["repetitions"],
                 ", ".join(f"{p:.0f}" for p in it["amplitudes_percent"]),
                 f"{it['start_s']:.1f} - {it['end_s']:.1f}"] for it in report.get("items", [])]
        parts.append(_table(["#", "item", "movement", "repetitions", "amplitude of each [%]",
                             "time [s]"], rows))
    rows, classes = [], []
    for r in clinical.get("directions", []):
        pct = r.get("percent_of_working")
        rows.append([_PLAIN[r["direction"]], _f(r["reached_deg"]), _f(r["working_limit_deg"]),
                     _f(r["anatomical_limit_deg"]), _f(pct, ".0f")])
        classes.append("close" if pct is not None and pct > 100 * (1 - CLOSE_TO_LIMIT) else "")
    parts.append("<h2>Range of motion</h2>")
    wf = clinical.get("working_fraction")
    if wf:
        parts.append(f"<p>The working limit is {100 * wf:.0f} % of the patient's anatomical"
                     " range (the patient file's working fraction).</p>")
    parts.append(_table(["direction", "reached [deg]", "working limit [deg]",
                         "anatomical limit [deg]", "% of working limit"], rows, classes))
    parts.extend(ankle_section(report))

    parts.append("<h2>Actuator forces</h2>")
    rows = [[s["slider"], _f(s["min_force"]), _f(s["max_force"]), _f(s.get("force_min")),
             _f(s.get("force_max")), _f(s["margin_to_force_max"]), _f(s["margin_to_force_min"])]
            for s in report.get("sliders", [])]
    parts.append(_table(["actuator", "lowest force [N]", "highest force [N]", "limit low [N]",
                         "limit high [N]", "margin to high [N]", "margin to low [N]"], rows))

    parts.append("<h2>Safety margins</h2>")
    rate = report.get("dense_rate")
    parts.append(f"<p>Every limit was checked on a dense grid"
                 f"{f' of {rate / 1e3:.1f} kHz' if rate else ''}; the plan would not have been"
                 " exported had any been passed. Rows in yellow are within"
                 f" {100 * CLOSE_TO_LIMIT:.0f} % of their limit.</p>")
    rows, classes = [], []
    for k, m in report.get("margins", {}).items():
        r = _relative(m)
        rows.append([limit_description(k, side), k, _shown(m["value"], m["unit"]),
                     _shown(m["bound"], m["unit"]), _shown(m["margin"], m["unit"]),
                     "-" if r is None else f"{100 * r:.1f}", f"{m['time']:.2f}"])
        classes.append("close" if r is not None and r < CLOSE_TO_LIMIT else "")
    parts.append(_table(["limit", "key", "worst value", "limit value", "margin",
                         "margin [% of limit]", "at t [s]"], rows, classes))
    sp, stop = report.get("setpoints") or {}, report.get("safe_stop") or {}
    if sp:
        parts.append("<h2>Setpoints and safe stop</h2><p>"
                     f"{sp.get('samples')} setpoints at {sp.get('rate_hz', 0):g} Hz;"
                     f" {sp.get('lagging_cycles', 0)} lagging cycles. Worst-case stop to rest:"
                     f" {1e3 * stop.get('worst_stop_time_s', 0):.0f} ms over"
                     f" {stop.get('worst_stop_distance_mm', 0):.1f} mm, keeping at least"
                     f" {stop.get('smallest_stroke_margin_mm', 0):.1f} mm from the stroke ends."
                     "</p>")
    if images:
        parts.append("<h2>Figures</h2>")
        for stem, png in images.items():
            b64 = base64.b64encode(png).decode("ascii")
            parts.append(f"<figure><img alt='{esc(stem)}' src='data:image/png;base64,{b64}'>"
                         f"<figcaption>{esc(stem.replace('_', ' '))}</figcaption></figure>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


def ankle_words(report: dict[str, Any]) -> list[str]:
    """The ankle centre's movement and the foot's orientation in a clinician's words (mm,
    deg), one sentence each; empty without a patient."""
    a = report.get("ankle_misalignment")
    if not a:
        return []
    cx, cy, cz = (1e3 * v for v in a["centre"])
    ahead = f", {abs(cx):.0f} mm {'ahead of' if cx >= 0 else 'behind'} it" if cx else ""
    out = [f"The robot turns the foot plate about its own centre; the patient's ankle centre,"
           f" {cz:.0f} mm above it{ahead}, moves with it. During the plan it moves up to"
           f" {1e3 * a['max']:.1f} mm from its place (at {a['time']:.1f} s; RMS"
           f" {1e3 * a['rms']:.1f} mm): up to {1e3 * a['horizontal']['max']:.1f} mm forward,"
           f" back or sideways, and {1e3 * a['vertical']['max']:.1f} mm up or down."]
    if a["pivot"] == "ankle":
        out.append("The foot plate rises and sinks with the tilt so that the ankle centre keeps"
                   " its height (pivot about the ankle). The forward, backward and sideways"
                   " drag remains: the robot cannot slide the plate horizontally.")
    else:
        out.append("The robot turns about the foot plate's centre (pivot: platform); turning"
                   " about the ankle (pivot: ankle) would remove the up-and-down part.")
    if a.get("limit") is not None:
        out.append(f"The limit for this patient is {1e3 * a['limit']:.1f} mm.")
    foot = report.get("foot_orientation")
    if foot:
        out.append(f"The exercise is prescribed about the ankle's anatomical axes; the robot"
                   f" comes as close as it can, within {foot['max'] / DEG:.1f} deg of the"
                   f" prescribed foot orientation (RMS {foot['rms'] / DEG:.1f} deg).")
    return out


def ankle_section(report: dict[str, Any]) -> list[str]:
    """The report.html section on the ankle's alignment (empty without a patient)."""
    words = ankle_words(report)
    if not words:
        return []
    a = report["ankle_misalignment"]
    rows = [[what, f"{1e3 * part['max']:.1f}", f"{1e3 * part['rms']:.1f}"] for what, part in (
        ("in all", a), ("forward, back or sideways", a["horizontal"]),
        ("up or down", a["vertical"]))]
    return ["<h2>The ankle's alignment</h2>",
            "<p>" + " ".join(html.escape(w) for w in words) + "</p>",
            _table(["ankle centre from its place", "largest [mm]", "RMS [mm]"], rows)]


def render_pdf(report: dict[str, Any], figures: dict[str, Any]) -> bytes:
    """The report as a PDF: a summary page, then the figures (matplotlib's PdfPages)."""
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    kind = report.get("kind", "exercise")
    name = report.get("session") if kind == "session" else report.get("exercise")
    lines = [f"{kind.capitalize()} plan: {name}", f"Duration {report.get('duration', 0):.1f} s,"
             f" mode {report.get('mode')}", ""]
    lines.append("Warnings:" if report.get("warnings") else "No warnings.")
    lines += [f"- {w}" for w in report.get("warnings", [])]
    lines += ["", "Range of motion (reached / working limit, deg):"]
    for r in (report.get("clinical") or {}).get("directions", []):
        lines.append(f"  {r['direction']:<15} {_f(r['reached_deg']):>6} / "
                     f"{_f(r['working_limit_deg'])}")
    if report.get("ankle_misalignment"):
        lines += ["", "The ankle's alignment:"] + [f"  {w}" for w in ankle_words(report)]
    lines += ["", "Actuator forces (lowest .. highest, N):"]
    for s in report.get("sliders", []):
        lines.append(f"  actuator {s['slider']}: {s['min_force']:.1f} .. {s['max_force']:.1f}")
    lines += ["", "Safety margins (margin, % of limit):"]
    for k, m in report.get("margins", {}).items():
        r = _relative(m)
        lines.append(f"  {k:<28} {_shown(m['margin'], m['unit']):>14}"
                     f"  {'-' if r is None else f'{100 * r:.1f} %'}")
    buf = io.BytesIO()
    with PdfPages(buf) as pdf:
        per_page = 60
        import textwrap

        wrapped = [w for line in lines for w in (textwrap.wrap(line, 95) or [""])]
        for start in range(0, len(wrapped), per_page):
            fig = plt.figure(figsize=(8.27, 11.69))
            fig.text(0.06, 0.96, "\n".join(wrapped[start:start + per_page]), va="top",
                     family="monospace", fontsize=7.5)
            pdf.savefig(fig)
            plt.close(fig)
        for fig in figures.values():
            pdf.savefig(fig)
    return buf.getvalue()


def render_outputs(plan_like: Any, report: dict[str, Any], *, figures: bool = True,
                   pdf: bool = True) -> dict[str, bytes]:
    """The figures (PNG), report.html and report.pdf of a plan or session, in memory."""
    import matplotlib.pyplot as plt

    figs = figure_images(plan_like) if figures else {}
    try:
        images = {stem: _png(fig) for stem, fig in figs.items()}
        out = {f"{stem}.png": png for stem, png in images.items()}
        out["report.html"] = render_html(report, images).encode("utf-8")
        if pdf:
            out["report.pdf"] = render_pdf(report, figs)
    finally:
        for fig in figs.values():
            plt.close(fig)
    return out


# ====================================================================== one exercise
def exercise_report(rp: Any, *, notes: list[str] | None = None) -> dict[str, Any]:
    """report.json of a planned exercise (a :class:`~prs3opt.pipeline.RobotPlan` or a
    :class:`~prs3opt.plan.Plan`), with the clinical summary and the warnings."""
    from prs3opt.config import load_patient_config

    plan = getattr(rp, "plan", rp)
    rep = rp.report()
    ppath = plan.exercise.patient_path()
    patient = load_patient_config(ppath) if ppath is not None else None
    rep["kind"] = "exercise"
    rep["description"] = plan.exercise.description
    rep["patient"] = {"name": None if patient is None else patient.name,
                      "side": "right" if patient is None else patient.side,
                      "source": None if patient is None else patient.source}
    rep["sliders"] = slider_summary(plan.dense, plan.problem.limits)
    rep["clinical"] = clinical_summary(plan.dense.q, patient)
    rep["notes"] = list(notes or [])
    rep["warnings"] = plain_warnings(rep)
    return rep


# ====================================================================== a session
def session_report(sp: Any) -> dict[str, Any]:
    """report.json of a planned session (a :class:`~prs3opt.session.SessionPlan`): its
    summary with the force and clinical summaries and the warnings in plain language."""
    rep: dict[str, Any] = {}
    for key, value in sp.summary().items():
        rep[key] = value
        if key == "joins":
            rep["sliders"] = slider_summary(sp.dense, sp.problem.limits)
        elif key == "limits":
            rep["clinical"] = clinical_summary(sp.dense.q, sp.patient)
    rep["warnings"] = plain_warnings(rep)
    return rep
