"""Screening: which blocks of rows an NLP needs, and where rows bulge between check points.

Blocks far from their limits are left out of the NLP and checked after the solve
(:func:`prs3opt.ocp.solve.solve_ocp`): a block joins at the initial guess when one of its rows
comes within :data:`SCREEN_GUESS` of a bound (:func:`screened_blocks`), and after a solve when
it comes within :data:`SCREEN_SOLUTION` (:func:`block_margins`). In the path modes,
refinement adds check points after a solve where rows bulge past their bounds between the
grid's (:func:`bulges`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from prs3opt.ocp.rows import (
    all_blocks,
    block_aux_margin,
    block_bounds,
    block_points,
    blocks_in_force,
    evaluators,
    grid_states,
)

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem
    from prs3opt.ocp.transcriptions.base import Built, Transcription

__all__ = [
    "SCREEN_GUESS",
    "SCREEN_SOLUTION",
    "REFINE_SAMPLES",
    "REFINE_FRACTION",
    "REFINE_TOLERANCE",
    "REFINE_SPACING",
    "block_margins",
    "relative_margin",
    "bulges",
    "screened_blocks",
    "kept_for_refinement",
]

#: A block joins the NLP when, at the initial guess, one of its rows comes within this
#: fraction of its scale from a bound (see :func:`block_margins`).
SCREEN_GUESS = 0.15
#: After a solve, a block left out joins (and the NLP is solved again from the solution)
#: when one of its rows comes within this fraction of its scale from a bound.
SCREEN_SOLUTION = 0.05


def block_margins(problem: OcpProblem, nodes: np.ndarray, jerk: np.ndarray, duration: float,
                  names: tuple[str, ...]) -> dict[str, float]:
    """The smallest relative margin of each named block over the transcription's points.

    The margin of a row is its distance to the nearest finite bound over a scale: the
    bound's span when both bounds are finite, else the bound's magnitude (or the row's
    largest magnitude on the grid when the bound is 0). Negative: the row is violated.
    A block with auxiliary variables has its limit's own margin instead (its rows depend
    on variables a guess does not have): (c - cond) / c for ``condition_max``, the
    condition number from a numeric SVD of dH/dq.
    """
    if not names:
        return {}
    evs = evaluators(problem)
    pts = grid_states(np.asarray(nodes, dtype=float), np.asarray(jerk, dtype=float),
                      float(duration))
    byname = {b.name: b for b in all_blocks(problem)}
    out: dict[str, float] = {}
    for name in names:
        where = block_points(problem, byname[name])
        s = np.hstack([pts[k][0] for k in where])
        if byname[name].aux:
            out[name] = block_aux_margin(problem, name, s)
            continue
        t = np.concatenate([pts[k][1] for k in where])
        g = np.asarray(evs[name].map(s.shape[1])(s, t[None, :]))
        lo, hi = block_bounds(problem, name)
        out[name] = relative_margin(g, lo, hi)
    return out


def relative_margin(g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """The smallest relative margin of rows ``g`` (size, P) within bounds ``lo``, ``hi``
    (size,) over all their points (see :func:`block_margins` for the scale); negative
    where a row is violated, inf when no bound is finite."""
    big = np.max(np.abs(g), axis=1)
    both = np.isfinite(lo) & np.isfinite(hi)
    worst = np.inf
    for bound, dist in ((lo, g - lo[:, None]), (hi, hi[:, None] - g)):
        fin = np.isfinite(bound)
        scale = np.where(both, hi - lo, np.where(np.abs(bound) > 0, np.abs(bound), big))
        scale = np.where(fin & (scale > 0), scale, 1.0)
        rel = np.where(fin[:, None], dist / scale[:, None], np.inf)
        worst = min(worst, float(np.min(rel)))
    return worst


#: Samples per interval of the check for rows that bulge past their bounds between the
#: check points after a solve (see :func:`bulges`).
REFINE_SAMPLES = 32
#: A check point joins where a row passes its (backed-off) bound between check points by
#: more than this fraction of :data:`REFINE_TOLERANCE` times the bound's magnitude; smaller
#: excesses are left to the back-off (:mod:`prs3opt.plan`).
REFINE_FRACTION = 0.5
#: The relative excess the refinement is measured against (the dense check's tolerance
#: before the nominal limit became the limit).
REFINE_TOLERANCE = 2e-3
#: Largest spacing of those samples in the B-spline transcription's path modes, s (half
#: the dense check's 1 ms: its rows peak sharply where sigma's rates change fast).
REFINE_SPACING = 5e-4


def bulges(problem: OcpProblem, name: str, g: np.ndarray, samples: int) -> list[tuple[int, float]]:
    """Where a block's rows pass their (backed-off) bounds between check points.

    Parameters
    ----------
    g : numpy.ndarray
        (size, intervals x (samples + 1)): the rows at fractions
        ``linspace(0, 1, samples + 1)`` of every interval, interval-major.

    Returns
    -------
    list of (int, float)
        (interval, fraction) where the excess peaks, one per interval whose excess passes
        :data:`REFINE_FRACTION` x :data:`REFINE_TOLERANCE` x the bound's magnitude.
    """
    lo, hi = block_bounds(problem, name)
    both = np.r_[lo, hi]
    mag = np.nanmax(np.abs(np.where(np.isfinite(both), both, np.nan)))
    tol = REFINE_FRACTION * REFINE_TOLERANCE * mag
    frac = np.linspace(0.0, 1.0, samples + 1)
    excess = np.maximum(g - hi[:, None], lo[:, None] - g).max(axis=0).reshape(-1, frac.size)
    return [(int(i), float(frac[int(np.argmax(excess[i]))]))
            for i in np.flatnonzero(excess.max(axis=1) > tol)]


def screened_blocks(problem: OcpProblem, guess: tuple) -> tuple[str, ...]:
    """The blocks to start from: those near a bound at the guess (all, when screening is
    off or in ``time_optimal``, whose solution moves far from its reference timing)."""
    names = blocks_in_force(problem)
    if not problem.options.screening or problem.mode == "time_optimal":
        return names
    margins = block_margins(problem, *guess, names)
    return tuple(n for n in names if margins[n] < SCREEN_GUESS)


def kept_for_refinement(problem: OcpProblem, tr: Transcription, w: np.ndarray,
                        built: Built) -> tuple[str, ...]:
    """The blocks a refined NLP keeps: in ``time_optimal`` (with ``ocp.screening``) those
    within :data:`SCREEN_GUESS` of a bound at the solution ``w``; the others are left out,
    checked after each solve and join again as in the screening
    (:func:`prs3opt.ocp.solve.solve_ocp`). The first solve of ``time_optimal`` has every
    block (its solution moves far from the reference's timing); the refinement rounds after
    it stay close to it."""
    if problem.mode != "time_optimal" or not problem.options.screening:
        return built.blocks
    margins = tr.margins(problem, w, built.blocks)
    return tuple(n for n in built.blocks if margins[n] < SCREEN_GUESS)
