"""The MuJoCo model of the 3-PRS robot (MJCF): a kinematic tree closed by three constraints.

:func:`build_mjcf` writes the robot as MuJoCo sees it: per leg a slide joint and a hinge (the
link), the platform as a free body, and three ``connect`` equality constraints at the
spherical joints; masses and inertias come from explicit ``<inertial>`` elements only.
:func:`export_mjcf` writes it to a file (for MuJoCo's viewer); the virtual prototype
(:mod:`prs3opt.oracles.prototype`) compiles it. Conventions are those of MODEL.md (rails at
phi_i = 0, 120, 240 deg at radius R; theta = 0: the link hangs straight down).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from prs3opt.config import Payload, RobotConfig
from prs3opt.exceptions import Prs3Error
from prs3opt.io import write_text

__all__ = ["RAIL_ANGLES", "SMALL_INERTIA", "SOLIMP", "build_mjcf", "export_mjcf", "home_qpos"]

#: Rail angles phi_i about z, rad.
RAIL_ANGLES = np.deg2rad([0.0, 120.0, 240.0])
#: Inertia of a link about its own long axis, and of a slider, relative to J_L.
SMALL_INERTIA = 1e-3
#: Near-rigid equality impedance (MuJoCo's solimp) for simulation.
SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)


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
    _sub(default, "equality", solref="0.0002 1", solimp=_num(*SOLIMP))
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
    small = SMALL_INERTIA * j_link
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


def home_qpos(robot: RobotConfig) -> list[float]:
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
    _sub(keyframe, "key", name="home", qpos=_num(*home_qpos(robot)))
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
        raise Prs3Error(f"{target}: cannot write the MJCF model: {exc.strerror}") from exc
    return target
