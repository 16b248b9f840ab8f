"""The exact Lagrangian model of the 3-PRS robot as CasADi expressions.

The kinetic and potential energies of every body (MODEL.md) are written in the
independent coordinates q = (z, alpha, beta); the mass matrix, the velocity terms and
gravity follow by automatic differentiation, the actuator forces from the virtual work
F . dH = F^T J dq with J = dH/dq.

A patient load is a vector of parameters (:data:`LOAD_SIZE` numbers, see :data:`LOAD_FIELDS`)
so that one symbolic model serves every patient: a rigid payload fixed on the platform and
an external wrench on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from prs3opt.model.geometry import Chain

__all__ = ["LOAD_FIELDS", "LOAD_SIZE", "Dynamics", "build_dynamics", "lagrange_expression"]

#: The entries of a load vector, in order, with units.
LOAD_FIELDS: tuple[str, ...] = (
    "payload_mass",  # kg
    "payload_cx", "payload_cy", "payload_cz",  # centroid in D, m
    "payload_Ixx", "payload_Iyy", "payload_Izz",  # inertia about the centroid in D, kg m^2
    "payload_Ixy", "payload_Ixz", "payload_Iyz",
    "force_world_x", "force_world_y", "force_world_z",  # N, components in G
    "moment_world_x", "moment_world_y", "moment_world_z",  # N m, components in G
    "force_platform_x", "force_platform_y", "force_platform_z",  # N, components in D
    "moment_platform_x", "moment_platform_y", "moment_platform_z",  # N m, components in D
    "point_x", "point_y", "point_z",  # point of application of the force in D, m
)
LOAD_SIZE = len(LOAD_FIELDS)


@dataclass(frozen=True)
class Dynamics:
    """Symbolic dynamics; every attribute is a ``casadi.SX`` of (q, dq, ddq, F, load)."""

    load: ca.SX
    F: ca.SX  # actuator forces (input symbol), N
    kinetic: ca.SX  # J
    potential: ca.SX  # J
    mass_matrix: ca.SX  # M(q), kg / kg m / kg m^2
    velocity_terms: ca.SX  # h(q, dq)
    gravity_terms: ca.SX  # g(q)
    external: ca.SX  # tau_ext(q, load), generalised force of the wrench
    external_power: ca.SX  # W
    forces: ca.SX  # inverse dynamics F(q, dq, ddq, load), N
    accelerations: ca.SX  # forward dynamics ddq(q, dq, F, load)
    euler_lagrange: ca.SX  # M ddq + h + g, the generalised inertia and gravity force


def _skew(w: ca.SX) -> ca.SX:
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0)
    )


def _payload_parts(load: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    mass = load[0]
    centroid = load[1:4]
    ixx, iyy, izz, ixy, ixz, iyz = (load[k] for k in range(4, 10))
    inertia = ca.vertcat(
        ca.horzcat(ixx, ixy, ixz), ca.horzcat(ixy, iyy, iyz), ca.horzcat(ixz, iyz, izz)
    )
    return mass, centroid, inertia


def build_dynamics(
    chain: Chain,
    *,
    platform_mass: float,
    link_mass: float,
    slider_mass: float,
    link_inertia: float,
    platform_inertia: tuple[float, float, float],
    gravity: float,
) -> Dynamics:
    """Derive the Lagrangian model from the kinematic chain.

    Parameters
    ----------
    chain : Chain
        Symbolic kinematics from :func:`prs3opt.model.geometry.build_chain`.
    platform_mass, link_mass, slider_mass : float
        m_N, m_L, m_h, kg.
    link_inertia : float
        J_L, each link about its centroid about the revolute axis, kg m^2.
    platform_inertia : tuple of float
        (Jx, Jy, Jz), platform about O2 in the platform frame, kg m^2.
    gravity : float
        g, m/s^2, acting along -z.

    Returns
    -------
    Dynamics
        Energies, M, h, g, tau_ext and the inverse and forward dynamics.

    Notes
    -----
    With T = sum_b (1/2 m_b v_b^T v_b + 1/2 w_b^T I_b w_b) and v_b = J_b(q) dq, the
    Euler-Lagrange expression is exactly

        d/dt dT/d(dq) - dT/dq + dV/dq = sum_b J_b^T m_b (a_b + g e_z) + J_w^T (I dw + w x I w),

    with a_b the body's acceleration. The right-hand side costs only forward derivatives,
    so inverse dynamics evaluates it; :attr:`Dynamics.lagrange` keeps the direct automatic
    differentiation of L = T - V, and the tests prove the two equal.
    """
    q, dq, ddq = chain.q, chain.dq, chain.ddq
    load = ca.SX.sym("load", LOAD_SIZE)
    force = ca.SX.sym("F", 3)
    ez = ca.DM([0.0, 0.0, 1.0])
    state, rates = ca.vertcat(q, dq), ca.vertcat(dq, ddq)

    def velocity(x: ca.SX) -> ca.SX:
        return ca.jtimes(x, q, dq)

    def acceleration(x: ca.SX) -> ca.SX:
        return ca.jtimes(velocity(x), state, rates)

    def project(x: ca.SX, f: ca.SX) -> ca.SX:
        """J_x^T f, the generalised force of f acting on the point (or coordinate) x."""
        return ca.jtimes(x, q, f, True)

    m_p, c_p, inertia_p = _payload_parts(load)
    payload_point = chain.position + chain.rot @ c_p
    w_body = chain.omega_body
    inertia_rot = ca.diag(ca.DM(platform_inertia)) + inertia_p
    dtheta = velocity(chain.theta)

    # Energies (Lagrangian L = T - V), exactly as MODEL.md describes the bodies.
    kinetic = 0.5 * ca.dot(w_body, inertia_rot @ w_body)
    potential = gravity * (platform_mass * chain.position[2] + m_p * payload_point[2])
    for x, m in ((chain.position, platform_mass), (payload_point, m_p)):
        v = velocity(x)
        kinetic += 0.5 * m * ca.dot(v, v)
    for i in range(3):
        v_c = velocity(chain.link_centroids[i])
        kinetic += 0.5 * slider_mass * chain.dH[i] ** 2 + 0.5 * link_inertia * dtheta[i] ** 2
        kinetic += 0.5 * link_mass * ca.dot(v_c, v_c)
        potential += gravity * (slider_mass * chain.H[i] + link_mass * chain.link_centroids[i][2])

    # Generalised inertia and gravity forces: the Euler-Lagrange expression (see Notes).
    g_vec = gravity * ez
    lhs = project(chain.position, platform_mass * (acceleration(chain.position) + g_vec))
    lhs += project(payload_point, m_p * (acceleration(payload_point) + g_vec))
    for i in range(3):
        c_i = chain.link_centroids[i]
        lhs += project(c_i, link_mass * (acceleration(c_i) + g_vec))
    lhs += project(chain.H, slider_mass * (chain.ddH + gravity))
    lhs += project(chain.theta, link_inertia * acceleration(chain.theta))
    dw_body = ca.jtimes(w_body, state, rates)
    torque = inertia_rot @ dw_body + ca.cross(w_body, inertia_rot @ w_body)
    lhs += ca.jtimes(w_body, dq, torque, True)

    # External wrench: virtual work f . dP + m . omega, P the point of application in G.
    point = chain.position + chain.rot @ load[22:25]
    f_world = load[10:13] + chain.rot @ load[16:19]
    m_world = load[13:16] + chain.rot @ load[19:22]
    external = project(point, f_world) + ca.jtimes(chain.omega, dq, m_world, True)
    external_power = ca.dot(external, dq)

    mass = ca.jacobian(ca.gradient(kinetic, dq), dq)
    mass = 0.5 * (mass + mass.T)
    gravity_terms = ca.gradient(potential, q)
    zero_acc = ca.SX.zeros(3)
    velocity_terms = ca.substitute(lhs, ddq, zero_acc) - ca.substitute(gravity_terms, ddq, zero_acc)
    forces = ca.solve(chain.jacobian.T, lhs - external)
    accelerations = ca.solve(
        mass, chain.jacobian.T @ force + external - velocity_terms - gravity_terms
    )
    return Dynamics(
        load=load,
        F=force,
        kinetic=kinetic,
        potential=potential,
        mass_matrix=mass,
        velocity_terms=velocity_terms,
        gravity_terms=gravity_terms,
        external=external,
        external_power=external_power,
        forces=forces,
        accelerations=accelerations,
        euler_lagrange=lhs,
    )


def lagrange_expression(dyn: Dynamics, chain: Chain) -> ca.SX:
    """d/dt dL/d(dq) - dL/dq by direct automatic differentiation of L = T - V.

    Slow to evaluate; kept to prove :attr:`Dynamics.euler_lagrange` (the fast form) exact.
    """
    q, dq, ddq = chain.q, chain.dq, chain.ddq
    lag = dyn.kinetic - dyn.potential
    p = ca.gradient(lag, dq)
    return ca.jtimes(p, q, dq) + ca.jtimes(p, dq, ddq) - ca.gradient(lag, q)
