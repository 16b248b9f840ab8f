"""The 3-PRS chain as CasADi expressions: parasitic motion, inverse kinematics, Jacobian.

Conventions are those of MODEL.md: base frame G with z up, rails at phi_i = 0, 120, 240 deg
at radius R, platform orientation R = Rx(alpha) Ry(beta) Rz(gamma), independent coordinates
q = (z, alpha, beta). Everything here is symbolic (``casadi.SX``); numeric evaluation lives
in :mod:`prs3opt.model`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["RAIL_ANGLES", "Chain", "rotation", "rotation_xyz", "build_chain", "vee"]

#: Rail angles phi_i about z, rad.
RAIL_ANGLES = np.deg2rad([0.0, 120.0, 240.0])


def rotation_xyz(alpha: ca.SX, beta: ca.SX, gamma: ca.SX) -> ca.SX:
    """R = Rx(alpha) Ry(beta) Rz(gamma), the platform's orientation in G."""
    ca_, sa = ca.cos(alpha), ca.sin(alpha)
    cb, sb = ca.cos(beta), ca.sin(beta)
    cg, sg = ca.cos(gamma), ca.sin(gamma)
    rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, ca_, -sa), ca.horzcat(0, sa, ca_))
    ry = ca.vertcat(ca.horzcat(cb, 0, sb), ca.horzcat(0, 1, 0), ca.horzcat(-sb, 0, cb))
    rz = ca.vertcat(ca.horzcat(cg, -sg, 0), ca.horzcat(sg, cg, 0), ca.horzcat(0, 0, 1))
    return rx @ ry @ rz


def rotation(alpha: ca.SX, beta: ca.SX) -> tuple[ca.SX, ca.SX]:
    """The parasitic spin gamma(alpha, beta) and the orientation matrix R.

    The three constraints "N_i lies in the vertical radial plane of rail i" reduce to
    R[0, 1] = R[1, 0], that is tan(gamma) = -sin(alpha) sin(beta) / (cos(alpha) + cos(beta)).
    """
    gamma = ca.atan2(-ca.sin(alpha) * ca.sin(beta), ca.cos(alpha) + ca.cos(beta))
    return gamma, rotation_xyz(alpha, beta, gamma)


def vee(skew: ca.SX) -> ca.SX:
    """The vector w of a skew-symmetric matrix [w]x (antisymmetric part, exact for skew input)."""
    return 0.5 * ca.vertcat(
        skew[2, 1] - skew[1, 2], skew[0, 2] - skew[2, 0], skew[1, 0] - skew[0, 1]
    )


@dataclass(frozen=True)
class Chain:
    """Symbolic kinematics of the whole mechanism at the pose ``q``.

    All attributes are ``casadi.SX`` expressions of ``q`` (and of ``dq``, ``ddq`` for
    derivatives). Points are 3-vectors in G; per-leg quantities are lists of three.
    """

    q: ca.SX
    dq: ca.SX
    ddq: ca.SX
    dddq: ca.SX
    position: ca.SX  # (x, y, z) of O2, m
    gamma: ca.SX
    rot: ca.SX  # R, 3x3
    joints: list[ca.SX]  # N_i, spherical-joint centres, m
    sliders: list[ca.SX]  # Q_i, revolute-joint centres (slider points), m
    link_centroids: list[ca.SX]
    root_argument: ca.SX  # L^2 - (R - rho_i)^2, m^2, (3,)
    H: ca.SX  # slider heights, m, (3,)
    theta: ca.SX  # link angles, rad, (3,)
    cone: ca.SX  # angle between each link and the platform normal, rad, (3,)
    jacobian: ca.SX  # dH/dq, (3, 3)
    dH: ca.SX
    ddH: ca.SX
    dddH: ca.SX
    omega: ca.SX  # angular velocity in G, rad/s
    omega_body: ca.SX  # angular velocity in D, rad/s


def _time_derivative(expr: ca.SX, chain: list[tuple[ca.SX, ca.SX]]) -> ca.SX:
    """d/dt of expr(q, dq, ...) given the pairs (x, dx/dt)."""
    out = ca.SX.zeros(expr.shape)
    for x, dx in chain:
        if ca.depends_on(expr, x):
            out += ca.jtimes(expr, x, dx)
    return out


def build_chain(
    platform_radius: float, base_radius: float, link_length: float
) -> Chain:
    """Build the symbolic kinematics of a 3-PRS robot.

    Parameters
    ----------
    platform_radius : float
        r, radius of the joint circle on the platform, m.
    base_radius : float
        R, radius of the rail circle, m.
    link_length : float
        L, link length, m.

    Returns
    -------
    Chain
        The symbolic pose of every body as functions of q = (z, alpha, beta), and the
        derivatives of H along (dq, ddq, dddq).
    """
    r, big_r, length = float(platform_radius), float(base_radius), float(link_length)
    q = ca.SX.sym("q", 3)
    dq = ca.SX.sym("dq", 3)
    ddq = ca.SX.sym("ddq", 3)
    dddq = ca.SX.sym("dddq", 3)
    z, alpha, beta = q[0], q[1], q[2]
    gamma, rot = rotation(alpha, beta)
    # Constraint i=1 gives y = -r R10; the difference of i=2 and i=3 gives x = r (R00 - R11)/2.
    x = 0.5 * r * (rot[0, 0] - rot[1, 1])
    y = -r * rot[1, 0]
    p = ca.vertcat(x, y, z)
    ez = ca.DM([0.0, 0.0, 1.0])
    normal = rot @ ez

    joints, sliders, centroids = [], [], []
    args, heights, thetas, cones = [], [], [], []
    for phi in RAIL_ANGLES:
        e_r = ca.DM([np.cos(phi), np.sin(phi), 0.0])
        n_i = p + rot @ (r * e_r)
        rho = ca.dot(n_i, e_r)  # signed radial distance of N_i
        arg = length**2 - (big_r - rho) ** 2
        h = n_i[2] + ca.sqrt(arg)
        sin_t = (big_r - rho) / length
        theta = ca.asin(sin_t)
        q_i = big_r * e_r + h * ez
        up = (q_i - n_i) / length  # unit vector along the link, from N_i to Q_i
        cone = ca.acos(ca.fmin(1.0, ca.dot(up, normal)))
        joints.append(n_i)
        sliders.append(q_i)
        centroids.append(0.5 * (q_i + n_i))
        args.append(arg)
        heights.append(h)
        thetas.append(theta)
        cones.append(cone)
    big_h = ca.vertcat(*heights)
    jac = ca.jacobian(big_h, q)
    steps = [(q, dq), (dq, ddq), (ddq, dddq)]
    dh = _time_derivative(big_h, steps)
    ddh = _time_derivative(dh, steps)
    dddh = _time_derivative(ddh, steps)
    rot_dot = _time_derivative(rot, steps)
    omega = vee(rot_dot @ rot.T)
    omega_body = vee(rot.T @ rot_dot)
    return Chain(
        q=q,
        dq=dq,
        ddq=ddq,
        dddq=dddq,
        position=p,
        gamma=gamma,
        rot=rot,
        joints=joints,
        sliders=sliders,
        link_centroids=centroids,
        root_argument=ca.vertcat(*args),
        H=big_h,
        theta=ca.vertcat(*thetas),
        cone=ca.vertcat(*cones),
        jacobian=jac,
        dH=dh,
        ddH=ddh,
        dddH=dddh,
        omega=omega,
        omega_body=omega_body,
    )
