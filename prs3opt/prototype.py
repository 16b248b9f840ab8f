"""A MuJoCo virtual prototype of the 3-PRS robot, independent of the analytic model.

The prototype plays the role ADAMS plays in the source paper: the robot is modelled as a
kinematic tree (slide -> hinge -> link for each leg, the platform as a free body) closed by three
``connect`` equality constraints at the spherical joints. Everything kinematic comes from
MuJoCo's own constraint machinery: the constraint residuals ``efc_pos`` and their Jacobian
``efc_J``, the accelerations of the anchor points (``mj_rnePostConstraint`` and
``mj_objectAcceleration``), the mass matrix (``mj_fullM``) and the bias forces
(``qfrc_bias``). No module of the analytic model (:mod:`prs3opt.model.geometry` and the dynamics) is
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
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from prs3opt.config import Payload, RobotConfig, Wrench
from prs3opt.exceptions import KinematicsError, Prs3Error
from prs3opt.expressions import to_casadi
from prs3opt.io import write_text

__all__ = [
    "RAIL_ANGLES",
    "NEWTON_TOLERANCE",
    "build_mjcf",
    "export_mjcf",
    "quat_xyz",
    "euler_xyz",
    "PoseSolution",
    "MotionSolution",
    "PrototypeResult",
    "SimulationResult",
    "Prototype",
]

#: Rail angles phi_i about z, rad.
RAIL_ANGLES = np.deg2rad([0.0, 120.0, 240.0])

#: Largest connect-constraint residual (any component, m) accepted by :meth:`Prototype.solve_pose`.
NEWTON_TOLERANCE = 1e-13

_MAX_NEWTON_ITERATIONS = 40
_MAX_NEWTON_STEP = 0.2  # largest Newton update of any unknown (m or rad); longer steps are scaled
_SMALL_INERTIA = 1e-3  # inertia of a link about its own long axis, and of a slider, relative to J_L
_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)  # near-rigid equality impedance for simulation

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# MJCF
# --------------------------------------------------------------------------------------------


def _num(*values: float) -> str:
    """Numbers as MJCF text, at full double precision."""
    return " ".join(repr(float(v)) for v in values)


def _sub(parent: ET.Element, tag: str, **attrs: str) -> ET.Element:
    return ET.SubElement(parent, tag, attrs)


def _header(root: ET.Element, robot: RobotConfig) -> None:
    """Compiler, options and defaults: no contacts, damping, armature, friction or limits."""
    _sub(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    option = _sub(
        root,
        "option",
        timestep="0.0001",
        gravity=_num(0.0, 0.0, -robot.gravity),
        integrator="RK4",
        jacobian="dense",
        cone="pyramidal",
    )
    _sub(option, "flag", contact="disable", energy="enable")
    default = _sub(root, "default")
    _sub(default, "geom", contype="0", conaffinity="0", density="0", group="1")
    _sub(
        default,
        "joint",
        damping="0",
        armature="0",
        frictionloss="0",
        stiffness="0",
        limited="false",
    )
    _sub(default, "equality", solref="0.0002 1", solimp=_num(*_SOLIMP))
    _sub(default, "motor", gear="1", ctrllimited="false", forcelimited="false")
    _sub(default, "site", group="2", size=_num(0.004))


def _leg(world: ET.Element, robot: RobotConfig, i: int, phi: float) -> None:
    """Rail geom, slider body with its slide joint, link body with its hinge and tip site."""
    g, m, j_link = robot.geometry, robot.masses, robot.inertias.link
    big_r, length = g.base_radius, g.link_length
    c, s = math.cos(phi), math.sin(phi)
    top = 1.6 * length
    _sub(
        world,
        "geom",
        name=f"rail{i}",
        type="capsule",
        size=_num(0.012 * length),
        fromto=_num(big_r * c, big_r * s, -0.5 * length, big_r * c, big_r * s, top),
        rgba="0.6 0.6 0.6 1",
    )
    # Body frame at M_i, rotated by phi about z: local x = e_r, local y = u_i, local z = e_z.
    slider = _sub(
        world,
        "body",
        name=f"slider{i}",
        pos=_num(big_r * c, big_r * s, 0.0),
        quat=_num(math.cos(phi / 2), 0.0, 0.0, math.sin(phi / 2)),
    )
    _sub(slider, "joint", name=f"slide{i}", type="slide", axis="0 0 1")
    small = _SMALL_INERTIA * j_link
    # The slider only translates: its rotational inertia never enters.
    _sub(
        slider, "inertial", pos="0 0 0", mass=_num(m.slider), diaginertia=_num(small, small, small)
    )
    _sub(
        slider,
        "geom",
        name=f"slider{i}",
        type="box",
        size=_num(*(0.1 * length * np.ones(3))),
        rgba="0.2 0.4 0.8 1",
    )
    link = _sub(slider, "body", name=f"link{i}")
    # Positive theta turns the link from straight down (-e_z) towards -e_r, about +u_i.
    _sub(link, "joint", name=f"hinge{i}", type="hinge", axis="0 1 0")
    # Principal axes: x (radial, across the link), y = u_i (the hinge axis), z (along the link).
    # Only the moment about u_i enters the dynamics: the link's angular velocity is along u_i.
    _sub(
        link,
        "inertial",
        pos=_num(0.0, 0.0, -length / 2),
        mass=_num(m.link),
        diaginertia=_num(j_link, j_link, small),
    )
    _sub(
        link,
        "geom",
        name=f"link{i}",
        type="capsule",
        size=_num(0.02 * length),
        fromto=_num(0.0, 0.0, 0.0, 0.0, 0.0, -length),
        rgba="0.8 0.5 0.2 1",
    )
    _sub(link, "site", name=f"tip{i}", pos=_num(0.0, 0.0, -length))


def _platform(world: ET.Element, robot: RobotConfig, payload: Payload | None) -> None:
    """Free platform body at the home pose, its joint sites and the optional payload."""
    r = robot.geometry.platform_radius
    body = _sub(world, "body", name="platform", pos="0 0 0")
    _sub(body, "freejoint", name="platform")
    _sub(
        body,
        "inertial",
        pos="0 0 0",
        mass=_num(robot.masses.platform),
        diaginertia=_num(*robot.inertias.platform),
    )
    _sub(
        body,
        "geom",
        name="platform",
        type="cylinder",
        size=_num(1.1 * r, 0.01 * r),
        rgba="0.3 0.7 0.3 1",
    )
    for i, phi in enumerate(RAIL_ANGLES, start=1):
        _sub(body, "site", name=f"anchor{i}", pos=_num(r * math.cos(phi), r * math.sin(phi), 0.0))
    if payload is not None:
        inertia = np.asarray(payload.inertia_matrix(), dtype=float)
        full = (
            inertia[0, 0],
            inertia[1, 1],
            inertia[2, 2],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 2],
        )
        child = _sub(body, "body", name="payload", pos=_num(*payload.centroid))
        _sub(child, "inertial", pos="0 0 0", mass=_num(payload.mass), fullinertia=_num(*full))
        _sub(
            child,
            "geom",
            name="payload",
            type="sphere",
            size=_num(0.25 * r),
            rgba="0.8 0.3 0.3 0.6",
        )


def _home_qpos(robot: RobotConfig) -> list[float]:
    """qpos of the assembled home pose (z = alpha = beta = 0)."""
    g = robot.geometry
    sin_t = (g.base_radius - g.platform_radius) / g.link_length
    h = math.sqrt(g.link_length**2 - (g.base_radius - g.platform_radius) ** 2)
    return [h, math.asin(sin_t)] * 3 + [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]


def build_mjcf(robot: RobotConfig, payload: Payload | None = None) -> str:
    """Build the MJCF model of the robot as a tree closed by three ``connect`` constraints.

    Parameters
    ----------
    robot : RobotConfig
        Geometry (m), masses (kg), inertias (kg m^2) and gravity (m/s^2).
    payload : Payload, optional
        A rigid body fixed on the platform (child body ``payload``).

    Returns
    -------
    str
        The MJCF text. Bodies ``slider{i}`` (slide joint ``slide{i}``, qpos = H_i, m),
        ``link{i}`` (hinge ``hinge{i}`` about u_i, qpos = theta_i, rad), ``platform`` (free joint
        ``platform``) and optionally ``payload``; sites ``tip{i}`` (N_i on the link) and
        ``anchor{i}`` (N_i on the platform); equality constraints ``joint{i}`` (``connect``,
        site1 = ``tip{i}``, site2 = ``anchor{i}``); actuators ``actuator{i}`` (``motor`` on
        ``slide{i}``, gear 1, force along +e_z, N); keyframe ``home`` (the assembled home pose).
        Masses and inertias come from explicit ``<inertial>`` elements only; geoms are visual
        (no mass, no contacts).
    """
    root = ET.Element("mujoco", model=f"prs3-prototype-{robot.name}")
    _header(root, robot)
    world = _sub(root, "worldbody")
    _sub(
        world,
        "light",
        name="top",
        pos=_num(0.0, 0.0, 3.0 * robot.geometry.link_length),
        dir="0 0 -1",
        directional="true",
    )
    _sub(
        world,
        "geom",
        name="base",
        type="cylinder",
        size=_num(1.2 * robot.geometry.base_radius, 0.005),
        pos=_num(0.0, 0.0, -0.5 * robot.geometry.link_length),
        rgba="0.9 0.9 0.9 1",
    )
    for i, phi in enumerate(RAIL_ANGLES, start=1):
        _leg(world, robot, i, float(phi))
    _platform(world, robot, payload)
    equality = _sub(root, "equality")
    actuator = _sub(root, "actuator")
    for i in range(1, 4):
        _sub(equality, "connect", name=f"joint{i}", site1=f"tip{i}", site2=f"anchor{i}")
        _sub(actuator, "motor", name=f"actuator{i}", joint=f"slide{i}")
    keyframe = _sub(root, "keyframe")
    _sub(keyframe, "key", name="home", qpos=_num(*_home_qpos(robot)))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def export_mjcf(robot: RobotConfig, path: str | Path, payload: Payload | None = None) -> Path:
    """Write the MJCF model to a file atomically (temporary file, then ``os.replace``).

    Parameters
    ----------
    robot : RobotConfig
        The robot.
    path : str or Path
        Destination file; missing folders are created.
    payload : Payload, optional
        A rigid body fixed on the platform.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    Prs3Error
        If the file cannot be written.
    """
    target = Path(path)
    text = build_mjcf(robot, payload)
    try:
        write_text(target, text)
    except OSError as exc:
        raise Prs3Error(f"{target}: cannot write the MJCF model: {exc.strerror}") from None
    return target


# --------------------------------------------------------------------------------------------
# Rotations
# --------------------------------------------------------------------------------------------


def quat_xyz(alpha: ArrayLike, beta: ArrayLike, gamma: ArrayLike) -> FloatArray:
    """Unit quaternion (w, x, y, z) of R = Rx(alpha) Ry(beta) Rz(gamma).

    Parameters
    ----------
    alpha, beta, gamma : array_like
        Angles, rad (broadcast together).

    Returns
    -------
    ndarray
        Shape ``broadcast_shape + (4,)``, MuJoCo's quaternion order.
    """
    a, b, g = (0.5 * np.asarray(v, dtype=float) for v in (alpha, beta, gamma))
    ca_, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    # qx(a) * qy(b) = (ca cb, sa cb, ca sb, sa sb); then times qz(g) = (cg, 0, 0, sg).
    w0, x0, y0, z0 = ca_ * cb, sa * cb, ca_ * sb, sa * sb
    return np.stack(
        [w0 * cg - z0 * sg, x0 * cg + y0 * sg, y0 * cg - x0 * sg, z0 * cg + w0 * sg], axis=-1
    )


def _euler_rates(alpha: float, beta: float, omega_world: FloatArray) -> FloatArray:
    """(dalpha, dbeta, dgamma) from the world angular velocity of R = Rx Ry Rz:
    omega = e_x dalpha + Rx e_y dbeta + Rx Ry e_z dgamma."""
    ca_, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    cols = np.array([[1.0, 0.0, sb], [0.0, ca_, -sa * cb], [0.0, sa, ca_ * cb]])
    return np.linalg.solve(cols, omega_world)


def euler_xyz(quat: ArrayLike) -> FloatArray:
    """Angles (alpha, beta, gamma) of R = Rx(alpha) Ry(beta) Rz(gamma) from quaternions.

    Parameters
    ----------
    quat : array_like
        Quaternions (w, x, y, z), shape ``(..., 4)``; need not be normalized.

    Returns
    -------
    ndarray
        Shape ``(..., 3)``, rad; beta in [-pi/2, pi/2].
    """
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r12 = 2 * (y * z - w * x)
    r22 = 1 - 2 * (x * x + y * y)
    beta = np.arcsin(np.clip(r02, -1.0, 1.0))
    return np.stack([np.arctan2(-r12, r22), beta, np.arctan2(-r01, r00)], axis=-1)


def _euler_rate_columns(beta: float, gamma: float) -> FloatArray:
    """Columns of E with omega_D = E (dalpha, dbeta, dgamma); 3x3."""
    cb, sb, cg, sg = math.cos(beta), math.sin(beta), math.cos(gamma), math.sin(gamma)
    return np.array([[cb * cg, sg, 0.0], [-cb * sg, cg, 0.0], [sb, 0.0, 1.0]])


def _euler_rate_derivative(beta: float, gamma: float, rates: FloatArray) -> FloatArray:
    """(dE/dt) (dalpha, dbeta, dgamma), rad/s^2, with E of :func:`_euler_rate_columns`."""
    da, db, dg = rates
    cb, sb, cg, sg = math.cos(beta), math.sin(beta), math.cos(gamma), math.sin(gamma)
    dc1 = np.array([-sb * cg * db - cb * sg * dg, sb * sg * db - cb * cg * dg, cb * db])
    dc2 = np.array([cg * dg, -sg * dg, 0.0])
    return da * dc1 + db * dc2


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PoseSolution:
    """Joint configuration of the tree for N platform poses.

    Attributes
    ----------
    qpos : ndarray, (N, nq)
        MuJoCo generalized positions.
    H : ndarray, (N, 3)
        Slider heights H_i, m.
    theta : ndarray, (N, 3)
        Link angles theta_i, rad.
    parasitic : ndarray, (N, 3)
        Parasitic motions (x, y, gamma) of the platform: m, m, rad.
    residual : ndarray, (N,)
        Largest connect-constraint residual component at the solution, m.
    """

    qpos: FloatArray
    H: FloatArray
    theta: FloatArray
    parasitic: FloatArray
    residual: FloatArray


@dataclass(frozen=True, eq=False)
class MotionSolution(PoseSolution):
    """Positions, velocities and accelerations of the tree along a platform motion.

    Attributes
    ----------
    qvel, qacc : ndarray, (N, nv)
        MuJoCo generalized velocities and accelerations (free joint: linear in G, angular in D).
    dH, ddH : ndarray, (N, 3)
        Slider velocities (m/s) and accelerations (m/s^2).
    dtheta, ddtheta : ndarray, (N, 3)
        Link angular rates (rad/s) and accelerations (rad/s^2).
    dparasitic, ddparasitic : ndarray, (N, 3)
        Rates and second derivatives of (x, y, gamma): m/s, m/s, rad/s and m/s^2, m/s^2, rad/s^2.
    """

    qvel: FloatArray
    qacc: FloatArray
    dH: FloatArray
    ddH: FloatArray
    dtheta: FloatArray
    ddtheta: FloatArray
    dparasitic: FloatArray
    ddparasitic: FloatArray


@dataclass(frozen=True, eq=False)
class PrototypeResult(MotionSolution):
    """Inverse dynamics of the prototype along a motion (the exact rigid solution).

    Attributes
    ----------
    t : ndarray, (N,)
        Sample times, s.
    force : ndarray, (N, 3)
        Actuator forces F_i on the sliders along +e_z, N.
    reaction : ndarray, (N, 9)
        Spherical-joint reactions: columns 3(i-1) .. 3(i-1)+2 hold the force the platform applies
        on link i at N_i, in G, N (the link applies the opposite force on the platform).
    qfrc_ext : ndarray, (N, nv)
        Generalized force of the external wrench, N or N m.
    """

    t: FloatArray
    force: FloatArray
    reaction: FloatArray
    qfrc_ext: FloatArray


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """A forward simulation of the prototype, sampled at the requested times.

    Attributes
    ----------
    t : ndarray, (N,)
        Sample times, s.
    q : ndarray, (N, 3)
        Simulated platform pose (z, alpha, beta): m, rad, rad.
    parasitic : ndarray, (N, 3)
        Simulated (x, y, gamma): m, m, rad.
    qpos, qvel : ndarray, (N, nq) and (N, nv)
        Simulated MuJoCo state.
    violation : ndarray, (N,)
        Largest distance between the two points of a spherical joint, m.
    timestep : float
        Largest integration step used, s.
    steps : int
        Number of integration steps.
    """

    t: FloatArray
    q: FloatArray
    parasitic: FloatArray
    qpos: FloatArray
    qvel: FloatArray
    violation: FloatArray
    timestep: float
    steps: int


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# The prototype
# --------------------------------------------------------------------------------------------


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
        d.qpos[:] = _home_qpos(self.robot)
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
            except np.linalg.LinAlgError:
                raise KinematicsError(f"{where}: singular constraint Jacobian") from None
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
        e = _euler_rate_columns(euler[1], euler[2])
        qvel = np.zeros(self.model.nv)
        qacc = np.zeros(self.model.nv)
        qvel[fd + 2] = dq[0]
        qvel[fd + 3 : fd + 6] = e[:, :2] @ dq[1:]
        rates = np.array([dq[1], dq[2], dgamma])
        qacc[fd + 2] = ddq[0]
        qacc[fd + 3 : fd + 6] = e[:, :2] @ ddq[1:] + _euler_rate_derivative(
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
        m.eq_solimp[:] = _SOLIMP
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
            rates = _euler_rates(a, b, rot @ d.qvel[fd + 3: fd + 6])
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
