"""Multiple shooting of the triple integrator with piecewise-constant jerk (exact flow).

The states at the nodes and the jerks on the intervals are the variables, tied by the exact
flow of x''' = u (:func:`prs3opt.ocp.trajectories.flow`); the trajectory between nodes is
the cubic that :class:`~prs3opt.ocp.trajectories.PiecewiseCubic` evaluates. In the path
modes a solution is refined (:meth:`MultipleShootingJerk.refine`): check points join where
rows bulge past their bounds between the grid's, and at the junctions of the reference's
pieces where a plan passes badly (:mod:`prs3opt.ocp.transcriptions.junctions`). In ``track``
the constraint Jacobian is assembled from the blocks' own Jacobians (the states at the check
points are affine in the variables).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from prs3opt.ocp.ankle import tracking_deviation
from prs3opt.ocp.rows import (
    EIGHTHS,
    all_blocks,
    aux_layout,
    block_bounds,
    block_limit,
    block_points,
    evaluators,
)
from prs3opt.ocp.screening import (
    REFINE_SAMPLES,
    REFINE_SPACING,
    block_margins,
    bulges,
    relative_margin,
)
from prs3opt.ocp.trajectories import JointTrajectory, PathTrajectory, PiecewiseCubic, flow
from prs3opt.ocp.transcriptions.base import Built, Transcription
from prs3opt.ocp.transcriptions.junctions import (
    JUNCTION_END,
    crossing,
    junction_at,
    junction_entry,
    junction_excess,
    junction_name,
    junction_rows,
    junctions_of,
    piece_of,
    piece_rows,
)

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem

__all__ = ["MultipleShootingJerk"]


class MultipleShootingJerk(Transcription):
    """Multiple shooting of the triple integrator with piecewise-constant jerk (exact).

    The continuity constraints are the exact flow of x''' = u over one interval h,
    x+ = x + h v + h^2/2 a + h^3/6 u, v+ = v + h a + h^2/2 u, a+ = a + h u; the trajectory
    between nodes is therefore the cubic that :class:`PiecewiseCubic` evaluates. Each block
    of path constraints is one mapped Function call over its points
    (:func:`~prs3opt.ocp.rows.block_points`).
    """

    name = "multiple_shooting_jerk"

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _sizes(problem: OcpProblem) -> tuple[int, int]:
        return problem.options.intervals, (1 if problem.is_path_mode else 3)

    def main_size(self, problem: OcpProblem) -> int:  # noqa: D102
        n_int, n = self._sizes(problem)
        return 3 * n * (n_int + 1) + n * n_int + 1

    def _decision(self, problem: OcpProblem, opti: ca.Opti, ref: ca.MX, w: ca.MX) -> tuple:
        """The trajectory from its variables ``w`` (:meth:`main_size`): (nodes, jerk,
        duration, h), with the dynamics added."""
        n_int, n = self._sizes(problem)
        n_w = self.main_size(problem)
        nodes = ca.reshape(w[: 3 * n * (n_int + 1)], 3 * n, n_int + 1)
        jerk = ca.reshape(w[3 * n * (n_int + 1): n_w - 1], n, n_int)
        duration = w[n_w - 1]
        h = self._step(problem, duration)
        x, v, a = nodes[:n, :], nodes[n: 2 * n, :], nodes[2 * n:, :]
        xn, vn, an = flow(x[:, :-1], v[:, :-1], a[:, :-1], jerk, h)
        opti.subject_to(ca.vertcat(xn, vn, an) == nodes[:, 1:])
        return nodes, jerk, duration, h

    @staticmethod
    def _step(problem: OcpProblem, duration: ca.MX) -> Any:
        """The interval length; in track the duration is the reference's (a constant keeps
        the dynamics linear)."""
        t_ref = problem.reference.duration
        return (t_ref if problem.mode == "track" else duration) / problem.options.intervals

    def build(self, problem: OcpProblem, blocks: tuple[str, ...],  # noqa: D102
              extra: tuple = ()) -> Built:
        start = time.perf_counter()
        n_int, n = self._sizes(problem)
        used = [b for b in all_blocks(problem) if b.name in blocks]
        n_rows = sum(b.size for b in used)
        t_ref = problem.reference.duration
        opti = ca.Opti()
        # parameters: the rows' bounds, the reference, the limits of the blocks with
        # auxiliary variables
        n_ref = 2 * n_rows + 6 * (n_int + 1) + 3 * n_int
        n_p = n_ref + sum(1 for b in used if b.aux)
        p = opti.parameter(n_p)
        ref = ca.reshape(p[2 * n_rows: 2 * n_rows + 6 * (n_int + 1)], 6, n_int + 1)
        ref_jerk = ca.reshape(p[2 * n_rows + 6 * (n_int + 1): n_ref], 3, n_int)
        # ---- variables (the trajectory's, then the blocks' auxiliary ones) and dynamics
        n_main = self.main_size(problem)
        crossings = [e for e in extra if e[0] == "junction"]
        aux = aux_layout(problem, blocks) + [(junction_name(e), 1) for e in crossings]
        w = opti.variable(n_main + sum(size for _, size in aux))
        nodes, jerk, duration, h = self._decision(problem, opti, ref, w[:n_main])
        segments = [("dynamics", opti.ng)]
        x, v, a = nodes[:n, :], nodes[n: 2 * n, :], nodes[2 * n:, :]
        # ---- objective
        opti.minimize(self._objective(problem, x, jerk, ref, ref_jerk, duration, t_ref))
        # ---- path constraints, one mapped call per block over its points
        xm, vm, am = flow(x[:, :-1], v[:, :-1], a[:, :-1], jerk, h / 2)
        tn = ca.DM(np.arange(n_int + 1)).T * h
        pts = {"nodes": (ca.vertcat(nodes, ca.horzcat(jerk, jerk[:, -1])), tn),
               "mid": (ca.vertcat(xm, vm, am, jerk), (ca.DM(np.arange(n_int)).T + 0.5) * h),
               "quarters": (ca.horzcat(*(ca.vertcat(*flow(
                   x[:, :-1], v[:, :-1], a[:, :-1], jerk, f * h), jerk) for f in (0.25, 0.75))),
                   ca.horzcat(*((ca.DM(np.arange(n_int)).T + f) * h for f in (0.25, 0.75)))),
               "eighths": (ca.horzcat(*(ca.vertcat(*flow(
                   x[:, :-1], v[:, :-1], a[:, :-1], jerk, f * h), jerk) for f in EIGHTHS)),
                   ca.horzcat(*((ca.DM(np.arange(n_int)).T + f) * h for f in EIGHTHS))),
               "ends": (ca.vertcat(nodes[:, 1:], jerk), tn[:, 1:])}
        evs = evaluators(problem)
        offset, aux_at, limit_at = 0, n_main, n_ref
        row_bounds = {}
        affine_rows = []  # track: (block, states, times) for the constraint Jacobian
        for block in used:
            where = block_points(problem, block)
            s = ca.horzcat(*(pts[k][0] for k in where))
            t = ca.horzcat(*(pts[k][1] for k in where))
            n_pts = s.shape[1]
            if block.aux:
                aux_w = ca.reshape(w[aux_at: aux_at + block.aux * n_pts], block.aux, n_pts)
                g = evs[block.name].map(n_pts)(s, t, aux_w, ca.repmat(p[limit_at], 1, n_pts))
                aux_at, limit_at = aux_at + block.aux * n_pts, limit_at + 1
            else:
                g = evs[block.name].map(n_pts)(s, t)
                affine_rows.append((block.name, s, t))
            lo = p[offset: offset + block.size]
            hi = p[n_rows + offset: n_rows + offset + block.size]
            row_bounds[block.name] = (lo, hi)
            offset += block.size
            opti.subject_to(opti.bounded(ca.repmat(lo, 1, s.shape[1]), g,
                                         ca.repmat(hi, 1, s.shape[1])))
            segments.append((block.name, block.size * s.shape[1]))
        # ---- check points added by refinement: where rows bulged, the junctions' crossings
        for entry in extra:
            if entry[0] == "point" and entry[1] in row_bounds:
                _tag, name, i, f, piece = entry
                st = ca.vertcat(*flow(x[:, i], v[:, i], a[:, i], jerk[:, i], f * h),
                                jerk[:, i])
                lo, hi = row_bounds[name]
                rows = piece_rows(problem)[piece][name]
                opti.subject_to(opti.bounded(lo, rows(st, (i + f) * h), hi))
                segments.append((f"point@{name}@{i}@{f!r}@{piece}", lo.shape[0]))
        curved = []
        for entry in crossings:
            curved.append(self._junction(problem, opti, entry, w[aux_at], (x, v, a, jerk), h,
                                         row_bounds.get("slider_jerk")))
            aux_at += 1
            segments.append((junction_name(entry), curved[-1].shape[0]))
        # ---- boundary conditions and mode constraints
        n_before = opti.ng
        self._boundary(problem, opti, x, v, a, ref, duration, t_ref)
        segments.append(("boundary", opti.ng - n_before))
        built = Built(
            nlp={"x": w, "p": p, "f": opti.f, "g": opti.g},
            bounds=ca.Function("bounds", [p], [opti.lbg, opti.ubg]),
            n_w=w.shape[0], n_p=n_p, blocks=tuple(b.name for b in used), segments=segments,
            n_main=n_main, aux=aux, extra=tuple(extra),
            curved=ca.vertcat(*curved) if curved else None,
        )
        if problem.mode == "track" and len(affine_rows) == len(used) and not extra:
            built.jac_g = _affine_jacobian(built, evs, affine_rows, w, p)
        built.build_time = time.perf_counter() - start
        return built

    def _junction(self, problem: OcpProblem, opti: ca.Opti, entry: tuple, u: ca.MX,
                  states: tuple, h: Any, jerk_bounds: tuple | None) -> ca.MX:
        """A junction's check point: sigma crosses it at fraction ``u`` of interval k;
        there sd = 0 where q'' jumps, and the slider jerk within its bounds from both
        sides where q''' jumps (see :mod:`prs3opt.ocp.transcriptions.junctions`). Returns
        the rows, as they stand in the NLP's constraint vector."""
        _tag, sigma, k = entry
        junction = junction_at(problem, sigma)
        x, v, a, jerk = states
        xs, vs, acc = flow(x[0, k], v[0, k], a[0, k], jerk[0, k], u * h)
        rows, lo, hi = [xs, u], [sigma, 0.0], [sigma, 1.0]
        if junction.stop:
            rows.append(vs)
            lo.append(0.0)
            hi.append(0.0)
        if junction.jerk_jump and jerk_bounds is not None:
            rows.append(junction_rows(problem, junction)(ca.vertcat(vs, acc, jerk[0, k]),
                                                         (k + u) * h))
            lo += [jerk_bounds[0]] * 2
            hi += [jerk_bounds[1]] * 2
        g = ca.vertcat(*rows)
        opti.subject_to(opti.bounded(ca.vertcat(*lo), g, ca.vertcat(*hi)))
        return g

    def _crossings(self, problem: OcpProblem, w: np.ndarray) -> list[tuple]:
        """(junction, k, u, rates (3,), t) of every junction on a solution: where sigma
        crosses it (interval k, fraction u), sigma's rates there and the time, s."""
        nodes, jerk, duration = self.unpack(problem, w)
        h = duration / jerk.shape[1]
        out = []
        for junction in junctions_of(problem.reference):
            k, u = crossing(nodes, jerk, h, junction.sigma)
            _x, vs, acc = flow(nodes[0, k], nodes[1, k], nodes[2, k], jerk[0, k], u * h)
            out.append((junction, k, u, np.array([vs, acc, jerk[0, k]]), (k + u) * h))
        return out

    def aux_guess(self, problem: OcpProblem, w: np.ndarray, name: str) -> np.ndarray | None:
        """A junction's crossing fraction on the solution ``w`` (None for other names)."""
        if not name.startswith("junction@"):
            return None
        _tag, sigma, k = junction_entry(name)
        nodes, jerk, duration = self.unpack(problem, w)
        k_at, u = crossing(nodes, jerk, duration / jerk.shape[1], sigma)
        return np.array([u if k_at == k else float(k_at > k)])

    def refine(self, problem: OcpProblem, w: np.ndarray, built: Built) -> tuple:
        """Path modes: a check point where a row bulges past its bound between the check
        points (:func:`bulges`: sigma's rates vary fast where a limit binds over a stretch
        of the path), and one at every junction the solution passes badly (sd > 0 where
        q'' jumps, the slider jerk past its bound from either side where q''' jumps, see
        :mod:`prs3opt.ocp.transcriptions.junctions`); a junction's check point moves to the
        next interval when its crossing reaches an end of its own."""
        if not problem.is_path_mode:
            return built.extra
        points = [e for e in built.extra if e[0] == "point"]
        have = set(points)
        for name in built.blocks:
            for i, f, piece in self._bulges(problem, w, name):
                if ("point", name, i, f, piece) not in have:
                    points.append(("point", name, i, f, piece))
                    have.add(points[-1])
        have = {e[1]: e[2] for e in built.extra if e[0] == "junction"}
        u_have = built.aux_values(w)
        n_int = problem.options.intervals
        new = {}
        for junction, k, _u, rates, t in self._crossings(problem, w):
            if junction.sigma in have:
                k0 = have[junction.sigma]
                u0 = float(u_have[junction_name(("junction", junction.sigma, k0))][0])
                step = 1 if u0 >= 1 - JUNCTION_END else -1 if u0 <= JUNCTION_END else 0
                new[junction.sigma] = int(np.clip(k0 + step, 0, n_int - 1))
            elif junction_excess(problem, junction, rates, t, built.blocks) > 0:
                new[junction.sigma] = k
        return tuple(points) + tuple(("junction", s, k) for s, k in sorted(new.items()))

    def _bulges(self, problem: OcpProblem, w: np.ndarray, name: str) -> list[tuple]:
        """(interval, fraction, piece) where a block's rows bulge past their bounds (path
        modes), sampled at least :data:`REFINE_SAMPLES` times per interval and at most
        :data:`REFINE_SPACING` apart (finer than the dense check's grid), each sample with
        the rows of the reference's piece it lies in
        (:func:`~prs3opt.ocp.transcriptions.junctions.piece_rows`: exact up to the
        junctions); a check point keeps its piece's rows."""
        nodes, jerk, duration = self.unpack(problem, w)
        n_int = jerk.shape[1]
        h = duration / n_int
        x, v, a = nodes[0:1, :-1], nodes[1:2, :-1], nodes[2:3, :-1]
        samples = max(REFINE_SAMPLES, int(np.ceil(h / REFINE_SPACING)))
        frac = np.linspace(0.0, 1.0, samples + 1)
        s = np.stack([np.vstack([*flow(x, v, a, jerk, f * h), jerk]) for f in frac],
                     axis=2).reshape(4, -1)
        t = ((np.arange(n_int)[:, None] + frac[None, :]) * h).reshape(1, -1)
        piece = piece_of(problem.reference, s[0])
        rows = piece_rows(problem)
        g = np.zeros((block_bounds(problem, name)[0].size, s.shape[1]))
        for k in np.unique(piece):
            at = piece == k
            g[:, at] = np.asarray(rows[k][name].map(int(at.sum()))(s[:, at], t[:, at]))
        piece = piece.reshape(n_int, samples + 1)
        return [(i, f, int(piece[i, int(round(f * samples))]))
                for i, f in bulges(problem, name, g, samples)]

    def margins(self, problem: OcpProblem, w: np.ndarray,  # noqa: D102
                names: tuple[str, ...]) -> dict[str, float]:
        out = block_margins(problem, *self.unpack(problem, w), names)
        if problem.is_path_mode and "slider_jerk" in out:
            lo, hi = block_bounds(problem, "slider_jerk")
            for junction, _k, _u, rates, t in self._crossings(problem, w):
                if junction.jerk_jump:
                    g = np.asarray(junction_rows(problem, junction)(rates, t)).reshape(2, 3).T
                    out["slider_jerk"] = min(out["slider_jerk"], relative_margin(g, lo, hi))
        return out

    def pack(self, nodes: np.ndarray, jerk: np.ndarray, duration: float) -> np.ndarray:
        """The NLP's variable vector of (nodes, jerk, duration) (column-major, as CasADi)."""
        return np.concatenate([np.asarray(nodes, dtype=float).ravel(order="F"),
                               np.asarray(jerk, dtype=float).ravel(order="F"),
                               [float(duration)]])

    def unpack(self, problem: OcpProblem, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """(nodes (3 n, N + 1), jerk (n, N), duration s) of the NLP's variable vector."""
        n_int, n = self._sizes(problem)
        w = np.asarray(w, dtype=float).ravel()[: self.main_size(problem)]
        k = 3 * n * (n_int + 1)
        return (w[:k].reshape(3 * n, n_int + 1, order="F"),
                w[k: k + n * n_int].reshape(n, n_int, order="F"), float(w[-1]))

    @staticmethod
    def _objective(problem: OcpProblem, x: ca.MX, jerk: ca.MX, ref: ca.MX, ref_jerk: ca.MX,
                   duration: ca.MX, t_ref: float) -> ca.MX:
        opt = problem.options
        n_int = jerk.shape[1]
        if problem.mode == "track":
            scale = ca.DM(opt.tracking_scale)
            dev = (x - ref[0:3, :]) / ca.repmat(scale, 1, n_int + 1)
            wts = ca.DM(np.r_[0.5, np.ones(n_int - 1), 0.5] / n_int).T
            per_node = ca.sum1(dev**2)
            ankle_dev = tracking_deviation(problem, x, ref[0:3, :])
            if ankle_dev is not None:  # pivot: ankle: the ankle centre's deviation, not z's
                per_node = per_node - dev[0, :] ** 2 + ankle_dev / scale[0] ** 2
            track = ca.sum2(wts * per_node)
            jscale = scale / 0.5**3  # a deviation `scale` built up in 0.5 s
            djerk = (jerk - ref_jerk) / ca.repmat(jscale, 1, n_int)
            return track + opt.jerk_weight * ca.sumsqr(djerk) / n_int
        if problem.mode == "shaped":
            # the jerk of sigma (1/s^2) times 1 s^2: physical smoothness traded against time
            return duration / t_ref + opt.jerk_weight * ca.sumsqr(jerk) / n_int
        # time_optimal: a scale-free regularisation (the jerk's share of each step's progress)
        h = duration / n_int
        return duration / t_ref + opt.jerk_weight * ca.sumsqr(jerk * h**3 / t_ref)

    def _boundary(self, problem: OcpProblem, opti: ca.Opti, x: ca.MX, v: ca.MX, a: ca.MX,
                  ref: ca.MX, duration: ca.MX, t_ref: float) -> None:
        """At rest at both ends, on the reference's end poses; the mode's constraints."""
        for k in (0, -1):
            opti.subject_to(v[:, k] == 0)
            opti.subject_to(a[:, k] == 0)
        if problem.mode == "track":
            opti.subject_to(x[:, 0] == ref[0:3, 0])
            opti.subject_to(x[:, -1] == ref[0:3, -1])
        else:
            opti.subject_to(x[0, 0] == 0)
            opti.subject_to(x[0, -1] == t_ref)
        self._mode_constraints(problem, opti, x, v, duration, t_ref)

    @staticmethod
    def _mode_constraints(problem: OcpProblem, opti: ca.Opti, x: ca.MX, v: ca.MX,
                          duration: ca.MX, t_ref: float) -> None:
        """track: the reference's duration; path modes: sigma never runs backwards
        (shaped: nor faster than the reference), advances at most ``ocp.max_progress``
        times T_ref / N per interval (so the check points resolve the path as finely as a
        uniform grid would, also where the path stands still and sigma would race), and
        the duration's bounds."""
        if problem.mode == "track":
            opti.subject_to(duration == t_ref)
            return
        n_int = problem.options.intervals
        opti.subject_to(x[:, 1:] - x[:, :-1] <= problem.options.max_progress * t_ref / n_int)
        opti.subject_to(v >= 0)
        if problem.mode == "shaped":
            opti.subject_to(v <= 1)
            opti.subject_to(opti.bounded(t_ref, duration, problem.options.max_stretch * t_ref))
        else:
            opti.subject_to(opti.bounded(1e-3 * t_ref, duration, 100 * t_ref))

    # ------------------------------------------------------------------ numbers
    def parameters(self, problem: OcpProblem, blocks: tuple[str, ...]) -> np.ndarray:  # noqa: D102
        pairs = [block_bounds(problem, b.name) for b in all_blocks(problem) if b.name in blocks]
        lo = np.concatenate([b[0] for b in pairs]) if pairs else np.zeros(0)
        hi = np.concatenate([b[1] for b in pairs]) if pairs else np.zeros(0)
        n_int, _ = self._sizes(problem)
        t_ref = problem.reference.duration
        t = np.linspace(0.0, t_ref, n_int + 1)
        q, dq, _ddq, _ = problem.reference.evaluate(t)
        tm = (np.arange(n_int) + 0.5) * t_ref / n_int
        jm = problem.reference.evaluate(tm)[3]
        limits = [block_limit(problem, b.name) for b in all_blocks(problem)
                  if b.name in blocks and b.aux]
        return np.concatenate([lo, hi, np.hstack([q, dq]).ravel(), jm.ravel(), limits])

    def initial_guess(self, problem: OcpProblem, previous: Any = None) -> np.ndarray:  # noqa: D102
        return self.pack(*self.guess_states(problem, previous))

    def guess_states(self, problem: OcpProblem, previous: Any = None) -> tuple:  # noqa: D102
        n_int, n = self._sizes(problem)
        t_ref = problem.reference.duration
        if previous is not None:
            dur = previous.duration if problem.is_path_mode else t_ref
            t = np.linspace(0.0, dur, n_int + 1)
            tm = (np.arange(n_int) + 0.5) * dur / n_int
            if problem.is_path_mode and isinstance(previous, PathTrajectory):
                x, v, a, _ = previous.cubic.sample(t)
                u = previous.cubic.sample(tm)[3]
                return np.hstack([x, v, a]).T, u.T, dur
            if not problem.is_path_mode:
                x, v, a, _ = previous.sample(t)
                u = previous.sample(tm)[3]
                return np.hstack([x, v, a]).T, u.T, dur
        t = np.linspace(0.0, t_ref, n_int + 1)
        tm = (np.arange(n_int) + 0.5) * t_ref / n_int
        if problem.is_path_mode:
            sd = np.ones(n_int + 1)
            sd[[0, -1]] = 0.0
            return np.vstack([t, sd, np.zeros(n_int + 1)]), np.zeros((1, n_int)), t_ref
        q, dq, ddq, _ = problem.reference.evaluate(t)
        dq[[0, -1]] = 0.0
        ddq[[0, -1]] = 0.0
        u = problem.reference.evaluate(tm)[3]
        return np.hstack([q, dq, ddq]).T, u.T, t_ref

    def trajectory(self, problem: OcpProblem, nodes: np.ndarray, jerk: np.ndarray,
                   duration: float) -> JointTrajectory | PathTrajectory:  # noqa: D102
        cubic = PiecewiseCubic(float(duration), np.asarray(nodes).T.copy(),
                               np.asarray(jerk).T.copy())
        if problem.is_path_mode:
            return PathTrajectory(cubic, problem.reference)
        return JointTrajectory(cubic)



def _affine(expr: ca.MX, w: ca.MX, p: ca.MX) -> tuple[ca.DM, ca.DM, ca.DM] | None:
    """(M_w, M_p, c) with ``expr`` = M_w w + M_p p + c (sparse constants), or None when
    ``expr`` is not affine in ``w`` and ``p``."""
    jac_w, jac_p = ca.jacobian(expr, w), ca.jacobian(expr, p)
    wp = ca.vertcat(w, p)
    if ca.depends_on(jac_w, wp) or ca.depends_on(jac_p, wp):
        return None
    out = ca.Function("affine", [w, p], [jac_w, jac_p, expr])(ca.DM.zeros(w.shape[0]),
                                                              ca.DM.zeros(p.shape[0]))
    return ca.sparsify(out[0]), ca.sparsify(out[1]), out[2]


def _affine_jacobian(built: Built, evs: dict[str, ca.Function], rows: list[tuple],
                     w: ca.MX, p: ca.MX) -> ca.Function | None:
    """The constraint Jacobian of a ``track`` NLP, assembled by hand.

    In ``track`` the interval length is a constant, so the states S at a block's check
    points are affine in the variables and the parameters: vec(S) = M_w w + M_p p + c with
    constant sparse M_w, M_p, c (read off the NLP's own expressions). A block's rows
    g_k = r(S_k, t_k) then have the Jacobian blockdiag(dr/ds(S_k)) M_w: the block-diagonal
    matrix is the mapped Jacobian of ``r`` with its nonzeros laid out block by block (the
    same order, column-major), and one sparse product gives the block's rows. The other
    rows (continuity, boundary and mode constraints) are affine: constant matrices too.
    This graph has a few instructions where CasADi's automatic Jacobian of the whole NLP
    has about a thousand (1.26 ms against 2.50 ms on the benchmark's problem), and its
    sparsity is the exact structural one; a test checks it against the automatic
    Jacobian. None when a part is not affine.
    """
    g_all = built.nlp["g"]
    wp = ca.vertcat(w, p)
    pieces, jacs, start, it = [], [], 0, iter(rows)
    for name, size in built.segments:
        if size == 0:
            continue
        if name in built.blocks:
            block, s, t = next(it)
            form = _affine(ca.vec(s), w, p)
            if form is None or ca.depends_on(t, wp):
                return None
            m_w, m_p, c0 = form
            s_lin = ca.reshape(ca.mtimes(m_w, w) + ca.mtimes(m_p, p) + c0, s.shape[0],
                               s.shape[1])
            t_num = ca.evalf(t)
            n_pts = s.shape[1]
            jac = evs[block].jacobian()
            d_rows = jac.map(n_pts)(s_lin, t_num, ca.MX(jac.size1_in(2), n_pts))[0]
            blocks = ca.diagcat(*([jac.sparsity_out(0)] * n_pts))
            pieces.append(ca.vec(evs[block].map(n_pts)(s_lin, t_num)))
            jacs.append(ca.mtimes(ca.sparsity_cast(d_rows, blocks), m_w))
        else:
            form = _affine(g_all[start: start + size], w, p)
            if form is None:
                return None
            j_w, j_p, c0 = form
            pieces.append(ca.mtimes(j_w, w) + ca.mtimes(j_p, p) + c0)
            jacs.append(j_w)
        start += size
    if not pieces:
        return None
    return ca.Function("nlp_jac_g", [w, p], [ca.vertcat(*pieces), ca.vertcat(*jacs)],
                       ["x", "p"], ["g", "jac_g_x"])
