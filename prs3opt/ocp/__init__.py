"""The exercise-shaping optimal control problem (CasADi, IPOPT), as a package.

On rockit's split: a problem that collects what is asked, transcriptions behind one
interface, a solution that is sampled.

- :mod:`~prs3opt.ocp.problem`: :class:`OcpProblem`, what the modes (``track``,
  ``time_optimal``, ``shaped``) ask;
- :mod:`~prs3opt.ocp.trajectories`: the solution sampled (:class:`PiecewiseCubic`,
  :class:`JointTrajectory`, :class:`PathTrajectory`);
- :mod:`~prs3opt.ocp.rows`: the constraint blocks, one per limit (:class:`RowBlock`), their
  bounds, symbolic rows, evaluators and the path modes' tables; :mod:`~prs3opt.ocp.condition`
  the condition-number block's rows;
- :mod:`~prs3opt.ocp.screening`: which blocks an NLP needs, where rows bulge;
- :mod:`~prs3opt.ocp.transcriptions`: multiple shooting, B-spline, phased B-spline, and the
  junctions of the reference's pieces;
- :mod:`~prs3opt.ocp.solve`: caches, warm starts, refinement rounds, :func:`solve_ocp` and
  :class:`OcpSolution`;
- :mod:`~prs3opt.ocp.feasibility`: :func:`check_feasibility`, the pre-solve diagnosis.

Every name below is re-exported here, so ``from prs3opt.ocp import solve_ocp`` works. The
constants are read where they are defined: to change one (in a test, say), set it on its
module (``prs3opt.ocp.screening.SCREEN_GUESS``), not here.
"""

from prs3opt.ocp.feasibility import check_feasibility
from prs3opt.ocp.problem import OcpProblem, hessian_mode, load_function, time_invariant_load
from prs3opt.ocp.rows import (
    INSIDE,
    TABLE_STEP,
    RowBlock,
    all_blocks,
    aux_layout,
    backed_off_bounds,
    block_bounds,
    block_limit,
    blocks_in_force,
    evaluators,
    grid_states,
    path_coefficients,
)
from prs3opt.ocp.screening import (
    REFINE_FRACTION,
    REFINE_SAMPLES,
    REFINE_SPACING,
    SCREEN_GUESS,
    SCREEN_SOLUTION,
    block_margins,
    bulges,
)
from prs3opt.ocp.solve import MAX_REFINEMENTS, OcpSolution, built_nlp, clear_cache, solve_ocp
from prs3opt.ocp.trajectories import JointTrajectory, PathTrajectory, PiecewiseCubic, flow
from prs3opt.ocp.transcriptions import (
    TRANSCRIPTIONS,
    BSplineJerk,
    Built,
    MultipleShootingJerk,
    PhasedBSpline,
    Transcription,
    transcription_for,
)

__all__ = [
    "OcpProblem",
    "OcpSolution",
    "Transcription",
    "Built",
    "MultipleShootingJerk",
    "BSplineJerk",
    "PhasedBSpline",
    "PiecewiseCubic",
    "JointTrajectory",
    "PathTrajectory",
    "TRANSCRIPTIONS",
    "RowBlock",
    "INSIDE",
    "TABLE_STEP",
    "SCREEN_GUESS",
    "SCREEN_SOLUTION",
    "REFINE_SAMPLES",
    "REFINE_FRACTION",
    "REFINE_SPACING",
    "MAX_REFINEMENTS",
    "all_blocks",
    "aux_layout",
    "backed_off_bounds",
    "block_bounds",
    "block_limit",
    "block_margins",
    "blocks_in_force",
    "bulges",
    "built_nlp",
    "check_feasibility",
    "clear_cache",
    "evaluators",
    "flow",
    "grid_states",
    "hessian_mode",
    "load_function",
    "path_coefficients",
    "solve_ocp",
    "time_invariant_load",
    "transcription_for",
]
