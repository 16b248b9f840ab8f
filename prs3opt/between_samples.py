"""The actuator forces between the dense grid's samples, where the patient's wrench varies.

The dense check (:mod:`prs3opt.verify`) samples a plan at 1 kHz. The motion is smooth on that
scale (piecewise cubics), but a patient wrench written as an expression of time may not be:
``300*exp(-((t - 0.7005)/3e-5)**2)`` is a spike of a tenth of a millisecond that no sample of
a 1 kHz grid sees. This module bounds the forces between the samples:

1. **Bound.** The forces are affine in the wrench (the point of application is fixed):
   F = F0(q, dq, ddq) + B(q, dq, ddq) w, with B = dF/dw exact from the symbolic model
   (``Robot.tape("load_sensitivity")``). Over a step [a, b] the wrench's components are
   enclosed by interval arithmetic (:meth:`Tape.enclose <prs3opt.tape.Tape.enclose>`
   on the load Function), [lo, hi], and from either end s: F_j <= F_j(s) +
   sum_i max(B_ji (lo_i - w_i(s)), B_ji (hi_i - w_i(s))), the smallest value likewise; the
   motion's state is that of the end, as everywhere in the check (it is smooth on the
   grid's scale, the wrench need not be).
2. **Screen.** Only the steps whose force may pass the largest force of the grid (or fall
   below its smallest) by more than :data:`RESOLUTION` can change the check:
   F_j(s) + sum_i |B_ji(s)| (hi_i - lo_i), from either end, is at least the bound of 1, so
   the steps it keeps within that are left as sampled.
3. **Refine** (branch and bound). A step whose bound passes the largest force sampled so
   far (or, for the smallest, falls below the smallest) by more than :data:`RESOLUTION` is
   halved: the plan is sampled exactly at the midpoint (the trajectory's own cubics), its
   force and B computed, and both halves bounded again, down to :data:`MAX_DEPTH` halvings
   and within :data:`FINE_BUDGET` new samples in all. The check's extremes are then known
   to within :data:`RESOLUTION` of the true ones, from above.

The bounds of every candidate step (and the grid's own forces) are judged against the force
limits as ``force_max_between_samples_i`` and ``force_min_between_samples_i``
(:data:`prs3opt.limits.LIMITS`, bounded by ``force_max`` / ``force_min``, with the same
tolerance as every limit). A step the refinement cannot bound tightly keeps its enclosure's
bound, so what cannot be bounded within the limit is refused, never passed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from prs3opt.limits import Margin, margin_of, nominal_bounds, slider_key
from prs3opt.tape import Tape

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem
    from prs3opt.verify import DenseTrajectory

__all__ = ["RESOLUTION", "MAX_DEPTH", "FINE_BUDGET", "FineForces", "fine_forces",
           "between_samples_margins"]

#: A step is halved while its force bound passes its sampled forces by more than this, N.
RESOLUTION = 1e-4
#: Halvings of a grid step at most (1 ms / 2**20: about 1 ns).
MAX_DEPTH = 20
#: New samples the refinement may take in all (beyond it, the bounds found so far stand).
FINE_BUDGET = 200_000


@dataclass(frozen=True)
class FineForces:
    """The force bounds of the grid's candidate steps after refinement.

    Attributes
    ----------
    t : numpy.ndarray
        (M,) the time of each final step (its middle), s.
    upper, lower : numpy.ndarray
        (M, 3) the largest and smallest force each slider may reach in the step, N.
    width : numpy.ndarray
        (M,) the width of each final step, s.
    samples : int
        New samples taken by the refinement.
    candidates : int
        Grid steps whose force may pass the grid's extremes (the screen).
    """

    t: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    width: np.ndarray
    samples: int
    candidates: int


class _Points:
    """The samples the refinement knows: time, state, load vector, force and dF/dload."""

    def __init__(self, robot, load_tape: Tape) -> None:
        self.robot, self.load_tape = robot, load_tape
        self.t = np.empty(0)
        self.F = np.empty((0, 3))
        self.B = np.empty((0, 3, 0))
        self.lv = np.empty((0, 0))
        self.q = np.empty((0, 3))
        self.dq = np.empty((0, 3))

    def add(self, t: np.ndarray, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """Append samples; their indices."""
        lv = self.load_tape(t[:, None], q, dq)[0]
        force = self.robot.tape("inverse_dynamics")(q, dq, ddq, lv)[0]
        sens = self.robot.tape("load_sensitivity")(q, dq, ddq, lv)[0]
        first = self.t.size
        if first == 0:
            self.B = np.empty((0, 3, lv.shape[1]))
            self.lv = np.empty((0, lv.shape[1]))
        self.t = np.concatenate([self.t, t])
        self.F = np.vstack([self.F, force])
        self.B = np.concatenate([self.B, sens.reshape(-1, lv.shape[1], 3).transpose(0, 2, 1)])
        self.lv = np.vstack([self.lv, lv])
        self.q = np.vstack([self.q, q])
        self.dq = np.vstack([self.dq, dq])
        return np.arange(first, self.t.size)


def _bounds(p: _Points, ia: np.ndarray, ib: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Upper and lower force bounds (K, 3) of the steps [t[ia], t[ib]]."""
    up = np.full((ia.size, 3), -np.inf)
    low = np.full((ia.size, 3), np.inf)
    box_lo, box_hi = p.t[ia][:, None], p.t[ib][:, None]
    for end in (ia, ib):
        (lo,), (hi,) = p.load_tape.enclose([box_lo, p.q[end], p.dq[end]],
                                           [box_hi, p.q[end], p.dq[end]])
        d_lo, d_hi = lo - p.lv[end], hi - p.lv[end]
        b = p.B[end]
        with np.errstate(invalid="ignore"):
            a1, a2 = b * d_lo[:, None, :], b * d_hi[:, None, :]
        a1 = np.where(b == 0.0, 0.0, a1)
        a2 = np.where(b == 0.0, 0.0, a2)
        up = np.maximum(up, p.F[end] + np.maximum(a1, a2).sum(axis=2))
        low = np.minimum(low, p.F[end] + np.minimum(a1, a2).sum(axis=2))
    return up, low


def _spread(b: np.ndarray, width: np.ndarray) -> np.ndarray:
    """sum_i |B_ji| width_i, (K, 3), with 0 * inf = 0 (an entry no force depends on)."""
    with np.errstate(invalid="ignore"):
        terms = np.abs(b) * width[:, None, :]
    return np.where(b == 0.0, 0.0, terms).sum(axis=2)


def _candidates(robot, load_tape: Tape, d: DenseTrajectory) -> np.ndarray:
    """Indices k of the grid steps [t_k, t_k+1] whose force may pass the grid's largest
    (or smallest) force by more than :data:`RESOLUTION`: from either end s,
    F_j(s) + sum_i |B_ji(s)| (hi_i - lo_i) with [lo, hi] the enclosure of the load's time
    part over the step (a superset of the steps :func:`_bounds` can find beyond it)."""
    zero = np.zeros(3)
    t = d.t
    lv = load_tape(t[:, None], d.q, d.dq)[0]
    b = robot.tape("load_sensitivity")(d.q, d.dq, d.ddq, lv)[0]
    b = b.reshape(-1, lv.shape[1], 3).transpose(0, 2, 1)
    (lo,), (hi,) = load_tape.enclose([t[:-1, None], zero, zero], [t[1:, None], zero, zero])
    width = np.where(np.isnan(hi - lo), np.inf, hi - lo)
    up = np.maximum(d.F[:-1] + _spread(b[:-1], width), d.F[1:] + _spread(b[1:], width))
    low = np.minimum(d.F[:-1] - _spread(b[:-1], width), d.F[1:] - _spread(b[1:], width))
    top, bottom = d.F.max(axis=0), d.F.min(axis=0)
    out = ~(up <= top + RESOLUTION) | ~(low >= bottom - RESOLUTION)
    return np.flatnonzero(out.any(axis=1))


def fine_forces(problem: OcpProblem, trajectory, d: DenseTrajectory) -> FineForces | None:
    """Bound the forces between the dense samples ``d`` of ``trajectory`` where the patient's
    wrench varies faster than the grid (module docstring); None without a time-varying wrench
    or without a grid step whose force may pass the grid's extremes."""
    load = problem.load
    if load.wrench is None or all(not isinstance(e, str) for key in ("force", "moment")
                                  for e in getattr(load.wrench, key)):
        return None
    load_tape = Tape(load.function())
    robot = problem.robot
    k = _candidates(robot, load_tape, d)
    if k.size == 0:
        return None
    p = _Points(robot, load_tape)
    ends = np.unique(np.concatenate([k, k + 1]))
    index = p.add(d.t[ends], d.q[ends], d.dq[ends], d.ddq[ends])
    where = np.full(d.t.size, -1)
    where[ends] = index
    ia, ib = where[k], where[k + 1]
    done_t, done_up, done_low, done_w = [], [], [], []
    used, depth = 0, 0
    top, bottom = d.F.max(axis=0), d.F.min(axis=0)
    while ia.size:
        up, low = _bounds(p, ia, ib)
        top, bottom = np.maximum(top, p.F.max(axis=0)), np.minimum(bottom, p.F.min(axis=0))
        # a step matters while its bound may pass the largest (smallest) force sampled so
        # far by more than the resolution: the others cannot move the check's extremes
        gap = np.maximum(up - top, bottom - low).max(axis=1)
        split = ~(gap <= RESOLUTION) & (depth < MAX_DEPTH)
        room = FINE_BUDGET - used
        if split.sum() > room:  # the widest gaps first
            order = np.argsort(-np.where(split, gap, -np.inf), kind="stable")
            keep = np.zeros_like(split)
            keep[order[:max(room, 0)]] = True
            split &= keep
        stay = ~split
        done_t.append(0.5 * (p.t[ia[stay]] + p.t[ib[stay]]))
        done_up.append(up[stay])
        done_low.append(low[stay])
        done_w.append(p.t[ib[stay]] - p.t[ia[stay]])
        if not split.any():
            break
        a, b = ia[split], ib[split]
        mid = 0.5 * (p.t[a] + p.t[b])
        q, dq, ddq, _jerk = trajectory.sample(mid)
        im = p.add(mid, q, dq, ddq)
        used += mid.size
        ia, ib = np.concatenate([a, im]), np.concatenate([im, b])
        depth += 1
    return FineForces(np.concatenate(done_t), np.vstack(done_up), np.vstack(done_low),
                      np.concatenate(done_w), used, int(k.size))


def between_samples_margins(problem: OcpProblem, trajectory, d: DenseTrajectory
                            ) -> list[Margin]:
    """The force limits judged between the dense samples (``force_max_between_samples_i``,
    ``force_min_between_samples_i``): the grid's forces and the bounds of
    :func:`fine_forces`; empty where the wrench does not vary between samples."""
    bounds = nominal_bounds(problem.limits, problem.rom)
    if "force_max" not in bounds and "force_min" not in bounds:
        return []
    fine = fine_forces(problem, trajectory, d)
    if fine is None:
        return []
    t = np.concatenate([d.t, fine.t])
    out = []
    for j in range(3):
        for key, values in (("force_max", fine.upper), ("force_min", fine.lower)):
            b = bounds.get(key, (np.inf,) * 3)[j]
            if np.isfinite(b):
                v = np.concatenate([d.F[:, j], values[:, j]])
                out.append(margin_of(slider_key(f"{key}_between_samples", j + 1), v, b, t))
    return out
