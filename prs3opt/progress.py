"""Progress of long work: a live bar on a terminal, one line per phase anywhere else.

The planning code announces what it is doing, and the caller decides whether and where it is
shown, by installing a :class:`Progress` for the duration of the work (:func:`reporting`):

* :func:`phase` announces a phase ("solving with IPOPT, round 2");
* :func:`steps` opens a counted stretch of work (the repetitions of a session, the jobs of a
  batch), whose steps begin (:meth:`Steps.begin`) or end (:meth:`Steps.done`) one by one; a
  phase announced inside it (the planning of one repetition) becomes the step's detail.

With no :class:`Progress` installed nothing is shown, so the Python API stays quiet. A
:class:`Progress` on a terminal draws one live tqdm bar (the current phase and its elapsed
time, or the counted steps); on anything else (a pipe, a log file) it writes one line per
phase and per step, with the time since the start. It writes on its stream, stdout by
default, never on stderr: a command that succeeds prints nothing there.

The current :class:`Progress` is held in a :class:`contextvars.ContextVar`, so the planning
code needs no extra argument, and worker processes (which install none) report nothing.

Examples
--------
>>> import io
>>> from prs3opt.progress import Progress, phase, reporting, steps
>>> out = io.StringIO()
>>> with reporting(Progress("demo", stream=out, live=False, clock=False)):
...     phase("loading")
...     with steps("planning", 2) as s:
...         s.begin("first")
...         phase("solving")          # the step's detail: no line of its own
...         s.begin("second")
>>> print(out.getvalue(), end="")
demo: loading
demo: planning 1/2: first
demo: planning 2/2: second
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from contextvars import ContextVar
from typing import Any, TextIO

__all__ = ["Progress", "Steps", "reporting", "scope", "active", "phase", "steps"]

_CURRENT: ContextVar[Progress | None] = ContextVar("prs3opt_progress", default=None)

#: The live bar's layouts: a phase (no count) and counted steps.
_PHASE_FORMAT = "{desc} [{elapsed}]"
_STEPS_FORMAT = "{desc} {bar:20} {n_fmt}/{total_fmt} [{elapsed}<{remaining}]{postfix}"


def _is_terminal(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


class Progress:
    """Where the progress of one piece of work goes.

    Parameters
    ----------
    title : str
        What is running (``"plan"``, ``"session default"``): the start of every line.
    stream : file-like, optional
        Where to write (default ``sys.stdout`` at the time of writing).
    live : bool, optional
        A live tqdm bar (True) or one line per phase (False); default: live on a terminal.
    clock : bool
        Lines start with the time since the start, s (off for reproducible text).
    """

    def __init__(self, title: str, *, stream: TextIO | None = None, live: bool | None = None,
                 clock: bool = True) -> None:
        self.title = title
        self._stream = stream
        self.live = _is_terminal(self.stream) if live is None else bool(live)
        self.clock = clock
        self._start = time.perf_counter()
        self._bar: Any = None
        self._steps: Steps | None = None

    @property
    def stream(self) -> TextIO:
        """The stream written to."""
        return self._stream if self._stream is not None else sys.stdout

    # ------------------------------------------------------------------ output
    def line(self, text: str) -> None:
        """Write one line (off a terminal), prefixed with the title and the clock."""
        stamp = f"[{time.perf_counter() - self._start:6.1f} s] " if self.clock else ""
        self.stream.write(f"{stamp}{self.title}: {text}\n")
        self.stream.flush()

    def _open_bar(self, desc: str, total: int | None) -> Any:
        from tqdm import tqdm

        self._close_bar()
        self._bar = tqdm(total=total, desc=desc, file=self.stream, leave=False,
                         bar_format=_PHASE_FORMAT if total is None else _STEPS_FORMAT,
                         dynamic_ncols=True, mininterval=0.1)
        return self._bar

    def _close_bar(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    # ------------------------------------------------------------------ phases
    def phase(self, text: str) -> None:
        """A new phase; inside counted steps, the current step's detail."""
        if self._steps is not None:
            self._steps.detail(text)
        elif self.live:
            self._open_bar(f"{self.title}: {text}", None).refresh()
        else:
            self.line(text)

    def steps(self, text: str, total: int) -> Steps:
        """Open a counted stretch of ``total`` steps (close it, or use :func:`steps`)."""
        if self._steps is not None:  # nested counting: the outer one's detail
            self._steps.detail(text)
            return Steps(None, text, total)
        s = Steps(self, text, total)
        self._steps = s
        if self.live:
            self._open_bar(f"{self.title}: {text}", max(int(total), 0))
        return s

    def _steps_closed(self, s: Steps) -> None:
        if self._steps is s:
            self._steps = None
            self._close_bar()

    def close(self) -> None:
        """Clear the live bar (the lines already written stay)."""
        if self._steps is not None:
            self._steps.close()
        self._close_bar()


class Steps:
    """A counted stretch of work inside a :class:`Progress` (inert without one).

    Attributes
    ----------
    text : str
        What is counted (``"planning repetitions"``).
    total : int
        Number of steps.
    count : int
        Steps begun or done so far.
    """

    def __init__(self, owner: Progress | None, text: str, total: int) -> None:
        self._owner = owner
        self.text = text
        self.total = int(total)
        self.count = 0
        self._note = ""

    def _show(self, note: str, detail: str = "") -> None:
        bar = self._owner._bar if self._owner is not None else None
        if bar is not None:
            bar.set_postfix_str(f"{note}: {detail}" if detail else note, refresh=True)

    def begin(self, note: str) -> None:
        """Step ``count + 1`` begins (work done one step after the other)."""
        if self._owner is None:
            return
        if self.count and self._owner._bar is not None:
            self._owner._bar.update(1)
        self.count += 1
        self._note = note
        if self._owner.live:
            self._show(note)
        else:
            self._owner.line(f"{self.text} {self.count}/{self.total}: {note}")

    def done(self, note: str) -> None:
        """A step has ended (work that ends in any order, such as parallel jobs)."""
        if self._owner is None:
            return
        self.count += 1
        self._note = note
        if self._owner.live:
            if self._owner._bar is not None:
                self._owner._bar.update(1)
            self._show(note)
        else:
            self._owner.line(f"{self.text} {self.count}/{self.total} done: {note}")

    def detail(self, text: str) -> None:
        """What the current step is doing now (live bar only)."""
        if self._owner is not None and self._owner.live:
            self._show(self._note, text)

    def close(self) -> None:
        """End the counted stretch."""
        if self._owner is not None:
            owner, self._owner = self._owner, None
            owner._steps_closed(self)


# ====================================================================== the current one
def active() -> Progress | None:
    """The installed :class:`Progress`, or None."""
    return _CURRENT.get()


@contextmanager
def reporting(progress: Progress | None) -> Iterator[Progress | None]:
    """Install ``progress`` (None: silence) for the duration of the block, then close it."""
    token = _CURRENT.set(progress)
    try:
        yield progress
    finally:
        _CURRENT.reset(token)
        if progress is not None:
            progress.close()


def scope(title: str, enabled: bool = True) -> Any:
    """The progress of a library call with a ``progress`` flag, as a context manager.

    ``enabled=False`` silences the call (even under an installed :class:`Progress`); with
    ``enabled=True`` the call reports to the installed one, or, when none is installed and
    stdout is a terminal, to a live bar of its own; otherwise it stays quiet.
    """
    if not enabled:
        return reporting(None)
    if active() is None and _is_terminal(sys.stdout):
        return reporting(Progress(title, live=True))
    return nullcontext(active())


def phase(text: str) -> None:
    """Announce a phase to the installed :class:`Progress` (nothing without one)."""
    p = _CURRENT.get()
    if p is not None:
        p.phase(text)


@contextmanager
def steps(text: str, total: int) -> Iterator[Steps]:
    """A counted stretch of work of the installed :class:`Progress` (inert without one)."""
    p = _CURRENT.get()
    s = p.steps(text, total) if p is not None else Steps(None, text, total)
    try:
        yield s
    finally:
        s.close()
