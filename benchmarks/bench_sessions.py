"""Benchmark: long sessions, at the cost of their distinct content (issue 15).

Cases, each planned and written (``prs3opt session`` without the PDF) in a fresh process so
that its peak memory is its own:

* ``default``: configs/sessions/default.yaml as shipped (about 70 s of motion);
* ``mid``: the same items at 40/30/20 repetitions (about 10 min);
* ``long``: the same items at 100/100/50 repetitions (about 29 min);
* ``sine1000``: one item, a 2 s sine of 0.2 rad in beta (faded in and out over 0.5 s, so
  that it starts and ends at rest), 1000 repetitions back to back (about 39 min: shaped,
  slower where a limit needs it).

For each: wall time (planning + writing), the phases' times, peak resident memory of the
process (``resource.getrusage(RUSAGE_SELF).ru_maxrss``) and the size of the output folder.

Run: ``MPLBACKEND=Agg .venv/bin/python benchmarks/bench_sessions.py [--format csv|parquet]
[--cases default,mid,long,sine1000] [--timeout 900]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
LONG_REPETITIONS = {"mid": (40, 30, 20), "long": (100, 100, 50)}


def session_dict(case: str) -> dict:
    """The session of a case, as the mapping of a session file."""
    base = yaml.safe_load((ROOT / "configs/sessions/default.yaml").read_text())
    if case == "default":
        return base
    if case in LONG_REPETITIONS:
        items = [{**it, "repetitions": n} for it, n in zip(base["items"],
                                                            LONG_REPETITIONS[case], strict=True)]
        return {**base, "name": case, "items": items}
    if case == "sine1000":
        sine = {"name": "sine2s", "robot": "paper", "mode": "shaped",
                "reference": {"type": "sine", "amplitude": [0.0, 0.0, 0.2], "period": 2.0,
                              "cycles": 1, "fade": 0.5}}
        return {**base, "name": "sine1000", "warmup_percent": [],
                "items": [{"exercise": sine, "repetitions": 1000, "rest_between_s": 0.0}]}
    raise SystemExit(f"unknown case {case!r}")


def run_case(case: str, fmt: str, out: Path) -> dict:
    """Plan and write one case in this process; its figures."""
    import resource

    from prs3opt.outputs import write_session_plan
    from prs3opt.session import plan_session, session_from_dict

    session = session_from_dict(session_dict(case),
                                file=str(ROOT / f"configs/sessions/{case}.yaml"))
    t0 = time.perf_counter()
    sp = plan_session(session, progress=False)
    t1 = time.perf_counter()
    write_session_plan(sp, out, pdf=False, format=fmt)
    t2 = time.perf_counter()
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    files = {p.name: p.stat().st_size for p in out.iterdir() if p.is_file()}
    return {"case": case, "format": fmt, "duration_s": sp.duration,
            "repetitions": sum(1 for s in sp.segments if s.kind == "repetition"),
            "distinct": len(sp.repetitions), "parts": dict(sp.parts), "plan_s": t1 - t0,
            "write_s": t2 - t1,
            "wall_s": t2 - t0, "timings_s": dict(sp.timings),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "output_mb": size / 1e6, "files_mb": {k: v / 1e6 for k, v in files.items()}}


BASE = """
import os, resource, sys, tempfile, time
sys.path.insert(0, {src!r})
import prs3opt
assert prs3opt.__file__.startswith({src!r}), prs3opt.__file__
from prs3opt.outputs import write_session_plan
from prs3opt.session import plan_session
t0 = time.perf_counter()
sp = plan_session({src!r} + "/configs/sessions/default.yaml", progress=False)
t1 = time.perf_counter()
out = tempfile.mkdtemp() + "/out"
write_session_plan(sp, out, pdf=False)
t2 = time.perf_counter()
size = sum(os.path.getsize(os.path.join(out, n)) for n in os.listdir(out)) / 1e6
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(f"base      default: wall {{t2 - t0:7.1f}} s (plan {{t1 - t0:.1f}}, write {{t2 - t1:.1f}}),"
      f" peak RSS {{rss:7.0f}} MB, outputs {{size:7.1f}} MB")
"""


def base_default(src: Path, timeout: float) -> str:
    """The default session planned and written by another source tree, in a fresh
    process: its one line of figures."""
    res = subprocess.run([sys.executable, "-c", BASE.format(src=str(src.resolve()))],
                         capture_output=True, text=True, timeout=timeout, cwd=tempfile.gettempdir(),
                         env={**os.environ, "MPLBACKEND": "Agg"})
    lines = (res.stdout or res.stderr).strip().splitlines()
    return lines[-1] if lines else "base: no output"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", default="default,mid,long,sine1000")
    p.add_argument("--format", default="csv")
    p.add_argument("--timeout", type=float, default=900.0)
    p.add_argument("--base-src", metavar="DIR",
                   help="also run the default session with the prs3opt source tree in DIR"
                   " (e.g. `git archive main | tar -x -C DIR`), first, in the same run")
    p.add_argument("--one", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        print(json.dumps(run_case(args.one, args.format, Path(args.out))))
        return
    print(f"bench_sessions: {platform.processor() or platform.machine()}, {os.cpu_count()}"
          f" cores, {date.today()}, format {args.format}")
    rows = []
    if args.base_src:
        print(base_default(Path(args.base_src), args.timeout))
    for case in args.cases.split(","):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, __file__, "--one", case, "--format", args.format,
                   "--out", str(Path(tmp) / "out")]
            try:
                res = subprocess.run(cmd, capture_output=True, text=True,
                                     timeout=args.timeout, env={**os.environ,
                                                                "MPLBACKEND": "Agg"})
            except subprocess.TimeoutExpired:
                print(f"{case}: not finished after {args.timeout:g} s")
                continue
            if res.returncode != 0:
                print(f"{case}: failed: {res.stderr.strip().splitlines()[-1:]}")
                continue
            row = json.loads(res.stdout.strip().splitlines()[-1])
            rows.append(row)
            parts = row["parts"]
            print(f"{case:9s} {row['duration_s'] / 60:6.1f} min, {row['repetitions']:5d} reps"
                  f" ({row['distinct']} distinct; {parts.get('slots')} parts,"
                  f" {parts.get('sampled')} sampled): wall {row['wall_s']:7.1f} s (plan"
                  f" {row['plan_s']:.1f}, write {row['write_s']:.1f}), peak RSS"
                  f" {row['peak_rss_mb']:7.0f} MB, outputs {row['output_mb']:7.1f} MB")
            print("          phases: " + ", ".join(f"{k} {v:.1f} s"
                                                   for k, v in row["timings_s"].items()))
    base = next((r for r in rows if r["case"] == "default"), None)
    for r in rows:
        if base is not None and r is not base:
            print(f"{r['case']}: {r['wall_s'] / base['wall_s']:.2f} x the default session's"
                  " wall time")


if __name__ == "__main__":
    main()
