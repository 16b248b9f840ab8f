"""The ``prs3opt`` command line.

Exit status: 0 success; 2 invalid configuration or output folder (ConfigError, OutputError,
a file that cannot be read); 3 motion or plan not feasible (WorkspaceError, KinematicsError,
InfeasiblePlan, VerificationError, SetpointError); 4 validation failed (model and prototype
disagree) or a servo misses its target; 130 / 143 interrupted by SIGINT / SIGTERM; 1 an
internal error only (``--debug`` shows its traceback).

A refused command prints exactly one line on stderr; a successful one prints nothing there
(the libraries' warnings are captured, :mod:`prs3opt.diagnostics`, written into report.json
under ``warnings`` and printed on stdout). Every command checks its ``--out`` before any
work and writes its files as one folder (:mod:`prs3opt.io`).

A new command's function renders its files in memory (file name -> bytes) and hands them to
``prs3opt.io.write_folder(args.out, files, command=args.command)``; ``args.diagnostics``
holds what was captured so far (``prs3opt.outputs.report_json(report, args.diagnostics)``
adds it to a report.json); ``args.refusal`` is the one stderr line of a non-zero status the
function returns itself (4, for example).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import Field

from prs3opt import __version__
from prs3opt.budgets import MAX_INTERVALS, MAX_MAP_POINTS, MAX_WORKERS, MIN_INTERVALS
from prs3opt.cli_options import (
    MapExtent,
    MapHeight,
    MapPoints,
    Parser,
    Workers,
    check_scheduler,
    cli_limits,
    limit_item,
    option,
    out_path,
    scalar,
)
from prs3opt.config import Count, Number, Positive
from prs3opt.diagnostics import capture
from prs3opt.exceptions import (
    ConfigError,
    InfeasiblePlan,
    KinematicsError,
    OutputError,
    Prs3Error,
    VerificationError,
    WorkspaceError,
)
from prs3opt.interrupts import Interrupted, handlers
from prs3opt.tables import AUTO_CSV_ROWS, FORMAT_CHOICES

__all__ = ["main", "build_parser", "readable_units"]

#: Relative difference above which ``validate`` fails.
VALIDATION_TOLERANCE = 1e-6


def _out(args: argparse.Namespace) -> Path:
    return Path(args.out)


def _write_table_and_figures(args: argparse.Namespace, name: str, header: list[str],
                             table: np.ndarray, figs: dict) -> dict[str, Path]:
    """Write one CSV and its figures as the folder ``--out`` and say so."""
    from prs3opt.io import csv_text, figure_png, write_folder

    files = {name: csv_text(header, table).encode()}
    files.update({fname: figure_png(fig, dpi=120) for fname, fig in figs.items()})
    written = write_folder(_out(args), files, command=args.command)
    print(f"wrote {written[name]} ({table.shape[0]} samples) and {len(figs)} figures")
    return written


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
    _write_table_and_figures(args, "kinematics.csv", KINEMATICS_HEADER, table, figs)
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
    _write_table_and_figures(args, "trajectory.csv", TRAJECTORY_HEADER, table, figs)
    print(f"driving force: {forces.min():.3f} .. {forces.max():.3f} N"
          f" (limits {min(lo):g} .. {max(hi):g} N)")
    return 0


def cmd_workspace(args: argparse.Namespace) -> int:
    """Reachable (alpha, beta) region at a height: workspace.csv, workspace.png."""
    from prs3opt.model.robot import load_robot
    from prs3opt.plotting import plot_workspace
    from prs3opt.workspace import workspace_map

    z = option(args.z, MapHeight, "--z")
    extent = option(args.extent, MapExtent, "--extent")
    points = option(args.points, MapPoints, "--points")
    robot = load_robot(args.robot)
    w = workspace_map(robot, z, extent=extent, points=points)
    aa, bb = np.meshgrid(w.alpha, w.beta, indexing="ij")
    table = np.column_stack([aa.ravel(), bb.ravel(), w.ok.ravel().astype(float),
                             w.margin.ravel()])
    fig = plot_workspace(w.alpha, w.beta, w.ok, z=w.z, radius=w.radius)
    _write_table_and_figures(args, "workspace.csv", ["alpha", "beta", "reachable", "margin"],
                             table, {"workspace.png": fig})
    print(f"largest tilt disc free of every limit and singularity at z = {w.z:g} m:"
          f" {w.radius:.6f} rad ({np.degrees(w.radius):.3f} deg), bounded by {w.binding}"
          f" in the direction {np.degrees(w.direction):.1f} deg from +alpha")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    """Model against the MuJoCo virtual prototype: validation.csv and validation.png."""
    from prs3opt.experiment import load_experiment
    from prs3opt.oracles.prototype import Prototype
    from prs3opt.plotting import plot_validation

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
    _write_table_and_figures(args, "validation.csv", header,
                             np.column_stack([s.t, model, ref, diff]),
                             {"validation.png": plot_validation(s.t, model, ref)})
    if not args.no_drift:
        sim = proto.simulate(s.t, model, s.q[0], s.dq[0], wrench=e.load.wrench, ankle=ankle)
        drift = np.abs(sim.q - s.q).max(axis=0)
        print(f"prototype driven by the model's forces (MuJoCo RK4, dt = {sim.timestep:g} s):"
              f" drift from the commanded motion z {drift[0]:.3e} m, alpha {drift[1]:.3e} rad,"
              f" beta {drift[2]:.3e} rad over {s.t[-1] - s.t[0]:g} s")
    print(f"largest absolute difference {np.abs(diff).max():.3e} N;"
          f" largest relative difference {rel:.3e} (of the peak force {scale:.3f} N)")
    if not rel <= VALIDATION_TOLERANCE:
        args.refusal = (f"validation FAILED: relative difference {rel:.3e} >"
                        f" {VALIDATION_TOLERANCE:g}")
        return 4
    print(f"validation passed (<= {VALIDATION_TOLERANCE:g})")
    return 0


def cmd_export_mjcf(args: argparse.Namespace) -> int:
    """Write the virtual prototype as an MJCF file for MuJoCo's viewer."""
    from prs3opt.config import load_patient_config, load_robot_config
    from prs3opt.io import check_file_destination, write_file
    from prs3opt.oracles.mjcf import build_mjcf

    cfg = load_robot_config(args.robot)
    payload = None if args.patient is None else load_patient_config(args.patient).payload
    text = build_mjcf(cfg, payload)
    target = check_file_destination(args.out)
    try:
        write_file(target, text.encode("utf-8"))
    except OSError as exc:
        raise OutputError(f"output file {args.out}: cannot be written: {exc.strerror};"
                          " it is unchanged") from exc
    print(f"wrote {args.out}")
    return 0


def _plan_options(args: argparse.Namespace) -> tuple[object, dict]:
    """The exercise and the planner's options from the command line, validated as the file
    format validates them (``--intervals`` as ``ocp.intervals``, ``--limit`` as ``limits:``,
    only tightening the robot's)."""
    from prs3opt.config import load_robot_config
    from prs3opt.exercise import Intervals, load_exercise

    intervals = option(args.intervals, Intervals, "--intervals")
    ex = load_exercise(args.exercise)
    opts: dict = {}
    if args.mode:
        opts["mode"] = args.mode
    if intervals is not None:
        opts["intervals"] = intervals
    if args.limit:
        opts["limits"] = cli_limits(args.limit, load_robot_config(ex.robot_path()))
    return ex, opts


def readable_units(margin: float, bound: float, unit: str) -> tuple[float, float, str]:
    """A margin and its bound in the units a person reads: degrees for angles."""
    scale = {"rad": ("deg", 180.0 / math.pi), "rad/s": ("deg/s", 180.0 / math.pi),
             "m": ("mm", 1e3), "m/s": ("mm/s", 1e3), "m/s^2": ("mm/s^2", 1e3),
             "m/s^3": ("mm/s^3", 1e3)}.get(unit)
    if scale is None:
        return margin, bound, unit
    return margin * scale[1], bound * scale[1], scale[0]


def _print_plan_summary(args: argparse.Namespace, rp, written: dict) -> None:
    from prs3opt.schedule import solver_words

    plan = rp.plan
    rep = rp.report()
    s = rep["solver_status"]
    print(f"planned {rep['exercise']} ({plan.mode}): duration {plan.duration:.3f} s,"
          f" {solver_words(s, rep['iterations'])}, {rep['solve_time']:.2f} s")
    peaks = ", ".join(f"F{x['slider']} {x['min_force']:.1f}..{x['max_force']:.1f} N"
                      for x in rep["sliders"])
    print(f"forces on the {1e-3 * rep['dense_rate']:.0f} kHz check grid: {peaks}")
    tight = sorted(((m["margin"] / abs(m["bound"]) if m["bound"] else float("inf"), k, m)
                    for k, m in rep["margins"].items() if m["margin"] is not None))
    if tight:
        _, key, m = tight[0]
        margin, bound, unit = readable_units(m["margin"], m["bound"], m["unit"])
        print(f"tightest limit: {key}, margin {margin:.4g} {unit} to {bound:.4g} {unit}"
              f" at t = {m['time']:.3f} s")
    stop = rep["safe_stop"]
    print(f"setpoints: {rep['setpoints']['samples']} at {rep['setpoints']['rate_hz']:g} Hz;"
          f" worst safe stop {1e3 * stop['worst_stop_time_s']:.1f} ms,"
          f" {stop['worst_stop_distance_mm']:.2f} mm")
    if rp.servo is not None:
        ok = "meets" if rp.servo.ok else "DOES NOT meet"
        print(f"servo: {ok} its target; see servo.json")
    _say_format(args, written)
    print(f"wrote {len(written)} files into {_out(args)}")


def _say_format(args: argparse.Namespace, written: dict) -> None:
    """Say why the tables are Parquet when ``--format auto`` chose it."""
    if getattr(args, "format", None) == "auto" and any(
            str(n).endswith(".parquet") for n in written):
        print(f"tables in Parquet: more than the {AUTO_CSV_ROWS:,} rows a spreadsheet opens"
              " (read them with prs3opt.read_plan; --format csv for CSV)")


def _progress(args: argparse.Namespace, title: str):
    """The command's progress display (:mod:`prs3opt.progress`): a live bar on a terminal,
    one line per phase on stdout otherwise; none with ``--no-progress``."""
    from prs3opt.progress import Progress, reporting

    return reporting(None if getattr(args, "no_progress", False) else Progress(title))


def _write_plan_command(args: argparse.Namespace, servo: bool) -> int:
    from prs3opt.outputs import write_robot_plan
    from prs3opt.pipeline import prepare

    ex, opts = _plan_options(args)
    with _progress(args, f"{args.command} {ex.name}"):
        rp = prepare(ex, servo=servo, **opts)
        written = write_robot_plan(rp, _out(args), diagnostics=args.diagnostics,
                                   format=args.format)
    _print_plan_summary(args, rp, written)
    if rp.servo is not None and not rp.servo.ok:
        args.refusal = ("servo: the design does not meet its target or a drive saturates;"
                        f" see {_out(args) / 'servo.json'}")
        return 4
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    """Plan an exercise within every limit: plan.csv, setpoints.csv, report.json, figures."""
    return _write_plan_command(args, servo=args.servo)


def cmd_servo(args: argparse.Namespace) -> int:
    """Plan an exercise, design the slider servo and simulate the closed loop."""
    return _write_plan_command(args, servo=True)


def cmd_session(args: argparse.Namespace) -> int:
    """Plan a therapy session into one verified plan: plan.csv, setpoints.csv, report.json,
    report.html, report.pdf and figures."""
    from prs3opt.config import load_robot_config
    from prs3opt.exercise import Intervals, LimitOverrides, combine_overrides
    from prs3opt.outputs import write_session_plan
    from prs3opt.report import session_report
    from prs3opt.session import load_session, plan_session

    intervals = option(args.intervals, Intervals, "--intervals")
    session = load_session(args.session)
    if args.limit:
        given = cli_limits(args.limit, load_robot_config(session.robot_path()))
        session = session.model_copy(update={"limits": LimitOverrides.model_validate(
            combine_overrides(session.limits.overrides(), given))})
    with _progress(args, f"session {session.name}"):
        sp = plan_session(session, intervals=intervals)
        written = write_session_plan(sp, _out(args), pdf=not args.no_pdf,
                                     diagnostics=args.diagnostics, format=args.format)
    rep = session_report(sp)
    def count(n: int, word: str) -> str:
        return f"{n} {word}" if n == 1 else f"{n} {word}s"

    reps = sum(i["repetitions"] for i in rep["items"])
    plans = sum(len(i["plans"]) for i in rep["items"])
    print(f"planned session {rep['session']} for {rep['patient']['name']}"
          f" ({rep['patient']['side']} foot): {count(len(rep['items']), 'item')},"
          f" {count(reps, 'repetition')} ({count(plans, 'distinct plan')}),"
          f" duration {sp.duration:.1f} s, planned in {sp.planning_time:.1f} s")
    for it in rep["items"]:
        print(f"  {it['item']}. {it['name']}: {count(it['repetitions'], 'repetition')} at"
              f" {', '.join(f'{p:.0f}' for p in it['amplitudes_percent'])} %,"
              f" t = {it['start_s']:.1f} .. {it['end_s']:.1f} s")
    peaks = ", ".join(f"F{x['slider']} {x['min_force']:.1f}..{x['max_force']:.1f} N"
                      for x in rep["sliders"])
    print(f"whole session verified at {rep['dense_rate'] / 1e3:.0f} kHz: {peaks}")
    for w in rep["warnings"]:
        print(f"warning: {w}")
    _say_format(args, written)
    print(f"wrote {len(written)} files into {_out(args)} (open report.html)")
    return 0


def cmd_batch(args: argparse.Namespace) -> int:
    """Plan many exercise, session or programme files in parallel, each into its own folder,
    with summary.csv and summary.json; exit 2 if every failed job failed on its
    configuration, 3 if any plan failed (infeasible, failed verification)."""
    from prs3opt.batch import plan_batch
    from prs3opt.config import load_patient_config
    from prs3opt.exercise import Intervals

    workers = option(args.workers, Workers, "--workers")
    intervals = option(args.intervals, Intervals, "--intervals")
    scheduler = check_scheduler(args.scheduler)
    for patient in args.patient or ():
        try:
            load_patient_config(patient)
        except ConfigError as exc:
            raise ConfigError(f"--patient {patient}: {exc}") from None
    with _progress(args, "batch"):
        result = plan_batch(args.targets, _out(args), workers=workers,
                            scheduler=scheduler, patients=args.patient or (),
                            intervals=intervals, mode=args.mode, format=args.format)
    ok = len(result.records) - len(result.failed)
    print(f"batch: {ok} of {len(result.records)} plans succeeded in {result.wall_time:.1f} s"
          f" on {result.scheduler}")
    for r in result.failed:
        print(f"  FAILED {r['name']} ({r['file']}): {r['error_type']}: {r['message']}")
    print(f"wrote {result.out / 'summary.csv'} and {result.out / 'summary.json'}")
    if not result.ok:
        args.refusal = (f"batch: {len(result.failed)} of {len(result.records)} plans failed;"
                        f" see {result.out / 'summary.csv'}")
        config_only = all(r["error_type"] in ("ConfigError", "OutputError") for r in result.failed)
        return 2 if config_only else 3
    return 0


# ---------------------------------------------------------------- identification (issue 18)
def cmd_identify(args: argparse.Namespace) -> int:
    """Identify the robot's masses, inertias and drive data from a log (t,H1..H3,u1..u3):
    robot.yaml, report.json and figures."""
    import time

    from prs3opt.identification import identification_files, identify, read_log, write_files
    from prs3opt.model.robot import load_robot

    holdout = option(args.holdout, Annotated[Number, Field(ge=0, lt=0.9)], "--holdout")
    cutoff = option(args.cutoff, Positive, "--cutoff")
    max_error = option(args.max_relative_error, Positive, "--max-relative-error")
    started = time.perf_counter()
    robot = load_robot(args.robot)
    log = read_log(args.log)
    ident = identify(log, robot, holdout=holdout, cutoff=cutoff, max_relative_error=max_error)
    written = write_files(identification_files(ident), _out(args), command="identify")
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
    from prs3opt.model.robot import load_robot

    # finite numbers here; their ranges are the design's (plan_excitation names them)
    duration = option(args.duration, Number, "--duration")
    period = option(args.period, Number, "--period")
    harmonics = option(args.harmonics, Count, "--harmonics")
    max_iter = option(args.max_iter, Count, "--max-iter")
    exc = plan_excitation(load_robot(args.robot), duration=duration, period=period,
                          harmonics=harmonics, max_iter=max_iter)
    written = write_files(excitation_files(exc), _out(args), command="excitation")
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
    p = Parser(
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
        sp.add_argument("--out", required=True, type=out_path, help=out_help)
        sp.set_defaults(func=fn)
        return sp

    ex = "exercise YAML file (with a motion: block)"
    format_help = ("format of plan and setpoints: csv (10 significant digits, SI), parquet"
                   " (float64, compressed: for long sessions) or auto (the default: csv up"
                   " to the 1,048,575 rows a spreadsheet opens, about 17 min at 1 kHz,"
                   " parquet beyond)")
    intervals_help = f"number of OCP intervals ({MIN_INTERVALS} .. {MAX_INTERVALS})"
    limit_help = ("tighten a limit of the robot file (repeatable): KEY=VALUE with the keys of"
                  " limits: in SI, angles with their unit (force_max=120,"
                  " platform_speed_deg_s=30)")
    add("kinematics", cmd_kinematics, "inverse kinematics of a motion", "exercise", ex,
        "output folder")
    add("simulate", cmd_simulate, "inverse dynamics of a motion (the paper's experiment)",
        "exercise", ex, "output folder")
    ws = add("workspace", cmd_workspace, "map the reachable tilt region", "robot",
             "robot name (configs/robot/NAME.yaml) or file", "output folder")
    ws.add_argument("--z", type=scalar, default=0.0,
                    help="platform height above home, m (-1 .. 1)")
    ws.add_argument("--extent", type=scalar, default=0.8,
                    help="half-width of the map, rad (0 .. pi/2)")
    ws.add_argument("--points", type=scalar, default=161,
                    help=f"grid points per axis (3 .. {MAX_MAP_POINTS})")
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
        pl.add_argument("--intervals", type=scalar, help=intervals_help)
        pl.add_argument("--limit", action="append", type=limit_item, metavar="KEY=VALUE",
                        help=limit_help)
        pl.add_argument("--format", choices=list(FORMAT_CHOICES), default="auto", help=format_help)
        if name == "plan":
            pl.add_argument("--servo", action="store_true",
                            help="also design the servo and simulate the closed loop")
        pl.add_argument("--no-progress", action="store_true", help="no progress display")
    se = add("session", cmd_session, "plan a therapy session into one verified plan and report",
             "session", "session YAML file (or a name under configs/sessions)",
             "output folder")
    se.add_argument("--intervals", type=scalar, help="OCP intervals per planned repetition"
                    f" ({MIN_INTERVALS} .. {MAX_INTERVALS})")
    se.add_argument("--limit", action="append", type=limit_item, metavar="KEY=VALUE",
                    help=limit_help)
    se.add_argument("--no-pdf", action="store_true", help="do not write report.pdf")
    se.add_argument("--format", choices=list(FORMAT_CHOICES), default="auto", help=format_help)
    se.add_argument("--no-progress", action="store_true", help="no progress display")
    ba = sub.add_parser("batch", help="plan many exercises, sessions or patients in parallel",
                        description=cmd_batch.__doc__)
    ba.add_argument("targets", nargs="+", metavar="DIR_OR_GLOB",
                    help="exercise/session/programme files, folders or glob patterns")
    ba.add_argument("--out", required=True, type=out_path, help="output folder")
    ba.add_argument("--workers", type=scalar,
                    help=f"worker processes, 1 .. {MAX_WORKERS} (default: all cores)")
    ba.add_argument("--scheduler", metavar="ADDRESS",
                    help="Dask scheduler address (tcp://host:8786) or 'local' for a Dask"
                    " LocalCluster (default: a local process pool)")
    ba.add_argument("--patient", action="append", metavar="PATIENT",
                    help="plan every file for this patient (repeatable)")
    ba.add_argument("--intervals", type=scalar, help=intervals_help)
    ba.add_argument("--mode", choices=["track", "time_optimal", "shaped"],
                    help="override the exercises' mode")
    ba.add_argument("--format", choices=list(FORMAT_CHOICES), default="auto", help=format_help)
    ba.add_argument("--no-progress", action="store_true", help="no progress display")
    ba.set_defaults(func=cmd_batch)
    mj = add("export-mjcf", cmd_export_mjcf, "write the MuJoCo model of a robot", "robot",
             "robot name or file", "output .xml file")
    mj.add_argument("--patient", help="patient whose payload is added to the platform")
    _add_identification_commands(sub)
    return p


def _check_out(args: argparse.Namespace) -> None:
    """Refuse an unusable ``--out`` before any work (OutputError)."""
    from prs3opt.io import check_destination, check_file_destination

    if getattr(args, "out", None) is None:
        return
    if args.command == "export-mjcf":
        check_file_destination(args.out)
    else:
        check_destination(args.out)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _run(args: argparse.Namespace) -> tuple[int, str]:
    """Run the command: (exit status, the one line for stderr or "")."""
    args.refusal = ""
    try:
        with capture() as diag:
            args.diagnostics = diag
            _check_out(args)
            code = int(args.func(args))
        for message in diag.messages():
            print(f"warning: {_one_line(message)}")
        return code, (f"prs3opt: {_one_line(args.refusal)}" if code and args.refusal else "")
    except Interrupted as exc:
        return exc.exit_status, f"prs3opt: {exc}"
    except KeyboardInterrupt:
        return 130, "prs3opt: interrupted"
    except OutputError as exc:
        return 2, f"prs3opt: output error: {_one_line(exc)}"
    except ConfigError as exc:
        return 2, f"prs3opt: configuration error: {_one_line(exc)}"
    except (WorkspaceError, KinematicsError, InfeasiblePlan, VerificationError) as exc:
        return 3, f"prs3opt: {type(exc).__name__}: {_one_line(exc)}"
    except OSError as exc:
        if args.debug:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        return 2, f"prs3opt: {where}{exc.strerror or exc} (a file or folder it cannot use)"
    except Prs3Error as exc:
        if args.debug:
            raise
        return 1, f"prs3opt: error: {_one_line(exc)}"
    except Exception as exc:  # noqa: BLE001 - last resort: one line unless --debug
        if args.debug:
            raise
        return 1, (f"prs3opt: internal error: {type(exc).__name__}: {_one_line(exc)}"
                   " (rerun with --debug)")


def _parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None
           ) -> tuple[argparse.Namespace | None, tuple[int, str] | None]:
    """Parse the options; a refusal is (status, argparse's one error line), not its usage."""
    buf = io.StringIO()
    try:
        with contextlib.redirect_stderr(buf):
            return parser.parse_args(argv), None
    except SystemExit as exc:
        if exc.code in (0, None):
            raise
        lines = [line for line in buf.getvalue().splitlines() if line.strip()]
        return None, (int(exc.code) if isinstance(exc.code, int) else 2,
                      lines[-1] if lines else "prs3opt: error: invalid options")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args, refused = _parse(parser, argv)
    if refused is not None:
        print(refused[1], file=sys.stderr)
        return refused[0]
    try:
        with handlers():
            code, line = _run(args)
    except Interrupted as exc:  # a signal between the command's end and the handlers' reset
        code, line = exc.exit_status, f"prs3opt: {exc}"
    if line:
        print(line, file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
