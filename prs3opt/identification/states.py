"""The platform's motion from the encoder heights: forward kinematics and zero-phase derivatives.

The poses q = (z, alpha, beta) come from the logged slider heights by the robot's forward
kinematics (Newton, seeded from the previous sample,
:meth:`~prs3opt.model.robot.Robot.forward_kinematics`).
Their derivatives come from a zero-phase low-pass filter (a Butterworth filter of order
:data:`FILTER_ORDER` run forwards and backwards, ``scipy.signal.sosfiltfilt``) followed by
central differences (``numpy.gradient``) of the filtered poses.

The cut-off is chosen from the data (:func:`choose_cutoff`): the Welch power spectrum of the
slider heights (segments of N/8 samples, 64 to 1024) has a flat floor where only the
encoder's noise remains (the quantisation of a 1 um encoder gives q^2 / 12 per Nyquist band);
the noise floor is the median of the spectrum above a quarter of the sampling rate, and the
cut-off is the highest frequency at which any slider's spectrum (running median over five
bins) is still :data:`SIGNAL_TO_NOISE` (10) times above it, clamped to
[:data:`MIN_CUTOFF`, rate / 5]. Above it the encoder shows noise, not motion; below it the
filter passes the motion unchanged. The samples within :data:`TRIM_PERIODS` (6) periods of the
cut-off of either end (where the filter's start-up and padding disturb the accelerations) are
dropped.

Only the states are filtered, not the thrusts: the thrust's noise is white and averages out
in the least-squares fit, and filtering it would smear the Coulomb friction's sign changes
(a filtered sign is not the sign of the filtered speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.ndimage
import scipy.signal

from prs3opt.exceptions import KinematicsError
from prs3opt.identification.log import Log, LogError
from prs3opt.model.robot import Robot

__all__ = [
    "FILTER_ORDER",
    "SIGNAL_TO_NOISE",
    "MIN_CUTOFF",
    "TRIM_PERIODS",
    "CutoffChoice",
    "States",
    "choose_cutoff",
    "estimate_states",
]

#: Order of the Butterworth filter (run twice: zero phase, twice the attenuation).
FILTER_ORDER = 4
#: Ratio of the heights' spectrum to its noise floor that still counts as motion.
SIGNAL_TO_NOISE = 10.0
#: Lowest cut-off, Hz.
MIN_CUTOFF = 1.0
#: Periods of the cut-off frequency dropped at each end of the log (the filter's start-up and
#: its reflected padding disturb the second derivative there).
TRIM_PERIODS = 6.0


@dataclass(frozen=True)
class CutoffChoice:
    """The filter's cut-off and how it was chosen.

    Attributes
    ----------
    cutoff : float
        Cut-off frequency, Hz.
    noise_floor : float
        Median power spectral density of the heights above rate / 4, m^2/Hz.
    signal_band : float
        Highest frequency where the spectrum exceeds SIGNAL_TO_NOISE times the floor, Hz.
    method : str
        ``spectrum`` (chosen from the data) or ``given``.
    """

    cutoff: float
    noise_floor: float
    signal_band: float
    method: str

    def to_dict(self) -> dict[str, float | str]:
        """For report.json."""
        return {"cutoff_hz": self.cutoff, "noise_floor_m2_per_hz": self.noise_floor,
                "signal_band_hz": self.signal_band, "method": self.method,
                "rule": f"highest frequency where the Welch spectrum of the slider heights is"
                        f" {SIGNAL_TO_NOISE:g} times above its noise floor (median above"
                        f" rate/4), clamped to [{MIN_CUTOFF:g} Hz, rate/5]; Butterworth order"
                        f" {FILTER_ORDER}, forwards and backwards"}


@dataclass(frozen=True, eq=False)
class States:
    """Estimated platform motion at the kept samples.

    Attributes
    ----------
    index : numpy.ndarray of int, shape (M,)
        Rows of the log kept (the filter's ends dropped).
    t : numpy.ndarray, shape (M,)
        Times, s.
    q, dq, ddq : numpy.ndarray, shape (M, 3)
        Poses (z m, alpha rad, beta rad) and their first and second derivatives.
    cutoff : CutoffChoice
        The filter.
    """

    index: np.ndarray
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    cutoff: CutoffChoice


def choose_cutoff(H: np.ndarray, rate: float) -> CutoffChoice:
    """The low-pass cut-off for slider heights H (N, 3) sampled at ``rate`` (Hz).

    See the module's docstring for the rule.
    """
    x = np.asarray(H, dtype=float) - np.mean(H, axis=0)
    nper = int(max(64, min(1024, 2 ** math.floor(math.log2(max(x.shape[0] // 8, 1))))))
    f, p = scipy.signal.welch(x, fs=rate, axis=0, nperseg=min(nper, x.shape[0]))
    high = f > rate / 4
    floor = float(np.max(np.median(p[high], axis=0))) if high.any() else 0.0
    smooth = scipy.ndimage.median_filter(np.max(p, axis=1), size=5, mode="nearest")
    above = np.flatnonzero(smooth > SIGNAL_TO_NOISE * max(floor, 1e-300))
    band = float(f[above[-1]]) if above.size else MIN_CUTOFF
    cutoff = float(min(max(band, MIN_CUTOFF), rate / 5))
    return CutoffChoice(cutoff, floor, band, "spectrum")


def estimate_states(log: Log, robot: Robot, *, cutoff: float | None = None) -> States:
    """Poses and their derivatives from a log's encoder heights.

    Parameters
    ----------
    log : Log
        The log.
    robot : Robot
        The robot (its forward kinematics).
    cutoff : float, optional
        The filter's cut-off, Hz; default chosen from the data (:func:`choose_cutoff`).

    Returns
    -------
    States

    Raises
    ------
    LogError
        When the forward kinematics fails at a row, or the cut-off is not below the
        Nyquist frequency, or too few rows remain.
    """
    rate = log.rate
    if cutoff is None:
        choice = choose_cutoff(log.H, rate)
    else:
        if not (0 < cutoff < rate / 2):
            raise LogError(f"--cutoff {cutoff:g} Hz: allowed 0 < cutoff < {rate / 2:g} Hz"
                           f" (half the log's rate)")
        choice = CutoffChoice(float(cutoff), math.nan, math.nan, "given")
    try:
        fk = robot.forward_kinematics(log.H, mode="previous")
    except KinematicsError as exc:
        raise LogError(f"{log.source}: the slider heights have no pose: {exc}") from None
    sos = scipy.signal.butter(FILTER_ORDER, choice.cutoff, fs=rate, output="sos")
    q = scipy.signal.sosfiltfilt(sos, fk.q, axis=0)
    dt = 1.0 / rate
    dq = np.gradient(q, dt, axis=0)
    ddq = np.gradient(dq, dt, axis=0)
    trim = int(math.ceil(TRIM_PERIODS * rate / choice.cutoff)) + 2
    n = log.t.size
    if n - 2 * trim < 50:
        raise LogError(f"{log.source}: {n} rows are too few for a filter cut-off of"
                       f" {choice.cutoff:g} Hz ({trim} rows are dropped at each end)")
    keep = np.arange(trim, n - trim)
    return States(keep, log.t[keep], q[keep], dq[keep], ddq[keep], choice)
