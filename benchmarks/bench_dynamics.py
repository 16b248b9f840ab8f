"""Benchmark: inverse dynamics over the paper's 401 samples.

Prints microseconds per sample for the CasADi virtual machine, the compiled path and the
MuJoCo prototype pipeline, plus the model build time and the compiled load time from cache.
Run: ``.venv/bin/python benchmarks/bench_dynamics.py``. Figures go to docs/performance.md.
"""

from __future__ import annotations

import platform
import subprocess
import sys
import time

import numpy as np


def _best(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    t0 = time.perf_counter()
    import prs3opt.model.cache as model_mod
    from prs3opt.config import load_robot_config
    from prs3opt.model.cache import compiled_functions
    from prs3opt.model.symbolic import symbolic_model

    cfg = load_robot_config("paper")
    t1 = time.perf_counter()
    model = symbolic_model(cfg)
    build = time.perf_counter() - t1
    compiled_functions(model)  # make sure the library exists in the cache
    model_mod._load_compiled.cache_clear()
    t1 = time.perf_counter()
    compiled = compiled_functions(model)
    load = time.perf_counter() - t1
    del t0

    from prs3opt.experiment import load_experiment

    e = load_experiment("configs/exercises/paper_eq24.yaml")
    s, robot = e.samples, e.robot
    n = s.t.size

    def vm() -> None:
        robot.inverse_dynamics(s.q, s.dq, s.ddq, compiled=False)

    def cc() -> None:
        robot.inverse_dynamics(s.q, s.dq, s.ddq, compiled=True)

    rows = [("CasADi virtual machine (map)", _best(vm, 50) / n * 1e6)]
    if compiled is not None:
        rows.append(("compiled C (batch driver)", _best(cc, 200) / n * 1e6))
    try:
        from prs3opt.oracles.prototype import Prototype

        proto = Prototype(cfg)

        def mj() -> None:
            proto.inverse_dynamics(s.t, s.q, s.dq, s.ddq)

        rows.append(("MuJoCo prototype pipeline", _best(mj, 3) / n * 1e6))
    except ImportError as exc:  # pragma: no cover - prototype optional for the benchmark
        print(f"(MuJoCo prototype not available: {exc})", file=sys.stderr)
    cpu = platform.processor() or platform.machine()
    try:
        cpu = subprocess.run(["sh", "-c", "grep -m1 'model name' /proc/cpuinfo"],
                             capture_output=True, text=True, check=False).stdout.split(":")[-1]
    except OSError:
        pass
    print(f"machine: {cpu.strip()}, {platform.python_implementation()} {platform.python_version()}")
    print(f"date: {time.strftime('%Y-%m-%d')}")
    print(f"inverse dynamics over {n} samples, best of repeated runs")
    print(f"{'path':34s} {'us/sample':>10s}")
    for name, us in rows:
        print(f"{name:34s} {us:10.2f}")
    print(f"{'model build (symbolic)':34s} {build:10.3f} s")
    print(f"{'compiled load from cache':34s} {load:10.4f} s")


if __name__ == "__main__":
    main()
