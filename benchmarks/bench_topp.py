"""Benchmark: the TOPP-RA reachability stage against toppra and against ``time_optimal``.

For each shipped exercise (circumduction, dorsiflexion_plantarflexion, inversion_eversion) and
two sets of limits, *forces* (force limits only: no slider velocity, acceleration or jerk
limit, no platform speed, no speed_limit) and *no jerk* (every limit of the robot and the
exercise but the slider jerk):

* the stage (:func:`prs3opt.reachability.reachability_profile`, default step) with the
  patient's ankle damping: duration of the moving parts (the runs; the rests are kept at
  their lengths on top), passes of the damping bound, wall time (coefficients + solve,
  best of 5);
* the same without the damping, and toppra on the same grid (tests/toppra_check.py: its
  coefficients from ``Robot.evaluate``; seidel solver; best of 5), both from the stage's end
  speeds: toppra's canonical constraints cannot hold the damping's sqrt(b) term;
* toppra at about 2000 grid points a run (a step of 1/2000 of the run, with grid points at
  the pieces' ends): the reference duration of the jerk-free optimum;
* ``time_optimal`` (N = 100, cold; prs3opt/schedule.py) with ``slider_jerk`` dropped (the
  stage's profile is then the plan), and with every limit (jerk included, the runs' NLPs):
  its whole duration (the rests kept) and wall time.

Run: ``MPLBACKEND=Agg .venv/bin/python benchmarks/bench_topp.py`` (about 3 min).
"""

from __future__ import annotations

import dataclasses
import os
import platform
import sys
import time
from datetime import date
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
EXERCISES = ("circumduction", "dorsiflexion_plantarflexion", "inversion_eversion")
FORCES = {"slider_velocity": None, "slider_acceleration": None, "slider_jerk": None,
          "platform_speed": None}
NO_JERK = {"slider_jerk": None}
REPEATS = 5
FINE = 2000


def _best(fun, repeats: int = REPEATS):
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fun()
        times.append(time.perf_counter() - start)
    return min(times), out


def _runs(problem):
    from prs3opt.reachability import stretches

    parts = stretches(problem.reference)
    return [s for s in parts if not s.hold], sum(s.end - s.start for s in parts if s.hold)


def _run_speeds(profile, run):
    k = np.flatnonzero((profile.sigma >= run.start - 1e-12) & (profile.sigma <= run.end + 1e-12))
    b = profile.b()[k]
    return np.sqrt(b[0]), np.sqrt(b[-1])


def _toppra_rows(problem, profile, step: float) -> tuple[float, float, float]:
    """toppra on the stage's grid (duration, best wall time) and at FINE points a run."""
    from toppra_check import toppra_duration

    from prs3opt.reachability import run_grid

    runs, _holds = _runs(problem)
    grids = [run_grid(r, step)[0] for r in runs]
    ends = [_ends(problem, g, _run_speeds(profile, r)) for r, g in zip(runs, grids,
                                                                       strict=True)]
    wall, out = _best(lambda: [toppra_duration(problem, g, *e)[0]
                               for g, e in zip(grids, ends, strict=True)])
    fine = 0.0
    for r, e in zip(runs, ends, strict=True):
        g = run_grid(r, (r.end - r.start) / FINE)[0]  # about FINE points, the pieces' ends
        try:
            fine += toppra_duration(problem, g, *_ends(problem, g, e))[0]
        except RuntimeError:
            fine = float("nan")
    return float(sum(out)), wall, fine


def _ends(problem, grid, ends):
    """The stage's end speeds, lowered where toppra finds them uncontrollable on its grid
    (round-off on the same grid; on another grid they may lie just outside: they matter
    little, the path barely moves there)."""
    from toppra_check import toppra_duration

    for factor in (1.0, 1 - 1e-9, 1 - 1e-6, 0.999, 0.99, 0.9, 0.5, 0.0):
        try:
            toppra_duration(problem, grid, *(factor * e for e in ends))
            return tuple(factor * e for e in ends)
        except RuntimeError:
            continue
    raise RuntimeError("toppra found no parametrisation, even from rest")


def _robot_without(limits: dict):
    """The paper robot without the limits set to None (a robot file may leave a limit out; an
    exercise may only tighten the hardware's)."""
    from prs3opt.config import load_robot_config
    from prs3opt.model.robot import load_robot

    cfg = load_robot_config("paper")
    dropped = {k: None for k, v in limits.items() if v is None}
    return load_robot(cfg.model_copy(update={"limits": cfg.limits.model_copy(update=dropped)}))


def _nlp(exercise, limits) -> tuple[str, str]:
    from prs3opt.exceptions import Prs3Error
    from prs3opt.ocp import clear_cache
    from prs3opt.plan import plan_exercise

    clear_cache()
    start = time.perf_counter()
    try:
        plan = plan_exercise(exercise, mode="time_optimal", robot=_robot_without(limits))
    except Prs3Error as exc:
        return f"failed ({type(exc).__name__})", f"{time.perf_counter() - start:.1f}"
    return f"{plan.duration:.4f}", f"{time.perf_counter() - start:.1f}"


def main() -> None:
    """Print one row per exercise and limit set."""
    from bench_ocp import _cpu  # this folder is on the path when run as a script

    import prs3opt
    from prs3opt.exercise import load_exercise
    from prs3opt.plan import build_problem
    from prs3opt.reachability import DEFAULT_STEP, reachability_profile, run_grid

    print(f"machine: {_cpu()}, {os.cpu_count()} logical"
          f" CPUs, {platform.python_implementation()} {platform.python_version()}")
    print(f"date: {date.today().isoformat()}; prs3opt {prs3opt.__version__}, CasADi"
          f" {ca.__version__}; step {DEFAULT_STEP} s of reference time; best of {REPEATS}")
    print("durations in s of the moving parts (the rests kept on top: + holds); times in ms;"
          " NLP: whole plan, s")
    head = (f"{'exercise':28s} {'limits':7s} {'grid':>5s} {'holds':>5s} {'stage':>8s}"
            f" {'pass':>4s} {'ms':>6s} {'undamped':>8s} {'ms':>6s} {'toppra':>8s} {'ms':>6s}"
            f" {'ratio':>5s} {'toppra2k':>8s} {'NLP nojerk':>10s} {'s':>5s}"
            f" {'NLP jerk':>9s} {'s':>5s}")
    print(head)
    for name in EXERCISES:
        base = load_exercise(name)
        for label, limits in (("forces", FORCES), ("nojerk", NO_JERK)):
            ex = base.model_copy(update={"speed_limit": None}) if label == "forces" else base
            problem = build_problem(ex, mode="time_optimal", robot=_robot_without(limits))[0]
            runs, holds = _runs(problem)
            points = sum(run_grid(r, DEFAULT_STEP)[0].size for r in runs)
            wall, prof = _best(lambda p=problem: reachability_profile(p))
            bare = dataclasses.replace(problem, load=dataclasses.replace(problem.load,
                                                                         damping=(0.0, 0.0)))
            wall_u, prof_u = _best(lambda p=bare: reachability_profile(p))
            dur_t, wall_t, fine = _toppra_rows(bare, prof_u, DEFAULT_STEP)
            nlp, nlp_s = _nlp(ex, limits)
            jerk, jerk_s = _nlp(ex, {k: v for k, v in limits.items() if k != "slider_jerk"})
            print(f"{name:28s} {label:7s} {points:5d} {holds:5.2f}"
                  f" {prof.duration - holds:8.4f} {prof.passes:4d} {1e3 * wall:6.1f}"
                  f" {prof_u.duration - holds:8.4f} {1e3 * wall_u:6.1f} {dur_t:8.4f}"
                  f" {1e3 * wall_t:6.1f} {wall / wall_t:5.2f} {fine:8.4f} {nlp:>10s}"
                  f" {nlp_s:>5s} {jerk:>9s} {jerk_s:>5s}", flush=True)


if __name__ == "__main__":
    main()
