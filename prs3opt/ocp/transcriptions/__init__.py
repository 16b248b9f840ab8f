"""The transcriptions: ways of turning the OCP into an NLP, behind one interface.

Every transcription implements :class:`~prs3opt.ocp.transcriptions.base.Transcription` and
describes the same trajectories, the exact solution of x''' = u with a piecewise-constant
jerk u (C2 piecewise cubics):

- :class:`MultipleShootingJerk` (:mod:`.multiple_shooting`): the states at the nodes and the
  jerks as variables, tied by the exact flow;
- :class:`BSplineJerk` (:mod:`.bspline`, the default): the control points of a uniform cubic
  B-spline as the only variables;
- :class:`PhasedBSpline` (:mod:`.phased`, ``time_optimal`` only): one B-spline of sigma per
  smooth piece of the reference;

and the junctions of the reference's pieces, where the path's derivatives jump, have check
points of their own (:mod:`.junctions`). Each module reads the constraint blocks of
:mod:`prs3opt.ocp.rows`; none imports :mod:`prs3opt.ocp.solve`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from prs3opt.ocp.transcriptions.base import Built, Transcription
from prs3opt.ocp.transcriptions.bspline import BSplineJerk
from prs3opt.ocp.transcriptions.multiple_shooting import MultipleShootingJerk
from prs3opt.ocp.transcriptions.phased import PhasedBSpline

if TYPE_CHECKING:
    from prs3opt.ocp.problem import OcpProblem

__all__ = [
    "Built",
    "Transcription",
    "MultipleShootingJerk",
    "BSplineJerk",
    "PhasedBSpline",
    "TRANSCRIPTIONS",
    "transcription_for",
]

#: The transcriptions by name (``phased_bspline``: :func:`transcription_for` only, which
#: checks the mode).
TRANSCRIPTIONS: dict[str, type[Transcription]] = {"multiple_shooting_jerk": MultipleShootingJerk,
                                                  "bspline": BSplineJerk}


def transcription_for(problem: OcpProblem) -> Transcription:
    """The transcription the problem's options ask for (``auto``: the B-spline).

    Raises
    ------
    ValueError
        ``phased_bspline`` asked for outside ``time_optimal``.
    """
    name = problem.options.transcription
    if name == "auto":
        name = BSplineJerk.name
    if name == PhasedBSpline.name:
        if problem.mode != "time_optimal":
            raise ValueError(f"ocp.transcription: {name!r} plans time_optimal only, not"
                             f" {problem.mode!r}; use 'bspline' or 'auto'")
        return PhasedBSpline()
    return TRANSCRIPTIONS[name]()
