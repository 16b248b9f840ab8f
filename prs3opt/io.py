"""The one writer: whole output folders replaced in one rename, single files atomically.

Every command renders its files in memory (file name -> bytes) and hands them to
:func:`write_folder`; a table too large for memory (a long session's plan and setpoints) is
written block by block into the same temporary folder (:meth:`FolderWriter.add_stream`).
The writer

1. checks the destination before any work (:func:`check_destination`): it must be a folder
   or not exist yet, must not lie under a file, must be creatable, and must hold only what
   prs3opt wrote there (its manifest, :data:`MANIFEST`, lists that); anything else is refused
   with :class:`~prs3opt.exceptions.OutputError`, naming the entries, and nothing is deleted;
2. writes every file into a temporary sibling folder (``.NAME.prs3opt-XXXX`` beside the
   destination, so on the same file system), ``report.json`` (and a batch's
   ``summary.json``) last, after the manifest;
3. replaces the destination in one step: on Linux ``renameat2(RENAME_EXCHANGE)`` swaps the
   two folders atomically; elsewhere two renames run with SIGINT and SIGTERM blocked;
4. removes the old folder.

So a destination holds its old complete set of files or the new complete set, never a mix
and never another command's stale files. On any failure, signal included, the temporary
folder is removed and the destination is unchanged. Files and folders get the caller's
umask (0644 and 0755 under umask 022), as any program's files do.

JSON is strict everywhere (:func:`json_text`): numpy values converted, non-finite floats as
null (a dropped limit has no margin: null, never Infinity).
"""

from __future__ import annotations

import ctypes
import errno
import io
import json
import os
import secrets
import shutil
import sys
import tempfile
import threading
from collections.abc import Callable, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from prs3opt.exceptions import OutputError
from prs3opt.interrupts import blocked, checkpoint

__all__ = [
    "MANIFEST",
    "DEFERRED",
    "json_safe",
    "json_text",
    "csv_text",
    "figure_png",
    "current_umask",
    "check_destination",
    "check_file_destination",
    "foreign_entries",
    "FolderWriter",
    "replace_folder",
    "write_folder",
    "write_file",
    "write_text",
    "write_csv",
    "write_json",
    "save_figure",
]

#: The manifest prs3opt writes into each output folder: what it wrote there.
MANIFEST = ".prs3opt-manifest.json"
#: Files written last in a folder, after every other file and the manifest.
DEFERRED = ("summary.csv", "summary.json", "report.json")

_PREFIX = ".prs3opt-"
_umask_lock = threading.Lock()


# ====================================================================== rendering helpers
def json_safe(obj: Any) -> Any:
    """A copy of obj fit for strict JSON: numpy values converted, non-finite floats None
    (a dropped limit has no margin: null, never Infinity)."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def json_text(obj: Any) -> str:
    """Strict JSON text of obj (see :func:`json_safe`), indented, with a final newline."""
    return json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n"


def csv_text(header: Sequence[str], data: np.ndarray, fmt: str = "%.17g") -> str:
    """A CSV table: a header line and rows of numbers (17 significant digits by default).

    Raises
    ------
    ValueError
        When the data is not a table with one column per header name.
    """
    data = np.asarray(data, dtype=float) + 0.0  # + 0.0 turns -0.0 into 0.0
    if data.ndim != 2 or data.shape[1] != len(header):
        raise ValueError(f"{data.shape} data for {len(header)} columns")
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", header=",".join(header), comments="", fmt=fmt)
    return buf.getvalue()


def figure_png(fig: Any, **kwargs: Any) -> bytes:
    """A matplotlib figure as PNG bytes; the figure is closed."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", **kwargs)
    finally:
        plt.close(fig)
    return buf.getvalue()


# ====================================================================== permissions
def current_umask() -> int:
    """The process's umask (read from /proc on Linux, else set and restored under a lock)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    with _umask_lock:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


# ====================================================================== destinations
def _where(path: Path) -> str:
    return f"output folder {path}"


def _nearest_existing(path: Path) -> Path:
    """The path itself or its nearest existing ancestor; OutputError if that is a file."""
    p = path
    while not os.path.lexists(p):
        p = p.parent
    if p != path and not p.is_dir():
        raise OutputError(f"{_where(path)}: lies under {p}, which is a file")
    return p


def _probe(folder: Path, path: Path) -> None:
    """Create and remove a temporary folder in ``folder``: can prs3opt write there?"""
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{_where(path)}: cannot be written: {folder} is not writable")
    with blocked():
        try:
            probe = tempfile.mkdtemp(prefix=f"{_PREFIX}probe-", dir=folder)
            os.rmdir(probe)
        except OSError as exc:
            raise OutputError(f"{_where(path)}: cannot be written in {folder}:"
                              f" {exc.strerror}") from exc


def _manifest(folder: Path) -> dict[str, list[str]]:
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        return {"files": [str(x) for x in data["files"]],
                "folders": [str(x) for x in data.get("folders", [])]}
    except (OSError, ValueError, KeyError, TypeError):
        return {"files": [], "folders": []}


def foreign_entries(folder: str | Path) -> list[str]:
    """The entries of an existing folder that prs3opt did not write, as paths relative to
    ``folder`` (a folder with a final ``/``).

    An entry is prs3opt's when the folder's manifest lists it (a plain file, or a folder
    whose entries are prs3opt's in turn), or when it is a folder with a manifest of its own
    (an output folder written inside another) whose entries are all prs3opt's. Symbolic links
    are never prs3opt's.
    """
    root = Path(folder)
    out: list[str] = []

    def walk(d: Path, rel: str) -> None:
        mf = _manifest(d)
        for name in sorted(os.listdir(d)):
            p = d / name
            if name == MANIFEST and p.is_file() and not p.is_symlink():
                continue
            if p.is_symlink():
                out.append(rel + name)
            elif p.is_dir():
                if name in mf["folders"] or (p / MANIFEST).is_file():
                    walk(p, f"{rel}{name}/")  # listed, or an output folder of its own
                else:
                    out.append(f"{rel}{name}/")
            elif name not in mf["files"] or not p.is_file():
                out.append(rel + name)

    walk(root, "")
    return out


def check_destination(path: str | Path) -> Path:
    """Check an output folder before any work; return it resolved (symlinks followed).

    Raises
    ------
    OutputError
        When it is a file, lies under a file, cannot be created or written, or holds files
        prs3opt did not write (named, at most ten).
    """
    given = Path(path)
    if str(path) == "":
        raise OutputError("output folder: empty name; give a folder")
    target = Path(os.path.realpath(given))
    existing = _nearest_existing(target)
    if existing == target:
        if not target.is_dir():
            raise OutputError(f"{_where(given)}: is a file; give a folder (prs3opt replaces"
                              " the whole folder)")
        try:
            foreign = foreign_entries(target)
        except OSError as exc:
            raise OutputError(f"{_where(given)}: cannot be read: {exc.strerror}") from exc
        if foreign:
            shown = ", ".join(foreign[:10]) + (f" and {len(foreign) - 10} more"
                                               if len(foreign) > 10 else "")
            legacy = ("" if (target / MANIFEST).is_file() else
                      f" (it has no {MANIFEST}: a folder of yours, or of a prs3opt older than"
                      " the manifest)")
            raise OutputError(
                f"{_where(given)}: holds files prs3opt did not write ({shown}){legacy};"
                " prs3opt replaces the whole folder and never deletes a file of yours: move"
                " them or give another folder")
        _probe(target.parent, given)
    else:
        _probe(existing, given)
    return target


def check_file_destination(path: str | Path) -> Path:
    """Check an output file (not a folder) before any work; return it resolved.

    Raises
    ------
    OutputError
        When it is a folder, lies under a file, or its folder cannot be written.
    """
    given = Path(path)
    if str(path) == "" or given.name in ("", ".", ".."):
        raise OutputError(f"output file {given}: give a file name")
    target = Path(os.path.realpath(given))
    existing = _nearest_existing(target)
    if existing == target and target.is_dir():
        raise OutputError(f"output file {given}: is a folder; give a file name")
    _probe(existing if existing != target else target.parent, given)
    return target


# ====================================================================== the folder writer
def _check_name(name: str) -> str:
    if (not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name
            or name == MANIFEST or name.startswith(_PREFIX)):
        raise ValueError(f"not a file name prs3opt may write: {name!r}")
    return name


def _write_new(path: Path, data: bytes) -> None:
    """Write a new file (mode 0666 less the umask) and flush it to the disk."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0),
                 0o666)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - not every system opens folders
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2); False where the system cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def replace_folder(new: str | Path, target: str | Path, *, exchange: bool = True
                   ) -> Path | None:
    """Put the folder ``new`` at ``target`` (same file system) in one step.

    With ``exchange`` (and on Linux) ``renameat2(RENAME_EXCHANGE)`` swaps the two atomically;
    otherwise ``target`` is renamed aside and ``new`` renamed into its place (call this with
    SIGINT and SIGTERM blocked, :func:`prs3opt.interrupts.blocked`; on a failure of the second
    rename the first is undone).

    Returns
    -------
    Path or None
        Where the old folder now is (for the caller to remove), None when there was none.
    """
    staging, target = Path(new), Path(target)
    if not os.path.lexists(target):
        os.rename(staging, target)
        return None
    if exchange and _exchange(staging, target):
        return staging
    old = target.parent / f".{target.name}{_PREFIX}old-{secrets.token_hex(4)}"
    os.rename(target, old)
    try:
        os.rename(staging, target)
    except OSError:
        os.rename(old, target)
        raise
    return old


def _remove(path: Path | None) -> None:
    if path is not None:
        shutil.rmtree(path, ignore_errors=True)


class FolderWriter:
    """Write one output folder as a whole (see the module's description).

    Use as a context manager: files added inside the block go into a temporary sibling
    folder; leaving the block normally replaces the destination with it, leaving it by an
    exception (a signal included) removes it and leaves the destination unchanged.

    Parameters
    ----------
    out : str or Path
        The destination folder.
    command : str
        The command that writes it (recorded in the manifest).
    """

    def __init__(self, out: str | Path, *, command: str) -> None:
        self.given = Path(out)
        self.target = check_destination(out)
        self.command = command
        self.staging: Path | None = None
        self._files: list[str] = []
        self._folders: list[str] = []
        self._deferred: dict[str, bytes] = {}
        self.written: dict[str, Path] = {}

    def __enter__(self) -> FolderWriter:
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
            with blocked():
                self.staging = Path(tempfile.mkdtemp(prefix=f".{self.target.name}{_PREFIX}",
                                                     dir=self.target.parent))
                os.chmod(self.staging, 0o777 & ~current_umask())
        except OSError as exc:
            raise self._error(exc) from exc
        return self

    def _error(self, exc: OSError, name: str = "") -> OutputError:
        name = name or (Path(exc.filename).name if getattr(exc, "filename", None) else "")
        what = f" ({name})" if name else ""
        return OutputError(f"{_where(self.given)}: cannot be written: {exc.strerror}{what};"
                           " the folder is unchanged")

    def add(self, name: str, data: bytes) -> None:
        """Add a file (written now, or at the end for :data:`DEFERRED` names)."""
        _check_name(name)
        if name in self._files or name in self._folders or name in self._deferred:
            raise ValueError(f"{name} added twice")
        if name in DEFERRED:
            self._deferred[name] = bytes(data)
            return
        self._write(self._staging_dir() / name, data)
        self._files.append(name)
        self.written[name] = self.target / name

    def add_stream(self, name: str, write: Callable[[BinaryIO], None]) -> None:
        """Add a file written block by block: ``write(f)`` writes into ``f``, the new file
        opened (binary, buffered) in the temporary folder, which is flushed to the disk
        after it; for a table too large to render in memory. Not for :data:`DEFERRED`
        names. A failure (or a signal) inside ``write`` leaves the destination unchanged."""
        _check_name(name)
        if name in self._files or name in self._folders or name in self._deferred \
                or name in DEFERRED:
            raise ValueError(f"{name} added twice, or a deferred name")
        path = self._staging_dir() / name
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL
                         | getattr(os, "O_CLOEXEC", 0), 0o666)
            with os.fdopen(fd, "wb", buffering=1 << 20) as f:
                write(f)
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise self._error(exc, name) from exc
        self._files.append(name)
        self.written[name] = self.target / name

    def add_folder(self, name: str, files: Mapping[str, bytes], *, command: str = "") -> None:
        """Add a subfolder with its files, written whole (its own manifest, report.json
        last), as a batch writes each job's folder."""
        _check_name(name)
        if name in self._files or name in self._folders:
            raise ValueError(f"{name} added twice")
        sub = self._staging_dir() / name
        try:
            os.mkdir(sub, 0o777)
        except OSError as exc:
            raise self._error(exc) from exc
        self._folders.append(name)
        names = _ordered(files)
        for n in names:
            if n not in DEFERRED:
                self._write(sub / _check_name(n), files[n])
        self._write(sub / MANIFEST, _manifest_bytes(command or self.command,
                                                    list(files), []))
        for n in names:
            if n in DEFERRED:
                self._write(sub / n, files[n])
        self.written[name] = self.target / name

    def _staging_dir(self) -> Path:
        if self.staging is None:
            raise RuntimeError("FolderWriter used outside its with block")
        return self.staging

    def _write(self, path: Path, data: bytes) -> None:
        try:
            _write_new(path, data)
        except OSError as exc:
            raise self._error(exc, path.name) from exc

    def commit(self) -> dict[str, Path]:
        """Write the manifest and the deferred files, then replace the destination."""
        staging = self._staging_dir()
        names = self._files + list(self._deferred)
        self._write(staging / MANIFEST, _manifest_bytes(self.command, names, self._folders))
        for name, data in self._deferred.items():
            checkpoint("write")
            self._write(staging / name, data)
            self.written[name] = self.target / name
        _fsync_dir(staging)
        checkpoint("swap")
        with blocked():
            try:
                if os.path.lexists(self.target):
                    self._refuse_foreign()
                old = replace_folder(staging, self.target)
            except OSError as exc:
                raise self._error(exc) from exc
            self.staging = None
            _fsync_dir(self.target.parent)
            if old is not None and foreign_entries(old):  # a file of the user's arrived
                _remove(replace_folder(old, self.target))  # meanwhile: put it back
                raise OutputError(f"{_where(self.given)}: a file that prs3opt did not write"
                                  " appeared in it while writing; the folder is unchanged")
            _remove(old)
        return dict(self.written)

    def _refuse_foreign(self) -> None:
        foreign = foreign_entries(self.target)
        if foreign:
            raise OutputError(f"{_where(self.given)}: holds files prs3opt did not write"
                              f" ({', '.join(foreign[:10])}); the folder is unchanged")

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        try:
            if exc_type is None:
                self.commit()
        finally:
            if self.staging is not None:
                with blocked():
                    _remove(self.staging)
                    self.staging = None


def _ordered(files: Mapping[str, bytes]) -> list[str]:
    return [n for n in files if n not in DEFERRED] + [n for n in DEFERRED if n in files]


def _version() -> str:
    try:
        return metadata.version("prs3opt")
    except metadata.PackageNotFoundError:  # pragma: no cover - run from a source tree
        return "unknown"


def _manifest_bytes(command: str, files: list[str], folders: list[str]) -> bytes:
    return json_text({"written_by": f"prs3opt {_version()}", "command": command,
                      "files": sorted(files), "folders": sorted(folders)}).encode()


def write_folder(out: str | Path, files: Mapping[str, bytes], *, command: str
                 ) -> dict[str, Path]:
    """Replace the folder ``out`` with exactly these files, as a whole (module description).

    Parameters
    ----------
    out : str or Path
        The destination folder (created, with its parents, if missing).
    files : mapping of str to bytes
        File name -> content; ``report.json`` is written last.
    command : str
        The command that writes the folder (recorded in the manifest).

    Returns
    -------
    dict of str to Path
        The files written, by name, at their final place.

    Raises
    ------
    OutputError
        See :func:`check_destination`; or the disk refused a write (full, read-only): the
        destination is then unchanged.
    """
    with FolderWriter(out, command=command) as w:
        for name in _ordered(files):
            w.add(name, files[name])
    return w.written


# ====================================================================== single files
def write_file(path: str | Path, data: bytes) -> Path:
    """Write one file atomically (a temporary sibling, then ``os.replace``), with the
    caller's umask; missing folders are created.

    Raises
    ------
    OSError
        When the file cannot be written (the old file, if any, is then unchanged).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    with blocked():
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}{_PREFIX}", dir=target.parent)
    try:
        try:
            os.fchmod(fd, 0o666 & ~current_umask())
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, target)
    except BaseException:
        with blocked():
            Path(tmp).unlink(missing_ok=True)
        raise
    return target


def write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 text atomically (:func:`write_file`)."""
    return write_file(path, text.encode("utf-8"))


def write_csv(path: str | Path, header: Sequence[str], data: np.ndarray) -> Path:
    """Write a CSV (:func:`csv_text`) atomically."""
    try:
        text = csv_text(header, data)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return write_text(path, text)


def write_json(path: str | Path, obj: Any) -> Path:
    """Write strict JSON (:func:`json_text`) atomically."""
    return write_text(path, json_text(obj))


def save_figure(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """Save a matplotlib figure atomically (format from the suffix) and close it."""
    import matplotlib.pyplot as plt

    target = Path(path)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=target.suffix.lstrip(".") or "png", **kwargs)
    finally:
        plt.close(fig)
    return write_file(target, buf.getvalue())
