"""The public robot object: kinematics, workspace checks and dynamics of one robot config."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from prs3opt.config import Limits, RobotConfig, load_robot_config
from prs3opt.exceptions import KinematicsError, Prs3Error, WorkspaceError
from prs3opt.limits import nominal_bounds
from prs3opt.limits import spec as limit_spec
from prs3opt.model.cache import compiled_functions
from prs3opt.model.dynamics import LOAD_SIZE
from prs3opt.model.load import Load
from prs3opt.model.symbolic import SymbolicModel, symbolic_model
from prs3opt.tape import Tape

__all__ = ["Robot", "load_robot", "InverseKinematics", "ForwardKinematics", "SliderMotion"]

#: Residual below which forward kinematics counts as converged, m.
FK_TOLERANCE = 1e-12


@dataclass(frozen=True)
class InverseKinematics:
    """Inverse kinematics at N poses. Arrays (N,) or (N, 3) per leg; SI units."""

    x: np.ndarray  # m, parasitic
    y: np.ndarray  # m, parasitic
    gamma: np.ndarray  # rad, parasitic spin about z
    H: np.ndarray  # (N, 3) slider heights, m
    theta: np.ndarray  # (N, 3) link angles to the rails, rad
    root_argument: np.ndarray  # (N, 3) L^2 - (R - rho_i)^2, m^2 (negative: unreachable)
    cone: np.ndarray  # (N, 3) angle between link and platform normal, rad
    jacobian: np.ndarray  # (N, 3, 3) dH/dq


@dataclass(frozen=True)
class ForwardKinematics:
    """Forward kinematics at N slider positions; arrays (N,)."""

    z: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    x: np.ndarray
    y: np.ndarray
    gamma: np.ndarray
    residual: np.ndarray  # max |H(q) - H| per sample, m

    @property
    def q(self) -> np.ndarray:
        """(N, 3) array of (z, alpha, beta)."""
        return np.column_stack([self.z, self.alpha, self.beta])


@dataclass(frozen=True)
class SliderMotion:
    """Slider heights and their time derivatives, (N, 3) each, and omega (N, 3)."""

    H: np.ndarray  # m
    dH: np.ndarray  # m/s
    ddH: np.ndarray  # m/s^2
    dddH: np.ndarray  # m/s^3
    omega: np.ndarray  # platform angular velocity in G, rad/s


def _rows(a: np.ndarray | float, width: int) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1 and width > 1 and arr.size == width:
        arr = arr.reshape(1, width)
    return np.atleast_2d(arr).reshape(-1, width)


def _q(z, alpha, beta) -> np.ndarray:
    z, alpha, beta = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(v, dtype=float)) for v in (z, alpha, beta))
    )
    return np.column_stack([z.ravel(), alpha.ravel(), beta.ravel()])


class Robot:
    """A 3-PRS robot: one config, its cached symbolic model and numeric evaluation.

    Parameters
    ----------
    config : RobotConfig
        The validated robot config.
    compiled : bool, optional
        Evaluate dynamics on the compiled path where a C compiler exists (default True);
        False always uses the CasADi virtual machine.

    Examples
    --------
    >>> from prs3opt import load_robot
    >>> robot = load_robot("paper")
    >>> k = robot.inverse_kinematics(0.0, 0.0, 0.0)
    >>> round(float(k.H[0, 0]), 4)
    0.2291
    """

    def __init__(self, config: RobotConfig, *, compiled: bool = True) -> None:
        self.config = config
        self.model: SymbolicModel = symbolic_model(config)
        self._use_compiled = compiled
        self._compiled: dict | None = None
        self._compiled_tried = False
        self._maps: dict[tuple[str, int], ca.Function] = {}
        self._fk: dict[str, ca.Function] = {}
        self._tapes: dict[str, Tape] = {}

    # ------------------------------------------------------------------ evaluation
    @property
    def limits(self) -> Limits:
        """The robot's limits from its config."""
        return self.config.limits

    @property
    def compiled(self) -> dict | None:
        """The compiled Functions, or None (no compiler, or compiled=False)."""
        if self._use_compiled and not self._compiled_tried:
            self._compiled_tried = True
            self._compiled = compiled_functions(self.model)
        return self._compiled if self._use_compiled else None

    def function(self, name: str) -> ca.Function:
        """The named symbolic ``casadi.Function`` (virtual machine)."""
        return self.model.functions[name]

    def tape(self, name: str) -> Tape:
        """The named Function's instructions run by NumPy (:class:`~prs3opt.tape.Tape`):
        the dense check's own evaluator, independent of the compiled libraries and of
        CasADi's virtual machine. ``"load_sensitivity"`` is dF/dload
        (``(q, dq, ddq, load) -> (3 x LOAD_SIZE)``, column-major), for the check between
        samples (:mod:`prs3opt.between_samples`)."""
        if name not in self._tapes:
            self._tapes[name] = Tape(self._load_sensitivity() if name == "load_sensitivity"
                                     else self.model.functions[name])
        return self._tapes[name]

    def _load_sensitivity(self) -> ca.Function:
        """``load_sensitivity(q, dq, ddq, load) -> dF/dload`` (3 x LOAD_SIZE, dense, N per
        unit of each load entry): the forces are affine in the wrench's entries."""
        f = self.model.functions["inverse_dynamics"]
        q, dq, ddq = (ca.SX.sym(n, 3) for n in ("q", "dq", "ddq"))
        lv = ca.SX.sym("load", LOAD_SIZE)
        jac = ca.densify(ca.jacobian(f(q, dq, ddq, lv), lv))
        return ca.Function("load_sensitivity", [q, dq, ddq, lv], [jac])

    def evaluate(self, name: str, *inputs: np.ndarray, compiled: bool | None = None) -> list:
        """Evaluate a model Function over samples.

        Parameters
        ----------
        name : str
            Function name (``kinematics``, ``derivatives``, ``inverse_dynamics``, ...).
        *inputs : array_like
            One array per input, shape (N, n_i); an (n_i,) array is used for every sample.
        compiled : bool, optional
            Force (True) or avoid (False) the compiled path; default: compiled where possible.

        Returns
        -------
        list of numpy.ndarray
            One (N, m_j) array per output.
        """
        fun = self.model.functions[name]
        use = self.compiled is not None if compiled is None else compiled
        if use and self.compiled is not None and name in self.compiled:
            return self.compiled[name](*inputs)
        rows = [_rows(a, fun.nnz_in(i)) for i, a in enumerate(inputs)]
        n = max(r.shape[0] for r in rows)
        key = (name, n)
        if key not in self._maps:
            if len(self._maps) > 64:
                self._maps.clear()
            self._maps[key] = fun.map(n)
        out = self._maps[key](*[r.T for r in rows])
        out = out if isinstance(out, tuple | list) else [out]
        return [np.asarray(o).T.reshape(n, -1) for o in out]

    def load_vectors(self, load: Load | None, n: int, t: np.ndarray | None = None,
                     q: np.ndarray | None = None, dq: np.ndarray | None = None) -> np.ndarray:
        """Load vectors (N, LOAD_SIZE) for a load (None: no load) at times t, poses q and
        rates dq (the ankle's passive moment depends on them); (LOAD_SIZE,) when constant."""
        if load is None or load.is_empty:
            return np.zeros(LOAD_SIZE)
        if load.wrench is not None and t is None:
            raise Prs3Error("this load has a wrench that depends on time: pass the times t")
        if load.has_ankle and q is None:
            raise Prs3Error("this load has an ankle spring and damper: pass the poses q")
        if load.wrench is None and not load.has_ankle:
            return load.vectors(np.zeros(1))[0]
        tt = np.zeros(n) if t is None else np.asarray(t, dtype=float).reshape(-1)
        return load.vectors(tt, q, dq)

    # ------------------------------------------------------------------ kinematics
    def inverse_kinematics(self, z, alpha, beta) -> InverseKinematics:
        """Inverse kinematics: parasitic motion, slider heights and link angles.

        Parameters
        ----------
        z : float or array_like
            Platform height above home, m.
        alpha, beta : float or array_like
            Rotations about x and y, rad.
        """
        q = _q(z, alpha, beta)
        x, y, gamma, h, theta, arg, cone, jac = self.evaluate("kinematics", q, compiled=False)
        return InverseKinematics(
            x[:, 0], y[:, 0], gamma[:, 0], h, theta, arg, cone, jac.reshape(-1, 3, 3)
        )

    def jacobian(self, z, alpha, beta) -> np.ndarray:
        """dH/dq at the poses, shape (N, 3, 3) (rows: sliders; columns: z, alpha, beta)."""
        return self.inverse_kinematics(z, alpha, beta).jacobian

    def slider_motion(self, q, dq, ddq, dddq=None) -> SliderMotion:
        """H and its derivatives along a motion given by q and its derivatives, (N, 3) each."""
        q = _rows(q, 3)
        dddq = np.zeros_like(q) if dddq is None else dddq
        h, dh, ddh, dddh, omega = self.evaluate("derivatives", q, dq, ddq, dddq)
        return SliderMotion(h, dh, ddh, dddh, omega)

    def condition_number(self, jacobian: np.ndarray) -> np.ndarray:
        """Condition number (2-norm) of dH/dq as it is, (N,); inf where it is singular or NaN.

        dH/dq mixes units (m/m in the z column, m/rad in the angle columns), so the value
        depends on them: 9.43 at the paper robot's home pose, rising towards singularity.
        """
        good = np.isfinite(jacobian).all(axis=(1, 2))
        out = np.full(jacobian.shape[0], np.inf)
        if good.any():
            s = np.linalg.svd(jacobian[good], compute_uv=False)
            with np.errstate(divide="ignore"):
                out[good] = s[:, 0] / s[:, -1]
        return out

    def _fk_function(self, mode: str, n: int) -> ca.Function:
        key = f"{mode}{n}"
        if key not in self._fk:
            chain = self.model.chain
            target = ca.SX.sym("H", 3)
            res = ca.Function("fk_residual", [chain.q, target], [chain.H - target])
            rf = ca.rootfinder(
                "fk", "newton", res,
                {"abstol": 1e-14, "abstolStep": 1e-16, "max_iter": 30, "error_on_fail": False},
            )
            seed = ca.MX.sym("seed", 3)
            hm = ca.MX.sym("H", 3)
            step = ca.Function("fk_step", [seed, hm], [rf(seed, hm)])
            self._fk[key] = step.mapaccum(n) if mode == "previous" else step.map(n)
        return self._fk[key]

    def forward_kinematics(self, H, *, seed=None, mode: str = "previous") -> ForwardKinematics:
        """Forward kinematics: platform pose from slider heights by Newton's method.

        Parameters
        ----------
        H : array_like, shape (N, 3)
            Slider heights, m.
        seed : array_like, shape (3,), optional
            Initial guess (z, alpha, beta) for the first sample; default the home pose.
        mode : {"previous", "home"}
            Seed each sample from the previous solution (a continuous motion) or from
            ``seed`` for every sample.

        Raises
        ------
        KinematicsError
            When a sample does not converge to a residual below 1e-12 m.
        """
        if mode not in ("previous", "home"):
            raise ValueError(f"mode must be 'previous' or 'home', not {mode!r}")
        h = _rows(H, 3)
        n = h.shape[0]
        q0 = np.zeros(3) if seed is None else np.asarray(seed, dtype=float).reshape(3)
        fun = self._fk_function(mode, n)
        q = np.asarray(fun(q0, h.T)).T.reshape(n, 3)
        k = self.inverse_kinematics(q[:, 0], q[:, 1], q[:, 2])
        residual = np.abs(k.H - h).max(axis=1)
        bad = ~(residual < FK_TOLERANCE)
        if bad.any():
            i = int(np.argmax(bad))
            raise KinematicsError(
                f"forward kinematics did not converge at sample {i} (H = {h[i].tolist()} m):"
                f" residual {residual[i]:.3g} m > {FK_TOLERANCE:g} m"
            )
        return ForwardKinematics(q[:, 0], q[:, 1], q[:, 2], k.x, k.y, k.gamma, residual)

    # ------------------------------------------------------------------ dynamics
    def inverse_dynamics(self, q, dq, ddq, load: Load | None = None, t=None,
                         compiled: bool | None = None) -> np.ndarray:
        """Actuator forces F (N, 3), N, for a motion; q, dq, ddq (N, 3) ordered (z, alpha, beta).

        ``load`` is a patient :class:`~prs3opt.model.load.Load` (None: no load); ``t`` (N,) gives
        the times at which a time-varying wrench is evaluated, s.
        """
        q = _rows(q, 3)
        lv = self.load_vectors(load, q.shape[0], t, q, dq)
        return self.evaluate("inverse_dynamics", q, dq, ddq, lv, compiled=compiled)[0]

    def forward_dynamics(self, q, dq, F, load: Load | None = None, t=None,
                         compiled: bool | None = None) -> np.ndarray:
        """Accelerations ddq (N, 3) under actuator forces F (N, 3), N."""
        q = _rows(q, 3)
        lv = self.load_vectors(load, q.shape[0], t, q, dq)
        return self.evaluate("forward_dynamics", q, dq, F, lv, compiled=compiled)[0]

    def mass_matrix(self, q, load: Load | None = None) -> np.ndarray:
        """The mass matrix M(q), shape (N, 3, 3)."""
        q = _rows(q, 3)
        lv = self.load_vectors(load, q.shape[0], np.zeros(q.shape[0]), q, np.zeros_like(q))
        return self.evaluate("mass_matrix", q, lv)[0].reshape(-1, 3, 3)

    def energy(self, q, dq, load: Load | None = None, t=None) -> tuple[np.ndarray, ...]:
        """Kinetic energy T, potential energy V (J) and external power (W), each (N,)."""
        q = _rows(q, 3)
        lv = self.load_vectors(load, q.shape[0], t, q, dq)
        kin, pot, pext = self.evaluate("energy", q, dq, lv, compiled=False)
        return kin[:, 0], pot[:, 0], pext[:, 0]

    # ------------------------------------------------------------------ workspace
    def workspace_values(self, q) -> dict[str, np.ndarray]:
        """The quantity every workspace limit bounds at each pose, by the limit's key
        (:data:`prs3opt.limits.LIMITS`), (N, 3) per leg or (N,).

        Keys: ``stroke_min`` and ``stroke_max`` (H, m), ``reachability`` (L^2 - (R - rho)^2,
        m^2), ``link_angle_max`` (theta, rad, signed: the limit bounds its magnitude),
        ``spherical_cone`` (rad) and ``condition_max`` (cond(dH/dq), (N,)).
        """
        q = _rows(q, 3)
        k = self.inverse_kinematics(q[:, 0], q[:, 1], q[:, 2])
        return {"stroke_min": k.H, "stroke_max": k.H, "reachability": k.root_argument,
                "link_angle_max": k.theta, "spherical_cone": k.cone,
                "condition_max": self.condition_number(k.jacobian)}

    def workspace_margins(self, q, limits: Limits | None = None) -> dict[str, np.ndarray]:
        """Margin of every workspace limit at each pose (positive: met), (N,) each: the
        smallest over the legs of :meth:`LimitSpec.margin <prs3opt.limits.LimitSpec.margin>`
        of :meth:`workspace_values` against the limit's nominal bound.

        Keys: ``reachability`` (m^2), ``stroke_min``/``stroke_max`` (m), ``link_angle_max``
        (rad), ``spherical_cone`` (rad), ``condition_max`` (dimensionless). Dropped limits
        are left out; NaN (an unreachable pose) is -inf.
        """
        bounds = nominal_bounds(limits or self.limits)
        out = {}
        for key, v in self.workspace_values(q).items():
            if key not in bounds:
                continue
            s = limit_spec(key)
            with np.errstate(invalid="ignore"):
                m = s.margin(np.abs(v) if s.symmetric else v, bounds[key])
            m = m.min(axis=1) if m.ndim == 2 else m
            out[key] = np.where(np.isnan(m), -np.inf, m)
        return out

    def check_workspace(self, t, q, limits: Limits | None = None) -> None:
        """Raise WorkspaceError at the first sample where a workspace limit fails.

        Parameters
        ----------
        t : array_like, shape (N,)
            Times of the samples, s.
        q : array_like, shape (N, 3)
            Poses (z, alpha, beta).

        Raises
        ------
        WorkspaceError
            Naming the sample, its time and pose, the limit (its key and words, from
            :data:`prs3opt.limits.LIMITS`) and by how much it fails.
        """
        q = _rows(q, 3)
        t = np.asarray(t, dtype=float).reshape(-1)
        margins = self.workspace_margins(q, limits)
        first, which = None, None
        for key, m in margins.items():
            bad = np.flatnonzero(~(m >= 0))
            if bad.size and (first is None or bad[0] < first):
                first, which = int(bad[0]), key
        if first is None:
            return
        s = limit_spec(which)
        excess = -float(margins[which][first])
        z, a, b = q[first]
        raise WorkspaceError(
            f"sample {first} (t = {t[first]:.6g} s, z = {z:.6g} m, alpha = {a:.6g} rad,"
            f" beta = {b:.6g} rad): {s.words} ({which}, {s.quantity}) fails by"
            f" {excess:.4g} {s.unit}".rstrip(),
            index=first, time=float(t[first]), condition=which, excess=excess,
        )

    # ------------------------------------------------------------------ drive
    def drive_thrust(self, q, dq, ddq, load: Load | None = None, t=None) -> np.ndarray:
        """Drive thrust u (N, 3), N: u = F + m_r ddH + b dH + F_c s(dH) (:mod:`prs3opt.drive`).

        F is the inverse dynamics (with ``load`` at times ``t``, as in
        :meth:`inverse_dynamics`), H the slider heights along the motion q, dq, ddq (N, 3),
        and m_r, b, F_c the reflected rotor inertia and the viscous and Coulomb friction of
        the robot's ``drive:``.
        """
        from prs3opt.drive import drive_thrust

        force = self.inverse_dynamics(q, dq, ddq, load=load, t=t)
        s = self.slider_motion(q, dq, ddq)
        return drive_thrust(self.config.drive, force, s.dH, s.ddH)


def load_robot(ref: str | Path | RobotConfig, *, compiled: bool = True) -> Robot:
    """Load a robot by config name (``"paper"``), path, or from a RobotConfig."""
    cfg = ref if isinstance(ref, RobotConfig) else load_robot_config(ref)
    return Robot(cfg, compiled=compiled)
