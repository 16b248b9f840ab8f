"""Where the reference's smooth pieces meet: one-sided rows at the plan's crossing.

A reference is a sequence of smooth pieces (:meth:`prs3opt.reference.Reference.segments`).
Where two meet, the path's second and third derivatives q'' and q''' (with respect to
sigma) may jump. Along the path the slider jerk is q''' sd^3 + 3 q'' sd sdd + q' sddd, so a
jump of q''' makes the plan's jerk jump by the jump times sd^3 at the instant sigma crosses
the junction, and a jump of q'' makes its acceleration jump by the jump times sd^2 (an
unbounded jerk) unless sd vanishes there. On one uniform time grid that instant falls
between check points, where the optimiser is free to pass the junction fast.

So a junction the plan passes badly gets, in the path modes of
:class:`~prs3opt.ocp.transcriptions.bspline.BSplineJerk`, a check point of its own: an
auxiliary variable u in [0, 1], the fraction of the interval k in which sigma crosses it,
with sigma(k, u) equal to the junction's sigma, and there the slider-jerk rows with the
derivatives of the piece before and of the piece after the junction (or sd = 0 where q''
jumps). The interval k is found from a solution (:func:`crossing`); when the crossing
reaches an end of its interval, refinement moves it to the neighbouring one
(``MultipleShootingJerk.refine`` in :mod:`prs3opt.ocp.transcriptions.multiple_shooting`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from prs3opt.ocp.problem import hessian_mode
from prs3opt.ocp.rows import INSIDE, block_bounds, block_symbolic, path_map, pointwise_joint

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem

__all__ = ["Junction", "junctions_of", "jumps", "crossing", "junction_rows", "pieces_of",
           "piece_of", "piece_rows", "JUMP_TOLERANCE", "JUNCTION_END", "junction_name",
           "junction_entry", "junction_at", "junction_excess"]

#: A jump of q'' or q''' larger than this, relative to 1 + the larger one-sided magnitude,
#: counts as a jump.
JUMP_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Junction:
    """Where two smooth pieces of the path meet.

    Attributes
    ----------
    sigma : float
        The junction's reference time, s.
    stop : bool
        q'' jumps there: the plan's d sigma/dt must vanish.
    jerk_jump : bool
        q''' jumps there: the slider jerk is checked from both sides.
    """

    sigma: float
    stop: bool
    jerk_jump: bool


def jumps(reference, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whether q'' and whether q''' jump at the reference times ``joints`` (s), each (n,)
    bool, from the one-sided values just inside the pieces on either side."""
    joints = np.asarray(joints, dtype=float)
    if not joints.size:
        return np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)
    eps = INSIDE * reference.duration
    left, right = reference.evaluate(joints - eps), reference.evaluate(joints + eps)
    out = []
    for order in (2, 3):
        scale = 1.0 + np.maximum(np.abs(left[order]), np.abs(right[order])).max(axis=1)
        out.append(np.abs(right[order] - left[order]).max(axis=1) > JUMP_TOLERANCE * scale)
    return out[0], out[1]


def pieces_of(reference) -> tuple[tuple[float, float], ...]:
    """The reference's smooth pieces (sigma_start, sigma_end), s, in order (those longer
    than a round-off)."""
    eps = INSIDE * reference.duration
    return tuple((float(g.start), float(g.end)) for g in reference.segments()
                 if g.end - g.start > eps)


def piece_of(reference, sigma: np.ndarray) -> np.ndarray:
    """The index of the piece (:func:`pieces_of`) each sigma (s) lies in."""
    starts = np.array([a for a, _b in pieces_of(reference)])
    return np.clip(np.searchsorted(starts, sigma, side="right") - 1, 0, starts.size - 1)


_PIECES: OrderedDict[str, list] = OrderedDict()


def piece_rows(problem) -> list[dict[str, ca.Function]]:
    """Every block's rows Functions on each piece (:func:`pieces_of`), with the piece's own
    derivatives up to its ends (cached by problem): exact next to a junction, where the
    tables over the whole path smooth the jump over a few table steps."""
    key = f"{hessian_mode(problem)}|{problem.key}"
    if problem.key and key in _PIECES:
        _PIECES.move_to_end(key)
        return _PIECES[key]
    out = [block_symbolic(problem, window) for window in pieces_of(problem.reference)]
    if problem.key:
        _PIECES[key] = out
        while len(_PIECES) > 8:
            _PIECES.popitem(last=False)
    return out


def junctions_of(reference) -> tuple[Junction, ...]:
    """The reference's junctions where q'' or q''' jumps, in order."""
    eps = INSIDE * reference.duration
    segs = [g for g in reference.segments() if g.end - g.start > eps]
    joints = np.array([g.start for g in segs[1:]])
    stop, jerk = jumps(reference, joints)
    return tuple(Junction(float(s), bool(a), bool(b))
                 for s, a, b in zip(joints, stop, jerk, strict=True) if a or b)


def crossing(nodes: np.ndarray, jerk: np.ndarray, h: float, sigma: float) -> tuple[int, float]:
    """Where a plan's sigma first reaches ``sigma``: (interval k, fraction u in [0, 1]).

    Parameters
    ----------
    nodes : numpy.ndarray
        (3, N + 1): sigma, sd, sdd at the nodes.
    jerk : numpy.ndarray
        (1, N): sigma's third derivative per interval.
    h : float
        Interval length, s.
    sigma : float
        The value to reach, s.
    """
    s = nodes[0]
    k = int(np.clip(np.searchsorted(s, sigma, side="left") - 1, 0, jerk.shape[1] - 1))
    # sigma(u) - target = c3 u^3 + c2 u^2 + c1 u + c0 on interval k
    c = [jerk[0, k] * h**3 / 6, nodes[2, k] * h**2 / 2, nodes[1, k] * h, s[k] - sigma]
    roots = np.roots(c) if np.any(np.abs(c[:3]) > 0) else np.array([])
    real = roots[np.abs(roots.imag) < 1e-9].real
    inside = real[(real >= -1e-9) & (real <= 1 + 1e-9)]
    if inside.size:
        return k, float(np.clip(inside.min(), 0.0, 1.0))
    return k, float(sigma >= s[k + 1])


_ROWS: OrderedDict[str, ca.Function] = OrderedDict()
_ROWS_SIZE = 64


def junction_rows(problem, junction: Junction) -> ca.Function:
    """``jerk_rows(rates (3,), t) -> (6,)``: the slider jerks (m/s^3) at the junction with
    sigma's rates (sd, sdd, sddd), first with the derivatives of the piece before it, then
    with those of the piece after it (cached by problem)."""
    key = f"{problem.key}|{junction.sigma!r}"
    if problem.key and key in _ROWS:
        _ROWS.move_to_end(key)
        return _ROWS[key]
    rates, t = ca.SX.sym("rates", 3), ca.SX.sym("t")
    eps = INSIDE * problem.reference.duration
    path = path_map(problem.reference)
    sides = [pointwise_joint(problem, *path(ca.vertcat(junction.sigma + d, rates)), t)
             ["slider_jerk"] for d in (-eps, eps)]
    fun = ca.Function("junction_jerk", [rates, t], [ca.vertcat(*sides)])
    if problem.key:
        _ROWS[key] = fun
        while len(_ROWS) > _ROWS_SIZE:
            _ROWS.popitem(last=False)
    return fun


#: A junction's check point moves to the neighbouring interval when its crossing fraction
#: comes this close to 0 or 1 (see :meth:`MultipleShootingJerk.refine
#: <prs3opt.ocp.transcriptions.multiple_shooting.MultipleShootingJerk.refine>`).
JUNCTION_END = 1e-6


def junction_name(entry: tuple) -> str:
    """The name of a junction's check point (``("junction", sigma, k)``) among the NLP's
    auxiliary variables and rows."""
    return f"junction@{entry[1]!r}@{entry[2]}"


def junction_entry(name: str) -> tuple:
    """The check point ``("junction", sigma, k)`` of a name :func:`junction_name` gave."""
    _tag, sigma, k = name.split("@")
    return ("junction", float(sigma), int(k))


def junction_at(problem: OcpProblem, sigma: float) -> Junction:
    """The junction of a problem's reference at ``sigma`` (s)."""
    return next(j for j in junctions_of(problem.reference) if j.sigma == sigma)


def junction_excess(problem: OcpProblem, junction: Junction, rates: np.ndarray, t: float,
                    blocks: tuple[str, ...]) -> float:
    """How far a plan passes a junction badly: sd where sigma must stop, and the slider
    jerk's largest excess over its (backed-off) bounds from either side, m/s^3 (only with
    the jerk block in the NLP); <= 0 when it passes well."""
    excess = float(rates[0]) if junction.stop else -np.inf
    if junction.jerk_jump and "slider_jerk" in blocks:
        lo, hi = block_bounds(problem, "slider_jerk")
        g = np.asarray(junction_rows(problem, junction)(rates, t)).ravel()
        excess = max(excess, float(np.max(np.r_[g - np.r_[hi, hi], np.r_[lo, lo] - g])))
    return excess
