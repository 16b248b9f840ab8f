"""An independent time-optimal path parametrisation (TOPP) for checking the OCP.

Verscheure et al. (2009): along a fixed path q = p(s), with b = (ds/dt)^2 and a = d2s/dt2,
the actuator forces are linear in (a, b), F = m(s) a + c(s) b + g(s), and so are the slider
velocity (|v(s)|^2 b <= v_max^2), the slider acceleration (v(s) a + w(s) b) and the
platform's angular speed (|W(s)|^2 b <= w_max^2). The time T = int ds / sqrt(b) is convex
in b, and the discretised problem (constraints at grid points, a constant on each step,
b_{i+1} = b_i + 2 a_i ds_i) is solved exactly by reachability analysis (Pham & Pham 2018,
"TOPP-RA"): a backward pass computes the controllable interval of b at every grid point
with exact two-variable linear programs, a forward pass takes the greatest admissible b.

This module uses only NumPy and the robot's numeric model; it shares no code with the OCP
(:mod:`prs3opt.ocp`), so it can check the OCP's time-optimal plans independently. The
jerk limit is not linear in (a, b) and is not handled; neither is a velocity-dependent
load (ankle damping).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prs3opt.config import Limits
from prs3opt.model.robot import Robot

__all__ = ["ToppResult", "topp"]

_B_CAP = 1e8


@dataclass(frozen=True)
class ToppResult:
    """The time-optimal parametrisation: grid s (path units), b = sd^2 and the duration, s."""

    s: np.ndarray
    b: np.ndarray
    duration: float


def _coefficients(robot: Robot, q, p1, p2, load_vectors):
    zero = np.zeros_like(q)
    f0 = robot.evaluate("inverse_dynamics", q, zero, zero, load_vectors)[0]
    fa = robot.evaluate("inverse_dynamics", q, zero, p1, load_vectors)[0] - f0
    fb = robot.evaluate("inverse_dynamics", q, p1, p2, load_vectors)[0] - f0
    _h, dh, ddh, _j, omega = robot.evaluate("derivatives", q, p1, p2, zero)
    return f0, fa, fb, dh, ddh, (omega**2).sum(axis=1)


def _stage_rows(coef, limits: Limits, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows (c_a, c_b) and right-hand sides d with c_a a + c_b b <= d at grid point i."""
    f0, fa, fb, dh, ddh, w2 = (c[i] for c in coef)
    lo, hi = (np.asarray(x) for x in limits.force_bounds())
    rows, rhs = [], []
    for j in range(3):
        if np.isfinite(hi[j]):
            rows.append((fa[j], fb[j]))
            rhs.append(hi[j] - f0[j])
        if np.isfinite(lo[j]):
            rows.append((-fa[j], -fb[j]))
            rhs.append(f0[j] - lo[j])
        if limits.slider_velocity is not None:
            rows.append((0.0, dh[j] ** 2))
            rhs.append(limits.slider_velocity**2)
        if limits.slider_acceleration is not None:
            rows += [(dh[j], ddh[j]), (-dh[j], -ddh[j])]
            rhs += [limits.slider_acceleration] * 2
    if limits.platform_speed is not None:
        rows.append((0.0, w2))
        rhs.append(limits.platform_speed**2)
    rows += [(0.0, -1.0), (0.0, 1.0)]
    rhs += [0.0, _B_CAP]
    return np.asarray(rows, dtype=float), np.asarray(rhs, dtype=float)


def _lp2(c: np.ndarray, rows: np.ndarray, rhs: np.ndarray) -> float | None:
    """max c.x over {x in R^2: rows x <= rhs} by vertex enumeration (bounded polygons)."""
    n = rows.shape[0]
    i, j = np.triu_indices(n, 1)
    a1, b1, a2, b2 = rows[i, 0], rows[i, 1], rows[j, 0], rows[j, 1]
    det = a1 * b2 - a2 * b1
    ok = np.abs(det) > 1e-14 * (np.abs(rows[i]).max(axis=1) * np.abs(rows[j]).max(axis=1) + 1e-300)
    if not ok.any():
        return None
    det, i, j = det[ok], i[ok], j[ok]
    x = (rhs[i] * rows[j, 1] - rhs[j] * rows[i, 1]) / det
    y = (rows[i, 0] * rhs[j] - rows[j, 0] * rhs[i]) / det
    pts = np.column_stack([x, y])
    slack = rows @ pts.T - rhs[:, None]
    scale = 1e-9 * (np.abs(rhs)[:, None] + 1.0)
    feas = (slack <= scale).all(axis=0)
    if not feas.any():
        return None
    return float((pts[feas] @ c).max())


def topp(robot: Robot, path, limits: Limits, *, samples: int = 2001,
         load_vector: np.ndarray | None = None) -> ToppResult:
    """Time-optimal traversal of a path from rest to rest.

    Parameters
    ----------
    robot : Robot
        The robot.
    path : callable
        ``path(s) -> (q, dq/ds, d2q/ds2)`` for an array of path parameters s in [0, 1],
        each (n, 3).
    limits : Limits
        Force, slider velocity, slider acceleration and platform speed limits are used.
    samples : int
        Number of grid points along the path.
    load_vector : numpy.ndarray, optional
        A constant load vector (25,) (payload and wrench); default none.

    Returns
    -------
    ToppResult

    Raises
    ------
    ValueError
        When the path cannot be traversed from rest to rest within the limits.
    """
    s = np.linspace(0.0, 1.0, samples)
    q, p1, p2 = path(s)
    lv = np.zeros(25) if load_vector is None else np.asarray(load_vector, dtype=float)
    coef = _coefficients(robot, q, p1, p2, lv)
    ds = np.diff(s)
    upper = np.zeros(samples)
    lower = np.zeros(samples)
    for i in range(samples - 2, -1, -1):
        rows, rhs = _stage_rows(coef, limits, i)
        # next point: lower[i+1] <= b + 2 ds a <= upper[i+1]
        nxt = np.array([[2 * ds[i], 1.0], [-2 * ds[i], -1.0]])
        allr = np.vstack([rows, nxt])
        allh = np.concatenate([rhs, [upper[i + 1], -lower[i + 1]]])
        hi = _lp2(np.array([0.0, 1.0]), allr, allh)
        lo = _lp2(np.array([0.0, -1.0]), allr, allh)
        if hi is None or lo is None:
            raise ValueError(f"TOPP: no admissible velocity at s = {s[i]:.6g}")
        upper[i], lower[i] = hi, max(-lo, 0.0)
    if lower[0] > 1e-12:
        raise ValueError("TOPP: the path cannot start from rest within the limits")
    b = np.zeros(samples)
    for i in range(samples - 1):
        rows, rhs = _stage_rows(coef, limits, i)
        ca, cb = rows[:, 0], rows[:, 1]
        room = rhs - cb * b[i]
        a_hi = np.inf
        pos = ca > 1e-15
        if pos.any():
            a_hi = float((room[pos] / ca[pos]).min())
        a_hi = min(a_hi, (upper[i + 1] - b[i]) / (2 * ds[i]))
        b[i + 1] = max(b[i] + 2 * ds[i] * a_hi, 0.0) if i < samples - 2 else 0.0
    sq = np.sqrt(np.maximum(b, 0.0))
    denom = sq[:-1] + sq[1:]
    duration = float(np.sum(2 * ds / np.maximum(denom, 1e-300)))
    return ToppResult(s, b, duration)
