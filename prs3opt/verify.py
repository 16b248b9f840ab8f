"""Dense verification of a plan: every limit on a grid of at least 1 kHz.

The trajectory is sampled exactly as the transcription integrates it (the piecewise cubic of
:class:`~prs3opt.ocp.trajectories.PiecewiseCubic`, mapped through the reference's path in the
path modes), and every quantity is recomputed with the robot's numeric model
(:meth:`Robot.evaluate`), independently of the OCP's constraint functions.

Every limit is judged by the one rule of :mod:`prs3opt.limits`
(:func:`~prs3opt.limits.margin_of`): the nominal bound the user wrote, with no tolerance
beyond floating-point rounding (:data:`prs3opt.limits.RELATIVE_TOLERANCE`, relative). The
OCP backs off from its bounds by what this check needs (:mod:`prs3opt.plan`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from prs3opt.between_samples import between_samples_margins
from prs3opt.exceptions import VerificationError
from prs3opt.limits import AngleBounds, Margin, margin_of, nominal_bounds, slider_key
from prs3opt.tape import Tape

if TYPE_CHECKING:
    from prs3opt.config import Limits
    from prs3opt.model.ankle import AnkleTarget
    from prs3opt.ocp.problem import OcpProblem

__all__ = [
    "Margin",
    "DenseTrajectory",
    "Verification",
    "dense_grid",
    "sample_dense",
    "with_ankle",
    "dense_margins",
    "verify",
    "verification_error",
]


@dataclass(frozen=True)
class DenseTrajectory:
    """A plan sampled on the dense grid; (N,) or (N, 3) arrays, SI units."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    dddq: np.ndarray
    x: np.ndarray
    y: np.ndarray
    gamma: np.ndarray
    H: np.ndarray
    dH: np.ndarray
    ddH: np.ndarray
    dddH: np.ndarray
    omega: np.ndarray
    F: np.ndarray
    theta: np.ndarray
    cone: np.ndarray
    root_argument: np.ndarray
    condition: np.ndarray
    q_ref: np.ndarray
    progress: np.ndarray
    #: The patient's ankle centre in G, (N, 3), m (None without a patient;
    #: :func:`with_ankle`).
    ankle: np.ndarray | None = None
    #: The reference's height offset z_off at the reached progress, (N,), m: the ankle
    #: centre belongs at its home position raised by it.
    ankle_offset: np.ndarray | None = None


@dataclass(frozen=True)
class Verification:
    """The result of a dense check: the samples and every limit's margin."""

    dense: DenseTrajectory
    margins: dict[str, Margin] = field(default_factory=dict)

    @property
    def violations(self) -> list[Margin]:
        """The limits passed beyond their tolerance."""
        return [m for m in self.margins.values() if m.violated]

    @property
    def ok(self) -> bool:
        """True when no limit is violated beyond its tolerance."""
        return not self.violations


def dense_grid(duration: float, rate: float = 1000.0) -> np.ndarray:
    """Uniform times on [0, duration] at no less than ``rate`` Hz (both ends included), s."""
    if rate < 1000.0:
        raise ValueError(f"the dense grid needs at least 1 kHz, got {rate:g} Hz")
    n = int(np.ceil(duration * rate)) + 1
    return np.linspace(0.0, duration, max(n, 2))


def sample_dense(problem: OcpProblem, trajectory, rate: float = 1000.0, *,
                 times: np.ndarray | None = None) -> DenseTrajectory:
    """Sample a trajectory and recompute every model quantity on the dense grid
    (:func:`dense_grid`, or the given ``times``, s, e.g. a session's grid made of its
    parts' grids).

    The kinematics, the slider motion, the load and the forces are evaluated from the
    symbolic model by :class:`~prs3opt.tape.Tape` (NumPy over the Functions'
    instructions), not by the compiled libraries the solver runs: a corrupt or foreign
    library cannot make a plan pass.
    """
    robot = problem.robot
    t = dense_grid(trajectory.duration, rate) if times is None else np.asarray(times, float)
    q, dq, ddq, dddq = trajectory.sample(t)
    progress = trajectory.progress(t)
    q_ref = problem.reference.evaluate(progress)[0]
    x, y, gamma, _h, theta, root, cone, jac = robot.tape("kinematics")(q)
    h, dh, ddh, dddh, omega = robot.tape("derivatives")(q, dq, ddq, dddq)
    lv = Tape(problem.load.function())(t[:, None], q, dq)[0]
    force = robot.tape("inverse_dynamics")(q, dq, ddq, lv)[0]
    cond = robot.condition_number(jac.reshape(-1, 3, 3))
    return DenseTrajectory(t, q, dq, ddq, dddq, x[:, 0], y[:, 0], gamma[:, 0], h, dh, ddh, dddh,
                           omega, force, theta, cone, root, cond, q_ref, progress)


def with_ankle(problem: OcpProblem, d: DenseTrajectory) -> DenseTrajectory:
    """The dense samples with the patient's ankle centre A = p + R c (NumPy, from the sampled
    pose and parasitic motion, :func:`prs3opt.model.ankle.ankle_positions`) and the
    reference's height offset at the reached progress; unchanged without an ankle."""
    if problem.ankle is None:
        return d
    from prs3opt.model.ankle import ankle_positions

    ankle = ankle_positions(d.x, d.y, d.q, d.gamma, problem.ankle.centre)
    offset = np.asarray(problem.reference.height_offset(d.progress), dtype=float).reshape(-1)
    return dataclasses.replace(d, ankle=ankle, ankle_offset=offset)


def _ankle_margins(d: DenseTrajectory, bounds: dict, ankle: AnkleTarget | None
                   ) -> list[Margin]:
    key = "ankle_misalignment_max"
    if ankle is None or key not in bounds or d.ankle is None or d.ankle_offset is None:
        return []
    from prs3opt.model.ankle import misalignment_parts

    total = misalignment_parts(d.ankle, ankle.targets(d.ankle_offset))[0]
    return [margin_of(key, total, bounds[key], d.t)]


def _force_margins(d: DenseTrajectory, bounds: dict) -> list[Margin]:
    out = []
    for j in range(3):
        for key in ("force_max", "force_min"):
            b = bounds.get(key, (np.inf,) * 3)[j]
            if np.isfinite(b):
                out.append(margin_of(slider_key(key, j + 1), d.F[:, j], b, d.t))
    return out


def _steps(d: DenseTrajectory, lower: np.ndarray) -> np.ndarray:
    """|difference quotient| of ``lower`` over each step of the grid, at the step's first
    sample (the last sample gets 0), (N, 3).

    It is the mean of the next derivative over the step, so it never passes a bound that
    the derivative keeps; where ``lower`` jumps (e.g. the slider acceleration of a path-mode
    plan that crosses a jump of the reference's acceleration at speed), it does, although
    the derivative sampled on either side of the jump may be small.
    """
    q = np.abs(np.diff(lower, axis=0)) / np.diff(d.t)[:, None]
    return np.vstack([q, np.zeros((1, lower.shape[1]))])


def _rate_margins(d: DenseTrajectory, bounds: dict) -> list[Margin]:
    out = []
    for key, arr, lower in (("slider_velocity", d.dH, d.H),
                            ("slider_acceleration", d.ddH, d.dH),
                            ("slider_jerk", d.dddH, d.ddH)):
        if key in bounds:
            # the sampled derivative and the difference quotients of the one below it
            value = np.maximum(np.abs(arr), _steps(d, lower))
            out.append(margin_of(key, value, bounds[key], d.t))
    if "platform_speed" in bounds:
        speed = np.linalg.norm(d.omega, axis=1)
        out.append(margin_of("platform_speed", speed, bounds["platform_speed"], d.t))
    return out


def _workspace_margins(d: DenseTrajectory, bounds: dict) -> list[Margin]:
    values = {"stroke_min": d.H, "stroke_max": d.H, "reachability": d.root_argument,
              "link_angle_max": d.theta, "spherical_cone": d.cone,
              "condition_max": d.condition}
    return [margin_of(key, v, bounds[key], d.t) for key, v in values.items() if key in bounds]


def _rom_margins(d: DenseTrajectory, bounds: dict) -> list[Margin]:
    out = []
    for col, name in ((1, "alpha"), (2, "beta")):
        for end in ("min", "max"):
            key = f"range_of_motion_{name}_{end}"
            if key in bounds:
                out.append(margin_of(key, d.q[:, col], bounds[key], d.t))
    return out


def _rest_margins(d: DenseTrajectory) -> list[Margin]:
    ends = np.abs(np.vstack([d.dq[[0, -1]], d.ddq[[0, -1]]]))
    return [margin_of("rest_at_ends", ends.max(axis=1), 0.0, d.t[[0, -1, 0, -1]])]


def dense_margins(d: DenseTrajectory, limits: Limits, rom: AngleBounds | None = None,
                  ankle: AnkleTarget | None = None) -> dict[str, Margin]:
    """Every limit's smallest margin over dense samples, by the limit's report name.

    Parameters
    ----------
    d : DenseTrajectory
        The samples.
    limits : Limits
        The limits in force (their nominal bounds, :func:`prs3opt.limits.nominal_bounds`).
    rom : tuple, optional
        The patient's range of motion ((alpha_lo, alpha_hi), (beta_lo, beta_hi)), rad.
    ankle : AnkleTarget, optional
        The patient's ankle centre: with samples that carry it (:func:`with_ankle`), the
        misalignment |A - (c + z_off e_z)| is judged against ``ankle_misalignment_max``.
    """
    bounds = nominal_bounds(limits, rom)
    margins = (_force_margins(d, bounds) + _rate_margins(d, bounds)
               + _workspace_margins(d, bounds) + _rom_margins(d, bounds)
               + _ankle_margins(d, bounds, ankle) + _rest_margins(d))
    return {m.name: m for m in margins}


def verify(problem: OcpProblem, trajectory, rate: float = 1000.0, *,
           raise_on_violation: bool = True) -> Verification:
    """Check every limit of a planned trajectory on a dense grid.

    Parameters
    ----------
    problem : OcpProblem
        The problem the trajectory was planned for (limits, range of motion, load).
    trajectory : JointTrajectory or PathTrajectory
        The plan, sampled as the transcription integrates it.
    rate : float
        Sampling rate, Hz (at least 1000).
    raise_on_violation : bool
        Raise VerificationError on a violation (default) or only report it.

    Returns
    -------
    Verification
        The dense samples and the smallest margin of every limit.

    Raises
    ------
    VerificationError
        When a limit is passed by more than its tolerance; the message names every
        violated limit with its value, bound, time and excess.
    """
    d = with_ankle(problem, sample_dense(problem, trajectory, rate))
    margins = dense_margins(d, problem.limits, problem.rom, problem.ankle)
    margins.update({m.name: m for m in between_samples_margins(problem, trajectory, d)})
    result = Verification(d, margins)
    if result.violations and raise_on_violation:
        raise verification_error(result.violations, rate)
    return result


def verification_error(violations: list[Margin], rate: float = 1000.0,
                       what: str = "the plan") -> VerificationError:
    """The error of a failed dense check: one line naming every violated limit with its
    value, bound, time, slider and excess; ``violations`` holds their records
    (:meth:`Margin.violation <prs3opt.limits.Margin.violation>`)."""
    undefined = [m for m in violations if not np.isfinite(m.value)]
    texts = [_undefined(undefined)] if undefined else []
    texts += [m.describe() for m in violations if np.isfinite(m.value)]
    return VerificationError(
        f"{what} fails the dense check at {rate:g} Hz and is not exported: " + "; ".join(texts),
        violations=[m.violation() for m in violations],
    )


def _undefined(margins: list[Margin]) -> str:
    """One phrase for the limits whose quantity has no value (NaN) at their worst sample:
    what is undefined, the first time, the limits and sliders (a NaN force comes from the
    patient's wrench: the motion itself is checked finite)."""
    first = min(margins, key=lambda m: m.time)
    names = list(dict.fromkeys(
        m.name.split("_between_samples")[0].rstrip("_0123456789") for m in margins))
    sliders = sorted({m.slider or int(m.name[-1]) for m in margins
                      if m.slider or m.name[-2:-1] == "_" and m.name[-1] in "123"})
    forces = all(n.startswith(("force_", "drive_thrust")) for n in names)
    what = "the forces are" if forces else \
        f"{', '.join(names)} {'is' if len(names) == 1 else 'are'}"
    on = f" on slider{'s' if len(sliders) > 1 else ''} {', '.join(map(str, sliders))}" \
        if sliders else ""
    cause = ": the patient's wrench has no value there; give a load defined over the whole" \
        " motion" if forces else ""
    return (f"{what} undefined (NaN) at t = {first.time:.6g} s{on} ({', '.join(names)}"
            f" cannot be checked){cause}")
