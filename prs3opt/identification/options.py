"""Default options of identification and excitation (a light module: the command line reads
these without importing the numerical code)."""

__all__ = [
    "DEFAULT_HOLDOUT",
    "MAX_RELATIVE_ERROR",
    "DEFAULT_PERIOD",
    "DEFAULT_HARMONICS",
    "DEFAULT_DURATION",
    "MAX_DURATION",
    "DEFAULT_MAX_ITER",
]

#: Fraction of the log (its end) held out of the fit to test the prediction.
DEFAULT_HOLDOUT = 0.2
#: Largest relative standard error (of the parameter's scale) of an identified parameter.
MAX_RELATIVE_ERROR = 0.1
#: Period of the excitation, s.
DEFAULT_PERIOD = 7.5
#: Harmonics of the excitation's Fourier series.
DEFAULT_HARMONICS = 6
#: Duration of the excitation (the log's length), s.
DEFAULT_DURATION = 30.0
#: Longest excitation, s.
MAX_DURATION = 60.0
#: IPOPT iterations of the excitation design.
DEFAULT_MAX_ITER = 150
