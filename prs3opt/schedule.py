"""``time_optimal`` as a schedule: the holds and rests at their prescribed lengths, each run
of motion between them hurried alone.

The reference is cut into stretches (:func:`prs3opt.reachability.stretches`): holds and
rests, where the pose stands still, and runs of moving pieces between them. A hold is the
therapy, not a part of the path to hurry through: it keeps its prescribed duration, with
the path parameter sigma running at the reference's pace over it (d sigma/dt = 1: the pose
stands still, so this has no effect on the motion). Only the runs are hurried:

* the reachability stage (TOPP-RA, :func:`prs3opt.reachability.reachability_profile`) gives
  the jerk-free optimum of every run in milliseconds; at the default step and at twice it
  (Richardson's extrapolation of the two) it is the certificate's lower bound
  (:class:`Certificate`);
* without a slider jerk limit the profile itself is the plan: computed with the bounds
  backed off as the OCP's and with a check point inside every grid interval, then verified
  densely like every plan (:func:`prs3opt.plan.solve_within_limits`);
* with the jerk limit each run is planned on a fixed grid of its path, time the unknown
  (:func:`prs3opt.jerk_stage.jerk_run`), started at a smoothstep between its stops with the
  profile's durations, :data:`GUESS_STRETCH` slower; where that NLP does not converge or the
  stage does not apply (a wrench that depends on time), and without the jerk limit where the
  profile cannot be the plan, the run is an NLP of its own (:func:`prs3opt.ocp.solve_ocp` on
  a :class:`~prs3opt.reference.WindowReference` of the run, its share of the intervals),
  started at a constant pace of sigma with the profile's duration, GUESS_STRETCH slower.

The runs' plans and the holds are put together into one :class:`~prs3opt.ocp.PathTrajectory`
along the whole reference (:func:`assemble`); :func:`departures` lists where the plan's
timing differs from the prescription, and why.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from prs3opt.jerk_stage import JerkRun, jerk_run
from prs3opt.limits import nominal_bounds
from prs3opt.ocp import OcpProblem, OcpSolution, solve_ocp
from prs3opt.ocp.trajectories import PathTrajectory, PiecewiseCubic
from prs3opt.progress import phase
from prs3opt.reachability import (
    DEFAULT_STEP,
    Profile,
    Stretch,
    applicable,
    reachability_profile,
    stretches,
)
from prs3opt.reference import window

__all__ = ["Certificate", "solve_time_optimal", "profile_cubic", "assemble", "departures",
           "certificate", "solver_words", "GUESS_STRETCH", "PATH_GRID", "JERK_TRANSCRIPTION",
           "MIN_RUN_INTERVALS", "PLAN_INNER", "PLAN_STATUS"]

#: A jerk-limited run's start takes the jerk-free optimum's time times this factor (the
#: jerk limit only lengthens it). On the path grid (:mod:`prs3opt.jerk_stage`) the start
#: does not choose the optimum (1.1 and 3 give the same to 1e-6); for the OCP of a run,
#: measured on the shipped exercises (docs/performance.md), starting from the jerk-free
#: profile itself (slowed by 1.02 to 1.3) ended in local optima 9 % to 16 % longer on
#: dorsiflexion_plantarflexion, the constant pace at 1.1 to 1.5 times it reached the best.
GUESS_STRETCH = 1.5
#: Fewest OCP intervals of a run (the exercise's ``ocp.intervals`` are shared by the runs in
#: proportion to their reference durations).
MIN_RUN_INTERVALS = 20
#: Check points inside every grid interval of a jerk-free plan (at its midpoint): next to a
#: point where the path stands still the rows pass far beyond their bounds between the grid
#: points otherwise.
PLAN_INNER = 1
#: Plan the jerk-limited runs on the path grid (:mod:`prs3opt.jerk_stage`); False: each
#: run's OCP (the fallback; for tests of the OCP's own handling of a run).
PATH_GRID = True
#: The transcription's name of a run planned on the path grid (:mod:`prs3opt.jerk_stage`).
JERK_TRANSCRIPTION = "path grid"
#: The solver status of a plan that is the reachability stage's profile (no NLP).
PLAN_STATUS = "Solve_Succeeded (TOPP-RA)"
#: Where a hold's planned length differs from the prescribed one by more than this, s
#: (relative to max(1, prescribed)), it is a departure.
_EXACT = 1e-9


@dataclass(frozen=True)
class Certificate:
    """How far a time_optimal plan is from the jerk-free optimum.

    Attributes
    ----------
    lower_bound_s : float
        The jerk-free time-optimal duration of the whole schedule (holds included), s:
        Richardson's extrapolation 2 T(h) - T(2 h) of the reachability stage's discrete
        optima at the steps h and 2 h (the discrete optimum converges from above at first
        order in the step), or T(h) where that is smaller.
    grid_s : float
        T(h), the discrete jerk-free optimum at the step h, s.
    step_s : float
        h, s of reference time.
    duration_s : float
        The plan's duration, s.
    gap : float
        (duration_s - lower_bound_s) / lower_bound_s.
    """

    lower_bound_s: float
    grid_s: float
    step_s: float
    duration_s: float
    gap: float

    def to_dict(self) -> dict[str, float]:
        """report.json's ``time_optimal``."""
        return dataclasses.asdict(self)


def profile_cubic(profile: Profile) -> PiecewiseCubic:
    """sigma(t) of a profile as a piecewise cubic (zero jerk, a node at every interval's
    start with sd there and the constant sdd, the interval ends as breaks): it reproduces
    :meth:`Profile.sample` exactly."""
    nodes = np.column_stack([profile.sigma, np.append(profile.sd_start, profile.sd_end[-1]),
                             np.append(profile.sdd, 0.0)])
    return PiecewiseCubic(profile.duration, nodes, np.zeros((profile.sdd.size, 1)),
                          breaks=np.asarray(profile.t, dtype=float).copy())


def certificate(problem: OcpProblem, duration: float,
                step: float = DEFAULT_STEP) -> tuple[Certificate, Profile] | None:
    """The jerk-free bound of a problem (limits as written) and the profile at ``step``, or
    None where the reachability stage does not apply (a wrench that depends on time)."""
    if not applicable(problem):
        return None
    fine = reachability_profile(problem, step=step)
    coarse = reachability_profile(problem, step=2 * step)
    bound = min(fine.duration, 2 * fine.duration - coarse.duration)
    return Certificate(bound, fine.duration, step, float(duration),
                       float((duration - bound) / bound)), fine


def _run_problem(problem: OcpProblem, run: Stretch, intervals: int, clock: float
                 ) -> OcpProblem:
    """The problem of one run: the reference's window over it, its share of the intervals,
    and, for a wrench that depends on time, the load at the plan time ``clock`` (s) where
    the run starts."""
    whole = run.start <= 0.0 and run.end >= problem.reference.duration
    if whole and intervals == problem.options.intervals:
        return problem
    ref = problem.reference if whole else window(problem.reference, run.start, run.end)
    load, late = problem.load, ""
    if not applicable(problem) and clock:
        load = dataclasses.replace(load, time_offset=float(clock))
        late = f"|t0={clock!r}"
    key = (f"{problem.key}|run[{run.start!r},{run.end!r}]|N={intervals}{late}"
           if problem.key else "")
    return dataclasses.replace(problem, reference=ref, key=key, load=load,
                               options=problem.options.model_copy(update={"intervals": intervals}))


def _shares(runs: list[Stretch], total: int) -> list[int]:
    """Each run's OCP intervals: ``total`` shared in proportion to the runs' durations."""
    lengths = np.array([r.end - r.start for r in runs])
    return [max(MIN_RUN_INTERVALS, int(round(total * x / lengths.sum()))) for x in lengths]


def _run_cubic(profile: Profile, run: Stretch, stretch: float = 1.0) -> PiecewiseCubic:
    """A run's part of a profile as sigma(t) in the run's local sigma and time, slowed by
    ``stretch`` (t scaled by it, sd by 1 / stretch, sdd by 1 / stretch^2)."""
    k = np.flatnonzero(~profile.hold & (profile.sigma[:-1] >= run.start - 1e-12)
                       & (profile.sigma[1:] <= run.end + 1e-12))
    ends = np.append(k, k[-1] + 1)
    t = (profile.t[ends] - profile.t[k[0]]) * stretch
    nodes = np.column_stack([profile.sigma[ends] - run.start,
                             np.append(profile.sd_start[k], profile.sd_end[k[-1]]) / stretch,
                             np.append(profile.sdd[k], 0.0) / stretch**2])
    return PiecewiseCubic(float(t[-1]), nodes, np.zeros((k.size, 1)), breaks=t)


def _paced(duration: float, length: float) -> PiecewiseCubic:
    """sigma(t) at a constant pace over a run of ``length`` s of reference time in
    ``duration`` s (the NLP's start: its own grid starts and ends it at rest)."""
    pace = length / duration
    nodes = np.array([[0.0, pace, 0.0], [length, pace, 0.0]])
    return PiecewiseCubic(float(duration), nodes, np.zeros((1, 1)))


def _plan_free(problem: OcpProblem, run: Stretch) -> bool:
    """The jerk-free profile can be the plan of a run: no jerk limit, and the plan can start
    and end at rest (at a path end the path's q' vanishes, else the profile would leave
    with a step of acceleration)."""
    if problem.limits.slider_jerk is not None:
        return False
    ends = [s for s, at_end in ((run.start, run.start <= 0.0),
                                (run.end, run.end >= problem.reference.duration)) if at_end]
    if not ends:
        return True
    eps = 1e-9 * problem.reference.duration
    s = np.clip(np.array(ends), eps, problem.reference.duration - eps)
    return bool(np.abs(problem.reference.evaluate(s)[1]).max() <= 1e-9)


def assemble(problem: OcpProblem, pieces: list[tuple[Stretch, PiecewiseCubic | None]]
             ) -> tuple[PathTrajectory, list[dict[str, Any]]]:
    """One trajectory along the whole reference of the runs' sigma(t) (each in its run's
    local sigma and time) and the holds (sigma at the reference's pace for the hold's
    prescribed duration), and the schedule's record: per stretch its kind (``hold`` or
    ``motion``), its reference times and its plan times, s."""
    nodes, jerk, breaks, record = [], [], [], []
    clock = 0.0
    for st, cubic in pieces:
        if cubic is None:
            nodes.append(np.array([[st.start, 1.0, 0.0]]))
            jerk.append(np.zeros((1, 1)))
            breaks.append(np.array([clock]))
            length = st.end - st.start
        else:
            n = cubic.nodes[:-1].copy()
            n[:, 0] += st.start
            nodes.append(n)
            jerk.append(cubic.jerk)
            breaks.append(clock + cubic.times[:-1])
            length = float(cubic.duration)
        record.append({"kind": "hold" if cubic is None else "motion", "start": st.start,
                       "end": st.end, "t_start": clock, "t_end": clock + length})
        clock += length
    last = pieces[-1]
    end = (np.array([[last[0].end, 1.0, 0.0]]) if last[1] is None
           else last[1].nodes[-1:] + np.array([[last[0].start, 0.0, 0.0]]))
    cubic = PiecewiseCubic(clock, np.vstack(nodes + [end]), np.vstack(jerk),
                           breaks=np.concatenate(breaks + [[clock]]))
    return PathTrajectory(cubic, problem.reference), record


def solve_time_optimal(problem: OcpProblem, *, warm_start: OcpSolution | None = None
                       ) -> OcpSolution:
    """Plan ``time_optimal`` as a schedule: holds and rests at their prescribed durations,
    every run of motion hurried (see the module's docstring).

    Parameters
    ----------
    problem : OcpProblem
        A ``time_optimal`` problem (its back-off applies to the plan, not to the bound).
    warm_start : OcpSolution, optional
        An earlier plan of this function (its :attr:`~OcpSolution.parts`: each run's NLP
        starts from its own where the structure is the same).

    Returns
    -------
    OcpSolution
        The whole plan; ``stats["time_optimal"]`` holds the :class:`Certificate` (None where
        the stage does not apply), ``stats["schedule"]`` the stretches (:func:`assemble`),
        ``stats["bound"]`` the bound and its profile with what they depend on (reused by a
        re-plan of the same problem and limits: the bound does not depend on the back-off),
        ``parts`` the runs' NLP solutions (None for a run whose plan is the profile).

    Raises
    ------
    InfeasiblePlan
        A run's NLP failed, or the path cannot be traversed within the limits.
    """
    if problem.mode != "time_optimal":
        raise ValueError(f"the schedule plans time_optimal only, not {problem.mode!r}")
    start = time.perf_counter()
    parts = stretches(problem.reference)
    runs = [s for s in parts if not s.hold]
    if not runs:  # nothing moves: every stretch is a hold
        return _single(problem, warm_start)
    # the bound does not depend on the back-off: a re-plan of the same problem reuses it
    kept = warm_start.stats.get("bound") if warm_start is not None else None
    key = _bound_key(problem)
    if kept is not None and key and kept[0] == key:
        bound = kept[1]
    else:
        phase("the jerk-free time-optimal bound (TOPP-RA)")
        bound = certificate(problem, 0.0)
    free = [_plan_free(problem, r) for r in runs]
    plan_profile = None
    if bound is not None and any(free):
        plan_profile = reachability_profile(problem, backoff=True, inner=PLAN_INNER, settle=True)
    stage_time = time.perf_counter() - start
    shares = _shares(runs, problem.options.intervals)
    previous = list(warm_start.parts) if warm_start is not None else []
    solutions: list[OcpSolution | None] = []
    cubics: list[PiecewiseCubic] = []
    for i, run in enumerate(runs):
        clock = sum(s.end - s.start for s in parts if s.hold and s.end <= run.start) + sum(
            float(c.duration) for c in cubics)
        if free[i] and plan_profile is not None:
            solutions.append(None)
            cubics.append(_run_cubic(plan_profile, run))
            continue
        if len(runs) > 1:
            phase(f"run {i + 1} of {len(runs)} of the motion")
        old = previous[i] if i < len(previous) else None
        if _on_path_grid(problem, bound is not None):
            sol = _jerk_plan(problem, run, bound[1], old)
            if sol is not None:
                solutions.append(sol)
                cubics.append(sol.trajectory.cubic)
                continue
        sub = _run_problem(problem, run, shares[i], clock)
        old = old if old is not None and old.key == sub.key and sub.key else None
        guess = None
        if bound is not None and old is None:
            guess = PathTrajectory(_paced(_run_cubic(bound[1], run).duration * GUESS_STRETCH,
                                          run.end - run.start), sub.reference)
        sol = solve_ocp(sub, warm_start=old, guess=guess)
        solutions.append(sol)
        cubics.append(sol.trajectory.cubic)
    it = iter(cubics)
    trajectory, record = assemble(problem, [(s, None if s.hold else next(it)) for s in parts])
    cert = None
    if bound is not None:
        b = bound[0]
        cert = dataclasses.replace(b, duration_s=trajectory.duration,
                                   gap=(trajectory.duration - b.lower_bound_s) / b.lower_bound_s)
    out = _combined(problem, trajectory, record, runs, solutions, cert, stage_time)
    out.stats["bound"] = (key, bound)
    return out


def _on_path_grid(problem: OcpProblem, applies: bool) -> bool:
    """A jerk-limited run is planned on the path grid: the stage applies (a wrench that does
    not depend on time), the slider jerk is limited, and ``ocp.transcription`` is ``auto``
    (an explicit transcription asks for the OCP)."""
    return (PATH_GRID and applies and problem.limits.slider_jerk is not None
            and problem.options.transcription == "auto")


def _jerk_plan(problem: OcpProblem, run: Stretch, profile: Profile,
               previous: OcpSolution | None) -> OcpSolution | None:
    """A run's jerk-limited plan on the path grid (:func:`prs3opt.jerk_stage.jerk_run`),
    started at a smoothstep between its stops with the jerk-free profile's durations times
    :data:`GUESS_STRETCH`, or from ``previous`` (the same run's, an earlier round); None
    where IPOPT did not converge (the caller plans the run with the OCP)."""
    t_of = profile.time_at

    def duration(a: float, b: float) -> float:
        return GUESS_STRETCH * float(t_of(b) - t_of(a))

    warm = previous.stats.get("jerk_run") if previous is not None else None
    phase("the jerk-limited motion on the path grid (IPOPT)")
    jr = jerk_run(problem, run, duration, warm=warm if isinstance(warm, JerkRun) else None)
    if not jr.success:
        return None
    trajectory = PathTrajectory(jr.cubic, window(problem.reference, run.start, run.end))
    return OcpSolution(
        trajectory=trajectory, duration=float(jr.cubic.duration),
        objective=float(jr.cubic.duration) / (run.end - run.start), status=jr.status,
        iterations=jr.iterations, solve_time=jr.solve_time, build_time=jr.build_time,
        warm=warm is not None and warm.key == jr.key, w=jr.w, lam_g=jr.lam_g, lam_x=jr.lam_x,
        key=jr.key, stats={"transcription": JERK_TRANSCRIPTION, "refinements": 0,
                           "jerk_run": jr})


def _bound_key(problem: OcpProblem) -> str:
    """What the jerk-free bound depends on: the problem's structure and its limits as
    written (the structure key leaves the limits out; "" for a problem without a key)."""
    if not problem.key:
        return ""
    return f"{problem.key}|{nominal_bounds(problem.limits, problem.rom)!r}"


def _single(problem: OcpProblem, warm_start: OcpSolution | None) -> OcpSolution:
    sol = solve_ocp(problem, warm_start=warm_start if warm_start and warm_start.key else None)
    return dataclasses.replace(sol, stats={**sol.stats, "time_optimal": None, "schedule": []})


def _combined(problem: OcpProblem, trajectory: PathTrajectory, record: list[dict[str, Any]],
              runs: list[Stretch], solutions: list[OcpSolution | None],
              cert: Certificate | None, stage_time: float) -> OcpSolution:
    """The schedule's plan as one solution: the runs' efforts summed, their blocks and
    junctions (at whole-reference sigma) gathered."""
    nlp = [s for s in solutions if s is not None]
    blocks: list[str] = []
    screened: dict[str, float] = {}
    extra: list[tuple] = []
    for run, s in zip(runs, solutions, strict=True):
        if s is None:
            continue
        blocks += [b for b in s.blocks if b not in blocks]
        for k, v in s.screened.items():
            screened[k] = min(v, screened.get(k, np.inf))
        extra += [(e[0], float(e[1]) + run.start, *e[2:]) for e in s.extra
                  if e[0] == "junction"]
    screened = {k: v for k, v in screened.items() if k not in blocks}
    status = nlp[-1].status if nlp else PLAN_STATUS
    stats = {"return_status": status, "success": True,
             "iter_count": sum(s.iterations for s in nlp),
             "rounds": sum(s.rounds for s in nlp),
             "transcription": (nlp[0].stats.get("transcription", "") if nlp else "topp-ra"),
             "refinements": sum(int(s.stats.get("refinements", 0)) for s in nlp),
             "time_optimal": None if cert is None else cert.to_dict(), "schedule": record,
             "stage_time": stage_time}
    duration = float(trajectory.duration)
    return OcpSolution(
        trajectory=trajectory, duration=duration,
        objective=duration / problem.reference.duration, status=status,
        iterations=stats["iter_count"], solve_time=sum(s.solve_time for s in nlp) + stage_time,
        build_time=sum(s.build_time for s in nlp),
        warm=bool(nlp) and all(s.warm for s in nlp), w=np.zeros(0), lam_g=np.zeros(0),
        lam_x=np.zeros(0), key="", stats=stats, blocks=tuple(blocks), screened=screened,
        rounds=max(stats["rounds"], 1), extra=tuple(extra), parts=tuple(solutions))


def solver_words(status: str, iterations: int) -> str:
    """How a plan was solved, for a summary line: IPOPT's status and iterations, or the
    jerk-free profile (no NLP)."""
    if status == PLAN_STATUS:
        return "the jerk-free TOPP-RA profile (no NLP)"
    return f"IPOPT {status} in {iterations} iterations"


def departures(mode: str, schedule: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Where a plan's timing departs from the prescription, and why: per stretch of the
    schedule (:func:`assemble`'s record) whose planned length differs from the prescribed
    one, its kind, reference times, both lengths (s) and the reason."""
    out = []
    for st in schedule:
        prescribed, planned = st["end"] - st["start"], st["t_end"] - st["t_start"]
        if abs(planned - prescribed) <= _EXACT * max(1.0, prescribed):
            continue
        if st["kind"] == "motion" and mode == "time_optimal":
            reason = ("time_optimal: the motion is hurried to the limits of the robot and the"
                      " patient (the path is kept)")
        else:
            reason = "unexpected: a hold or rest keeps its prescribed length in every mode"
        out.append({"kind": st["kind"], "start": st["start"], "end": st["end"],
                    "prescribed_s": prescribed, "planned_s": planned, "reason": reason})
    return out
