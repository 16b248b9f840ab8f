"""The report's words: every limit, value and warning in plain language and a clinician's units.

Everything here reads a report dict (report.json content) and returns text, so that the HTML
page, the PDF and the command line say the same thing:

* :func:`limit_description`: a limit's name in words, from its one definition
  (:mod:`prs3opt.limits`), per actuator and, for the range of motion, in anatomical terms for
  the patient's foot;
* :func:`margin_text`: a margin's worst value, bound and margin as a clinician reads them:
  an actuator that *pushes* or *pulls* so many newtons, an angle of dorsiflexion in degrees,
  lengths and their rates in mm, mm/s, mm/s², mm/s³, the links' reach as an angle;
* :func:`is_close`: one rule for "close to its limit", shared by the warnings and the yellow
  rows of the tables, so the page never shows a green "no warnings" box above a yellow row;
* :func:`plain_warnings`: the warnings in plain words;
* :func:`ankle_words`: how far the patient's ankle centre moves from its place, in mm and
  the foot's directions (toward the toes or the heel, inward or outward, up or down).

Numbers never read "-0.0": a value that rounds to zero is shown as 0 (:func:`number`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from prs3opt.limits import spec
from prs3opt.units import DEG

__all__ = [
    "CLOSE_TO_LIMIT",
    "BINDING",
    "LAG_DEVIATION_MM",
    "SLOWED",
    "UNDER_REACH",
    "FOOT_RESIDUAL",
    "DIRECTIONS",
    "ANKLE_DIRECTIONS",
    "PLAIN",
    "MODES",
    "number",
    "percent",
    "rom_direction",
    "limit_description",
    "relative_margin",
    "is_close",
    "margin_text",
    "plain_warnings",
    "ankle_words",
]

#: A limit whose margin is below this fraction of its bound is reported as close.
CLOSE_TO_LIMIT = 0.10
#: A limit whose margin is below this fraction of its bound counts as binding.
BINDING = 0.01
#: A setpoint stream lagging behind the plan by more than this (mm) is reported.
LAG_DEVIATION_MM = 0.05
#: Slower than the reference by more than this fraction counts as slowed down.
SLOWED = 0.02
#: A session item reaching less than this fraction of a prescribed end range is reported.
UNDER_REACH = 0.95

#: A foot orientation that differs from the prescribed (anatomical) one by more than this
#: (deg) is reported.
FOOT_RESIDUAL = 2.0

#: The anatomical directions, in the order of the report's tables.
DIRECTIONS = ("dorsiflexion", "plantarflexion", "inversion", "eversion")
#: Each direction in plain words.
PLAIN = {
    "dorsiflexion": "dorsiflexion (toes up)", "plantarflexion": "plantarflexion (toes down)",
    "inversion": "inversion (sole inward)", "eversion": "eversion (sole outward)",
}
#: The directions the ankle centre moves in (report.json's
#: ``ankle_misalignment.directions``), in words, in the order of the report's table.
ANKLE_DIRECTIONS = {
    "forward": "toward the toes", "backward": "toward the heel",
    "medial": "inward (medial)", "lateral": "outward (lateral)", "up": "up", "down": "down",
}
#: What each planning mode does with the prescription, in words.
MODES = {
    "track": "follows the prescribed motion and its timing",
    "shaped": "keeps the prescribed path and slows down only where a limit needs it",
    "time_optimal": "moves along the prescribed path as fast as the limits allow",
}

#: SI unit -> (factor, unit shown).
_DISPLAY = {"m": (1e3, "mm"), "m/s": (1e3, "mm/s"), "m/s^2": (1e3, "mm/s\u00b2"),
            "m/s^3": (1e3, "mm/s\u00b3"), "rad": (1 / DEG, "deg"), "rad/s": (1 / DEG, "deg/s"),
            "N": (1.0, "N"), "": (1.0, "")}
#: Limits whose closeness is reported only when binding (BINDING), not at CLOSE_TO_LIMIT.
_ONLY_WHEN_BINDING = ("condition_max",)


# ====================================================================== numbers
def number(value: float, digits: int = 1) -> str:
    """``value`` with ``digits`` decimals (none, thousands separated, from 1,000 on), never
    "-0.0".

    Examples
    --------
    >>> from prs3opt.report_text import number
    >>> number(-0.00001), number(12.345), number(5269.6)
    ('0.0', '12.3', '5,270')
    """
    v = float(value)
    if not math.isfinite(v):
        return str(v)
    text = f"{v:,.0f}" if abs(v) >= 999.5 else f"{v:.{digits}f}"
    return text.lstrip("-") if float(text.replace(",", "")) == 0.0 else text


def percent(fraction: float | None, digits: int = 1) -> str:
    """A fraction as percent (``0.031`` -> ``3.1 %``; above 1, ``over 100 %``), ``-`` for
    None."""
    if fraction is None:
        return "-"
    return "over 100 %" if fraction > 1.0 else f"{number(100 * fraction, digits)} %"


def _si(value: float, unit: str) -> str:
    factor, shown = _DISPLAY.get(unit, (1.0, unit))
    return f"{number(factor * value)} {shown}".strip()


# ====================================================================== limits
def rom_direction(name: str, side: str) -> str:
    """The anatomical direction a range-of-motion limit bounds (``range_of_motion_beta_min``
    -> ``dorsiflexion``), for a ``right`` or ``left`` foot."""
    axis, end = name.removeprefix("range_of_motion_").split("_")
    if axis == "beta":
        return "plantarflexion" if end == "max" else "dorsiflexion"
    return "inversion" if (end == "max") == (side == "right") else "eversion"


def limit_description(name: str, side: str = "right") -> str:
    """A limit's name in plain words (from :data:`prs3opt.limits.LIMITS`), per actuator, in
    anatomical terms for a range of motion."""
    if name.startswith(("force_max_", "force_min_")):
        which = "upper" if name.startswith("force_max_") else "lower"
        return f"the {which} force limit of actuator {name[-1]}"
    if name.startswith("range_of_motion_"):
        return f"the patient's working range in {PLAIN[rom_direction(name, side)]}"
    if name == "rest_at_ends":
        return "being at rest at the start and the end"
    try:
        return spec(name).words
    except KeyError:
        return name.replace("_", " ")


def relative_margin(m: dict[str, Any]) -> float | None:
    """A margin as a fraction of its bound's magnitude (None for a zero or missing bound)."""
    if m.get("margin") is None or not m.get("bound"):
        return None
    return float(m["margin"]) / abs(float(m["bound"]))


def is_close(name: str, m: dict[str, Any]) -> bool:
    """True when a limit is close enough to its bound to be reported (and shown yellow):
    within :data:`CLOSE_TO_LIMIT` of it, or :data:`BINDING` for the condition number."""
    r = relative_margin(m)
    if r is None:
        return False
    return r < (BINDING if name in _ONLY_WHEN_BINDING else CLOSE_TO_LIMIT)


def _force(value: float) -> str:
    return (f"pushes {number(value)} N" if value >= 0 else f"pulls {number(-value)} N")


def _force_bound(value: float) -> str:
    return (f"{number(value)} N pushing" if value >= 0 else f"{number(-value)} N pulling")


def margin_text(name: str, m: dict[str, Any], side: str = "right",
                link_length: float | None = None) -> tuple[str, str, str]:
    """(worst value, bound, margin) of one margin of report.json, in plain units.

    Parameters
    ----------
    name : str
        The limit as reported (``force_max_2``, ``range_of_motion_beta_min``, ...).
    m : dict
        Its margin (``value``, ``bound``, ``margin`` in SI, ``unit``).
    side : {"right", "left"}
        The patient's foot.
    link_length : float, optional
        The robot's link length, m: the links' reach is then shown as the link's angle to
        its rail (the reach ends where the link lies horizontal, at 90 deg).
    """
    v, b, mg, unit = float(m["value"]), float(m["bound"]), float(m["margin"]), m["unit"]
    if name.startswith(("force_max_", "force_min_")):
        return _force(v), _force_bound(b), f"{number(mg)} N"
    if name.startswith("range_of_motion_"):
        direction = rom_direction(name, side)
        along = v if name.endswith("_max") else -v  # the angle in that direction
        bound = b if name.endswith("_max") else -b
        shown = (f"{number(along / DEG)} deg of {direction}" if along >= 0
                 else f"none ({number(-along / DEG)} deg the other way)")
        return shown, f"{number(bound / DEG)} deg", f"{number(mg / DEG)} deg"
    if name == "reachability" and link_length:
        def angle(root: float) -> float:
            return math.degrees(math.acos(min(math.sqrt(max(root, 0.0)) / link_length, 1.0)))
        a = angle(v)
        return (f"links at {number(a)} deg to their rails", "90.0 deg (a link horizontal)",
                f"{number(90.0 - a)} deg")
    if name == "rest_at_ends":
        still = mg >= -float(m.get("tolerance", 0.0))
        return ("at rest" if still else f"moving ({v:.3g})"), "at rest", "-"
    if name == "condition_max":
        return number(v), f"{number(b)} (1: best)", number(mg)
    return _si(v, unit), _si(b, unit), _si(mg, unit)


# ====================================================================== warnings
def _close_warning(name: str, m: dict[str, Any], side: str, link_length: float | None) -> str:
    r = relative_margin(m)
    at = f"at {number(m['time'])} s into the plan"
    if name.startswith(("force_max_", "force_min_")):
        which = "upper" if name.startswith("force_max_") else "lower"
        return (f"Actuator {name[-1]} {_force(float(m['value']))}, within {percent(r)} of its"
                f" {which} force limit ({_force_bound(float(m['bound']))}), {at}.")
    value, bound, _ = margin_text(name, m, side, link_length)
    return (f"{limit_description(name, side)[0].upper()}{limit_description(name, side)[1:]}"
            f" comes within {percent(r)} of its limit: {value} against {bound}, {at}.")


def _binding(margins: dict[str, Any]) -> list[str]:
    rel = [(r, k) for k, m in margins.items() if (r := relative_margin(m)) is not None]
    return [k for r, k in sorted(rel) if r < BINDING]


def _slowed_cause(binding: list[str], side: str) -> str:
    force = [b for b in binding if b.startswith("force_")]
    speed = [b for b in binding if b in ("platform_speed", "slider_velocity",
                                         "slider_acceleration", "slider_jerk")]
    cause = force or speed or binding
    if not cause:
        return ""
    return f" because {limit_description(cause[0], side)} limits it"


def plain_warnings(report: dict[str, Any]) -> list[str]:
    """Warnings in plain language from a report dict (report.json content).

    The notes (e.g. a programme's clipped ranges) come first, then every limit close to its
    bound (:func:`is_close`; in ``time_optimal`` the limits within :data:`BINDING` in one
    line: such a plan rides its limits by design), a session item whose full-range
    repetitions reach less than :data:`UNDER_REACH` of an end range it prescribes, a plan
    slowed down by a binding
    limit, a setpoint stream lagging behind the plan, and a tracking deviation.
    """
    side = (report.get("clinical") or {}).get("side", "right")
    link = (report.get("robot") or {}).get("link_length_m")
    out = [str(n) for n in report.get("notes", [])]
    margins = report.get("margins", {})
    close = [name for name, m in sorted(margins.items(),
                                        key=lambda kv: relative_margin(kv[1]) or np.inf)
             if is_close(name, m)]
    riding = [n for n in close if relative_margin(margins[n]) < BINDING] \
        if report.get("mode") == "time_optimal" else []
    if riding:  # as fast as the limits allow: at them by design, said once
        words = [limit_description(n, side) for n in riding]
        out.append("The plan rides its limits by design (time_optimal is as fast as they"
                   f" allow): {', '.join(dict.fromkeys(words))}.")
    out += [_close_warning(n, margins[n], side, link) for n in close if n not in riding]
    for it in report.get("items", []):
        got = it.get("reached_deg") or {}
        for direction, want in (it.get("prescribed_deg") or {}).items():
            if want > 0.5 and direction in got and got[direction] < UNDER_REACH * want:
                out.append(f"Item {it['item']} ({it['name']}) reaches {number(got[direction])}"
                           f" deg of {direction} at full range, of the {number(want)} deg"
                           " prescribed.")
    plans = []
    if report.get("kind") == "exercise":
        plans.append((report.get("exercise", "the exercise"), report.get("mode"),
                      report.get("duration"), report.get("reference_duration"),
                      _binding(margins)))
    for item in report.get("items", []):
        for p in item.get("plans", []):
            tight = p.get("tightest_margin") or {}
            binding = ([tight["limit"]] if tight and tight["relative_margin"] < BINDING else [])
            plans.append((f"{item['name']} at {number(p['amplitude_percent'], 0)} %",
                          p["mode"], p["duration"], p["reference_duration"], binding))
    for name, mode, dur, ref, binding in plans:
        if mode == "track" or not dur or not ref or dur <= (1 + SLOWED) * ref:
            continue
        cause = _slowed_cause(binding, side)
        if cause:
            out.append(f"{name}: the robot moves slower than the exercise asks"
                       f" ({number(dur)} s instead of {number(ref)} s){cause}.")
    sp = report.get("setpoints") or {}
    dev = max((sp.get("deviation") or {}).get("slider_max_mm", [0.0]) or [0.0])
    if sp.get("lagging_cycles") and dev > LAG_DEVIATION_MM:
        out.append(f"The setpoint stream lags behind the plan in {sp['lagging_cycles']} control"
                   f" cycles (largest actuator deviation {number(dev, 2)} mm).")
    foot = report.get("foot_orientation") or {}
    if foot.get("max", 0.0) > FOOT_RESIDUAL * DEG:
        out.append("The robot cannot turn the foot exactly as the exercise asks about the"
                   " ankle's axes (the foot plate cannot turn about the vertical): the foot's"
                   " orientation differs from the prescribed one by up to"
                   f" {number(foot['max'] / DEG)} deg, at {number(foot['time'])} s.")
    dev = report.get("tracking_deviation") or {}
    if report.get("mode") == "track" and dev.get("max_abs"):
        worst = max(dev["max_abs"][1:])
        if worst > 0.5 * DEG:
            out.append(f"The motion departs from the exercise by up to {number(worst / DEG)}"
                       " deg because a limit binds.")
    return out


# ====================================================================== the ankle
def _pivot_words(report: dict[str, Any], a: dict[str, Any], what: str) -> str:
    """What the exercise (or each session item) turns about, and what that does."""
    items = [it for it in report.get("items", []) if it.get("pivot")]
    about_ankle = [it["item"] for it in items if it["pivot"] == "ankle"]
    if items and about_ankle and len(about_ankle) < len(items):
        which = ", ".join(str(k) for k in about_ankle)
        many = len(about_ankle) > 1
        return (f"Item{'s' if many else ''} {which} turn{'' if many else 's'} about the"
                " ankle (pivot: ankle): the foot plate rises and sinks with the tilt so that"
                " the ankle centre keeps its height; the others turn about the foot plate's"
                " centre (pivot: platform).")
    if (about_ankle if items else a["pivot"] == "ankle"):
        return ("The foot plate rises and sinks with the tilt so that the ankle centre keeps"
                f" its height (the {what} turns about the ankle, pivot: ankle). The drag"
                " forward, back and sideways remains: the robot cannot slide the plate"
                " horizontally.")
    return (f"The {what} turns about the foot plate's centre (pivot: platform); turning about"
            " the ankle (pivot: ankle) would keep the ankle centre's height and remove the"
            f" {number(1e3 * a['vertical']['max'])} mm up or down.")


def ankle_words(report: dict[str, Any]) -> list[str]:
    """How far the patient's ankle centre moves from its place, in a clinician's words (mm,
    the foot's directions, deg), one paragraph each; empty without a patient.

    Reads report.json's ``ankle_misalignment`` (and ``foot_orientation``, ``margins``); the
    limit is named in the words of its one definition (:data:`prs3opt.limits.LIMITS`).
    """
    a = report.get("ankle_misalignment")
    if not a:
        return []
    side = a.get("side") or (report.get("clinical") or {}).get("side", "right")
    what = "session" if report.get("kind") == "session" else "exercise"
    cx, cy, cz = (1e3 * v for v in a["centre"])
    cy = cy if side == "right" else -cy  # medial +
    where = []
    if abs(cx) >= 0.5:
        where.append(f"{number(abs(cx), 0)} mm toward the {'toes' if cx > 0 else 'heel'}")
    if abs(cy) >= 0.5:
        where.append(f"{number(abs(cy), 0)} mm {'inward' if cy > 0 else 'outward'}")
    place = f" and {', '.join(where)}" if where else ""
    out = [f"The robot turns the foot plate; the patient's ankle centre, {number(cz, 0)} mm"
           f" above the plate's centre{place}, moves with it. During the {what} it moves up"
           f" to {number(1e3 * a['max'])} mm from its place (at {number(a['time'])} s; on"
           f" average, RMS, {number(1e3 * a['rms'])} mm): up to"
           f" {number(1e3 * a['horizontal']['max'])} mm forward, back or sideways and"
           f" {number(1e3 * a['vertical']['max'])} mm up or down."]
    out.append(_pivot_words(report, a, what))
    words = spec("ankle_misalignment_max").words
    if a.get("limit") is not None:
        m = (report.get("margins") or {}).get("ankle_misalignment_max")
        used = f" ({percent(1.0 - relative_margin(m))} of it used)" if m else ""
        out.append(f"Limit on {words}: {number(1e3 * a['limit'])} mm{used}.")
    else:
        out.append(f"No limit is set on {words} (ankle_misalignment_max, in m, in the patient"
                   " file or the exercise).")
    foot = report.get("foot_orientation")
    if foot:
        out.append("The exercise is prescribed about the ankle's anatomical axes; the robot"
                   " comes as close as it can: the foot's orientation stays within"
                   f" {number(foot['max'] / DEG)} deg of the prescribed one (RMS"
                   f" {number(foot['rms'] / DEG)} deg).")
    return out
