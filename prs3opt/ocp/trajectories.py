"""The solution sampled: the plan as continuous trajectories of piecewise-constant jerk.

Every transcription describes the same trajectories: the exact solution of x''' = u with a
piecewise-constant jerk u on N intervals, C2 piecewise cubics that :class:`PiecewiseCubic`
evaluates (the dense verification samples the very same polynomials). In ``track`` the cubic
is q itself (:class:`JointTrajectory`); in the path modes it is the path parameter sigma,
mapped through the reference's path (:class:`PathTrajectory`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from prs3opt.reference import Reference

__all__ = ["PiecewiseCubic", "JointTrajectory", "PathTrajectory", "flow"]


def flow(x: Any, v: Any, a: Any, u: Any, h: Any) -> tuple[Any, Any, Any]:
    """The exact flow of x''' = u over a time ``h`` (s) from x, v = dx and a = ddx.

    x+ = x + h v + h^2/2 a + h^3/6 u, v+ = v + h a + h^2/2 u, a+ = a + h u, elementwise, on
    NumPy arrays or CasADi expressions: the transcriptions' continuity constraints and check
    points (:meth:`PiecewiseCubic.sample` evaluates the same cubics).
    """
    return (x + h * v + h**2 / 2 * a + h**3 / 6 * u, v + h * a + h**2 / 2 * u, a + h * u)


@dataclass(frozen=True)
class PiecewiseCubic:
    """The exact solution of x''' = u with u constant on each interval.

    Parameters
    ----------
    duration : float
        Total time, s (intervals of equal length duration / N unless ``breaks`` is given).
    nodes : numpy.ndarray
        (N + 1, 3 n): x, dx, ddx at the nodes (n coordinates each).
    jerk : numpy.ndarray
        (N, n): the control on each interval.
    breaks : numpy.ndarray, optional
        (N + 1,): the node times, s, increasing from 0 to ``duration`` (intervals of
        different lengths).
    """

    duration: float
    nodes: np.ndarray
    jerk: np.ndarray
    breaks: np.ndarray | None = None

    @property
    def intervals(self) -> int:
        """Number of intervals N."""
        return self.jerk.shape[0]

    @property
    def times(self) -> np.ndarray:
        """Node times, s, (N + 1,)."""
        if self.breaks is not None:
            return np.asarray(self.breaks, dtype=float)
        return np.linspace(0.0, self.duration, self.intervals + 1)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x, dx, ddx, dddx at times t (s), each (len(t), n); right-continuous jerk."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)
        n_int, n = self.jerk.shape
        if self.breaks is None:
            h = self.duration / n_int
            k = np.minimum((t / h).astype(int), n_int - 1)
            tau = (t - k * h)[:, None]
        else:
            k = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, n_int - 1)
            tau = (t - self.breaks[k])[:, None]
        x0, v0, a0 = (self.nodes[k, i * n:(i + 1) * n] for i in range(3))
        u = self.jerk[k]
        x = x0 + v0 * tau + a0 * tau**2 / 2 + u * tau**3 / 6
        v = v0 + a0 * tau + u * tau**2 / 2
        a = a0 + u * tau
        return x, v, a, u.copy()


class JointTrajectory:
    """A plan in joint space: q(t) and its derivatives from a :class:`PiecewiseCubic`."""

    def __init__(self, cubic: PiecewiseCubic) -> None:
        self.cubic = cubic
        self.duration = cubic.duration

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """q, dq, ddq, dddq at t (s), each (len(t), 3)."""
        return self.cubic.sample(t)

    def progress(self, t: np.ndarray) -> np.ndarray:
        """The reference time matched at t: t itself (track follows the reference's clock)."""
        return np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)


class PathTrajectory:
    """A plan along the reference's path: q(t) = q_ref(sigma(t)), sigma a piecewise cubic.

    The chain rule gives dq = q' sd, ddq = q'' sd^2 + q' sdd and
    dddq = q''' sd^3 + 3 q'' sd sdd + q' sddd, with q', q'', q''' the reference's exact
    derivatives at sigma.
    """

    def __init__(self, cubic: PiecewiseCubic, reference: Reference) -> None:
        self.cubic = cubic
        self.reference = reference
        self.duration = cubic.duration

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """q, dq, ddq, dddq at t (s), each (len(t), 3)."""
        s, sd, sdd, sddd = self.cubic.sample(t)
        sigma = np.clip(s[:, 0], 0.0, self.reference.duration)
        q, q1, q2, q3 = self.reference.evaluate(sigma)
        dq = q1 * sd
        ddq = q2 * sd**2 + q1 * sdd
        dddq = q3 * sd**3 + 3 * q2 * sd * sdd + q1 * sddd
        return q, dq, ddq, dddq

    def progress(self, t: np.ndarray) -> np.ndarray:
        """sigma(t): the reference time reached at plan time t, s."""
        return np.clip(self.cubic.sample(t)[0][:, 0], 0.0, self.reference.duration)

