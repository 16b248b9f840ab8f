"""Workspace maps: the reachable (alpha, beta) region at a height and the largest free disc."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prs3opt.config import Limits
from prs3opt.model.robot import Robot

__all__ = ["WorkspaceMap", "workspace_map", "free_tilt_radius"]

#: Condition number treated as singular when no ``condition_max`` limit is set.
SINGULAR_CONDITION = 1e8


@dataclass(frozen=True)
class WorkspaceMap:
    """Reachability on an (alpha, beta) grid at height z."""

    z: float  # m
    alpha: np.ndarray  # (Na,) rad
    beta: np.ndarray  # (Nb,) rad
    ok: np.ndarray  # (Na, Nb) bool: every limit satisfied
    margin: np.ndarray  # (Na, Nb) smallest normalised margin
    radius: float  # largest tilt radius sqrt(alpha^2 + beta^2) free of every limit, rad
    binding: str  # the limit that bounds the disc
    direction: float  # direction atan2(beta, alpha) in which it binds, rad


def _feasible(robot: Robot, q: np.ndarray, limits: Limits) -> np.ndarray:
    margins = robot.workspace_margins(q, limits)
    ok = np.ones(q.shape[0], dtype=bool)
    for m in margins.values():
        ok &= m >= 0
    if limits.condition_max is None:
        k = robot.inverse_kinematics(*q.T)
        ok &= robot.condition_number(k.jacobian) < SINGULAR_CONDITION
    return ok


def free_tilt_radius(robot: Robot, z: float = 0.0, *, limits: Limits | None = None,
                     directions: int = 360, max_radius: float = 1.5, tol: float = 1e-9
                     ) -> tuple[float, str, float]:
    """The largest r such that every pose with sqrt(alpha^2 + beta^2) <= r at z is feasible.

    Rays in ``directions`` directions are sampled finely from neutral, then the first
    failure on each ray is refined by bisection (all rays at once). The disc is the
    smallest of these first failures (an estimate between rays: a direction grid of
    360 misses features narrower than 1 degree).

    Returns
    -------
    radius : float
        Radius, rad; 0 when neutral itself is infeasible.
    binding : str
        The limit that fails just outside the disc (``"none"`` when none fails).
    direction : float
        The direction atan2(beta, alpha) of that failure, rad.
    """
    lim = limits or robot.limits
    psi = np.linspace(0.0, 2 * np.pi, directions, endpoint=False)
    radii = np.linspace(0.0, max_radius, 301)
    rr, pp = np.meshgrid(radii, psi)  # (directions, 301)
    q = np.column_stack([np.full(rr.size, z), (rr * np.cos(pp)).ravel(),
                         (rr * np.sin(pp)).ravel()])
    ok = _feasible(robot, q, lim).reshape(rr.shape)
    if not ok[:, 0].all():
        return 0.0, _failing(robot, np.array([[z, 0.0, 0.0]]), lim), 0.0
    first_bad = np.where(ok.all(axis=1), radii.size, np.argmin(ok, axis=1))
    lo = radii[np.maximum(first_bad - 1, 0)]
    hi = np.where(first_bad < radii.size, radii[np.minimum(first_bad, radii.size - 1)],
                  max_radius)
    active = first_bad < radii.size
    for _ in range(60):
        if not active.any() or (hi - lo)[active].max() < tol:
            break
        mid = 0.5 * (lo + hi)
        qm = np.column_stack([np.full(psi.size, z), mid * np.cos(psi), mid * np.sin(psi)])
        okm = _feasible(robot, qm, lim)
        lo = np.where(active & okm, mid, lo)
        hi = np.where(active & ~okm, mid, hi)
    radii_found = np.where(active, lo, max_radius)
    k = int(np.argmin(radii_found))
    if not active[k]:
        return float(max_radius), "none", float(psi[k])
    q_out = np.array([[z, hi[k] * np.cos(psi[k]), hi[k] * np.sin(psi[k])]])
    return float(radii_found[k]), _failing(robot, q_out, lim), float(psi[k])


def _failing(robot: Robot, q: np.ndarray, limits: Limits) -> str:
    margins = robot.workspace_margins(q, limits)
    bad = [k for k, m in margins.items() if not m[0] >= 0]
    return bad[0] if bad else "singularity"


def workspace_map(robot: Robot, z: float = 0.0, *, extent: float = 0.8, points: int = 161,
                  limits: Limits | None = None, radius: bool = True) -> WorkspaceMap:
    """Reachability of (alpha, beta) in [-extent, extent]^2 rad at height z (m).

    ``radius=False`` skips the free-disc search (its fields are then NaN and ``"skipped"``).
    """
    lim = limits or robot.limits
    a = np.linspace(-extent, extent, points)
    b = np.linspace(-extent, extent, points)
    aa, bb = np.meshgrid(a, b, indexing="ij")
    q = np.column_stack([np.full(aa.size, z), aa.ravel(), bb.ravel()])
    margins = robot.workspace_margins(q, lim)
    ok = _feasible(robot, q, lim).reshape(aa.shape)
    scale = {"reachability": robot.config.geometry.link_length ** 2, "stroke_min": 1.0,
             "stroke_max": 1.0, "link_angle_max": 1.0, "spherical_cone": 1.0,
             "condition_max": lim.condition_max or 1.0}
    margin = np.min([m / scale[k] for k, m in margins.items()], axis=0).reshape(aa.shape)
    radius, binding, direction = (free_tilt_radius(robot, z, limits=lim) if radius
                                  else (float("nan"), "skipped", float("nan")))
    return WorkspaceMap(z, a, b, ok, margin, radius, binding, direction)
