"""Budgets: the most work a configuration file or a command-line option may ask for.

A value past its budget is refused when the file is loaded, before anything is computed, with
a :class:`~prs3opt.exceptions.ConfigError` that names the budget. The budgets are generous for
therapy: a 30-minute session, and an hour-long one, lie well within them (issue 15). They stop
what no therapy needs and what would only exhaust the machine: ``duration: 1e300``,
``rest: 2e4``, a million OCP intervals, a dense check at a megahertz for an hour,
``drive.control_rate: 1e-9``.

==========================  ===============================  ==============================
budget                      limit                            applies to
==========================  ===============================  ==============================
duration                    2 h (7200 s)                     every duration, period, rest and
                                                             hold, and the whole exercise or
                                                             session (repetitions x duration
                                                             plus rests)
samples                     4,000,000                        motion samples; the dense check
                                                             and the setpoint stream:
                                                             duration x rate (66 min at 1 kHz)
intervals                   10 .. 4000                       OCP intervals (files and
                                                             ``--intervals``)
repetitions                 1000 (exercise), 200 (item)      repetitions
reference parts             1000                             parts of a reference, nested
                                                             sequences included
session items               100                              items of a session
rates                       control 100 Hz .. 100 kHz,       drive rates; verification rate
                            sensor 100 Hz .. 1 MHz,
                            check 1 kHz .. 1 MHz
names, texts                100 / 10,000 characters          ``name``, ``description``
==========================  ===============================  ==============================
"""

from __future__ import annotations

from prs3opt.exceptions import ConfigError

__all__ = [
    "MAX_DURATION_S",
    "MAX_SAMPLES",
    "MIN_INTERVALS",
    "MAX_INTERVALS",
    "MAX_REPETITIONS",
    "MAX_ITEM_REPETITIONS",
    "MAX_PARTS",
    "MAX_ITEMS",
    "CONTROL_RATE_HZ",
    "SENSOR_RATE_HZ",
    "CHECK_RATE_HZ",
    "MAX_NAME_LENGTH",
    "MAX_TEXT_LENGTH",
    "MAX_WORKERS",
    "MAX_MAP_POINTS",
    "check_duration",
    "check_samples",
]

#: Longest duration of anything (a part, a rest, a whole exercise or session), s: 2 h.
MAX_DURATION_S = 7200.0
#: Most samples of a grid (motion samples, dense check, setpoint stream): 66 min at 1 kHz; an
#: hour-long session fits. A session is held as its distinct parts (issue 15,
#: :mod:`prs3opt.session_assembly`); its whole-session checks read one column of the
#: session at a time (about 40 MB per million samples).
MAX_SAMPLES = 4_000_000
#: Fewest and most OCP intervals.
MIN_INTERVALS, MAX_INTERVALS = 10, 4000
#: Most repetitions of an exercise file's reference.
MAX_REPETITIONS = 1000
#: Most repetitions of a session item (as of an exercise file: a session plans each
#: distinct repetition once, so its cost does not grow with them).
MAX_ITEM_REPETITIONS = 1000
#: Most parts of one reference, counting nested sequences' parts.
MAX_PARTS = 1000
#: Most items of a session.
MAX_ITEMS = 100
#: Allowed servo loop (setpoint) rates, Hz.
CONTROL_RATE_HZ = (100.0, 100_000.0)
#: Allowed encoder sampling rates, Hz.
SENSOR_RATE_HZ = (100.0, 1_000_000.0)
#: Allowed dense-check rates, Hz.
CHECK_RATE_HZ = (1000.0, 1_000_000.0)
#: Longest ``name``, characters (names become folder names in batch runs).
MAX_NAME_LENGTH = 100
#: Longest ``description`` or note, characters.
MAX_TEXT_LENGTH = 10_000
#: Most worker processes of a batch run.
MAX_WORKERS = 256
#: Most grid points per axis of a workspace map.
MAX_MAP_POINTS = 1001


def check_duration(duration: float, where: str, what: str) -> None:
    """Refuse a total duration (s) over :data:`MAX_DURATION_S`.

    Parameters
    ----------
    duration : float
        The duration, s.
    where : str
        ``file: key`` of the value, for the message.
    what : str
        What lasts that long, in words (``"the exercise (rests and 3 repetitions)"``).

    Raises
    ------
    ConfigError
        Naming the duration budget.
    """
    if not duration <= MAX_DURATION_S:
        raise ConfigError(f"{where}: {what} lasts {duration:.6g} s, over the duration budget"
                          f" of {MAX_DURATION_S:g} s (2 h)")


def check_samples(duration: float, rate: float, where: str, what: str) -> None:
    """Refuse a grid of duration x rate samples over :data:`MAX_SAMPLES`.

    Parameters
    ----------
    duration : float
        Length of the grid, s.
    rate : float
        Its sampling rate, Hz.
    where, what : str
        As for :func:`check_duration`.

    Raises
    ------
    ConfigError
        Naming the samples budget.
    """
    n = duration * rate
    if not n <= MAX_SAMPLES:
        raise ConfigError(f"{where}: {what}: {duration:.6g} s at {rate:.6g} Hz is {n:.3g}"
                          f" samples, over the samples budget of {MAX_SAMPLES:,}")
