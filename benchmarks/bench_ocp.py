"""Benchmark: the exercise-shaping OCP against a straightforward CasADi Opti formulation.

One run prints one table:

(a) the default exercise (``configs/exercises/circumduction.yaml``, shaped, N = 100): build
    time, solve time of a second solve (built NLP and solvers cached), iterations, and a warm
    re-solve after changing force_max;
(b) the paper's circle (alpha = 0.2 sin(pi t), beta = 0.2 cos(pi t), z = 0 for 4 s; the motion
    file ``configs/exercises/paper_eq24.yaml``, read by the planner as a track exercise, no
    patient) with a binding force limit (force_max a few percent below the peak force of the
    unconstrained plan found in the same run), N = 100: the same figures;
(c) the BASELINE: problem (b) written the straightforward way in this file: ``casadi.Opti``
    with states q, dq, ddq and jerk control per interval (the exact triple-integrator flow),
    the model's ``inverse_dynamics`` Function (and ``derivatives``, ``kinematics`` for the
    other limits) called once per node in a Python loop, the same limits (every limit of
    track mode, at the nodes), the same objective (tracking with jerk regularisation), the
    same start from the reference, and IPOPT with its default options
    (``opti.solver("ipopt")``, its console output sent to /dev/null).

Speed-ups: baseline solve / our solve, and baseline solve / our warm re-solve. The baseline
time is IPOPT's own wall time (``t_wall_total``, excluding Opti's solver construction), best
of two solves; the first ``opti.solve()``'s whole wall time (which constructs the solver) is
printed too. Our times are the best of two identical solves as well. The baseline constrains
the nodes only (ours: nodes and interval midpoints); ours uses the planner's defaults: the
B-spline transcription and the screening of constraint blocks (docs/planning.md, section 1).

Run: ``MPLBACKEND=Agg .venv/bin/python benchmarks/bench_ocp.py`` (about a minute).
"""

from __future__ import annotations

import contextlib
import os
import platform
import time
from collections.abc import Iterator
from datetime import date
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_EXERCISE = ROOT / "configs" / "exercises" / "circumduction.yaml"
PAPER_CIRCLE = ROOT / "configs" / "exercises" / "paper_eq24.yaml"
INTERVALS = 100
#: force_max of problem (b): this fraction of the unconstrained plan's peak force.
BINDING = 0.98
#: force_max of the warm re-solves: this fraction of the unconstrained peak (problem (b)),
#: kept above the static need (gravity alone) along the path.
TIGHTER = 0.97
#: Timed solves are repeated this many times and the best is reported (the machine may be
#: shared; the iterations are the same every time).
REPEAT = 2


# ---------------------------------------------------------------------- helpers
def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Send the C-level stdout (IPOPT's console output) to /dev/null."""
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(null)
        os.close(saved)


def _static_need(problem) -> float:
    """Largest force any slider needs to hold a pose of the reference at rest, N."""
    from prs3opt.ocp import load_function

    ref = problem.reference
    t = np.linspace(0.0, ref.duration, int(np.ceil(ref.duration * 1000)) + 1)
    q = ref.evaluate(t)[0]
    zero = np.zeros_like(q)
    lv = np.asarray(load_function(problem).map(t.size)(t[None, :], q.T, zero.T)).T
    ends = slice(None) if problem.is_path_mode else [0, -1]
    force = problem.robot.evaluate("inverse_dynamics", q[ends], zero[ends], zero[ends],
                                   lv[ends])[0]
    return float(force.max())


def _tighter(peak: float, binding: float, static: float) -> float:
    """A force_max below the binding one, kept clear of the static need."""
    return max(TIGHTER * peak, static + 0.5 * (binding - static))


# ---------------------------------------------------------------------- ours
def _ours(source, *, limits=None, warm_start=None, repeat: int = 1):
    """Plan (the best of ``repeat`` identical solves) and the wall time of plan_exercise."""
    from prs3opt.plan import plan_exercise

    best, best_wall = None, np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        plan = plan_exercise(source, intervals=INTERVALS, limits=limits, warm_start=warm_start)
        wall = time.perf_counter() - t0
        if best is None or plan.solution.solve_time < best.solution.solve_time:
            best, best_wall = plan, wall
    return best, best_wall


def _row(name: str, plan, wall: float, force_max: float | None, extra: str = "") -> dict:
    s = plan.solution
    extra = f"{extra}; blocks in the NLP: {', '.join(s.blocks) or 'none'}".lstrip("; ")
    return {"case": name, "build": s.build_time, "solve": s.solve_time, "iter": s.iterations,
            "wall": wall, "force_max": force_max, "peak": float(plan.dense.F.max()),
            "objective": s.objective, "status": s.status, "note": extra}


# ---------------------------------------------------------------------- the baseline
def baseline(problem, force_max: float) -> dict:
    """Problem (b) in track mode written the straightforward way with casadi.Opti.

    The same triple integrator (exact flow of piecewise-constant jerk), objective, boundary
    conditions, limits and initial guess as the planner's track mode; every model Function
    is called once per node in a Python loop; IPOPT with default options.
    """
    from prs3opt.ocp import load_function

    if problem.mode != "track":
        raise ValueError("the baseline is written for track mode")
    t_build = time.perf_counter()
    robot, lim, opt = problem.robot, problem.limits, problem.options
    ref = problem.reference
    n_int = opt.intervals
    t_end = ref.duration
    h = t_end / n_int
    tn = np.linspace(0.0, t_end, n_int + 1)
    tm = (np.arange(n_int) + 0.5) * h
    q_ref, dq_ref, ddq_ref, _ = ref.evaluate(tn)
    jerk_ref = ref.evaluate(tm)[3]
    inv_dyn = robot.function("inverse_dynamics")
    derivs = robot.function("derivatives")
    kin = robot.function("kinematics")
    load = load_function(problem)

    opti = ca.Opti()
    q = opti.variable(3, n_int + 1)
    dq = opti.variable(3, n_int + 1)
    ddq = opti.variable(3, n_int + 1)
    u = opti.variable(3, n_int)

    # objective: weighted squared deviation (trapezoidal weights) plus jerk regularisation
    scale = np.asarray(opt.tracking_scale, dtype=float)
    jscale = scale / 0.5**3
    obj = 0
    for k in range(n_int + 1):
        w = (0.5 if k in (0, n_int) else 1.0) / n_int
        obj += w * ca.sumsqr((q[:, k] - q_ref[k]) / scale)
    for k in range(n_int):
        obj += opt.jerk_weight * ca.sumsqr((u[:, k] - jerk_ref[k]) / jscale) / n_int
    opti.minimize(obj)

    # dynamics: exact flow of q''' = u over each interval
    for k in range(n_int):
        opti.subject_to(q[:, k + 1] == q[:, k] + h * dq[:, k] + h**2 / 2 * ddq[:, k]
                        + h**3 / 6 * u[:, k])
        opti.subject_to(dq[:, k + 1] == dq[:, k] + h * ddq[:, k] + h**2 / 2 * u[:, k])
        opti.subject_to(ddq[:, k + 1] == ddq[:, k] + h * u[:, k])

    # limits at every node, one call of each model Function per node
    f_lo, f_hi = (np.asarray(b, dtype=float) for b in lim.force_bounds())
    f_hi = np.minimum(f_hi, force_max)
    for k in range(n_int + 1):
        uk = u[:, min(k, n_int - 1)]
        lv = load(tn[k], q[:, k], dq[:, k])
        force = inv_dyn(q[:, k], dq[:, k], ddq[:, k], lv)
        for j in range(3):
            if np.isfinite(f_lo[j]):
                opti.subject_to(force[j] >= f_lo[j])
            if np.isfinite(f_hi[j]):
                opti.subject_to(force[j] <= f_hi[j])
        _h, dh, ddh, dddh, omega = derivs(q[:, k], dq[:, k], ddq[:, k], uk)
        for value, bound in ((dh, lim.slider_velocity), (ddh, lim.slider_acceleration),
                             (dddh, lim.slider_jerk)):
            if bound is not None:
                opti.subject_to(opti.bounded(-bound, value, bound))
        if lim.platform_speed is not None:
            opti.subject_to(ca.sumsqr(omega) <= lim.platform_speed**2)
        out = kin(q[:, k])  # x, y, gamma, H, theta, root argument, cone, Jacobian
        opti.subject_to(opti.bounded(lim.stroke_min, out[3], lim.stroke_max))
        if lim.link_angle_max is not None:
            opti.subject_to(opti.bounded(-lim.link_angle_max, out[4], lim.link_angle_max))
        opti.subject_to(out[5] >= 0)
        if lim.spherical_cone is not None:
            opti.subject_to(out[6] <= lim.spherical_cone)
        if problem.rom is not None:
            (a_lo, a_hi), (b_lo, b_hi) = problem.rom
            opti.subject_to(opti.bounded(a_lo, q[1, k], a_hi))
            opti.subject_to(opti.bounded(b_lo, q[2, k], b_hi))

    # start and end at rest on the reference
    for k in (0, n_int):
        opti.subject_to(q[:, k] == q_ref[k])
        opti.subject_to(dq[:, k] == 0)
        opti.subject_to(ddq[:, k] == 0)

    # initial guess: the reference (at rest at both ends)
    dq0, ddq0 = dq_ref.copy(), ddq_ref.copy()
    dq0[[0, -1]] = 0.0
    ddq0[[0, -1]] = 0.0
    opti.set_initial(q, q_ref.T)
    opti.set_initial(dq, dq0.T)
    opti.set_initial(ddq, ddq0.T)
    opti.set_initial(u, jerk_ref.T)
    opti.solver("ipopt")
    build = time.perf_counter() - t_build

    walls, ipopt_walls = [], []
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        with _quiet():
            try:
                sol = opti.solve()
                ok = True
            except RuntimeError:
                sol, ok = opti.debug, False
        walls.append(time.perf_counter() - t0)
        st = opti.stats()
        ipopt_walls.append(float(st.get("t_wall_total", walls[-1])))
    wall = walls[0]  # the first opti.solve() also constructs the solver
    qs = np.asarray(sol.value(q)).T
    dqs, ddqs = np.asarray(sol.value(dq)).T, np.asarray(sol.value(ddq)).T
    lvs = robot.load_vectors(problem.load, n_int + 1, tn)
    peak = float(robot.evaluate("inverse_dynamics", qs, dqs, ddqs, lvs)[0].max())
    dense_peak = _dense_peak(problem, qs, dqs, ddqs, np.asarray(sol.value(u)).T, t_end)
    return {"case": "(c) baseline: Opti, per-node calls, default IPOPT", "build": build,
            "solve": min(ipopt_walls), "iter": int(st.get("iter_count", -1)),
            "wall": wall, "force_max": force_max, "peak": peak,
            "objective": float(sol.value(obj)), "status": st.get("return_status", "?"),
            "note": f"first opti.solve() {wall:.2f} s; dense-grid peak {dense_peak:.3f} N",
            "ok": ok}


def _dense_peak(problem, q, dq, ddq, u, duration: float) -> float:
    """Peak force of the baseline's solution on a 1 kHz grid (between its nodes too)."""
    from prs3opt.ocp import JointTrajectory, PiecewiseCubic
    from prs3opt.verify import sample_dense

    cubic = PiecewiseCubic(duration, np.hstack([q, dq, ddq]), u)
    return float(sample_dense(problem, JointTrajectory(cubic), 1000.0).F.max())


# ---------------------------------------------------------------------- main
def main() -> None:
    t_start = time.perf_counter()
    import prs3opt
    from prs3opt.exercise import load_exercise

    print(f"machine: {_cpu()}, {os.cpu_count()} logical CPUs,"
          f" {platform.python_implementation()} {platform.python_version()}")
    print(f"date: {date.today().isoformat()}")
    print(f"versions: prs3opt {prs3opt.__version__}, CasADi {ca.__version__},"
          f" NumPy {np.__version__}")
    print(f"N = {INTERVALS} intervals; times in s; 'solve' excludes building (best of {REPEAT});"
          " 'iter': IPOPT iterations")
    rows: list[dict] = []

    # (a) the default exercise, shaped
    ex_a = load_exercise(DEFAULT_EXERCISE)
    first, wall = _ours(ex_a)
    rows.append(_row("(a) circumduction, shaped: first solve", first, wall, None,
                     "builds the NLP and the solver"))
    second, wall = _ours(ex_a, repeat=REPEAT)
    rows.append(_row("(a) circumduction, shaped: second solve", second, wall, None,
                     "cold start, built solver reused"))
    peak_a = float(second.dense.F.max())
    static_a = _static_need(second.problem)
    if peak_a > static_a + 0.2:
        # a binding limit between the static need along the path and the moving peak
        fmax_a = static_a + 0.5 * (peak_a - static_a)
        what = "binding"
    else:
        # the path modes must be able to hold every pose of the path at rest, and here that
        # needs more than the moving plan's peak: no binding force_max passes the diagnosis
        fmax_a = 0.8 * float(np.max(second.problem.limits.force_bounds()[1]))
        what = "not binding (static need along the path >= moving peak)"
    warm_a, wall = _ours(ex_a, warm_start=second, limits={"force_max": fmax_a}, repeat=REPEAT)
    rows.append(_row("(a) warm re-solve, force_max changed", warm_a, wall, fmax_a,
                     f"{what}: peak/force_max {warm_a.dense.F.max() / fmax_a:.4f},"
                     f" duration {second.duration:.3f} -> {warm_a.duration:.3f} s"))

    # (b) the paper's circle, track, binding force limit
    ex_b = load_exercise(PAPER_CIRCLE)
    free, wall = _ours(ex_b)
    rows.append(_row("(b) paper circle, track: unconstrained", free, wall, None,
                     "first solve: builds"))
    peak_b = float(free.dense.F.max())
    static_b = _static_need(free.problem)
    fmax_b = BINDING * peak_b
    bound_b, wall = _ours(ex_b, limits={"force_max": fmax_b}, repeat=REPEAT)
    dev_free = max(free.deviation()["max_abs"][1:])
    dev_bound = max(bound_b.deviation()["max_abs"][1:])
    rows.append(_row(f"(b) paper circle, force_max {BINDING:.0%} of peak", bound_b, wall, fmax_b,
                     f"cold, built solver reused; peak/force_max"
                     f" {bound_b.dense.F.max() / fmax_b:.4f}; max angle deviation"
                     f" {dev_free:.4f} -> {dev_bound:.4f} rad"))
    fmax_w = _tighter(peak_b, fmax_b, static_b)
    warm_b, wall = _ours(ex_b, warm_start=bound_b, limits={"force_max": fmax_w}, repeat=REPEAT)
    rows.append(_row("(b) warm re-solve, force_max changed", warm_b, wall, fmax_w,
                     f"from force_max {fmax_b:.3f} N; peak/force_max"
                     f" {warm_b.dense.F.max() / fmax_w:.4f}"))

    # (c) the baseline: problem (b) with the binding limit, written the straightforward way
    base = baseline(bound_b.problem, fmax_b)
    rows.append(base)

    # table
    print()
    head = (f"{'case':50s} {'build':>7s} {'solve':>7s} {'iter':>5s} {'F_max [N]':>9s}"
            f" {'peak F':>8s} {'objective':>10s}  status / notes")
    print(head)
    print("-" * len(head))
    for r in rows:
        fm = "-" if r["force_max"] is None else f"{r['force_max']:.3f}"
        print(f"{r['case']:50s} {r['build']:7.3f} {r['solve']:7.3f} {r['iter']:5d} {fm:>9s}"
              f" {r['peak']:8.3f} {r['objective']:10.5g}  {r['status']}; {r['note']}")
    print()
    ours_solve = bound_b.solution.solve_time
    warm_solve = warm_b.solution.solve_time
    print(f"unconstrained peak force of (b) {peak_b:.3f} N, static need at its rest poses"
          f" {static_b:.3f} N; of (a) {peak_a:.3f} N and {static_a:.3f} N along the path")
    print(f"baseline IPOPT wall {base['solve']:.3f} s (first opti.solve() {base['wall']:.3f} s,"
          f" building {base['build']:.3f} s), objective {base['objective']:.6g}"
          f" vs ours {bound_b.solution.objective:.6g}")
    print(f"speed-up, baseline / our solve of (b):        {base['solve'] / ours_solve:6.1f} x"
          "  (target >= 8)")
    print(f"speed-up, baseline / our warm re-solve of (b): {base['solve'] / warm_solve:6.1f} x"
          "  (target >= 20)")
    print(f"speed-up with the first opti.solve()'s whole wall time:"
          f" {base['wall'] / ours_solve:.1f} x and {base['wall'] / warm_solve:.1f} x")
    print(f"benchmark wall time {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
