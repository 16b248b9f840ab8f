"""Solving the OCP: the built-NLP cache, warm starts, screening and refinement rounds.

:func:`solve_ocp` builds (or reuses) the NLP a transcription makes of a problem, solves it
with IPOPT and, until nothing changes, lets the blocks left out by the screening join when a
solution comes near their limits (:mod:`prs3opt.ocp.screening`) and the transcription refine
its check points (:meth:`~prs3opt.ocp.transcriptions.base.Transcription.refine`), each round
warm-started from the last. Every limit value is a parameter of the NLP, so re-planning with
changed limits reuses the built solver and warm starts from the previous solution
(:class:`OcpSolution`).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from prs3opt.exceptions import InfeasiblePlan
from prs3opt.interrupts import call_solver
from prs3opt.ocp.problem import hessian_mode
from prs3opt.ocp.rows import (
    CACHE_SIZE,
    all_blocks,
    block_aux_guess,
    block_points,
    blocks_in_force,
    clear_evaluators,
    grid_states,
)
from prs3opt.ocp.screening import SCREEN_SOLUTION, kept_for_refinement, screened_blocks
from prs3opt.ocp.transcriptions import transcription_for
from prs3opt.progress import phase

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem
    from prs3opt.ocp.trajectories import JointTrajectory, PathTrajectory
    from prs3opt.ocp.transcriptions.base import Built, Transcription

__all__ = ["OcpSolution", "MAX_REFINEMENTS", "ACTIVE_FRACTION", "solve_ocp", "built_nlp",
           "clear_cache", "active_limits"]


@dataclass(frozen=True)
class OcpSolution:
    """The result of one solve.

    Attributes
    ----------
    trajectory : JointTrajectory or PathTrajectory
        The continuous plan.
    duration : float
        Its duration, s.
    objective : float
        The objective's value.
    status : str
        IPOPT's return status.
    iterations : int
        IPOPT's iteration count (summed over the screening rounds).
    solve_time : float
        Wall time of the solve, s (excluding the build; summed over the rounds).
    build_time : float
        Wall time spent building the NLP and the solver for this solve, s (0 when reused).
    warm : bool
        Whether the solve started from an earlier solution's primal and dual values.
    w, lam_g, lam_x : numpy.ndarray
        The primal solution and multipliers (for warm starts).
    key : str
        The structure key of the problem.
    stats : dict
        Selected solver statistics.
    blocks : tuple of str
        The blocks of path constraints in the final NLP.
    screened : dict
        The blocks left out of the NLP (far from their limits) and their smallest relative
        margin on the transcription's points at the solution (see :func:`block_margins`).
    rounds : int
        Number of NLP solves (1 plus one per screening round that added blocks).
    segments : list of (str, int)
        The rows of the final NLP's constraint vector, in order (to carry multipliers over).
    extra : tuple
        Check points that refinement added to the transcription's own (see
        :meth:`Transcription.refine`).
    aux : list of (str, int)
        The blocks' auxiliary variables at the end of ``w``, in order (see
        :func:`aux_layout`; to carry them over).
    parts : tuple of OcpSolution
        A plan assembled from several solves (``time_optimal``'s runs,
        :mod:`prs3opt.schedule`): each run's own solution, in order (to warm start each run
        from its own; None for a run whose plan is the jerk-free profile); empty for a
        single solve.
    """

    trajectory: JointTrajectory | PathTrajectory
    duration: float
    objective: float
    status: str
    iterations: int
    solve_time: float
    build_time: float
    warm: bool
    w: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    key: str
    stats: dict
    blocks: tuple[str, ...] = ()
    screened: dict = field(default_factory=dict)
    rounds: int = 1
    segments: list = field(default_factory=list)
    extra: tuple = ()
    aux: list = field(default_factory=list)
    parts: tuple = ()


_CACHE: OrderedDict[str, Built] = OrderedDict()


def clear_cache() -> None:
    """Forget every built NLP, solver and evaluator."""
    _CACHE.clear()
    clear_evaluators()


def built_nlp(problem: OcpProblem, transcription: Transcription, blocks: tuple[str, ...],
              extra: tuple = ()) -> tuple[Built, float]:
    """The NLP a transcription builds of a problem with the named blocks and the check
    points ``extra``, reused from the cache when the problem's structure key matches.

    Returns
    -------
    tuple of (Built, float)
        The built NLP and the wall time spent building it, s (0 when reused).
    """
    key = (f"{transcription.name}|{hessian_mode(problem)}|{','.join(blocks)}|{problem.key}"
           f"|{extra!r}" if problem.key else "")
    if key and key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key], 0.0
    phase(f"building the NLP ({transcription.name}, {problem.options.intervals} intervals)")
    built = (transcription.build(problem, blocks, extra) if extra
             else transcription.build(problem, blocks))
    if key:
        _CACHE[key] = built
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    return built, built.build_time


def _solver(built: Built, problem: OcpProblem, warm: bool) -> tuple[ca.Function, float]:
    opt = problem.options
    name = f"{'warm' if warm else 'cold'}|{opt.hessian}|{opt.max_iter}|{opt.tolerance}"
    if name in built.solvers:
        return built.solvers[name], 0.0
    start = time.perf_counter()
    hess = hessian_mode(problem)
    ipopt = {
        "print_level": 0, "sb": "yes", "max_iter": opt.max_iter, "tol": opt.tolerance,
        "hessian_approximation": "limited-memory" if hess == "limited-memory" else "exact",
        "mu_strategy": "adaptive",
        # AMD ordering: about twice as fast as MUMPS's automatic choice on these KKT systems
        "mumps_pivot_order": 0,
    }
    if warm:
        ipopt.update({"warm_start_init_point": "yes", "mu_init": 1e-5,
                      "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6,
                      "warm_start_slack_bound_push": 1e-6})
    opts: dict[str, Any] = {"expand": hess == "exact", "print_time": False, "ipopt": ipopt}
    if hess == "gauss-newton":
        opts["hess_lag"] = _objective_hessian(built)
    if hess != "exact" and built.jac_g is not None:
        opts["jac_g"] = built.jac_g
    solver = ca.nlpsol("ocp", "ipopt", built.nlp, opts)
    built.solvers[name] = solver
    return solver, time.perf_counter() - start


def _objective_hessian(built: Built) -> ca.Function:
    """IPOPT's Hessian of the Lagrangian with the constraints' curvature left out.

    sigma_f times the objective's Hessian (a Gauss-Newton-like approximation for the
    least-squares and smoothness objectives here), plus the exact curvature of the few rows
    at the junctions' crossings (:mod:`prs3opt.ocp.transcriptions.junctions`); IPOPT still
    converges to a KKT point, the Hessian only shapes its steps.
    """
    x, p, f, g = (built.nlp[k] for k in ("x", "p", "f", "g"))
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", g.shape[0])
    hess_f = ca.hessian(f, x)[0]
    if not ca.depends_on(hess_f, ca.vertcat(x, p)):
        # a quadratic objective (track): its Hessian is a constant, evaluated once
        hess_f = ca.sparsify(ca.evalf(hess_f))
    hess = lam_f * hess_f
    rows = _junction_rows_index(built)
    if rows.size:
        # the junctions' own rows with their curvature: their crossing fractions appear in
        # no objective term, and without it the KKT matrix is singular along them (from
        # the rows' own expressions: through g, the whole NLP's graph would be in the way)
        hess = hess + ca.hessian(ca.dot(lam_g[rows.tolist()], built.curved), x)[0]
    return ca.Function("hess_lag", [x, p, lam_f, lam_g], [ca.triu(hess)],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])


def _junction_rows_index(built: Built) -> np.ndarray:
    """The indices of the junctions' rows in the NLP's constraint vector."""
    out, start = [], 0
    for name, size in built.segments:
        if name.startswith("junction@"):
            out.extend(range(start, start + size))
        start += size
    return np.asarray(out, dtype=int)


def _map_duals(lam: np.ndarray, old: list[tuple[str, int]], new: Built) -> np.ndarray:
    """Constraint multipliers of an NLP with the segments ``old`` carried over to another
    with more blocks (the new blocks' multipliers start at zero)."""
    pieces, start = {}, 0
    for name, size in old:
        pieces[name] = lam[start: start + size]
        start += size
    return np.concatenate([pieces.get(name, np.zeros(size)) for name, size in new.segments])


def _map_primal(problem: OcpProblem, tr: Transcription, w: np.ndarray,
                lam_x: np.ndarray | None, old: list[tuple[str, int]],
                new: Built) -> tuple[np.ndarray, np.ndarray]:
    """Variables and their bound multipliers of an NLP with the auxiliary layout ``old``
    (:func:`aux_layout`) carried over to ``new``: the trajectory's part as it is, the
    auxiliary variables of blocks in both as they are, those of new blocks started at
    :func:`~prs3opt.ocp.rows.block_aux_guess` on the trajectory, with zero multipliers.

    Parameters
    ----------
    w : numpy.ndarray
        The variables: the trajectory's (:meth:`Transcription.main_size`), then the
        auxiliary ones of ``old``.
    lam_x : numpy.ndarray or None
        Their multipliers (None: zeros).
    """
    w = np.asarray(w, dtype=float).ravel()
    lam = np.zeros_like(w) if lam_x is None else np.asarray(lam_x, dtype=float).ravel()
    n_main = new.n_main  # the same transcription and problem structure as w's
    kept, start = {}, n_main
    for name, size in old:
        kept[name] = (w[start: start + size], lam[start: start + size])
        start += size
    xs, ls = [w[:n_main]], [lam[:n_main]]
    states = None
    for name, size in new.aux:
        if name in kept:
            x_part, l_part = kept[name]
        elif (guess := tr.aux_guess(problem, w, name)) is not None:
            x_part, l_part = guess, np.zeros(size)
        else:
            if states is None:
                states = grid_states(*tr.unpack(problem, w))
            block = next(b for b in all_blocks(problem) if b.name == name)
            s = np.hstack([states[k][0] for k in block_points(problem, block)])
            x_part, l_part = block_aux_guess(problem, name, s), np.zeros(size)
        xs.append(x_part)
        ls.append(l_part)
    return np.concatenate(xs), np.concatenate(ls)


@dataclass
class _Round:
    """One IPOPT solve of the screening loop."""

    res: dict
    stats: dict
    wall: float
    build_time: float


def _solve_once(problem: OcpProblem, built: Built, tr: Transcription, args: dict,
                warm: bool, build_time: float) -> _Round:
    p = tr.parameters(problem, built.blocks)
    lbg, ubg = (np.asarray(b).ravel() for b in built.bounds(p))
    solver, solver_time = _solver(built, problem, warm)
    start = time.perf_counter()
    res = call_solver(solver, p=p, lbg=lbg, ubg=ubg, **args)
    wall = time.perf_counter() - start
    st = solver.stats()
    stats = {"return_status": st.get("return_status", ""), "iter_count": st.get("iter_count", -1),
             "success": bool(st.get("success", False)), "t_wall_total": wall,
             "unified_return_status": st.get("unified_return_status", "")}
    return _Round(res, stats, wall, build_time + solver_time)


#: Most rounds of check-point refinement after a solve (see :meth:`Transcription.refine`).
#: time_optimal rides its limits over whole stretches of the path; each round removes the
#: bulges it finds and the next solution bulges a little elsewhere: the runs of the shipped
#: exercises need 0 to 8 rounds (docs/performance.md).
MAX_REFINEMENTS = 12


def solve_ocp(problem: OcpProblem, *, warm_start: OcpSolution | None = None,
              transcription: Transcription | None = None, guess: Any = None) -> OcpSolution:
    """Solve the OCP of a problem with IPOPT.

    Blocks of path constraints far from their limits at the initial guess are left out of
    the NLP (``ocp.screening``, not in ``time_optimal``); after the solve every block left
    out is evaluated on the transcription's points, and any within
    :data:`SCREEN_SOLUTION` of a bound joins the NLP, which is solved again from the
    solution. So the result satisfies the KKT conditions of the full problem: the blocks
    left out hold strictly, with zero multipliers.

    Parameters
    ----------
    problem : OcpProblem
        The problem (run :func:`check_feasibility` first for clear diagnostics).
    warm_start : OcpSolution, optional
        An earlier solution: its primal and dual values (and its blocks) start the solve
        when the structure is the same, else its trajectory is interpolated onto the new
        grid.
    transcription : Transcription, optional
        Default: the one the options ask for (:func:`transcription_for`).
    guess : PathTrajectory or JointTrajectory, optional
        A trajectory to start from when ``warm_start`` is not of the same structure (for
        ``time_optimal``'s runs, a constant pace with the jerk-free optimum's duration,
        :mod:`prs3opt.schedule`); interpolated onto the NLP's grid.

    Returns
    -------
    OcpSolution

    Raises
    ------
    InfeasiblePlan
        When IPOPT does not converge (``limit="solver"``, details carry status and stats).
    """
    tr = transcription or transcription_for(problem)
    same = warm_start is not None and warm_start.key == problem.key and bool(problem.key)
    extra: tuple = ()
    if same:
        w0 = warm_start.w
        # the earlier plan's blocks and check points (to reuse its solver and
        # multipliers), and any block it brings near a (changed) limit
        near = tr.margins(problem, w0, blocks_in_force(problem))
        blocks = tuple(n for n in blocks_in_force(problem)
                       if n in warm_start.blocks or near[n] < SCREEN_SOLUTION)
        extra = warm_start.extra
    else:
        prev = warm_start.trajectory if warm_start else guess
        w0 = tr.initial_guess(problem, prev)
        blocks = screened_blocks(problem, tr.guess_states(problem, prev))
    built, build_time = built_nlp(problem, tr, blocks, extra)
    if same:
        lam_g = (warm_start.lam_g if built.segments == warm_start.segments
                 else _map_duals(warm_start.lam_g, warm_start.segments, built))
        x0, lam_x0 = _map_primal(problem, tr, warm_start.w, warm_start.lam_x,
                                 warm_start.aux, built)
        args: dict[str, Any] = {"x0": x0, "lam_g0": lam_g, "lam_x0": lam_x0}
        warm = True
    else:
        args = {"x0": _map_primal(problem, tr, w0, None, [], built)[0]}
        warm = False
    rounds: list[_Round] = []
    started_warm = warm
    refinements = 0
    while True:
        phase(f"solving with IPOPT (round {len(rounds) + 1})")
        rounds.append(_solve_once(problem, built, tr, args, warm, build_time))
        last = rounds[-1]
        if not last.stats["success"]:
            _raise_solver(rounds, problem, tr, built)
        w = np.asarray(last.res["x"]).ravel()
        left_out = tuple(n for n in blocks_in_force(problem) if n not in built.blocks)
        margins = tr.margins(problem, w, left_out)
        joining = tuple(n for n in left_out if margins[n] < SCREEN_SOLUTION)
        extra = built.extra
        if not joining and refinements < MAX_REFINEMENTS:
            extra = tr.refine(problem, w, built)
            refinements += extra != built.extra
        if not joining and extra == built.extra:
            break
        kept = kept_for_refinement(problem, tr, w, built) if extra != built.extra \
            else built.blocks
        new, build_time = built_nlp(problem, tr, tuple(n for n in blocks_in_force(problem)
                                                    if n in kept or n in joining), extra)
        x0, lam_x0 = _map_primal(problem, tr, w, np.asarray(last.res["lam_x"]).ravel(),
                                 built.aux, new)
        args = {"x0": x0, "lam_x0": lam_x0,
                "lam_g0": _map_duals(np.asarray(last.res["lam_g"]).ravel(), built.segments,
                                     new)}
        built, warm = new, True
    stats = dict(last.stats)
    stats["rounds"] = len(rounds)
    stats["transcription"] = tr.name
    stats["refinements"] = refinements
    trajectory = tr.solution_trajectory(problem, w)
    return OcpSolution(
        trajectory=trajectory,
        duration=float(trajectory.duration), objective=float(last.res["f"]),
        status=stats["return_status"],
        iterations=sum(int(r.stats["iter_count"]) for r in rounds),
        solve_time=sum(r.wall for r in rounds),
        build_time=sum(r.build_time for r in rounds), warm=started_warm,
        w=w, lam_g=np.asarray(last.res["lam_g"]).ravel(),
        lam_x=np.asarray(last.res["lam_x"]).ravel(), key=problem.key, stats=stats,
        blocks=built.blocks, screened=margins, rounds=len(rounds),
        segments=list(built.segments), extra=built.extra, aux=list(built.aux),
    )


#: A block of rows is named active at IPOPT's last iterate within this fraction of its
#: scale from a bound (the relative margin of :func:`prs3opt.ocp.screening.block_margins`).
ACTIVE_FRACTION = 0.01


def active_limits(problem: OcpProblem, tr: Transcription, built: Built,
                  w: np.ndarray) -> dict[str, float]:
    """The limits active (within :data:`ACTIVE_FRACTION` of a bound, or beyond it) at an
    iterate ``w``, by block name, with their relative margins; ``max_stretch`` (margin 0)
    when a ``shaped`` plan's duration is at its longest."""
    out: dict[str, float] = {}
    try:
        margins = tr.margins(problem, w, built.blocks)
        duration = float(tr.unpack(problem, w)[2])
    except (RuntimeError, ValueError, IndexError, KeyError):  # the failure's own error wins
        return out
    out.update({k: float(m) for k, m in margins.items() if not m >= ACTIVE_FRACTION})
    longest = problem.options.max_stretch * problem.reference.duration
    if problem.mode == "shaped" and duration >= (1 - ACTIVE_FRACTION) * longest:
        out["max_stretch"] = float((longest - duration) / longest)
    return dict(sorted(out.items(), key=lambda kv: kv[1]))


def _raise_solver(rounds: list[_Round], problem: OcpProblem, tr: Transcription,
                  built: Built) -> None:
    stats = rounds[-1].stats
    wall = sum(r.wall for r in rounds)
    active = active_limits(problem, tr, built, np.asarray(rounds[-1].res["x"]).ravel())
    named = (f"; limits active at its last iterate: {', '.join(active)}" if active else
             "; no limit was active at its last iterate")
    raise InfeasiblePlan(
        f"the optimiser found no plan within the limits: IPOPT returned"
        f" {stats['return_status']!r} after {stats['iter_count']} iterations"
        f" ({wall:.3g} s){named}; relax a limit or lengthen the exercise",
        limit="solver", details={"status": stats["return_status"], "stats": stats,
                                 "active": active},
        suggestions=[],
    )
