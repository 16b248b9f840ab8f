"""Rotations of the platform, R = Rx(alpha) Ry(beta) Rz(gamma), as MuJoCo stores them.

Quaternions (MuJoCo's order w, x, y, z) to and from the angles (alpha, beta, gamma), and the
maps between the angles' rates and the angular velocity, for the virtual prototype
(:mod:`prs3opt.oracles.prototype`); independent of the analytic model.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["quat_xyz", "euler_xyz", "euler_rates", "euler_rate_columns",
           "euler_rate_derivative"]

FloatArray = NDArray[np.float64]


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


def euler_rates(alpha: float, beta: float, omega_world: FloatArray) -> FloatArray:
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


def euler_rate_columns(beta: float, gamma: float) -> FloatArray:
    """Columns of E with omega_D = E (dalpha, dbeta, dgamma); 3x3."""
    cb, sb, cg, sg = math.cos(beta), math.sin(beta), math.cos(gamma), math.sin(gamma)
    return np.array([[cb * cg, sg, 0.0], [-cb * sg, cg, 0.0], [sb, 0.0, 1.0]])


def euler_rate_derivative(beta: float, gamma: float, rates: FloatArray) -> FloatArray:
    """(dE/dt) (dalpha, dbeta, dgamma), rad/s^2, with E of :func:`euler_rate_columns`."""
    da, db, dg = rates
    cb, sb, cg, sg = math.cos(beta), math.sin(beta), math.cos(gamma), math.sin(gamma)
    dc1 = np.array([-sb * cg * db - cb * sg * dg, sb * sg * db - cb * cg * dg, cb * db])
    dc2 = np.array([cg * dg, -sg * dg, 0.0])
    return da * dc1 + db * dc2
