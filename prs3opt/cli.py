"""The ``prs3opt`` command line.

Exit status: 0 success; 2 invalid configuration (ConfigError); 3 motion or plan not
feasible (WorkspaceError, KinematicsError, InfeasiblePlan, VerificationError);
4 validation failed (model and prototype disagree); 1 any other error.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from prs3opt import __version__
from prs3opt.exceptions import (
    ConfigError,
    InfeasiblePlan,
    KinematicsError,
    Prs3Error,
    VerificationError,
    WorkspaceError,
)

__all__ = ["main", "build_parser"]

#: Relative difference above which ``validate`` fails.
VALIDATION_TOLERANCE = 1e-6


def _out(args: argparse.Namespace) -> Path:
    return Path(args.out)


def _write_table_and_figures(out: Path, name: str, header: list[str], table: np.ndarray,
                             figs: dict) -> None:
    """Write one CSV and its figures (each atomically) and say so."""
    from prs3opt.io import save_figure, write_csv

    write_csv(out / name, header, table)
    for fname, fig in figs.items():
        save_figure(fig, out / fname, dpi=120)
    print(f"wrote {out / name} ({table.shape[0]} samples) and {len(figs)} figures")


def _slider_figures(e) -> dict:
    """The paper's Figures 3 and 4: slider displacement and velocity, in mm."""
    from prs3opt import plotting as P

    return {
        "slider_displacement.png": P.plot_sliders(
            e.t, 1e3 * e.sliders.H, ylabel="H [mm]", title="Slider displacement"),
        "slider_velocity.png": P.plot_sliders(
            e.t, 1e3 * e.sliders.dH, ylabel="dH/dt [mm/s]", title="Slider velocity"),
    }


def cmd_kinematics(args: argparse.Namespace) -> int:
    """Inverse kinematics of an exercise's motion: kinematics.csv and figures."""
    from prs3opt import plotting as P
    from prs3opt.experiment import KINEMATICS_HEADER, kinematics_table, load_experiment

    e = load_experiment(args.exercise)
    table = kinematics_table(e)
    figs = _slider_figures(e)
    figs["parasitic_motion.png"] = P.plot_parasitic(e.t, e.ik.x, e.ik.y, e.ik.gamma)
    _write_table_and_figures(_out(args), "kinematics.csv", KINEMATICS_HEADER, table, figs)
    print(f"slider stroke used: {1e3 * e.sliders.H.min():.2f} .. {1e3 * e.sliders.H.max():.2f} mm;"
          f" peak |dH/dt| {1e3 * np.abs(e.sliders.dH).max():.2f} mm/s")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    """Inverse dynamics of an exercise's motion: trajectory.csv and figures."""
    from prs3opt import plotting as P
    from prs3opt.experiment import TRAJECTORY_HEADER, load_experiment, trajectory_table

    e = load_experiment(args.exercise)
    forces = e.forces()
    table = trajectory_table(e, forces)
    lo, hi = e.robot.limits.force_bounds()
    figs = _slider_figures(e)
    figs["slider_force.png"] = P.plot_forces(e.t, forces)
    figs["platform_pose.png"] = P.plot_pose(e.t, e.samples.q, e.ik.x, e.ik.y, e.ik.gamma)
    _write_table_and_figures(_out(args), "trajectory.csv", TRAJECTORY_HEADER, table, figs)
    print(f"driving force: {forces.min():.3f} .. {forces.max():.3f} N"
          f" (limits {min(lo):g} .. {max(hi):g} N)")
    return 0


def cmd_workspace(args: argparse.Namespace) -> int:
    """Reachable (alpha, beta) region at a height: workspace.csv, workspace.png."""
    from prs3opt.io import save_figure, write_csv
    from prs3opt.plotting import plot_workspace
    from prs3opt.robot import load_robot
    from prs3opt.workspace import workspace_map

    robot = load_robot(args.robot)
    if not np.isfinite(args.z) or args.points < 3 or not args.extent > 0:
        raise ConfigError(f"workspace options: --z {args.z}, --points {args.points},"
                          f" --extent {args.extent}: need a finite z, >= 3 points, extent > 0")
    w = workspace_map(robot, args.z, extent=args.extent, points=args.points)
    aa, bb = np.meshgrid(w.alpha, w.beta, indexing="ij")
    table = np.column_stack([aa.ravel(), bb.ravel(), w.ok.ravel().astype(float),
                             w.margin.ravel()])
    fig = plot_workspace(w.alpha, w.beta, w.ok, z=w.z, radius=w.radius)
    out = _out(args)
    write_csv(out / "workspace.csv", ["alpha", "beta", "reachable", "margin"], table)
    save_figure(fig, out / "workspace.png", dpi=120)
    print(f"wrote {out / 'workspace.csv'} and {out / 'workspace.png'}")
    print(f"largest tilt disc free of every limit and singularity at z = {w.z:g} m:"
          f" {w.radius:.6f} rad ({np.degrees(w.radius):.3f} deg), bounded by {w.binding}"
          f" in the direction {np.degrees(w.direction):.1f} deg from +alpha")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    """Model against the MuJoCo virtual prototype: validation.csv and validation.png."""
    from prs3opt.experiment import load_experiment
    from prs3opt.io import save_figure, write_csv
    from prs3opt.plotting import plot_validation
    from prs3opt.prototype import Prototype

    e = load_experiment(args.exercise)
    model = e.forces()
    proto = Prototype(e.robot.config, e.load.payload)
    s = e.samples
    ankle = (e.load.stiffness, e.load.damping) if e.load.has_ankle else None
    ref = proto.inverse_dynamics(s.t, s.q, s.dq, s.ddq, wrench=e.load.wrench, ankle=ankle).force
    diff = model - ref
    scale = max(np.abs(ref).max(), 1e-12)
    rel = np.abs(diff).max() / scale
    header = ["t", "F1_model", "F2_model", "F3_model", "F1_prototype", "F2_prototype",
              "F3_prototype", "dF1", "dF2", "dF3"]
    out = _out(args)
    write_csv(out / "validation.csv", header, np.column_stack([s.t, model, ref, diff]))
    save_figure(plot_validation(s.t, model, ref), out / "validation.png", dpi=120)
    print(f"wrote {out / 'validation.csv'} and {out / 'validation.png'}")
    if not args.no_drift:
        sim = proto.simulate(s.t, model, s.q[0], s.dq[0], wrench=e.load.wrench, ankle=ankle)
        drift = np.abs(sim.q - s.q).max(axis=0)
        print(f"prototype driven by the model's forces (MuJoCo RK4, dt = {sim.timestep:g} s):"
              f" drift from the commanded motion z {drift[0]:.3e} m, alpha {drift[1]:.3e} rad,"
              f" beta {drift[2]:.3e} rad over {s.t[-1] - s.t[0]:g} s")
    print(f"largest absolute difference {np.abs(diff).max():.3e} N;"
          f" largest relative difference {rel:.3e} (of the peak force {scale:.3f} N)")
    if not rel <= VALIDATION_TOLERANCE:
        print(f"validation FAILED: relative difference {rel:.3e} > {VALIDATION_TOLERANCE:g}",
              file=sys.stderr)
        return 4
    print(f"validation passed (<= {VALIDATION_TOLERANCE:g})")
    return 0


def cmd_export_mjcf(args: argparse.Namespace) -> int:
    """Write the virtual prototype as an MJCF file for MuJoCo's viewer."""
    from prs3opt.config import load_patient_config, load_robot_config
    from prs3opt.prototype import export_mjcf

    cfg = load_robot_config(args.robot)
    payload = None if args.patient is None else load_patient_config(args.patient).payload
    path = export_mjcf(cfg, Path(args.out), payload)
    print(f"wrote {path}")
    return 0


def _plan_options(args: argparse.Namespace) -> dict:
    opts = {}
    if getattr(args, "mode", None):
        opts["mode"] = args.mode
    if getattr(args, "intervals", None):
        opts["intervals"] = args.intervals
    return opts


def _print_plan_summary(rp, written: dict) -> None:
    plan = rp.plan
    rep = rp.report()
    s = rep["solver_status"]
    print(f"planned {rep['exercise']} ({plan.mode}): duration {plan.duration:.3f} s,"
          f" IPOPT {s} in {rep['iterations']} iterations, {rep['solve_time']:.2f} s")
    peaks = ", ".join(f"F{x['slider']} {x['min_force']:.1f}..{x['max_force']:.1f} N"
                      for x in rep["sliders"])
    print(f"forces on the {1e-3 * rep['dense_rate']:.0f} kHz check grid: {peaks}")
    tight = sorted(((m["margin"] / abs(m["bound"]) if m["bound"] else float("inf"), k, m)
                    for k, m in rep["margins"].items() if m["margin"] is not None))
    if tight:
        _, key, m = tight[0]
        print(f"tightest limit: {key}, margin {m['margin']:.4g} {m['unit']} to {m['bound']:.4g}"
              f" at t = {m['time']:.3f} s")
    stop = rep["safe_stop"]
    print(f"setpoints: {rep['setpoints']['samples']} at {rep['setpoints']['rate_hz']:g} Hz;"
          f" worst safe stop {1e3 * stop['worst_stop_time_s']:.1f} ms,"
          f" {stop['worst_stop_distance_mm']:.2f} mm")
    if rp.servo is not None:
        ok = "meets" if rp.servo.ok else "DOES NOT meet"
        print(f"servo: {ok} its target; see servo.json")
    print(f"wrote {len(written)} files into {Path(next(iter(written.values()))).parent}")


def cmd_plan(args: argparse.Namespace) -> int:
    """Plan an exercise within every limit: plan.csv, setpoints.csv, report.json, figures."""
    from prs3opt.pipeline import prepare, write_robot_plan

    rp = prepare(args.exercise, servo=args.servo, **_plan_options(args))
    written = write_robot_plan(rp, _out(args))
    _print_plan_summary(rp, written)
    return 0


def cmd_servo(args: argparse.Namespace) -> int:
    """Plan an exercise, design the slider servo and simulate the closed loop."""
    from prs3opt.pipeline import prepare, write_robot_plan

    rp = prepare(args.exercise, servo=True, **_plan_options(args))
    written = write_robot_plan(rp, _out(args))
    _print_plan_summary(rp, written)
    return 0 if rp.servo.ok else 4


def cmd_session(args: argparse.Namespace) -> int:
    """Plan a therapy session into one verified plan: plan.csv, setpoints.csv, report.json,
    report.html, report.pdf and figures."""
    from prs3opt.session import plan_session, write_session_plan

    sp = plan_session(args.session, intervals=args.intervals, progress=not args.no_progress)
    written = write_session_plan(sp, _out(args), pdf=not args.no_pdf)
    rep = sp.report()
    print(f"planned session {rep['session']} for {rep['patient']['name']}"
          f" ({rep['patient']['side']} foot): {len(rep['items'])} items,"
          f" {sum(len(i['plans']) for i in rep['items'])} repetitions planned,"
          f" duration {sp.duration:.1f} s, planned in {sp.planning_time:.1f} s")
    for it in rep["items"]:
        print(f"  {it['item']}. {it['name']}: {it['repetitions']} repetitions at"
              f" {', '.join(f'{p:.0f}' for p in it['amplitudes_percent'])} %,"
              f" t = {it['start_s']:.1f} .. {it['end_s']:.1f} s")
    peaks = ", ".join(f"F{x['slider']} {x['min_force']:.1f}..{x['max_force']:.1f} N"
                      for x in rep["sliders"])
    print(f"whole session verified at {rep['dense_rate'] / 1e3:.0f} kHz: {peaks}")
    for w in rep["warnings"]:
        print(f"warning: {w}")
    print(f"wrote {len(written)} files into {_out(args)} (open report.html)")
    return 0


def cmd_batch(args: argparse.Namespace) -> int:
    """Plan many exercise, session or programme files in parallel, each into its own folder,
    with summary.csv and summary.json; exit 3 if any failed."""
    from prs3opt.batch import plan_batch

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"batch options: --workers {args.workers}: need at least 1")
    result = plan_batch(args.targets, _out(args), workers=args.workers,
                        scheduler=args.scheduler, patients=args.patient or (),
                        intervals=args.intervals, mode=args.mode,
                        progress=not args.no_progress)
    ok = len(result.records) - len(result.failed)
    print(f"batch: {ok} of {len(result.records)} plans succeeded in {result.wall_time:.1f} s"
          f" on {result.scheduler}")
    for r in result.failed:
        print(f"  FAILED {r['name']} ({r['file']}): {r['error_type']}: {r['message']}",
              file=sys.stderr)
    print(f"wrote {result.out / 'summary.csv'} and {result.out / 'summary.json'}")
    return 0 if result.ok else 3


# ---------------------------------------------------------------- identification (issue 18)
def cmd_identify(args: argparse.Namespace) -> int:
    """Identify the robot's masses, inertias and drive data from a log (t,H1..H3,u1..u3):
    robot.yaml, report.json and figures."""
    import time

    from prs3opt.identification import identification_files, identify, read_log, write_files
    from prs3opt.robot import load_robot

    started = time.perf_counter()
    log = read_log(args.log)
    ident = identify(log, load_robot(args.robot), holdout=args.holdout, cutoff=args.cutoff,
                     max_relative_error=args.max_relative_error)
    written = write_files(identification_files(ident), _out(args))
    rep = ident.report()
    print(f"identified {rep['identified_robot']} from {log.source}: {log.t.size} rows at"
          f" {log.rate:g} Hz, filter cut-off {rep['filter']['cutoff_hz']:.3g} Hz,"
          f" {rep['base_parameters']['rank']} base parameters")
    print(f"kept nominal (not excited): {', '.join(rep['not_excited']) or 'none'}")
    for part, e in rep["prediction"].items():
        print(f"thrust prediction on the {part.replace('_', '-')} part: identified"
              f" {e['identified']['rms_N']:.3g} N RMS ({100 * e['identified']['relative_rms']:.2f}"
              f" %), nominal {e['nominal']['rms_N']:.3g} N RMS"
              f" ({100 * e['nominal']['relative_rms']:.2f} %)")
    print(f"wrote {len(written)} files into {_out(args)}; identification {ident.wall_time:.2f} s,"
          f" {time.perf_counter() - started:.2f} s with reading and writing")
    return 0


def cmd_excitation(args: argparse.Namespace) -> int:
    """Design the optimal excitation motion for identification, plan and verify it:
    plan.csv, setpoints.csv, report.json and figures."""
    from prs3opt.identification import excitation_files, plan_excitation, write_files
    from prs3opt.robot import load_robot

    exc = plan_excitation(load_robot(args.robot), duration=args.duration, period=args.period,
                          harmonics=args.harmonics, max_iter=args.max_iter)
    written = write_files(excitation_files(exc), _out(args))
    d = exc.design
    print(f"excitation for {exc.plan.plan.problem.robot.config.name}: {exc.plan.plan.duration:g}"
          f" s, {d.motion.harmonics} harmonics of a {d.motion.period:g} s period; IPOPT"
          f" {d.status} in {d.iterations} iterations, {d.solve_time:.1f} s")
    print(f"condition number of the base regressor: {exc.condition:.4g} (hand-written"
          f" multi-sine of the same length: {exc.multisine_condition:.4g})")
    print(f"wrote {len(written)} files into {_out(args)}")
    return 0


def _add_identification_commands(sub) -> None:
    """The ``identify`` and ``excitation`` sub-commands."""
    from prs3opt.identification.options import (
        DEFAULT_DURATION,
        DEFAULT_HARMONICS,
        DEFAULT_HOLDOUT,
        DEFAULT_MAX_ITER,
        DEFAULT_PERIOD,
        MAX_RELATIVE_ERROR,
    )

    idf = sub.add_parser("identify", help="identify masses, inertias and drive data from a log",
                         description=cmd_identify.__doc__)
    idf.add_argument("log", help="log file (.csv or .parquet): t,H1,H2,H3,u1,u2,u3 in SI")
    idf.add_argument("--robot", required=True, help="nominal robot name or file")
    idf.add_argument("--out", required=True, help="output folder")
    idf.add_argument("--holdout", type=float, default=DEFAULT_HOLDOUT,
                     help="fraction of the log's end held out to test the prediction")
    idf.add_argument("--cutoff", type=float, help="filter cut-off, Hz (default: from the data)")
    idf.add_argument("--max-relative-error", type=float, default=MAX_RELATIVE_ERROR,
                     help="largest relative standard error of an identified parameter")
    idf.set_defaults(func=cmd_identify)
    exc = sub.add_parser("excitation", help="design the optimal excitation for identification",
                         description=cmd_excitation.__doc__)
    exc.add_argument("--robot", required=True, help="robot name or file")
    exc.add_argument("--out", required=True, help="output folder")
    exc.add_argument("--duration", type=float, default=DEFAULT_DURATION,
                     help="length, s (a whole number of periods, at most 60 s)")
    exc.add_argument("--period", type=float, default=DEFAULT_PERIOD, help="period, s")
    exc.add_argument("--harmonics", type=int, default=DEFAULT_HARMONICS,
                     help="harmonics of the Fourier series")
    exc.add_argument("--max-iter", type=int, default=DEFAULT_MAX_ITER,
                     help="IPOPT iterations of the design")
    exc.set_defaults(func=cmd_excitation)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``prs3opt`` command."""
    p = argparse.ArgumentParser(
        prog="prs3opt",
        description="Safe, optimal exercise trajectories for a 3-PRS ankle rehabilitation"
        " robot.",
    )
    p.add_argument("--version", action="version", version=f"prs3opt {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, fn: Callable, help_: str, target: str, target_help: str,
            out_help: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, help=help_, description=fn.__doc__)
        sp.add_argument(target, help=target_help)
        sp.add_argument("--out", required=True, help=out_help)
        sp.set_defaults(func=fn)
        return sp

    ex = "exercise YAML file (with a motion: block)"
    add("kinematics", cmd_kinematics, "inverse kinematics of a motion", "exercise", ex,
        "output folder")
    add("simulate", cmd_simulate, "inverse dynamics of a motion (the paper's experiment)",
        "exercise", ex, "output folder")
    ws = add("workspace", cmd_workspace, "map the reachable tilt region", "robot",
             "robot name (configs/robot/NAME.yaml) or file", "output folder")
    ws.add_argument("--z", type=float, default=0.0, help="platform height above home, m")
    ws.add_argument("--extent", type=float, default=0.8, help="half-width of the map, rad")
    ws.add_argument("--points", type=int, default=161, help="grid points per axis")
    va = add("validate", cmd_validate, "compare the model with the MuJoCo virtual prototype",
             "exercise", ex, "output folder")
    va.add_argument("--no-drift", action="store_true",
                    help="skip the forward simulation of the prototype driven by the model's F")
    for name, fn, help_ in (
        ("plan", cmd_plan, "plan an exercise within every limit (OCP, dense check, setpoints)"),
        ("servo", cmd_servo, "plan, then design the servo and simulate the closed loop"),
    ):
        pl = add(name, fn, help_, "exercise", "exercise YAML file (reference: or motion:)",
                 "output folder")
        pl.add_argument("--mode", choices=["track", "time_optimal", "shaped"],
                        help="override the exercise's mode")
        pl.add_argument("--intervals", type=int, help="number of OCP intervals")
        if name == "plan":
            pl.add_argument("--servo", action="store_true",
                            help="also design the servo and simulate the closed loop")
    se = add("session", cmd_session, "plan a therapy session into one verified plan and report",
             "session", "session YAML file (or a name under configs/sessions)",
             "output folder")
    se.add_argument("--intervals", type=int, help="OCP intervals per planned repetition")
    se.add_argument("--no-pdf", action="store_true", help="do not write report.pdf")
    se.add_argument("--no-progress", action="store_true", help="no progress bar")
    ba = sub.add_parser("batch", help="plan many exercises, sessions or patients in parallel",
                        description=cmd_batch.__doc__)
    ba.add_argument("targets", nargs="+", metavar="DIR_OR_GLOB",
                    help="exercise/session/programme files, folders or glob patterns")
    ba.add_argument("--out", required=True, help="output folder")
    ba.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    ba.add_argument("--scheduler", metavar="ADDRESS",
                    help="Dask scheduler address (tcp://host:8786) or 'local' for a Dask"
                    " LocalCluster (default: a local process pool)")
    ba.add_argument("--patient", action="append", metavar="PATIENT",
                    help="plan every file for this patient (repeatable)")
    ba.add_argument("--intervals", type=int, help="number of OCP intervals")
    ba.add_argument("--mode", choices=["track", "time_optimal", "shaped"],
                    help="override the exercises' mode")
    ba.add_argument("--no-progress", action="store_true", help="no progress bar")
    ba.set_defaults(func=cmd_batch)
    mj = add("export-mjcf", cmd_export_mjcf, "write the MuJoCo model of a robot", "robot",
             "robot name or file", "output .xml file")
    mj.add_argument("--patient", help="patient whose payload is added to the platform")
    _add_identification_commands(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"prs3opt: configuration error: {exc}", file=sys.stderr)
        return 2
    except (WorkspaceError, KinematicsError, InfeasiblePlan, VerificationError) as exc:
        print(f"prs3opt: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 3
    except Prs3Error as exc:
        print(f"prs3opt: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("prs3opt: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - last resort: one line unless --debug
        if args.debug:
            raise
        print(f"prs3opt: internal error: {type(exc).__name__}: {exc} (rerun with --debug)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
