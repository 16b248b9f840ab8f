"""The OCP's problem: what a plan asks, numerically (robot, reference, mode, limits, load).

:class:`OcpProblem` collects everything the modes ask; the transcriptions
(:mod:`prs3opt.ocp.transcriptions`) turn it into an NLP and :func:`prs3opt.ocp.solve.solve_ocp`
solves it. The three modes:

``track``
    States q, dq, ddq (z, alpha, beta and their rates), jerk as control; fixed duration; the
    objective is the weighted squared deviation from q_ref(t) plus a jerk regularisation.
``time_optimal``
    The reference's geometric path q = p(sigma) is followed exactly; the states are the
    path parameter sigma (the reference's own time, s) and its rates, the duration is free
    and minimised.
``shaped``
    As ``time_optimal`` but never faster than the reference (d sigma/dt <= 1); the objective
    trades the duration against smoothness, so the plan slows down only where a limit
    needs it. The duration lies in [T_ref, max_stretch T_ref].
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import casadi as ca

from prs3opt.exercise import MODES, OcpOptions
from prs3opt.limits import DEFAULT_BACKOFF

if TYPE_CHECKING:
    from prs3opt.config import Limits
    from prs3opt.model.ankle import AnkleTarget
    from prs3opt.model.load import Load
    from prs3opt.model.robot import Robot
    from prs3opt.reference import Reference

__all__ = ["OcpProblem", "load_function", "time_invariant_load", "hessian_mode"]


@dataclass(frozen=True, eq=False)
class OcpProblem:
    """Everything the OCP needs, numerically.

    Parameters
    ----------
    robot : Robot
        The robot (its symbolic model and numeric evaluation).
    reference : Reference
        The whole reference q_ref(t), rests and repetitions included.
    mode : str
        ``track``, ``time_optimal`` or ``shaped``.
    limits : Limits
        The limits in force (robot's with the exercise's overrides).
    rom : tuple or None
        ((alpha_lo, alpha_hi), (beta_lo, beta_hi)), rad; None: no range-of-motion limit.
    load : Load
        The patient's payload, wrench and passive ankle (stiffness and damping).
    stiffness, damping : tuple of float
        Passive ankle stiffness (N m/rad) and damping (N m s/rad) about the platform's x, y,
        for a load that does not carry them; folded into ``load`` (one source of truth).
    options : OcpOptions
        Intervals, weights, solver options.
    key : str
        A text that identifies the problem's structure (for reusing a built solver).
    ankle : AnkleTarget, optional
        The patient's ankle centre and the exercise's pivot (None: no patient). With it the
        plan's ankle centre is reported, checked against ``ankle_misalignment_max`` and, in
        ``track`` with ``pivot: ankle``, tracked in the objective
        (:mod:`prs3opt.ocp.ankle`).
    backoff : mapping of str to float
        The relative back-off of each limit's bound in the NLP, by the limit's key
        (:func:`prs3opt.limits.backed_off`); a limit left out has
        :data:`~prs3opt.limits.DEFAULT_BACKOFF`. The bounds are parameters of the NLP, so a
        changed back-off reuses the built solver (the key leaves it out).
    side : {"right", "left"}
        The patient's foot (the anatomical words of the diagnoses; default right).
    """

    robot: Robot
    reference: Reference
    mode: str
    limits: Limits
    rom: tuple[tuple[float, float], tuple[float, float]] | None
    load: Load
    stiffness: tuple[float, float] = (0.0, 0.0)
    damping: tuple[float, float] = (0.0, 0.0)
    options: OcpOptions = field(default_factory=OcpOptions)
    key: str = ""
    ankle: AnkleTarget | None = None
    backoff: Mapping[str, float] = field(default_factory=dict)
    side: str = "right"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        given = any(self.stiffness) or any(self.damping)
        if given and not self.load.has_ankle:
            load = dataclasses.replace(self.load, stiffness=tuple(self.stiffness),
                                       damping=tuple(self.damping))
            object.__setattr__(self, "load", load)
        elif given and (tuple(self.stiffness), tuple(self.damping)) != (
                tuple(self.load.stiffness), tuple(self.load.damping)):
            raise ValueError("the ankle's stiffness and damping are given twice, differently")
        if self.ankle is None and getattr(self.limits, "ankle_misalignment_max", None) is not None:
            raise ValueError("ankle_misalignment_max needs the patient's ankle centre (ankle=)")

    def backoff_of(self, key: str) -> float:
        """The relative back-off of one limit's bound (a key of :data:`prs3opt.limits.LIMITS`)."""
        return float(self.backoff.get(key, DEFAULT_BACKOFF))

    @property
    def is_path_mode(self) -> bool:
        """True for time_optimal and shaped (the path is kept, the timing is free)."""
        return self.mode != "track"


def load_function(problem: OcpProblem) -> ca.Function:
    """``load(t, q, dq) -> load vector``: the patient's load with the passive ankle moment.

    The ankle's passive moment on the foot (and so on the platform it is strapped to) is
    ``-(K (alpha, beta) + D (dalpha, dbeta))`` about the platform's x and y axes
    (:func:`prs3opt.model.load.ankle_moment`), the same the numeric model uses everywhere
    (:meth:`prs3opt.model.load.Load.function`).
    """
    return problem.load.function()


def time_invariant_load(problem: OcpProblem) -> bool:
    """True when the patient's load does not depend on time (a constant wrench or none)."""
    t = ca.SX.sym("t")
    return not ca.depends_on(problem.load.symbolic(t), t)


def hessian_mode(problem: OcpProblem) -> str:
    """The Hessian option in force (``auto`` is ``gauss-newton``: measured 5 to 25 times
    faster than ``exact`` on the shipped exercises; durations agree within 2e-4; but
    ``exact`` in ``track`` with an ankle misalignment limit, whose rows bind over whole
    stretches and need their curvature: without it IPOPT does not converge)."""
    h = problem.options.hessian
    if h != "auto":
        return h
    ankle = problem.ankle is not None and problem.limits.ankle_misalignment_max is not None
    return "exact" if ankle and problem.mode == "track" else "gauss-newton"

