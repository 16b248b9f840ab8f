"""The OCP's constraint rows: one block per limit, its bounds, symbolic rows and evaluators.

Path constraints come in blocks, one per limit (:class:`RowBlock`), evaluated at every node,
those on the motion's derivatives (forces, slider rates, platform speed) also at every
interval midpoint (in ``time_optimal`` also at the quarters), and the jerk also at the end of
each interval (:func:`block_points`), with CasADi Functions mapped over the grid
(``Function.map``): for the Gauss-Newton Hessian (the default) as compiled C with compiled
Jacobians in track mode and on the virtual machine in the path modes, or expanded to SX for
the exact Hessian (:func:`evaluators`). In the path modes the rows come from B-spline tables
of the path coefficients (:func:`path_coefficients`) when the load does not depend on time.
In ``track`` the condition-number limit is a block too, with one auxiliary variable per
point appended after the trajectory's variables (:mod:`prs3opt.ocp.condition`). Every limit
value is a parameter of the NLP (:func:`block_bounds`), so re-planning with changed limits
reuses the built solver.

The bounds are the limits' nominal bounds (:func:`prs3opt.limits.nominal_bounds`), each
backed off inwards by the problem's back-off for that limit
(:attr:`OcpProblem.backoff <prs3opt.ocp.problem.OcpProblem.backoff>`,
:func:`prs3opt.limits.backed_off`), so that the plan meets the nominal bound between the
check points too, on the dense check's grid.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from prs3opt.limits import backed_off, nominal_bounds, spec
from prs3opt.model.cache import (
    cache_dir,
    find_compiler,
    library_identity,
    self_test,
    trusted_library,
)
from prs3opt.ocp import ankle, condition
from prs3opt.ocp.problem import hessian_mode, load_function, time_invariant_load
from prs3opt.ocp.trajectories import flow

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem
    from prs3opt.reference import Reference

__all__ = [
    "EIGHTHS",
    "CACHE_SIZE",
    "INSIDE",
    "TABLE_STEP",
    "RowBlock",
    "all_blocks",
    "block_bounds",
    "block_limit",
    "backed_off_bounds",
    "blocks_in_force",
    "pointwise_joint",
    "path_map",
    "path_coefficients",
    "evaluators",
    "clear_evaluators",
    "block_symbolic",
    "block_aux_guess",
    "block_aux_margin",
    "grid_states",
    "block_points",
    "aux_layout",
]

#: The check points at the odd eighths of every interval (with the nodes, midpoints and
#: quarters: eight an interval, for the ankle's misalignment, :mod:`prs3opt.ocp.ankle`).
EIGHTHS = (0.125, 0.375, 0.625, 0.875)
#: How many problems' evaluators (and, in :mod:`prs3opt.ocp.solve`, built NLPs) are kept.
CACHE_SIZE = 8


@dataclass(frozen=True)
class RowBlock:
    """One block of pointwise constraint rows: one limit, evaluated along the grid.

    Attributes
    ----------
    name : str
        The block's name: the limit's key (``slider_velocity``, ``reachability``), or the
        family of the limits it holds (``force``, ``stroke``, ``range_of_motion``).
    size : int
        Rows per grid point.
    motion : bool
        True when the rows depend on the motion's derivatives (forces, slider rates,
        platform speed): they are constrained at the interval midpoints too, besides the
        nodes (the pose-only rows at the nodes; the dense check covers them in between).
    aux : int
        Auxiliary NLP variables per point (0: none). A block with auxiliary variables has
        rows ``rows_<name>(s, t, aux, limit)`` with the limit's value as an input
        (:func:`block_limit`, a parameter of the NLP); the transcription appends its
        variables after the trajectory's, and its margin for screening is the limit's own
        (:func:`block_margins`), not its rows'. Only ``condition_max`` has one
        (:mod:`prs3opt.ocp.condition`).
    """

    name: str
    size: int
    motion: bool
    aux: int = 0

    @property
    def limits(self) -> tuple[str, ...]:
        """The keys of the limits the block holds (:data:`prs3opt.limits.LIMITS`)."""
        return _BLOCK_LIMITS.get(self.name, (self.name,))


_BLOCK_LIMITS = {
    "force": ("force_min", "force_max"), "stroke": ("stroke_min", "stroke_max"),
    "range_of_motion": ("range_of_motion_alpha_min", "range_of_motion_alpha_max",
                        "range_of_motion_beta_min", "range_of_motion_beta_max"),
}

_JOINT_BLOCKS = (
    RowBlock("force", 3, True), RowBlock("slider_velocity", 3, True),
    RowBlock("slider_acceleration", 3, True), RowBlock("slider_jerk", 3, True),
    RowBlock("platform_speed", 1, True), RowBlock("stroke", 3, False),
    RowBlock("link_angle_max", 3, False), RowBlock("spherical_cone", 3, False),
    RowBlock("reachability", 3, False), RowBlock("range_of_motion", 2, False),
    RowBlock("condition_max", condition.ROWS, False, aux=1),
    RowBlock(ankle.BLOCK, 1, False),
)
#: The path modes keep the reference's poses (checked before the solve): motion rows only.
_PATH_BLOCKS = _JOINT_BLOCKS[:5]


def all_blocks(problem: OcpProblem) -> tuple[RowBlock, ...]:
    """Every block of pointwise rows the mode knows, in the NLP's order."""
    return _PATH_BLOCKS if problem.is_path_mode else _JOINT_BLOCKS


def backed_off_bounds(problem: OcpProblem) -> dict[str, Any]:
    """The bound the OCP imposes for every limit in force, by key: the nominal bound
    (:func:`prs3opt.limits.nominal_bounds`) backed off by the problem's back-off for it
    (:meth:`OcpProblem.backoff_of <prs3opt.ocp.problem.OcpProblem.backoff_of>`).

    In ``track`` a pose-only limit is backed off no further than the plan's fixed start and
    end poses allow (the reference's, which the diagnosis has found within the nominal
    bound): a reference that starts or ends on a limit stays plannable; per slider there.
    """
    out = {key: backed_off(key, bound, problem.backoff_of(key))
           for key, bound in nominal_bounds(problem.limits, problem.rom).items()}
    if not problem.is_path_mode:
        for key, end in _end_values(problem).items():
            if key in out:
                out[key] = np.maximum(out[key], end) if spec(key).upper else np.minimum(
                    out[key], end)
    return out


def _end_values(problem: OcpProblem) -> dict[str, np.ndarray]:
    """The pose-only quantities at the reference's start and end poses, where a ``track``
    plan is held: the larger of the two for an upper bound, the smaller for a lower one
    (per slider where the quantity has one value per slider)."""
    ref = problem.reference
    q = np.vstack([ref.start, ref.end])
    values = dict(problem.robot.workspace_values(q))
    for col, axis in ((1, "alpha"), (2, "beta")):
        values[f"range_of_motion_{axis}_min"] = values[f"range_of_motion_{axis}_max"] = q[:, col]
    if problem.ankle is not None:
        values[ankle.BLOCK] = ankle.reference_misalignment(
            problem, np.array([0.0, ref.duration]), q)[0]
    out = {}
    for key, v in values.items():
        s = spec(key)
        v = np.abs(v) if s.symmetric else v
        out[key] = v.max(axis=0) if s.upper else v.min(axis=0)
    return out


def _symmetric(bounds: dict[str, Any], key: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    b = bounds.get(key, np.inf)
    return np.full(n, -b), np.full(n, b)


def block_bounds(problem: OcpProblem, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of one block's rows (inf where a limit is dropped): the
    limits' bounds backed off (:func:`backed_off_bounds`)."""
    b = backed_off_bounds(problem)
    if name == "force":
        lo = np.asarray(b.get("force_min", (-np.inf,) * 3), dtype=float)
        hi = np.asarray(b.get("force_max", (np.inf,) * 3), dtype=float)
        mid = np.where(lo > hi, 0.5 * (lo + hi), 0.0)  # a back-off wider than the range
        return np.where(lo > hi, mid, lo), np.where(lo > hi, mid, hi)
    if name in ("slider_velocity", "slider_acceleration", "slider_jerk", "link_angle_max"):
        return _symmetric(b, name, 3)
    if name == "platform_speed":
        return np.array([-np.inf]), np.array([b.get("platform_speed", np.inf) ** 2])
    if name == "stroke":
        return np.full(3, b["stroke_min"]), np.full(3, b["stroke_max"])
    if name == "spherical_cone":
        return np.full(3, -np.inf), np.full(3, b.get("spherical_cone", np.inf))
    if name == "reachability":
        return np.full(3, b["reachability"]), np.full(3, np.inf)
    if name == "range_of_motion":
        keys = _BLOCK_LIMITS[name]
        lo = [b.get(keys[0], -np.inf), b.get(keys[2], -np.inf)]
        hi = [b.get(keys[1], np.inf), b.get(keys[3], np.inf)]
        return np.array(lo), np.array(hi)
    if name == "condition_max":
        lo = 0.0 if "condition_max" in b else -np.inf
        return np.full(condition.ROWS, lo), np.full(condition.ROWS, np.inf)
    if name == ankle.BLOCK:  # |A - T|^2 <= m^2, m backed off
        m = b.get(ankle.BLOCK, np.inf) if problem.ankle is not None else np.inf
        return np.array([-np.inf]), np.array([m**2])
    raise KeyError(name)


def block_limit(problem: OcpProblem, name: str) -> float:
    """The limit value a block with auxiliary variables takes as an input (see
    :class:`RowBlock`): ``condition_max``, dimensionless, backed off as every bound."""
    if name == "condition_max" and problem.limits.condition_max is not None:
        return float(backed_off_bounds(problem)["condition_max"])
    raise KeyError(name)


def blocks_in_force(problem: OcpProblem) -> tuple[str, ...]:
    """The blocks with at least one finite bound (a dropped limit has no rows)."""
    return tuple(b.name for b in all_blocks(problem)
                 if np.isfinite(np.concatenate(block_bounds(problem, b.name))).any())


def pointwise_joint(problem: OcpProblem, q: Any, dq: Any, ddq: Any, dddq: Any,
                     t: Any) -> dict[str, Any]:
    """Every block's rows (symbolic) at one point of a joint-space motion."""
    robot = problem.robot
    lv = load_function(problem)(t, q, dq)
    _h, dh, ddh, dddh, omega = robot.function("derivatives")(q, dq, ddq, dddq)
    rows = {"force": robot.function("inverse_dynamics")(q, dq, ddq, lv),
            "slider_velocity": dh, "slider_acceleration": ddh, "slider_jerk": dddh,
            "platform_speed": ca.sumsqr(omega)}
    if not problem.is_path_mode:
        kin = robot.function("kinematics")(q)
        rows.update(stroke=kin[3], link_angle_max=kin[4], spherical_cone=kin[6],
                    reachability=kin[5], range_of_motion=q[1:3])
        rows[ankle.BLOCK] = ankle.misalignment_rows(problem, q, t)
    return rows


def path_map(reference: Reference) -> ca.Function:
    """``(sigma, sd, sdd, sddd) -> (q, dq, ddq, dddq)`` along the reference's path."""
    s = ca.SX.sym("s", 4)
    q, q1, q2, q3 = reference.function(s[0])
    sd, sdd, sddd = s[1], s[2], s[3]
    return ca.Function(
        "path", [s], [q, q1 * sd, q2 * sd**2 + q1 * sdd, q3 * sd**3 + 3 * q2 * sd * sdd + q1 * sddd]
    )



TABLE_STEP = 2e-3


def path_coefficients(problem: OcpProblem, sigma: np.ndarray) -> np.ndarray:
    """Coefficients of the path dynamics at reference times ``sigma`` (s), shape (n, 25).

    Along q = p(sigma) with rates sd, sdd, sddd (Verscheure et al. 2009), exactly:
    F = m sdd + c sd^2 + d sd + g, dH = v sd, ddH = v sdd + a sd^2,
    dddH = v sddd + b sd sdd + a' sd^3 and |omega|^2 = w2 sd^2. Columns:
    m, c, d, g, v, a, b, a' (3 each) and w2.
    """
    robot = problem.robot
    n = sigma.size
    q, p1, p2, p3 = problem.reference.evaluate(sigma)
    lf = load_function(problem).map(n)
    zero = np.zeros_like(q)

    def force(dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        lv = np.asarray(lf(np.zeros((1, n)), q.T, dq.T)).T
        return robot.evaluate("inverse_dynamics", q, dq, ddq, lv)[0]

    g = force(zero, zero)
    m = force(zero, p1) - g
    f_plus, f_minus = force(p1, p2), force(-p1, p2)
    c = 0.5 * (f_plus + f_minus) - g
    d = 0.5 * (f_plus - f_minus)
    _h, v, a, e1, omega = robot.evaluate("derivatives", q, p1, p2, p3)
    e2 = robot.evaluate("derivatives", q, p1, p2 + p1, p3 + 3 * p2)[3]
    return np.hstack([m, c, d, g, v, a, e2 - e1, e1, (omega**2).sum(axis=1, keepdims=True)])


#: A piece of the path is sampled this far (relative to the path's duration) inside its
#: ends, so that the derivatives there are the piece's own (one-sided) ones.
INSIDE = 1e-9


def _pointwise_table(problem: OcpProblem, s: ca.SX,
                     window: tuple[float, float] | None = None) -> dict[str, ca.SX]:
    """The path modes' rows from B-spline tables of the path coefficients (symbolic), over
    the whole path or over one smooth piece ``window`` = (sigma_start, sigma_end), s."""
    lo, hi = window or (0.0, problem.reference.duration)
    grid = np.linspace(lo, hi, max(int(np.ceil((hi - lo) / TABLE_STEP)), 8) + 1)
    eps = INSIDE * problem.reference.duration
    coeff = path_coefficients(problem, np.clip(grid, lo + eps, hi - eps) if window else grid)
    table = ca.interpolant("path_table", "bspline", [grid], coeff.T.ravel(order="F"))
    sig, sd, sdd, sddd = s[0], s[1], s[2], s[3]
    k = table(sig)
    m, c, d, g, v, a, b, a1 = (k[3 * i: 3 * i + 3] for i in range(8))
    return {"force": m * sdd + c * sd**2 + d * sd + g, "slider_velocity": v * sd,
            "slider_acceleration": v * sdd + a * sd**2,
            "slider_jerk": v * sddd + b * sd * sdd + a1 * sd**3, "platform_speed": k[24] * sd**2}



def _compiled(funs: tuple[ca.Function, ...], robot_key: str) -> tuple[ca.Function, ...] | None:
    """The Functions and their Jacobians compiled to C once (cached on disk), as externals.

    CasADi's externals find the Jacobian by the name ``jac_<name>`` in the same library, so
    first derivatives run compiled too. The library is loaded only when its manifest and its
    self-test against the virtual machine vouch for it, else rebuilt
    (:func:`~prs3opt.model.cache.trusted_library`). None when there is no C compiler.
    """
    if find_compiler() is None:
        return None
    h = hashlib.sha256(f"{ca.__version__}|ocp-blocks".encode())
    for f in funs:
        h.update(f.serialize().encode())
    lib = cache_dir() / f"prs3opt_ocp_{h.hexdigest()[:16]}.so"

    def build(target: Path) -> bool:
        cc = find_compiler()
        if cc is None:
            return False
        gen = ca.CodeGenerator(f"{target.stem}.c", {"with_header": False})
        for f in funs:
            gen.add(f)
            gen.add(f.jacobian())
        gen.generate(str(target.parent) + os.sep)
        cmd = [cc, "-O1", "-shared", "-fPIC", "-o", str(target),
               str(target.parent / f"{target.stem}.c"), "-lm"]
        return subprocess.run(cmd, capture_output=True, check=False).returncode == 0

    def load(path: Path) -> tuple[ca.Function, ...]:
        return tuple(ca.external(f.name(), str(path)) for f in funs)

    reference = {f.name(): f for f in funs}
    return trusted_library(lib, library_identity(h.hexdigest(), robot_key), build, load,
                           lambda ext: self_test(dict(zip(reference, ext, strict=True)),
                                                 reference))


_EVALUATORS: OrderedDict[str, dict[str, ca.Function]] = OrderedDict()


def clear_evaluators() -> None:
    """Forget every problem's evaluators (:func:`evaluators`)."""
    _EVALUATORS.clear()


def evaluators(problem: OcpProblem) -> dict[str, ca.Function]:
    """Every block's rows as a Function ``rows(state_block, t)``, by block name
    (``rows(state_block, t, aux, limit)`` for a block with auxiliary variables, see
    :class:`RowBlock`).

    The state block is (x, dx, ddx, u) of the transcription: q, dq, ddq and the jerk in
    ``track``, sigma and its three rates in the path modes. Symbolic (SX) Functions for the
    exact Hessian (IPOPT's NLP is expanded). For the Gauss-Newton and limited-memory
    Hessians in ``track`` mode, compiled externals with compiled Jacobians: their code
    depends on the robot and the load only, so one compilation (a few seconds, cached on
    disk) serves every exercise, whichever blocks an NLP uses. The path modes bake the
    reference's path tables into the functions, so they stay on CasADi's virtual machine
    (a compilation per exercise would cost more than it saves: 1.8 s against 5.6 s for a
    first plan of the default exercise).
    """
    key = f"{hessian_mode(problem)}|{problem.key}"
    if problem.key and key in _EVALUATORS:
        return _EVALUATORS[key]
    funs = block_symbolic(problem)
    if hessian_mode(problem) != "exact" and not problem.is_path_mode:
        # the ankle's rows depend on the reference (its height offset): not compiled
        fixed = {k: f for k, f in funs.items() if k != ankle.BLOCK}
        compiled = _compiled(tuple(fixed.values()), problem.robot.model.key)
        if compiled is not None:
            funs = {**funs, **dict(zip(fixed, compiled, strict=True))}
    if problem.key:
        _EVALUATORS[key] = funs
        while len(_EVALUATORS) > CACHE_SIZE:
            _EVALUATORS.popitem(last=False)
    return funs


def block_symbolic(problem: OcpProblem,
                    window: tuple[float, float] | None = None) -> dict[str, ca.Function]:
    """``rows_<block>(state_block, t)`` for every block of the mode (SX Functions), and
    ``rows_<block>(state_block, t, aux, limit)`` for the blocks with auxiliary variables.

    ``window`` (path modes): one smooth piece (sigma_start, sigma_end) of the path, s; the
    rows then use that piece's derivatives up to its ends (sigma clamped just inside it).
    """
    s = ca.SX.sym("s", 4 if problem.is_path_mode else 12)
    t = ca.SX.sym("t")
    if problem.is_path_mode and time_invariant_load(problem):
        rows = _pointwise_table(problem, s, window)
    else:
        if problem.is_path_mode and window is not None:
            eps = INSIDE * problem.reference.duration
            inside = ca.fmin(ca.fmax(s[0], window[0] + eps), window[1] - eps)
            joint = path_map(problem.reference)(ca.vertcat(inside, s[1:]))
        elif problem.is_path_mode:
            joint = path_map(problem.reference)(s)
        else:
            joint = (s[0:3], s[3:6], s[6:9], s[9:12])
        rows = pointwise_joint(problem, *joint, t)
    funs = {}
    for b in all_blocks(problem):
        if b.aux:
            aux, limit = ca.SX.sym("aux", b.aux), ca.SX.sym("limit")
            funs[b.name] = ca.Function(f"rows_{b.name}", [s, t, aux, limit],
                                       [_aux_rows(problem, b.name, s, aux, limit)])
        else:
            funs[b.name] = ca.Function(f"rows_{b.name}", [s, t], [rows[b.name]])
    return funs


def _aux_rows(problem: OcpProblem, name: str, s: ca.SX, aux: ca.SX, limit: ca.SX) -> ca.SX:
    """The rows of a block with auxiliary variables at one point of a joint-space motion."""
    if name == "condition_max":
        jac = problem.robot.function("kinematics")(s[0:3])[7]
        return condition.condition_rows(jac, aux[0], limit,
                                        condition.ConditionScale.of(problem.robot))
    raise KeyError(name)


def block_aux_guess(problem: OcpProblem, name: str, s: np.ndarray) -> np.ndarray:
    """Starting values of a block's auxiliary variables at the states ``s`` (12, n):
    (aux, n) flattened column by column, as the NLP stores them."""
    if name == "condition_max":
        tau = condition.aux_guess(problem.robot, s[0:3].T, block_limit(problem, name),
                                  condition.ConditionScale.of(problem.robot))
        return tau.ravel(order="F")
    raise KeyError(name)


def block_aux_margin(problem: OcpProblem, name: str, s: np.ndarray) -> float:
    """The relative margin of a block with auxiliary variables at the states ``s``
    (12, n), from the limit itself: (c - cond(J)) / c for ``condition_max``."""
    if name == "condition_max":
        return condition.relative_margin(problem.robot, s[0:3].T, block_limit(problem, name))
    raise KeyError(name)


def grid_states(nodes: np.ndarray, jerk: np.ndarray, duration: float
                ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The transcription's check points of a numeric solution: states and times.

    Returns ``{"nodes": (S, t), "mid": (S, t), "ends": (S, t)}`` with S the stacked
    (x, dx, ddx, u) columns: at the nodes with the interval's control that follows
    (the last node with the last control), at the interval midpoints, and at each
    interval's end with that interval's control.
    """
    n_int = jerk.shape[1]
    n = jerk.shape[0]
    h = duration / n_int
    x, v, a = nodes[:n], nodes[n:2 * n], nodes[2 * n:]
    mid = flow(x[:, :-1], v[:, :-1], a[:, :-1], jerk, h / 2)
    tn = np.arange(n_int + 1) * h
    return {"nodes": (np.vstack([nodes, np.hstack([jerk, jerk[:, -1:]])]), tn),
            "mid": (np.vstack([*mid, jerk]), (np.arange(n_int) + 0.5) * h),
            "quarters": (np.hstack([np.vstack([*flow(
                x[:, :-1], v[:, :-1], a[:, :-1], jerk, f * h), jerk]) for f in (0.25, 0.75)]),
                np.concatenate([(np.arange(n_int) + f) * h for f in (0.25, 0.75)])),
            "eighths": (np.hstack([np.vstack([*flow(
                x[:, :-1], v[:, :-1], a[:, :-1], jerk, f * h), jerk]) for f in EIGHTHS]),
                np.concatenate([(np.arange(n_int) + f) * h for f in EIGHTHS])),
            "ends": (np.vstack([nodes[:, 1:], jerk]), tn[1:])}


def block_points(problem: OcpProblem, block: RowBlock) -> tuple[str, ...]:
    """Where a block is constrained: see :class:`RowBlock`; the jerk also at interval ends
    (the control is discontinuous at the nodes). In ``time_optimal`` the motion rows also
    at the interval quarters: there limits bind over whole stretches of the path, and
    between check points the rows bulge past them by the square of the spacing."""
    where = ("nodes", "mid") if block.motion else ("nodes",)
    if block.name == ankle.BLOCK:  # binds over stretches of a track plan: denser points
        where = ("nodes", "mid", "quarters", "eighths")
    if block.motion and problem.mode == "time_optimal":
        where += ("quarters",)
    if block.name == "slider_jerk":
        where += ("ends",)
    return where


def _point_count(problem: OcpProblem, block: RowBlock) -> int:
    """How many points a block is constrained at (see :func:`block_points`)."""
    n_int = problem.options.intervals
    per = {"nodes": n_int + 1, "mid": n_int, "quarters": 2 * n_int, "ends": n_int,
           "eighths": len(EIGHTHS) * n_int}
    return sum(per[k] for k in block_points(problem, block))


def aux_layout(problem: OcpProblem, blocks: tuple[str, ...]) -> list[tuple[str, int]]:
    """(block, variables) of the auxiliary variables of the named blocks, in the order the
    NLP appends them after the trajectory's variables (the blocks' order)."""
    return [(b.name, b.aux * _point_count(problem, b)) for b in all_blocks(problem)
            if b.name in blocks and b.aux]

