#!/usr/bin/env python3
"""Compare prs3opt's outputs at two git revisions: behaviour unchanged, shown.

Each revision is checked out in a temporary clone and run with the given Python (default: the
one running this script, whose environment has prs3opt's dependencies) and ``PYTHONPATH`` set
to the clone, so that the clone's package is the one imported (checked before the runs). Both
run ``make run``'s plan (``prs3opt plan configs/exercises/circumduction.yaml``) and the
default session (``prs3opt session configs/sessions/default.yaml --no-pdf``), each with a
fresh compiled-library cache of its own (``--shared-cache``: the user's cache for both).

Every output file is compared: bytes first; where they differ, CSV and JSON numbers within
``--tolerance`` (|a - b| <= tol max(1, |a|, |b|)) with every other value equal, JSON keys
that hold wall times left out (:data:`TIMING_KEYS`); PNG figures pixel by pixel; the HTML
report with its embedded figures compared as images and the rest as text (its "Generated"
time stamp left out). The file sets must
be the same. Exit status 0 when every file matches, 1 otherwise.

Usage::

    .venv/bin/python scripts/compare_outputs.py 3d02fdb HEAD
"""

from __future__ import annotations

import argparse
import base64
import csv
import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The runs: name and the command line after ``prs3opt`` (``--out`` is added).
RUNS = {
    "plan": ["plan", "configs/exercises/circumduction.yaml"],
    "session": ["session", "configs/sessions/default.yaml", "--no-pdf"],
}
#: JSON keys whose values are wall times (left out of the comparison). The outputs hold no
#: absolute path (both runs write to ``--out`` folders of the same shape; the paths they
#: name are the configs', relative to the clone), so paths are compared as they are.
TIMING_KEYS = frozenset({"solve_time", "build_time", "planning_time_s", "timings_s",
                         "t_wall_total", "wall_time"})
CLI = "import sys; from prs3opt.cli import main; sys.exit(main(sys.argv[1:]))"


def _git(*args: str, cwd: Path | None = None) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                          text=True).stdout.strip()


def checkout(repo: Path, rev: str, where: Path) -> str:
    """A clone of ``repo`` at ``rev`` in ``where``; returns the commit's hash."""
    sha = _git("rev-parse", "--verify", f"{rev}^{{commit}}", cwd=repo)
    _git("clone", "--quiet", "--shared", "--no-checkout", str(repo), str(where))
    _git("checkout", "--quiet", "--detach", sha, cwd=where)
    return sha


def run(python: str, clone: Path, out: Path, cache: Path | None) -> dict[str, float]:
    """Run every command of :data:`RUNS` in ``clone``, outputs under ``out``; wall times, s."""
    env = dict(os.environ, PYTHONPATH=str(clone), MPLBACKEND="Agg")
    if cache is not None:
        env["PRS3OPT_CACHE"] = str(cache)
    where = subprocess.run([python, "-c", "import prs3opt; print(prs3opt.__file__)"], env=env,
                           cwd=clone, check=True, capture_output=True, text=True).stdout.strip()
    if not Path(where).resolve().is_relative_to(clone.resolve()):
        raise SystemExit(f"the clone's prs3opt is not the one imported: {where}")
    times = {}
    for name, args in RUNS.items():
        start = time.perf_counter()
        res = subprocess.run([python, "-c", CLI, *args, "--out", str(out / name)], env=env,
                             cwd=clone, capture_output=True, text=True)
        times[name] = time.perf_counter() - start
        if res.returncode != 0:
            raise SystemExit(f"{clone.name}: prs3opt {' '.join(args)} exited {res.returncode}:"
                             f"\n{res.stderr}")
    return times


def _close(a: float, b: float, tol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def compare_csv(a: bytes, b: bytes, tol: float) -> tuple[bool, str]:
    """Same header and shape, every number within ``tol``, every other cell equal."""
    ra, rb = (list(csv.reader(io.StringIO(x.decode()))) for x in (a, b))
    if len(ra) != len(rb) or (ra and ra[0] != rb[0]):
        return False, f"shape or header differ ({len(ra)} against {len(rb)} rows)"
    worst = 0.0
    for i, (xa, xb) in enumerate(zip(ra, rb, strict=True)):
        if len(xa) != len(xb):
            return False, f"row {i}: {len(xa)} against {len(xb)} cells"
        for j, (ca, cb) in enumerate(zip(xa, xb, strict=True)):
            na, nb = _number(ca), _number(cb)
            if na is None or nb is None:
                if ca != cb:
                    return False, f"row {i}, column {j}: {ca!r} against {cb!r}"
            elif not _close(na, nb, tol):
                return False, f"row {i}, column {j}: {na!r} against {nb!r}"
            elif na != nb:
                worst = max(worst, abs(na - nb) / max(1.0, abs(na), abs(nb)))
    return True, f"numbers within {worst:.3g} (relative)"


def _walk(a, b, tol: float, key: str, where: str) -> tuple[bool, str, float]:
    if key in TIMING_KEYS:
        return True, "", 0.0
    if isinstance(a, dict) and isinstance(b, dict):
        keep = {k for k in a.keys() | b.keys() if k not in TIMING_KEYS}
        if {k for k in a if k in keep} != {k for k in b if k in keep}:
            return False, f"{where}: keys {sorted(a.keys() ^ b.keys())} differ", 0.0
        worst = 0.0
        for k in sorted(keep):
            ok, why, w = _walk(a[k], b[k], tol, k, f"{where}.{k}")
            if not ok:
                return ok, why, w
            worst = max(worst, w)
        return True, "", worst
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return False, f"{where}: {len(a)} against {len(b)} items", 0.0
        worst = 0.0
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            ok, why, w = _walk(x, y, tol, key, f"{where}[{i}]")
            if not ok:
                return ok, why, w
            worst = max(worst, w)
        return True, "", worst
    numeric = (int, float)
    if (isinstance(a, numeric) and isinstance(b, numeric) and not isinstance(a, bool)
            and not isinstance(b, bool)):
        if not _close(float(a), float(b), tol):
            return False, f"{where}: {a!r} against {b!r}", 0.0
        return True, "", abs(a - b) / max(1.0, abs(a), abs(b)) if a != b else 0.0
    if a != b:
        return False, f"{where}: {a!r} against {b!r}", 0.0
    return True, "", 0.0


def compare_json(a: bytes, b: bytes, tol: float) -> tuple[bool, str]:
    """The same structure, numbers within ``tol``, wall times left out."""
    ok, why, worst = _walk(json.loads(a), json.loads(b), tol, "", "$")
    return ok, why or f"numbers within {worst:.3g} (relative), wall times left out"


def _pixels(data: bytes):
    import matplotlib.image as mpimg

    return mpimg.imread(io.BytesIO(data), format="png")


def compare_png(a: bytes, b: bytes) -> tuple[bool, str]:
    """The same pixels (metadata may differ)."""
    import numpy as np

    pa, pb = _pixels(a), _pixels(b)
    if pa.shape != pb.shape:
        return False, f"image sizes {pa.shape} against {pb.shape}"
    diff = int(np.count_nonzero(np.any(pa != pb, axis=-1)))
    return diff == 0, "same pixels" if diff == 0 else f"{diff} pixels differ"


_IMG = re.compile(rb"data:image/png;base64,([A-Za-z0-9+/=]+)")
#: The report's "Generated YYYY-MM-DD HH:MM" stamp (wall-clock time, left out).
_STAMP = re.compile(rb"\d{4}-\d{2}-\d{2} \d{2}:\d{2}")


def compare_html(a: bytes, b: bytes, tol: float) -> tuple[bool, str]:
    """The text with embedded figures and time stamps taken out equal, and the figures'
    pixels equal."""
    ia, ib = _IMG.findall(a), _IMG.findall(b)
    if len(ia) != len(ib):
        return False, f"{len(ia)} against {len(ib)} embedded figures"
    for k, (x, y) in enumerate(zip(ia, ib, strict=True)):
        ok, why = compare_png(base64.b64decode(x), base64.b64decode(y))
        if not ok:
            return False, f"embedded figure {k}: {why}"
    ta, tb = (_STAMP.sub(b"<stamp>", _IMG.sub(b"<png>", x)) for x in (a, b))
    if ta != tb:
        return False, "the text differs"
    return True, (f"text identical but for the time stamp, {len(ia)} embedded figures with"
                  " the same pixels")


def compare_file(a: Path, b: Path, tol: float) -> tuple[bool, str]:
    """Whether two outputs agree, and how."""
    da, db = a.read_bytes(), b.read_bytes()
    if da == db:
        return True, "identical bytes"
    suffix = a.suffix.lower()
    if suffix == ".csv":
        return compare_csv(da, db, tol)
    if suffix == ".json":
        return compare_json(da, db, tol)
    if suffix == ".png":
        return compare_png(da, db)
    if suffix == ".html":
        return compare_html(da, db, tol)
    return False, "bytes differ"


def compare_trees(a: Path, b: Path, tol: float) -> list[tuple[str, bool, str]]:
    """(file, agrees, how) for every file in either tree."""
    fa = {p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file()}
    fb = {p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file()}
    out = []
    for rel in sorted(fa | fb):
        if rel not in fa or rel not in fb:
            out.append((rel, False, f"only at {'the first' if rel in fa else 'the second'}"))
            continue
        out.append((rel, *compare_file(a / rel, b / rel, tol)))
    return out


def main(argv: list[str] | None = None) -> int:
    """Run both revisions and compare; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("first", help="a git revision (e.g. 3d02fdb)")
    parser.add_argument("second", help="another git revision (e.g. HEAD)")
    parser.add_argument("--repo", type=Path, default=Path(__file__).resolve().parents[1],
                        help="the repository (default: this script's)")
    parser.add_argument("--python", default=sys.executable,
                        help="the Python with prs3opt's dependencies (default: this one)")
    parser.add_argument("--tolerance", type=float, default=1e-12,
                        help="relative tolerance of numbers that are not byte-identical")
    parser.add_argument("--shared-cache", action="store_true",
                        help="use the user's compiled-library cache for both revisions")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = parser.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="prs3opt-compare-"))
    try:
        outs = []
        for tag, rev in (("a", args.first), ("b", args.second)):
            clone = tmp / tag
            sha = checkout(args.repo.resolve(), rev, clone)
            cache = None if args.shared_cache else tmp / f"cache-{tag}"
            times = run(args.python, clone, tmp / f"out-{tag}", cache)
            print(f"{rev} = {sha[:10]}: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()))
            outs.append(tmp / f"out-{tag}")
        rows = compare_trees(*outs, args.tolerance)
        width = max(len(r[0]) for r in rows)
        for rel, ok, how in rows:
            print(f"{rel:<{width}}  {'same' if ok else 'DIFFERENT'}  {how}")
        bad = [r for r in rows if not r[1]]
        print(f"{len(rows)} files, {len(rows) - len(bad)} agree, {len(bad)} differ")
        return 1 if bad else 0
    finally:
        if args.keep:
            print(f"kept: {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
