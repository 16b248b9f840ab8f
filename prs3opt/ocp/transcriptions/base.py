"""The transcriptions' shared interface: :class:`Transcription` and the NLP it builds.

A transcription turns an :class:`~prs3opt.ocp.problem.OcpProblem` into an NLP
(:meth:`Transcription.build`: variables, objective, dynamics, the named blocks of path
constraints of :mod:`prs3opt.ocp.rows`, boundary conditions) and reads a solution of it back
as a trajectory (:meth:`Transcription.solution_trajectory`). Concrete transcriptions:
:mod:`~prs3opt.ocp.transcriptions.multiple_shooting`,
:mod:`~prs3opt.ocp.transcriptions.bspline` and :mod:`~prs3opt.ocp.transcriptions.phased`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from prs3opt.ocp.screening import block_margins

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem
    from prs3opt.ocp.trajectories import JointTrajectory, PathTrajectory

__all__ = ["Built", "Transcription"]


@dataclass
class Built:
    """A built NLP: the solver inputs and how to read its variables."""

    nlp: dict[str, ca.MX]
    bounds: ca.Function  # p -> (lbg, ubg)
    n_w: int
    n_p: int
    blocks: tuple[str, ...]
    #: (name, rows) of the constraint vector g in order: "dynamics", the blocks, "boundary".
    segments: list[tuple[str, int]]
    #: Size of the trajectory's part of the variables (the first n_main of x).
    n_main: int = 0
    #: (block, variables) of the auxiliary variables after them
    #: (:func:`prs3opt.ocp.rows.aux_layout`).
    aux: list[tuple[str, int]] = field(default_factory=list)
    solvers: dict[str, ca.Function] = field(default_factory=dict)
    build_time: float = 0.0
    #: Check points added by refinement (see :meth:`Transcription.refine`), in order.
    extra: tuple = ()
    #: The junctions' rows (the ``junction@`` segments of g, in order) whose curvature the
    #: Gauss-Newton Hessian keeps (see :mod:`prs3opt.ocp.solve`), or None.
    curved: ca.MX | None = None
    #: ``(x, p) -> (g, jac_g_x)`` assembled from the blocks' own Jacobians where the states
    #: at the check points are affine in the variables (``track``; see
    #: :mod:`~prs3opt.ocp.transcriptions.multiple_shooting`), or None (IPOPT's is then
    #: CasADi's automatic one).
    jac_g: ca.Function | None = None

    def aux_values(self, w: np.ndarray) -> dict[str, np.ndarray]:
        """The auxiliary variables of a solution ``w``, by name (see :attr:`aux`)."""
        out, start = {}, self.n_main
        for name, size in self.aux:
            out[name] = np.asarray(w[start: start + size])
            start += size
        return out


class Transcription(ABC):
    """A way of turning the OCP into an NLP; concrete classes share this interface."""

    #: Short name used in reports.
    name: str = ""

    @abstractmethod
    def build(self, problem: OcpProblem, blocks: tuple[str, ...]) -> Built:
        """Build the NLP (variables, objective, dynamics, the named blocks of path
        constraints and the boundary constraints)."""

    @abstractmethod
    def initial_guess(self, problem: OcpProblem, previous: Any = None) -> np.ndarray:
        """The trajectory's variables to start from (the first :meth:`main_size` of the
        NLP's; :func:`solve_ocp` adds any auxiliary ones): the reference, or an earlier
        trajectory."""

    @abstractmethod
    def trajectory(self, problem: OcpProblem, nodes: np.ndarray, jerk: np.ndarray,
                   duration: float) -> JointTrajectory | PathTrajectory:
        """The continuous trajectory of a solution, interpolated as the NLP integrates it."""

    @abstractmethod
    def guess_states(self, problem: OcpProblem, previous: Any = None) -> tuple:
        """(nodes, jerk, duration): the reference's (or an earlier trajectory's) states at
        the nodes and jerks at the midpoints, at rest at both ends; the blocks of path
        constraints are screened on them."""

    @abstractmethod
    def unpack(self, problem: OcpProblem, w: np.ndarray) -> tuple:
        """(nodes, jerk, duration) of the NLP's variable vector (auxiliary variables after
        the trajectory's first :meth:`main_size` are ignored)."""

    @abstractmethod
    def main_size(self, problem: OcpProblem) -> int:
        """The number of the trajectory's variables (the NLP's first; any auxiliary
        variables of the constraint blocks follow them)."""

    @abstractmethod
    def parameters(self, problem: OcpProblem, blocks: tuple[str, ...]) -> np.ndarray:
        """The numeric parameter vector (limits and reference samples) of a problem."""

    def solution_trajectory(self, problem: OcpProblem,
                            w: np.ndarray) -> JointTrajectory | PathTrajectory:
        """The continuous trajectory of the NLP's variable vector."""
        return self.trajectory(problem, *self.unpack(problem, w))

    def margins(self, problem: OcpProblem, w: np.ndarray,
                names: tuple[str, ...]) -> dict[str, float]:
        """The smallest relative margin of each named block on the check points of a
        solution (see :func:`block_margins`)."""
        return block_margins(problem, *self.unpack(problem, w), names)

    def refine(self, problem: OcpProblem, w: np.ndarray, built: Built) -> tuple:
        """The check points the NLP should have after a solve ``w``, beyond the grid's:
        ``built.extra`` when nothing changes (the default)."""
        return built.extra

    def aux_guess(self, problem: OcpProblem, w: np.ndarray, name: str) -> np.ndarray | None:
        """Starting values of the transcription's own auxiliary variable ``name`` on the
        solution ``w`` (None: not the transcription's, a block's)."""
        return None

