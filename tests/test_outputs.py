"""The one writer: whole folders, the manifest, obstacles, a full disk, permissions, strict JSON.

Every expected value here is written by hand (file names, bytes, modes); nothing is taken
from the writer under test.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import stat
import subprocess
from pathlib import Path

import numpy as np
import pytest

from prs3opt.exceptions import ConfigError, OutputError
from prs3opt.io import (
    MANIFEST,
    FolderWriter,
    check_destination,
    check_file_destination,
    csv_text,
    foreign_entries,
    json_text,
    replace_folder,
    write_file,
    write_folder,
)


def _contents(folder: Path) -> dict[str, bytes]:
    """Every file under folder (relative path -> bytes), the manifests left out."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != MANIFEST}


def _leftovers(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if ".prs3opt-" in p.name]


def test_a_folder_is_replaced_as_a_whole(tmp_path: Path) -> None:
    out = tmp_path / "deep" / "out"
    first = {"a.csv": b"1\n", "b.png": b"\x89PNG", "report.json": b"{}\n"}
    written = write_folder(out, first, command="test")
    assert _contents(out) == first
    assert written == {n: out.resolve() / n for n in first}
    # a second command's files replace the first's entirely: no stale a.csv or b.png
    second = {"c.csv": b"2\n", "report.json": b'{"x": 1}\n'}
    write_folder(out, second, command="other")
    assert _contents(out) == second
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["files"] == ["c.csv", "report.json"] and manifest["command"] == "other"
    assert _leftovers(out.parent) == []


@pytest.mark.parametrize("exchange", [True, False])
def test_replace_folder_by_exchange_and_by_two_renames(tmp_path: Path, exchange: bool) -> None:
    new, target = tmp_path / "new", tmp_path / "target"
    new.mkdir()
    (new / "n").write_text("new")
    assert replace_folder(new, target, exchange=exchange) is None  # nothing to replace
    other = tmp_path / "other"
    other.mkdir()
    (other / "o").write_text("other")
    old = replace_folder(other, target, exchange=exchange)
    assert sorted(os.listdir(target)) == ["o"] and (target / "o").read_text() == "other"
    assert old is not None and sorted(os.listdir(old)) == ["n"]  # the old folder, aside
    assert not other.exists() or other == old


def test_an_error_while_rendering_leaves_the_old_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    old = {"plan.csv": b"old\n", "report.json": b"{}\n"}
    write_folder(out, old, command="test")
    with pytest.raises(RuntimeError, match="figure failed"):
        with FolderWriter(out, command="test") as w:
            w.add("plan.csv", b"new\n")
            raise RuntimeError("figure failed")
    assert _contents(out) == old
    assert _leftovers(tmp_path) == []


def test_files_prs3opt_did_not_write_are_refused_and_kept(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_folder(out, {"plan.csv": b"1\n"}, command="test")
    (out / "notes.txt").write_text("the patient's notes")
    (out / "mine").mkdir()
    with pytest.raises(OutputError, match=r"notes\.txt.*mine/|mine/.*notes\.txt"):
        write_folder(out, {"plan.csv": b"2\n"}, command="test")
    assert (out / "notes.txt").read_text() == "the patient's notes"
    assert (out / "plan.csv").read_bytes() == b"1\n"
    assert foreign_entries(out) == ["mine/", "notes.txt"]
    # a folder without a manifest holds only the user's files; an empty one is free
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "report.json").write_text("{}")
    with pytest.raises(OutputError, match="report.json"):
        check_destination(plain)
    empty = tmp_path / "empty"
    empty.mkdir()
    write_folder(empty, {"x.csv": b"x"}, command="test")
    assert _contents(empty) == {"x.csv": b"x"}


def test_a_manifest_does_not_vouch_for_a_symlink_or_a_changed_kind(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_folder(out, {"plan.csv": b"1\n", "fig.png": b"p"}, command="test")
    (out / "plan.csv").unlink()
    (out / "plan.csv").symlink_to(tmp_path / "elsewhere")
    (out / "fig.png").unlink()
    (out / "fig.png").mkdir()
    assert foreign_entries(out) == ["fig.png/", "plan.csv"]


def test_an_output_folder_inside_an_output_folder_is_prs3opts(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_folder(out, {"programme.csv": b"p"}, command="programme")
    write_folder(out / "last_session", {"plan.csv": b"s"}, command="session")
    assert foreign_entries(out) == []
    (out / "last_session" / "mine.txt").write_text("x")
    assert foreign_entries(out) == ["last_session/mine.txt"]


def test_obstacles_in_the_way_of_the_folder(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OutputError, match="is a file"):
        check_destination(blocker)
    with pytest.raises(OutputError, match=r"lies under .*file, which is a file"):
        check_destination(blocker / "sub" / "out")
    assert blocker.read_text() == "not a folder"
    assert issubclass(OutputError, ConfigError)  # exit status 2 on the command line
    # a single output file: a folder in its place is refused
    (tmp_path / "model.xml").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        check_file_destination(tmp_path / "model.xml")


def test_a_symlinked_destination_keeps_its_link(tmp_path: Path) -> None:
    real = tmp_path / "real"
    write_folder(real, {"a": b"1"}, command="test")
    link = tmp_path / "link"
    link.symlink_to(real)
    write_folder(link, {"b": b"2"}, command="test")
    assert link.is_symlink() and _contents(real) == {"b": b"2"}


@pytest.mark.parametrize("mask, file_mode, dir_mode", [(0o022, 0o644, 0o755),
                                                       (0o027, 0o640, 0o750),
                                                       (0o077, 0o600, 0o700)])
def test_files_and_folders_get_the_callers_umask(tmp_path: Path, mask: int, file_mode: int,
                                                 dir_mode: int) -> None:
    old = os.umask(mask)
    try:
        out = tmp_path / "new" / "out"
        write_folder(out, {"plan.csv": b"1", "report.json": b"{}"}, command="test")
        with FolderWriter(tmp_path / "batch", command="batch") as w:
            w.add_folder("job", {"plan.csv": b"1"})
        single = write_file(tmp_path / "single" / "model.xml", b"<mujoco/>")
    finally:
        os.umask(old)
    for p in (out / "plan.csv", out / "report.json", out / MANIFEST,
              tmp_path / "batch" / "job" / "plan.csv", single):
        assert stat.S_IMODE(p.stat().st_mode) == file_mode, p
    for d in (out, out.parent, tmp_path / "batch", tmp_path / "batch" / "job"):
        assert stat.S_IMODE(d.stat().st_mode) == dir_mode, d


def test_strict_json_and_csv() -> None:
    text = json_text({"inf": math.inf, "nan": np.float64("nan"), "arr": np.array([1.5, 2]),
                      "int": np.int64(3), "path": Path("a/b")})
    assert json.loads(text) == {"inf": None, "nan": None, "arr": [1.5, 2.0], "int": 3,
                                "path": "a/b"}
    assert "Infinity" not in text and "NaN" not in text
    assert csv_text(["a", "b"], np.array([[-0.0, 0.1]])) == "a,b\n0,0.10000000000000001\n"
    with pytest.raises(ValueError, match="2 columns"):
        csv_text(["a", "b"], np.zeros((2, 3)))


def _mount_tmpfs(where: Path, options: str) -> bool:
    """Mount a small tmpfs (root only); False where the system refuses."""
    where.mkdir(parents=True, exist_ok=True)
    if shutil.which("mount") is None or os.geteuid() != 0:
        return False
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
                          capture_output=True)
    return proc.returncode == 0


def _umount(where: Path) -> None:
    subprocess.run(["umount", str(where)], capture_output=True)


def test_a_full_disk_leaves_the_old_folder_and_no_temporary_file(tmp_path: Path) -> None:
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "size=256k"):
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        out = disk / "out"
        old = {"plan.csv": b"old plan\n", "report.json": b"{}\n"}
        write_folder(out, old, command="test")
        with pytest.raises(OutputError, match="No space left on device"):
            write_folder(out, {"plan.csv": b"x" * 400_000, "report.json": b"{}"},
                         command="test")
        assert _contents(out) == old
        assert _leftovers(disk) == []
    finally:
        _umount(disk)


def test_a_read_only_parent_is_refused_before_any_work(tmp_path: Path) -> None:
    parent = tmp_path / "ro"
    if os.geteuid() == 0:
        if not _mount_tmpfs(parent, "ro,size=64k"):
            pytest.skip("cannot mount a read-only tmpfs here")
    else:
        parent.mkdir()
        parent.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="cannot be written|not writable"):
            check_destination(parent / "out")
        with pytest.raises(OutputError, match="cannot be written|not writable"):
            write_folder(parent / "out", {"a": b"1"}, command="test")
        assert list(parent.iterdir()) == []
    finally:
        if os.geteuid() == 0:
            _umount(parent)
        else:
            parent.chmod(0o755)


def test_a_batch_folder_gets_each_job_whole_and_the_summary_last(tmp_path: Path) -> None:
    out = tmp_path / "batch"
    write_folder(out, {"stale.csv": b"s"}, command="test")
    with FolderWriter(out, command="batch") as w:
        w.add_folder("job1", {"report.json": b"{}", "plan.csv": b"1"})
        w.add("summary.json", b"{}")
        w.add("summary.csv", b"name\n")
        # nothing is in place before the end: the destination is still the old one
        assert _contents(out) == {"stale.csv": b"s"}
    assert _contents(out) == {"job1/plan.csv": b"1", "job1/report.json": b"{}",
                              "summary.csv": b"name\n", "summary.json": b"{}"}
    assert json.loads((out / MANIFEST).read_text())["folders"] == ["job1"]


# ---------------------------------------------------------------------- the data path
def _imports(module: str) -> list[tuple[str, bool]]:
    """(imported prs3opt module, under TYPE_CHECKING) of every import in a module's source,
    function-level imports included."""
    import ast
    import importlib.util

    origin = importlib.util.find_spec(module).origin
    tree = ast.parse(Path(origin).read_text())
    guarded: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            guarded |= {id(n) for n in ast.walk(node)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        out += [(n, id(node) in guarded) for n in names if n.startswith("prs3opt")]
    return out


def _reaches(module: str, *targets: str, typing_ok: bool = False) -> list[str]:
    return sorted({n for n, guarded in _imports(module)
                   if any(n == t or n.startswith(t + ".") for t in targets)
                   and not (typing_ok and guarded)})


def test_the_data_path_runs_one_way() -> None:
    # report renders: it neither plans nor writes
    assert _reaches("prs3opt.report", "prs3opt.pipeline", "prs3opt.plan", "prs3opt.session",
                    "prs3opt.ocp", "prs3opt.io", "prs3opt.outputs") == []
    # sessions reach the setpoints through the pipeline, and the report through the writer
    assert _reaches("prs3opt.session", "prs3opt.report",
                    "prs3opt.stream", "prs3opt.io", "prs3opt.outputs") == []
    assert "prs3opt.pipeline.stream_for" in {n for n, _ in _imports("prs3opt.session")}
    # the servo computes; its files are written elsewhere; its figures import it for types only
    assert _reaches("prs3opt.servo", "prs3opt.control_plots", "prs3opt.io") == []
    assert _reaches("prs3opt.control_plots", "prs3opt.servo", typing_ok=True) == []
    # the planner and the pipeline write nothing
    for module in ("prs3opt.plan", "prs3opt.pipeline", "prs3opt.programme"):
        assert _reaches(module, "prs3opt.io", "prs3opt.outputs") == [], module


def test_only_the_writer_renames_or_writes_files() -> None:
    """One atomic writer: the output modules render into memory and hand bytes to prs3opt.io."""
    import ast
    import importlib.util

    forbidden = {"os.replace", "os.rename", "os.open", "tempfile.mkstemp", "tempfile.mkdtemp",
                 "tempfile.TemporaryDirectory", "json.dump", "shutil.move", "open"}
    for module in ("outputs", "report", "plan", "pipeline", "session", "programme", "batch",
                   "servo", "cli", "plan_plots", "plotting", "control_plots"):
        origin = importlib.util.find_spec(f"prs3opt.{module}").origin
        calls = [n for n in ast.walk(ast.parse(Path(origin).read_text()))
                 if isinstance(n, ast.Call)]
        bad = [ast.unparse(n) for n in calls if ast.unparse(n.func) in forbidden
               or isinstance(n.func, ast.Attribute) and n.func.attr in ("write_text",
                                                                       "write_bytes")]
        # savetxt and savefig only into an in-memory buffer (or a PDF being assembled)
        bad += [ast.unparse(n) for n in calls if isinstance(n.func, ast.Attribute)
                and n.func.attr in ("savetxt", "savefig") and n.args
                and ast.unparse(n.args[0]) not in ("buf", "fig")]
        assert bad == [], (module, bad)


def test_importing_prs3opt_or_asking_for_help_draws_nothing() -> None:
    """Matplotlib is imported where figures are drawn, not at import or for --help."""
    import sys

    code = ("import sys, contextlib, io\n"
            "import prs3opt\n"
            "from prs3opt.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n"
            "        main(['--help'])\n"
            "    except SystemExit:\n"
            "        pass\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_capture_takes_casadi_and_python_warnings_off_stderr(capsys) -> None:
    import sys

    import casadi as ca

    from prs3opt.diagnostics import capture

    x = ca.SX.sym("x")
    solver = ca.nlpsol("nan", "ipopt", {"x": x, "f": ca.sqrt(x)},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    capsys.readouterr()
    with capture() as diag:
        solver(x0=-1.0)                      # sqrt(-1): CasADi warns of a NaN
        np.log(np.zeros(1))                  # numpy: RuntimeWarning, divide by zero
        sys.stderr.write("batch: 50%\r")     # a progress bar passes through
    messages = diag.messages()
    assert any(m.startswith("CasADi: ") and "NaN detected" in m for m in messages)
    assert any(m.startswith("RuntimeWarning: divide by zero") for m in messages)
    captured = capsys.readouterr()
    assert captured.err == "batch: 50%\r"
    assert sys.stderr is not None and "CasADi" not in captured.out
