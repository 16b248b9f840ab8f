"""The compiled path: the symbolic model's Functions as C, compiled once and cached on disk.

:func:`compiled_functions` generates the C code of the model's Functions with CasADi, adds a
small batch driver that loops over samples (:class:`BatchFunction`), compiles it with the
system C compiler (:func:`find_compiler`) into :func:`cache_dir` under a name keyed by a hash
of the generated code, prs3opt's version and CasADi's version, and loads it on later runs.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from prs3opt.model.symbolic import VERSION

if TYPE_CHECKING:
    from prs3opt.model.symbolic import SymbolicModel

__all__ = ["COMPILED", "BatchFunction", "cache_dir", "compiled_functions", "find_compiler"]

#: Names of the Functions that the compiled path provides.
COMPILED = ("kinematics", "derivatives", "inverse_dynamics", "forward_dynamics", "mass_matrix")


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


@functools.lru_cache(maxsize=16)
def _load_compiled(
    key: str, library: str, funs: tuple[ca.Function, ...]
) -> dict[str, BatchFunction]:
    lib = ctypes.CDLL(library)
    return {f.name(): BatchFunction(lib, f) for f in funs}


_DIGESTS: dict[tuple[int, ...], tuple[tuple[ca.Function, ...], str]] = {}


def _code_digest(funs: tuple[ca.Function, ...]) -> str:
    """A hash of the Functions' serialised code, the driver and the versions.

    The library's name covers the generated code itself, not only the config, so that a
    change of the model's code can never load a stale library from the cache.
    """
    ident = tuple(id(f) for f in funs)
    if ident not in _DIGESTS:
        h = hashlib.sha256(f"{VERSION}|{ca.__version__}|{_DRIVER}|{_WRAPPER}".encode())
        for f in funs:
            h.update(f.serialize().encode())
        _DIGESTS[ident] = (funs, h.hexdigest()[:16])  # keeps funs alive: ids stay unique
    return _DIGESTS[ident][1]


def compiled_functions(
    model: SymbolicModel, *, rebuild: bool = False
) -> dict[str, BatchFunction] | None:
    """The model's Functions compiled to a shared library, or None without a C compiler.

    The C code is generated by CasADi, together with a small batch driver that loops over
    samples, compiled once into :func:`cache_dir` under a name keyed by the hash of the
    model, prs3opt's version and CasADi's version, then loaded from there.

    Returns
    -------
    dict of str to BatchFunction, or None
        The compiled Functions (same inputs and outputs as the virtual machine's), or None
        when no C compiler is available or compilation fails.
    """
    funs = tuple(model.functions[name] for name in COMPILED)
    folder = cache_dir()
    library = folder / f"prs3opt_{_code_digest(funs)}.so"
    if library.is_file() and not rebuild:
        return _load_compiled(library.stem, str(library), funs)
    cc = find_compiler()
    if cc is None:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        name = library.stem
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for f in funs:
            gen.add(f)
        gen.generate(tmp + os.sep)
        source = Path(tmp) / f"{name}.c"
        extra = _DRIVER + "".join(
            _WRAPPER.format(name=f.name(), n_in=f.n_in(), n_out=f.n_out()) for f in funs
        )
        source.write_text(source.read_text() + extra)
        target = Path(tmp) / library.name
        cmd = [cc, "-O2", "-shared", "-fPIC", "-o", str(target), str(source), "-lm"]
        result = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if result.returncode != 0:
            return None
        os.replace(target, library)
    _load_compiled.cache_clear()
    return _load_compiled(library.stem, str(library), funs)
