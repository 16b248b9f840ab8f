"""SIGINT and SIGTERM: an exception at any moment, never an infeasible plan, never a torn folder.

The command line installs :func:`handlers` for its whole run. A signal then raises
:class:`Interrupted` (a :class:`KeyboardInterrupt`, so no ``except Exception`` swallows it)
wherever Python is running, and the command exits with 128 + the signal's number (130 for
SIGINT, 143 for SIGTERM) after the writer has removed its temporary folder.

IPOPT runs in C++: CasADi calls Python's signal check from its callbacks, so the handler runs
during a solve too, but CasADi turns the exception into a failed solve
(``NonIpopt_Exception_Thrown`` or ``User_Requested_Stop``) instead of raising it.
:func:`call_solver` therefore re-raises the recorded signal after the solver returns, before
the failure could be reported as an infeasible plan.

:func:`blocked` holds both signals back around the few steps that must not be cut in two (the
swap of an output folder and the removal of a temporary one); a signal that arrives meanwhile
is delivered when the block ends.

:func:`checkpoint` is a test hook: with ``PRS3OPT_PAUSE_AT=NAME`` and ``PRS3OPT_PAUSE_FILE``
set, the process creates that file when it reaches the point NAME and, unless
``PRS3OPT_PAUSE_SECONDS=0``, waits there (60 s by default) so that a test can send a signal
at a known moment. Without the variables it does nothing.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = [
    "SIGNALS",
    "Interrupted",
    "handlers",
    "pending",
    "raise_if_interrupted",
    "call_solver",
    "blocked",
    "checkpoint",
]

#: The signals that interrupt a command.
SIGNALS = (signal.SIGINT, signal.SIGTERM)

_state: dict[str, int | None] = {"signum": None}


class Interrupted(KeyboardInterrupt):
    """The command was interrupted by a signal.

    Attributes
    ----------
    signum : int
        The signal's number.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = int(signum)

    @property
    def exit_status(self) -> int:
        """128 + the signal's number: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


def _handler(signum: int, frame: Any) -> None:
    _state["signum"] = signum
    raise Interrupted(signum)


@contextmanager
def handlers() -> Iterator[None]:
    """Raise :class:`Interrupted` on SIGINT and SIGTERM while the block runs (main thread
    only; elsewhere the block runs unchanged). The previous handlers are restored after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    _state["signum"] = None
    for s in SIGNALS:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        _state["signum"] = None


def pending() -> int | None:
    """The signal received since :func:`handlers` was entered, or None."""
    return _state["signum"]


def raise_if_interrupted(status: str = "") -> None:
    """Raise :class:`Interrupted` if a signal was received, or if a solver's ``status`` says
    it was stopped from outside (then as SIGINT, the only signal a solver stops for itself).

    Raises
    ------
    Interrupted
    """
    signum = pending()
    if signum is not None:
        raise Interrupted(signum)
    if status == "User_Requested_Stop":
        raise Interrupted(signal.SIGINT)


def call_solver(solver: Callable[..., Any], **kwargs: Any) -> Any:
    """Call a CasADi solver and re-raise a signal that stopped it.

    A signal during the solve makes CasADi return a failed solve instead of raising; this
    raises :class:`Interrupted` then, so the failure is never reported as an infeasible plan.
    """
    checkpoint("solve")
    result = solver(**kwargs)
    stats = solver.stats() if hasattr(solver, "stats") else {}
    raise_if_interrupted(str(stats.get("return_status", "")))
    return result


@contextmanager
def blocked() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back while the block runs (delivered when it ends)."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def checkpoint(name: str) -> None:
    """Test hook: announce (and wait at) the point ``name`` when ``PRS3OPT_PAUSE_AT`` names it.

    ``PRS3OPT_PAUSE_AT`` may list several points separated by commas; the file
    ``PRS3OPT_PAUSE_FILE`` receives the name of the point reached.
    """
    wanted = os.environ.get("PRS3OPT_PAUSE_AT")
    if not wanted or name not in wanted.split(","):
        return
    marker = os.environ.get("PRS3OPT_PAUSE_FILE")
    if marker:
        with open(marker, "w", encoding="utf-8") as fh:
            fh.write(name)
    seconds = float(os.environ.get("PRS3OPT_PAUSE_SECONDS", "60"))
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(0.01)
