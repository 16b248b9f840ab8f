"""``time_optimal`` on phases: one B-spline of sigma per smooth piece of the reference.

A reference is a sequence of smooth pieces (:meth:`prs3opt.reference.Reference.segments`):
rests, ramps, the fade-in, steady part and fade-out of an oscillation. Where two pieces meet,
the path's second and third derivatives q'' and q''' (with respect to sigma) may jump, and
with them the slider jerk q''' sd^3 + 3 q'' sd sdd + q' sddd. On one uniform time grid that
instant falls between check points, where the optimiser can let sd bulge; and in a rest,
where the path stands still, sigma races. Here every piece is a phase of its own:

* a uniform cubic B-spline of sigma with its own interval length (T_k / N_k), all its
  control points free, joined to its neighbours with sigma, sd and sdd continuous, at rest
  at both ends of the exercise; every junction is a node, checked from both sides with each
  piece's own one-sided derivatives (:func:`prs3opt.ocp.rows.block_symbolic` with a window);
* a rest keeps its prescribed duration (the therapist's rest is not part of the traversal)
  and has no rows: the pose stands still there, and the static forces are checked along the
  whole path before the solve;
* where the reference's acceleration q'' jumps at a junction, the plan's sd must vanish
  there (else the plan's acceleration q'' sd^2 would jump);
* after a solve the rows are sampled :data:`REFINE_SAMPLES` times per interval, and where one
  passes its bound between the check points by more than :data:`REFINE_FRACTION` of the
  dense check's relative tolerance, a check point joins the NLP there and the NLP is solved
  again from the solution (:meth:`PhasedBSpline.refine`, called by
  :func:`prs3opt.ocp.solve.solve_ocp`).

The plan is a :class:`~prs3opt.ocp.trajectories.PathTrajectory` whose sigma is a C2
piecewise cubic with intervals of different lengths
(:class:`~prs3opt.ocp.trajectories.PiecewiseCubic` with ``breaks``).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from prs3opt.ocp.problem import hessian_mode
from prs3opt.ocp.rows import INSIDE, all_blocks, block_bounds, block_symbolic
from prs3opt.ocp.screening import REFINE_SAMPLES, bulges, relative_margin
from prs3opt.ocp.trajectories import PathTrajectory, PiecewiseCubic, flow
from prs3opt.ocp.transcriptions.base import Built, Transcription
from prs3opt.ocp.transcriptions.bspline import spline_states
from prs3opt.ocp.transcriptions.junctions import jumps

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem

__all__ = ["Phase", "phases_of", "phase_rows", "PhasedBSpline", "HOLD_INTERVALS",
           "MIN_INTERVALS", "FRACTIONS"]

#: Intervals of a rest (sigma's motion there has no effect on the plan).
HOLD_INTERVALS = 3
#: Fewest intervals of a moving piece.
MIN_INTERVALS = 3
#: Where in each interval the rows are constrained (fractions of the interval; the jerk
#: also at each interval's end with that interval's control, and every block at the last
#: node).
FRACTIONS = (0.0, 0.25, 0.5, 0.75)


@dataclass(frozen=True)
class Phase:
    """One smooth piece of the path as a phase of the plan.

    Attributes
    ----------
    start, end : float
        sigma at the phase's ends, s (reference time).
    hold : bool
        A rest: the pose stands still, the phase lasts ``end - start``.
    intervals : int
        Number of intervals N_k.
    stop : bool
        The plan must have d sigma/dt = 0 at the phase's start (q'' jumps there).
    """

    start: float
    end: float
    hold: bool
    intervals: int
    stop: bool = False

    @property
    def length(self) -> float:
        """The phase's length in sigma, s."""
        return self.end - self.start


def _interval_counts(lengths: list[float], budget: int) -> list[int]:
    """Split ``budget`` intervals over pieces in proportion to their lengths (at least
    :data:`MIN_INTERVALS` each; largest remainders first)."""
    total = sum(lengths)
    raw = [budget * v / total for v in lengths]
    counts = [max(MIN_INTERVALS, int(np.floor(r))) for r in raw]
    spare = budget - sum(counts)
    for i in np.argsort([np.floor(r) - r for r in raw])[:max(spare, 0)]:
        counts[int(i)] += 1
    return counts


def phases_of(problem: OcpProblem) -> tuple[Phase, ...]:
    """The phases of a problem's reference: its smooth pieces, with interval counts.

    The rests get :data:`HOLD_INTERVALS` each; the ``ocp.intervals`` left are split over the
    moving pieces in proportion to their durations.
    """
    ref = problem.reference
    eps = INSIDE * ref.duration
    segs = [g for g in ref.segments() if g.end - g.start > eps]
    moving = [g for g in segs if not g.hold]
    budget = max(problem.options.intervals - HOLD_INTERVALS * (len(segs) - len(moving)),
                 MIN_INTERVALS * len(moving))
    counts = iter(_interval_counts([g.end - g.start for g in moving], budget)) if moving \
        else iter(())
    stops = np.r_[False, jumps(ref, np.array([g.start for g in segs[1:]]))[0]]
    return tuple(Phase(float(g.start), float(g.end), g.hold,
                       HOLD_INTERVALS if g.hold else next(counts), bool(stops[k]))
                 for k, g in enumerate(segs))


_ROWS: OrderedDict[str, list[dict[str, ca.Function]]] = OrderedDict()
_ROWS_SIZE = 8


def phase_rows(problem: OcpProblem, phs: tuple[Phase, ...]) -> list[dict[str, ca.Function]]:
    """Every block's rows Functions per phase (empty for the rests), cached by problem."""
    key = f"{hessian_mode(problem)}|{problem.key}|{phs!r}"
    if problem.key and key in _ROWS:
        return _ROWS[key]
    out = [{} if ph.hold else block_symbolic(problem, (ph.start, ph.end)) for ph in phs]
    if problem.key:
        _ROWS[key] = out
        while len(_ROWS) > _ROWS_SIZE:
            _ROWS.popitem(last=False)
    return out


@dataclass
class _Part:
    """A phase's spline in the NLP (CasADi) or in numbers (NumPy)."""

    nodes: Any  # (3, N + 1): sigma, sd, sdd at the nodes
    jerk: Any  # (1, N)
    control: Any  # (1, N + 3): the control points
    h: Any  # interval length, s
    t0: Any  # the phase's start time, s
    duration: Any


def _flow(part: _Part, f: float) -> tuple[Any, Any, Any]:
    """sigma, sd, sdd at fraction ``f`` of every interval of a phase."""
    n = part.nodes
    return flow(n[0:1, :-1], n[1:2, :-1], n[2:3, :-1], part.jerk, f * part.h)


def _stack(parts: list[Any]) -> Any:
    if isinstance(parts[0], np.ndarray):
        return np.vstack(parts)
    return ca.vertcat(*parts)


def _join(parts: list[Any]) -> Any:
    if isinstance(parts[0], np.ndarray):
        return np.hstack(parts)
    return ca.horzcat(*parts)


def _times(part: _Part, at: np.ndarray) -> Any:
    """Times (1, P) of the points ``at`` (interval index plus fraction), s."""
    at = np.atleast_2d(np.asarray(at, dtype=float))
    if isinstance(part.nodes, np.ndarray):
        return part.t0 + at * part.h
    return part.t0 + ca.DM(at) * part.h


def _check_points(part: _Part, jerk_ends: bool) -> tuple[Any, Any]:
    """States (4, P) and times (1, P) of a phase's check points (see :data:`FRACTIONS`)."""
    n_int = part.jerk.shape[1]
    k = np.arange(n_int, dtype=float)
    states, times = [], []
    for f in FRACTIONS + ((1.0,) if jerk_ends else ()):
        states.append(_stack([*_flow(part, f), part.jerk]))
        times.append(_times(part, k + f))
    states.append(_stack([part.nodes[:, -1:], part.jerk[:, -1:]]))
    times.append(_times(part, [float(n_int)]))
    return _join(states), _join(times)


def _point(part: _Part, i: int, f: float) -> tuple[Any, Any]:
    """State (4, 1) and time of one point: fraction f of interval i."""
    n = part.nodes
    x, v, a = flow(n[0, i], n[1, i], n[2, i], part.jerk[0, i], f * part.h)
    return _stack([x, v, a, part.jerk[0, i]]), part.t0 + (i + f) * part.h


class PhasedBSpline(Transcription):
    """time_optimal with one uniform cubic B-spline of sigma per phase (see the module).

    The variables are every phase's N_k + 3 control points, then the durations of the moving
    phases. :meth:`unpack` returns the node times (not the duration) as its third element.
    """

    name = "phased_bspline"

    # ------------------------------------------------------------------ layout
    @staticmethod
    def _sizes(phs: tuple[Phase, ...]) -> tuple[list[int], int]:
        sizes = [0 if ph.hold else ph.intervals + 3 for ph in phs]
        return sizes, sum(sizes) + sum(not ph.hold for ph in phs)

    def _parts(self, phs: tuple[Phase, ...], w: Any) -> list[_Part]:
        """Every phase's spline: control points from ``w`` for the moving phases; in a
        rest sigma runs at the reference's pace (it has no effect on the plan there)."""
        sizes, _n = self._sizes(phs)
        numeric = isinstance(w, np.ndarray)
        off, dur_at, t0 = 0, sum(sizes), 0.0
        parts = []
        for ph, size in zip(phs, sizes, strict=True):
            if ph.hold:
                h = ph.length / ph.intervals
                nodes = np.vstack([np.linspace(ph.start, ph.end, ph.intervals + 1),
                                   np.ones(ph.intervals + 1), np.zeros(ph.intervals + 1)])
                jerk = np.zeros((1, ph.intervals))
                if not numeric:
                    nodes, jerk = ca.DM(nodes), ca.DM(jerk)
                parts.append(_Part(nodes, jerk, None, h, t0, ph.length))
                t0 = t0 + ph.length
                continue
            c = w[off: off + size]
            c = c.reshape(1, -1) if numeric else c.T
            off += size
            duration = float(w[dur_at]) if numeric else w[dur_at]
            dur_at += 1
            h = duration / ph.intervals
            nodes, jerk = spline_states(c, h, ph.intervals)
            parts.append(_Part(nodes, jerk, c, h, t0, duration))
            t0 = t0 + duration
        return parts

    def main_size(self, problem: OcpProblem) -> int:  # noqa: D102
        return self._sizes(phases_of(problem))[1]

    # ------------------------------------------------------------------ the NLP
    def build(self, problem: OcpProblem, blocks: tuple[str, ...],  # noqa: D102
              extra: tuple = ()) -> Built:
        start = time.perf_counter()
        phs = phases_of(problem)
        used = [b for b in all_blocks(problem) if b.name in blocks]
        n_rows = sum(b.size for b in used)
        t_ref = problem.reference.duration
        opti = ca.Opti()
        n_p = max(2 * n_rows, 1)
        p = opti.parameter(n_p)
        _sizes, n_w = self._sizes(phs)
        w = opti.variable(n_w)
        parts = self._parts(phs, w)
        duration = sum(pt.duration for pt in parts[1:]) + parts[0].duration
        jw = problem.options.jerk_weight
        opti.minimize(duration / t_ref + jw * sum(ca.sumsqr(pt.jerk * pt.h**3 / t_ref)
                                                  for pt in parts))
        self._junctions(opti, phs, parts)
        self._mode(problem, opti, phs, parts)
        segments = [("fixed", opti.ng)]
        rows = phase_rows(problem, phs)
        bounds, offset = {}, 0
        for b in used:
            bounds[b.name] = (p[offset: offset + b.size],
                              p[n_rows + offset: n_rows + offset + b.size])
            offset += b.size
        for b in used:
            for k, (ph, pt) in enumerate(zip(phs, parts, strict=True)):
                if ph.hold:
                    continue
                s, t = _check_points(pt, b.name == "slider_jerk")
                segments.append((f"{b.name}@{k}", self._rows(
                    opti, rows[k][b.name], s, t, *bounds[b.name])))
        for point in extra:
            name, k, i, f = point
            if name in bounds:
                s, t = _point(parts[k], i, f)
                segments.append((f"extra:{point!r}", self._rows(
                    opti, rows[k][name], s, t, *bounds[name])))
        built = Built(nlp={"x": w, "p": p, "f": opti.f, "g": opti.g},
                      bounds=ca.Function("bounds", [p], [opti.lbg, opti.ubg]),
                      n_w=n_w, n_p=n_p, blocks=tuple(b.name for b in used),
                      segments=segments, n_main=n_w, extra=tuple(extra))
        built.build_time = time.perf_counter() - start
        return built

    @staticmethod
    def _rows(opti: ca.Opti, fun: ca.Function, s: ca.MX, t: ca.MX, lo: ca.MX,
              hi: ca.MX) -> int:
        n0 = opti.ng
        g = fun.map(s.shape[1])(s, t)
        opti.subject_to(opti.bounded(ca.repmat(lo, 1, s.shape[1]), g,
                                     ca.repmat(hi, 1, s.shape[1])))
        return opti.ng - n0

    @staticmethod
    def _junctions(opti: ca.Opti, phs: tuple[Phase, ...], parts: list[_Part]) -> None:
        """Each moving phase from its start to its end in sigma; where two moving phases
        meet, sigma's rate and acceleration continuous; zero rate on the moving side(s) of
        a junction where q'' jumps; at rest at the exercise's ends.

        Next to a rest the path's q' vanishes (a sequence's velocity is continuous) and so
        does q'' unless the junction stops sigma, so the plan's velocity and acceleration
        are continuous there whatever sigma's rate does: the rests are not joined to their
        neighbours. On the control points c: at a spline's start sd = (c2 - c0) / (2 h) and
        sdd = (c0 - 2 c1 + c2) / h^2 (at its end the same with the last three), so the rows
        are written multiplied out by the interval lengths (linear where they are fixed)."""
        for k, (ph, pt) in enumerate(zip(phs, parts, strict=True)):
            if not ph.hold:
                opti.subject_to(pt.nodes[0, 0] == ph.start)
                opti.subject_to(pt.nodes[0, -1] == ph.end)
            if not k:
                continue
            b, c = parts[k - 1].control, pt.control
            if ph.stop:
                if b is not None:
                    opti.subject_to(b[0, -1] - b[0, -3] == 0)
                if c is not None:
                    opti.subject_to(c[0, 2] - c[0, 0] == 0)
            elif b is None or c is None:
                # next to a rest: sigma's acceleration there has no effect on the plan;
                # pinned to zero (else a direction the NLP does not see)
                if b is not None:
                    opti.subject_to(b[0, -3] - 2 * b[0, -2] + b[0, -1] == 0)
                if c is not None:
                    opti.subject_to(c[0, 0] - 2 * c[0, 1] + c[0, 2] == 0)
            else:
                hb = parts[k - 1].h
                opti.subject_to(pt.h * (b[0, -1] - b[0, -3]) == hb * (c[0, 2] - c[0, 0]))
                opti.subject_to(pt.h**2 * (b[0, -3] - 2 * b[0, -2] + b[0, -1])
                                == hb**2 * (c[0, 0] - 2 * c[0, 1] + c[0, 2]))
        first, last = parts[0].control, parts[-1].control
        if first is not None:
            opti.subject_to(ca.vertcat(first[0, 1] - first[0, 0],
                                       first[0, 2] - first[0, 1]) == 0)
        if last is not None:
            opti.subject_to(ca.vertcat(last[0, -1] - last[0, -2],
                                       last[0, -2] - last[0, -3]) == 0)

    @staticmethod
    def _mode(problem: OcpProblem, opti: ca.Opti, phs: tuple[Phase, ...],
              parts: list[_Part]) -> None:
        """sigma never runs backwards; in a moving phase it advances at most
        ``ocp.max_progress`` T_ref / N per interval, and the phase lasts between 1e-3 and
        100 times its reference duration."""
        cap = problem.options.max_progress * problem.reference.duration \
            / problem.options.intervals
        for ph, pt in zip(phs, parts, strict=True):
            if not ph.hold:
                opti.subject_to(pt.nodes[1, :] >= 0)
                opti.subject_to(pt.nodes[0, 1:] - pt.nodes[0, :-1] <= cap)
                opti.subject_to(opti.bounded(1e-3 * ph.length, pt.duration, 100 * ph.length))

    def parameters(self, problem: OcpProblem, blocks: tuple[str, ...]) -> np.ndarray:  # noqa: D102
        pairs = [block_bounds(problem, b.name) for b in all_blocks(problem) if b.name in blocks]
        if not pairs:
            return np.zeros(1)
        return np.concatenate([b[0] for b in pairs] + [b[1] for b in pairs])

    # ------------------------------------------------------------------ numbers
    def unpack(self, problem: OcpProblem, w: np.ndarray) -> tuple:
        """(nodes (3, N + 1), jerk (1, N), node times (N + 1,) s) of the whole plan."""
        parts = self._parts(phases_of(problem), np.asarray(w, dtype=float).ravel())
        # node i is the state at the start of interval i (sigma's rate may jump at a rest)
        nodes = np.hstack([pt.nodes[:, :-1] for pt in parts] + [parts[-1].nodes[:, -1:]])
        jerk = np.hstack([pt.jerk for pt in parts])
        times = np.concatenate([[0.0]] + [pt.t0 + pt.h * np.arange(1, pt.jerk.shape[1] + 1)
                                          for pt in parts])
        return nodes, jerk, times

    def trajectory(self, problem: OcpProblem, nodes: np.ndarray, jerk: np.ndarray,
                   duration: Any) -> PathTrajectory:
        """The plan; ``duration`` is the node times (as :meth:`unpack` gives them)."""
        times = np.asarray(duration, dtype=float)
        cubic = PiecewiseCubic(float(times[-1]), np.asarray(nodes).T.copy(),
                               np.asarray(jerk).T.copy(), times)
        return PathTrajectory(cubic, problem.reference)

    def _rows_at(self, problem: OcpProblem, w: np.ndarray, name: str,
                 samples: int | None = None) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """(phase, rows (size, P), fractions) of one block on a solution: at the NLP's check
        points, or at ``samples`` + 1 fractions of every interval (columns interval-major)."""
        phs = phases_of(problem)
        parts = self._parts(phs, np.asarray(w, dtype=float).ravel())
        rows = phase_rows(problem, phs)
        out = []
        for k, (ph, pt) in enumerate(zip(phs, parts, strict=True)):
            if ph.hold:
                continue
            if samples is None:
                s, t = _check_points(pt, name == "slider_jerk")
                frac = np.zeros(0)
            else:
                frac = np.linspace(0.0, 1.0, samples + 1)
                pieces = [(np.vstack([*_flow(pt, f), pt.jerk]), pt.t0 + (np.arange(
                    pt.jerk.shape[1]) + f) * pt.h) for f in frac]
                s = np.stack([q[0] for q in pieces], axis=2).reshape(4, -1)
                t = np.stack([q[1] for q in pieces], axis=1).reshape(1, -1)
            g = np.asarray(rows[k][name].map(s.shape[1])(s, np.atleast_2d(t)))
            out.append((k, g, frac))
        return out

    def margins(self, problem: OcpProblem, w: np.ndarray,  # noqa: D102
                names: tuple[str, ...]) -> dict[str, float]:
        out = {}
        for name in names:
            lo, hi = block_bounds(problem, name)
            got = [g for _k, g, _f in self._rows_at(problem, w, name)]
            out[name] = relative_margin(np.hstack(got), lo, hi) if got else np.inf
        return out

    def refine(self, problem: OcpProblem, w: np.ndarray, built: Built) -> tuple:
        """Check points where a row passes its (backed-off) bound between the NLP's check
        points by more than :data:`REFINE_FRACTION` x the dense relative tolerance x the
        bound's magnitude: at most one per block and interval, where the excess peaks."""
        added = []
        have = set(built.extra)
        for name in built.blocks:
            for k, g, _frac in self._rows_at(problem, w, name, REFINE_SAMPLES):
                for i, f in bulges(problem, name, g, REFINE_SAMPLES):
                    point = (name, k, i, f)
                    if point not in have:
                        added.append(point)
                        have.add(point)
        return built.extra + tuple(added)

    # ------------------------------------------------------------------ guesses
    def _fit(self, x: np.ndarray, v: np.ndarray, a: np.ndarray, h: float) -> np.ndarray:
        """The N + 3 control points whose nodes fit (x, v h, a h^2) best (least squares)."""
        n_int = x.size - 1
        k = np.arange(n_int + 1)
        rows = np.zeros((3, n_int + 1, n_int + 3))
        for i, stencil in enumerate(([1 / 6, 4 / 6, 1 / 6], [-0.5, 0.0, 0.5],
                                     [1.0, -2.0, 1.0])):
            for j, value in enumerate(stencil):
                rows[i, k, k + j] = value
        target = np.concatenate([x, v * h, a * h**2])
        return np.linalg.lstsq(rows.reshape(3 * (n_int + 1), n_int + 3), target, rcond=None)[0]

    def initial_guess(self, problem: OcpProblem, previous: Any = None) -> np.ndarray:
        """The reference's own timing (sd = 1, at rest at both ends), or an earlier plan's
        timing of each moving phase (sigma's times of passage inverted)."""
        phs = phases_of(problem)
        earlier = previous if isinstance(previous, PathTrajectory) else None
        if earlier is not None:
            td = np.linspace(0.0, earlier.duration, 20 * problem.options.intervals + 1)
            sig = earlier.progress(td)
        cps, durations = [], []
        for k, ph in enumerate(phs):
            n_int = ph.intervals
            if ph.hold:
                continue
            if earlier is not None:
                ta, tb = np.interp([ph.start, ph.end], sig, td)
                dur = max(tb - ta, 1e-3 * ph.length)
                x, v, a, _ = earlier.cubic.sample(ta + np.linspace(0.0, dur, n_int + 1))
                x, v, a = x[:, 0], v[:, 0], a[:, 0]
            else:
                dur = ph.length
                x = np.linspace(ph.start, ph.end, n_int + 1)
                v, a = np.ones(n_int + 1), np.zeros(n_int + 1)
                v[0] = 0.0 if k == 0 or ph.stop else 1.0
                v[-1] = 0.0 if k == len(phs) - 1 or phs[k + 1].stop else 1.0
            cps.append(self._fit(x, v, a, dur / n_int))
            durations.append(dur)
        return np.concatenate(cps + [np.asarray(durations, dtype=float)])

    def guess_states(self, problem: OcpProblem, previous: Any = None) -> tuple:  # noqa: D102
        return self.unpack(problem, self.initial_guess(problem, previous))
