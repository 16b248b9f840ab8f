"""The exact regressor u = Y(q, dq, ddq) theta of the slider thrust, and its base parameters.

The mechanism's Lagrangian model (:mod:`prs3opt.model.dynamics`) is rebuilt once per geometry and
gravity with the seven inertial parameters as CasADi symbols: m_N, m_L, m_h and J_L enter it
as symbolic masses, and (Jx, Jy, Jz) as the principal moments of a massless payload at the
platform centre (which adds exactly diag(Jx, Jy, Jz) to the platform's inertia). The slider
forces F are then linear in the parameters, and ``jacobian(F, theta)`` is the mechanism's
regressor, exactly: the same expressions as the robot's inverse dynamics, no finite
differences. The drive's three columns (m_r, b, F_c) are :func:`prs3opt.drive.drive_columns`.
The result is one ``casadi.Function`` (q, dq, ddq) -> Y (3 x 10), evaluated over samples with
``map``.

Only combinations of the parameters may be identifiable from a set of samples: the **base
parameters**, found by a QR decomposition with column pivoting of the stacked regressor
(:func:`base_parameters`).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from prs3opt.drive import drive_columns
from prs3opt.identification.parameters import NAMES, PARAMETERS
from prs3opt.model.dynamics import LOAD_FIELDS, build_dynamics
from prs3opt.model.geometry import build_chain
from prs3opt.model.robot import Robot

__all__ = [
    "Regressor",
    "thrust_regressor",
    "BaseParameters",
    "base_parameters",
    "RANK_TOLERANCE",
]

#: |R_kk| / |R_00| below which a pivoted column counts as a combination of the others.
RANK_TOLERANCE = 1e-8


@functools.lru_cache(maxsize=8)
def _function(key: str) -> ca.Function:
    data = json.loads(key)
    g = data["geometry"]
    chain = build_chain(g["platform_radius"], g["base_radius"], g["link_length"])
    p = ca.SX.sym("theta", 7)
    dyn = build_dynamics(chain, platform_mass=p[0], link_mass=p[1], slider_mass=p[2],
                         link_inertia=p[3], platform_inertia=(0.0, 0.0, 0.0),
                         gravity=float(data["gravity"]))
    load = ca.SX.zeros(len(LOAD_FIELDS))
    for k, name in enumerate(("payload_Ixx", "payload_Iyy", "payload_Izz")):
        load[LOAD_FIELDS.index(name)] = p[4 + k]
    forces = ca.substitute(dyn.forces, dyn.load, load)
    mech = ca.jacobian(forces, p)
    y = ca.horzcat(mech, drive_columns(chain.dH, chain.ddH))
    return ca.Function("regressor", [chain.q, chain.dq, chain.ddq], [y],
                       ["q", "dq", "ddq"], ["Y"], {"cse": True})


class Regressor:
    """The thrust regressor of one robot's geometry and gravity.

    Parameters
    ----------
    robot : Robot
        The robot (its masses, inertias and drive data do not enter: they are the unknowns).

    Attributes
    ----------
    function : casadi.Function
        (q, dq, ddq) -> Y, 3 x 10: rows the sliders, columns :data:`PARAMETERS` (units:
        N per the parameter's unit).

    Examples
    --------
    >>> import numpy as np
    >>> from prs3opt import load_robot
    >>> from prs3opt.identification import thrust_regressor, parameter_vector
    >>> robot = load_robot("paper")
    >>> q = np.zeros((1, 3))
    >>> u = thrust_regressor(robot).evaluate(q, q, q) @ parameter_vector(robot.config)
    >>> round(float(u[0, 0]), 2)
    26.31
    """

    def __init__(self, robot: Robot) -> None:
        key = robot.config.model_dump_json(include={"geometry", "gravity"})
        self.function = _function(key)
        self._maps: dict[int, ca.Function] = {}

    def evaluate(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """Y at N samples, shape (N, 3, 10).

        Parameters
        ----------
        q, dq, ddq : numpy.ndarray, shape (N, 3)
            Poses (z m, alpha rad, beta rad) and their first and second time derivatives.
        """
        q, dq, ddq = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, dq, ddq))
        n = q.shape[0]
        if n not in self._maps:
            if len(self._maps) > 16:
                self._maps.clear()
            self._maps[n] = self.function.map(n)
        out = np.asarray(self._maps[n](q.T, dq.T, ddq.T))
        return out.reshape(3, n, len(PARAMETERS)).transpose(1, 0, 2)


def thrust_regressor(robot: Robot) -> Regressor:
    """The thrust regressor of a robot (its symbolic Function is cached per geometry)."""
    return Regressor(robot)


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations of the parameters for one stacked regressor.

    With the regressor's columns scaled (W = Y diag(scales), phi = theta / scales) and
    pivoted, W P = Q R; the first ``rank`` pivoted columns are independent, every other
    column is a combination of them, W_dep = W_ind beta, so that W phi = W_ind phi_base with
    phi_base = phi_ind + beta phi_dep: only phi_base is identifiable.

    Attributes
    ----------
    independent : tuple of int
        Indices (into :data:`PARAMETERS`) of the base set, in pivot order.
    dependent : tuple of int
        Indices of the parameters that are combinations of the base set.
    combination : numpy.ndarray, shape (rank, n - rank)
        beta, in scaled units.
    diagonal : numpy.ndarray, shape (n,)
        |R_kk| of each parameter's column (indexed like :data:`PARAMETERS`): the part of its
        scaled column's norm not explained by the columns pivoted before it, N.
    scales : numpy.ndarray, shape (n,)
        The column scales.
    """

    independent: tuple[int, ...]
    dependent: tuple[int, ...]
    combination: np.ndarray
    diagonal: np.ndarray
    scales: np.ndarray

    @property
    def rank(self) -> int:
        """Number of base parameters."""
        return len(self.independent)

    def values(self, theta: np.ndarray) -> np.ndarray:
        """The base parameters of theta (10,), in the units of the independent ones (SI)."""
        phi = np.asarray(theta, dtype=float) / self.scales
        ind, dep = list(self.independent), list(self.dependent)
        base = phi[ind] + (self.combination @ phi[dep] if dep else 0.0)
        return base * self.scales[ind]

    def coefficients(self) -> np.ndarray:
        """(rank, 10): base = coefficients @ theta (SI)."""
        out = np.zeros((self.rank, len(self.scales)))
        for r, k in enumerate(self.independent):
            out[r, k] = 1.0
            for c, j in enumerate(self.dependent):
                out[r, j] = self.combination[r, c] * self.scales[k] / self.scales[j]
        return out

    def describe(self) -> list[str]:
        """Each base parameter as a readable sum, e.g. ``platform_mass + 3 link_mass``."""
        out = []
        for row in self.coefficients():
            terms = []
            for j, c in enumerate(row):
                if abs(c) > 1e-9:
                    coef = "" if abs(c - 1.0) < 1e-12 else f"{c:.6g} "
                    terms.append(f"{coef}{NAMES[j]}")
            out.append(" + ".join(terms).replace("+ -", "- "))
        return out


def base_parameters(stacked: np.ndarray, scales: np.ndarray, *,
                    rtol: float = RANK_TOLERANCE) -> BaseParameters:
    """The base parameters of a stacked regressor, by QR with column pivoting.

    Parameters
    ----------
    stacked : numpy.ndarray, shape (M, 10)
        Regressor rows (N per parameter unit), e.g. ``Y.reshape(-1, 10)``.
    scales : numpy.ndarray, shape (10,)
        Column scales (:func:`~prs3opt.identification.parameters.parameter_scales`).
    rtol : float
        A pivoted column whose |R_kk| is below rtol |R_00| is a combination of the others.

    Returns
    -------
    BaseParameters
    """
    w = np.asarray(stacked, dtype=float) * scales
    r, perm = scipy.linalg.qr(w, mode="r", pivoting=True)
    diag = np.abs(np.diag(r))
    rank = int(np.sum(diag > rtol * diag[0])) if diag[0] > 0 else 0
    ind, dep = perm[:rank], perm[rank:]
    beta = (scipy.linalg.solve_triangular(r[:rank, :rank], r[:rank, rank:])
            if dep.size else np.zeros((rank, 0)))
    full = np.zeros(len(PARAMETERS))
    full[perm[: diag.size]] = diag
    return BaseParameters(tuple(int(i) for i in ind), tuple(int(i) for i in dep), beta,
                          full, np.asarray(scales, dtype=float))
