"""A session's timeline as one trajectory and one reference.

A session (:mod:`prs3opt.session`) is planned repetition by repetition; its timeline is a
tuple of :class:`Segment` (planned repetitions and rests at the rest pose). Here that
timeline becomes what the dense check (:func:`prs3opt.verify.verify`) and the stream
(:func:`prs3opt.pipeline.stream_for`) take of a single plan: a trajectory
(:class:`SessionTrajectory`, each repetition sampled as its transcription integrates it,
each rest the held pose) and its reference (:class:`JoinedReference`, the repetitions'
references one after the other, with the height offset and the foot orientation of the
patient's ankle, :mod:`prs3opt.model.ankle`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import casadi as ca
import numpy as np

from prs3opt.model.ankle import platform_rotations
from prs3opt.reference import Reference

if TYPE_CHECKING:
    from prs3opt.plan import Plan

__all__ = ["Segment", "SessionTrajectory", "JoinedReference", "segment_trajectory"]


@dataclass(frozen=True)
class Segment:
    """A part of the session timeline: a planned repetition or a rest at the rest pose.

    Times in s: ``start`` on the session clock; ``ref_start`` on the joined reference's clock.
    """

    kind: Literal["repetition", "rest"]
    start: float
    duration: float
    ref_start: float
    ref_duration: float
    item: int | None = None
    repetition: int | None = None
    scale: float = 1.0
    plan: Plan | None = field(default=None, repr=False)
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)


class _HoldTrajectory:
    """A pose held still (a rest): zero rates."""

    def __init__(self, pose: np.ndarray, duration: float) -> None:
        self.pose, self.duration = pose, duration

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        n = np.asarray(t).size
        z = np.zeros((n, 3))
        return np.tile(self.pose, (n, 1)), z, z.copy(), z.copy()


class SessionTrajectory:
    """The whole session as one trajectory (duck-typed as the planner's trajectories).

    Each plan segment is sampled exactly as its transcription integrates it, each rest as
    the constant rest pose; ``progress`` maps session time to the joined reference's time.
    """

    def __init__(self, segments: tuple[Segment, ...]) -> None:
        self.segments = segments
        last = segments[-1]
        self.duration = last.start + last.duration
        self._starts = np.array([s.start for s in segments])

    def _index(self, t: np.ndarray) -> np.ndarray:
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)
        return np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0,
                       len(self.segments) - 1), t

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """q, dq, ddq, dddq at t (s), each (len(t), 3)."""
        k, t = self._index(t)
        out = [np.zeros((t.size, 3)) for _ in range(4)]
        for i, seg in enumerate(self.segments):
            m = k == i
            if not m.any():
                continue
            for o, v in zip(out, segment_trajectory(seg).sample(t[m] - seg.start),
                            strict=True):
                o[m] = v
        return tuple(out)

    def progress(self, t: np.ndarray) -> np.ndarray:
        """The joined reference's time reached at session time t, s."""
        k, t = self._index(t)
        out = np.empty(t.size)
        for i, seg in enumerate(self.segments):
            m = k == i
            if not m.any():
                continue
            local = t[m] - seg.start
            if seg.plan is not None:
                local = seg.plan.solution.trajectory.progress(local)
            out[m] = seg.ref_start + np.clip(local, 0.0, seg.ref_duration)
        return out


@dataclass(frozen=True, eq=False)
class JoinedReference(Reference):
    """The items' references and the rests, one after the other (no junction check: every
    part starts and ends at the common rest pose, at rest, as the session checks).
    ``rest_offset``: the rests' height offset, m (default: the first repetition's at its
    start; needed for a part of a session that holds no repetition)."""

    segments: tuple[Segment, ...]
    duration: float = field(init=False)
    rest_offset: float | None = None

    def __post_init__(self) -> None:
        last = self.segments[-1]
        object.__setattr__(self, "duration", last.ref_start + last.ref_duration)

    def _part(self, seg: Segment) -> Reference | None:
        return seg.plan.problem.reference if seg.plan is not None else None

    def expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        out = ca.DM(self.segments[-1].pose) + 0 * t
        for seg in reversed(self.segments):
            ref = self._part(seg)
            piece = (ref.expression(t - seg.ref_start) if ref is not None
                     else ca.DM(seg.pose) + 0 * t)
            out = ca.if_else(t < seg.ref_start + seg.ref_duration, piece, out)
        return out

    def height_offset_expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        out = ca.SX(self._rest_offset) + 0 * t
        for seg in reversed(self.segments):
            ref = self._part(seg)
            piece = (ca.SX(self._rest_offset) + 0 * t if ref is None
                     else ref.height_offset_expression(t - seg.ref_start))
            out = ca.if_else(t < seg.ref_start + seg.ref_duration, piece, out)
        return out

    @property
    def _rest_offset(self) -> float:  # the rests': the first repetition's at its start
        if self.rest_offset is not None:
            return float(self.rest_offset)
        ref = next(self._part(s) for s in self.segments if s.plan is not None)
        return float(ref.height_offset(np.array([0.0]))[0])

    def _per_part(self, t: np.ndarray, of: Any, rest: Any) -> list[tuple[np.ndarray, Any]]:
        """(mask, values) per part at reference times t: ``of(reference, local times)``
        for a repetition, ``rest(segment, n)`` for a rest."""
        t = np.atleast_1d(np.asarray(t, dtype=float)).reshape(-1)
        starts = np.array([s.ref_start for s in self.segments])
        k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.segments) - 1)
        out = []
        for i, seg in enumerate(self.segments):
            m = k == i
            if m.any():
                ref = self._part(seg)
                out.append((m, rest(seg, int(m.sum())) if ref is None else
                            of(ref, np.clip(t[m] - seg.ref_start, 0.0, ref.duration))))
        return out

    def height_offset(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        t = np.atleast_1d(np.asarray(t, dtype=float)).reshape(-1)
        out = np.zeros(t.size)
        for m, v in self._per_part(t, lambda ref, u: ref.height_offset(u),
                                   lambda seg, n: np.full(n, self._rest_offset)):
            out[m] = v
        return out

    def foot_rotations(self, t: np.ndarray) -> np.ndarray | None:
        """The foot's orientation each part asks for (N, 3, 3): the platform's own where a
        part is in platform angles or a rest; None when no part is anatomical."""
        if all(getattr(self._part(s), "axes", None) is None for s in self.segments):
            return None

        def of(ref: Reference, u: np.ndarray) -> np.ndarray:
            foot = getattr(ref, "foot_rotations", lambda _u: None)(u)
            return platform_rotations(ref.evaluate(u)[0]) if foot is None else foot

        out = np.zeros((np.size(t), 3, 3))
        for m, v in self._per_part(t, of, lambda seg, n: np.repeat(
                platform_rotations(np.asarray([seg.pose])), n, axis=0)):
            out[m] = v
        return out

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """q_ref and its derivatives at reference times t (s), each (N, 3), per part."""
        t = np.atleast_1d(np.asarray(t, dtype=float)).reshape(-1)
        starts = np.array([s.ref_start for s in self.segments])
        k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.segments) - 1)
        out = [np.zeros((t.size, 3)) for _ in range(4)]
        for i, seg in enumerate(self.segments):
            m = k == i
            if not m.any():
                continue
            ref = self._part(seg)
            if ref is None:
                out[0][m] = seg.pose
                continue
            local = np.clip(t[m] - seg.ref_start, 0.0, ref.duration)
            for o, v in zip(out, ref.evaluate(local), strict=True):
                o[m] = v
        return tuple(out)  # type: ignore[return-value]




def segment_trajectory(seg: Segment) -> Any:
    """The trajectory of one segment: its plan's (as its transcription integrates it), or
    the rest pose held for the rest's duration."""
    return (seg.plan.solution.trajectory if seg.plan is not None
            else _HoldTrajectory(np.asarray(seg.pose), seg.duration))
