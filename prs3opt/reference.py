"""Reference trajectories q_ref(t) = (z, alpha, beta) of an exercise, with exact derivatives.

Every reference is a CasADi expression of time, so its velocity, acceleration and jerk
come from automatic differentiation (exact, no finite differences). Types:

* :class:`ExpressionReference`: three expressions of ``t`` in the safe expression language;
* :class:`SineReference`: ``center + e(t) amplitude sin(2 pi t / period + phase)``;
* :class:`CircumductionReference`: an ellipse in (alpha, beta) with semi-axes (a, b);
* :class:`HoldReference`: a constant pose for a time;
* :class:`RampReference`: minimum-jerk point-to-point motion (zero velocity and
  acceleration at both ends);
* :class:`SequenceReference`: these one after the other.

``e(t)`` is an optional minimum-jerk fade-in and fade-out of the amplitude, so that an
oscillation can start and end at rest with zero acceleration.

Units: z in m, angles in rad, times in s.
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from prs3opt.exceptions import ConfigError
from prs3opt.expressions import to_casadi
from prs3opt.tape import Tape, TapeError

__all__ = [
    "KEPT_EVALUATIONS",
    "KEPT_SAMPLES",
    "TAPE_SAMPLES",
    "TAPE_BLOCK",
    "Reference",
    "Segment",
    "ExpressionReference",
    "SineReference",
    "CircumductionReference",
    "HoldReference",
    "RampReference",
    "SequenceReference",
    "WindowReference",
    "window",
    "minimum_jerk",
    "sequence",
    "JUNCTION_TOLERANCE",
]

#: Largest jump of position (m or rad) or velocity (m/s or rad/s) allowed where two parts
#: of a sequence meet.
JUNCTION_TOLERANCE = 1e-6
#: Evaluations a reference keeps (:meth:`Reference.evaluate`).
KEPT_EVALUATIONS = 8
#: Fewest samples of an evaluation that is kept.
KEPT_SAMPLES = 64
#: Fewest samples evaluated by the tape (fewer: CasADi's virtual machine, cheaper there).
TAPE_SAMPLES = 512
#: Samples of one block of the tape: its work vector holds a row of them per slot (63 MB for
#: the ankle-centred reference's 1921 slots); fewer blocks, less of NumPy's per-operation
#: overhead (inversion_eversion_anatomical plans in 3.8 s at 4096, 8.2 s at 1024).
TAPE_BLOCK = 4096

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class Segment:
    """A smooth piece of a reference: from ``start`` to ``end`` (s); ``hold``: the pose
    stands still over the whole piece."""

    start: float
    end: float
    hold: bool


def _faded(duration: float, fade: float) -> tuple[Segment, ...]:
    """The pieces of a faded oscillation: the envelope's fade-in, steady part, fade-out."""
    cuts = sorted({0.0, float(duration)} | {c for c in (fade, duration - fade)
                                           if 0.0 < c < duration})
    return tuple(Segment(a, b, False) for a, b in zip(cuts[:-1], cuts[1:], strict=True))


def minimum_jerk(tau: ca.SX) -> ca.SX:
    """The minimum-jerk blend 10 tau^3 - 15 tau^4 + 6 tau^5 of tau in [0, 1] (clipped)."""
    x = ca.fmin(ca.fmax(tau, 0.0), 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


def _envelope(t: ca.SX, duration: float, fade: float) -> ca.SX:
    """Amplitude envelope: 0 -> 1 over ``fade`` s at the start, 1 -> 0 at the end."""
    if fade <= 0.0:
        return ca.SX(1.0) + 0 * t
    return minimum_jerk(t / fade) * minimum_jerk((duration - t) / fade)


class Reference(ABC):
    """A reference motion q_ref(t) on [0, duration].

    Subclasses implement :meth:`expression`; everything else follows from it.
    """

    #: Duration of the reference, s.
    duration: float

    @abstractmethod
    def expression(self, t: ca.SX) -> ca.SX:
        """q_ref as a (3, 1) SX expression of the time symbol ``t`` (local time, s)."""

    @property
    def start(self) -> np.ndarray:
        """The pose at t = 0, (3,)."""
        return self.evaluate(np.array([0.0]))[0][0]

    @property
    def end(self) -> np.ndarray:
        """The pose at t = duration, (3,)."""
        return self.evaluate(np.array([self.duration]))[0][0]

    @cached_property
    def function(self) -> ca.Function:
        """``q_ref(t) -> (q, dq, ddq, dddq)``, each (3, 1); exact derivatives by AD."""
        t = ca.SX.sym("t")
        q = self.expression(t)
        dq = ca.jacobian(q, t)
        ddq = ca.jacobian(dq, t)
        dddq = ca.jacobian(ddq, t)
        return ca.Function(
            "q_ref", [t], [q, dq, ddq, dddq], ["t"], ["q", "dq", "ddq", "dddq"], {"cse": True}
        )

    def height_offset_expression(self, t: ca.SX) -> ca.SX:
        """z_off(t), m: the offset of the patient's ankle centre's height that the reference
        asks for (the ankle's target is its home position raised by it). For a reference of
        platform poses, its z; a reference about the ankle
        (:class:`prs3opt.model.ankle.PlatformReference`) gives its own."""
        return self.expression(t)[0]

    def height_offset(self, t: np.ndarray) -> np.ndarray:
        """z_off at times ``t`` (s), (N,), m (see :meth:`height_offset_expression`)."""
        return self.evaluate(t)[0][:, 0]

    def segments(self) -> tuple[Segment, ...]:
        """The reference's smooth pieces in its local time, in order.

        Within a piece the expression is analytic; where two pieces meet, the acceleration
        and the jerk may jump (the position and velocity do not). One piece by default.
        """
        return (Segment(0.0, float(self.duration), False),)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """q_ref and its first three derivatives at times ``t`` (s), each (N, 3).

        The last :data:`KEPT_EVALUATIONS` evaluations of at least :data:`KEPT_SAMPLES`
        samples are kept (by the samples' bytes) and given again as copies: the dense checks
        and the stages evaluate a reference more than once on the same samples, and an
        ankle-centred reference costs about 0.2 ms a sample on CasADi's virtual machine.
        From :data:`TAPE_SAMPLES` samples on, the expression's instructions run in NumPy
        over the samples (:class:`~prs3opt.tape.Tape`: 2.4 times faster on the ankle-centred
        reference at 9001 samples)."""
        t = np.atleast_1d(np.asarray(t, dtype=float)).reshape(-1)
        key = ""
        if t.size >= KEPT_SAMPLES:
            key = hashlib.sha256(t.tobytes()).hexdigest()
            kept = self._kept.get(key)
            if kept is not None:
                return tuple(x.copy() for x in kept)  # type: ignore[return-value]
        tape = self._tape if t.size >= TAPE_SAMPLES else None
        if tape is not None:
            parts = [tape(t[i:i + TAPE_BLOCK, None]) for i in range(0, t.size, TAPE_BLOCK)]
            values = tuple(np.zeros((t.size, 3)) for _ in range(4))
            for k, v in enumerate(values):  # each output's structural nonzeros, (3, 1)
                v[:, self.function.sparsity_out(k).row()] = np.vstack([p[k] for p in parts])
        else:
            out = self.function.map(t.size)(t.reshape(1, -1))
            values = tuple(np.asarray(o).T.reshape(t.size, 3) for o in out)
        if key:
            self._kept[key] = tuple(x.copy() for x in values)
            while len(self._kept) > KEPT_EVALUATIONS:
                self._kept.pop(next(iter(self._kept)))
        return values  # type: ignore[return-value]

    @cached_property
    def _kept(self) -> dict[str, tuple[np.ndarray, ...]]:
        return {}

    @cached_property
    def _tape(self) -> Tape | None:
        """:attr:`function`'s instructions run by NumPy (the same values as the virtual
        machine's, bit for bit: tests/test_tape.py), None where the tape cannot run it."""
        try:
            return Tape(self.function)
        except TapeError:
            return None


class _Oscillation:
    """What the periodic references share: ``cycles`` periods of ``period`` s, faded at both
    ends over ``fade`` s (the dataclasses using it declare those fields)."""

    period: float
    cycles: float
    fade: float
    duration: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", float(self.cycles * self.period))

    def segments(self) -> tuple[Segment, ...]:
        """The fade-in, the steady part and the fade-out (see :func:`_faded`)."""
        return _faded(self.duration, self.fade)


@dataclass(frozen=True, eq=False)
class ExpressionReference(Reference):
    """A reference given by three expressions of ``t`` (the foundation's ``motion:`` format).

    Parameters
    ----------
    duration : float
        Duration, s.
    z, alpha, beta : str or float
        Expressions of ``t``: m, rad, rad.
    where : str
        Where the expressions come from (file and key path), for error messages.
    """

    duration: float
    z: str | float = 0.0
    alpha: str | float = 0.0
    beta: str | float = 0.0
    where: str = "<reference>"

    def expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        parts = [
            to_casadi(getattr(self, k), {"t": t}, where=f"{self.where}.{k}")
            for k in ("z", "alpha", "beta")
        ]
        return ca.vertcat(*[p + 0 * t for p in parts])


@dataclass(frozen=True, eq=False)
class SineReference(_Oscillation, Reference):
    """``q(t) = center + e(t) amplitude sin(2 pi t / period + phase)`` per coordinate.

    Parameters
    ----------
    center, amplitude : tuple of float
        (z m, alpha rad, beta rad).
    period : float
        Period, s.
    cycles : float
        Number of periods; the duration is ``cycles * period``.
    phase : float
        Phase, rad.
    fade : float
        Minimum-jerk fade of the amplitude at both ends, s (0: none).
    """

    center: Pose
    amplitude: Pose
    period: float
    cycles: float = 1.0
    phase: float = 0.0
    fade: float = 0.0
    duration: float = field(init=False)

    def expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        env = _envelope(t, self.duration, self.fade)
        s = ca.sin(2.0 * np.pi * t / self.period + self.phase)
        return ca.vertcat(*[c + env * a * s for c, a in zip(self.center, self.amplitude,
                                                             strict=True)])


@dataclass(frozen=True, eq=False)
class CircumductionReference(_Oscillation, Reference):
    """An ellipse in (alpha, beta): ``alpha = c_a + e a sin(w t + phase)``,
    ``beta = c_b + e b cos(w t + phase)``, with ``w = +-2 pi / period``.

    Parameters
    ----------
    center : tuple of float
        (z m, alpha rad, beta rad) of the ellipse's centre.
    semi_axes : tuple of float
        (a, b): semi-axes along alpha and beta, rad.
    period, cycles, phase, fade
        As for :class:`SineReference` (s, -, rad, s).
    clockwise : bool
        Direction of travel in the (alpha, beta) plane drawn with alpha to the right and
        beta up (True: from the top of the ellipse alpha rises first, as the paper's
        alpha = 0.2 sin(pi t), beta = 0.2 cos(pi t); False: alpha falls first).
    """

    center: Pose
    semi_axes: tuple[float, float]
    period: float
    cycles: float = 1.0
    phase: float = 0.0
    fade: float = 0.0
    clockwise: bool = False
    duration: float = field(init=False)

    def expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        env = _envelope(t, self.duration, self.fade)
        w = (1.0 if self.clockwise else -1.0) * 2.0 * np.pi / self.period
        arg = w * t + self.phase
        a, b = self.semi_axes
        z0, a0, b0 = self.center
        return ca.vertcat(z0 + 0 * t, a0 + env * a * ca.sin(arg), b0 + env * b * ca.cos(arg))


@dataclass(frozen=True, eq=False)
class HoldReference(Reference):
    """A constant pose (z m, alpha rad, beta rad) held for ``duration`` s."""

    pose: Pose
    duration: float

    def segments(self) -> tuple[Segment, ...]:  # noqa: D102
        return (Segment(0.0, float(self.duration), True),)

    def expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        return ca.vertcat(*[p + 0 * t for p in self.pose])


@dataclass(frozen=True, eq=False)
class RampReference(Reference):
    """Minimum-jerk motion from ``start`` to ``end`` (poses) in ``duration`` s.

    Velocity and acceleration vanish at both ends; the jerk is 60 d / T^3 at the ends.
    """

    start_pose: Pose
    end_pose: Pose
    duration: float

    def expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        blend = minimum_jerk(t / self.duration)
        return ca.vertcat(*[a + (b - a) * blend for a, b in zip(self.start_pose, self.end_pose,
                                                                strict=True)])


@dataclass(frozen=True, eq=False)
class SequenceReference(Reference):
    """References played one after the other (each in its own local time).

    Raises
    ------
    ConfigError
        When position or velocity jumps by more than :data:`JUNCTION_TOLERANCE` where two
        parts meet (a plan could not follow such a reference at rest-to-rest limits).
    """

    parts: tuple[Reference, ...]
    where: str = "<reference>"
    duration: float = field(init=False)

    def __post_init__(self) -> None:
        if not self.parts:
            raise ConfigError(f"{self.where}: a sequence needs at least one part")
        object.__setattr__(self, "duration", float(sum(p.duration for p in self.parts)))
        self._check_junctions()

    @property
    def starts(self) -> np.ndarray:
        """Start time of each part, s."""
        return np.concatenate([[0.0], np.cumsum([p.duration for p in self.parts])[:-1]])

    def segments(self) -> tuple[Segment, ...]:
        """Every part's pieces, shifted to the sequence's time."""
        return tuple(Segment(float(t0 + g.start), float(t0 + g.end), g.hold)
                     for t0, part in zip(self.starts, self.parts, strict=True)
                     for g in part.segments())

    def _check_junctions(self) -> None:
        for k in range(1, len(self.parts)):
            prev, nxt = self.parts[k - 1], self.parts[k]
            a = [o[0] for o in prev.evaluate(np.array([prev.duration]))[:2]]
            b = [o[0] for o in nxt.evaluate(np.array([0.0]))[:2]]
            for what, x, y in (("position", a[0], b[0]), ("velocity", a[1], b[1])):
                jump = float(np.abs(x - y).max())
                if jump > JUNCTION_TOLERANCE:
                    raise ConfigError(
                        f"{self.where}.parts[{k}]: the {what} jumps by {jump:.4g} where part {k}"
                        f" starts (t = {self.starts[k]:.6g} s): end of part {k - 1} is"
                        f" {np.round(x, 6).tolist()}, start of part {k} is"
                        f" {np.round(y, 6).tolist()}; make the parts meet (a ramp or a fade)"
                    )

    def expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        starts = self.starts
        out = self.parts[-1].expression(t - starts[-1])
        for k in range(len(self.parts) - 2, -1, -1):
            piece = self.parts[k].expression(t - starts[k])
            out = ca.if_else(t < starts[k + 1], piece, out)
        return out


def sequence(parts: Sequence[Reference], *, where: str = "<reference>") -> Reference:
    """A single part as is, several as a :class:`SequenceReference`."""
    parts = tuple(parts)
    return parts[0] if len(parts) == 1 else SequenceReference(parts, where=where)


@dataclass(frozen=True, eq=False)
class WindowReference(Reference):
    """The part of a reference between two of its times, in a local time from 0.

    ``q(t) = base(offset + t)`` for t in [0, duration]: the pieces of the base that overlap
    the window, clipped and shifted (:meth:`segments`), and the base's height offset
    (:meth:`height_offset_expression`) likewise. The planner hurries the runs of a schedule
    one at a time on such windows (:mod:`prs3opt.schedule`).

    Parameters
    ----------
    base : Reference
        The whole reference.
    offset : float
        The window's start in the base's time, s.
    duration : float
        The window's length, s.
    """

    base: Reference
    offset: float
    duration: float

    def __post_init__(self) -> None:
        if not (0.0 <= self.offset and self.duration > 0.0
                and self.offset + self.duration <= self.base.duration * (1 + 1e-12) + 1e-12):
            raise ValueError(f"window [{self.offset!r}, {self.offset + self.duration!r}] s is"
                             f" not within the reference's [0, {self.base.duration!r}] s")

    def expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        return self.base.expression(t + self.offset)

    def height_offset_expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        return self.base.height_offset_expression(t + self.offset)

    def height_offset(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        return self.base.height_offset(np.asarray(t, dtype=float) + self.offset)

    def segments(self) -> tuple[Segment, ...]:
        """The base's pieces that overlap the window, clipped to it, in local time."""
        a, b = self.offset, self.offset + self.duration
        out = []
        for g in self.base.segments():
            lo, hi = max(g.start, a), min(g.end, b)
            if hi - lo > 1e-12 * max(self.duration, 1.0):
                out.append(Segment(float(lo - a), float(hi - a), g.hold))
        if not out:
            return (Segment(0.0, float(self.duration), False),)
        out[0] = Segment(0.0, out[0].end, out[0].hold)
        out[-1] = Segment(out[-1].start, float(self.duration), out[-1].hold)
        return tuple(out)


def window(reference: Reference, start: float, end: float) -> WindowReference:
    """The part of ``reference`` between its times ``start`` and ``end`` (s), in a local
    time from 0 (:class:`WindowReference`; a window of a window is one window of the base)."""
    if isinstance(reference, WindowReference):
        return WindowReference(reference.base, reference.offset + float(start),
                               float(end) - float(start))
    return WindowReference(reference, float(start), float(end) - float(start))
