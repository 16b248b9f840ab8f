"""The condition-number limit as smooth NLP rows with one auxiliary variable per point.

With J = dH/dq (3 x 3, SI units: m/m in the z column, m/rad in the angle columns),
A = J^T J (symmetric positive definite; its eigenvalues are the squared singular values of J)
and kappa = c^2 for the limit c = ``condition_max``:

    cond(J) <= c  <=>  there is a t with  lambda_max(A) <= kappa t  and  t <= lambda_min(A)
                  <=>  A - t I  and  kappa t I - A  are both positive semidefinite.

A symmetric 3 x 3 matrix M is positive semidefinite exactly when the coefficients of its
characteristic polynomial are all >= 0: trace(M), the sum of its three principal 2 x 2
minors, and det(M) (they are the elementary symmetric functions of its real eigenvalues;
Descartes' rule of signs). So one auxiliary variable and six rows, all >= 0, state the limit
at one pose, with no eigenvalue in closed form (whose derivatives are undefined where two
eigenvalues meet, as the two angle singular values do at the home pose).

Scaling (fixed constants of the robot, from A at the home pose, :class:`ConditionScale`):
the auxiliary variable is tau = t / lambda_min(A_home); the first three rows are those of
D (A - t I) D with D = diag(A_home)^(-1/2), a congruence, which keeps positive
semidefiniteness exactly and makes A_home the identity (A's entries differ by two orders of
magnitude between the z and the angle columns); the last three are those of
(kappa t I - A) / lambda_max(A_home), whose eigenvalues are all of the order of
kappa t >= lambda_max. At the home pose of the paper's robot with c = 20 every row lies
between 0.28 and 9.2.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from prs3opt.model.robot import Robot

__all__ = [
    "ROWS",
    "ConditionScale",
    "condition_rows",
    "eigen_extremes",
    "aux_guess",
    "relative_margin",
]

#: Rows per point: three for A - t I, three for kappa t I - A.
ROWS = 6


@dataclass(frozen=True)
class ConditionScale:
    """The fixed scales of the rows, from A = J^T J at the robot's home pose.

    Attributes
    ----------
    d : numpy.ndarray
        (3,) diag(A_home)^(-1/2): 1 in the z entry, 1/(m/rad) in the angle entries.
    lam_min, lam_max : float
        The smallest and largest eigenvalue of A_home (m^2/rad^2 and m^2/m^2 on the paper's
        robot, where A_home is diagonal).
    """

    d: np.ndarray
    lam_min: float
    lam_max: float

    @classmethod
    def of(cls, robot: Robot) -> ConditionScale:
        """The scales of a robot (A at q = 0)."""
        jac = robot.jacobian(0.0, 0.0, 0.0)[0]
        a = jac.T @ jac
        lam = np.linalg.eigvalsh(a)
        return cls(1.0 / np.sqrt(np.diag(a)), float(lam[0]), float(lam[-1]))


def _char_coefficients(m: ca.SX) -> ca.SX:
    """trace, sum of principal 2 x 2 minors and determinant of a symmetric 3 x 3 matrix."""
    minors = (m[0, 0] * m[1, 1] - m[0, 1] ** 2 + m[0, 0] * m[2, 2] - m[0, 2] ** 2
              + m[1, 1] * m[2, 2] - m[1, 2] ** 2)
    return ca.vertcat(ca.trace(m), minors, ca.det(m))


def condition_rows(jacobian: ca.SX, tau: ca.SX, limit: ca.SX, scale: ConditionScale) -> ca.SX:
    """The six rows (all >= 0 for some tau exactly when cond(J) <= limit), symbolic.

    Parameters
    ----------
    jacobian : casadi.SX
        (9,) dH/dq row by row (the ``jacobian`` output of the model's ``kinematics``).
    tau : casadi.SX
        The auxiliary variable, t / ``scale.lam_min`` (dimensionless).
    limit : casadi.SX
        The condition-number limit c (dimensionless, > 1).
    scale : ConditionScale
        The robot's fixed scales.

    Returns
    -------
    casadi.SX
        (6,) the characteristic coefficients of D (A - t I) D, then those of
        (c^2 t I - A) / lambda_max(A_home); dimensionless.
    """
    jt = ca.reshape(jacobian, 3, 3)  # column j is row j of J: this is J^T
    a = ca.mtimes(jt, jt.T)
    t = scale.lam_min * tau
    d = ca.diag(ca.DM(scale.d))
    lower = ca.mtimes([d, a - t * ca.SX.eye(3), d])
    upper = (limit**2 * t * ca.SX.eye(3) - a) / scale.lam_max
    return ca.vertcat(_char_coefficients(lower), _char_coefficients(upper))


def eigen_extremes(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest and largest eigenvalue of A = J^T J at poses q (N, 3), each (N,)."""
    jac = robot.evaluate("kinematics", np.atleast_2d(q))[7].reshape(-1, 3, 3)
    lam = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", jac, jac))
    return lam[:, 0], lam[:, -1]


def aux_guess(robot: Robot, q: np.ndarray, limit: float, scale: ConditionScale) -> np.ndarray:
    """A starting value of tau at poses q (N, 3), (N,).

    t = sqrt(lambda_min lambda_max / c^2), the geometric middle of the interval
    [lambda_max / c^2, lambda_min] of the t that satisfy the rows, clipped into it; the
    interval's midpoint where it is empty (the pose passes the limit).
    """
    lo_eig, hi_eig = eigen_extremes(robot, q)
    lo, hi = hi_eig / limit**2, lo_eig
    t = np.where(lo <= hi, np.clip(np.sqrt(np.abs(lo_eig * hi_eig)) / limit, lo, hi),
                 0.5 * (lo + hi))
    return t / scale.lam_min


def relative_margin(robot: Robot, q: np.ndarray, limit: float) -> float:
    """min over the poses q (N, 3) of (c - cond(J)) / c (negative: the limit is passed)."""
    jac = robot.evaluate("kinematics", np.atleast_2d(q))[7].reshape(-1, 3, 3)
    cond = robot.condition_number(jac)
    return float(np.min((limit - cond) / limit))
