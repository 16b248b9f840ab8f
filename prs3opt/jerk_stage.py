"""The jerk-limited time-optimal motion of one run, on a fixed grid of its path.

With a slider jerk limit the time-optimal motion along a path is no longer a profile of
(d sigma/dt)^2 alone (the reachability stage, :mod:`prs3opt.reachability`): the jerk needs
the path parameter's third derivative. This stage keeps the path grid of the reachability
stage (uniform in the reference time sigma on every smooth piece, at most ``step`` s) and
lets *time* be the unknown: on grid interval k, sigma(t) is a cubic of constant jerk
``j_k`` and duration ``h_k``, with d sigma/dt = V and d2 sigma/dt2 = A at the grid points.
The plan is then exactly a :class:`~prs3opt.ocp.trajectories.PiecewiseCubic` (the form of
every plan here), and the NLP is

    minimise    sum_k h_k
    subject to  A_{k+1} = A_k + j_k h_k,
                V_{k+1} = V_k + A_k h_k + j_k h_k^2 / 2,
                sigma_{k+1} - sigma_k = V_k h_k + A_k h_k^2 / 2 + j_k h_k^3 / 6,
                V_k >= 0, h_k > 0,

and every limit that does not depend on the pose alone at the grid points, at the time
midpoint of every interval (with the path's coefficients at the interval's sigma midpoint)
and, for the jerk, at both ends of every interval with the interval's own j_k: along the
path (Verscheure et al. 2009; :func:`prs3opt.ocp.path_coefficients`) the forces are
``m A + c V^2 + d V + g`` (the patient's load and ankle damping included), the slider
acceleration ``v A + a V^2`` and jerk ``v j + b V A + a' V^3``; the slider velocity
``|v| V`` and the platform speed ``|W| V`` are a cap on V (a bound of the variable at the
grid points, one row at each midpoint). Where the path's q'' jumps between two pieces the plan
crosses at rest (V = A = 0), as at the ends of a run next to a hold.

Because the grid is fixed in sigma, the path's coefficients are numbers (computed once,
vectorised), the NLP's rows are polynomials in few variables per interval, and its result
does not depend on the OCP's options (intervals, Hessian, screening): the same exercise
gives the same plan. The constraints are imposed on the grid's points; the plan is verified
densely like every plan (:func:`prs3opt.plan.solve_within_limits`), whose back-off rounds
tighten a bound the plan passes between the points and re-solve from the last solution.

Derivatives are assembled from one interval's: the stage function and its exact Jacobian
and Hessian (CasADi SX, 6 variables) are mapped over the intervals and scattered into the
NLP's sparse matrices, so that building the NLP does not grow with the grid beyond the
scatter, and the built solver is kept (per grid size and set of limits) for the back-off
rounds and later plans: the path's coefficients are the NLP's parameters.

References: D. Verscheure et al., "Time-optimal path tracking for robots: a convex
optimization approach", IEEE TAC 54(10), 2009; F. Debrouwere et al., "Time-optimal path
following for robots with convex-concave constraints using sequential convex programming",
IEEE TRO 29(6), 2013 (the jerk-limited problem on a path grid).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from prs3opt.ocp import OcpProblem, backed_off_bounds, path_coefficients
from prs3opt.ocp.trajectories import PiecewiseCubic
from prs3opt.ocp.transcriptions.junctions import jumps
from prs3opt.reachability import Stretch

__all__ = ["JerkRun", "jerk_run", "families", "clear_solvers", "JERK_STEP", "JERK_SCALE",
           "TOLERANCE", "MAX_ITER", "MU_INIT", "GRADING", "ZONE", "MIN_INTERVALS", "path_grid",
           "stage_functions", "build_solver", "STAGE_PARAMETERS", "SCALED"]

#: Mean grid step along the path, s of reference time (the grid crowds its points next to
#: the stops, :func:`path_grid`). Halving it shortens the shipped exercises' runs by 0.08 %
#: to 0.2 % (docs/performance.md) at twice the cost.
JERK_STEP = 0.02
#: How much of the grid follows the crowding map (:func:`_graded`; the rest is uniform):
#: a grid uniform in sigma has its longest intervals, in time, where a stop is left or
#: reached and the jerk binds (paper_eq24 at 20 ms: 1.5994 s uniform, 1.5837 s graded;
#: 1.5824 s at 10 ms).
GRADING = 0.95
#: Fewest intervals of a run (a short motion's grid would be coarse in time: the Z ramp of
#: tests/test_nominal_limits.py, 0.6 s of reference, passes its jerk bound by 0.5 % between
#: the check points at 30 intervals).
MIN_INTERVALS = 100
#: The part of a segment (of its uniform parameter) next to a stop where the grid crowds.
ZONE = 0.1
#: Scale of sigma's jerk in the NLP's variables, 1/s^2 (its variable is j / JERK_SCALE).
JERK_SCALE = 1e3
#: IPOPT's tolerance.
TOLERANCE = 1e-9
#: IPOPT's first barrier parameter (cold starts): 0.01 halves the iterations of IPOPT's
#: default 0.1 on the shipped exercises (docs/performance.md).
MU_INIT = 0.01
_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: IPOPT's iteration limit.
MAX_ITER = 3000
#: Rows of one interval: its three dynamics rows, then per family the points it is imposed
#: at (L: the interval's start, M: its time midpoint, R: its end).
_POINTS = {"force": "LM", "acceleration": "LM", "cap": "M", "jerk": "LMR"}
#: The check points' fractions of an interval's duration (the path's coefficients there
#: at the same fraction of its sigma).
_FRACTIONS = {"L": 0.0, "M": 0.5, "R": 1.0}
_FRACTION_INDEX = {name: i for i, name in enumerate(_FRACTIONS)}
_LAST = len(_FRACTIONS) - 1
#: The families whose rows are divided by a scale (their bound), in the parameters' order.
SCALED = ("force", "acceleration", "cap", "jerk")
#: Parameters of one interval: 25 coefficients at each check point, its length and the
#: families' scales.
STAGE_PARAMETERS = 25 * len(_FRACTIONS) + 1 + len(SCALED)
_INSIDE = 1e-9
_REST = 1e-6
_H_MIN, _H_MAX = 1e-6, 1e4
#: Largest d sigma/dt the stage allows (10^3 times the reference's pace).
_V_MAX = 1e3
#: The built solvers, by (intervals, families, warm).
_SOLVERS: dict[tuple, ca.Function] = {}
#: The last solves' inputs and results, by their inputs' digest (a run repeated in an
#: exercise or a session is the same NLP with the same inputs, up to round-off).
_RESULTS: dict[str, tuple] = {}
_KEEP = 32


@dataclass(frozen=True)
class JerkRun:
    """One run's jerk-limited plan.

    Attributes
    ----------
    cubic : PiecewiseCubic
        sigma(t) in the run's own sigma (from 0) and time (from 0), s.
    status : str
        IPOPT's return status.
    iterations : int
        IPOPT's iterations.
    build_time, solve_time : float
        Wall times, s.
    w, lam_g, lam_x : numpy.ndarray
        The NLP's solution and multipliers (to warm start a re-solve of the same grid).
    key : str
        What the NLP depends on (grid and families; the bounds are not part of it).
    """

    cubic: PiecewiseCubic
    status: str
    iterations: int
    build_time: float
    solve_time: float
    w: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    key: str

    @property
    def success(self) -> bool:
        """IPOPT converged."""
        return self.status in _SUCCESS


def clear_solvers() -> None:
    """Forget the built solvers and the kept results."""
    _SOLVERS.clear()
    _RESULTS.clear()


# ====================================================================== limits
def _limits(problem: OcpProblem) -> dict[str, Any]:
    """The bounds the stage imposes (backed off as the OCP's), by family; inf where dropped."""
    b = backed_off_bounds(problem)
    return {"force_lo": np.asarray(b.get("force_min", (-np.inf,) * 3), dtype=float),
            "force_hi": np.asarray(b.get("force_max", (np.inf,) * 3), dtype=float),
            "velocity": float(b.get("slider_velocity", np.inf)),
            "acceleration": float(b.get("slider_acceleration", np.inf)),
            "jerk": float(b.get("slider_jerk", np.inf)),
            "speed": float(b.get("platform_speed", np.inf))}


def families(problem: OcpProblem) -> tuple[str, ...]:
    """The limit families in force for the stage, in the NLP's row order."""
    lim = _limits(problem)
    out = []
    if np.isfinite(lim["force_lo"]).any() or np.isfinite(lim["force_hi"]).any():
        out.append("force")
    if np.isfinite(lim["acceleration"]):
        out.append("acceleration")
    if np.isfinite(lim["velocity"]) or np.isfinite(lim["speed"]):
        out.append("cap")
    if np.isfinite(lim["jerk"]):
        out.append("jerk")
    return tuple(out)


def _caps(lim: dict[str, Any], k: np.ndarray) -> np.ndarray:
    """The greatest d sigma/dt the slider velocity and platform speed allow at points with
    coefficients ``k`` (m, 25): min(v_max / max |v|, w_max / |W|), at most :data:`_V_MAX`
    (where neither binds, or the path stands still)."""
    cap = np.full(k.shape[0], np.inf)
    with np.errstate(divide="ignore"):
        if np.isfinite(lim["velocity"]):
            cap = np.minimum(cap, lim["velocity"] / np.abs(k[:, 12:15]).max(axis=1))
        if np.isfinite(lim["speed"]):
            cap = np.minimum(cap, lim["speed"] / np.sqrt(k[:, 24]))
    return np.minimum(cap, _V_MAX)


def _row_bounds(lim: dict[str, Any], fams: tuple[str, ...], points: str | None = None,
                scales: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of one interval's rows (or of the last point's, ``points="L"``
    for the families imposed at points)."""
    lo = [np.zeros(3)] if points is None else [np.zeros(0)]
    hi = [np.zeros(3)] if points is None else [np.zeros(0)]
    for f in fams:
        where = _POINTS[f] if points is None else ("" if f in ("jerk", "cap") else points)
        for _ in where:
            if f == "force":
                lo.append(lim["force_lo"])
                hi.append(lim["force_hi"])
            elif f == "cap":  # per interval: set by the caller
                lo.append(np.array([-np.inf]))
                hi.append(np.array([np.inf]))
            else:
                lo.append(np.full(3, -lim[f]))
                hi.append(np.full(3, lim[f]))
            if scales is not None:
                lo[-1] = lo[-1] / scales[SCALED.index(f)]
                hi[-1] = hi[-1] / scales[SCALED.index(f)]
    return np.concatenate(lo), np.concatenate(hi)


# ====================================================================== the NLP
def _family_rows(f: str, k: ca.SX, v: ca.SX, a: ca.SX, j: ca.SX) -> ca.SX:
    """One family's rows at a point with coefficients ``k`` (25,), d sigma/dt ``v``,
    d2 sigma/dt2 ``a`` and sigma's jerk ``j``."""
    if f == "force":
        return k[0:3] * a + k[3:6] * v**2 + k[6:9] * v + k[9:12]
    if f == "acceleration":
        return k[12:15] * a + k[15:18] * v**2
    if f == "cap":
        return v
    return k[12:15] * j + k[18:21] * v * a + k[21:24] * v**3


def stage_functions(fams: tuple[str, ...]) -> tuple[ca.Function, ca.Function]:
    """One interval's rows g(z, p) and the last grid point's rows, as SX Functions.

    z = (V_k, A_k, eta_k, zeta_k, V_{k+1}, A_{k+1}) with h = eta ds and j = zeta
    JERK_SCALE; p = (the path's coefficients at the check points, :data:`_FRACTIONS`, 25
    each, and ds)."""
    z = ca.SX.sym("z", 6)
    p = ca.SX.sym("p", STAGE_PARAMETERS)
    v0, a0, eta, zeta, v1, a1 = (z[i] for i in range(6))
    ds = p[STAGE_PARAMETERS - 1 - len(SCALED)]
    h, j = eta * ds, zeta * JERK_SCALE
    rows = [(a1 - a0 - j * h), (v1 - v0 - a0 * h - j * h**2 / 2),
            (v0 * h + a0 * h**2 / 2 + j * h**3 / 6) / ds - 1.0]
    state = {}
    for i, (name, frac) in enumerate(_FRACTIONS.items()):
        t = frac * h
        state[name] = (p[25 * i: 25 * i + 25], v0 + a0 * t + j * t**2 / 2, a0 + j * t)
    state["L"], state["R"] = (p[0:25], v0, a0), (p[25 * _LAST: 25 * _LAST + 25], v1, a1)
    scale = dict(zip(SCALED, (p[STAGE_PARAMETERS - len(SCALED) + i] for i in range(len(SCALED))),
                     strict=True))
    for f in fams:
        for where in _POINTS[f]:
            k, v, a = state[where]
            rows.append(_family_rows(f, k, v, a, j) / scale[f])
    stage = ca.Function("jerk_stage", [z, p], [ca.vertcat(*rows)])
    zl, kl = ca.SX.sym("zl", 2), ca.SX.sym("kl", 25 + len(SCALED))
    sl = dict(zip(SCALED, (kl[25 + i] for i in range(len(SCALED))), strict=True))
    last = [_family_rows(f, kl, zl[0], zl[1], 0) / sl[f] for f in fams
            if f not in ("jerk", "cap")]
    end = ca.Function("jerk_last", [zl, kl], [ca.vertcat(*last) if last else ca.SX(0, 1)])
    return stage, end


def _scatter(blocks: ca.MX, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]
             ) -> ca.MX:
    """A sparse MX of ``shape`` whose entries are ``blocks``' (the triplets' values, summed
    where two triplets land on one entry)."""
    sp, mapping = ca.Sparsity.triplet(shape[0], shape[1], rows.tolist(), cols.tolist(), True)
    mapping = np.asarray(mapping, dtype=int)
    gather = ca.DM(ca.Sparsity.triplet(sp.nnz(), rows.size, mapping.tolist(),
                                       list(range(rows.size))), 1.0)
    return ca.MX(sp, ca.mtimes(gather, blocks))


def _nonzeros(m: ca.MX) -> ca.MX:
    """The structural nonzeros of ``m`` as a column, in column-major order."""
    return m.nz[:] if m.nnz() else ca.MX(0, 1)


def _block_triplets(sp: ca.Sparsity, n: int, row_step: int, col_step: int, row_end: int,
                    col_end: int, sp_end: ca.Sparsity) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the nonzeros of n blocks of sparsity ``sp`` placed at
    (k row_step, k col_step), k = 0..n-1, in the column-major order of the blocks side by
    side, then of one block ``sp_end`` at (row_end, col_end)."""
    r, c = (np.asarray(v, dtype=int) for v in sp.get_triplet())
    re, ce = (np.asarray(v, dtype=int) for v in sp_end.get_triplet())
    k = np.repeat(np.arange(n), r.size)
    return (np.concatenate([k * row_step + np.tile(r, n), row_end + re]),
            np.concatenate([k * col_step + np.tile(c, n), col_end + ce]))


def build_solver(n: int, fams: tuple[str, ...], warm: bool) -> ca.Function:
    """The IPOPT solver of a run of ``n`` intervals with the families ``fams``."""
    stage, end = stage_functions(fams)
    r = stage.size1_out(0)
    rl = end.size1_out(0)
    nx = 4 * n + 2
    x = ca.MX.sym("x", nx)
    par = ca.MX.sym("p", STAGE_PARAMETERS * n + 25 + len(SCALED))
    idx = (4 * np.arange(n)[None, :] + np.arange(6)[:, None]).ravel(order="F")
    zs = ca.reshape(x[idx.tolist()], 6, n)
    ps = ca.reshape(par[:STAGE_PARAMETERS * n], STAGE_PARAMETERS, n)
    zl, pl = x[nx - 2:], par[STAGE_PARAMETERS * n:]
    g = ca.vertcat(ca.vec(stage.map(n)(zs, ps)), end(zl, pl))
    zz, pp = stage.sx_in(0), stage.sx_in(1)
    zle, ple = end.sx_in(0), end.sx_in(1)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n * r + rl)
    lz, ll = ca.SX.sym("lam", r), ca.SX.sym("lam", rl)
    # Jacobian: one interval's (r x 6, its own sparsity) mapped, scattered at rows k r + i
    # and columns 4 k + c; the last point's (rl x 2) at the last rows and columns
    jac = ca.Function("jerk_stage_jac", [zz, pp], [ca.jacobian(stage(zz, pp), zz)])
    jac_end = ca.Function("jerk_last_jac", [zle, ple], [ca.jacobian(end(zle, ple), zle)])
    j_rows, j_cols = _block_triplets(jac.sparsity_out(0), n, r, 4, n * r, nx - 2,
                                     jac_end.sparsity_out(0))
    j_vals = ca.vertcat(_nonzeros(jac.map(n)(zs, ps)), _nonzeros(jac_end(zl, pl)))
    jac_g = _scatter(j_vals, j_rows, j_cols, (n * r + rl, nx))
    # Hessian of the Lagrangian (the objective is linear): each interval's upper triangle,
    # weighted by its multipliers; blocks overlap at the grid points (summed)
    hes = ca.Function("jerk_stage_hess", [zz, pp, lz],
                      [ca.triu(ca.hessian(ca.dot(lz, stage(zz, pp)), zz)[0])])
    hes_end = ca.Function("jerk_last_hess", [zle, ple, ll],
                          [ca.triu(ca.hessian(ca.dot(ll, end(zle, ple)), zle)[0])])
    h_rows, h_cols = _block_triplets(hes.sparsity_out(0), n, 4, 4, nx - 2, nx - 2,
                                     hes_end.sparsity_out(0))
    lams = ca.reshape(lam_g[:n * r], r, n)
    h_vals = ca.vertcat(_nonzeros(hes.map(n)(zs, ps, lams)),
                        _nonzeros(hes_end(zl, pl, lam_g[n * r:])))
    hess = _scatter(h_vals, h_rows, h_cols, (nx, nx))
    nlp = {"x": x, "p": par, "f": 0, "g": g}
    ds_of = par[STAGE_PARAMETERS - 1 - len(SCALED):STAGE_PARAMETERS * n:STAGE_PARAMETERS]
    nlp["f"] = ca.dot(x[2:4 * n:4], ds_of)
    opts: dict[str, Any] = {
        "print_time": False,
        "jac_g": ca.Function("nlp_jac_g", [x, par], [g, jac_g], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function("nlp_hess_l", [x, par, lam_f, lam_g], [hess],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        "ipopt": {"print_level": 0, "sb": "yes", "tol": TOLERANCE, "max_iter": MAX_ITER,
                  "mu_init": MU_INIT,
                  "mumps_pivot_order": 0, "mumps_permuting_scaling": 0, "mumps_scaling": 0}}
    if warm:
        opts["ipopt"].update({"warm_start_init_point": "yes", "mu_init": 1e-6,
                              "warm_start_bound_push": 1e-9, "warm_start_mult_bound_push": 1e-9,
                              "warm_start_slack_bound_push": 1e-9})
    return ca.nlpsol("jerk_run", "ipopt", nlp, opts)


def _solver(n: int, fams: tuple[str, ...], warm: bool) -> tuple[ca.Function, float]:
    key = (n, fams, warm)
    if key in _SOLVERS:
        return _SOLVERS[key], 0.0
    start = time.perf_counter()
    _SOLVERS[key] = build_solver(n, fams, warm)
    return _SOLVERS[key], time.perf_counter() - start


# ====================================================================== the run
def _cuts(problem: OcpProblem, run: Stretch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The run's ends and piece joints (sigma, s), and which of them are stops (V = A = 0:
    a run's end unless the path's q' and q'' vanish there, a joint where q'' jumps)."""
    joints = np.array([b for (_a, b) in run.pieces[:-1]])
    stop_joint = jumps(problem.reference, joints)[0] if joints.size else np.zeros(0, bool)
    eps = _INSIDE * problem.reference.duration
    _q, q1, q2, _q3 = problem.reference.evaluate(np.array([run.start + eps, run.end - eps]))
    rest = (np.abs(q1).max(axis=1) <= _REST) & (np.abs(q2).max(axis=1) <= _REST)
    at = np.concatenate([[run.start], joints, [run.end]])
    stop = np.concatenate([[not rest[0]], stop_joint, [not rest[1]]])
    return at, stop, np.concatenate([[True], np.zeros(joints.size, bool), [True]])


def _crowded(u: np.ndarray, first: bool, last: bool) -> np.ndarray:
    """A map of [0, 1] onto itself, C1, that is a u^3 within :data:`ZONE` of the ends that
    are stops and linear between."""
    z = ZONE
    if first and last:
        a = 1.0 / (z**2 * (3 - 4 * z))
        mid = a * z**3 + 3 * a * z**2 * (u - z)
        return np.where(u < z, a * u**3, np.where(u > 1 - z, 1 - a * (1 - u) ** 3, mid))
    if first:
        a = 1.0 / (z**2 * (3 - 2 * z))
        return np.where(u < z, a * u**3, a * z**3 + 3 * a * z**2 * (u - z))
    if last:
        return 1 - _crowded(1 - u, True, False)
    return u


def _graded(u: np.ndarray, first: bool, last: bool) -> np.ndarray:
    """The grid's map of a uniform u in [0, 1]: :data:`GRADING` of :func:`_crowded`, the
    rest uniform (so that the first step next to a stop is not vanishingly small)."""
    return (1 - GRADING) * u + GRADING * _crowded(u, first, last)


def path_grid(problem: OcpProblem, run: Stretch, step: float,
              duration: Callable[[float, float], float]
              ) -> tuple[np.ndarray, np.ndarray]:
    """The stage's grid on a run: sigma (n + 1,), s, and where the plan is at rest (n + 1,).

    Between two consecutive stops or run ends (a *segment*) the grid points are at
    sigma = a + L p(u), u uniform, p crowding them as u^3 at the ends that are stops
    (:func:`_graded`), so that they crowd where a stop is left or reached (sigma ~ t^3 there: a
    grid uniform in sigma has its longest intervals, in time, exactly where the jerk binds);
    the joints of the pieces inside a segment are grid points too. The run has about
    ``(run.end - run.start) / step`` intervals (at least :data:`MIN_INTERVALS`), shared by
    the segments in proportion to their start's durations, at least 4 each."""
    at, stop, end = _cuts(problem, run)
    cut = stop | end
    ends = at[cut]
    spans = np.array([float(duration(x, y)) for x, y in zip(ends[:-1], ends[1:], strict=True)])
    total = max(int(np.ceil((run.end - run.start) / step - 1e-9)), MIN_INTERVALS,
                4 * spans.size)
    counts = np.maximum(4, np.round(total * spans / spans.sum()).astype(int))
    halt = stop[cut]
    parts = []
    for i, (x, y, m) in enumerate(zip(ends[:-1], ends[1:], counts, strict=True)):
        parts.append(x + (y - x) * _graded(np.linspace(0.0, 1.0, m + 1), halt[i], halt[i + 1]))
    sigma = np.unique(np.concatenate(parts))
    inner = at[~cut]
    if inner.size:
        # a joint inside a segment replaces the grid point nearest to it
        near = np.clip(np.searchsorted(sigma, inner), 1, sigma.size - 1)
        near = np.where(inner - sigma[near - 1] < sigma[near] - inner, near - 1, near)
        near = np.clip(near, 1, sigma.size - 2)
        sigma[near] = inner
        sigma = np.unique(sigma)
    at_stop = np.isin(sigma, at[stop])
    return sigma, at_stop


def _coefficients(problem: OcpProblem, sigma: np.ndarray) -> np.ndarray:
    """The path's coefficients (points, n, 25) at every interval's check points,
    each on the interval's own piece (one vectorised evaluation)."""
    eps = _INSIDE * problem.reference.duration
    ds = np.diff(sigma)
    at = [sigma[:-1] + np.clip(f * ds, eps, ds - eps) for f in _FRACTIONS.values()]
    k = path_coefficients(problem, np.concatenate(at))
    return k.reshape(len(_FRACTIONS), ds.size, k.shape[1])


def _scales(lim: dict[str, Any]) -> np.ndarray:
    """Each scaled family's scale (:data:`SCALED`): its largest finite bound, in its
    units (the rows divided by it are of order one at the bound), 1 where it has none."""
    force = np.abs(np.concatenate([lim["force_lo"], lim["force_hi"]]))
    out = [force[np.isfinite(force)].max(initial=0.0), lim["acceleration"], 1.0, lim["jerk"]]
    return np.array([x if np.isfinite(x) and x > 0 else 1.0 for x in out])


def _parameters(k: np.ndarray, sigma: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """The NLP's parameters: per interval its coefficients at the check points, its length
    and the scales; then the last point's coefficients and the scales."""
    n = sigma.size - 1
    stage = np.hstack([*k, np.diff(sigma)[:, None], np.tile(scales, (n, 1))])
    return np.concatenate([stage.ravel(), k[_LAST, -1], scales])


def _row_offset(fams: tuple[str, ...], family: str) -> int:
    """Where ``family``'s first row is among one interval's rows."""
    width = {"force": 3, "acceleration": 3, "cap": 1, "jerk": 3}
    start = 3
    for f in fams:
        if f == family:
            return start
        start += width[f] * len(_POINTS[f])
    raise KeyError(family)


def _start(sigma: np.ndarray, stop: np.ndarray, duration: Callable[[float, float], float]
           ) -> np.ndarray:
    """A start consistent with the dynamics: between consecutive stops (and the run's ends)
    sigma follows a quintic smoothstep (at rest at both ends) over ``duration(a, b)`` s."""
    n = sigma.size - 1
    cuts = np.unique(np.concatenate([[0, n], np.flatnonzero(stop)]))
    v, a, t = np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1)
    clock = 0.0
    for i0, i1 in zip(cuts[:-1], cuts[1:], strict=True):
        length = sigma[i1] - sigma[i0]
        span = float(duration(sigma[i0], sigma[i1]))
        x = (sigma[i0:i1 + 1] - sigma[i0]) / length
        u = _smoothstep_inverse(x)
        v[i0:i1 + 1] = length / span * 30 * u**2 * (1 - u) ** 2
        a[i0:i1 + 1] = length / span**2 * 60 * u * (1 - u) * (1 - 2 * u)
        t[i0:i1 + 1] = clock + u * span
        clock += span
    h = np.diff(t)
    w = np.zeros((n + 1, 4))
    w[:, 0], w[:, 1] = v, a
    w[:n, 2] = h / np.diff(sigma)
    w[:n, 3] = np.diff(a) / h / JERK_SCALE
    return w.ravel()[:4 * n + 2]


def _smoothstep_inverse(x: np.ndarray) -> np.ndarray:
    """u in [0, 1] with 10 u^3 - 15 u^4 + 6 u^5 = x (bisection, vectorised; the
    polynomial is increasing on [0, 1])."""
    lo, hi = np.zeros_like(x), np.ones_like(x)
    for _ in range(55):
        mid = 0.5 * (lo + hi)
        below = mid**3 * (10 - 15 * mid + 6 * mid**2) < x
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def jerk_run(problem: OcpProblem, run: Stretch, duration: Callable[[float, float], float],
             *, step: float = JERK_STEP, warm: JerkRun | None = None) -> JerkRun:
    """The jerk-limited time-optimal plan of one run (see the module's docstring).

    Parameters
    ----------
    problem : OcpProblem
        A path-mode problem whose load does not depend on time (its back-off applies).
    run : Stretch
        The run (a stretch of moving pieces between holds).
    duration : callable
        ``duration(sigma_a, sigma_b)``: the start's duration, s, between two points of the
        run where it is at rest (the jerk-free optimum's, slowed).
    step : float
        Largest grid step, s of reference time.
    warm : JerkRun, optional
        An earlier solution of the same grid (its :attr:`~JerkRun.key`) to start from.

    Returns
    -------
    JerkRun
        Its status says whether IPOPT converged; the plan is checked densely by the caller.
    """
    sigma, stop = path_grid(problem, run, step, duration)
    n = sigma.size - 1
    fams = families(problem)
    key = f"{problem.key}|jerk[{run.start!r},{run.end!r}]|step={step!r}|{fams}"
    use_warm = (warm is not None and warm.key == key and bool(problem.key)
                and warm.w.size == 4 * n + 2)
    solver, build = _solver(n, fams, use_warm)
    start = time.perf_counter()
    lim = _limits(problem)
    k = _coefficients(problem, sigma)
    scales = _scales(lim)
    lbg, ubg, lbx, ubx = _bounds_of(lim, fams, k, stop, scales)
    args: dict[str, Any] = {"p": _parameters(k, sigma, scales), "lbg": lbg, "ubg": ubg,
                            "lbx": lbx, "ubx": ubx}
    if use_warm:
        args.update(x0=warm.w, lam_g0=warm.lam_g, lam_x0=warm.lam_x)
    else:
        args["x0"] = _start(sigma, stop, duration)
    w, lam_g, lam_x, status, iterations = _solve(solver, n, fams, args)
    return JerkRun(_cubic(w, sigma), status, iterations, build, time.perf_counter() - start,
                   w, lam_g, lam_x, key)


def _solve(solver: ca.Function, n: int, fams: tuple[str, ...], args: dict[str, Any]
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, str, int]:
    """IPOPT's solution, multipliers, status and iterations. The same NLP with the same
    inputs (a repetition of a run) gives the kept result; one whose parameters and bounds
    differ from a kept one's by round-off only (a repetition at other reference times) is
    solved from the kept solution."""
    digest = _digest(n, fams, args)
    if digest in _RESULTS:
        return _RESULTS[digest][1]
    inputs = {k: np.asarray(args[k], dtype=float) for k in ("p", "lbg", "ubg", "lbx", "ubx")}
    twin = next((out for kept, out in _RESULTS.values() if _alike(kept, inputs)), None)
    if twin is not None:
        solver = _solver(n, fams, True)[0]
        args = {**args, "x0": twin[0], "lam_g0": twin[1], "lam_x0": twin[2]}
    res = solver(**args)
    stats = solver.stats()
    out = (*(np.asarray(res[k]).ravel() for k in ("x", "lam_g", "lam_x")),
           str(stats["return_status"]), int(stats["iter_count"]))
    _RESULTS[digest] = (inputs, out)
    while len(_RESULTS) > _KEEP:
        _RESULTS.pop(next(iter(_RESULTS)))
    return out


def _alike(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    """Two solves' inputs are equal up to round-off (relative 1e-9)."""
    return all(a[k].shape == b[k].shape and np.array_equal(np.isfinite(a[k]), np.isfinite(b[k]))
               and np.allclose(np.nan_to_num(a[k], posinf=0.0, neginf=0.0),
                               np.nan_to_num(b[k], posinf=0.0, neginf=0.0),
                               rtol=1e-9, atol=1e-12) for k in a)


def _bounds_of(lim: dict[str, Any], fams: tuple[str, ...], k: np.ndarray, stop: np.ndarray,
               scales: np.ndarray) -> tuple[np.ndarray, ...]:
    """lbg, ubg, lbx, ubx of a run (n intervals): the rows' bounds, the caps on V at the
    grid points, h within its range and the plan at rest at the stops."""
    n = k.shape[1]
    lo, hi = _row_bounds(lim, fams, scales=scales)
    lo_end, hi_end = _row_bounds(lim, fams, "L", scales=scales)
    rows = np.tile(hi, (n, 1))
    node_cap = np.full(n + 1, np.inf)
    if "cap" in fams:
        rows[:, _row_offset(fams, "cap")] = _caps(lim, k[_FRACTION_INDEX["M"]])
        node_cap[:-1] = _caps(lim, k[0])
        node_cap[1:] = np.minimum(node_cap[1:], _caps(lim, k[_LAST]))
    lbx, ubx = np.zeros((n + 1, 4)), np.zeros((n + 1, 4))
    lbx[:, 1], ubx[:, 1] = -np.inf, np.inf
    ubx[:, 0] = node_cap
    lbx[:, 2], ubx[:, 2] = _H_MIN, _H_MAX
    lbx[:, 3], ubx[:, 3] = -np.inf, np.inf
    ubx[stop, 0] = 0.0
    lbx[stop, 1] = ubx[stop, 1] = 0.0
    return (np.concatenate([np.tile(lo, n), lo_end]), np.concatenate([rows.ravel(), hi_end]),
            lbx.ravel()[:4 * n + 2], ubx.ravel()[:4 * n + 2])


def _cubic(w: np.ndarray, sigma: np.ndarray) -> PiecewiseCubic:
    """sigma(t) of the NLP's solution ``w`` on the grid ``sigma``, in the run's own sigma
    and time."""
    n = sigma.size - 1
    wide = np.append(w, [0.0, 0.0]).reshape(n + 1, 4)
    h = wide[:n, 2] * np.diff(sigma)
    breaks = np.concatenate([[0.0], np.cumsum(h)])
    nodes = np.column_stack([sigma - sigma[0], wide[:, 0], wide[:, 1]])
    return PiecewiseCubic(float(breaks[-1]), nodes, (wide[:n, 3] * JERK_SCALE)[:, None],
                          breaks=breaks)


def _digest(n: int, fams: tuple[str, ...], args: dict[str, Any]) -> str:
    """What a solve's result depends on: the grid size, the families and every input."""
    h = hashlib.sha256(f"{n}|{fams}".encode())
    for name in sorted(args):
        h.update(name.encode())
        h.update(np.ascontiguousarray(args[name], dtype=float).tobytes())
    return h.hexdigest()
