"""What each command writes: its files rendered in memory, then written as one folder.

The data path runs one way::

    plan -> verify -> setpoints and safe stop -> [servo] -> report data -> the writer
    (plan, verify)    (pipeline)                 (servo)    (report)       (io)

Each ``*_files`` function renders a result's files (file name -> bytes) without writing;
each ``write_*`` function hands them to :func:`prs3opt.io.write_folder`, which replaces the
destination folder as a whole, ``report.json`` last. The ``diagnostics`` of a command
(:func:`prs3opt.diagnostics.capture`) are added to report.json under ``warnings`` when it is
rendered, after every figure, so that what Matplotlib said while drawing is in it too.

Matplotlib is imported only here, where figures are drawn, and in the plotting modules.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from prs3opt.diagnostics import Diagnostics
from prs3opt.interrupts import checkpoint
from prs3opt.io import FolderWriter, figure_png, json_text, write_folder
from prs3opt.model.cache import cache_records
from prs3opt.plan import CSV_UNITS, Plan, dense_columns, dense_table
from prs3opt.progress import phase
from prs3opt.report import exercise_report, render_outputs, session_report
from prs3opt.tables import (
    ROWS_PER_GROUP,
    Block,
    check_rounded,
    resolve_format,
    table_name,
    write_table,
)

__all__ = [
    "PLAN_DPI",
    "SERVO_DPI",
    "Tables",
    "plan_tables",
    "report_json",
    "plan_files",
    "robot_plan_files",
    "exercise_files",
    "session_files",
    "servo_files",
    "programme_files",
    "write_plan",
    "write_robot_plan",
    "write_exercise_report",
    "write_session_plan",
    "write_servo",
    "write_programme",
]

#: Resolution of the plan figures (angles, forces, sliders, rom_path), dots per inch.
PLAN_DPI = 110
#: Resolution of the servo figures, dots per inch.
SERVO_DPI = 120


def report_json(report: dict[str, Any], diagnostics: Diagnostics | None = None) -> bytes:
    """report.json: strict JSON of ``report``, its ``warnings`` followed by the captured
    diagnostics (each message once), and ``cache``: what happened to each compiled library
    this process used (:func:`prs3opt.model.cache.cache_records`: hit, built or rebuilt, and
    why)."""
    rep = dict(report)
    rep.setdefault("cache", cache_records())
    warnings = [str(w) for w in rep.get("warnings", [])]
    for m in diagnostics.messages() if diagnostics is not None else []:
        if m not in warnings:
            warnings.append(m)
    rep["warnings"] = warnings
    return json_text(rep).encode()


def _figures(draw: Callable[[], dict[str, Any]], dpi: int, prefix: str = "") -> dict[str, bytes]:
    """Draw figures (stem -> Figure) and render each as PNG; every figure is closed."""
    import matplotlib.pyplot as plt

    figs = draw()
    try:
        return {f"{prefix}{stem}.png": figure_png(fig, dpi=dpi) for stem, fig in figs.items()}
    finally:
        for fig in figs.values():
            plt.close(fig)


# ====================================================================== the tables
#: A command's tables: file name -> a function writing it into an open binary file.
Tables = dict[str, Callable[[Any], None]]


def _dense_blocks(d: Any) -> tuple[list[str], Any]:
    """plan.csv's header and blocks of dense samples: a session's copies of its parts
    (their tables made once per part), or a plan's rows."""
    spans = getattr(d, "spans", None)
    if spans is None:
        table = dense_table(d)
        return dense_columns(d), (Block(None, table[i:i + ROWS_PER_GROUP])
                                  for i in range(0, table.shape[0], ROWS_PER_GROUP))
    header = dense_columns(d.parts[0])
    col = header.index("progress")

    def blocks() -> Any:
        cache: dict[int, Any] = {}
        for k, keep, dt, dp in spans():
            if k not in cache:
                cache[k] = dense_table(d.parts[k])
            tab = cache[k][keep].copy()
            tab[:, 0] += dt
            tab[:, col] += dp
            yield Block(k, tab)
    return header, blocks()


def _setpoint_blocks(sp: Any) -> tuple[list[str], Any]:
    """setpoints.csv's header and blocks (a session's copies of its parts' streams)."""
    spans = getattr(sp, "spans", None)
    if spans is None:
        header, table = sp.to_table()
        return header, (Block(None, table[i:i + ROWS_PER_GROUP])
                        for i in range(0, table.shape[0], ROWS_PER_GROUP))

    def blocks() -> Any:
        cache: dict[int, Any] = {}
        for k, keep, dt, _dp in spans():
            if k not in cache:
                cache[k] = sp.parts[k].to_table()[1]
            tab = cache[k][keep].copy()
            tab[:, 0] += dt
            yield Block(k, tab)
    return sp.header, blocks()


def _parts(x: Any) -> list[Any]:
    return list(getattr(x, "parts", None) or [x])


def plan_tables(dense: Any, setpoints: Any = None, problem: Any = None, fmt: str = "csv"
                ) -> Tables:
    """The plan table (and the setpoint table) of a plan or session in a format of
    :data:`prs3opt.tables.FORMATS`, as functions writing them block by block.

    In CSV, the limited columns (stroke, forces, drive thrust) are checked again as rounded
    (:func:`prs3opt.tables.check_rounded`) before anything is written; each distinct part
    of a session once.

    Raises
    ------
    VerificationError
        A rounded CSV value would pass a limit.
    """
    from prs3opt.stream.setpoints import SETPOINT_UNITS

    out: Tables = {}
    rows = max(len(dense.t), 0 if setpoints is None else len(setpoints.t))
    fmt = resolve_format(fmt, rows)  # both tables in one format, for the longer one
    if fmt == "csv" and problem is not None:
        for part in _parts(dense):
            check_rounded(part.t, {"H": part.H, "F": part.F}, problem.limits, "plan.csv")
        drive = problem.robot.config.drive
        for part in _parts(setpoints) if setpoints is not None else []:
            check_rounded(part.t, {"H": part.H, "F": part.F, "u": part.thrust,
                                   "thrust_limit": drive.force_limit}, part.limits,
                          "setpoints.csv")
    duration = float(dense.t[-1])

    def plan_writer(f: Any) -> None:
        header, blocks = _dense_blocks(dense)
        write_table(f, fmt, header, blocks, units=CSV_UNITS, kind="plan",
                    varying=("t", "progress"), duration=duration,
                    progress=lambda: checkpoint("table"))

    out[table_name("plan", fmt)] = plan_writer
    if setpoints is not None:
        def setpoint_writer(f: Any) -> None:
            header, blocks = _setpoint_blocks(setpoints)
            write_table(f, fmt, header, blocks, units=SETPOINT_UNITS, kind="setpoints",
                        varying=("t",), duration=duration,
                        progress=lambda: checkpoint("table"))

        out[table_name("setpoints", fmt)] = setpoint_writer
    return out


def _rendered(tables: Tables) -> dict[str, bytes]:
    import io

    out = {}
    for name, write in tables.items():
        buf = io.BytesIO()
        write(buf)
        out[name] = buf.getvalue()
    return out


def plan_files(plan: Plan, *, figures: bool = True, diagnostics: Diagnostics | None = None,
               format: str = "csv") -> dict[str, bytes]:
    """plan.csv (or plan.parquet), the figures (PNG) and report.json of a plan (no
    setpoints)."""
    from prs3opt.plan_plots import plan_figures

    files = _rendered(plan_tables(plan.dense, None, plan.problem, format))
    if figures:
        phase("drawing the figures")
        files.update(_figures(lambda: plan_figures(plan), PLAN_DPI))
    files["report.json"] = report_json(plan.report(), diagnostics)
    return files


def servo_files(report: Any) -> dict[str, bytes]:
    """servo.json and the servo figures (step, Bode, tracking, thrust) of a servo study
    (:class:`~prs3opt.servo.ServoReport`)."""
    from prs3opt.control_plots import plot_bode, plot_step_responses, plot_thrust, plot_tracking

    files = {"servo.json": json_text(report.to_dict()).encode()}
    files.update(_figures(lambda: {
        "step": plot_step_responses(report.design), "bode": plot_bode(report.design),
        "tracking": plot_tracking(report.tracking),
        "thrust": plot_thrust(report.tracking)}, SERVO_DPI, prefix="servo_"))
    return files


def robot_plan_files(rp: Any, *, figures: bool = True, diagnostics: Diagnostics | None = None,
                     format: str = "csv") -> dict[str, bytes]:
    """What ``prs3opt plan`` writes for a :class:`~prs3opt.pipeline.RobotPlan`: plan.csv,
    setpoints.csv (or .parquet, ``format``), the figures, the servo files (if the servo
    step ran) and report.json."""
    from prs3opt.plan_plots import plan_figures

    files = _rendered(plan_tables(rp.plan.dense, rp.setpoints, rp.plan.problem, format))
    if figures:
        phase("drawing the figures")
        files.update(_figures(lambda: plan_figures(rp.plan), PLAN_DPI))
    if rp.servo is not None:
        files.update(servo_files(rp.servo))
    files["report.json"] = report_json(rp.report(), diagnostics)
    return files


def exercise_files(rp: Any, *, pdf: bool = True, notes: list[str] | None = None,
                   diagnostics: Diagnostics | None = None, format: str = "csv"
                   ) -> dict[str, bytes]:
    """A planned exercise with its clinician's report: plan.csv, setpoints.csv (or
    .parquet, ``format``), the servo files (if any), the figures, report.html, report.pdf
    and report.json (the plan's report with the clinical summary and the warnings)."""
    rep = exercise_report(rp, notes=notes)
    files = _rendered(plan_tables(rp.plan.dense, rp.setpoints, rp.plan.problem, format))
    if rp.servo is not None:
        files.update(servo_files(rp.servo))
    phase("drawing the figures and the report (HTML" + (", PDF)" if pdf else ")"))
    files.update(render_outputs(rp.plan, rep, pdf=pdf, diagnostics=diagnostics))
    files["report.json"] = report_json(rep, diagnostics)
    return files


def session_files(sp: Any, *, figures: bool = True, pdf: bool = True,
                  diagnostics: Diagnostics | None = None, format: str = "csv",
                  tables: bool = True) -> dict[str, bytes]:
    """A planned session (:class:`~prs3opt.session.SessionPlan`): plan.csv, setpoints.csv
    (or .parquet, ``format``; none with ``tables=False``), the figures, report.html,
    report.pdf and report.json."""
    rep = session_report(sp)
    files = _rendered(plan_tables(sp.dense, sp.setpoints, sp.problem, format)) if tables \
        else {}
    phase(("drawing the figures and " if figures else "rendering ")
          + "the report (HTML" + (", PDF)" if pdf else ")"))
    files.update(render_outputs(sp, rep, figures=figures, pdf=pdf, diagnostics=diagnostics))
    files["report.json"] = report_json(rep, diagnostics)
    return files


def programme_files(programme: Any) -> dict[str, bytes]:
    """programme.csv (the ranges of every session), programme.json and programme.png of a
    :class:`~prs3opt.programme.Programme`."""
    from prs3opt.programme import programme_figure

    rows = programme.table()
    head = ["session", "week", "number", "item", "name", "direction", "range_deg",
            "working_limit_deg", "speed_deg_s", "clipped"]
    lines = [",".join(head)] + [",".join(
        (f"{r[h]:.6g}" if isinstance(r[h], float) else str(r[h])) for h in head) for r in rows]
    sessions = programme.sessions()
    summary = {"programme": programme.config.name, "source": programme.config.source,
               "patient": programme.patient.name, "sessions": len(sessions),
               "notes": [n for s in sessions for n in s.clipped], "rows": rows}
    files = {"programme.csv": ("\n".join(lines) + "\n").encode(),
             "programme.json": json_text(summary).encode()}
    files.update(_figures(lambda: {"programme": programme_figure(programme)}, PLAN_DPI))
    return files


# ====================================================================== writing
def _write(out_dir: str | Path, files: dict[str, bytes], command: str) -> dict[str, Path]:
    """Hand rendered files to the one writer (:func:`prs3opt.io.write_folder`), saying so."""
    phase(f"writing {len(files)} files into {out_dir}")
    return write_folder(out_dir, files, command=command)


def write_plan(plan: Plan, out_dir: str | Path, *, figures: bool = True,
               format: str = "csv") -> dict[str, Path]:
    """Write plan.csv (or plan.parquet, ``format``), the figures and report.json of a plan
    as the folder ``out_dir``.

    Returns
    -------
    dict of str to Path
        The files written, by name.

    Raises
    ------
    OutputError
        The folder cannot be written or holds files prs3opt did not write; it is unchanged.
    """
    return _write(out_dir, plan_files(plan, figures=figures, format=format), "plan")


def write_robot_plan(rp: Any, out_dir: str | Path, *, figures: bool = True,
                     diagnostics: Diagnostics | None = None, format: str = "csv"
                     ) -> dict[str, Path]:
    """Write what ``prs3opt plan`` writes (:func:`robot_plan_files`) as the folder
    ``out_dir`` (see :func:`write_plan`)."""
    return _write(out_dir, robot_plan_files(rp, figures=figures, diagnostics=diagnostics,
                                            format=format), "plan")


def write_exercise_report(rp: Any, out_dir: str | Path, *, pdf: bool = True,
                          notes: list[str] | None = None,
                          diagnostics: Diagnostics | None = None, format: str = "csv"
                          ) -> dict[str, Path]:
    """Write a planned exercise with its report (:func:`exercise_files`) as the folder
    ``out_dir`` (see :func:`write_plan`)."""
    return _write(out_dir, exercise_files(rp, pdf=pdf, notes=notes, diagnostics=diagnostics,
                                          format=format), "exercise")


def write_session_plan(sp: Any, out_dir: str | Path, *, figures: bool = True, pdf: bool = True,
                       diagnostics: Diagnostics | None = None, format: str = "csv"
                       ) -> dict[str, Path]:
    """Write a planned session (:func:`session_files`) as the folder ``out_dir`` (see
    :func:`write_plan`): its tables block by block into the writer's temporary folder, so
    that a long session is never held in memory as text."""
    tables = plan_tables(sp.dense, sp.setpoints, sp.problem, format)
    files = session_files(sp, figures=figures, pdf=pdf, diagnostics=diagnostics,
                          tables=False)
    phase(f"writing {len(files) + len(tables)} files into {out_dir}")
    with FolderWriter(out_dir, command="session") as w:
        for name, write in tables.items():
            w.add_stream(name, write)
        for name in [n for n in files if n != "report.json"] + ["report.json"]:
            w.add(name, files[name])
    return w.written


def write_servo(report: Any, out_dir: str | Path) -> dict[str, Path]:
    """Write servo.json and the servo figures (:func:`servo_files`) as the folder
    ``out_dir`` (see :func:`write_plan`)."""
    return _write(out_dir, servo_files(report), "servo")


def write_programme(programme: Any, out_dir: str | Path) -> dict[str, Path]:
    """Write programme.csv, programme.json and programme.png as the folder ``out_dir``
    (see :func:`write_plan`)."""
    return _write(out_dir, programme_files(programme), "programme")
