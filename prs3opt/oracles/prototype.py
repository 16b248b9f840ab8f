"""A MuJoCo virtual prototype of the 3-PRS robot, independent of the analytic model.

The prototype plays the role ADAMS plays in the source paper: the robot is modelled as a
kinematic tree (slide -> hinge -> link for each leg, the platform as a free body) closed by
three ``connect`` equality constraints at the spherical joints (:mod:`prs3opt.oracles.mjcf`).
Everything kinematic comes from MuJoCo's own constraint machinery: the constraint residuals
``efc_pos`` and their Jacobian ``efc_J``, the accelerations of the anchor points
(``mj_rnePostConstraint`` and ``mj_objectAcceleration``), the mass matrix (``mj_fullM``) and
the bias forces (``qfrc_bias``). No module of the analytic model (:mod:`prs3opt.model`) is
used, so the two can be checked against each other.

Conventions are those of MODEL.md: base frame G with z up, rails at phi_i = 0, 120, 240 deg at
radius R, platform orientation R = Rx(alpha) Ry(beta) Rz(gamma), independent coordinates
q = (z, alpha, beta), slider heights H_i and link angles theta_i (theta = 0: the link hangs
straight down; N_i = Q_i + L (-sin(theta) e_r - cos(theta) e_z)).

MuJoCo's generalized coordinates of the tree are, per leg, the slide joint ``slide{i}``
(qpos = H_i, m) and the hinge ``hinge{i}`` (qpos = theta_i, rad), then the free joint
``platform`` (qpos = position of O2 in G, m, and the unit quaternion of R; qvel = velocity of O2
in G, m/s, and the angular velocity in the platform frame D, rad/s).
"""

from __future__ import annotations

import copy
import functools
import math

import casadi as ca
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from prs3opt.config import Payload, RobotConfig, Wrench
from prs3opt.exceptions import KinematicsError, Prs3Error
from prs3opt.expressions import to_casadi
from prs3opt.oracles.mjcf import SOLIMP, build_mjcf, home_qpos
from prs3opt.oracles.results import (
    MotionSolution,
    PoseSolution,
    PrototypeResult,
    SimulationResult,
)
from prs3opt.oracles.rotations import (
    euler_rate_columns,
    euler_rate_derivative,
    euler_rates,
    euler_xyz,
    quat_xyz,
)

__all__ = ["NEWTON_TOLERANCE", "Prototype"]

#: Largest connect-constraint residual (any component, m) accepted by :meth:`Prototype.solve_pose`.
NEWTON_TOLERANCE = 1e-13

_MAX_NEWTON_ITERATIONS = 40
_MAX_NEWTON_STEP = 0.2  # largest Newton update of any unknown (m or rad); longer steps are scaled

FloatArray = NDArray[np.float64]


def _samples(values: ArrayLike | None, n: int, name: str, width: int) -> FloatArray:
    """An (n, width) float array, zeros when ``values`` is None."""
    if values is None:
        return np.zeros((n, width))
    arr = np.asarray(values, dtype=float)
    if width == 1:
        arr = np.broadcast_to(np.atleast_1d(arr), (n,)) if arr.ndim <= 1 else arr
    if arr.shape != ((n,) if width == 1 else (n, width)):
        want = f"({n},)" if width == 1 else f"({n}, {width})"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    return arr


def _wrench_function(wrench: Wrench) -> ca.Function:
    """``t -> (force, moment)`` (6,) of the wrench, in the wrench's frame."""
    tsym = ca.SX.sym("t")
    comps = [
        to_casadi(e, {"t": tsym}, where=f"wrench.{kind}[{k}]")
        for kind, exprs in (("force", wrench.force), ("moment", wrench.moment))
        for k, e in enumerate(exprs)
    ]
    return ca.Function("wrench", [tsym], [ca.vertcat(*comps)])


def _wrench_samples(wrench: Wrench, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Force (N) and moment (N m) of the wrench at the times t, in the wrench's frame; (N, 3)."""
    fun = _wrench_function(wrench)
    values = np.array(fun.map(t.size)(t.reshape(1, -1)), dtype=float).reshape(6, t.size)
    return values[:3].T, values[3:].T


class Prototype:
    """The compiled MuJoCo prototype with exact kinematics and rigid inverse dynamics.

    Parameters
    ----------
    robot : RobotConfig
        The robot.
    payload : Payload, optional
        A rigid body fixed on the platform.

    Attributes
    ----------
    robot : RobotConfig
    payload : Payload or None
    xml : str
        The MJCF text (:func:`build_mjcf`).
    model : mujoco.MjModel
    data : mujoco.MjData
        Working data; its content is overwritten by every method.
    """

    def __init__(self, robot: RobotConfig, payload: Payload | None = None) -> None:
        self.robot = robot
        self.payload = payload
        self.xml = build_mjcf(robot, payload)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model

        def joint(name: str) -> tuple[int, int]:
            jid = m.joint(name).id
            return int(m.jnt_qposadr[jid]), int(m.jnt_dofadr[jid])

        slides = [joint(f"slide{i}") for i in range(1, 4)]
        hinges = [joint(f"hinge{i}") for i in range(1, 4)]
        self._slide_qpos = np.array([a for a, _ in slides])
        self._slide_dof = np.array([b for _, b in slides])
        self._hinge_qpos = np.array([a for a, _ in hinges])
        self._hinge_dof = np.array([b for _, b in hinges])
        self._free_qpos, self._free_dof = joint("platform")
        self._platform_body = m.body("platform").id
        fd = self._free_dof
        #: dofs of the nine unknowns (H, theta, x, y, gamma); gamma turns about the body z axis.
        self._unknown_dof = np.r_[self._slide_dof, self._hinge_dof, fd, fd + 1, fd + 5]
        self._tip_sites = [m.site(f"tip{i}").id for i in range(1, 4)]
        self._anchor_sites = [m.site(f"anchor{i}").id for i in range(1, 4)]
        g = robot.geometry
        d_home = g.base_radius - g.platform_radius
        self._home = np.r_[
            [math.sqrt(g.link_length**2 - d_home**2)] * 3,
            [math.asin(d_home / g.link_length)] * 3,
            0.0,
            0.0,
            0.0,
        ]
        self._actuation = self._actuation_matrix()

    # ---------------------------------------------------------------- internals

    def _actuation_matrix(self) -> FloatArray:
        """B (nv, 3): generalized force of unit actuator forces, from MuJoCo's transmission."""
        m, d = self.model, self.data
        d.qpos[:] = home_qpos(self.robot)
        d.qvel[:] = 0.0
        mujoco.mj_fwdPosition(m, d)
        if d.nefc != 9 or np.any(d.efc_type != mujoco.mjtConstraint.mjCNSTR_EQUALITY):
            raise Prs3Error(f"the prototype must have exactly 9 equality rows, got {d.nefc}")
        mujoco.mj_fwdVelocity(m, d)
        cols = []
        for k in range(m.nu):
            d.ctrl[:] = 0.0
            d.ctrl[k] = 1.0
            mujoco.mj_fwdActuation(m, d)
            cols.append(d.qfrc_actuator.copy())
        d.ctrl[:] = 0.0
        return np.stack(cols, axis=1)

    def _set_qpos(
        self, qpos: FloatArray, u: FloatArray, z: float, alpha: float, beta: float
    ) -> None:
        """Write the unknowns u = (H, theta, x, y, gamma) and the pose (z, alpha, beta)."""
        fa = self._free_qpos
        qpos[self._slide_qpos] = u[0:3]
        qpos[self._hinge_qpos] = u[3:6]
        qpos[fa : fa + 3] = (u[6], u[7], z)
        qpos[fa + 3 : fa + 7] = quat_xyz(alpha, beta, u[8])

    def _constraints(self) -> tuple[FloatArray, FloatArray]:
        """Connect residuals (9,) and Jacobian (9, nv) of the data's qpos (runs mj_fwdPosition)."""
        m, d = self.model, self.data
        mujoco.mj_fwdPosition(m, d)
        return d.efc_pos[:9], d.efc_J.reshape(d.nefc, m.nv)

    def _newton(
        self, z: float, alpha: float, beta: float, seed: FloatArray, where: str
    ) -> tuple[FloatArray, FloatArray, float]:
        """Solve the 9 unknowns of one pose; return (u, Jc at the solution, residual)."""
        u = seed.copy()
        err = math.inf
        for _ in range(_MAX_NEWTON_ITERATIONS):
            self._set_qpos(self.data.qpos, u, z, alpha, beta)
            res, jac = self._constraints()
            err = float(np.max(np.abs(res)))
            if err < NEWTON_TOLERANCE:
                return u, jac.copy(), err
            if not math.isfinite(err):
                break
            try:
                step = np.linalg.solve(jac[:, self._unknown_dof], -res)
            except np.linalg.LinAlgError as exc:
                raise KinematicsError(f"{where}: singular constraint Jacobian") from exc
            longest = float(np.max(np.abs(step)))
            u += step if longest <= _MAX_NEWTON_STEP else step * (_MAX_NEWTON_STEP / longest)
        raise KinematicsError(
            f"{where}: Newton did not converge (residual {err:.3g} m after"
            f" {_MAX_NEWTON_ITERATIONS} iterations, tolerance {NEWTON_TOLERANCE:g} m)"
        )

    def _solve_one(
        self, z: float, alpha: float, beta: float, seed: FloatArray | None, where: str
    ) -> tuple[FloatArray, FloatArray, float]:
        """Newton from the seed, then from the home pose; check the assembly branch."""
        try:
            u, jac, err = self._newton(z, alpha, beta, self._home if seed is None else seed, where)
        except KinematicsError:
            if seed is None:
                raise
            u, jac, err = self._newton(z, alpha, beta, self._home, where)
        if np.any(np.cos(u[3:6]) <= 0.0):
            raise KinematicsError(f"{where}: a link points upwards (theta = {u[3:6]} rad)")
        return u, jac, err

    def _rates(
        self, jac: FloatArray, known: FloatArray, rhs: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Complete a generalized velocity (or acceleration) x so that Jc x = rhs.

        Returns x and the derivatives of the nine unknowns (H, theta, x, y, gamma).
        """
        cols = self._unknown_dof
        unknown = np.linalg.solve(jac[:, cols], rhs - jac @ known)
        full = known.copy()
        full[cols] += unknown
        return full, unknown

    def _known_motion(
        self, euler: FloatArray, dq: FloatArray, ddq: FloatArray, dgamma: float
    ) -> tuple[FloatArray, FloatArray]:
        """Parts of qvel and qacc fixed by (dz, dalpha, dbeta) and (ddz, ddalpha, ddbeta).

        The gamma columns are left out (gamma is an unknown) except in the acceleration's
        velocity-product term, which needs dgamma (pass 0 for the velocity stage).
        """
        fd = self._free_dof
        e = euler_rate_columns(euler[1], euler[2])
        qvel = np.zeros(self.model.nv)
        qacc = np.zeros(self.model.nv)
        qvel[fd + 2] = dq[0]
        qvel[fd + 3 : fd + 6] = e[:, :2] @ dq[1:]
        rates = np.array([dq[1], dq[2], dgamma])
        qacc[fd + 2] = ddq[0]
        qacc[fd + 3 : fd + 6] = e[:, :2] @ ddq[1:] + euler_rate_derivative(
            euler[1], euler[2], rates
        )
        return qvel, qacc

    def _anchor_bias_acceleration(self) -> FloatArray:
        """dJc/dt qvel (9,): relative acceleration of the joint points when qacc = 0.

        Needs mj_fwdPosition and mj_fwdVelocity at the current state; uses MuJoCo's recursive
        accelerations (mj_rnePostConstraint), in which the gravity offset cancels between the two
        points of a joint.
        """
        m, d = self.model, self.data
        d.qacc[:] = 0.0
        mujoco.mj_rnePostConstraint(m, d)
        out = np.empty(9)
        acc1, acc2 = np.empty(6), np.empty(6)
        for k, (s1, s2) in enumerate(zip(self._tip_sites, self._anchor_sites, strict=True)):
            mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_SITE, s1, acc1, 0)
            mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_SITE, s2, acc2, 0)
            out[3 * k : 3 * k + 3] = acc1[3:] - acc2[3:]
        return out

    def _external(self, force: FloatArray, moment: FloatArray, wrench: Wrench) -> FloatArray:
        """Generalized force (nv,) of the wrench at the current (forwarded) pose."""
        m, d = self.model, self.data
        rot = d.xmat[self._platform_body].reshape(3, 3)
        origin = d.xpos[self._platform_body]
        if wrench.frame == "platform":
            force, moment = rot @ force, rot @ moment
        point = origin + rot @ np.asarray(wrench.point, dtype=float)
        out = np.zeros(m.nv)
        mujoco.mj_applyFT(m, d, force, moment, point, self._platform_body, out)
        return out

    def _ankle_force(self, ankle: tuple, q: FloatArray, dq: FloatArray) -> FloatArray:
        """Generalized force (nv,) of the passive ankle: a pure moment about the platform's
        x and y axes, -(K (alpha, beta) + D (dalpha, dbeta)), at the current pose."""
        (kx, ky), (dx, dy) = ankle
        moment = np.array([-(kx * q[1] + dx * dq[1]), -(ky * q[2] + dy * dq[2]), 0.0])
        rot = self.data.xmat[self._platform_body].reshape(3, 3)
        out = np.zeros(self.model.nv)
        mujoco.mj_applyFT(self.model, self.data, np.zeros(3), rot @ moment,
                          self.data.xpos[self._platform_body], self._platform_body, out)
        return out

    def _where(self, k: int, q: FloatArray, t: FloatArray | None) -> str:
        at = f" (t = {t[k]:g} s)" if t is not None else ""
        z, a, b = q[k]
        return f"sample {k}{at}, pose z = {z:g} m, alpha = {a:g} rad, beta = {b:g} rad"

    def _check_q(self, q: ArrayLike) -> FloatArray:
        arr = np.asarray(q, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ValueError(f"q must have shape (N, 3) ordered (z, alpha, beta), got {arr.shape}")
        return _samples(arr, arr.shape[0], "q", 3)

    def _motion(
        self,
        q: FloatArray,
        dq: FloatArray,
        ddq: FloatArray,
        t: FloatArray | None,
        wrench: Wrench | None,
        dynamics: bool,
        ankle: tuple | None = None,
    ) -> dict[str, FloatArray]:
        """The loop over samples: pose, rates, accelerations and optionally the dynamics."""
        m, d = self.model, self.data
        n, nv = q.shape[0], m.nv
        out = {
            key: np.zeros((n, m.nq if key == "qpos" else nv))
            for key in ("qpos", "qvel", "qacc", "qfrc_ext")
        }
        out.update(
            force=np.zeros((n, 3)),
            reaction=np.zeros((n, 9)),
            residual=np.zeros(n),
            du=np.zeros((n, 9)),
            ddu=np.zeros((n, 9)),
        )
        if wrench is not None:
            times = np.zeros(n) if t is None else t
            w_force, w_moment = _wrench_samples(wrench, times)
        full_mass = np.zeros((nv, nv))
        seed = None
        for k in range(n):
            where = self._where(k, q, t)
            u, jac, out["residual"][k] = self._solve_one(*q[k], seed, where)
            seed = u
            euler = np.array([q[k, 1], q[k, 2], u[8]])
            vel_known, _ = self._known_motion(euler, dq[k], ddq[k], 0.0)
            qvel, out["du"][k] = self._rates(jac, vel_known, np.zeros(9))
            _, acc_known = self._known_motion(euler, dq[k], ddq[k], out["du"][k, 8])
            d.qvel[:] = qvel
            mujoco.mj_fwdVelocity(m, d)
            qacc, out["ddu"][k] = self._rates(jac, acc_known, -self._anchor_bias_acceleration())
            out["qpos"][k], out["qvel"][k], out["qacc"][k] = d.qpos, qvel, qacc
            if not dynamics:
                continue
            mujoco.mj_fullM(m, d, full_mass)
            ext = (
                self._external(w_force[k], w_moment[k], wrench)
                if wrench is not None
                else np.zeros(nv)
            )
            if ankle is not None:
                ext = ext + self._ankle_force(ankle, q[k], dq[k])
            tau = full_mass @ qacc + d.qfrc_bias - ext
            sol = np.linalg.solve(np.hstack([jac.T, self._actuation]), tau)
            out["reaction"][k], out["force"][k], out["qfrc_ext"][k] = sol[:9], sol[9:], ext
        return out

    def _unpack(self, out: dict[str, FloatArray]) -> dict[str, FloatArray]:
        """Named joint quantities from qpos, qvel and qacc."""
        fa = self._free_qpos
        qpos, qvel, qacc = out["qpos"], out["qvel"], out["qacc"]
        gamma = euler_xyz(qpos[:, fa + 3 : fa + 7])[:, 2]
        return {
            "qpos": qpos,
            "qvel": qvel,
            "qacc": qacc,
            "residual": out["residual"],
            "H": qpos[:, self._slide_qpos],
            "theta": qpos[:, self._hinge_qpos],
            "parasitic": np.column_stack([qpos[:, fa], qpos[:, fa + 1], gamma]),
            "dH": qvel[:, self._slide_dof],
            "ddH": qacc[:, self._slide_dof],
            "dtheta": qvel[:, self._hinge_dof],
            "ddtheta": qacc[:, self._hinge_dof],
            "dparasitic": out["du"][:, 6:],
            "ddparasitic": out["ddu"][:, 6:],
        }

    # ---------------------------------------------------------------- public API

    def solve_pose(self, z: ArrayLike, alpha: ArrayLike, beta: ArrayLike) -> PoseSolution:
        """Solve the tree's joint configuration for platform poses (z, alpha, beta).

        x, y, gamma, H_i and theta_i are found by Newton's method on MuJoCo's connect-constraint
        residuals (9 equations, 9 unknowns), seeded from the previous sample (the home pose for
        the first one, or when the previous seed fails).

        Parameters
        ----------
        z : array_like, (N,)
            Height of the platform centre O2 above the base plane, m.
        alpha, beta : array_like, (N,)
            Rotations about x and y, rad.

        Returns
        -------
        PoseSolution

        Raises
        ------
        KinematicsError
            If a pose cannot be solved below :data:`NEWTON_TOLERANCE` or lies on the wrong
            assembly branch; the message names the sample.
        """
        zz, aa, bb = np.broadcast_arrays(
            *(np.atleast_1d(np.asarray(v, dtype=float)) for v in (z, alpha, beta))
        )
        q = self._check_q(np.column_stack([zz, aa, bb]))
        n = q.shape[0]
        qpos = np.zeros((n, self.model.nq))
        residual = np.zeros(n)
        seed = None
        for k in range(n):
            u, _, residual[k] = self._solve_one(*q[k], seed, self._where(k, q, None))
            seed = u
            qpos[k] = self.data.qpos
        fa = self._free_qpos
        return PoseSolution(
            qpos=qpos,
            H=qpos[:, self._slide_qpos],
            theta=qpos[:, self._hinge_qpos],
            parasitic=np.column_stack(
                [qpos[:, fa], qpos[:, fa + 1], euler_xyz(qpos[:, fa + 3 : fa + 7])[:, 2]]
            ),
            residual=residual,
        )

    def solve_motion(
        self, q: ArrayLike, dq: ArrayLike | None = None, ddq: ArrayLike | None = None
    ) -> MotionSolution:
        """Positions, velocities and accelerations of every joint along a platform motion.

        The rates solve Jc qvel = 0 and the accelerations Jc qacc + dJc/dt qvel = 0, with the
        platform's angular velocity omega_D = E(beta, gamma) (dalpha, dbeta, dgamma) and
        angular acceleration E (dd angles) + dE/dt (d angles).

        Parameters
        ----------
        q : array_like, (N, 3)
            Poses (z, alpha, beta): m, rad, rad.
        dq : array_like, (N, 3), optional
            Their rates, m/s and rad/s (zero if omitted).
        ddq : array_like, (N, 3), optional
            Their second derivatives, m/s^2 and rad/s^2 (zero if omitted).

        Returns
        -------
        MotionSolution

        Raises
        ------
        KinematicsError
            If a pose cannot be solved.
        """
        qq = self._check_q(q)
        n = qq.shape[0]
        out = self._motion(
            qq, _samples(dq, n, "dq", 3), _samples(ddq, n, "ddq", 3), None, None, dynamics=False
        )
        fields = self._unpack(out)
        return MotionSolution(**fields)

    def inverse_dynamics(
        self,
        t: ArrayLike,
        q: ArrayLike,
        dq: ArrayLike,
        ddq: ArrayLike,
        wrench: Wrench | None = None,
        ankle: tuple | None = None,
    ) -> PrototypeResult:
        """Exact rigid inverse dynamics: actuator forces and joint reactions along a motion.

        At each sample, M qacc + qfrc_bias - qfrc_ext = Jc^T lambda + B F is solved for the nine
        reaction components lambda and the three actuator forces F, with MuJoCo's mass matrix
        and bias forces (gravity, Coriolis, centrifugal) at the exact state. The soft
        constraint forces of the simulator are not used.

        Parameters
        ----------
        t : array_like, (N,)
            Sample times, s (used to evaluate the wrench).
        q, dq, ddq : array_like, (N, 3)
            Poses (z, alpha, beta) and their first and second time derivatives (SI).
        wrench : Wrench, optional
            External wrench on the platform; its expressions are evaluated at ``t``.
        ankle : tuple, optional
            ((K_x, K_y), (D_x, D_y)): the patient's passive ankle stiffness (N m/rad) and
            damping (N m s/rad), a moment about the platform's x and y axes.

        Returns
        -------
        PrototypeResult

        Raises
        ------
        KinematicsError
            If a pose cannot be solved.
        ConfigError
            If a wrench expression is invalid.
        """
        qq = self._check_q(q)
        n = qq.shape[0]
        tt = _samples(t, n, "t", 1)
        out = self._motion(
            qq, _samples(dq, n, "dq", 3), _samples(ddq, n, "ddq", 3), tt, wrench, dynamics=True,
            ankle=ankle,
        )
        fields = self._unpack(out)
        return PrototypeResult(
            **fields, t=tt, force=out["force"], reaction=out["reaction"], qfrc_ext=out["qfrc_ext"]
        )

    def simulate(
        self,
        t: ArrayLike,
        F: ArrayLike,
        q0: ArrayLike,
        dq0: ArrayLike | None = None,
        *,
        timestep: float = 1e-4,
        integrator: str = "RK4",
        wrench: Wrench | None = None,
        ankle: tuple | None = None,
    ) -> SimulationResult:
        """Forward-simulate the prototype driven by actuator forces.

        The start state is the exact (assembled, constraint-consistent) state of q0, dq0. The
        forces are interpolated linearly between samples and held at the middle of each step.
        The connect constraints are made stiff: solref = (2 timestep, 1) (critically damped,
        the stiffest MuJoCo allows) and solimp = (0.9999, 0.9999, ...).

        Parameters
        ----------
        t : array_like, (N,)
            Increasing sample times, s; the simulation runs from t[0] to t[-1].
        F : array_like, (N, 3)
            Actuator forces at the sample times, N.
        q0, dq0 : array_like, (3,)
            Initial pose (z, alpha, beta) and its rates (zero if omitted), SI.
        timestep : float, optional
            Largest integration step, s (each sample interval is split evenly).
        integrator : {"RK4", "implicitfast", "implicit", "Euler"}, optional
            MuJoCo integrator.
        wrench : Wrench, optional
            External wrench on the platform, evaluated at each step's start time.
        ankle : tuple, optional
            ((K_x, K_y), (D_x, D_y)): the passive ankle's moment about the platform's x and y
            axes, from the simulated pose and Euler-angle rates at each step's start.

        Returns
        -------
        SimulationResult

        Raises
        ------
        KinematicsError
            If the initial pose cannot be solved.
        """
        tt = np.asarray(t, dtype=float)
        if tt.ndim != 1 or tt.size < 2 or np.any(np.diff(tt) <= 0):
            raise ValueError("t must be an increasing 1-d array of at least 2 times")
        forces = _samples(F, tt.size, "F", 3)
        if not timestep > 0:
            raise ValueError(f"timestep must be positive, got {timestep}")
        kinds = {
            "RK4": mujoco.mjtIntegrator.mjINT_RK4,
            "Euler": mujoco.mjtIntegrator.mjINT_EULER,
            "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
            "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        }
        if integrator not in kinds:
            raise ValueError(f"integrator must be one of {sorted(kinds)}, got {integrator!r}")
        start = self.solve_motion(
            np.reshape(q0, (1, 3)), None if dq0 is None else np.reshape(dq0, (1, 3))
        )
        m = copy.deepcopy(self.model)
        m.opt.integrator = kinds[integrator]
        m.eq_solref[:] = (2.0 * timestep, 1.0)
        m.eq_solimp[:] = SOLIMP
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:], d.time = start.qpos[0], start.qvel[0], tt[0]
        qpos, qvel = np.zeros((tt.size, m.nq)), np.zeros((tt.size, m.nv))
        violation = np.zeros(tt.size)
        steps = 0
        load = None
        if wrench is not None or ankle is not None:
            wfun = None if wrench is None else _wrench_function(wrench)
            load = functools.partial(self._applied_load, wrench=wrench, wfun=wfun, ankle=ankle)
        for k in range(tt.size):
            if k > 0:
                steps += self._advance(m, d, tt[k] - tt[k - 1], forces[k - 1], forces[k], timestep,
                                       load)
            qpos[k], qvel[k] = d.qpos, d.qvel
            violation[k] = self._violation(m, d)
        fa = self._free_qpos
        euler = euler_xyz(qpos[:, fa + 3 : fa + 7])
        return SimulationResult(
            t=tt,
            q=np.column_stack([qpos[:, fa + 2], euler[:, 0], euler[:, 1]]),
            parasitic=np.column_stack([qpos[:, fa], qpos[:, fa + 1], euler[:, 2]]),
            qpos=qpos,
            qvel=qvel,
            violation=violation,
            timestep=float(timestep),
            steps=steps,
        )

    @staticmethod
    def _advance(
        m: mujoco.MjModel,
        d: mujoco.MjData,
        span: float,
        f0: FloatArray,
        f1: FloatArray,
        timestep: float,
        load=None,
    ) -> int:
        """Step over one sample interval with linearly interpolated forces; return the steps.

        ``load(m, d)`` (optional) sets the platform's applied force and torque before each step.
        """
        count = max(1, math.ceil(span / timestep - 1e-9))
        m.opt.timestep = span / count
        for j in range(count):
            s = (j + 0.5) / count
            d.ctrl[:] = (1.0 - s) * f0 + s * f1
            if load is not None:
                load(m, d)
            mujoco.mj_step(m, d)
        return count

    def _applied_load(self, m: mujoco.MjModel, d: mujoco.MjData, *, wrench: Wrench | None,
                      wfun: ca.Function | None, ankle: tuple | None) -> None:
        """Set xfrc_applied of the platform: the wrench at the middle of the coming step and
        the ankle's moment at its start."""
        mujoco.mj_kinematics(m, d)
        body = self._platform_body
        rot = d.xmat[body].reshape(3, 3)
        force, torque = np.zeros(3), np.zeros(3)
        if wrench is not None:
            w = np.asarray(wfun(d.time + 0.5 * m.opt.timestep), dtype=float).ravel()
            f, mo = w[:3], w[3:]
            if wrench.frame == "platform":
                f, mo = rot @ f, rot @ mo
            arm = d.xpos[body] + rot @ np.asarray(wrench.point, dtype=float) - d.xipos[body]
            force, torque = force + f, torque + mo + np.cross(arm, f)
        if ankle is not None:
            fa, fd = self._free_qpos, self._free_dof
            a, b, _g = euler_xyz(d.qpos[fa + 3: fa + 7])
            rates = euler_rates(a, b, rot @ d.qvel[fd + 3: fd + 6])
            (kx, ky), (dx, dy) = ankle
            moment = np.array([-(kx * a + dx * rates[0]), -(ky * b + dy * rates[1]), 0.0])
            torque = torque + rot @ moment
        d.xfrc_applied[body, :3] = force
        d.xfrc_applied[body, 3:] = torque

    def _violation(self, m: mujoco.MjModel, d: mujoco.MjData) -> float:
        """Largest distance between the two points of a spherical joint, m."""
        mujoco.mj_kinematics(m, d)
        gaps = [
            np.linalg.norm(d.site_xpos[a] - d.site_xpos[b])
            for a, b in zip(self._tip_sites, self._anchor_sites, strict=True)
        ]
        return float(max(gaps))

    def energy(self, qpos: ArrayLike, qvel: ArrayLike) -> FloatArray:
        """MuJoCo's potential and kinetic energy at states, J.

        Parameters
        ----------
        qpos : array_like, (N, nq)
        qvel : array_like, (N, nv)

        Returns
        -------
        ndarray, (N, 2)
            Potential (gravity, zero at the base plane) and kinetic energy, J.
        """
        qp = np.atleast_2d(np.asarray(qpos, dtype=float))
        qv = np.atleast_2d(np.asarray(qvel, dtype=float))
        m, d = self.model, self.data
        out = np.zeros((qp.shape[0], 2))
        for k in range(qp.shape[0]):
            d.qpos[:], d.qvel[:] = qp[k], qv[k]
            mujoco.mj_fwdPosition(m, d)
            mujoco.mj_energyPos(m, d)
            mujoco.mj_fwdVelocity(m, d)
            mujoco.mj_energyVel(m, d)
            out[k] = d.energy
        return out
