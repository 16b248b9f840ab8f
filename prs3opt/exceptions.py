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
        The limit that cannot be met (a key of :data:`prs3opt.limits.LIMITS`, or
        ``solver`` when IPOPT failed).
    required : float
        What the whole exercise needs of that limit, in the limit's SI unit (its peak
        requirement over the whole reference: the largest force, the lowest slider height,
        the platform speed the exercise needs within ``max_stretch``); NaN when unknown.
    suggestions : list of str
        The smallest changes that make the exercise plan, each one machine-readable phrase
        ``NAME >= VALUE UNIT`` (``<=`` for a lower limit or an amplitude), in the units
        users write: ``force_max >= 52.4 N``, ``stroke_min <= 99.85 mm``,
        ``amplitude <= 87.3 %``. Every phrase is needed (one per violated limit).
    details : dict
        Where and by how much (sample, time, pose, value, bound, excess, and every violated
        limit under ``requirements``) or the solver's status, statistics and the limits
        active at its last iterate.
    """

    def __init__(self, message: str, *, limit: str = "", details: dict | None = None,
                 required: float = float("nan"), suggestions: list[str] | None = None
                 ) -> None:
        super().__init__(message)
        self.limit = limit
        self.details = dict(details or {})
        self.required = float(required)
        self.suggestions = list(suggestions or [])

    def to_dict(self) -> dict:
        """A JSON-ready summary: ``limit``, ``required`` (None when unknown),
        ``suggestions`` and the message."""
        req = self.required if self.required == self.required else None
        return {"limit": self.limit, "required": req, "suggestions": list(self.suggestions),
                "message": str(self)}


class VerificationError(Prs3Error):
    """A trajectory failed the dense re-check against the limits and must not be exported."""

    def __init__(self, message: str, *, violations: list | None = None) -> None:
        super().__init__(message)
        self.violations = list(violations or [])


class SetpointError(VerificationError):
    """The setpoint stream of a verified plan could not be made (Ruckig failed, or the
    stream did not reach the plan's final state); nothing is exported."""
