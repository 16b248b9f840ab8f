"""Benchmark: optimal excitation and identification on the virtual lab (issue 18's targets).

1. ``plan_excitation``: the D-optimal excitation of the paper robot (30 s), planned and
   verified; its base regressor's condition number against the hand-written multi-sine.
2. Three prototypes whose parameters differ 10-30 % from the nominal ones (seeds 1-3; a
   Coulomb friction of 3 N where the nominal has none) follow the excitation's setpoints under
   the designed servo in MuJoCo; the log has 1 um encoder quantisation and 0.5 N thrust noise.
3. ``prs3opt identify`` on each 30 s, 1 kHz log (wall time of the command, 2 cores shared).
4. The identified and the nominal robot predict the prototype's mechanism forces and drive
   thrust on an unseen motion (circumduction with a vertical oscillation, 8 s).
5. The same with the multi-sine as the excitation.

Run: ``MPLBACKEND=Agg .venv/bin/python benchmarks/bench_identify.py``.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from prs3opt import Motion, load_robot
from prs3opt.identification import (
    NAMES,
    compare_on_motion,
    fit_parameters,
    identify,
    log_csv_text,
    parameter_differences,
    parameter_scales,
    parameter_vector,
    perturbed_robot,
    plan_excitation,
    read_log,
    run_experiment,
    thrust_regressor,
)
from prs3opt.servo import design_servo, plant_model
from prs3opt.stream import smooth_setpoints

SEEDS = (1, 2, 3)


def unseen_motion():
    period = 8.0
    env = f"sin(pi*t/{period})**2"
    m = Motion(f"0.015*{env}*sin(2*pi*t/1.6)", f"0.22*{env}*sin(2*pi*t/2)",
               f"0.22*{env}*cos(2*pi*t/2)").sample(np.linspace(0.0, period, 801))
    return m.t, m.q, m.dq, m.ddq


def multisine_setpoints(robot, exc):
    t = np.arange(0.0, exc.plan.plan.duration + 1e-9, 1e-3)
    q, dq, ddq, dddq = exc.multisine.sample(t)
    s = robot.slider_motion(q, dq, ddq, dddq)
    return smooth_setpoints(robot, t, s.H, s.dH, s.ddH, seed=q[0])


def main() -> None:
    robot = load_robot("paper")
    started = time.perf_counter()
    exc = plan_excitation(robot, duration=30.0)
    t_exc = time.perf_counter() - started
    print(f"excitation: {exc.plan.plan.duration:g} s, IPOPT {exc.design.status} in"
          f" {exc.design.iterations} iterations ({exc.design.solve_time:.1f} s), planned and"
          f" verified in {t_exc:.1f} s in all")
    print(f"condition number: designed {exc.condition:.4g},"
          f" multi-sine {exc.multisine_condition:.4g}")
    sp = exc.plan.setpoints
    design = design_servo(plant_model(robot, sp.q))
    ms_sp = multisine_setpoints(robot, exc)
    unseen = unseen_motion()
    rows = []
    spreads: dict[str, list] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in SEEDS:
            truth = perturbed_robot(robot.config, seed=seed)
            diffs = parameter_differences(truth, robot.config)
            spread = [abs(v) for v in diffs.values() if np.isfinite(v)]
            for label, stream in (("designed", sp), ("multi-sine", ms_sp)):
                t0 = time.perf_counter()
                run = run_experiment(truth, stream, design, quantum=1e-6, noise=0.5, seed=seed)
                t_sim = time.perf_counter() - t0
                path = Path(tmp) / f"log_{seed}_{label}.csv"
                path.write_text(log_csv_text(run.log))
                out = Path(tmp) / f"id_{seed}_{label}"
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "prs3opt.cli", "identify", str(path),
                                "--robot", "paper", "--out", str(out)], check=True,
                               capture_output=True)
                t_cli = time.perf_counter() - t0
                ident = identify(read_log(path), robot)
                cmp = compare_on_motion(truth, {"identified": ident.robot,
                                                "nominal": robot.config}, *unseen)
                held = ident.errors()["held_out"]
                st = ident.states
                free = fit_parameters(thrust_regressor(robot).evaluate(st.q, st.dq, st.ddq),
                                      ident.measured, parameter_vector(robot.config),
                                      parameter_scales(robot.config), max_relative_error=1e9)
                spreads.setdefault(label, []).append(free.relative_errors())
                rows.append((seed, label, min(spread), max(spread), t_sim, t_cli,
                             ident.wall_time, len(ident.fit.unexcited),
                             held["identified"]["relative_rms"],
                             cmp["identified"]["force"]["relative_rms"],
                             cmp["identified"]["thrust"]["relative_rms"],
                             cmp["nominal"]["force"]["relative_rms"],
                             cmp["nominal"]["thrust"]["relative_rms"]))
    print("\nseed excitation  change%   sim[s] cli[s] identify[s] kept  held-out%"
          "  unseen F% u% (identified)  unseen F% u% (nominal)")
    for r in rows:
        print(f"{r[0]:4d} {r[1]:10s} {100 * r[2]:4.1f}-{100 * r[3]:4.1f} {r[4]:7.2f} {r[5]:6.2f}"
              f" {r[6]:10.2f} {r[7]:5d} {100 * r[8]:9.2f}  {100 * r[9]:9.3f} {100 * r[10]:6.3f}"
              f"             {100 * r[11]:6.2f} {100 * r[12]:6.2f}")
    print("\nrelative standard errors with every base parameter fitted (median of the seeds):")
    print("parameter            designed  multi-sine")
    med = {k: np.median(np.array(v), axis=0) for k, v in spreads.items()}
    for j, name in enumerate(NAMES):
        print(f"{name:20s} {med['designed'][j]:9.4f} {med['multi-sine'][j]:11.4f}")


if __name__ == "__main__":
    main()
