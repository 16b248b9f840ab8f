"""Signals, a full disk and clean channels, on the real command in a subprocess.

A test-only hook (``PRS3OPT_PAUSE_AT``, :mod:`prs3opt.interrupts`) stops the process at a
named point and announces it in a file, so that each signal lands at a known moment:
before the solve, during IPOPT, after the solve, while writing and just before the swap.
After each, the output folder must hold its old complete set of files, byte for byte, no
temporary file may be left, the exit status must be 128 + the signal and stderr one line.
"""

from __future__ import annotations

import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import yaml

from prs3opt.io import MANIFEST

ROOT = Path(__file__).resolve().parents[1]
COMMAND = [sys.executable, "-m", "prs3opt.cli"]

QUICK = {"name": "quick", "robot": str(ROOT / "configs/robot/paper.yaml"),
         "patient": str(ROOT / "configs/patients/default.yaml"), "mode": "shaped",
         "reference": {"type": "sequence", "parts": [
             {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.15]},
             {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
         "ocp": {"intervals": 20}}
# a slider jerk limit far too low to fit in max_stretch: IPOPT iterates for minutes (the
# pre-solve diagnosis refuses a speed limit too low at once, but does not bound the jerk)
SLOW = {**QUICK, "name": "slow", "limits": {"slider_jerk": 0.02},
        "ocp": {"intervals": 40, "max_iter": 20000}}
SESSION = {"name": "tiny", "robot": "paper", "patient": "default", "rest_start_s": 0.5,
           "rest_end_s": 0.5, "intervals": 20,
           "items": [{"movement": "dorsiflexion_plantarflexion", "dorsiflexion_deg": 5,
                      "plantarflexion_deg": 5, "speed_deg_s": 20, "repetitions": 1}]}


#: Wall-clock seconds from a signal to the end of the process: the interruption itself
#: (measured from the signal, not from the start, so that a loaded machine's slow start-up
#: does not count), far below the minutes the slow exercise would take.
STOPS_WITHIN_S = 10.0
#: CPU seconds of a start-up that refuses its input (Python, prs3opt's imports, the configs):
#: CPU time, not wall-clock time, so that other processes on the machine do not count.
STARTUP_CPU_S = 5.0


def _children_cpu_s() -> float:
    """CPU seconds (user and system) of this process's ended and awaited children."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PRS3OPT_PAUSE")}
    return {**env, "MPLBACKEND": "Agg", **extra}


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _leftovers(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if ".prs3opt-" in p.name]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inputs")
    out = {}
    for name, data in (("quick", QUICK), ("slow", SLOW), ("session", SESSION)):
        out[name] = d / f"{name}.yaml"
        out[name].write_text(yaml.safe_dump(data))
    # an old, complete output folder of another command (workspace) to be protected
    old = d / "old"
    proc = subprocess.run([*COMMAND, "workspace", "paper", "--points", "5", "--out", str(old)],
                          env=_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out["old"] = old
    return out


@pytest.fixture
def old_folder(files, tmp_path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(files["old"], out)
    assert {"workspace.csv", "workspace.png", MANIFEST} <= set(os.listdir(out))
    return out


def _interrupt(argv: list[str], point: str, signum: int, tmp_path: Path, *,
               wait: float = 60.0, delay: float = 0.0) -> tuple[int, str]:
    """Run prs3opt paused at ``point`` and send ``signum`` there: (status, stderr)."""
    status, err, _, _ = _interrupt_timed(argv, point, signum, tmp_path, wait=wait, delay=delay)
    return status, err


def _interrupt_timed(argv: list[str], point: str, signum: int, tmp_path: Path, *,
                     wait: float = 60.0, delay: float = 0.0
                     ) -> tuple[int, str, float, list[psutil.Process]]:
    """:func:`_interrupt`, with the seconds from the signal to the process's end (a measure
    of the interruption alone: not of the start-up, which a loaded machine stretches) and
    the processes it had started when the signal was sent."""
    marker = tmp_path / "reached"
    env = _env(PRS3OPT_PAUSE_AT=point, PRS3OPT_PAUSE_FILE=str(marker),
               PRS3OPT_PAUSE_SECONDS=str(wait))
    proc = subprocess.Popen([*COMMAND, *argv], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not marker.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the pause point was never reached"
        time.sleep(0.02)
    time.sleep(delay)
    try:
        children = psutil.Process(proc.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        children = []
    sent = time.monotonic()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err, time.monotonic() - sent, children


@pytest.mark.parametrize("point, signum", [
    ("plan", signal.SIGINT),        # before the solve
    ("setpoints", signal.SIGTERM),  # after the solve, before the setpoint stream
    ("planned", signal.SIGINT),     # everything computed, nothing written
    ("write", signal.SIGTERM),      # files written in the temporary folder, report.json not
    ("swap", signal.SIGINT),        # every file written, before the folder is swapped
])
def test_a_signal_leaves_the_old_folder_whole(files, old_folder, tmp_path, point, signum
                                              ) -> None:
    before = _snapshot(old_folder)
    status, err = _interrupt(["plan", str(files["quick"]), "--out", str(old_folder)],
                             point, signum, tmp_path)
    assert status == 128 + signum
    assert err.splitlines() == [f"prs3opt: interrupted by {signal.Signals(signum).name}"]
    assert _snapshot(old_folder) == before
    assert _leftovers(tmp_path) == []


def test_report_json_is_written_last(files, old_folder, tmp_path) -> None:
    marker = tmp_path / "reached"
    env = _env(PRS3OPT_PAUSE_AT="write", PRS3OPT_PAUSE_FILE=str(marker))
    proc = subprocess.Popen([*COMMAND, "plan", str(files["quick"]), "--out", str(old_folder)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while not marker.exists():
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    (staging,) = [p for p in tmp_path.iterdir() if p.name.startswith(".out.prs3opt-")]
    names = set(os.listdir(staging))
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=60)
    assert {"plan.csv", "setpoints.csv", "angles.png", MANIFEST} <= names
    assert "report.json" not in names
    assert not staging.exists()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_ipopt_is_an_interruption_not_an_infeasible_plan(
        files, old_folder, tmp_path, signum) -> None:
    before = _snapshot(old_folder)
    status, err, after, _ = _interrupt_timed(
        ["plan", str(files["slow"]), "--out", str(old_folder)], "solve", signum, tmp_path,
        wait=0.0, delay=0.5)
    assert after < STOPS_WITHIN_S  # IPOPT alone would iterate for minutes
    assert status == 128 + signum, err
    assert err.splitlines() == [f"prs3opt: interrupted by {signal.Signals(signum).name}"]
    assert "InfeasiblePlan" not in err
    assert _snapshot(old_folder) == before
    assert _leftovers(tmp_path) == []


def test_a_successful_plan_replaces_another_commands_files_and_is_quiet(files, old_folder
                                                                       ) -> None:
    proc = subprocess.run([*COMMAND, "plan", str(files["quick"]), "--out", str(old_folder)],
                          env=_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    names = set(os.listdir(old_folder))
    assert {"plan.csv", "setpoints.csv", "report.json", "angles.png"} <= names
    assert not names & {"workspace.csv", "workspace.png"}  # no stale file of another command


def test_a_successful_session_is_quiet(files, tmp_path) -> None:
    out = tmp_path / "session"
    proc = subprocess.run([*COMMAND, "session", str(files["session"]), "--out", str(out),
                           "--no-pdf"], env=_env(), capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert {"plan.csv", "setpoints.csv", "report.json", "report.html"} <= set(os.listdir(out))


def _file_size_limit(limit: int):
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a too-large write fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def test_a_full_disk_is_refused_in_one_line_and_the_old_folder_stays(files, old_folder,
                                                                      tmp_path) -> None:
    before = _snapshot(old_folder)
    # plan.csv and setpoints.csv are megabytes; no file may grow past 200 kB
    proc = subprocess.run([*COMMAND, "plan", str(files["quick"]), "--out", str(old_folder)],
                          env=_env(), capture_output=True, text=True, timeout=300,
                          preexec_fn=_file_size_limit(200_000))
    assert proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.splitlines()
    assert "cannot be written" in line and "the folder is unchanged" in line
    assert _snapshot(old_folder) == before
    assert _leftovers(tmp_path) == []


def test_an_unusable_out_is_refused_before_any_work(files, tmp_path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("mine")
    marker = tmp_path / "reached"
    # the slow exercise would take minutes and exit 3: a 2 before the planning's first point
    # and the solve, in the CPU seconds of a start-up, proves the check comes first
    env = _env(PRS3OPT_PAUSE_AT="plan,solve", PRS3OPT_PAUSE_FILE=str(marker),
               PRS3OPT_PAUSE_SECONDS="0")
    for out in (blocker, blocker / "sub"):
        cpu = _children_cpu_s()
        proc = subprocess.run([*COMMAND, "plan", str(files["slow"]), "--out", str(out)],
                              env=env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 2, proc.stderr
        assert not marker.exists()
        assert _children_cpu_s() - cpu < STARTUP_CPU_S
        (line,) = proc.stderr.splitlines()
        assert str(blocker) in line
    assert blocker.read_text() == "mine"


def test_an_interrupted_batch_stops_its_workers_and_leaves_the_old_folder(files, old_folder,
                                                                          tmp_path) -> None:
    """SIGTERM once the quick job's folder is written, while the slow one still solves."""
    jobs = tmp_path / "jobs"
    jobs.mkdir()
    shutil.copy(files["quick"], jobs / "a_quick.yaml")
    shutil.copy(files["slow"], jobs / "b_slow.yaml")
    before = _snapshot(old_folder)
    status, err, after, children = _interrupt_timed(
        ["batch", str(jobs), "--out", str(old_folder), "--workers", "2", "--no-progress"],
        "batch_job", signal.SIGTERM, tmp_path)
    assert after < STOPS_WITHIN_S  # the slow job alone takes minutes
    assert children  # the pool's workers, the slow one still solving
    _, alive = psutil.wait_procs(children, timeout=STOPS_WITHIN_S)
    assert alive == []  # no worker outlives the batch
    assert status == 143
    assert err.splitlines() == ["prs3opt: interrupted by SIGTERM"]
    assert _snapshot(old_folder) == before
    assert _leftovers(tmp_path) == []
