"""The compiled path: the symbolic model's Functions as C, compiled once and cached on disk.

:func:`compiled_functions` generates the C code of the model's Functions with CasADi, adds a
small batch driver that loops over samples (:class:`BatchFunction`), compiles it with the
system C compiler (:func:`find_compiler`) into :func:`cache_dir` under a name keyed by a hash
of the generated code, prs3opt's version and CasADi's version, and loads it on later runs.

A cached library is never trusted blindly (:func:`trusted_library`). Each is written with a
sidecar manifest (``<library>.json``: the SHA-256 of the library's bytes, the hash of the
code it was generated from, CasADi's and prs3opt's versions and the robot model's key). On
load the manifest must exist, match what this run would build, and the library's bytes must
hash to the manifest's value; once loaded, every Function of the library is evaluated at a
few random points against CasADi's virtual machine (the same symbolic expressions, not
compiled). A library that fails any of this (corrupt, truncated, another robot's copied
under this name, stale) is deleted and rebuilt, with one line on stdout (``rebuilt cached
library NAME: reason``) and a record in report.json's ``cache`` (:func:`cache_records`); a
library that cannot be built or still fails is not used (the virtual machine is).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import itertools
import json
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import casadi as ca
import numpy as np

from prs3opt.model.symbolic import VERSION

try:
    import fcntl
except ImportError:  # not POSIX: the cache is checked without a lock
    fcntl = None  # type: ignore[assignment]

if TYPE_CHECKING:
    from prs3opt.model.symbolic import SymbolicModel

__all__ = ["COMPILED", "BatchFunction", "cache_dir", "compiled_functions", "find_compiler",
           "trusted_library", "library_identity", "self_test", "cache_records",
           "clear_cache_records", "manifest_path", "exclusive", "SELF_TEST_POINTS",
           "SELF_TEST_TOLERANCE"]

#: Names of the Functions that the compiled path provides.
COMPILED = ("kinematics", "derivatives", "inverse_dynamics", "forward_dynamics", "mass_matrix")

#: Random points at which each loaded library's Functions are compared with the VM's.
SELF_TEST_POINTS = 4
#: The largest difference allowed there, relative to max(1, |VM value|).
SELF_TEST_TOLERANCE = 1e-9

T = TypeVar("T")

#: What happened to each library this process used, by file name (first use wins).
_RECORDS: dict[str, dict[str, str]] = {}
#: The libraries this process trusts, by path (loaded and tested once per process).
_TRUSTED: dict[tuple[str, str], Any] = {}
_FRESH = itertools.count()
#: Library paths this process has loaded (the loader would hand back the old one).
_OPENED: set[str] = set()


def cache_dir() -> Path:
    """The folder of compiled models: ``$PRS3OPT_CACHE`` or ``~/.cache/prs3opt``."""
    env = os.environ.get("PRS3OPT_CACHE")
    base = Path(env) if env else Path.home() / ".cache" / "prs3opt"
    return base


def find_compiler() -> str | None:
    """The system C compiler (``$CC``, then cc, gcc, clang), or None when there is none."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def cache_records() -> list[dict[str, str]]:
    """report.json's ``cache``: every compiled library this process used, as
    ``{name, status, reason}`` with status ``hit`` (trusted and loaded), ``built`` (not in
    the cache) or ``rebuilt`` (in the cache but not trusted: the reason says why), or
    ``failed`` (could not be built or still fails its self-test: not used)."""
    return [dict(r) for r in _RECORDS.values()]


def clear_cache_records() -> None:
    """Forget the records and the trusted libraries of this process (for tests)."""
    _RECORDS.clear()
    _TRUSTED.clear()


def manifest_path(library: Path) -> Path:
    """The manifest beside a library: ``<library>.json``."""
    return library.with_name(library.name + ".json")


def library_identity(source: str, robot: str) -> dict[str, str]:
    """What a library must have been built from: the hash of its generated code (``source``),
    the robot model's key (``robot``), CasADi's and prs3opt's versions and the manifest's
    format."""
    return {"format": "1", "source": source, "robot": robot, "casadi": ca.__version__,
            "prs3opt": VERSION}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _distrust(library: Path, identity: Mapping[str, str]) -> str | None:
    """Why a cached library must not be trusted, or None when its manifest vouches for it."""
    manifest = manifest_path(library)
    if not library.is_file():
        return "not in the cache" if not manifest.exists() else "its manifest has no library"
    try:
        data = json.loads(manifest.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return "no manifest beside it"
    except (OSError, UnicodeDecodeError, ValueError):
        return "its manifest cannot be read"
    if not isinstance(data, dict):
        return "its manifest cannot be read"
    if data.get("robot") != identity["robot"]:
        return (f"built for another robot model (key {data.get('robot')!r}, this robot's"
                f" {identity['robot']!r})")
    for key in ("format", "casadi", "prs3opt"):
        if data.get(key) != identity[key]:
            return f"stale: built with {key} {data.get(key)!r}, this run has {identity[key]!r}"
    if data.get("source") != identity["source"]:
        return "stale: built from other generated code (hash mismatch)"
    size = library.stat().st_size
    if isinstance(data.get("size"), int) and size < data["size"]:
        return f"truncated: {size} bytes, its manifest says {data['size']}"
    if _sha256(library) != data.get("sha256"):
        return "corrupt or replaced: its content hash does not match its manifest"
    return None


def _record(name: str, status: str, reason: str) -> None:
    _RECORDS.setdefault(name, {"name": name, "status": status, "reason": reason})


def _write_manifest(library: Path, identity: Mapping[str, str]) -> None:
    data = {**identity, "sha256": _sha256(library), "size": library.stat().st_size}
    manifest = manifest_path(library)
    tmp = manifest.with_name(f".{manifest.name}.{os.getpid()}.{next(_FRESH)}.tmp")
    with open(tmp, "x", encoding="utf-8") as f:  # the caller's umask, as the library's
        json.dump(data, f, indent=1, sort_keys=True)
    os.replace(tmp, manifest)


def _remove(library: Path) -> None:
    for p in (manifest_path(library), library):
        try:
            p.unlink()
        except FileNotFoundError:
            pass


def _fresh_copy(library: Path) -> Path:
    """A copy of a library under a new name: the dynamic loader keeps a library it loaded
    once by its path, so a rebuilt one is loaded through a name it has not seen."""
    copy = library.with_name(f".{library.stem}.{os.getpid()}.{next(_FRESH)}.so")
    shutil.copyfile(library, copy)
    return copy


def trusted_library(library: Path, identity: Mapping[str, str], build: Callable[[Path], bool],
                    load: Callable[[Path], T], test: Callable[[T], str | None]) -> T | None:
    """A cached library loaded only when it can be trusted; rebuilt when it cannot.

    Parameters
    ----------
    library : Path
        The library's place in the cache.
    identity : mapping
        What it must have been built from (:func:`library_identity`), checked against its
        manifest (:func:`manifest_path`), with the SHA-256 of its bytes.
    build : callable
        ``build(target) -> bool`` compiles the library into ``target`` (False: it could not).
    load : callable
        ``load(path)`` loads a library file.
    test : callable
        ``test(loaded) -> reason or None``: the self-test against the virtual machine.

    Returns
    -------
    The loaded library, or None when it cannot be built or fails its self-test when new.
    """
    memo = (str(library), identity["source"])
    if memo in _TRUSTED:
        return _TRUSTED[memo]
    with exclusive(library):
        return _trusted(library, identity, build, load, test, memo)


@contextlib.contextmanager
def exclusive(library: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``<library>.lock`` (beside it) while the library is checked
    and, if need be, rebuilt: another process could otherwise find the new library before
    its manifest and remove it. Without a lock (no fcntl, an unwritable folder) the check
    runs unlocked, as before."""
    fd = None
    try:
        library.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(library.parent / f"{library.name}.lock", os.O_CREAT | os.O_RDWR, 0o644)
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX)
    except OSError:
        if fd is not None:
            os.close(fd)
        fd = None
    try:
        yield
    finally:
        if fd is not None:
            os.close(fd)  # closing releases the lock


def _trusted(library: Path, identity: Mapping[str, str], build: Callable[[Path], bool],
             load: Callable[[Path], T], test: Callable[[T], str | None],
             memo: tuple[str, str]) -> T | None:
    """:func:`trusted_library`'s check and rebuild (under its lock)."""
    name = library.name
    try:
        existed = library.exists() or manifest_path(library).exists()
        reason = _distrust(library, identity)
    except OSError as exc:
        existed, reason = True, f"cannot be read ({exc.strerror or exc})"
    if reason is None:
        path = library
        try:
            path = _fresh_copy(library) if str(library) in _OPENED else library
            _OPENED.add(str(path))
            obj = load(path)
        except (OSError, RuntimeError) as exc:
            reason = f"cannot be loaded ({str(exc).splitlines()[0] if str(exc) else exc!r})"
        else:
            reason = test(obj)
            if reason is None:
                _record(name, "hit", "")
                _TRUSTED[memo] = obj
                return obj
        finally:
            if path != library:
                path.unlink(missing_ok=True)
    path = library
    try:
        _remove(library)
        library.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
            target = Path(tmp) / name
            if not build(target):
                return _failed(name, existed, reason, "the compiler failed")
            os.replace(target, library)
        _write_manifest(library, identity)
        path = _fresh_copy(library) if str(library) in _OPENED else library
        _OPENED.add(str(path))
        obj = load(path)
        bad = test(obj)
    except (OSError, RuntimeError) as exc:
        bad = f"the new library cannot be written or loaded ({exc})"
    finally:
        if path != library:
            path.unlink(missing_ok=True)
    if bad is not None:
        return _failed(name, existed, reason, bad)
    if existed:
        print(f"rebuilt cached library {name}: {reason}", flush=True)
    _record(name, "rebuilt" if existed else "built", reason if existed else "")
    _TRUSTED[memo] = obj
    return obj


def _failed(name: str, existed: bool, reason: str, what: str) -> None:
    """Record (and, for a library that was in the cache, say) that a library is not used."""
    why = f"{reason}; rebuilding it failed: {what}" if existed else what
    if existed:
        print(f"cached library {name} not used: {why}; the virtual machine is used",
              flush=True)
    _record(name, "failed", f"{why}; the virtual machine is used")


def _random_inputs(fun: ca.Function, rng: np.random.Generator) -> list[np.ndarray]:
    """Inputs near the robot's home pose: small poses and rates, moderate loads."""
    out = []
    for i in range(fun.n_in()):
        n = fun.nnz_in(i)
        out.append(rng.uniform(-0.05, 0.05, size=(SELF_TEST_POINTS, n)) if i == 0
                   else rng.normal(size=(SELF_TEST_POINTS, n)))
    return out


def self_test(candidates: Mapping[str, Callable[..., Any]], reference: Mapping[str, ca.Function],
              seed: int = 20261224) -> str | None:
    """Compare loaded Functions with the virtual machine's at random points.

    Parameters
    ----------
    candidates : mapping
        By name, a loaded Function: called with one (N, n_i) array per input, it returns
        one (N, m_j) array per output (:class:`BatchFunction`), or a ``casadi.Function``
        (an external, called point by point).
    reference : mapping
        By name, the symbolic ``casadi.Function`` the library was generated from.

    Returns
    -------
    str or None
        Why the library fails (the Function, the largest difference), or None.
    """
    rng = np.random.default_rng(seed)
    for name, ref in reference.items():
        fun = candidates.get(name)
        if fun is None:
            return f"it has no function {name}"
        args = _random_inputs(ref, rng)
        want = [np.asarray(w, dtype=float) for w in _vm(ref, args)]
        with np.errstate(all="ignore"):
            got = (_vm(fun, args) if isinstance(fun, ca.Function) else fun(*args))
        for g, w in zip(got, want, strict=True):
            g = np.asarray(g, dtype=float).reshape(w.shape)
            same_nan = np.array_equal(np.isnan(g), np.isnan(w))
            err = np.abs(np.where(np.isnan(w), 0.0, g - w)) / np.maximum(1.0, np.abs(w))
            worst = float(np.nanmax(err)) if err.size else 0.0
            if not same_nan or not worst <= SELF_TEST_TOLERANCE:
                return (f"its {name} differs from the virtual machine's by {worst:.3g}"
                        " (relative) at random points")
    return None


def _vm(fun: ca.Function, args: list[np.ndarray]) -> list[np.ndarray]:
    """A Function evaluated at N points on CasADi's virtual machine, (N, m_j) per output."""
    n = args[0].shape[0]
    out = fun.map(n)(*[a.T for a in args])
    out = out if isinstance(out, tuple | list) else [out]
    return [np.asarray(o, dtype=float).T.reshape(n, -1) for o in out]


_DRIVER = r"""
#include <stdlib.h>
typedef int (*prs3_fun)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
typedef int (*prs3_work)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
static int prs3_batch(prs3_fun f, prs3_work wk, int n_in, int n_out, long n,
                      const double** in, const long* in_stride,
                      double** out, const long* out_stride) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, k;
  int i, flag = 0;
  wk(&sz_arg, &sz_res, &sz_iw, &sz_w);
  const casadi_real** arg = malloc(sizeof(casadi_real*) * (sz_arg > n_in ? sz_arg : n_in));
  casadi_real** res = malloc(sizeof(casadi_real*) * (sz_res > n_out ? sz_res : n_out));
  casadi_int* iw = malloc(sizeof(casadi_int) * (sz_iw > 0 ? sz_iw : 1));
  casadi_real* w = malloc(sizeof(casadi_real) * (sz_w > 0 ? sz_w : 1));
  for (k = 0; k < n && !flag; ++k) {
    for (i = 0; i < n_in; ++i) arg[i] = in[i] + k * in_stride[i];
    for (i = 0; i < n_out; ++i) res[i] = out[i] + k * out_stride[i];
    flag = f(arg, res, iw, w, 0);
  }
  free(arg); free(res); free(iw); free(w);
  return flag;
}
"""

_WRAPPER = r"""
CASADI_SYMBOL_EXPORT int prs3_batch_{name}(long n, const double** in, const long* in_stride,
                                           double** out, const long* out_stride) {{
  return prs3_batch({name}, {name}_work, {n_in}, {n_out}, n, in, in_stride, out, out_stride);
}}
"""


class BatchFunction:
    """A compiled Function evaluated over many samples by a C loop (zero-copy, ctypes).

    Call it with one array per input, each of shape (N, n_i) or (n_i,) (broadcast to all
    samples); it returns one array of shape (N, m_j) per output.
    """

    def __init__(self, lib: ctypes.CDLL, fun: ca.Function) -> None:
        self.name = fun.name()
        self.n_in, self.n_out = fun.n_in(), fun.n_out()
        self.size_in = [fun.nnz_in(i) for i in range(self.n_in)]
        self.size_out = [fun.nnz_out(i) for i in range(self.n_out)]
        self._c = getattr(lib, f"prs3_batch_{self.name}")
        self._c.restype = ctypes.c_int

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        arrays = [np.ascontiguousarray(a, dtype=float) for a in args]
        if len(arrays) != self.n_in:
            raise ValueError(f"{self.name}: {len(arrays)} inputs given, {self.n_in} expected")
        rows = [a.shape[0] if a.ndim == 2 else 1 for a in arrays]
        n = max(rows)
        strides = []
        for arr, size, k in zip(arrays, self.size_in, rows, strict=True):
            if arr.size != size * k or k not in (1, n):
                raise ValueError(
                    f"{self.name}: input of shape {arr.shape}, expected ({n}, {size}) or ({size},)"
                )
            strides.append(0 if k == 1 else size)
        outs = [np.empty((n, m)) for m in self.size_out]
        dp = ctypes.POINTER(ctypes.c_double)
        in_ptrs = (dp * self.n_in)(*[a.ctypes.data_as(dp) for a in arrays])
        out_ptrs = (dp * self.n_out)(*[o.ctypes.data_as(dp) for o in outs])
        in_str = (ctypes.c_long * self.n_in)(*strides)
        out_str = (ctypes.c_long * self.n_out)(*self.size_out)
        flag = self._c(ctypes.c_long(n), in_ptrs, in_str, out_ptrs, out_str)
        if flag:
            raise RuntimeError(f"compiled {self.name} failed with status {flag}")
        return outs


def _load_compiled(library: Path, funs: tuple[ca.Function, ...]) -> dict[str, BatchFunction]:
    lib = ctypes.CDLL(str(library))
    try:
        return {f.name(): BatchFunction(lib, f) for f in funs}
    except AttributeError as exc:  # a symbol missing: another library under this name
        raise RuntimeError(f"a symbol is missing: {exc}") from None


_DIGESTS: dict[tuple[int, ...], tuple[tuple[ca.Function, ...], str]] = {}


def _code_digest(funs: tuple[ca.Function, ...]) -> str:
    """A hash of the Functions' serialised code, the driver and the versions (hex, full).

    The library's name covers the generated code itself, not only the config, so that a
    change of the model's code can never load a stale library from the cache.
    """
    ident = tuple(id(f) for f in funs)
    if ident not in _DIGESTS:
        h = hashlib.sha256(f"{VERSION}|{ca.__version__}|{_DRIVER}|{_WRAPPER}".encode())
        for f in funs:
            h.update(f.serialize().encode())
        _DIGESTS[ident] = (funs, h.hexdigest())  # keeps funs alive: ids stay unique
    return _DIGESTS[ident][1]


def _build_model_library(funs: tuple[ca.Function, ...], target: Path) -> bool:
    cc = find_compiler()
    if cc is None:
        return False
    name = target.stem
    folder = target.parent
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in funs:
        gen.add(f)
    gen.generate(str(folder) + os.sep)
    source = folder / f"{name}.c"
    extra = _DRIVER + "".join(
        _WRAPPER.format(name=f.name(), n_in=f.n_in(), n_out=f.n_out()) for f in funs
    )
    source.write_text(source.read_text() + extra)
    cmd = [cc, "-O2", "-shared", "-fPIC", "-o", str(target), str(source), "-lm"]
    result = subprocess.run(cmd, capture_output=True, text=True, check=False)
    return result.returncode == 0


def compiled_functions(
    model: SymbolicModel, *, rebuild: bool = False
) -> dict[str, BatchFunction] | None:
    """The model's Functions compiled to a shared library, or None without a C compiler.

    The C code is generated by CasADi, together with a small batch driver that loops over
    samples, compiled once into :func:`cache_dir` under a name keyed by the hash of the
    model, prs3opt's version and CasADi's version, then loaded from there, only when its
    manifest and its self-test vouch for it (:func:`trusted_library`).

    Parameters
    ----------
    model : SymbolicModel
        The robot's symbolic model.
    rebuild : bool
        Build the library again whatever the cache holds.

    Returns
    -------
    dict of str to BatchFunction, or None
        The compiled Functions (same inputs and outputs as the virtual machine's), or None
        when no C compiler is available or compilation fails.
    """
    if find_compiler() is None:
        return None
    funs = tuple(model.functions[name] for name in COMPILED)
    digest = _code_digest(funs)
    library = cache_dir() / f"prs3opt_{digest[:16]}.so"
    identity = library_identity(digest, model.key)
    if rebuild:
        _remove(library)
        _TRUSTED.pop((str(library), digest), None)
    reference = {f.name(): f for f in funs}
    return trusted_library(
        library, identity, lambda target: _build_model_library(funs, target),
        lambda path: _load_compiled(path, funs),
        lambda loaded: self_test(loaded, reference))
