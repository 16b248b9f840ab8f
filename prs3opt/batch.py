"""Plan many exercises, sessions or patients at once, in parallel; one failure stops nothing.

:func:`plan_batch` turns its targets (files, folders or glob patterns of exercise, session
and programme files; optionally times several patients) into jobs, runs every job through a
:class:`concurrent.futures.Executor`, and writes each job's files into its own subfolder of
``out`` with a ``summary.csv`` and a ``summary.json`` of every job's status.

The same code path serves every scheduler, because each of them is an ``Executor``:

* ``scheduler=None`` (default): a local :class:`~concurrent.futures.ProcessPoolExecutor` on
  the machine's cores (``spawn`` start method, so no solver state is shared);
* ``scheduler="local"``: a Dask ``LocalCluster`` (one thread per worker process);
* ``scheduler="tcp://host:8786"``: an existing Dask cluster, ``dask.distributed.Client(address)``.

For Dask the executor is ``client.get_executor()``. A job never raises: it plans and renders
its files in memory on the worker (its warnings captured, never printed), and returns its
status, its error in the user's words if it failed, and the bytes of its files. So workers
need no shared file system, only the input files (and the configs they name) at the same
paths.

The caller writes the whole batch as one output folder (:class:`prs3opt.io.FolderWriter`):
each job's folder whole as the job ends, ``summary.csv`` and ``summary.json`` last, into a
temporary sibling of ``out`` that replaces it at the end. An interrupted batch (SIGINT,
SIGTERM) leaves ``out`` as it was, stops its workers and leaves no temporary folder.
"""

from __future__ import annotations

import csv
import dataclasses
import glob
import io
import json
import multiprocessing
import os
import socket
import time
import traceback
from collections.abc import Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prs3opt.exceptions import ConfigError, InfeasiblePlan, Prs3Error
from prs3opt.interrupts import checkpoint
from prs3opt.progress import phase, scope, steps

__all__ = ["BatchJob", "BatchResult", "SUMMARY_COLUMNS", "discover", "jobs_for", "run_job",
           "executor", "plan_batch"]

#: Columns of summary.csv.
SUMMARY_COLUMNS = ("name", "file", "kind", "patient", "status", "error_type", "duration_s",
                   "planning_time_s", "warnings", "out", "message")


@dataclass(frozen=True)
class BatchJob:
    """One plan to make.

    Attributes
    ----------
    name : str
        The subfolder of the output folder.
    file : str
        The exercise, session or programme file.
    kind : str
        ``exercise`` or ``session``.
    patient : str or None
        A patient overriding the file's (name or path).
    options : dict
        ``intervals`` and ``mode`` (exercises) passed to the planner.
    session : Any
        A session config made in memory (a programme's session), else None.
    """

    name: str
    file: str
    kind: str
    patient: str | None = None
    options: dict[str, Any] = field(default_factory=dict)
    session: Any = None


@dataclass
class BatchResult:
    """The outcome of a batch: one record per job, and where the summary was written."""

    records: list[dict[str, Any]]
    out: Path
    wall_time: float
    workers: int
    scheduler: str

    @property
    def ok(self) -> bool:
        """True when every job succeeded."""
        return all(r["status"] == "ok" for r in self.records)

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The records of the jobs that failed."""
        return [r for r in self.records if r["status"] != "ok"]


# ====================================================================== jobs
def discover(targets: str | Path | Sequence[str | Path]) -> list[Path]:
    """The YAML files named by files, folders (their ``*.yaml``) or glob patterns.

    Raises
    ------
    ConfigError
        When a target matches no file.
    """
    if isinstance(targets, str | Path):
        targets = [targets]
    found: list[Path] = []
    for target in targets:
        p = Path(target)
        if p.is_dir():
            hits = sorted([*p.glob("*.yaml"), *p.glob("*.yml")])
        elif p.is_file():
            hits = [p]
        else:
            hits = sorted(Path(h) for h in glob.glob(str(target), recursive=True)
                          if Path(h).is_file())
        if not hits:
            raise ConfigError(f"batch: {target}: no exercise or session file found (give a"
                              " YAML file, a folder of them or a glob pattern)")
        found += [h for h in hits if h not in found]
    return found


def _kind(path: Path) -> str:
    """The job kind of a file: ``exercise``, ``session`` or ``programme``.

    Raises
    ------
    ConfigError
        The file cannot be read, or it is a robot or patient file (with the hint of what
        to do with it, from :func:`prs3opt.config.expect_kind`).
    """
    from prs3opt.config import expect_kind, file_kind, read_yaml

    data = read_yaml(path)
    kind = file_kind(data)
    if kind in ("session", "programme"):
        return kind
    expect_kind(data, "exercise", str(path))
    return "exercise"


def jobs_for(targets: str | Path | Sequence[str | Path], *, patients: Sequence[str] = (),
             intervals: int | None = None, mode: str | None = None) -> list[BatchJob]:
    """The jobs for the targets: every file (each programme's every session), times every
    patient given (none: each file's own patient)."""
    from prs3opt.programme import load_programme

    options = {k: v for k, v in (("intervals", intervals), ("mode", mode)) if v}
    jobs: list[BatchJob] = []
    names: set[str] = {"summary.csv", "summary.json"}  # the batch folder's own files

    def name_for(base: str) -> str:
        name, k = base, 2
        while name in names:
            name, k = f"{base}_{k}", k + 1
        names.add(name)
        return name

    for path in discover(targets):
        try:
            kind = _kind(path)
        except ConfigError as exc:
            jobs.append(BatchJob(name_for(path.stem), str(path), "invalid",
                                 options={"error": str(exc)}))
            continue
        for patient in list(patients) or [None]:
            suffix = f"__{Path(patient).stem}" if patient else ""
            if kind == "programme":
                try:
                    prog = load_programme(path)
                    for s in prog.sessions():
                        cfg = s.config
                        if patient:
                            cfg = cfg.model_copy(update={"patient": patient})
                        jobs.append(BatchJob(
                            name_for(f"{path.stem}_w{s.week}s{s.number}{suffix}"), str(path),
                            "session", patient, options, cfg))
                except ConfigError as exc:
                    jobs.append(BatchJob(name_for(path.stem + suffix), str(path), "invalid",
                                         patient, {"error": str(exc)}))
            else:
                jobs.append(BatchJob(name_for(path.stem + suffix), str(path), kind, patient,
                                     options))
    return jobs


def run_job(job: BatchJob) -> dict[str, Any]:
    """Plan one job in a temporary folder; never raises.

    Returns
    -------
    dict
        The record (name, file, kind, patient, status ``ok`` or ``failed``, error_type,
        message, duration_s, planning_time_s, warnings, worker; for an infeasible plan
        ``diagnosis``: its limit, requirement and suggestions) and ``files``: file name ->
        bytes of every file written (empty when the job failed).
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"name": job.name, "file": job.file, "kind": job.kind,
                           "patient": job.patient, "status": "failed", "error_type": "",
                           "message": "", "duration_s": None, "planning_time_s": None,
                           "warnings": None, "worker": f"{socket.gethostname()}:{os.getpid()}"}
    files: dict[str, bytes] = {}
    from prs3opt.diagnostics import capture

    try:
        if job.kind == "invalid":
            raise ConfigError(job.options["error"])
        with capture() as diag:
            rep, files = _plan_job(job, diag)
        rec.update(status="ok", duration_s=rep.get("duration"),
                   warnings=len(rep.get("warnings", [])), message="; ".join(
                       rep.get("warnings", []))[:2000])
    except Prs3Error as exc:
        files = {}
        rec.update(error_type=type(exc).__name__, message=str(exc))
        if isinstance(exc, InfeasiblePlan):  # the limit, its requirement, what would plan
            rec["diagnosis"] = {k: v for k, v in exc.to_dict().items() if k != "message"}
    except Exception as exc:  # noqa: BLE001 - a batch reports every failure and goes on
        files = {}
        tb = traceback.format_exception_only(type(exc), exc)
        rec.update(error_type=f"internal:{type(exc).__name__}", message="".join(tb).strip())
    rec["planning_time_s"] = time.perf_counter() - t0
    rec["files"] = files
    return rec


def _plan_job(job: BatchJob, diag: Any) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Plan one job and render its files: (report.json content, file name -> bytes)."""
    from prs3opt.config import resolve_config
    from prs3opt.outputs import exercise_files, session_files

    patient = (str(resolve_config(job.patient, "patients")) if job.patient else None)
    if job.kind == "session":
        from prs3opt.session import load_session, plan_session

        cfg = job.session if job.session is not None else load_session(job.file)
        if patient:
            cfg = cfg.model_copy(update={"patient": patient})
        sp = plan_session(cfg, intervals=job.options.get("intervals"), progress=False)
        files = session_files(sp, diagnostics=diag, format=job.options.get("format", "csv"))
    else:
        from prs3opt.exercise import load_exercise
        from prs3opt.pipeline import prepare

        ex = load_exercise(job.file)
        if patient:
            ex = ex.model_copy(update={"patient": patient})
        opts = {k: v for k, v in job.options.items() if k in ("intervals", "mode")}
        files = exercise_files(prepare(ex, **opts), diagnostics=diag,
                               format=job.options.get("format", "csv"))
    return json.loads(files["report.json"]), files


# ====================================================================== executors
def _workers(n: int) -> str:
    """``1 worker``, ``2 workers``."""
    return f"{n} worker" if n == 1 else f"{n} workers"


@contextmanager
def executor(workers: int | None = None, scheduler: str | None = None
             ) -> Iterator[tuple[Executor, str, int]]:
    """An Executor for the batch: (executor, description, number of workers).

    Parameters
    ----------
    workers : int, optional
        Worker processes (default the machine's cores; for a remote cluster, its own).
    scheduler : str, optional
        None: local process pool; ``"local"``: a Dask LocalCluster; otherwise the address
        of a Dask scheduler (``tcp://host:8786``).
    """
    n = int(workers or os.cpu_count() or 1)
    if scheduler is None:
        ctx = multiprocessing.get_context("spawn")
        ex = ProcessPoolExecutor(max_workers=n, mp_context=ctx)
        try:
            yield ex, f"local process pool ({_workers(n)})", n
        except BaseException:
            _stop_workers(ex)
            raise
        ex.shutdown(wait=True, cancel_futures=True)
        return
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - dask is a dependency
        raise ConfigError(f"batch: --scheduler {scheduler}: dask.distributed is not installed"
                          f" ({exc}); pip install 'dask[distributed]'") from None
    cluster = None
    try:
        if scheduler == "local":
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
            what = f"Dask LocalCluster ({_workers(n)})"
        else:
            client = Client(scheduler, timeout="20s")
            n = len(client.scheduler_info().get("workers", {})) or n
            what = f"Dask scheduler {scheduler} ({_workers(n)})"
    except OSError as exc:
        raise ConfigError(f"batch: --scheduler {scheduler}: cannot connect: {exc}") from None
    try:
        yield client.get_executor(pure=False), what, n
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _stop_workers(ex: ProcessPoolExecutor) -> None:
    """Stop a local pool at once (an interrupted batch): cancel what has not started and
    end the worker processes, which write nothing."""
    ex.shutdown(wait=False, cancel_futures=True)
    for proc in multiprocessing.active_children():
        proc.terminate()
    for proc in multiprocessing.active_children():
        proc.join(timeout=5)


# ====================================================================== the batch
def plan_batch(targets: str | Path | Sequence[str | Path], out_dir: str | Path, *,
               workers: int | None = None, scheduler: str | None = None,
               patients: Sequence[str] = (), intervals: int | None = None,
               mode: str | None = None, progress: bool = True, format: str = "csv"
               ) -> BatchResult:
    """Plan every exercise, session and programme file of ``targets`` in parallel.

    Each job's files go into ``out_dir/NAME/`` (plan.csv, setpoints.csv, report.json,
    report.html, report.pdf, figures); ``out_dir/summary.csv`` and ``summary.json`` list the
    status of every job. A job that fails (invalid file, infeasible plan, failed
    verification, internal error) is reported there with its error, and writes no files;
    the others go on.

    Parameters
    ----------
    targets : str, Path or list
        Files, folders or glob patterns.
    out_dir : str or Path
        The output folder.
    workers, scheduler
        See :func:`executor`.
    patients : list of str
        Plan every file for each of these patients (names or paths).
    intervals : int, optional
        OCP intervals (exercises; per repetition for sessions).
    mode : str, optional
        Override the exercises' mode.
    format : str
        The tables' format, ``csv`` or ``parquet`` (:mod:`prs3opt.tables`).
    progress : bool
        Report each job as it ends to the installed :class:`~prs3opt.progress.Progress`
        (the command line's), or, when none is installed, to a live bar on a terminal
        (stdout); False: report nothing.

    Returns
    -------
    BatchResult

    Raises
    ------
    ConfigError
        When a target matches no file, or the scheduler cannot be reached.
    """
    with scope("batch", progress):
        return _plan_batch(targets, Path(out_dir), workers=workers, scheduler=scheduler,
                           patients=patients, intervals=intervals, mode=mode, format=format)


def _plan_batch(targets: str | Path | Sequence[str | Path], out: Path, *,
                workers: int | None, scheduler: str | None, patients: Sequence[str],
                intervals: int | None, mode: str | None, format: str = "csv") -> BatchResult:
    """:func:`plan_batch`, reporting each job to the installed progress as it ends."""
    from prs3opt.io import FolderWriter
    from prs3opt.tables import resolve_format

    resolve_format(format, 0)  # an unknown format, before any work
    t0 = time.perf_counter()
    jobs = jobs_for(targets, patients=patients, intervals=intervals, mode=mode)
    if format != "csv":
        jobs = [dataclasses.replace(j, options={**j.options, "format": format})
                if j.kind != "invalid" else j for j in jobs]
    records: dict[str, dict[str, Any]] = {}
    with FolderWriter(out, command="batch") as writer:
        with executor(workers, scheduler) as (ex, what, n):
            phase(f"{len(jobs)} jobs on {what}")
            futures = {ex.submit(run_job, job): job for job in jobs}
            with steps("jobs", len(jobs)) as bar:
                for fut in as_completed(futures):
                    job = futures[fut]
                    rec = _record(fut, job)
                    files = rec.pop("files", {})
                    rec["out"] = ""
                    if files:
                        writer.add_folder(job.name, files, command="batch")
                        rec["out"] = str(out / job.name)
                        checkpoint("batch_job")
                    records[job.name] = rec
                    took = rec.get("planning_time_s")
                    bar.done(f"{job.name}: {rec['status']}"
                             + (f" in {took:.1f} s" if took is not None else ""))
        phase("writing summary.csv and summary.json, then the folder")
        ordered = [records[j.name] for j in jobs]
        result = BatchResult(ordered, out, time.perf_counter() - t0, n, what)
        for name, data in _summary_files(result).items():
            writer.add(name, data)
    return result


def _record(fut: Any, job: BatchJob) -> dict[str, Any]:
    try:
        return fut.result()
    except Exception as exc:  # noqa: BLE001 - a lost worker fails one job only
        return {"name": job.name, "file": job.file, "kind": job.kind,
                "patient": job.patient, "status": "failed",
                "error_type": f"worker:{type(exc).__name__}", "message": str(exc),
                "duration_s": None, "planning_time_s": None, "warnings": None,
                "files": {}}


def _summary_files(result: BatchResult) -> dict[str, bytes]:
    """summary.csv and summary.json of a batch."""
    from prs3opt.io import json_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(SUMMARY_COLUMNS), extrasaction="ignore",
                       lineterminator="\n")
    w.writeheader()
    for r in result.records:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in SUMMARY_COLUMNS})
    summary = {"jobs": len(result.records),
               "ok": sum(r["status"] == "ok" for r in result.records),
               "failed": len(result.failed), "wall_time_s": result.wall_time,
               "workers": result.workers, "scheduler": result.scheduler,
               "records": result.records}
    return {"summary.csv": buf.getvalue().encode(),
            "summary.json": json_text(summary).encode()}
