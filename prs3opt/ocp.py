"""The exercise-shaping optimal control problem (CasADi Opti, IPOPT).

Three modes share one transcription interface (:class:`Transcription`):

``track``
    States q, dq, ddq (z, alpha, beta and their rates), jerk as control; fixed duration; the
    objective is the weighted squared deviation from q_ref(t) plus a jerk regularisation.
``time_optimal``
    The reference's geometric path q = p(sigma) is followed exactly; the states are the
    path parameter sigma (the reference's own time, s) and its rates, the duration is free
    and minimised.
``shaped``
    As ``time_optimal`` but never faster than the reference (d sigma/dt <= 1); the objective
    trades the duration against smoothness, so the plan slows down only where a limit
    needs it. The duration lies in [T_ref, max_stretch T_ref].

Two transcriptions share one interface; both describe the same trajectories, the exact
solution of x''' = u with a piecewise-constant jerk u on N intervals (C2 piecewise cubics that
:class:`PiecewiseCubic` evaluates, and the dense verification samples the very same
polynomials): :class:`BSplineJerk` (the default) with the control points of a uniform cubic
B-spline as the only variables, and :class:`MultipleShootingJerk` with the states at the nodes
and the jerks as variables, tied by the exact flow.

Path constraints come in blocks, one per limit (:class:`RowBlock`), evaluated at every node,
those on the motion's derivatives (forces, slider rates, platform speed) also at every
interval midpoint (in ``time_optimal`` also at the quarters), and the jerk also at the end of
each interval, with CasADi Functions mapped over the grid (``Function.map``): for the
Gauss-Newton Hessian (the default) as compiled C with compiled Jacobians in track mode and on
the virtual machine in the path modes, or expanded to SX for the exact Hessian. In ``track``
the condition-number limit is a block too, with one auxiliary variable per node appended
after the trajectory's variables (:mod:`prs3opt.condition`). Blocks far from their limits
are left out of the NLP and checked after the solve (:func:`solve_ocp`). In the path modes,
refinement adds check points after a solve where rows bulge past their bounds between the
grid's, and at the junctions of the reference's pieces where a plan passes badly
(:mod:`prs3opt.junctions`), and solves again (:meth:`MultipleShootingJerk.refine`).
Every limit value is a parameter of the NLP, so re-planning with changed limits reuses the
built solver and warm starts from the previous solution.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import tempfile
import time
from abc import ABC, abstractmethod
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from prs3opt import condition
from prs3opt.config import Limits
from prs3opt.exceptions import InfeasiblePlan
from prs3opt.exercise import MODES, OcpOptions
from prs3opt.interrupts import call_solver
from prs3opt.load import Load
from prs3opt.reference import Reference
from prs3opt.robot import Robot

__all__ = [
    "OcpProblem",
    "OcpSolution",
    "Transcription",
    "MultipleShootingJerk",
    "PiecewiseCubic",
    "JointTrajectory",
    "PathTrajectory",
    "TRANSCRIPTIONS",
    "BSplineJerk",
    "RowBlock",
    "bulges",
    "transcription_for",
    "load_function",
    "solve_ocp",
    "check_feasibility",
    "clear_cache",
]


#: Relative back-off of the OCP's bounds (the dense check tolerates more, see verify.py).
BACKOFF = 1e-4


# ====================================================================== the problem
@dataclass(frozen=True, eq=False)
class OcpProblem:
    """Everything the OCP needs, numerically.

    Parameters
    ----------
    robot : Robot
        The robot (its symbolic model and numeric evaluation).
    reference : Reference
        The whole reference q_ref(t), rests and repetitions included.
    mode : str
        ``track``, ``time_optimal`` or ``shaped``.
    limits : Limits
        The limits in force (robot's with the exercise's overrides).
    rom : tuple or None
        ((alpha_lo, alpha_hi), (beta_lo, beta_hi)), rad; None: no range-of-motion limit.
    load : Load
        The patient's payload, wrench and passive ankle (stiffness and damping).
    stiffness, damping : tuple of float
        Passive ankle stiffness (N m/rad) and damping (N m s/rad) about the platform's x, y,
        for a load that does not carry them; folded into ``load`` (one source of truth).
    options : OcpOptions
        Intervals, weights, solver options.
    key : str
        A text that identifies the problem's structure (for reusing a built solver).
    """

    robot: Robot
    reference: Reference
    mode: str
    limits: Limits
    rom: tuple[tuple[float, float], tuple[float, float]] | None
    load: Load
    stiffness: tuple[float, float] = (0.0, 0.0)
    damping: tuple[float, float] = (0.0, 0.0)
    options: OcpOptions = field(default_factory=OcpOptions)
    key: str = ""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        given = any(self.stiffness) or any(self.damping)
        if given and not self.load.has_ankle:
            load = dataclasses.replace(self.load, stiffness=tuple(self.stiffness),
                                       damping=tuple(self.damping))
            object.__setattr__(self, "load", load)
        elif given and (tuple(self.stiffness), tuple(self.damping)) != (
                tuple(self.load.stiffness), tuple(self.load.damping)):
            raise ValueError("the ankle's stiffness and damping are given twice, differently")

    @property
    def is_path_mode(self) -> bool:
        """True for time_optimal and shaped (the path is kept, the timing is free)."""
        return self.mode != "track"


def load_function(problem: OcpProblem) -> ca.Function:
    """``load(t, q, dq) -> load vector``: the patient's load with the passive ankle moment.

    The ankle's passive moment on the foot (and so on the platform it is strapped to) is
    ``-(K (alpha, beta) + D (dalpha, dbeta))`` about the platform's x and y axes
    (:func:`prs3opt.load.ankle_moment`), the same the numeric model uses everywhere.
    """
    t, q, dq = ca.SX.sym("t"), ca.SX.sym("q", 3), ca.SX.sym("dq", 3)
    return ca.Function("load", [t, q, dq], [problem.load.symbolic(t, q, dq)],
                       ["t", "q", "dq"], ["load"])


# ====================================================================== trajectories
@dataclass(frozen=True)
class PiecewiseCubic:
    """The exact solution of x''' = u with u constant on each interval.

    Parameters
    ----------
    duration : float
        Total time, s (intervals of equal length duration / N unless ``breaks`` is given).
    nodes : numpy.ndarray
        (N + 1, 3 n): x, dx, ddx at the nodes (n coordinates each).
    jerk : numpy.ndarray
        (N, n): the control on each interval.
    breaks : numpy.ndarray, optional
        (N + 1,): the node times, s, increasing from 0 to ``duration`` (intervals of
        different lengths).
    """

    duration: float
    nodes: np.ndarray
    jerk: np.ndarray
    breaks: np.ndarray | None = None

    @property
    def intervals(self) -> int:
        """Number of intervals N."""
        return self.jerk.shape[0]

    @property
    def times(self) -> np.ndarray:
        """Node times, s, (N + 1,)."""
        if self.breaks is not None:
            return np.asarray(self.breaks, dtype=float)
        return np.linspace(0.0, self.duration, self.intervals + 1)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x, dx, ddx, dddx at times t (s), each (len(t), n); right-continuous jerk."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)
        n_int, n = self.jerk.shape
        if self.breaks is None:
            h = self.duration / n_int
            k = np.minimum((t / h).astype(int), n_int - 1)
            tau = (t - k * h)[:, None]
        else:
            k = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, n_int - 1)
            tau = (t - self.breaks[k])[:, None]
        x0, v0, a0 = (self.nodes[k, i * n:(i + 1) * n] for i in range(3))
        u = self.jerk[k]
        x = x0 + v0 * tau + a0 * tau**2 / 2 + u * tau**3 / 6
        v = v0 + a0 * tau + u * tau**2 / 2
        a = a0 + u * tau
        return x, v, a, u.copy()


class JointTrajectory:
    """A plan in joint space: q(t) and its derivatives from a :class:`PiecewiseCubic`."""

    def __init__(self, cubic: PiecewiseCubic) -> None:
        self.cubic = cubic
        self.duration = cubic.duration

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """q, dq, ddq, dddq at t (s), each (len(t), 3)."""
        return self.cubic.sample(t)

    def progress(self, t: np.ndarray) -> np.ndarray:
        """The reference time matched at t: t itself (track follows the reference's clock)."""
        return np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)


class PathTrajectory:
    """A plan along the reference's path: q(t) = q_ref(sigma(t)), sigma a piecewise cubic.

    The chain rule gives dq = q' sd, ddq = q'' sd^2 + q' sdd and
    dddq = q''' sd^3 + 3 q'' sd sdd + q' sddd, with q', q'', q''' the reference's exact
    derivatives at sigma.
    """

    def __init__(self, cubic: PiecewiseCubic, reference: Reference) -> None:
        self.cubic = cubic
        self.reference = reference
        self.duration = cubic.duration

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """q, dq, ddq, dddq at t (s), each (len(t), 3)."""
        s, sd, sdd, sddd = self.cubic.sample(t)
        sigma = np.clip(s[:, 0], 0.0, self.reference.duration)
        q, q1, q2, q3 = self.reference.evaluate(sigma)
        dq = q1 * sd
        ddq = q2 * sd**2 + q1 * sdd
        dddq = q3 * sd**3 + 3 * q2 * sd * sdd + q1 * sddd
        return q, dq, ddq, dddq

    def progress(self, t: np.ndarray) -> np.ndarray:
        """sigma(t): the reference time reached at plan time t, s."""
        return np.clip(self.cubic.sample(t)[0][:, 0], 0.0, self.reference.duration)


# ====================================================================== constraint rows
@dataclass(frozen=True)
class RowBlock:
    """One block of pointwise constraint rows: one limit, evaluated along the grid.

    Attributes
    ----------
    name : str
        The limit's key (``force``, ``slider_velocity``, ..., ``range_of_motion``).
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
        (:mod:`prs3opt.condition`).
    """

    name: str
    size: int
    motion: bool
    aux: int = 0


_JOINT_BLOCKS = (
    RowBlock("force", 3, True), RowBlock("slider_velocity", 3, True),
    RowBlock("slider_acceleration", 3, True), RowBlock("slider_jerk", 3, True),
    RowBlock("platform_speed", 1, True), RowBlock("stroke", 3, False),
    RowBlock("link_angle_max", 3, False), RowBlock("spherical_cone", 3, False),
    RowBlock("root_argument", 3, False), RowBlock("range_of_motion", 2, False),
    RowBlock("condition_max", condition.ROWS, False, aux=1),
)
#: The path modes keep the reference's poses (checked before the solve): motion rows only.
_PATH_BLOCKS = _JOINT_BLOCKS[:5]


def all_blocks(problem: OcpProblem) -> tuple[RowBlock, ...]:
    """Every block of pointwise rows the mode knows, in the NLP's order."""
    return _PATH_BLOCKS if problem.is_path_mode else _JOINT_BLOCKS


def _inf3(v: float | None) -> tuple[float, float]:
    return (-np.inf, np.inf) if v is None else (-float(v), float(v))


def block_bounds(problem: OcpProblem, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of one block's rows (inf where a limit is dropped).

    The actuator and rate limits are backed off by :data:`BACKOFF` (relative); the
    pose-only limits are used as they are.
    """
    lim = problem.limits
    shrink = 1.0 - BACKOFF
    if name == "force":
        f_lo, f_hi = (np.asarray(b, dtype=float) for b in lim.force_bounds())
        both = np.isfinite(f_lo) & np.isfinite(f_hi)
        mid = np.where(both, 0.5 * (np.where(both, f_lo, 0.0) + np.where(both, f_hi, 0.0)),
                       0.0)
        return mid + (f_lo - mid) * shrink, mid + (f_hi - mid) * shrink
    if name in ("slider_velocity", "slider_acceleration", "slider_jerk"):
        a, b = _inf3(getattr(lim, name))
        return np.full(3, a * shrink), np.full(3, b * shrink)
    if name == "platform_speed":
        w = lim.platform_speed
        return np.array([-np.inf]), np.array([np.inf if w is None else (w * shrink) ** 2])
    if name == "stroke":
        return np.full(3, lim.stroke_min), np.full(3, lim.stroke_max)
    if name == "link_angle_max":
        a, b = _inf3(lim.link_angle_max)
        return np.full(3, a), np.full(3, b)
    if name == "spherical_cone":
        cone = np.inf if lim.spherical_cone is None else lim.spherical_cone
        return np.full(3, -np.inf), np.full(3, cone)
    if name == "root_argument":
        return np.zeros(3), np.full(3, np.inf)
    if name == "range_of_motion":
        rom = problem.rom or ((-np.inf, np.inf), (-np.inf, np.inf))
        return np.array([rom[0][0], rom[1][0]]), np.array([rom[0][1], rom[1][1]])
    if name == "condition_max":
        lo = -np.inf if lim.condition_max is None else 0.0
        return np.full(condition.ROWS, lo), np.full(condition.ROWS, np.inf)
    raise KeyError(name)


def block_limit(problem: OcpProblem, name: str) -> float:
    """The limit value a block with auxiliary variables takes as an input (see
    :class:`RowBlock`): ``condition_max``, dimensionless, used as it is (no back-off, as
    the other pose-only limits)."""
    if name == "condition_max" and problem.limits.condition_max is not None:
        return float(problem.limits.condition_max)
    raise KeyError(name)


def blocks_in_force(problem: OcpProblem) -> tuple[str, ...]:
    """The blocks with at least one finite bound (a dropped limit has no rows)."""
    return tuple(b.name for b in all_blocks(problem)
                 if np.isfinite(np.concatenate(block_bounds(problem, b.name))).any())


def _pointwise_joint(problem: OcpProblem, q: Any, dq: Any, ddq: Any, dddq: Any,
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
                    root_argument=kin[5], range_of_motion=q[1:3])
    return rows


def _path_map(reference: Reference) -> ca.Function:
    """``(sigma, sd, sdd, sddd) -> (q, dq, ddq, dddq)`` along the reference's path."""
    s = ca.SX.sym("s", 4)
    q, q1, q2, q3 = reference.function(s[0])
    sd, sdd, sddd = s[1], s[2], s[3]
    return ca.Function(
        "path", [s], [q, q1 * sd, q2 * sd**2 + q1 * sdd, q3 * sd**3 + 3 * q2 * sd * sdd + q1 * sddd]
    )


def time_invariant_load(problem: OcpProblem) -> bool:
    """True when the patient's load does not depend on time (a constant wrench or none)."""
    t = ca.SX.sym("t")
    return not ca.depends_on(problem.load.symbolic(t), t)


#: Spacing of the tables of path coefficients, in reference time, s.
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


def hessian_mode(problem: OcpProblem) -> str:
    """The Hessian option in force (``auto`` is ``gauss-newton``: measured 5 to 25 times
    faster than ``exact`` on the shipped exercises; durations agree within 2e-4)."""
    h = problem.options.hessian
    return "gauss-newton" if h == "auto" else h


def _compiled(funs: tuple[ca.Function, ...]) -> tuple[ca.Function, ...] | None:
    """The Functions and their Jacobians compiled to C once (cached on disk), as externals.

    CasADi's externals find the Jacobian by the name ``jac_<name>`` in the same library, so
    first derivatives run compiled too. None when there is no C compiler.
    """
    import hashlib

    from prs3opt.model import cache_dir, find_compiler

    h = hashlib.sha256(f"{ca.__version__}|ocp-blocks".encode())
    for f in funs:
        h.update(f.serialize().encode())
    folder = cache_dir()
    lib = folder / f"prs3opt_ocp_{h.hexdigest()[:16]}.so"
    if not lib.is_file():
        cc = find_compiler()
        if cc is None:
            return None
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            gen = ca.CodeGenerator(f"{lib.stem}.c", {"with_header": False})
            for f in funs:
                gen.add(f)
                gen.add(f.jacobian())
            gen.generate(tmp + os.sep)
            target = Path(tmp) / lib.name
            cmd = [cc, "-O1", "-shared", "-fPIC", "-o", str(target),
                   str(Path(tmp) / f"{lib.stem}.c"), "-lm"]
            if subprocess.run(cmd, capture_output=True, check=False).returncode != 0:
                return None
            os.replace(target, lib)
    return tuple(ca.external(f.name(), str(lib)) for f in funs)


_EVALUATORS: OrderedDict[str, dict[str, ca.Function]] = OrderedDict()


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
    funs = _block_symbolic(problem)
    if hessian_mode(problem) != "exact" and not problem.is_path_mode:
        compiled = _compiled(tuple(funs.values()))
        if compiled is not None:
            funs = dict(zip(funs, compiled, strict=True))
    if problem.key:
        _EVALUATORS[key] = funs
        while len(_EVALUATORS) > _CACHE_SIZE:
            _EVALUATORS.popitem(last=False)
    return funs


def _block_symbolic(problem: OcpProblem,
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
            joint = _path_map(problem.reference)(ca.vertcat(inside, s[1:]))
        elif problem.is_path_mode:
            joint = _path_map(problem.reference)(s)
        else:
            joint = (s[0:3], s[3:6], s[6:9], s[9:12])
        rows = _pointwise_joint(problem, *joint, t)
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


def _aux_guess(problem: OcpProblem, name: str, s: np.ndarray) -> np.ndarray:
    """Starting values of a block's auxiliary variables at the states ``s`` (12, n):
    (aux, n) flattened column by column, as the NLP stores them."""
    if name == "condition_max":
        tau = condition.aux_guess(problem.robot, s[0:3].T, block_limit(problem, name),
                                  condition.ConditionScale.of(problem.robot))
        return tau.ravel(order="F")
    raise KeyError(name)


def _aux_margin(problem: OcpProblem, name: str, s: np.ndarray) -> float:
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
    mid = MultipleShootingJerk._flow(x[:, :-1], v[:, :-1], a[:, :-1], jerk, h / 2)
    tn = np.arange(n_int + 1) * h
    return {"nodes": (np.vstack([nodes, np.hstack([jerk, jerk[:, -1:]])]), tn),
            "mid": (np.vstack([*mid, jerk]), (np.arange(n_int) + 0.5) * h),
            "quarters": (np.hstack([np.vstack([*MultipleShootingJerk._flow(
                x[:, :-1], v[:, :-1], a[:, :-1], jerk, f * h), jerk]) for f in (0.25, 0.75)]),
                np.concatenate([(np.arange(n_int) + f) * h for f in (0.25, 0.75)])),
            "ends": (np.vstack([nodes[:, 1:], jerk]), tn[1:])}


def _points(problem: OcpProblem, block: RowBlock) -> tuple[str, ...]:
    """Where a block is constrained: see :class:`RowBlock`; the jerk also at interval ends
    (the control is discontinuous at the nodes). In ``time_optimal`` the motion rows also
    at the interval quarters: there limits bind over whole stretches of the path, and
    between check points the rows bulge past them by the square of the spacing."""
    where = ("nodes", "mid") if block.motion else ("nodes",)
    if block.motion and problem.mode == "time_optimal":
        where += ("quarters",)
    if block.name == "slider_jerk":
        where += ("ends",)
    return where


def _point_count(problem: OcpProblem, block: RowBlock) -> int:
    """How many points a block is constrained at (see :func:`_points`)."""
    n_int = problem.options.intervals
    per = {"nodes": n_int + 1, "mid": n_int, "quarters": 2 * n_int, "ends": n_int}
    return sum(per[k] for k in _points(problem, block))


def aux_layout(problem: OcpProblem, blocks: tuple[str, ...]) -> list[tuple[str, int]]:
    """(block, variables) of the auxiliary variables of the named blocks, in the order the
    NLP appends them after the trajectory's variables (the blocks' order)."""
    return [(b.name, b.aux * _point_count(problem, b)) for b in all_blocks(problem)
            if b.name in blocks and b.aux]


# ====================================================================== screening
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
        where = _points(problem, byname[name])
        s = np.hstack([pts[k][0] for k in where])
        if byname[name].aux:
            out[name] = _aux_margin(problem, name, s)
            continue
        t = np.concatenate([pts[k][1] for k in where])
        g = np.asarray(evs[name].map(s.shape[1])(s, t[None, :]))
        lo, hi = block_bounds(problem, name)
        out[name] = _relative_margin(g, lo, hi)
    return out


def _relative_margin(g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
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
#: A check point joins where a row passes its bound between check points by more than this
#: fraction of the dense check's relative tolerance.
REFINE_FRACTION = 0.5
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
        :data:`REFINE_FRACTION` x the dense relative tolerance x the bound's magnitude.
    """
    from prs3opt.verify import RELATIVE_TOLERANCE

    lo, hi = block_bounds(problem, name)
    both = np.r_[lo, hi]
    mag = np.nanmax(np.abs(np.where(np.isfinite(both), both, np.nan)))
    tol = REFINE_FRACTION * RELATIVE_TOLERANCE * mag
    frac = np.linspace(0.0, 1.0, samples + 1)
    excess = np.maximum(g - hi[:, None], lo[:, None] - g).max(axis=0).reshape(-1, frac.size)
    return [(int(i), float(frac[int(np.argmax(excess[i]))]))
            for i in np.flatnonzero(excess.max(axis=1) > tol)]


#: A junction's check point moves to the neighbouring interval when its crossing fraction
#: comes this close to 0 or 1 (see :meth:`MultipleShootingJerk.refine`).
JUNCTION_END = 1e-6


def _junction_name(entry: tuple) -> str:
    """The name of a junction's check point (``("junction", sigma, k)``) among the NLP's
    auxiliary variables and rows."""
    return f"junction@{entry[1]!r}@{entry[2]}"


def _junction_entry(name: str) -> tuple:
    _tag, sigma, k = name.split("@")
    return ("junction", float(sigma), int(k))


def _junction_at(problem: OcpProblem, sigma: float):
    from prs3opt.junctions import junctions_of

    return next(j for j in junctions_of(problem.reference) if j.sigma == sigma)


def _aux_values(built: Built, w: np.ndarray) -> dict[str, np.ndarray]:
    """The auxiliary variables of a solution, by name (see :attr:`Built.aux`)."""
    out, start = {}, built.n_main
    for name, size in built.aux:
        out[name] = np.asarray(w[start: start + size])
        start += size
    return out


def _junction_excess(problem: OcpProblem, junction, rates: np.ndarray, t: float,
                     blocks: tuple[str, ...]) -> float:
    """How far a plan passes a junction badly: sd where sigma must stop, and the slider
    jerk's largest excess over its (backed-off) bounds from either side, m/s^3 (only with
    the jerk block in the NLP); <= 0 when it passes well."""
    from prs3opt.junctions import junction_rows

    excess = float(rates[0]) if junction.stop else -np.inf
    if junction.jerk_jump and "slider_jerk" in blocks:
        lo, hi = block_bounds(problem, "slider_jerk")
        g = np.asarray(junction_rows(problem, junction)(rates, t)).ravel()
        excess = max(excess, float(np.max(np.r_[g - np.r_[hi, hi], np.r_[lo, lo] - g])))
    return excess


def _screened(problem: OcpProblem, guess: tuple) -> tuple[str, ...]:
    """The blocks to start from: those near a bound at the guess (all, when screening is
    off or in ``time_optimal``, whose solution moves far from its reference timing)."""
    names = blocks_in_force(problem)
    if not problem.options.screening or problem.mode == "time_optimal":
        return names
    margins = block_margins(problem, *guess, names)
    return tuple(n for n in names if margins[n] < SCREEN_GUESS)


# ====================================================================== transcriptions
@dataclass
class Built:
    """A built NLP: the solver inputs and how to read its variables."""

    nlp: dict[str, ca.MX]
    bounds: ca.Function  # p -> (lbg, ubg)
    n_w: int
    n_p: int
    blocks: tuple[str, ...]
    #: (name, rows) of the constraint vector g in order: "dynamics", the blocks, "boundary".
    segments: list[tuple[str, int]]
    #: Size of the trajectory's part of the variables (the first n_main of x).
    n_main: int = 0
    #: (block, variables) of the auxiliary variables after them (:func:`aux_layout`).
    aux: list[tuple[str, int]] = field(default_factory=list)
    solvers: dict[str, ca.Function] = field(default_factory=dict)
    build_time: float = 0.0
    #: Check points added by refinement (see :meth:`Transcription.refine`), in order.
    extra: tuple = ()
    #: The junctions' rows (the ``junction@`` segments of g, in order) whose curvature the
    #: Gauss-Newton Hessian keeps (see :func:`_objective_hessian`), or None.
    curved: ca.MX | None = None
    #: ``(x, p) -> (g, jac_g_x)`` assembled from the blocks' own Jacobians where the states
    #: at the check points are affine in the variables (``track``; :func:`_affine_jacobian`),
    #: or None (IPOPT's is then CasADi's automatic one).
    jac_g: ca.Function | None = None


class Transcription(ABC):
    """A way of turning the OCP into an NLP; concrete classes share this interface."""

    #: Short name used in reports.
    name: str = ""

    @abstractmethod
    def build(self, problem: OcpProblem, blocks: tuple[str, ...]) -> Built:
        """Build the NLP (variables, objective, dynamics, the named blocks of path
        constraints and the boundary constraints)."""

    @abstractmethod
    def initial_guess(self, problem: OcpProblem, previous: Any = None) -> np.ndarray:
        """The trajectory's variables to start from (the first :meth:`main_size` of the
        NLP's; :func:`solve_ocp` adds any auxiliary ones): the reference, or an earlier
        trajectory."""

    @abstractmethod
    def trajectory(self, problem: OcpProblem, nodes: np.ndarray, jerk: np.ndarray,
                   duration: float) -> JointTrajectory | PathTrajectory:
        """The continuous trajectory of a solution, interpolated as the NLP integrates it."""

    @abstractmethod
    def guess_states(self, problem: OcpProblem, previous: Any = None) -> tuple:
        """(nodes, jerk, duration): the reference's (or an earlier trajectory's) states at
        the nodes and jerks at the midpoints, at rest at both ends; the blocks of path
        constraints are screened on them."""

    @abstractmethod
    def unpack(self, problem: OcpProblem, w: np.ndarray) -> tuple:
        """(nodes, jerk, duration) of the NLP's variable vector (auxiliary variables after
        the trajectory's first :meth:`main_size` are ignored)."""

    @abstractmethod
    def main_size(self, problem: OcpProblem) -> int:
        """The number of the trajectory's variables (the NLP's first; any auxiliary
        variables of the constraint blocks follow them)."""

    @abstractmethod
    def parameters(self, problem: OcpProblem, blocks: tuple[str, ...]) -> np.ndarray:
        """The numeric parameter vector (limits and reference samples) of a problem."""

    def solution_trajectory(self, problem: OcpProblem,
                            w: np.ndarray) -> JointTrajectory | PathTrajectory:
        """The continuous trajectory of the NLP's variable vector."""
        return self.trajectory(problem, *self.unpack(problem, w))

    def margins(self, problem: OcpProblem, w: np.ndarray,
                names: tuple[str, ...]) -> dict[str, float]:
        """The smallest relative margin of each named block on the check points of a
        solution (see :func:`block_margins`)."""
        return block_margins(problem, *self.unpack(problem, w), names)

    def refine(self, problem: OcpProblem, w: np.ndarray, built: Built) -> tuple:
        """The check points the NLP should have after a solve ``w``, beyond the grid's:
        ``built.extra`` when nothing changes (the default)."""
        return built.extra

    def aux_guess(self, problem: OcpProblem, w: np.ndarray, name: str) -> np.ndarray | None:
        """Starting values of the transcription's own auxiliary variable ``name`` on the
        solution ``w`` (None: not the transcription's, a block's)."""
        return None


class MultipleShootingJerk(Transcription):
    """Multiple shooting of the triple integrator with piecewise-constant jerk (exact).

    The continuity constraints are the exact flow of x''' = u over one interval h,
    x+ = x + h v + h^2/2 a + h^3/6 u, v+ = v + h a + h^2/2 u, a+ = a + h u; the trajectory
    between nodes is therefore the cubic that :class:`PiecewiseCubic` evaluates. Each block
    of path constraints is one mapped Function call over its points (see :func:`_points`).
    """

    name = "multiple_shooting_jerk"

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _sizes(problem: OcpProblem) -> tuple[int, int]:
        return problem.options.intervals, (1 if problem.is_path_mode else 3)

    @staticmethod
    def _flow(x: Any, v: Any, a: Any, u: Any, h: Any) -> tuple[Any, Any, Any]:
        return (x + h * v + h**2 / 2 * a + h**3 / 6 * u, v + h * a + h**2 / 2 * u, a + h * u)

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
        xn, vn, an = self._flow(x[:, :-1], v[:, :-1], a[:, :-1], jerk, h)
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
        aux = aux_layout(problem, blocks) + [(_junction_name(e), 1) for e in crossings]
        w = opti.variable(n_main + sum(size for _, size in aux))
        nodes, jerk, duration, h = self._decision(problem, opti, ref, w[:n_main])
        segments = [("dynamics", opti.ng)]
        x, v, a = nodes[:n, :], nodes[n: 2 * n, :], nodes[2 * n:, :]
        # ---- objective
        opti.minimize(self._objective(problem, x, jerk, ref, ref_jerk, duration, t_ref))
        # ---- path constraints, one mapped call per block over its points
        xm, vm, am = self._flow(x[:, :-1], v[:, :-1], a[:, :-1], jerk, h / 2)
        tn = ca.DM(np.arange(n_int + 1)).T * h
        pts = {"nodes": (ca.vertcat(nodes, ca.horzcat(jerk, jerk[:, -1])), tn),
               "mid": (ca.vertcat(xm, vm, am, jerk), (ca.DM(np.arange(n_int)).T + 0.5) * h),
               "quarters": (ca.horzcat(*(ca.vertcat(*self._flow(
                   x[:, :-1], v[:, :-1], a[:, :-1], jerk, f * h), jerk) for f in (0.25, 0.75))),
                   ca.horzcat(*((ca.DM(np.arange(n_int)).T + f) * h for f in (0.25, 0.75)))),
               "ends": (ca.vertcat(nodes[:, 1:], jerk), tn[:, 1:])}
        evs = evaluators(problem)
        offset, aux_at, limit_at = 0, n_main, n_ref
        row_bounds = {}
        affine_rows = []  # track: (block, states, times) for the constraint Jacobian
        for block in used:
            where = _points(problem, block)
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
                from prs3opt.junctions import piece_rows

                _tag, name, i, f, piece = entry
                st = ca.vertcat(*self._flow(x[:, i], v[:, i], a[:, i], jerk[:, i], f * h),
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
            segments.append((_junction_name(entry), curved[-1].shape[0]))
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
        sides where q''' jumps (see :mod:`prs3opt.junctions`). Returns the rows, as they
        stand in the NLP's constraint vector."""
        from prs3opt.junctions import junction_rows

        _tag, sigma, k = entry
        junction = _junction_at(problem, sigma)
        x, v, a, jerk = states
        xs, vs, acc = self._flow(x[0, k], v[0, k], a[0, k], jerk[0, k], u * h)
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
        from prs3opt.junctions import crossing, junctions_of

        nodes, jerk, duration = self.unpack(problem, w)
        h = duration / jerk.shape[1]
        out = []
        for junction in junctions_of(problem.reference):
            k, u = crossing(nodes, jerk, h, junction.sigma)
            _x, vs, acc = self._flow(nodes[0, k], nodes[1, k], nodes[2, k], jerk[0, k], u * h)
            out.append((junction, k, u, np.array([vs, acc, jerk[0, k]]), (k + u) * h))
        return out

    def aux_guess(self, problem: OcpProblem, w: np.ndarray, name: str) -> np.ndarray | None:
        """A junction's crossing fraction on the solution ``w`` (None for other names)."""
        if not name.startswith("junction@"):
            return None
        _tag, sigma, k = _junction_entry(name)
        from prs3opt.junctions import crossing

        nodes, jerk, duration = self.unpack(problem, w)
        k_at, u = crossing(nodes, jerk, duration / jerk.shape[1], sigma)
        return np.array([u if k_at == k else float(k_at > k)])

    def refine(self, problem: OcpProblem, w: np.ndarray, built: Built) -> tuple:
        """Path modes: a check point where a row bulges past its bound between the check
        points (:func:`bulges`: sigma's rates vary fast where a limit binds over a stretch
        of the path), and one at every junction the solution passes badly (sd > 0 where
        q'' jumps, the slider jerk past its bound from either side where q''' jumps, see
        :mod:`prs3opt.junctions`); a junction's check point moves to the next interval when
        its crossing reaches an end of its own."""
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
        u_have = _aux_values(built, w)
        n_int = problem.options.intervals
        new = {}
        for junction, k, _u, rates, t in self._crossings(problem, w):
            if junction.sigma in have:
                k0 = have[junction.sigma]
                u0 = float(u_have[_junction_name(("junction", junction.sigma, k0))][0])
                step = 1 if u0 >= 1 - JUNCTION_END else -1 if u0 <= JUNCTION_END else 0
                new[junction.sigma] = int(np.clip(k0 + step, 0, n_int - 1))
            elif _junction_excess(problem, junction, rates, t, built.blocks) > 0:
                new[junction.sigma] = k
        return tuple(points) + tuple(("junction", s, k) for s, k in sorted(new.items()))

    def _bulges(self, problem: OcpProblem, w: np.ndarray, name: str) -> list[tuple]:
        """(interval, fraction, piece) where a block's rows bulge past their bounds (path
        modes), sampled at least :data:`REFINE_SAMPLES` times per interval and at most
        :data:`REFINE_SPACING` apart (finer than the dense check's grid), each sample with
        the rows of the reference's piece it lies in (:func:`prs3opt.junctions.piece_rows`:
        exact up to the junctions); a check point keeps its piece's rows."""
        from prs3opt.junctions import piece_of, piece_rows

        nodes, jerk, duration = self.unpack(problem, w)
        n_int = jerk.shape[1]
        h = duration / n_int
        x, v, a = nodes[0:1, :-1], nodes[1:2, :-1], nodes[2:3, :-1]
        samples = max(REFINE_SAMPLES, int(np.ceil(h / REFINE_SPACING)))
        frac = np.linspace(0.0, 1.0, samples + 1)
        s = np.stack([np.vstack([*self._flow(x, v, a, jerk, f * h), jerk]) for f in frac],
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
            from prs3opt.junctions import junction_rows

            lo, hi = block_bounds(problem, "slider_jerk")
            for junction, _k, _u, rates, t in self._crossings(problem, w):
                if junction.jerk_jump:
                    g = np.asarray(junction_rows(problem, junction)(rates, t)).reshape(2, 3).T
                    out["slider_jerk"] = min(out["slider_jerk"], _relative_margin(g, lo, hi))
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
            track = ca.sum2(wts * ca.sum1(dev**2))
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


def _spline_states(c: Any, h: Any, n_int: int) -> tuple[Any, Any]:
    """Nodes (x, dx, ddx stacked) and per-interval jerk of a uniform cubic B-spline.

    ``c`` (n, N + 3) holds the control points (NumPy or CasADi); the spline's segment k
    uses c_k..c_k+3: at its start x = (c_k + 4 c_k+1 + c_k+2) / 6,
    dx = (c_k+2 - c_k) / (2 h), ddx = (c_k - 2 c_k+1 + c_k+2) / h^2, and its jerk is
    (c_k+3 - 3 c_k+2 + 3 c_k+1 - c_k) / h^3.
    """
    c0, c1, c2 = c[:, 0:n_int + 1], c[:, 1:n_int + 2], c[:, 2:n_int + 3]
    x = (c0 + 4 * c1 + c2) / 6
    v = (c2 - c0) / (2 * h)
    a = (c0 - 2 * c1 + c2) / h**2
    u = (c[:, 3:n_int + 3] - 3 * c[:, 2:n_int + 2] + 3 * c[:, 1:n_int + 1] - c[:, 0:n_int]) / h**3
    if isinstance(c, ca.MX):
        return ca.vertcat(x, v, a), u
    return np.vstack([x, v, a]), u


class BSplineJerk(MultipleShootingJerk):
    """A uniform cubic B-spline with a knot at every node.

    Its trajectories are exactly those of :class:`MultipleShootingJerk` (C2 piecewise
    cubics with knots at the nodes: piecewise-constant jerk), with control points as the
    only variables and no continuity constraints. Three equal control points at each end
    make the spline start and end at rest on the end pose (the reference's in ``track``,
    sigma = 0 and T_ref in the path modes), so the N - 3 interior control points per
    coordinate are free: n (N - 3) + 1 variables against 4 n N + 3 n + 1. The path
    constraints, objective and mode constraints are the same expressions, applied to the
    nodes and jerks the control points define.
    """

    name = "bspline"

    def _ends(self, problem: OcpProblem, ref: Any = None) -> tuple[Any, Any]:
        """The end control points (n,): the reference's end poses, or sigma's 0 and T_ref."""
        if problem.is_path_mode:
            return np.zeros(1), np.full(1, problem.reference.duration)
        if ref is not None:
            return ref[0:3, 0], ref[0:3, -1]
        q = problem.reference.evaluate(np.array([0.0, problem.reference.duration]))[0]
        return q[0], q[1]

    def main_size(self, problem: OcpProblem) -> int:  # noqa: D102
        n_int, n = self._sizes(problem)
        return n * (n_int - 3) + 1

    def _decision(self, problem: OcpProblem, opti: ca.Opti, ref: ca.MX, w: ca.MX) -> tuple:  # noqa: D102
        n_int, n = self._sizes(problem)
        start, end = (ca.DM(e) if isinstance(e, np.ndarray) else e
                      for e in self._ends(problem, ref))
        c = ca.horzcat(ca.repmat(start, 1, 3), ca.reshape(w[:-1], n, n_int - 3),
                       ca.repmat(end, 1, 3))
        duration = w[-1]
        h = self._step(problem, duration)
        nodes, jerk = _spline_states(c, h, n_int)
        return nodes, jerk, duration, h

    def _boundary(self, problem: OcpProblem, opti: ca.Opti, x: ca.MX, v: ca.MX, a: ca.MX,
                  ref: ca.MX, duration: ca.MX, t_ref: float) -> None:
        # the ends hold by construction; the mode's constraints at the interior nodes
        self._mode_constraints(problem, opti, x, v[:, 1:-1], duration, t_ref)

    def _control_points(self, problem: OcpProblem, w: np.ndarray) -> np.ndarray:
        n_int, n = self._sizes(problem)
        start, end = self._ends(problem)
        inner = np.asarray(w, dtype=float).ravel()[:-1].reshape(n, n_int - 3, order="F")
        return np.hstack([np.repeat(np.reshape(start, (n, 1)), 3, axis=1), inner,
                          np.repeat(np.reshape(end, (n, 1)), 3, axis=1)])

    def unpack(self, problem: OcpProblem, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:  # noqa: D102
        n_int, _ = self._sizes(problem)
        w = np.asarray(w, dtype=float).ravel()[: self.main_size(problem)]
        duration = float(w[-1])
        h = (problem.reference.duration if problem.mode == "track" else duration) / n_int
        nodes, jerk = _spline_states(self._control_points(problem, w), h, n_int)
        return nodes, jerk, duration

    def initial_guess(self, problem: OcpProblem, previous: Any = None) -> np.ndarray:
        """The interior control points whose x, dx, ddx at the nodes fit the
        multiple-shooting guess best in least squares (dx, ddx weighted by h, h^2)."""
        nodes, _jerk, duration = self.guess_states(problem, previous)
        n_int, n = self._sizes(problem)
        k = np.arange(n_int + 1)
        rows = np.zeros((3, n_int + 1, n_int + 3))
        for i, stencil in enumerate(([1 / 6, 4 / 6, 1 / 6], [-0.5, 0.0, 0.5], [1.0, -2.0, 1.0])):
            for j, value in enumerate(stencil):
                rows[i, k, k + j] = value
        rows = rows.reshape(3 * (n_int + 1), n_int + 3)
        h = (problem.reference.duration if problem.mode == "track" else duration) / n_int
        scale = (1.0, h, h**2)
        target = np.vstack([nodes[i * n:(i + 1) * n].T * scale[i] for i in range(3)])
        start, end = (np.reshape(e, (1, n)) for e in self._ends(problem))
        fixed = rows[:, :3].sum(axis=1, keepdims=True) * start + rows[:, -3:].sum(
            axis=1, keepdims=True) * end
        inner = np.linalg.lstsq(rows[:, 3:-3], target - fixed, rcond=None)[0]
        return np.concatenate([inner.T.ravel(order="F"), [duration]])


#: The transcriptions by name.
TRANSCRIPTIONS: dict[str, type[Transcription]] = {"multiple_shooting_jerk": MultipleShootingJerk,
                                                  "bspline": BSplineJerk}


# ====================================================================== solving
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


_CACHE: OrderedDict[str, Built] = OrderedDict()
_CACHE_SIZE = 8


def clear_cache() -> None:
    """Forget every built NLP, solver and evaluator."""
    _CACHE.clear()
    _EVALUATORS.clear()


def _built(problem: OcpProblem, transcription: Transcription, blocks: tuple[str, ...],
           extra: tuple = ()) -> tuple[Built, float]:
    key = (f"{transcription.name}|{hessian_mode(problem)}|{','.join(blocks)}|{problem.key}"
           f"|{extra!r}" if problem.key else "")
    if key and key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key], 0.0
    built = (transcription.build(problem, blocks, extra) if extra
             else transcription.build(problem, blocks))
    if key:
        _CACHE[key] = built
        while len(_CACHE) > _CACHE_SIZE:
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
    at the junctions' crossings (:mod:`prs3opt.junctions`); IPOPT still converges to a KKT
    point, the Hessian only shapes its steps.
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
    :func:`_aux_guess` on the trajectory, with zero multipliers.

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
            s = np.hstack([states[k][0] for k in _points(problem, block)])
            x_part, l_part = _aux_guess(problem, name, s), np.zeros(size)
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
#: bulges it finds and the next solution bulges a little elsewhere: the shipped exercises
#: need 3 to 10 rounds.
MAX_REFINEMENTS = 12


def transcription_for(problem: OcpProblem) -> Transcription:
    """The transcription the problem's options ask for (``auto``: the B-spline).

    Raises
    ------
    ValueError
        ``phased_bspline`` asked for outside ``time_optimal``.
    """
    from prs3opt.ocp_phases import PhasedBSpline

    name = problem.options.transcription
    if name == "auto":
        name = BSplineJerk.name
    if name == PhasedBSpline.name:
        if problem.mode != "time_optimal":
            raise ValueError(f"ocp.transcription: {name!r} plans time_optimal only, not"
                             f" {problem.mode!r}; use 'bspline' or 'auto'")
        return PhasedBSpline()
    return TRANSCRIPTIONS[name]()


def solve_ocp(problem: OcpProblem, *, warm_start: OcpSolution | None = None,
              transcription: Transcription | None = None) -> OcpSolution:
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
        prev = warm_start.trajectory if warm_start else None
        w0 = tr.initial_guess(problem, prev)
        blocks = _screened(problem, tr.guess_states(problem, prev))
    built, build_time = _built(problem, tr, blocks, extra)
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
        rounds.append(_solve_once(problem, built, tr, args, warm, build_time))
        last = rounds[-1]
        if not last.stats["success"]:
            _raise_solver(rounds)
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
        kept = _kept_for_refinement(problem, tr, w, built) if extra != built.extra \
            else built.blocks
        new, build_time = _built(problem, tr, tuple(n for n in blocks_in_force(problem)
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


def _kept_for_refinement(problem: OcpProblem, tr: Transcription, w: np.ndarray,
                         built: Built) -> tuple[str, ...]:
    """The blocks a refined NLP keeps: in ``time_optimal`` (with ``ocp.screening``) those
    within :data:`SCREEN_GUESS` of a bound at the solution ``w``; the others are left out,
    checked after each solve and join again as in the screening (:func:`solve_ocp`). The
    first solve of ``time_optimal`` has every block (its solution moves far from the
    reference's timing); the refinement rounds after it stay close to it."""
    if problem.mode != "time_optimal" or not problem.options.screening:
        return built.blocks
    margins = tr.margins(problem, w, built.blocks)
    return tuple(n for n in built.blocks if margins[n] < SCREEN_GUESS)


def _raise_solver(rounds: list[_Round]) -> None:
    stats = rounds[-1].stats
    wall = sum(r.wall for r in rounds)
    raise InfeasiblePlan(
        f"the optimiser found no plan within the limits: IPOPT returned"
        f" {stats['return_status']!r} after {stats['iter_count']} iterations"
        f" ({wall:.3g} s); relax a limit or lengthen the exercise",
        limit="solver", details={"status": stats["return_status"], "stats": stats},
    )


# ====================================================================== diagnosis
_WORKSPACE_NAMES = {
    "root_argument": ("reachability", "the link cannot reach the platform joint", "m^2"),
    "stroke_min": ("stroke_min", "a slider would go below stroke_min", "m"),
    "stroke_max": ("stroke_max", "a slider would go above stroke_max", "m"),
    "link_angle_max": ("link_angle_max", "a link angle would pass link_angle_max", "rad"),
    "spherical_cone": ("spherical_cone", "a spherical joint would pass its cone", "rad"),
    "condition_max": ("condition_max", "the Jacobian's condition number would pass"
                      " condition_max", ""),
}


def _pose(q: np.ndarray) -> str:
    return f"z = {q[0]:.4g} m, alpha = {q[1]:.4g} rad, beta = {q[2]:.4g} rad"


def _raise_at(limit: str, what: str, t: np.ndarray, q: np.ndarray, i: int, value: float,
              bound: float, excess: float, unit: str) -> None:
    raise InfeasiblePlan(
        f"{limit}: {what} at reference sample {i} (t = {t[i]:.4g} s, {_pose(q[i])}):"
        f" {value:.6g} against the limit {bound:.6g}, by {excess:.4g} {unit}".rstrip(),
        limit=limit,
        details={"sample": i, "time": float(t[i]), "pose": q[i].tolist(), "value": value,
                 "bound": bound, "excess": excess},
    )


def check_feasibility(problem: OcpProblem, rate: float = 1000.0) -> None:
    """Diagnose infeasibility before the optimiser runs.

    Along the reference, sampled at ``rate`` Hz: every pose must be reachable within the
    workspace limits (in ``track`` the condition number at the start and end poses only:
    between them the plan may deviate, and the NLP bounds it); for ``time_optimal`` and
    ``shaped`` (the path is kept) every pose must lie in the patient's range of motion,
    and for ``track`` the start and end poses must; and the static forces (gravity, the
    patient load and the ankle's stiffness, at rest) must lie within the force limits: at
    every pose for the path modes, because a plan that keeps the path must be able to stop
    and hold anywhere on it, and at the start and end poses for ``track`` (where the plan
    rests; between them it may deviate).

    Raises
    ------
    InfeasiblePlan
        Naming the limit, the sample, its time and pose, the value and by how much.
    """
    ref = problem.reference
    n = max(int(np.ceil(ref.duration * rate)) + 1, 2)
    t = np.linspace(0.0, ref.duration, n)
    q = ref.evaluate(t)[0]
    _check_workspace(problem, t, q)
    _check_rom(problem, t, q)
    ends = slice(None) if problem.is_path_mode else [0, -1]
    _check_static_forces(problem, t[ends], q[ends])


def _check_workspace(problem: OcpProblem, t: np.ndarray, q: np.ndarray) -> None:
    margins = problem.robot.workspace_margins(q, problem.limits)
    if not problem.is_path_mode and "condition_max" in margins:
        ends = np.full(q.shape[0], np.inf)
        ends[[0, -1]] = margins["condition_max"][[0, -1]]
        margins["condition_max"] = ends
    for key, m in margins.items():
        bad = np.flatnonzero(~(m >= 0))
        if bad.size:
            i = int(bad[0])
            limit, what, unit = _WORKSPACE_NAMES[key]
            bound = 0.0 if key == "root_argument" else float(getattr(problem.limits, key))
            value = bound - float(m[i]) if key != "root_argument" else float(m[i])
            if key == "stroke_min":
                value = bound + float(m[i])
            _raise_at(limit, what, t, q, i, value, bound, -float(m[i]), unit)


def _check_rom(problem: OcpProblem, t: np.ndarray, q: np.ndarray) -> None:
    if problem.rom is None:
        return
    idx = np.arange(q.shape[0]) if problem.is_path_mode else np.array([0, q.shape[0] - 1])
    for col, name, (lo, hi) in ((1, "alpha", problem.rom[0]), (2, "beta", problem.rom[1])):
        v = q[idx, col]
        for bound, excess in ((lo, lo - v), (hi, v - hi)):
            bad = np.flatnonzero(excess > 1e-9)
            if bad.size:
                i = int(idx[bad[0]])
                where = "the path leaves" if problem.is_path_mode else "the reference ends outside"
                _raise_at("range_of_motion", f"{where} the patient's range of motion ({name})",
                          t, q, i, float(q[i, col]), float(bound), float(excess[bad[0]]), "rad")


def _check_static_forces(problem: OcpProblem, t: np.ndarray, q: np.ndarray) -> None:
    lo, hi = (np.asarray(b) for b in problem.limits.force_bounds())
    zeros = np.zeros_like(q)
    lv = np.asarray(load_function(problem).map(q.shape[0])(t[None, :], q.T, zeros.T)).T
    force = problem.robot.evaluate("inverse_dynamics", q, zeros, zeros, lv)[0]
    for name, excess, bound in (("force_max", force - hi, hi), ("force_min", lo - force, lo)):
        bad = np.argwhere(excess > 0)
        if bad.size:
            i, j = (int(v) for v in bad[0])
            raise InfeasiblePlan(
                f"{name}: holding the pose at reference sample {i} (t = {t[i]:.4g} s,"
                f" {_pose(q[i])}) needs {force[i, j]:.5g} N on slider {j + 1} against gravity"
                f" and the patient load alone, beyond {name} = {bound[j]:.5g} N by"
                f" {excess[i, j]:.4g} N",
                limit=name,
                details={"sample": i, "time": float(t[i]), "pose": q[i].tolist(), "slider": j + 1,
                         "value": float(force[i, j]), "bound": float(bound[j]),
                         "excess": float(excess[i, j])},
            )
