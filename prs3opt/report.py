"""The clinician's report: one self-contained HTML file (figures embedded) and a PDF.

Everything the report shows comes from the plan's report.json content (a dict), so the
HTML, the PDF and report.json never disagree:

* the exercise or session in anatomical terms (dorsi/plantarflexion, inversion/eversion in
  degrees, for the patient's side): a session's items, or a single exercise's prescription
  (:func:`prescription_summary`);
* the range of motion reached against the patient's working and anatomical limits;
* how far the patient's ankle centre moves from its place, in mm and the foot's directions,
  against the patient's limit (:func:`prs3opt.report_text.ankle_words`);
* the duration; the lowest and highest actuator forces against their limits;
* every safety margin of the dense check, in plain words and units
  (:mod:`prs3opt.report_text`);
* warnings in plain language (:func:`plain_warnings`) and what the software libraries said
  while the files were made; a green "no warnings" box only when there is none of either
  and no limit is close;
* the figures, as base64 PNG images inside the HTML file.

The PDF (matplotlib's PdfPages) has a summary page with the same text and the same figures.

This module renders: it plans nothing and writes nothing. :mod:`prs3opt.outputs` puts a
command's rendered files together and hands them to the one writer (:mod:`prs3opt.io`).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import textwrap
from typing import Any

import numpy as np

from prs3opt.config import PatientConfig
from prs3opt.report_text import (
    ANKLE_DIRECTIONS,
    BINDING,
    CLOSE_TO_LIMIT,
    DIRECTIONS,
    MODES,
    PLAIN,
    ankle_words,
    is_close,
    limit_description,
    margin_text,
    number,
    percent,
    plain_warnings,
    relative_margin,
)
from prs3opt.units import DEG, platform_angles

__all__ = [
    "CLOSE_TO_LIMIT",
    "BINDING",
    "limit_description",
    "clinical_summary",
    "slider_summary",
    "prescription_summary",
    "item_ranges",
    "plain_warnings",
    "figure_images",
    "render_html",
    "render_pdf",
    "render_outputs",
    "exercise_report",
    "session_report",
]


# ====================================================================== content
def clinical_summary(q: np.ndarray, patient: PatientConfig | None) -> dict[str, Any]:
    """The range of motion reached by poses q (N, 3) against the patient's limits, in deg."""
    side = patient.side if patient is not None else "right"
    sign = platform_angles(side, inversion=1.0)[0]
    a, b = sign * q[:, 1], q[:, 2]  # inversion +, plantarflexion +
    reached = {"plantarflexion": max(float(b.max()), 0.0),
               "dorsiflexion": max(float(-b.min()), 0.0),
               "inversion": max(float(a.max()), 0.0), "eversion": max(float(-a.min()), 0.0)}
    rows = []
    working: dict[str, float] = {}
    anatomical: dict[str, float] = {}
    if patient is not None:
        working = patient.working_limits()
        rom = patient.range_of_motion
        anatomical = {k: getattr(rom, k) for k in DIRECTIONS}
    for k in DIRECTIONS:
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


def prescription_summary(plan: Any, side: str) -> dict[str, Any]:
    """A single exercise's prescription in anatomical terms, from its reference motion.

    Returns the repetitions and rests (s), the prescribed and planned durations (s), the end
    range prescribed in each direction (deg, for the patient's ``side``), the fastest
    prescribed foot-angle speed (deg/s), sampled at 1 kHz over the reference, and what the
    angles are about (``angles``: ``platform`` or ``anatomical``, the ankle's talocrural and
    subtalar axes). An exercise about the ankle (``pivot:``, ``angles:``) is read as written:
    its own angles and height offset, before they are mapped to platform poses.
    """
    ref = plan.problem.reference
    anatomical = getattr(ref, "axes", None) is not None
    written = getattr(ref, "inner", ref)  # prs3opt.model.ankle.PlatformReference's own
    t = np.linspace(0.0, ref.duration, int(np.ceil(ref.duration * 1000.0)) + 1)
    q, dq, _, _ = written.evaluate(t)
    # anatomical angles are (inversion, plantarflexion) for either foot
    sign = 1.0 if anatomical else platform_angles(side, inversion=1.0)[0]
    sag, fro = q[:, 2], sign * q[:, 1]
    ends = {"plantarflexion": sag.max(), "dorsiflexion": -sag.min(),
            "inversion": fro.max(), "eversion": -fro.min()}
    ex = plan.exercise
    return {
        "side": side, "repetitions": int(ex.repetitions),
        "rest_start_s": float(ex.rest.start), "rest_between_s": float(ex.rest.between),
        "rest_end_s": float(ex.rest.end), "reference_duration": float(ref.duration),
        "planned_duration": float(plan.duration),
        "directions": [{"direction": k, "prescribed_deg": max(float(ends[k]), 0.0) / DEG}
                       for k in DIRECTIONS],
        "peak_speed_deg_s": float(np.hypot(dq[:, 1], dq[:, 2]).max()) / DEG,
        "angles": "anatomical" if anatomical else "platform",
        "height_mm": [1e3 * float(q[:, 0].min()), 1e3 * float(q[:, 0].max())],
    }


def item_ranges(sp: Any) -> list[dict[str, Any]]:
    """Per session item: the end range prescribed in each direction (movements; deg, at
    100 %) and the largest reached in the item's full-range repetitions (deg, anatomical for
    the patient's foot), from the session's dense samples."""
    d = sp.dense
    sign = platform_angles(sp.patient.side, inversion=1.0)[0]
    spans = [[(s.start, s.start + s.duration) for s in sp.segments
              if s.item == k and s.scale == 1.0] for k in range(len(sp.session.items))]
    # per item: the largest (sag, fro) and the largest (-sag, -fro), over its full-range
    # repetitions, chunk by chunk (a session held as its parts is never joined here)
    top = [np.full(4, -np.inf) for _ in spans]
    chunks = d.chunks(("t", "q")) if hasattr(d, "chunks") else [{"t": d.t, "q": d.q}]
    for ch in chunks:
        t, q = ch["t"], ch["q"]
        for k, item_spans in enumerate(spans):
            mask = np.zeros(t.size, dtype=bool)
            for a, b in item_spans:
                if b >= t[0] and a <= t[-1]:
                    mask |= (t >= a) & (t <= b)
            if mask.any():
                sag, fro = q[mask, 2], sign * q[mask, 1]
                top[k] = np.maximum(top[k], [sag.max(), -sag.min(), fro.max(), -fro.min()])
    out = []
    for k, item in enumerate(sp.session.items):
        reached = {}
        if np.isfinite(top[k]).all():
            reached = {name: max(float(v), 0.0) / DEG for name, v in zip(
                ("plantarflexion", "dorsiflexion", "inversion", "eversion"), top[k],
                strict=True)}
        prescribed = {k2: v / DEG for k2, v in item.ranges().items()} if item.movement else {}
        out.append({"prescribed_deg": prescribed, "reached_deg": reached})
    return out


def _robot_info(robot: Any) -> dict[str, Any]:
    cfg = robot.config
    return {"name": cfg.name, "source": cfg.source,
            "link_length_m": float(cfg.geometry.link_length)}


# ====================================================================== rendering
def figure_images(plan_like: Any) -> dict[str, Any]:
    """The plan's figures (matplotlib Figures) by file stem
    (:func:`prs3opt.plan_plots.plan_figures`, drawn from a thinned grid)."""
    from prs3opt.plan_plots import plan_figures

    return plan_figures(plan_like)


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


def _f(v: Any, digits: int = 1) -> str:
    return "-" if v is None else number(v, digits)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


_CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;max-width:60em;margin:2em auto;
color:#222;line-height:1.4}h1{font-size:1.6em}h2{font-size:1.2em;margin-top:1.6em;
border-bottom:1px solid #ccc}table{border-collapse:collapse;margin:.5em 0}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left}th{background:#f3f3f3}
tr.close td{background:#fff4d6}.warnings{background:#fff4d6;border:1px solid #e0b000;
padding:.6em 1em}.ok{background:#e8f6e8;border:1px solid #7cbf7c;padding:.6em 1em}
figure{margin:1em 0}figcaption{font-size:.9em;color:#555}img{max-width:100%}
"""

#: Figure captions by file stem.
CAPTIONS = {
    "angles": "Foot angles against the prescription, with the patient's working range, and"
              " the foot plate's angular speed with its limit.",
    "forces": "Actuator forces (positive: pushing up) with the force limits that are near.",
    "sliders": "Actuator positions and speeds, with the ends of travel and the speed limit.",
    "rom_path": "The path of the foot in the patient's working range and the robot's reach.",
    "ankle": "How far the patient's ankle centre moves from its place (mm), with the"
             " patient's limit when it is near, and in which direction: toward the toes or"
             " the heel, inward or outward, up or down.",
    "timeline": "The whole session: both foot angles over time, the rests in grey.",
}


def _sections(report: dict[str, Any], messages: list[str]) -> list[tuple[str, Any]]:
    """The report as a list of (kind, content): ("h", title), ("p", text), ("warnings",
    list), ("ok", text), ("table", (head, rows, classes)). The HTML and the PDF render it."""
    kind = report.get("kind", "exercise")
    clinical = report.get("clinical") or {}
    side = clinical.get("side", "right")
    link = (report.get("robot") or {}).get("link_length_m")
    patient = report.get("patient") or {}
    who = patient.get("name") or clinical.get("patient") or "-"
    out: list[tuple[str, Any]] = []
    mode = str(report.get("mode"))
    head = (f"Patient: {who}, {side} foot. Duration: {number(report.get('duration', 0))} s."
            f" Planning mode: {mode} (the robot {MODES.get(mode, mode)}).")
    if kind == "session":
        items = report.get("items", [])
        reps = sum(int(i["repetitions"]) for i in items)
        plans = sum(len(i["plans"]) for i in items)
        head += (f" {_plural(len(items), 'item')}, {_plural(reps, 'repetition')}"
                 f" ({_plural(plans, 'distinct plan')}).")
    out.append(("p", head))
    if report.get("description"):
        out.append(("p", str(report["description"])))

    warnings = list(report.get("warnings", []))
    margins = report.get("margins", {})
    close = [k for k, m in margins.items() if is_close(k, m)]
    out.append(("h", "Warnings"))
    if warnings:
        out.append(("warnings", warnings))
    if messages:
        out.append(("p", "Messages from the software while the plan and its files were made"
                         " (recorded in report.json):"))
        out.append(("warnings", messages))
    if not warnings and not messages and not close:
        out.append(("ok", "No warnings: every limit holds with more than"
                          f" {100 * CLOSE_TO_LIMIT:.0f} % to spare."))

    out.append(("h", "The exercise in anatomical terms"))
    out.append(("p", "Plantarflexion is toes down, dorsiflexion toes up; inversion turns the"
                     " sole inward, eversion outward. Angles in degrees."))
    if kind == "session":
        rows = [[it["item"], it["name"], it["description"], it["repetitions"],
                 ", ".join(number(p, 0) for p in it["amplitudes_percent"]),
                 _reached_text(it), f"{number(it['start_s'])} - {number(it['end_s'])}"]
                for it in report.get("items", [])]
        out.append(("table", (["#", "item", "movement", "repetitions",
                               "amplitude of each [%]", "reached at 100 % [deg]",
                               "time [s]"], rows, None)))
    elif report.get("prescription"):
        out += _prescription_sections(report["prescription"], report)

    rows, classes = [], []
    for r in clinical.get("directions", []):
        pct = r.get("percent_of_working")
        rows.append([PLAIN[r["direction"]], _f(r["reached_deg"]), _f(r["working_limit_deg"]),
                     _f(r["anatomical_limit_deg"]), _f(pct, 0)])
        classes.append("close" if pct is not None and pct > 100 * (1 - CLOSE_TO_LIMIT) else "")
    out.append(("h", "Range of motion"))
    wf = clinical.get("working_fraction")
    if wf:
        out.append(("p", f"The working limit is {number(100 * wf, 0)} % of the patient's"
                         " anatomical range (the patient file's working fraction)."))
    out.append(("table", (["direction", "reached [deg]", "working limit [deg]",
                           "anatomical limit [deg]", "% of working limit"], rows, classes)))
    out += _ankle_sections(report)

    out.append(("h", "Actuator forces"))
    out.append(("p", "A positive force pushes the slider up, a negative one pulls it down."))
    rows = [[s["slider"], _f(s["min_force"]), _f(s["max_force"]), _f(s.get("force_min")),
             _f(s.get("force_max")), _f(s["margin_to_force_min"]), _f(s["margin_to_force_max"])]
            for s in report.get("sliders", [])]
    out.append(("table", (["actuator", "lowest force [N]", "highest force [N]",
                           "lower limit [N]", "upper limit [N]", "margin to lower [N]",
                           "margin to upper [N]"], rows, None)))

    out.append(("h", "Safety margins"))
    rate = report.get("dense_rate")
    out.append(("p", "Every limit was checked on a dense grid"
                     f"{f' of {number(rate / 1e3)} kHz' if rate else ''}; the plan would not"
                     " have been exported had any been passed. Rows {marked} are within"
                     f" {100 * CLOSE_TO_LIMIT:.0f} % of their limit."))
    rows, classes = [], []
    for k, m in margins.items():
        value, bound, margin = margin_text(k, m, side, link)
        rows.append([limit_description(k, side), k, value, bound, margin,
                     percent(relative_margin(m)), number(m["time"], 2)])
        classes.append("close" if is_close(k, m) else "")
    out.append(("table", (["limit", "key", "worst value", "limit value", "margin",
                           "margin [% of limit]", "at t [s]"], rows, classes)))
    sp, stop = report.get("setpoints") or {}, report.get("safe_stop") or {}
    if sp:
        lag = int(sp.get("lagging_cycles", 0) or 0)
        dev = max((sp.get("deviation") or {}).get("slider_max_mm", [0.0]) or [0.0])
        within = (f"{number(dev, 3)} mm" if dev >= 5e-4 else "less than 0.001 mm")
        lagging = (f"the stream follows the plan to within {within}" if not lag else
                   f"the stream lags behind the plan in {_plural(lag, 'control cycle')}"
                   f" and follows it to within {within}")
        out.append(("h", "Setpoints and safe stop"))
        out.append(("p", f"{sp.get('samples')} setpoints at {sp.get('rate_hz', 0):g} Hz;"
                         f" {lagging}. Worst-case stop to rest from any setpoint:"
                         f" {number(1e3 * stop.get('worst_stop_time_s', 0), 0)} ms over"
                         f" {number(stop.get('worst_stop_distance_mm', 0))} mm, keeping at"
                         f" least {number(stop.get('smallest_stroke_margin_mm', 0))} mm from"
                         " the ends of travel."))
    return out


def _ankle_sections(report: dict[str, Any]) -> list[tuple[str, Any]]:
    """The ankle's alignment: the words, the distances (largest, RMS) and the directions,
    mm; nothing without a patient."""
    words = ankle_words(report)
    if not words:
        return []
    a = report["ankle_misalignment"]
    m = (report.get("margins") or {}).get("ankle_misalignment_max")
    close = "close" if m is not None and is_close("ankle_misalignment_max", m) else ""
    rows = [[what, number(1e3 * part["max"]), number(1e3 * part["rms"])] for what, part in (
        ("in all", a), ("forward, back or sideways", a["horizontal"]),
        ("up or down", a["vertical"]))]
    rows[0].append("-" if a.get("limit") is None else number(1e3 * a["limit"]))
    for r in rows[1:]:
        r.append("")
    out: list[tuple[str, Any]] = [("h", "The ankle's alignment"), ("p", " ".join(words[:2]))]
    out += [("p", w) for w in words[2:]]
    out.append(("table", (["the ankle centre from its place", "largest [mm]", "RMS [mm]",
                           "limit [mm]"], rows, [close, "", ""])))
    directions = a.get("directions") or {}
    if directions:
        out.append(("table", (["the ankle centre moves", "at most [mm]"],
                              [[w, number(1e3 * directions[k])]
                               for k, w in ANKLE_DIRECTIONS.items() if k in directions],
                              None)))
    return out


def _reached_text(item: dict[str, Any]) -> str:
    """What a session item reaches at full range, against what it prescribes."""
    got, want = item.get("reached_deg") or {}, item.get("prescribed_deg") or {}
    if not got:
        return "-"
    shown = [d for d in DIRECTIONS if d in want] or [d for d in DIRECTIONS if got[d] > 0.05]
    return ", ".join(f"{d} {number(got[d])}" + (f" of {number(want[d])}" if d in want else "")
                     for d in shown) or "-"


def _departures_text(report: dict[str, Any]) -> str:
    """The plan's departures from the prescribed timing in words (``time_optimal``'s
    schedule), and how near the fastest motion without the jerk limit it is."""
    schedule = report.get("schedule") or []
    if not schedule:
        return ""
    holds = [s for s in schedule if s["kind"] == "hold"]
    moved = [d for d in report.get("departures") or [] if d["kind"] == "motion"]
    out = ""
    if holds and not [d for d in report.get("departures") or [] if d["kind"] == "hold"]:
        out += (f" Every hold and rest keeps its prescribed length"
                f" ({', '.join(number(s['end'] - s['start']) + ' s' for s in holds)}).")
    if moved:
        each = [f"{number(d['prescribed_s'])} s as {number(d['planned_s'])} s" for d in moved]
        out += f" The movements are hurried to the limits: {', '.join(each)}."
    cert = report.get("time_optimal")
    if cert:
        out += (f" The plan is {number(100 * cert['gap'])} % longer than the fastest possible"
                f" without the jerk limit ({number(cert['lower_bound_s'])} s).")
    return out


def _prescription_sections(p: dict[str, Any], report: dict[str, Any]) -> list[tuple[str, Any]]:
    reps = int(p["repetitions"])
    rests = [f"{number(p[k])} s {w}" for k, w in (("rest_start_s", "before"),
                                                  ("rest_between_s", "between repetitions"),
                                                  ("rest_end_s", "after")) if p[k] > 0]
    text = (f"{report.get('exercise', 'The exercise')} for the {p['side']} foot:"
            f" {_plural(reps, 'repetition')}, {number(p['reference_duration'])} s as"
            f" prescribed{'' if not rests else ' with rests of ' + ', '.join(rests)}; planned"
            f" in {number(p['planned_duration'])} s. Fastest prescribed foot-angle speed:"
            f" {number(p['peak_speed_deg_s'])} deg/s.")
    text += _departures_text(report)
    if p.get("angles") == "anatomical":
        text += (" The angles are about the ankle's own axes: dorsi/plantarflexion about the"
                 " talocrural axis, inversion/eversion about the subtalar axis (the foot"
                 " plate's tilt that comes closest is in the range of motion below).")
    rows = [[PLAIN[d["direction"]], number(d["prescribed_deg"])] for d in p["directions"]]
    return [("p", text), ("table", (["direction", "prescribed end range [deg]"], rows, None))]


def render_html(report: dict[str, Any], images: dict[str, bytes], *,
                messages: list[str] | None = None) -> str:
    """The report as one self-contained HTML page (figures embedded as base64 PNG).

    ``messages`` are what the software libraries said while the files were made (the
    command's captured diagnostics); they are shown with the warnings.
    """
    kind = report.get("kind", "exercise")
    name = report.get("session") if kind == "session" else report.get("exercise")
    esc = html.escape
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>{esc(str(name))}: {kind} plan</title><style>{_CSS}</style></head><body>",
             f"<h1>{esc(kind.capitalize())} plan: {esc(str(name))}</h1>"]
    for what, content in _sections(report, list(messages or [])):
        if what == "h":
            parts.append(f"<h2>{esc(content)}</h2>")
        elif what == "p":
            parts.append(f"<p>{esc(content.replace('{marked}', 'in yellow'))}</p>")
        elif what == "warnings":
            parts.append("<div class='warnings'><ul>" + "".join(
                f"<li>{esc(w)}</li>" for w in content) + "</ul></div>")
        elif what == "ok":
            parts.append(f"<div class='ok'>{esc(content)}</div>")
        else:
            parts.append(_table(*content))
    parts.append(f"<p><small>Generated {_dt.datetime.now().strftime('%Y-%m-%d %H:%M')} from"
                 f" <code>{esc(str(report.get('source', '')))}</code>.</small></p>")
    if images:
        parts.append("<h2>Figures</h2>")
        for stem, png in images.items():
            b64 = base64.b64encode(png).decode("ascii")
            caption = CAPTIONS.get(stem, stem.replace("_", " "))
            parts.append(f"<figure><img alt='{esc(stem)}' src='data:image/png;base64,{b64}'>"
                         f"<figcaption>{esc(caption)}</figcaption></figure>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


def _text_lines(report: dict[str, Any], messages: list[str]) -> list[str]:
    """The report's sections as plain text lines (the PDF's summary pages)."""
    kind = report.get("kind", "exercise")
    name = report.get("session") if kind == "session" else report.get("exercise")
    lines = [f"{kind.capitalize()} plan: {name}", ""]
    for what, content in _sections(report, messages):
        if what == "h":
            lines += ["", content.upper()]
        elif what in ("p", "ok"):
            lines += textwrap.wrap(content.replace("{marked}", "marked >"), 100)
        elif what == "warnings":
            for w in content:
                lines += textwrap.wrap(w, 100, initial_indent="- ", subsequent_indent="  ")
        else:
            head, rows, classes = content
            cells = [[str(x) for x in r] for r in [head, *rows]]
            marks = ["  "] + [("> " if c else "  ") for c in (classes or [""] * len(rows))]
            widths = [min(max(len(r[i]) for r in cells), 58) for i in range(len(head))]
            for mark, r in zip(marks, cells, strict=True):
                lines.append(mark + "  ".join(c[:58].ljust(w)
                                              for c, w in zip(r, widths, strict=True)))
    return lines


def render_pdf(report: dict[str, Any], figures: dict[str, Any], *,
               messages: list[str] | None = None) -> bytes:
    """The report as a PDF: the summary (the HTML page's text), then the figures."""
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    lines = _text_lines(report, list(messages or []))
    buf = io.BytesIO()
    with PdfPages(buf) as pdf:
        per_page = 80
        wide = max((len(line) for line in lines), default=0) > 130
        for start in range(0, len(lines), per_page):
            fig = plt.figure(figsize=(11.69, 8.27) if wide else (8.27, 11.69))
            fig.text(0.04, 0.97, "\n".join(lines[start:start + per_page]), va="top",
                     family="monospace", fontsize=6.2 if wide else 6.5)
            pdf.savefig(fig)
            plt.close(fig)
        for fig in figures.values():
            pdf.savefig(fig)
    return buf.getvalue()


def render_outputs(plan_like: Any, report: dict[str, Any], *, figures: bool = True,
                   pdf: bool = True, diagnostics: Any = None) -> dict[str, bytes]:
    """The figures (PNG), report.html and report.pdf of a plan or session, in memory.

    ``diagnostics`` (:class:`prs3opt.diagnostics.Diagnostics`): what the libraries said so
    far, figures included; shown with the warnings of report.html and report.pdf.
    """
    import matplotlib.pyplot as plt

    figs = figure_images(plan_like) if figures else {}
    try:
        images = {stem: _png(fig) for stem, fig in figs.items()}
        out = {f"{stem}.png": png for stem, png in images.items()}

        def said() -> list[str]:
            known = set(report.get("warnings", []))
            return [m for m in (diagnostics.messages() if diagnostics is not None else [])
                    if m not in known]

        if pdf:
            before = said()
            out["report.pdf"] = render_pdf(report, figs, messages=before)
            if said() != before:  # drawing the PDF said something new: say it there too
                out["report.pdf"] = render_pdf(report, figs, messages=said())
        out["report.html"] = render_html(report, images, messages=said()).encode("utf-8")
    finally:
        for fig in figs.values():
            plt.close(fig)
    return out


# ====================================================================== one exercise
def exercise_report(rp: Any, *, notes: list[str] | None = None) -> dict[str, Any]:
    """report.json of a planned exercise (a :class:`~prs3opt.pipeline.RobotPlan` or a
    :class:`~prs3opt.plan.Plan`), with the clinical summary, the prescription in anatomical
    terms and the warnings."""
    from prs3opt.config import load_patient_config

    plan = getattr(rp, "plan", rp)
    rep = rp.report()
    ppath = plan.exercise.patient_path()
    patient = load_patient_config(ppath) if ppath is not None else None
    side = "right" if patient is None else patient.side
    rep["kind"] = "exercise"
    rep["description"] = plan.exercise.description
    rep["patient"] = {"name": None if patient is None else patient.name, "side": side,
                      "source": None if patient is None else patient.source}
    rep["robot"] = _robot_info(plan.problem.robot)
    rep["sliders"] = slider_summary(plan.dense, plan.problem.limits)
    rep["clinical"] = clinical_summary(plan.dense.q, patient)
    rep["prescription"] = prescription_summary(plan, side)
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
    for item, ranges in zip(rep.get("items", []), item_ranges(sp), strict=True):
        item.update(ranges)
    rep["robot"] = _robot_info(sp.problem.robot)
    rep["warnings"] = plain_warnings(rep)
    return rep
