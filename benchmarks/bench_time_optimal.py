"""Benchmark: ``time_optimal`` (the schedule of holds and runs, prs3opt/schedule.py).

Part 1, no slider jerk limit (the robot file without ``slider_jerk``; the patient's ankle
damping dropped, which toppra's linear constraints cannot hold): for circumduction,
dorsiflexion_plantarflexion and inversion_eversion, the plan (the reachability stage's
profile, verified densely, back-off rounds included) against toppra 0.6 on each run from
the plan's own end speeds, at toppra's default grid (``propose_gridpoints``) and at about
2000 points a run: the moving time, s, and the compute time (best of 3): the plan's stage
(one profile: coefficients and passes) and the whole plan (the bound, every back-off round
and the dense checks), against toppra's (constraint parameters and solve).

Part 2, every limit: each shipped exercise (configs/exercises/*.yaml) in ``time_optimal``,
cold, in a fresh NLP cache and without kept path-grid solvers: duration, the certificate's
bound and gap, NLP solves, refinement rounds, IPOPT iterations, wall and CPU time of the
whole plan, the runs' transcription (``path grid``: prs3opt/jerk_stage.py); then, for the three
exercises above, the same with other settings of the options that do not change the
problem (``ocp.intervals`` 60 and 150, ``ocp.hessian: exact``, ``ocp.screening: false``),
and the spread of the durations against the best one.

Run: ``MPLBACKEND=Agg .venv/bin/python benchmarks/bench_time_optimal.py`` (10 to 20 min on
2 shared cores).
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
OPTIONS = {"intervals 60": {"intervals": 60}, "intervals 150": {"intervals": 150},
           "hessian exact": {"hessian": "exact"}, "screening off": {"screening": False}}
REPEATS = 3


def _best(fun):
    from bench_topp import _best as best  # this folder is on the path when run as a script

    return best(fun, REPEATS)


def _no_jerk_robot():
    from prs3opt.config import load_robot_config
    from prs3opt.model.robot import load_robot

    cfg = load_robot_config("paper")
    limits = cfg.limits.model_copy(update={"slider_jerk": None})
    return load_robot(cfg.model_copy(update={"limits": limits}))


def _toppra(problem, run, sd: tuple[float, float], grid=None) -> tuple[float, float, int]:
    """toppra's moving time of one run (s), its compute time (s) and grid points, from the
    speeds ``sd`` (lowered where toppra's grid finds them uncontrollable)."""
    import toppra
    from toppra_check import PathLimits, ReferencePath

    path = ReferencePath(problem.reference, run.start, run.end)
    for factor in (1 - 1e-9, 1 - 1e-6, 0.999, 0.99, 0.9, 0.5, 0.0):
        def solve(f=factor):
            algo = toppra.algorithm.TOPPRA([PathLimits(problem)], path, gridpoints=grid,
                                           solver_wrapper="seidel")
            return algo, algo.compute_parameterization(f * sd[0], f * sd[1])
        wall, (algo, (_sdd, s, _v)) = _best(solve)
        if s is not None:
            g = algo.gridpoints
            return float(np.sum(2 * np.diff(g) / (s[:-1] + s[1:]))), wall, g.size
    return float("nan"), float("nan"), 0


def part_no_jerk() -> None:
    """Part 1: the jerk-free plan against toppra."""
    from prs3opt.exercise import load_exercise
    from prs3opt.plan import build_problem, solve_within_limits
    from prs3opt.reachability import reachability_profile, run_grid, stretches
    from prs3opt.schedule import PLAN_INNER

    robot = _no_jerk_robot()
    print("\nPart 1: no slider jerk limit, undamped; moving time s, compute ms")
    print(f"{'exercise':28s} {'plan s':>8s} {'bound s':>8s} {'rounds':>6s} {'stage ms':>8s}"
          f" {'plan ms':>8s} {'toppra s':>8s} {'grid':>5s} {'ms':>6s} {'diff %':>7s}"
          f" {'ratio':>5s} {'toppra2k':>8s} {'diff %':>7s}")
    for name in EXERCISES:
        pb, ex = build_problem(load_exercise(name), mode="time_optimal", robot=robot)
        pb = dataclasses.replace(pb, load=dataclasses.replace(pb.load, damping=(0.0, 0.0)))
        wall, plan = _best(lambda p=pb, e=ex: solve_within_limits(e, p, 1000.0))
        stage, _prof = _best(lambda p=plan.problem: reachability_profile(
            p, backoff=True, inner=PLAN_INNER, settle=True))
        rep = plan.report()
        cubic = plan.solution.trajectory.cubic
        holds = sum(s.end - s.start for s in stretches(pb.reference) if s.hold)
        ours = plan.duration - holds
        default = fine = 0.0
        t_default, points = 0.0, 0
        for st in (s for s in rep["schedule"] if s["kind"] == "motion"):
            run = next(s for s in stretches(pb.reference) if s.start == st["start"])
            sd = cubic.sample(np.array([st["t_start"], st["t_end"] - 1e-12]))[1][:, 0]
            t, w, n = _toppra(pb, run, (sd[0], sd[1]))
            default, t_default, points = default + t, t_default + w, points + n
            grid = run_grid(run, (run.end - run.start) / 2000)[0]
            fine += _toppra(pb, run, (sd[0], sd[1]), grid)[0]
        bound = rep["time_optimal"]["lower_bound_s"] - holds
        print(f"{name:28s} {ours:8.4f} {bound:8.4f} {rep['backoff']['rounds']:6d}"
              f" {1e3 * stage:8.1f} {1e3 * wall:8.1f} {default:8.4f} {points:5d}"
              f" {1e3 * t_default:6.1f} {100 * (ours / default - 1):7.3f}"
              f" {stage / t_default:5.2f} {fine:8.4f} {100 * (ours / fine - 1):7.3f}",
              flush=True)


def _plan(path: Path, **options):
    from prs3opt.exercise import load_exercise
    from prs3opt.jerk_stage import clear_solvers
    from prs3opt.ocp import clear_cache
    from prs3opt.plan import plan_exercise

    ex = load_exercise(path)
    if options:
        ex = ex.model_copy(update={"ocp": ex.ocp.model_copy(update=options)})
    clear_cache()
    clear_solvers()
    start = time.perf_counter()
    plan = plan_exercise(ex, mode="time_optimal")
    return plan, time.perf_counter() - start


def part_every_limit() -> None:
    """Part 2: every limit, every shipped exercise, then the option settings."""
    from prs3opt.exceptions import Prs3Error

    print("\nPart 2: every limit; whole plan (bound, runs' NLPs, dense checks)")
    print(f"{'exercise':34s} {'T ref s':>7s} {'T s':>7s} {'bound s':>7s} {'gap %':>6s}"
          f" {'solves':>6s} {'refine':>6s} {'iter':>5s} {'wall s':>6s} {'cpu s':>6s}"
          f"  transcription")
    best: dict[str, list[float]] = {}
    for path in sorted((ROOT / "configs" / "exercises").glob("*.yaml")):
        cpu = time.process_time()
        try:
            plan, wall = _plan(path)
        except Prs3Error as exc:
            print(f"{path.stem:34s} failed: {type(exc).__name__}: {str(exc)[:80]}")
            continue
        cpu = time.process_time() - cpu
        s, cert = plan.solution, plan.report()["time_optimal"] or {}
        best[path.stem] = [plan.duration]
        print(f"{path.stem:34s} {plan.problem.reference.duration:7.2f} {plan.duration:7.3f}"
              f" {cert.get('lower_bound_s', float('nan')):7.3f}"
              f" {100 * cert.get('gap', float('nan')):6.2f} {s.rounds:6d}"
              f" {s.stats['refinements']:6d} {s.iterations:5d} {wall:6.1f} {cpu:6.1f}"
              f"  {s.stats.get('transcription', '')}", flush=True)
    print(f"\n{'exercise':34s} {'setting':14s} {'T s':>7s} {'wall s':>6s}")
    for name in EXERCISES:
        for label, options in OPTIONS.items():
            try:
                plan, wall = _plan(ROOT / "configs" / "exercises" / f"{name}.yaml", **options)
            except Prs3Error as exc:
                print(f"{name:34s} {label:14s} failed: {type(exc).__name__}")
                continue
            best.setdefault(name, []).append(plan.duration)
            print(f"{name:34s} {label:14s} {plan.duration:7.3f} {wall:6.1f}", flush=True)
        d = np.array(best.get(name, [np.nan]))
        print(f"{name:34s} {'spread':14s} {100 * (d.max() / d.min() - 1):6.2f} % of the best"
              f" ({d.min():.3f} s)")


def main() -> None:
    """Both parts."""
    from bench_ocp import _cpu  # this folder is on the path when run as a script

    import prs3opt

    print(f"machine: {_cpu()}, {os.cpu_count()} logical"
          f" CPUs, {platform.python_implementation()} {platform.python_version()}")
    print(f"date: {date.today().isoformat()}; prs3opt {prs3opt.__version__}, CasADi"
          f" {ca.__version__}; load average {os.getloadavg()[0]:.1f}")
    part_no_jerk()
    part_every_limit()


if __name__ == "__main__":
    main()
