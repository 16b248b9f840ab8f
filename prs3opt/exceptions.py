"""Exceptions raised by prs3opt, each carrying its context in the user's words."""

from __future__ import annotations

__all__ = [
    "Prs3Error",
    "ConfigError",
    "KinematicsError",
    "WorkspaceError",
    "InfeasiblePlan",
    "VerificationError",
    "SetpointError",
    "OutputError",
]


class Prs3Error(Exception):
    """Base class of every error prs3opt raises on purpose."""


class ConfigError(Prs3Error, ValueError):
    """A configuration file or value is invalid.

    The message names the file, the key path, the offending value and what is allowed.
    """


class OutputError(ConfigError):
    """An output folder or file cannot be written (it is a file, lies under a file, holds
    files prs3opt did not write, or the disk refuses: full, read-only, no permission).

    The destination is left as it was. The command line exits with status 2, as for any
    other option it cannot use.
    """


class KinematicsError(Prs3Error):
    """A kinematic computation (such as forward kinematics) did not converge."""


class WorkspaceError(Prs3Error):
    """A pose of a motion lies outside the robot's workspace or limits.

    Attributes
    ----------
    index : int or None
        Index of the first offending sample.
    time : float or None
        Time of that sample, s.
    condition : str
        Name of the violated condition.
    excess : float
        By how much the condition fails, in the condition's unit.
    """

    def __init__(
        self,
        message: str,
        *,
        index: int | None = None,
        time: float | None = None,
        condition: str = "",
        excess: float = float("nan"),
    ) -> None:
        super().__init__(message)
        self.index = index
        self.time = time
        self.condition = condition
        self.excess = excess


class InfeasiblePlan(Prs3Error):
    """An exercise cannot be planned within the limits.

    Attributes
    ----------
    limit : str
        The limit that cannot be met.
    details : dict
        Where and by how much (sample, pose, value, bound) or the solver's status and statistics.
    """

    def __init__(self, message: str, *, limit: str = "", details: dict | None = None) -> None:
        super().__init__(message)
        self.limit = limit
        self.details = dict(details or {})


class VerificationError(Prs3Error):
    """A trajectory failed the dense re-check against the limits and must not be exported."""

    def __init__(self, message: str, *, violations: list | None = None) -> None:
        super().__init__(message)
        self.violations = list(violations or [])


class SetpointError(VerificationError):
    """The setpoint stream of a verified plan could not be made (Ruckig failed, or the
    stream did not reach the plan's final state); nothing is exported."""
