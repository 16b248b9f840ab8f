"""Optimal excitation: the periodic motion whose log identifies the parameters best.

The motion is a finite Fourier series in each of q = (z, alpha, beta) with period T,

    q_c(t) = sum_k a_ck sin(k w t) + b_ck (cos(k w t) - 1),     w = 2 pi / T,  k = 1..K,

constrained to dq(0) = ddq(0) = 0, so that it starts and ends every period at rest at the home
pose (q(0) = 0 holds by construction) and repeats seamlessly. Its quality is the information
matrix of the base regressor, A = sum_j W_j^T W_j over samples of one period, with the
columns scaled by the nominal parameters (W = Y diag(s) restricted to the structural base
parameters, :func:`structural_base`). The OCP (CasADi Opti, IPOPT with a limited-memory
Hessian) maximises log det A (D-optimal design) subject to every limit of the robot at
:data:`DESIGN_SAMPLES` samples of the period, with :data:`MARGIN` of head-room: the stroke,
slider velocity, acceleration and jerk, the platform speed, the link angle, the spherical
cone, the condition number of dH/dq (the rows of :mod:`prs3opt.ocp.condition`), the actuator
forces and the drive thrust (:mod:`prs3opt.drive`), all of the nominal robot without load.

The designed motion is then planned like every exercise: an ``expression`` reference of one
period, repeated, planned in ``track`` mode by :func:`prs3opt.pipeline.prepare`, densely
verified, and streamed as Ruckig setpoints re-checked against every limit. The condition
number of the plan's base regressor is reported next to that of a hand-written multi-sine
(:func:`multisine`, scaled to the same limits) of the same duration.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from prs3opt.drive import friction_force
from prs3opt.exceptions import InfeasiblePlan
from prs3opt.identification.options import (
    DEFAULT_DURATION,
    DEFAULT_HARMONICS,
    DEFAULT_MAX_ITER,
    DEFAULT_PERIOD,
    MAX_DURATION,
)
from prs3opt.identification.parameters import NAMES, parameter_scales
from prs3opt.identification.regressor import BaseParameters, base_parameters, thrust_regressor
from prs3opt.model.robot import Robot
from prs3opt.ocp.condition import ConditionScale, aux_guess, condition_rows

__all__ = [
    "MARGIN",
    "MAX_CONDITION",
    "DESIGN_SAMPLES",
    "START_FRACTION",
    "FourierMotion",
    "structural_base",
    "condition_number",
    "limit_margin",
    "multisine",
    "ExcitationDesign",
    "design_excitation",
    "Excitation",
    "plan_excitation",
]

#: Fraction of every limit the designed motion may use on the design grid.
MARGIN = 0.9
#: The initial guess: the multi-sine at the design's margin, times this factor (inside).
START_FRACTION = 0.7
#: Samples of one period at which the design evaluates its objective and limits.
DESIGN_SAMPLES = 160


@dataclass(frozen=True)
class FourierMotion:
    """A periodic motion at rest at home at the start of every period.

    Attributes
    ----------
    period : float
        T, s.
    a, b : numpy.ndarray, shape (3, K)
        Coefficients of sin(k w t) and of cos(k w t) - 1 for (z m, alpha rad, beta rad).
    """

    period: float
    a: np.ndarray
    b: np.ndarray

    @property
    def harmonics(self) -> int:
        """K."""
        return int(self.a.shape[1])

    @staticmethod
    def basis(period: float, harmonics: int, t: np.ndarray) -> np.ndarray:
        """(4, N, 2K): rows of q, dq, ddq, dddq per unit coefficient, [sin..., cos - 1...]."""
        w = 2 * math.pi / period
        k = np.arange(1, harmonics + 1)
        ph = np.outer(np.asarray(t, dtype=float), k * w)
        s, c = np.sin(ph), np.cos(ph)
        kw = k * w
        return np.stack([
            np.hstack([s, c - 1.0]),
            np.hstack([kw * c, -kw * s]),
            np.hstack([-(kw**2) * s, -(kw**2) * c]),
            np.hstack([-(kw**3) * c, kw**3 * s]),
        ])

    def coefficients(self) -> np.ndarray:
        """(2K, 3) stacked [a; b] (columns z, alpha, beta)."""
        return np.vstack([self.a.T, self.b.T])

    @classmethod
    def from_coefficients(cls, period: float, coefficients: np.ndarray) -> FourierMotion:
        """Inverse of :meth:`coefficients`."""
        c = np.asarray(coefficients, dtype=float)
        k = c.shape[0] // 2
        return cls(float(period), c[:k].T.copy(), c[k:].T.copy())

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """q, dq, ddq, dddq at times t (N,), each (N, 3)."""
        basis = self.basis(self.period, self.harmonics, np.mod(t, self.period))
        c = self.coefficients()
        return tuple(basis[i] @ c for i in range(4))

    def scaled(self, factor: float) -> FourierMotion:
        """The same motion with every amplitude times factor."""
        return FourierMotion(self.period, self.a * factor, self.b * factor)

    def expressions(self) -> tuple[str, str, str]:
        """(z, alpha, beta) as expressions of t for an ``expression`` reference."""
        w = 2 * math.pi / self.period
        out = []
        for c in range(3):
            terms = []
            for k in range(self.harmonics):
                arg = f"{float((k + 1) * w)!r}*t"
                sa, sb = float(self.a[c, k]), float(self.b[c, k])
                if sa != 0.0:
                    terms.append(f"{sa!r}*sin({arg})")
                if sb != 0.0:
                    terms.append(f"{sb!r}*(cos({arg})-1)")
            out.append(" + ".join(terms).replace("+ -", "- ") if terms else "0")
        return out[0], out[1], out[2]

    def to_dict(self) -> dict[str, Any]:
        """For report.json."""
        return {"period_s": self.period, "harmonics": self.harmonics,
                "frequencies_hz": [(k + 1) / self.period for k in range(self.harmonics)],
                "sin_coefficients": {"z_m": self.a[0].tolist(), "alpha_rad": self.a[1].tolist(),
                                     "beta_rad": self.a[2].tolist()},
                "cos_minus_one_coefficients": {"z_m": self.b[0].tolist(),
                                               "alpha_rad": self.b[1].tolist(),
                                               "beta_rad": self.b[2].tolist()},
                "expressions": dict(zip(("z", "alpha", "beta"), self.expressions(),
                                        strict=True))}


def structural_base(robot: Robot, *, samples: int = 300, seed: int = 0) -> BaseParameters:
    """The base parameters of the robot's model, from the regressor at random states.

    A parameter dependent here is dependent for every motion (it is a combination of the others
    in the model itself); the design and the condition numbers use the independent ones.
    """
    rng = np.random.default_rng(seed)
    q = rng.uniform([-0.02, -0.3, -0.3], [0.02, 0.3, 0.3], (samples, 3))
    dq = rng.normal(0.0, 0.5, (samples, 3))
    ddq = rng.normal(0.0, 3.0, (samples, 3))
    Y = thrust_regressor(robot).evaluate(q, dq, ddq)
    return base_parameters(Y.reshape(-1, len(NAMES)), parameter_scales(robot.config))


def condition_number(robot: Robot, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                     base: BaseParameters | None = None) -> float:
    """Condition number (2-norm) of the stacked base regressor along a motion.

    The regressor's columns are scaled by the nominal parameters and restricted to the
    structural base set (:func:`structural_base`): kappa = sigma_max / sigma_min of
    W_base = Y[:, :, base] diag(s_base) stacked over the samples (N, 3) of q, dq, ddq.
    """
    base = base or structural_base(robot)
    Y = thrust_regressor(robot).evaluate(q, dq, ddq).reshape(-1, len(NAMES))
    w = Y[:, list(base.independent)] * parameter_scales(robot.config)[list(base.independent)]
    s = np.linalg.svd(w, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else math.inf


def _limit_values(robot: Robot, q, dq, ddq, dddq) -> dict[str, np.ndarray]:
    """Every limited quantity along a motion, as (value, bound) ratios (<= 1: inside)."""
    lim, drive = robot.limits, robot.config.drive
    sm = robot.slider_motion(q, dq, ddq, dddq)
    k = robot.inverse_kinematics(q[:, 0], q[:, 1], q[:, 2])
    mid = 0.5 * (lim.stroke_min + lim.stroke_max)
    half = 0.5 * (lim.stroke_max - lim.stroke_min)
    out = {"stroke": np.abs(sm.H - mid) / half}
    for key, val in (("slider_velocity", sm.dH), ("slider_acceleration", sm.ddH),
                     ("slider_jerk", sm.dddH), ("link_angle_max", k.theta),
                     ("spherical_cone", k.cone)):
        bound = getattr(lim, key)
        if bound is not None:
            out[key] = np.abs(val) / bound
    if lim.platform_speed is not None:
        out["platform_speed"] = np.linalg.norm(sm.omega, axis=1) / lim.platform_speed
    if lim.condition_max is not None:
        out["condition_max"] = robot.condition_number(k.jacobian) / lim.condition_max
    force = robot.inverse_dynamics(q, dq, ddq)
    lo, hi = (np.asarray(v) for v in lim.force_bounds())
    with np.errstate(divide="ignore", invalid="ignore"):
        out["force"] = np.nan_to_num(np.maximum(force / hi, force / lo), nan=0.0)
    out["drive_thrust"] = np.abs(robot.drive_thrust(q, dq, ddq)) / drive.force_limit
    return out


def limit_margin(robot: Robot, motion: FourierMotion, samples: int = 2000) -> tuple[float, str]:
    """The largest fraction of a limit the motion uses over one period, and which limit."""
    t = np.linspace(0.0, motion.period, samples, endpoint=False)
    vals = _limit_values(robot, *motion.sample(t))
    key = max(vals, key=lambda k: float(np.max(vals[k])))
    return float(np.max(vals[key])), key


def multisine(robot: Robot, period: float, harmonics: int, *, margin: float = MARGIN
              ) -> FourierMotion:
    """A hand-written multi-sine of the same form, scaled to use ``margin`` of the limits.

    Every coordinate gets equal sine amplitudes on the odd harmonics and equal cosine
    amplitudes on the even ones (z, alpha, beta offset by one harmonic each), with the
    first harmonic's sine and the second's cosine corrected so that dq(0) = ddq(0) = 0; then
    the whole motion is scaled by bisection until its largest limit fraction is ``margin``.
    """
    k = np.arange(1, harmonics + 1)
    a = np.zeros((3, harmonics))
    b = np.zeros((3, harmonics))
    amp = np.array([0.01, 0.1, 0.1])
    for c in range(3):
        odd = (k + c) % 2 == 1
        a[c, odd] = amp[c] / k[odd]
        b[c, ~odd] = amp[c] / k[~odd]
        # dq(0) = sum a_k k w = 0 and ddq(0) = -sum b_k k^2 w^2 = 0
        a[c, 0] -= float(np.sum(a[c] * k))
        if harmonics > 1:
            b[c, 1] -= float(np.sum(b[c] * k**2)) / 4.0
    base = FourierMotion(float(period), a, b)
    lo, hi = 0.0, 1.0
    while limit_margin(robot, base.scaled(hi))[0] < margin:
        lo, hi = hi, 2.0 * hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if limit_margin(robot, base.scaled(mid))[0] <= margin else (lo, mid)
    return base.scaled(lo)


@dataclass(frozen=True)
class ExcitationDesign:
    """The solved experiment design.

    Attributes
    ----------
    motion : FourierMotion
        The designed period.
    start : FourierMotion
        The initial guess (the multi-sine).
    log_det : float
        log det of the scaled base information matrix per sample at the solution.
    status : str
        IPOPT's return status.
    iterations : int
        IPOPT iterations.
    solve_time : float
        Seconds.
    """

    motion: FourierMotion
    start: FourierMotion
    log_det: float
    status: str
    iterations: int
    solve_time: float


def _information(robot: Robot, base: BaseParameters, norms: np.ndarray) -> ca.Function:
    """(q, dq, ddq) -> W^T W (flattened) at one sample, W = Y[:, base] diag(s / norms).

    Dividing the scaled columns by constants (``norms``: their RMS along the initial guess)
    shifts log det by a constant only, so the optimum is that of the nominal scaling; it
    keeps the Cholesky factorisation of the objective well conditioned.
    """
    f = thrust_regressor(robot).function
    q, dq, ddq = (ca.SX.sym(n, 3) for n in ("q", "dq", "ddq"))
    ind = list(base.independent)
    s = ca.DM(parameter_scales(robot.config)[ind] / norms)
    w = f(q, dq, ddq)[:, ind] @ ca.diag(s)
    return ca.Function("information", [q, dq, ddq], [ca.reshape(w.T @ w, -1, 1)])


def _column_norms(robot: Robot, base: BaseParameters, motion: FourierMotion,
                  t: np.ndarray) -> np.ndarray:
    """RMS of each scaled base column along a motion (per sample)."""
    q, dq, ddq, _ = motion.sample(t)
    ind = list(base.independent)
    Y = thrust_regressor(robot).evaluate(q, dq, ddq)[:, :, ind]
    Y = Y * parameter_scales(robot.config)[ind]
    return np.sqrt(np.mean(np.sum(Y**2, axis=1), axis=0)) + 1e-300


def _log_det(n: int) -> ca.Function:
    a = ca.SX.sym("A", n, n)
    r = ca.chol(0.5 * (a + a.T) + 1e-12 * ca.SX.eye(n))
    return ca.Function("log_det", [a], [2.0 * ca.sum1(ca.log(ca.diag(r)))])


def design_excitation(robot: Robot, *, period: float, harmonics: int,
                      samples: int = DESIGN_SAMPLES, margin: float = MARGIN,
                      max_iter: int = 150, verbose: bool = False) -> ExcitationDesign:
    """Solve the D-optimal experiment design over one period (see the module's docstring).

    Parameters
    ----------
    robot : Robot
        The nominal robot (its limits and parameters).
    period : float
        T, s.
    harmonics : int
        K.
    samples : int
        Design grid over one period.
    margin : float
        Fraction of every limit the motion may use on the grid.
    max_iter : int
        IPOPT iterations.
    verbose : bool
        Print IPOPT's iterations.

    Raises
    ------
    InfeasiblePlan
        When IPOPT finds no motion within the limits.
    """
    started = time.perf_counter()
    base = structural_base(robot)
    start = multisine(robot, period, harmonics, margin=margin).scaled(START_FRACTION)
    lim, drive = robot.limits, robot.config.drive
    t = np.linspace(0.0, period, samples, endpoint=False)
    basis = FourierMotion.basis(period, harmonics, t)
    at0 = FourierMotion.basis(period, harmonics, np.zeros(1))

    opti = ca.Opti()
    c = opti.variable(2 * harmonics, 3)
    q, dq, ddq, dddq = ((ca.DM(basis[i]) @ c).T for i in range(4))  # each 3 x M
    norms = _column_norms(robot, base, start, t)
    info = _information(robot, base, norms).map(samples)
    n = base.rank
    a_mat = ca.reshape(ca.sum2(info(q, dq, ddq)), n, n) / samples
    opti.minimize(-_log_det(n)(a_mat))

    h, dh, ddh, dddh, omega = robot.function("derivatives").map(samples)(q, dq, ddq, dddq)
    kin = robot.function("kinematics").map(samples)(q)
    theta, cone, jac = kin[4], kin[6], kin[7]
    force = robot.function("inverse_dynamics").map(samples)(q, dq, ddq, ca.DM.zeros(25, 1))
    mid = 0.5 * (lim.stroke_min + lim.stroke_max)
    half = 0.5 * (lim.stroke_max - lim.stroke_min) * margin
    opti.subject_to(opti.bounded(mid - half, ca.vec(h), mid + half))
    for key, val in (("slider_velocity", dh), ("slider_acceleration", ddh),
                     ("slider_jerk", dddh), ("link_angle_max", theta)):
        bound = getattr(lim, key)
        if bound is not None:
            opti.subject_to(opti.bounded(-margin * bound, ca.vec(val), margin * bound))
    if lim.spherical_cone is not None:
        opti.subject_to(ca.vec(cone) <= margin * lim.spherical_cone)
    if lim.platform_speed is not None:
        opti.subject_to(ca.sum1(omega**2) <= (margin * lim.platform_speed) ** 2)
    lo, hi = lim.force_bounds()
    for j in range(3):
        if math.isfinite(hi[j]):
            opti.subject_to(force[j, :] <= margin * hi[j])
        if math.isfinite(lo[j]):
            opti.subject_to(force[j, :] >= margin * lo[j])
    thrust = force + drive.reflected_inertia() * ddh + friction_force(
        dh, drive.viscous_friction, drive.coulomb_friction)
    opti.subject_to(opti.bounded(-margin * drive.force_limit, ca.vec(thrust),
                                 margin * drive.force_limit))
    tau = None
    if lim.condition_max is not None:
        scale = ConditionScale.of(robot)
        tau = opti.variable(samples)
        jsym, tsym = ca.SX.sym("J", 9), ca.SX.sym("tau")
        rows = ca.Function("cond", [jsym, tsym],
                           [condition_rows(jsym, tsym, margin * lim.condition_max, scale)])
        opti.subject_to(ca.vec(rows.map(samples)(jac, tau.T)) >= 0)
        opti.subject_to(tau >= 0)
    opti.subject_to(ca.DM(at0[1]) @ c == 0)
    opti.subject_to(ca.DM(at0[2]) @ c == 0)

    opti.set_initial(c, start.coefficients())
    if tau is not None:
        q0 = basis[0] @ start.coefficients()
        opti.set_initial(tau, aux_guess(robot, q0, margin * lim.condition_max, scale))
    opti.solver("ipopt", {"print_time": False, "ipopt.sb": "yes", "expand": False,
                          "show_eval_warnings": False},
                {"print_level": 5 if verbose else 0, "max_iter": max_iter, "tol": 1e-6,
                 "hessian_approximation": "limited-memory", "acceptable_tol": 1e-4,
                 "acceptable_iter": 5})
    try:
        sol = opti.solve()
        status = sol.stats()["return_status"]
        coef = sol.value(c)
        iters = int(sol.stats()["iter_count"])
    except RuntimeError as err:
        stats = opti.stats()
        status = stats["return_status"]
        iters = int(stats.get("iter_count", 0))
        coef = opti.debug.value(c)
        if status not in ("Maximum_Iterations_Exceeded", "Solved_To_Acceptable_Level"):
            raise InfeasiblePlan(f"excitation design: IPOPT {status} after {iters}"
                                 " iterations: no periodic motion within the limits was"
                                 " found") from err
    motion = FourierMotion.from_coefficients(period, np.asarray(coef).reshape(-1, 3))
    values = info(*[ca.DM(basis[i] @ motion.coefficients()).T for i in range(3)])
    logdet = float(_log_det(n)(ca.reshape(ca.sum2(values), n, n) / samples)
                   + 2.0 * np.sum(np.log(norms)))
    return ExcitationDesign(motion, start, logdet, status, iters, time.perf_counter() - started)

#: OCP intervals of the track plan per period of the highest harmonic.
INTERVALS_PER_CYCLE = 8


@dataclass(frozen=True, eq=False)
class Excitation:
    """A designed excitation, planned and verified, with its conditioning.

    Attributes
    ----------
    design : ExcitationDesign
        The OCP's result.
    plan : RobotPlan
        The verified plan with its verified setpoints (plan.csv, setpoints.csv).
    multisine : FourierMotion
        The hand-written comparison (same period, harmonics and margin).
    condition : float
        Condition number of the plan's scaled base regressor (at 100 Hz).
    multisine_condition : float
        Same for the multi-sine over the same duration.
    base : BaseParameters
        The structural base parameters used.
    """

    design: ExcitationDesign
    plan: Any
    multisine: FourierMotion
    condition: float
    multisine_condition: float
    base: BaseParameters

    def report(self) -> dict[str, Any]:
        """report.json: the plan's report with an ``excitation`` section."""
        rep = self.plan.report()
        d = self.design
        rep["excitation"] = {
            "objective": "maximise log det of the base regressor's information matrix"
                         " (D-optimal), columns scaled by the nominal parameters",
            "motion": d.motion.to_dict(),
            "repetitions": int(round(self.plan.plan.problem.reference.duration
                                     / d.motion.period)),
            "duration_s": self.plan.plan.duration,
            "log_det_per_sample": d.log_det,
            "ipopt_status": d.status, "ipopt_iterations": d.iterations,
            "design_time_s": d.solve_time,
            "base_parameters": [NAMES[i] for i in self.base.independent],
            "not_identifiable": [NAMES[i] for i in self.base.dependent],
            "condition_number": self.condition,
            "multisine_condition_number": self.multisine_condition,
            "multisine_binding_limit": limit_margin(self.plan.plan.problem.robot,
                                                    self.multisine)[1],
            "multisine": self.multisine.to_dict(),
            "margin": MARGIN,
        }
        return rep


def _check_options(duration: float, period: float, harmonics: int, max_iter: int) -> int:
    from prs3opt.exceptions import ConfigError

    if not 0 < period <= duration <= MAX_DURATION:
        raise ConfigError(f"excitation options: --duration {duration:g} s, --period {period:g}"
                          f" s: need 0 < period <= duration <= {MAX_DURATION:g} s")
    reps = duration / period
    if abs(reps - round(reps)) > 1e-9:
        raise ConfigError(f"excitation options: --duration {duration:g} s is not a whole number"
                          f" of periods of {period:g} s")
    if not 1 <= harmonics <= 20:
        raise ConfigError(f"excitation options: --harmonics {harmonics}: allowed 1 to 20")
    if not 1 <= max_iter <= 100_000:
        raise ConfigError(f"excitation options: --max-iter {max_iter}: allowed 1 to 100000")
    return int(round(reps))


#: Largest regressor condition number of an excitation that identifies the base parameters
#: (the shipped design: about 3e4; the multi-sines of 3 to 7 harmonics: 6e5 to 3e6).
MAX_CONDITION = 1e10


def _check_richness(robot: Robot, period: float, harmonics: int, base: BaseParameters
                    ) -> None:
    """Refuse a number of harmonics too small to excite every base parameter: the hand-written
    multi-sine of those harmonics must have a regressor condition number of at most
    :data:`MAX_CONDITION` (with 1 or 2 harmonics it is infinite on the paper's robot, and the
    design then ends near 1e167 after about 45 s of IPOPT)."""
    from prs3opt.exceptions import ConfigError

    ms = multisine(robot, period, harmonics)
    q, dq, ddq, _ = ms.sample(np.arange(0.0, period, 0.01))
    kappa = condition_number(robot, q, dq, ddq, base)
    if not kappa <= MAX_CONDITION:
        raise ConfigError(
            f"excitation options: --harmonics {harmonics}: so few harmonics do not excite every"
            f" base parameter (the multi-sine's regressor condition number is {kappa:.3g},"
            f" at most {MAX_CONDITION:.0e} identifies them); use --harmonics 3 or more")


def plan_excitation(robot: Robot, *, duration: float = DEFAULT_DURATION,
                    period: float = DEFAULT_PERIOD, harmonics: int = DEFAULT_HARMONICS,
                    max_iter: int = DEFAULT_MAX_ITER, samples: int = DESIGN_SAMPLES
                    ) -> Excitation:
    """Design the excitation, plan it through the pipeline and compare its conditioning.

    Parameters
    ----------
    robot : Robot
        The nominal robot (loaded from a file: the plan's exercise names that file).
    duration : float
        Length of the excitation, a whole number of periods, at most 60 s.
    period : float
        Period of the Fourier series, s.
    harmonics : int
        Number of harmonics.
    max_iter : int
        IPOPT iterations of the design.
    samples : int
        Design grid over one period.

    Raises
    ------
    ConfigError
        Bad options or robot file.
    InfeasiblePlan, VerificationError
        When the design or its plan fails (nothing is written).
    """
    from prs3opt.exercise import PlanningExercise
    from prs3opt.pipeline import prepare

    reps = _check_options(duration, period, harmonics, max_iter)
    base = structural_base(robot)
    _check_richness(robot, period, harmonics, base)
    design = design_excitation(robot, period=period, harmonics=harmonics, samples=samples,
                               max_iter=max_iter)
    z, alpha, beta = design.motion.expressions()
    cycle = period / harmonics
    intervals = int(min(4000, max(20, math.ceil(INTERVALS_PER_CYCLE * duration / cycle))))
    ex = PlanningExercise.model_validate({
        "name": "excitation", "description": "optimal excitation for identification",
        "robot": robot.config.source if robot.config.source != "<memory>" else robot.config.name,
        "mode": "track", "repetitions": reps,
        "reference": {"type": "expression", "duration": period, "z": z, "alpha": alpha,
                      "beta": beta},
        "ocp": {"intervals": intervals}})
    rp = prepare(ex, robot=robot)
    d = rp.plan.dense
    step = max(1, int(round(0.01 * (d.t.size - 1) / max(d.t[-1], 1e-12))))
    kappa = condition_number(robot, d.q[::step], d.dq[::step], d.ddq[::step], base)
    ms = multisine(robot, period, harmonics)
    t = np.arange(0.0, duration, 0.01)
    q, dq, ddq, _ = ms.sample(t)
    return Excitation(design, rp, ms, kappa, condition_number(robot, q, dq, ddq, base), base)
