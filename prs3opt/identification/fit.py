"""The physically consistent least-squares fit of the parameters to a log's thrusts.

With the regressor's columns scaled by the nominal parameters (W = Y diag(s), phi = theta / s,
so that phi = 1 is the nominal robot), the fit:

1. finds the **base parameters** of the stacked regressor (QR with column pivoting,
   :func:`~prs3opt.identification.regressor.base_parameters`); every parameter whose column is
   a combination of the others keeps its nominal value, and the base set absorbs it;
2. solves the linear least squares for the base set and drops, one at a time, the parameter
   with the largest relative standard error above ``max_relative_error`` (the log does not
   excite it well enough to beat its nominal value): it keeps its nominal value too;
3. checks **physical consistency** of the whole parameter vector (every mass, inertia and the
   reflected inertia positive, the platform's principal inertias satisfying the triangle
   inequalities, both frictions non-negative:
   :func:`~prs3opt.identification.parameters.physical_constraints`).
   When the least-squares solution breaks one of these, the same least squares is solved
   under them as a convex QP by IPOPT (through CasADi).

Standard errors are those of ordinary least squares, sigma^2 (W^T W)^-1 with sigma^2 the
residual variance: exact for white thrust noise, optimistic for correlated model errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from prs3opt.identification.log import LogError
from prs3opt.identification.options import MAX_RELATIVE_ERROR
from prs3opt.identification.parameters import NAMES, PARAMETERS, physical_constraints
from prs3opt.identification.regressor import BaseParameters, base_parameters

__all__ = ["Fit", "fit_parameters", "FitError"]


_CONSTRAINT_NAMES = tuple(f"{p.name} >= floor" for p in PARAMETERS) + (
    "Jx + Jy >= Jz", "Jy + Jz >= Jx", "Jz + Jx >= Jy")


class FitError(LogError):
    """The log could not be fitted (the physically consistent QP failed)."""


@dataclass(frozen=True, eq=False)
class Fit:
    """The identified parameters and their statistics.

    Attributes
    ----------
    theta : numpy.ndarray, shape (10,)
        The parameters (SI, order of :data:`~prs3opt.identification.parameters.PARAMETERS`).
    nominal : numpy.ndarray, shape (10,)
        The nominal parameters.
    scales : numpy.ndarray, shape (10,)
        Column scales.
    identified : numpy.ndarray of bool, shape (10,)
        Which parameters the fit estimated; the others keep their nominal values.
    standard_errors : numpy.ndarray, shape (10,)
        Standard error of each identified parameter (SI; NaN where kept nominal).
    base : BaseParameters
        The base parameters of the stacked regressor.
    residual_rms : float
        RMS of the thrust residual over the fitted rows, N.
    rows : int
        Number of regression rows (3 per sample).
    constrained : bool
        Whether the least-squares solution broke physical consistency and the QP ran.
    active : tuple of str
        The physical constraints active at the solution.
    reasons : dict of str to str
        Why each parameter kept its nominal value.
    max_relative_error : float
        The threshold of relative standard error the fit applied.
    """

    theta: np.ndarray
    nominal: np.ndarray
    scales: np.ndarray
    identified: np.ndarray
    standard_errors: np.ndarray
    base: BaseParameters
    residual_rms: float
    rows: int
    constrained: bool
    active: tuple[str, ...] = ()
    reasons: dict[str, str] = field(default_factory=dict)
    max_relative_error: float = MAX_RELATIVE_ERROR

    @property
    def unexcited(self) -> tuple[str, ...]:
        """Names of the parameters the log did not excite (kept nominal)."""
        return tuple(n for n, ok in zip(NAMES, self.identified, strict=True) if not ok)

    def relative_errors(self) -> np.ndarray:
        """Standard errors relative to each parameter's scale (NaN where kept nominal)."""
        return self.standard_errors / self.scales


def _least_squares(w: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Solution, covariance factor (W^T W)^-1 and residual variance."""
    sol, *_ = np.linalg.lstsq(w, y, rcond=None)
    res = y - w @ sol
    dof = max(w.shape[0] - w.shape[1], 1)
    var = float(res @ res) / dof
    _, r = np.linalg.qr(w)
    rinv = np.linalg.inv(r)
    return sol, rinv @ rinv.T, var


def _qp(w: np.ndarray, y: np.ndarray, free: list[int], phi: np.ndarray, c: np.ndarray,
        lo: np.ndarray) -> np.ndarray:
    """min |W[:, free] x - y|^2 subject to C phi >= lo with phi[free] = x (IPOPT)."""
    fixed = [k for k in range(phi.size) if k not in free]
    x = ca.SX.sym("x", len(free))
    wf = w[:, free]
    h = wf.T @ wf / wf.shape[0]
    g = wf.T @ y / wf.shape[0]
    obj = 0.5 * ca.dot(x, ca.mtimes(ca.DM(h), x)) - ca.dot(ca.DM(g), x)
    cons = ca.mtimes(ca.DM(c[:, free]), x) + ca.DM(c[:, fixed] @ phi[fixed])
    solver = ca.nlpsol("fit", "ipopt", {"x": x, "f": obj, "g": cons},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.tol": 1e-12, "ipopt.max_iter": 500,
                        "ipopt.bound_relax_factor": 0.0})
    start = np.maximum(phi[free], 0.01)
    out = solver(x0=start, lbg=lo, ubg=np.inf)
    status = solver.stats()["return_status"]
    if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        raise FitError(f"the physically consistent fit failed: IPOPT {status}")
    return np.asarray(out["x"]).ravel()


def fit_parameters(Y: np.ndarray, u: np.ndarray, nominal: np.ndarray, scales: np.ndarray, *,
                   max_relative_error: float = MAX_RELATIVE_ERROR) -> Fit:
    """Fit the parameters to thrusts u = Y theta.

    Parameters
    ----------
    Y : numpy.ndarray, shape (M, 3, 10)
        Regressor at the fitted samples.
    u : numpy.ndarray, shape (M, 3)
        Measured thrusts, N.
    nominal : numpy.ndarray, shape (10,)
        Nominal parameters (kept where the log does not excite them).
    scales : numpy.ndarray, shape (10,)
        Column scales.
    max_relative_error : float
        Largest relative standard error of an identified parameter.

    Returns
    -------
    Fit

    Raises
    ------
    FitError
        When the physically consistent QP fails.
    """
    n = len(PARAMETERS)
    stacked = np.asarray(Y, dtype=float).reshape(-1, n)
    y = np.asarray(u, dtype=float).reshape(-1)
    w = stacked * scales
    base = base_parameters(stacked, scales)
    phi = nominal / scales
    reasons = {NAMES[k]: "a combination of the base parameters (not identifiable)"
               for k in base.dependent}
    free = list(base.independent)
    while True:
        fixed = [k for k in range(n) if k not in free]
        target = y - w[:, fixed] @ phi[fixed]
        if not free:
            sol, rel = np.zeros(0), np.zeros(0)
            break
        sol, cov, var = _least_squares(w[:, free], target)
        rel = np.sqrt(np.maximum(np.diag(cov) * var, 0.0))
        worst = int(np.argmax(rel)) if rel.size else -1
        if worst < 0 or rel[worst] <= max_relative_error:
            break
        reasons[NAMES[free[worst]]] = (
            f"not excited enough: relative standard error {rel[worst]:.3g} >"
            f" {max_relative_error:g}")
        free.pop(worst)
    est = phi.copy()
    est[free] = sol
    c, lo, _ = physical_constraints(scales)
    tol = 1e-12
    constrained = bool(np.any(c @ est < lo - tol))
    if constrained:
        est[free] = _qp(w, target, free, est, c, lo)
    res = y - w @ est
    identified = np.zeros(n, dtype=bool)
    identified[free] = True
    se = np.full(n, np.nan)
    se[free] = rel * scales[free]
    active = tuple(_CONSTRAINT_NAMES[i] for i in np.flatnonzero(c @ est < lo + 1e-7))
    return Fit(est * scales, nominal.copy(), scales.copy(), identified, se, base,
               float(np.sqrt(np.mean(res**2))), int(y.size), constrained, active, reasons,
               float(max_relative_error))
