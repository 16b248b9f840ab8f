"""Quiet channels: the warnings of Python, Matplotlib and CasADi captured, not printed.

A successful command prints nothing on stderr, and a refused one exactly one line. What the
libraries have to say on the way (a RuntimeWarning from numpy, a glyph missing from
Matplotlib's font in a figure title, a CasADi warning, which CasADi's Python interface writes
to ``sys.stderr``) is captured by :func:`capture` and recorded: the command writes it into
report.json under ``warnings`` and prints it on stdout.

Only CasADi's own lines (``CasADi - <date> <time> WARNING(...)``) are taken from stderr;
anything else written there (a progress bar on a terminal) passes through unchanged.
"""

from __future__ import annotations

import re
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, TextIO

__all__ = ["Diagnostics", "capture"]

_CASADI = re.compile(r"^CasADi - \S+ \S+ (.*)$")


@dataclass
class Diagnostics:
    """What was captured: Python warnings and CasADi's lines, in order, without repeats."""

    records: list[Any] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)

    def messages(self) -> list[str]:
        """Each distinct message once, as ``Category: message`` (``CasADi: ...``)."""
        out: list[str] = []
        for r in self.records:
            text = f"{r.category.__name__}: {r.message}"
            if text not in out:
                out.append(text)
        for line in self.lines:
            m = _CASADI.match(line)
            text = f"CasADi: {m.group(1) if m else line}".strip()
            if text not in out:
                out.append(text)
        return out


class _StderrFilter:
    """sys.stderr with CasADi's lines taken out (into ``lines``), the rest passed on."""

    def __init__(self, real: TextIO, lines: list[str]) -> None:
        self._real = real
        self._lines = lines
        self._partial = ""

    def write(self, text: str) -> int:
        if not self._partial and not text.startswith("CasADi"):
            return self._real.write(text)
        self._partial += text
        *done, self._partial = self._partial.split("\n")
        for line in done:
            if line.startswith("CasADi"):
                self._lines.append(line)
            else:
                self._real.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        self._real.flush()

    def close_partial(self) -> None:
        """Keep what is left of an unfinished line."""
        if self._partial:
            if self._partial.startswith("CasADi"):
                self._lines.append(self._partial)
            else:
                self._real.write(self._partial)
            self._partial = ""

    def __getattr__(self, name: str) -> Any:
        return getattr(self._real, name)


@contextmanager
def capture() -> Iterator[Diagnostics]:
    """Capture Python warnings and CasADi's stderr lines while the block runs.

    Yields
    ------
    Diagnostics
        Filled while the block runs (its :meth:`~Diagnostics.messages` can be read inside).
    """
    diag = Diagnostics()
    real = sys.stderr
    filt = _StderrFilter(real, diag.lines)
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        diag.records = records
        sys.stderr = filt
        try:
            yield diag
        finally:
            filt.close_partial()
            if sys.stderr is filt:
                sys.stderr = real
