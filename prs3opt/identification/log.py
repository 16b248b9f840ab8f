"""The robot's log: encoder slider heights and drive thrusts at the control rate.

Format (SI units, one row per control cycle, CSV with this header or Parquet with these
column names)::

    t,H1,H2,H3,u1,u2,u3

``t`` the time (s), ``H1..H3`` the encoder slider heights (m, as in ``plan.csv``), ``u1..u3``
the drive thrusts on the sliders along +z from the motor currents (N, current times force
constant, as the ``u`` columns of ``setpoints.csv``). A log is refused, with the row named,
when a value is missing, not a number or not finite, when the time does not increase
uniformly (a sample interval that differs from the median one by more than 1 %, a gap) or
when a slider leaves the robot's stroke or a thrust exceeds the drive's peak thrust (a log of
another robot, or a unit such as mm or mN). The patient's load is absent in an
identification log: the platform carries nothing.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prs3opt.config import RobotConfig
from prs3opt.exceptions import ConfigError

__all__ = [
    "LOG_COLUMNS",
    "MIN_SAMPLES",
    "SAMPLING_TOLERANCE",
    "LogError",
    "Log",
    "read_log",
    "check_log",
    "log_csv_text",
    "log_parquet_bytes",
]

#: The columns of a log, in order.
LOG_COLUMNS = ("t", "H1", "H2", "H3", "u1", "u2", "u3")
#: Fewest rows a log must have.
MIN_SAMPLES = 100
#: Largest relative difference of a sample interval from the log's median interval.
SAMPLING_TOLERANCE = 0.01


class LogError(ConfigError):
    """A log that cannot be used: the message names the file, row, column and value."""


@dataclass(frozen=True, eq=False)
class Log:
    """A log of the robot, SI units.

    Attributes
    ----------
    t : numpy.ndarray, shape (N,)
        Times, s (uniformly sampled).
    H : numpy.ndarray, shape (N, 3)
        Encoder slider heights, m.
    u : numpy.ndarray, shape (N, 3)
        Drive thrusts, N.
    source : str
        Where it came from (file name), for messages.
    """

    t: np.ndarray
    H: np.ndarray
    u: np.ndarray
    source: str = "<log>"

    @property
    def rate(self) -> float:
        """Sampling rate, Hz."""
        return float((self.t.size - 1) / (self.t[-1] - self.t[0]))

    @property
    def duration(self) -> float:
        """t[-1] - t[0], s."""
        return float(self.t[-1] - self.t[0])

    def table(self) -> np.ndarray:
        """(N, 7) in the order of :data:`LOG_COLUMNS`."""
        return np.column_stack([self.t, self.H, self.u])

    def part(self, start: int, stop: int) -> Log:
        """Rows start .. stop - 1 as a log."""
        return Log(self.t[start:stop], self.H[start:stop], self.u[start:stop], self.source)


def _row(source: str, k: int, csv_file: bool) -> str:
    line = f" (line {k + 2})" if csv_file else ""
    return f"{source}: row {k + 1}{line}"


def _from_table(table: np.ndarray, source: str, csv_file: bool) -> Log:
    bad = ~np.isfinite(table)
    if bad.any():
        k, c = np.argwhere(bad)[0]
        raise LogError(f"{_row(source, int(k), csv_file)}: column {LOG_COLUMNS[c]}: value"
                       f" {float(table[k, c])!r} is not a finite number")
    if table.shape[0] < MIN_SAMPLES:
        raise LogError(f"{source}: {table.shape[0]} rows; a log needs at least {MIN_SAMPLES}")
    t = table[:, 0]
    dt = np.diff(t)
    if not np.all(dt > 0):
        k = int(np.argmax(~(dt > 0))) + 1
        raise LogError(f"{_row(source, k, csv_file)}: column t: value {float(t[k])!r} s does"
                       f" not increase (previous row {float(t[k - 1])!r} s)")
    step = float(np.median(dt))
    off = np.abs(dt - step) > SAMPLING_TOLERANCE * step
    if off.any():
        k = int(np.argmax(off)) + 1
        what = (f"a gap of {dt[k - 1]:.6g} s ({round(dt[k - 1] / step) - 1} samples missing)"
                if dt[k - 1] > 1.5 * step else
                f"a sample interval of {dt[k - 1]:.6g} s")
        raise LogError(f"{_row(source, k, csv_file)}: column t: value {float(t[k])!r} s: {what}"
                       f" where the log is sampled every {step:.6g} s: allowed: uniform"
                       f" sampling within {100 * SAMPLING_TOLERANCE:g} %")
    return Log(t.copy(), table[:, 1:4].copy(), table[:, 4:7].copy(), source)


def _read_csv(path: Path) -> Log:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: cannot read the log: {exc}") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise LogError(f"{path}: empty file; expected the header {','.join(LOG_COLUMNS)}")
    header = tuple(c.strip() for c in rows[0])
    if header != LOG_COLUMNS:
        raise LogError(f"{path}: line 1: header {','.join(header)!r}; allowed: exactly"
                       f" {','.join(LOG_COLUMNS)} (SI units: s, m, N)")
    body = [r for r in rows[1:] if r]
    for k, r in enumerate(body):
        if len(r) != len(LOG_COLUMNS):
            raise LogError(f"{_row(str(path), k, True)}: {len(r)} values; expected"
                           f" {len(LOG_COLUMNS)} ({','.join(LOG_COLUMNS)})")
    try:
        table = np.array(body, dtype=float).reshape(-1, len(LOG_COLUMNS))
    except ValueError:
        for k, r in enumerate(body):
            for c, v in enumerate(r):
                try:
                    float(v)
                except ValueError:
                    raise LogError(f"{_row(str(path), k, True)}: column {LOG_COLUMNS[c]}:"
                                   f" value {v!r} is not a number") from None
        raise
    return _from_table(table, str(path), True)


def _read_parquet(path: Path) -> Log:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        tab = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise LogError(f"{path}: cannot read the Parquet log: {exc}") from None
    names = tuple(tab.column_names)
    if set(names) != set(LOG_COLUMNS) or len(names) != len(LOG_COLUMNS):
        raise LogError(f"{path}: columns {','.join(names)!r}; allowed: exactly"
                       f" {','.join(LOG_COLUMNS)} (SI units: s, m, N)")
    cols = []
    for name in LOG_COLUMNS:
        col = tab.column(name)
        if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
            raise LogError(f"{path}: column {name}: type {col.type}; allowed: numbers")
        cols.append(col.to_numpy(zero_copy_only=False).astype(float))
    return _from_table(np.column_stack(cols), str(path), False)


def read_log(path: str | Path) -> Log:
    """Read a log (``.csv``, or ``.parquet`` / ``.pq``) and check its format and sampling.

    Parameters
    ----------
    path : str or Path
        The log file.

    Returns
    -------
    Log

    Raises
    ------
    LogError
        On a missing file, a wrong header or column, a value that is not a finite number, too
        few rows, or times that do not increase uniformly; the message names the row.
    """
    p = Path(path)
    if not p.is_file():
        raise LogError(f"{p}: no such log file")
    suffix = p.suffix.lower()
    if suffix == ".csv":
        return _read_csv(p)
    if suffix in (".parquet", ".pq"):
        return _read_parquet(p)
    raise LogError(f"{p}: unknown log format {p.suffix!r}; allowed: .csv, .parquet, .pq")


def check_log(log: Log, robot: RobotConfig) -> None:
    """Refuse a log that leaves the robot's stroke or exceeds its drives' peak thrust.

    Raises
    ------
    LogError
        Naming the first row, the column, the value and the allowed range.
    """
    lim, fmax = robot.limits, robot.drive.force_limit
    csv_file = log.source.lower().endswith(".csv")
    for col, values, lo, hi, unit, what in (
        ("H", log.H, lim.stroke_min, lim.stroke_max, "m", "the stroke"),
        ("u", log.u, -fmax, fmax, "N", "the drive's peak thrust (drive.force_limit)"),
    ):
        bad = (values < lo) | (values > hi)
        if bad.any():
            k, j = (int(v) for v in np.argwhere(bad)[0])
            raise LogError(
                f"{_row(log.source, k, csv_file)}: column {col}{j + 1}: value"
                f" {values[k, j]:.9g} {unit} is outside {what} of robot {robot.name}:"
                f" allowed [{lo:g}, {hi:g}] {unit} (a log of another robot, or not in SI"
                f" units?)")


def log_csv_text(log: Log) -> str:
    """The log as CSV text (header :data:`LOG_COLUMNS`, 17 significant digits)."""
    buf = io.StringIO()
    np.savetxt(buf, log.table() + 0.0, delimiter=",", header=",".join(LOG_COLUMNS),
               comments="", fmt="%.17g")
    return buf.getvalue()


def log_parquet_bytes(log: Log) -> bytes:
    """The log as a Parquet file's bytes (float64 columns named :data:`LOG_COLUMNS`)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = log.table()
    tab = pa.table({name: table[:, k] for k, name in enumerate(LOG_COLUMNS)})
    sink = pa.BufferOutputStream()
    pq.write_table(tab, sink)
    return sink.getvalue().to_pybytes()
