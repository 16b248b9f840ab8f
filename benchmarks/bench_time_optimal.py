"""Benchmark: ``time_optimal`` with every limit of the robot on the shipped exercises.

For each of ``configs/exercises/{circumduction,dorsiflexion_plantarflexion,
inversion_eversion}.yaml`` in ``--mode time_optimal`` (N = 100, cold, each in a fresh NLP
cache), one row: the plan's duration against the reference's, IPOPT solves and refinement
rounds (docs/planning.md, section 1), junctions with a check point of their own, IPOPT
iterations in all, IPOPT's wall time, the whole plan's wall time (diagnosis, build, solves,
dense check), and the largest slider jerk on the 1 kHz dense grid against its limit.

Run: ``MPLBACKEND=Agg .venv/bin/python benchmarks/bench_time_optimal.py`` (about 1.5 min).
"""

from __future__ import annotations

import os
import platform
import time
from datetime import date
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXERCISES = ("circumduction", "dorsiflexion_plantarflexion", "inversion_eversion")
INTERVALS = 100


def main() -> None:
    """Plan every exercise and print one row each."""
    from bench_ocp import _cpu  # this folder is on the path when run as a script

    import prs3opt
    from prs3opt.ocp import clear_cache
    from prs3opt.plan import plan_exercise

    print(f"machine: {_cpu()}, {os.cpu_count()} logical"
          f" CPUs, {platform.python_implementation()} {platform.python_version()}")
    print(f"date: {date.today().isoformat()}; prs3opt {prs3opt.__version__}, CasADi"
          f" {ca.__version__}; N = {INTERVALS}")
    print(f"{'exercise':30s} {'T ref s':>8s} {'T s':>7s} {'solves':>6s} {'refine':>6s}"
          f" {'junct':>5s} {'iter':>5s} {'ipopt s':>8s} {'wall s':>7s} {'jerk / limit':>12s}")
    for name in EXERCISES:
        clear_cache()
        start = time.perf_counter()
        plan = plan_exercise(ROOT / "configs" / "exercises" / f"{name}.yaml",
                             mode="time_optimal", intervals=INTERVALS)
        wall = time.perf_counter() - start
        s = plan.solution
        jerk = float(np.abs(plan.dense.dddH).max()) / float(plan.problem.limits.slider_jerk)
        junctions = sum(e[0] == "junction" for e in s.extra)
        print(f"{name:30s} {plan.problem.reference.duration:8.2f} {s.duration:7.3f}"
              f" {s.rounds:6d} {s.stats['refinements']:6d} {junctions:5d} {s.iterations:5d}"
              f" {s.solve_time:8.2f} {wall:7.2f} {jerk:12.5f}")


if __name__ == "__main__":
    main()
