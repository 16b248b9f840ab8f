"""The compiled-library cache trusts nothing: a swapped (another robot's), truncated, stale or
forged library is detected, deleted and rebuilt, said on stdout and in report.json, and the
plan is the one a clean cache gives.

Each case plans a short exercise in this process with a temporary cache folder
(``$PRS3OPT_CACHE``), every in-process cache cleared first, so that the library on disk is
what the plan's OCP reads (its path tables come from the compiled inverse dynamics).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from prs3opt.exceptions import Prs3Error
from prs3opt.model import cache
from prs3opt.model.cache import (
    cache_records,
    clear_cache_records,
    compiled_functions,
    find_compiler,
    manifest_path,
)
from prs3opt.model.robot import load_robot
from prs3opt.ocp.rows import clear_evaluators
from prs3opt.ocp.solve import clear_cache
from prs3opt.outputs import report_json
from prs3opt.plan import plan_exercise

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler found")

ROOT = Path(__file__).resolve().parents[1]

EXERCISE = {
    "name": "cache_check", "robot": "paper", "mode": "shaped",
    "reference": {"type": "sequence", "parts": [
        {"type": "ramp", "duration": 0.5, "to": [0.0, 0.0, 0.1]},
        {"type": "ramp", "duration": 0.5, "to": [0.0, 0.0, 0.0]}]},
    "repetitions": 1, "rest": {"start": 0.1, "end": 0.1}, "speed_limit": 1.0,
    # the paper robot needs 26.8 N, the heavier one (below) 38 N: the library decides
    "limits": {"force_max": 33.0},
}


def _fresh() -> None:
    clear_cache_records()
    clear_evaluators()
    clear_cache()


def _plan(exercise: Path):
    _fresh()
    plan = plan_exercise(str(exercise), robot=load_robot("paper"))
    return plan, json.loads(report_json(plan.report()))


def _columns(plan) -> np.ndarray:
    d = plan.dense
    return np.hstack([d.t[:, None], d.q, d.dq, d.ddq, d.H, d.F])


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """A clean cache's plan, the paper robot's library and another robot's (heavier)."""
    folder = tmp_path_factory.mktemp("cache")
    work = tmp_path_factory.mktemp("work")
    exercise = work / "exercise.yaml"
    exercise.write_text(yaml.safe_dump(EXERCISE))
    other = yaml.safe_load((ROOT / "configs/robot/paper.yaml").read_text())
    other["name"] = "heavier"
    other["masses"]["platform"] = 9.0
    (work / "heavier.yaml").write_text(yaml.safe_dump(other))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PRS3OPT_CACHE", str(folder))
        clean, report = _plan(exercise)
        assert [r["status"] for r in report["cache"]] == ["built"]
        ours = folder / report["cache"][0]["name"]
        _fresh()
        assert compiled_functions(load_robot(str(work / "heavier.yaml")).model) is not None
        theirs = next(p for p in folder.glob("prs3opt_*.so") if p != ours)
        keep = work / "keep"
        keep.mkdir()
        for p in (ours, manifest_path(ours), theirs, manifest_path(theirs)):
            shutil.copyfile(p, keep / p.name)
    _fresh()
    return {"folder": folder, "exercise": exercise, "clean": _columns(clean), "ours": ours,
            "theirs": theirs, "keep": keep}


def _put(path: Path, data: bytes) -> None:
    """Write a file as a new inode (a library this process has mapped must not change
    under it, as the cache itself never does)."""
    tmp = path.with_name(path.name + ".test-tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _restore(setup) -> None:
    for p in setup["keep"].iterdir():
        _put(setup["folder"] / p.name, p.read_bytes())


def _swap(setup) -> None:  # another robot's library and manifest under our name
    _put(setup["ours"], setup["theirs"].read_bytes())
    _put(manifest_path(setup["ours"]), manifest_path(setup["theirs"]).read_bytes())


def _swap_library_only(setup) -> None:
    _put(setup["ours"], setup["theirs"].read_bytes())


def _truncate(setup) -> None:
    data = setup["ours"].read_bytes()
    _put(setup["ours"], data[: len(data) // 3])


def _edit_manifest(setup, **changes) -> None:
    m = manifest_path(setup["ours"])
    data = {**json.loads(m.read_text()), **changes}
    _put(m, json.dumps(data).encode())


def _stale(setup) -> None:  # built from other code: the manifest's source hash differs
    _edit_manifest(setup, source="0" * 64)


def _old_casadi(setup) -> None:
    _edit_manifest(setup, casadi="3.5.5")


def _forged(setup) -> None:
    """Another robot's library with a manifest forged to vouch for it: only the self-test
    against the virtual machine can tell."""
    data = setup["theirs"].read_bytes()
    _put(setup["ours"], data)
    _edit_manifest(setup, sha256=hashlib.sha256(data).hexdigest(), size=len(data))


def _no_manifest(setup) -> None:
    manifest_path(setup["ours"]).unlink()


CASES = {
    "swapped": (_swap, "another robot model"),
    "swapped library only": (_swap_library_only, "content hash does not match"),
    "truncated": (_truncate, "truncated"),
    "stale": (_stale, "stale: built from other generated code"),
    "old casadi": (_old_casadi, "stale: built with casadi '3.5.5'"),
    "forged manifest": (_forged, "differs from the virtual machine's"),
    "no manifest": (_no_manifest, "no manifest"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_library_is_rebuilt_and_plan_is_unchanged(setup, case, monkeypatch, capsys):
    monkeypatch.setenv("PRS3OPT_CACHE", str(setup["folder"]))
    _restore(setup)
    damage, reason = CASES[case]
    damage(setup)
    capsys.readouterr()
    plan, report = _plan(setup["exercise"])
    out = capsys.readouterr().out
    name = setup["ours"].name
    lines = [ln for ln in out.splitlines() if ln.startswith("rebuilt cached library")]
    assert len(lines) == 1 and lines[0].startswith(f"rebuilt cached library {name}: ")
    assert reason in lines[0]
    assert report["cache"] == [{"name": name, "status": "rebuilt",
                                "reason": lines[0].split(": ", 1)[1]}]
    np.testing.assert_allclose(_columns(plan), setup["clean"], rtol=0, atol=1e-12)
    # the rebuilt library is the clean one again, vouched for by a new manifest
    assert setup["ours"].read_bytes() == (setup["keep"] / name).read_bytes()
    _fresh()
    assert compiled_functions(load_robot("paper").model) is not None
    assert cache_records() == [{"name": name, "status": "hit", "reason": ""}]


def test_a_trusted_foreign_library_would_change_the_plan(setup, monkeypatch):
    """The cases above can fail: were the forged library trusted, the plan would differ."""
    monkeypatch.setenv("PRS3OPT_CACHE", str(setup["folder"]))
    _restore(setup)
    _forged(setup)
    monkeypatch.setattr(cache, "self_test", lambda *a, **k: None)
    try:
        plan, report = _plan(setup["exercise"])
    except Prs3Error as exc:  # the heavier robot's forces pass force_max: refused
        assert "force_max" in str(exc)
    else:
        assert np.abs(_columns(plan) - setup["clean"]).max() > 1e-3
    finally:
        _restore(setup)


def test_clean_cache_is_a_hit(setup, monkeypatch, capsys):
    monkeypatch.setenv("PRS3OPT_CACHE", str(setup["folder"]))
    _restore(setup)
    plan, report = _plan(setup["exercise"])
    assert "rebuilt" not in capsys.readouterr().out
    assert report["cache"] == [{"name": setup["ours"].name, "status": "hit", "reason": ""}]
    np.testing.assert_allclose(_columns(plan), setup["clean"], rtol=0, atol=1e-12)


def test_command_line_rebuilds_a_truncated_library(setup, tmp_path):
    """End to end: exit 0, the line on stdout, report.json's cache, no traceback."""
    _restore(setup)
    _truncate(setup)
    out = tmp_path / "out"
    env = {"PRS3OPT_CACHE": str(setup["folder"]), "MPLBACKEND": "Agg",
           "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    run = subprocess.run([sys.executable, "-m", "prs3opt.cli", "plan", str(setup["exercise"]),
                          "--out", str(out), "--no-progress"],
                         capture_output=True, text=True, env=env, check=False, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stderr == ""
    name = setup["ours"].name
    assert f"rebuilt cached library {name}: truncated" in run.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["cache"][0]["name"] == name and report["cache"][0]["status"] == "rebuilt"
    _restore(setup)


def test_unwritable_cache_falls_back_to_the_virtual_machine(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("PRS3OPT_CACHE", str(blocker / "cache"))
    _fresh()
    robot = load_robot("paper")
    assert robot.compiled is None
    assert cache_records()[0]["status"] == "failed"
    q = np.zeros((2, 3))
    assert robot.evaluate("kinematics", q)[3].shape == (2, 3)  # the virtual machine
    _fresh()


def test_a_library_is_checked_and_rebuilt_under_an_exclusive_lock(tmp_path):
    """Two holders of a library's lock never overlap (another process could otherwise find a
    new library before its manifest and remove it): the second waits for the first."""
    import threading
    import time

    from prs3opt.model.cache import exclusive

    library = tmp_path / "cache" / "lib.so"
    spans: list[tuple[float, float]] = []

    def hold() -> None:
        with exclusive(library):
            start = time.monotonic()
            time.sleep(0.3)
            spans.append((start, time.monotonic()))

    threads = [threading.Thread(target=hold) for _ in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    (a0, a1), (b0, b1) = sorted(spans)
    assert b0 >= a1 - 1e-3
    assert (library.parent / "lib.so.lock").exists() and not library.exists()
