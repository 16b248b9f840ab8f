"""The plan and setpoint tables as files, CSV or Parquet, written block by block; read back.

Formats (:data:`FORMATS`, ``--format`` on ``plan``, ``servo``, ``session`` and ``batch``;
the command line's default ``auto`` writes CSV for tables a spreadsheet opens, at most
:data:`AUTO_CSV_ROWS` rows (17 minutes at 1 kHz), and Parquet for longer ones, and says so:
a 30-minute session's CSV tables would be about a gigabyte that no spreadsheet opens,
its Parquet tables under 100 MB; :func:`resolve_format`; the plan and setpoint tables
share the format, chosen for the longer of them):

``csv`` (what the documentation describes and any spreadsheet opens)
    plan.csv and setpoints.csv, a header line of the documented column names, then one row
    per sample, every number in SI with :data:`DIGITS` significant digits (``%.10g``).
    Ten digits round a value by at most half a unit in its tenth digit: 5e-11 to 5e-10 of
    itself (5e-10 for a value whose digits start 1000...), half the 1e-9 relative tolerance
    of every limit check (:data:`prs3opt.limits.RELATIVE_TOLERANCE`) at worst, and below
    the plan's own accuracy (the OCP meets its rows to about 1e-9; the dense check is what
    the limits are judged on). The slider velocity, acceleration and jerk of the stream
    are held 1e-8 inside their limits (:data:`prs3opt.stream.ruckig_stream.RUCKIG_SCALE`),
    so rounding cannot carry them past a limit; every other limited column (stroke, forces,
    drive thrust) is checked again as rounded (:func:`check_rounded`), and a file that
    would pass a limit is not written. Times keep at least a microsecond: ``%.10g`` of
    1799.999 s is exact to 1 us, and sessions of 10^4 s or more get more digits
    (:func:`time_format`).
``parquet``
    plan.parquet and setpoints.parquet: the same columns as float64 (exact, no rounding),
    zstd-compressed, with the units in the schema's metadata. Repeated blocks (a session's
    recurring repetitions) are dictionary-encoded, so a 30-minute session stays small.

A table is given as blocks (:class:`Block`): a session's blocks are its parts' copies, and
the CSV text of the columns that do not change between copies (all but time and progress) is
formatted once per distinct part (:func:`write_csv`).

:func:`read_plan` and :func:`read_setpoints` read either format back into a
:class:`pandas.DataFrame` with the columns and units of :meth:`prs3opt.plan.Plan.to_dataframe`
and :meth:`prs3opt.stream.Setpoints.to_dataframe`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from prs3opt.exceptions import ConfigError, VerificationError
from prs3opt.limits import margin_of, slider_key

__all__ = ["FORMATS", "FORMAT_CHOICES", "AUTO_CSV_ROWS", "resolve_format", "DIGITS", "Block",
           "table_name", "time_format", "write_csv", "write_parquet", "write_table",
           "table_bytes", "rounded", "check_rounded", "read_table", "read_plan",
           "read_setpoints"]

#: The table formats.
FORMATS = ("csv", "parquet")
#: The ``--format`` choices: ``auto`` picks one of :data:`FORMATS` (:func:`resolve_format`).
FORMAT_CHOICES = ("auto", *FORMATS)
#: Most rows ``auto`` writes as CSV: a spreadsheet's 1,048,576 rows, the header included.
AUTO_CSV_ROWS = 1_048_575
#: Significant digits of every number in a CSV table.
DIGITS = 10
#: Rows per Parquet row group (and per CSV write).
ROWS_PER_GROUP = 1 << 17
#: zstd level of the Parquet tables.
ZSTD_LEVEL = 3


@dataclass(frozen=True)
class Block:
    """Consecutive rows of a table: ``table`` (n, columns), SI. Blocks with the same
    ``key`` (not None) hold the same values in every column but the varying ones (time,
    progress): copies of one part of a session."""

    key: Hashable | None
    table: np.ndarray


def resolve_format(fmt: str, rows: int) -> str:
    """The format of a table of ``rows`` rows: ``fmt`` itself, or for ``auto`` CSV up to
    :data:`AUTO_CSV_ROWS` rows and Parquet beyond.

    Raises
    ------
    ConfigError
        ``fmt`` is not one of :data:`FORMAT_CHOICES`.
    """
    if fmt == "auto":
        return "csv" if rows <= AUTO_CSV_ROWS else "parquet"
    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r}: allowed {', '.join(FORMAT_CHOICES)}")
    return fmt


def table_name(stem: str, fmt: str) -> str:
    """The file name of a table: ``plan.csv``, ``setpoints.parquet``, ..."""
    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r}: allowed {', '.join(FORMATS)}")
    return f"{stem}.{fmt}"


def time_format(duration: float) -> str:
    """The format of a time column: :data:`DIGITS` significant digits, more where the
    times reach 1000 s or beyond, so that a microsecond is always resolved."""
    digits = max(DIGITS, int(math.floor(math.log10(max(duration, 1.0)))) + 7)
    return f"{{:.{digits}g}}"


def _fmt_rows(table: np.ndarray, form: str) -> list[str]:
    f = form.format
    return [",".join(map(f, row)) for row in (table + 0.0).tolist()]  # + 0.0: no -0


def write_csv(f: BinaryIO, header: Sequence[str], blocks: Iterable[Block],
              varying: Sequence[str] = ("t",), duration: float = 0.0,
              progress: Callable[[], None] | None = None) -> None:
    """Write a CSV table block by block: the header, then every block's rows.

    Parameters
    ----------
    f : binary file
        Where to write.
    header : sequence of str
        The column names.
    blocks : iterable of Block
        The rows.
    varying : sequence of str
        The columns that differ between blocks of one key (formatted per block); the others
        are formatted once per key.
    duration : float
        The largest time, s (for the time column's digits, :func:`time_format`).
    progress : callable, optional
        Called after each block (a checkpoint for signals).
    """
    num = f"{{:.{DIGITS}g}}"
    cols = list(header)
    vary = [i for i, c in enumerate(cols) if c in varying]
    runs: list[tuple[bool, list[int]]] = []
    for i in range(len(cols)):
        v = i in vary
        if runs and runs[-1][0] == v and not v:
            runs[-1][1].append(i)
        else:
            runs.append((v, [i]))
    forms = {i: (time_format(duration) if cols[i] == "t" else num) for i in vary}
    cache: dict[Hashable, list[list[str]]] = {}
    f.write((",".join(cols) + "\n").encode())
    for block in blocks:
        tab = np.asarray(block.table, dtype=float)
        key = None if block.key is None else (block.key, tab.shape[0])
        fixed = cache.get(key) if key is not None else None
        if fixed is None:
            fixed = [_fmt_rows(tab[:, idx], num) for v, idx in runs if not v]
            if key is not None:
                cache[key] = fixed
        parts, k = [], 0
        for v, idx in runs:
            if v:
                parts.append(list(map(forms[idx[0]].format, (tab[:, idx[0]] + 0.0).tolist())))
            else:
                parts.append(fixed[k])
                k += 1
        f.write(("\n".join(map(",".join, zip(*parts, strict=True))) + "\n").encode())
        if progress is not None:
            progress()


def write_parquet(f: BinaryIO, header: Sequence[str], blocks: Iterable[Block],
                  units: dict[str, str], kind: str, varying: Sequence[str] = ("t",),
                  progress: Callable[[], None] | None = None) -> None:
    """Write a Parquet table block by block (row groups of :data:`ROWS_PER_GROUP` rows):
    float64 columns, zstd, dictionary encoding but for the ``varying`` columns (byte
    stream split), the units and the ``kind`` (``plan``, ``setpoints``) in the metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = list(header)
    meta = {b"prs3opt": json.dumps({"kind": kind, "units": {c: units.get(c, "")
                                                            for c in cols}}).encode()}
    schema = pa.schema([pa.field(c, pa.float64()) for c in cols], metadata=meta)
    plain = [c for c in cols if c in varying]
    writer = pq.ParquetWriter(
        f, schema, compression="zstd", compression_level=ZSTD_LEVEL,
        use_dictionary=[c for c in cols if c not in varying],
        column_encoding={c: "BYTE_STREAM_SPLIT" for c in plain} or None,
        dictionary_pagesize_limit=1 << 24, write_statistics=False)
    pending: list[np.ndarray] = []
    rows = 0

    def flush() -> None:
        nonlocal pending, rows
        if pending:
            tab = np.vstack(pending)
            writer.write_table(pa.table({c: tab[:, i] for i, c in enumerate(cols)},
                                        schema=schema), row_group_size=tab.shape[0])
        pending, rows = [], 0

    try:
        for block in blocks:
            pending.append(np.asarray(block.table, dtype=float))
            rows += pending[-1].shape[0]
            if rows >= ROWS_PER_GROUP:
                flush()
            if progress is not None:
                progress()
        flush()
    finally:
        writer.close()


def write_table(f: BinaryIO, fmt: str, header: Sequence[str], blocks: Iterable[Block], *,
                units: dict[str, str], kind: str, varying: Sequence[str] = ("t",),
                duration: float = 0.0, progress: Callable[[], None] | None = None) -> None:
    """Write a table in a format of :data:`FORMATS` (:func:`write_csv`,
    :func:`write_parquet`)."""
    if fmt == "csv":
        write_csv(f, header, blocks, varying, duration, progress)
    elif fmt == "parquet":
        write_parquet(f, header, blocks, units, kind, varying, progress)
    else:
        raise ConfigError(f"--format {fmt!r}: allowed {', '.join(FORMATS)}")


def table_bytes(fmt: str, header: Sequence[str], blocks: Iterable[Block], **kwargs: Any
                ) -> bytes:
    """The file of a table, in memory (:func:`write_table`)."""
    import io

    buf = io.BytesIO()
    write_table(buf, fmt, header, blocks, **kwargs)
    return buf.getvalue()


def rounded(values: np.ndarray) -> np.ndarray:
    """Values as the CSV writes them: :data:`DIGITS` significant digits, read back (to
    within an ulp)."""
    v = np.asarray(values, dtype=float)
    a = np.abs(v)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.floor(np.log10(np.where(a > 0, a, 1.0)))
        scale = 10.0 ** (DIGITS - 1 - e)
        out = np.round(v * scale) / scale  # the decimal text read back, to an ulp
    return np.where(np.isfinite(out), out, v)


def check_rounded(t: np.ndarray, columns: dict[str, np.ndarray], limits: Any,
                  what: str) -> None:
    """Check the limited columns of a table again as the CSV writes them (rounded to
    :data:`DIGITS` digits): ``H`` against the stroke, ``F`` against the force bounds, ``u``
    against the drive's thrust (``thrust_limit``), each (N, 3).

    Raises
    ------
    VerificationError
        When a rounded value passes its limit (by the one rule of
        :func:`prs3opt.limits.margin_of`); nothing is then written.
    """
    margins = []
    if "H" in columns:
        h = rounded(columns["H"])
        margins += [margin_of("stroke_min", h, limits.stroke_min, t),
                    margin_of("stroke_max", h, limits.stroke_max, t)]
    if "F" in columns:
        f = rounded(columns["F"])
        lo, hi = limits.force_bounds()
        for j in range(3):
            for key, b in (("force_max", hi[j]), ("force_min", lo[j])):
                if np.isfinite(b):
                    margins.append(margin_of(slider_key(key, j + 1), f[:, j], b, t))
    if "u" in columns and columns.get("thrust_limit") is not None:
        margins.append(margin_of("drive_thrust", rounded(columns["u"]),
                                 columns["thrust_limit"], t))
    bad = [m for m in margins if m.violated]
    if bad:
        raise VerificationError(
            f"{what} rounded to {DIGITS} digits would pass "
            + "; ".join(m.describe() for m in bad) + ": write --format parquet",
            violations=[m.violation() for m in bad])


# ====================================================================== reading
def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _find(path: str | Path, stem: str) -> Path:
    p = Path(path)
    if p.is_dir():
        for fmt in FORMATS:
            if (p / f"{stem}.{fmt}").is_file():
                return p / f"{stem}.{fmt}"
        raise ConfigError(f"{p}: holds no {stem}.csv or {stem}.parquet")
    if not p.is_file():
        raise ConfigError(f"{p}: no such file")
    return p


def _read_parquet(p: Path) -> tuple[Any, Any]:
    """A Parquet table's frame (float64) and the units of its metadata (None: none)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        tab = pq.read_table(p)
    except pa.ArrowException as exc:
        raise ConfigError(f"{p}: cannot be read as a table: {_one_line(exc)}") from None
    bad = [f"{f.name} ({f.type})" for f in tab.schema
           if not (pa.types.is_floating(f.type) or pa.types.is_integer(f.type))]
    if bad:
        raise ConfigError(f"{p}: column {', '.join(bad)}; allowed: numbers")
    try:
        meta = json.loads((tab.schema.metadata or {}).get(b"prs3opt", b"{}"))
    except (UnicodeDecodeError, ValueError):  # another writer's metadata: no units
        meta = None
    return tab.to_pandas().astype(float), (meta.get("units") if isinstance(meta, dict)
                                           else None)


def read_table(path: str | Path, units: dict[str, str] | None = None) -> Any:
    """A CSV or Parquet table as a :class:`pandas.DataFrame` (float64 columns), with
    ``attrs["units"]`` (from the Parquet metadata, else ``units``) and ``attrs["source"]``.

    Raises
    ------
    ConfigError
        An unknown suffix, a file that cannot be read as a table (damaged, another format),
        or a column that is not numbers; one line.
    """
    import pandas as pd

    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".parquet", ".pq", ".csv"):
        raise ConfigError(f"{p}: unknown table format {p.suffix!r}; allowed: .csv, .parquet")
    try:
        if suffix == ".csv":
            df = pd.read_csv(p, dtype=float)
            got: Any = {}
        else:
            df, got = _read_parquet(p)
    except ConfigError:
        raise
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{p}: cannot be read as a table: {_one_line(exc)}") from None
    if not isinstance(got, dict):
        got = {}
    got = {str(k): v for k, v in got.items() if isinstance(v, str)}
    df.attrs["units"] = {c: got.get(c) or (units or {}).get(c, "") for c in df.columns}
    df.attrs["source"] = str(p)
    return df


def read_plan(path: str | Path) -> Any:
    """A plan.csv or plan.parquet (or the output folder holding one) as a
    :class:`pandas.DataFrame`: the columns of :meth:`prs3opt.plan.Plan.to_dataframe`, SI,
    ``attrs["units"]`` every column's unit.

    Raises
    ------
    ConfigError
        No such file, or not a plan table.
    """
    from prs3opt.plan import CSV_UNITS

    p = _find(path, "plan")
    df = read_table(p, CSV_UNITS)
    if list(df.columns[:1]) != ["t"] or "progress" not in df.columns:
        raise ConfigError(f"{p}: not a plan table (columns t ... progress)")
    return df


def read_setpoints(path: str | Path) -> Any:
    """A setpoints.csv or setpoints.parquet (or the output folder holding one) as a
    :class:`pandas.DataFrame` with the columns and units of
    :meth:`prs3opt.stream.Setpoints.to_dataframe`."""
    from prs3opt.stream.setpoints import SETPOINT_UNITS

    p = _find(path, "setpoints")
    df = read_table(p, SETPOINT_UNITS)
    if list(df.columns[:4]) != ["t", "H1", "H2", "H3"]:
        raise ConfigError(f"{p}: not a setpoint table (columns t, H1, H2, H3, ...)")
    return df
