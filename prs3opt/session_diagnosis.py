"""A session item's diagnosis in the session's words (:func:`item_infeasible`).

The pre-solve diagnosis (:mod:`prs3opt.ocp.feasibility`) judges one repetition's reference;
a session names the item, its repetitions at that amplitude, and turns an amplitude into the
movement's end ranges in degrees (``items[0].plantarflexion <= 12.8 deg``) or into percent of
an exercise item's amplitude, and a speed limit too low into the item's speed that fits.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from prs3opt.exceptions import InfeasiblePlan
from prs3opt.ocp.feasibility import SUGGESTION_MARGIN, grid_allowance, phrase
from prs3opt.session_config import SessionConfig

__all__ = ["item_infeasible", "largest_planned", "SPEED_RESOLUTION", "SPEED_STEP"]

#: The relative resolution of the planned speed suggestion: the speed suggested planned and
#: one this much faster did not (well inside the 2 % the tests hold a suggestion to).
SPEED_RESOLUTION = 0.005
#: The relative step of the search down from a first guess that does not plan.
SPEED_STEP = 0.015
#: Most plans the search tries on its way down before it gives up (no speed suggested).
_DOWN_STEPS = 8


def item_infeasible(session: SessionConfig, k: int, scales: list[float], scale: float,
                    exc: InfeasiblePlan, speed_fits: Callable[[float], bool] | None = None,
                    speed_plans: Callable[[float], bool] | None = None,
                    intervals: int = 30) -> InfeasiblePlan:
    """An item's diagnosis in the session's words: the item, its repetitions at this
    amplitude, and an amplitude suggestion as the movement's end ranges in degrees
    (``items[0].plantarflexion <= 12.8 deg``) or as percent of the item's amplitude.

    Parameters
    ----------
    session : SessionConfig
        The session.
    k : int
        The item's index.
    scales : list of float
        The amplitude of each of the item's repetitions (warm-ups first).
    scale : float
        The amplitude of the repetition that failed.
    exc : InfeasiblePlan
        Its diagnosis (of the repetition's reference, scaled by ``scale``).
    speed_fits : callable, optional
        ``speed_fits(v)``: whether the movement at peak speed ``v`` (rad/s) passes the
        diagnosis' speed check; with it a movement too fast for the speed limits within
        ``max_stretch`` gets the item's speed that fits (the largest, by bisection, less the
        speed check's grid allowance), ``items[0].speed <= 12.34 deg/s``, as an alternative.
        Also where IPOPT failed with a speed limit active, ``exc.limit == "solver"``: the
        movement passes the speed check but is too fast for the OCP's grid; the speed that
        planned is then the suggestion, ``; to plan: items[0].speed <= 12.34 deg/s``.
    speed_plans : callable, optional
        ``speed_plans(v)``: whether the repetition at peak speed ``v`` plans (on the OCP's
        own grid, verified); with it the speed suggested is one that planned, the largest
        found to :data:`SPEED_RESOLUTION` (:func:`largest_planned`), starting from the
        speed check's value less its grid allowance.
    intervals : int
        The repetition's OCP intervals (the speed check's grid allowance).
    """
    item = session.items[k]
    reps = [i + 1 for i, x in enumerate(scales) if x == scale]
    which = (f"repetition {reps[0]}" if len(reps) == 1 else
             f"repetitions {', '.join(map(str, reps[:-1]))} and {reps[-1]}")
    amplitude = exc.details.get("amplitude")
    suggestions = [x for x in exc.suggestions if not x.startswith("amplitude ")]
    if amplitude is not None and len(suggestions) < len(exc.suggestions):
        fraction = amplitude * (1 - SUGGESTION_MARGIN) * scale
        if item.movement is not None:
            suggestions += [phrase(f"items[{k}].{key}", "<=", fraction * v, "rad")
                            for key, v in item.ranges().items() if v > 0]
        else:
            suggestions.append(phrase(f"items[{k}].amplitude", "<=", fraction, "%"))
    alternatives = list(exc.details.get("alternatives", []))
    speeds = ("platform_speed", "slider_velocity")
    # IPOPT failed at a speed limit the speed check passes: too fast for the OCP's grid
    solver = exc.limit == "solver" and bool(set(exc.details.get("active") or {}) & set(speeds))
    if speed_fits is not None and (exc.limit in speeds or solver) \
            and item.movement is not None and item.speed:
        # from half the session's platform speed limit (the movement needs no slowing there
        # unless its sliders do): lower speeds make long references, slow to check
        limit = session.speed_limit or float(item.speed)
        v = _largest(speed_fits, float(item.speed), 0.5 * min(limit, float(item.speed)))
        if v is not None:
            guess = v / (1 + grid_allowance(intervals))
            v = guess if speed_plans is None else largest_planned(speed_plans, guess, v)
        if v is not None and solver:
            suggestions.append(phrase(f"items[{k}].speed", "<=", v, "rad/s"))
        elif v is not None:
            alternatives.append(phrase(f"items[{k}].speed", "<=", v, "rad/s"))
    text = str(exc)
    if solver and suggestions:
        text += f"; to plan: {', '.join(suggestions)}"
    if "; to plan: " in text:
        text = text.rsplit("; to plan: ", 1)[0] + f"; to plan: {', '.join(suggestions)}"
    if len(alternatives) > len(exc.details.get("alternatives", [])):
        text += f" (or: {alternatives[-1]})"
    return InfeasiblePlan(
        f"{session.source}: items[{k}] ({item.label()}, {which} of {len(scales)}, amplitude"
        f" {100 * scale:.0f} %): {text}", limit=exc.limit, required=exc.required,
        suggestions=suggestions,
        details={**exc.details, "item": k, "repetitions": reps, "amplitude_percent":
                 100 * scale, "alternatives": alternatives})


def _largest(fits: Callable[[float], bool], top: float, bottom: float,
             steps: int = 14) -> float | None:
    """The largest v in [bottom, top] with ``fits(v)`` (``fits`` true below some value), by
    bisection on a log scale (to 2^-14 of the ratio); None when ``bottom`` does not fit."""
    lo, hi = math.log(min(bottom, top)), math.log(top)
    if not fits(math.exp(lo)):
        return None
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fits(math.exp(mid)) else (lo, mid)
    return math.exp(lo)


def largest_planned(plans: Callable[[float], bool], guess: float, top: float
                    ) -> float | None:
    """The largest speed that plans, found from ``guess`` (below ``top``, the continuous
    speed check's largest: no faster speed passes it): when ``guess`` plans, bisection (log
    scale) of [guess, top] to :data:`SPEED_RESOLUTION`; else steps of :data:`SPEED_STEP`
    down to one that plans, then bisection; None when no speed down to ``guess`` (1 +
    SPEED_STEP)^-8 plans.

    Every value returned has planned (``plans(v)`` was true): a suggestion right by
    construction, on the OCP's own grid (the continuous requirement needs about 20 % more
    at 20 intervals, 2.6 % at 100: :func:`prs3opt.ocp.feasibility.grid_allowance`).
    """
    lo: float | None = None
    hi = top
    if plans(guess):
        lo = guess
    else:
        hi = guess
        for _ in range(_DOWN_STEPS):
            x = hi / (1 + SPEED_STEP)
            if plans(x):
                lo = x
                break
            hi = x
        if lo is None:
            return None
    while hi / lo > 1 + SPEED_RESOLUTION:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if plans(mid) else (lo, mid)
    return lo
