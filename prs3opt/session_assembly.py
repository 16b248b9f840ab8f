"""A session assembled from its distinct parts: each computed once, copied where it recurs.

A session (:mod:`prs3opt.session`) repeats a few distinct repetitions many times, joined at
rest at one pose. Its timeline puts every repetition's start on a control cycle
(:func:`on_cycle`), so that it can be cut into *slots* (:func:`session_slots`): a repetition
with the rest up to the next cycle after its end, or a rest of whole cycles. Two slots with
the same parts (the same plan, the same rest) are the same motion on their own clocks, and
every slot starts and ends at rest at the rest pose, so that:

* the dense samples of the session (:func:`session_dense`) are each distinct slot's
  samples (:func:`prs3opt.verify.sample_dense` on the slot's own grid, every model quantity
  evaluated once per distinct slot) copied to each of its occurrences, with the time and
  the reference's progress shifted; the session's grid is the slots' grids joined, at
  least the session's rate everywhere, and every limit is judged on the whole, joins
  included (:func:`prs3opt.verify.dense_margins`);
* the setpoint stream (:func:`session_stream`) is each distinct slot's Ruckig stream, made
  and re-checked once from rest, copied likewise: a stream that follows its plan exactly
  (no lagging cycle) ends at rest on the slot's last state, which is the state the next slot
  starts from; that is checked at every join (:data:`STATE_TOLERANCE`), and the stream is
  made the direct way, over the whole session, where it does not hold. The safe stop is
  computed from every setpoint of the assembled stream.

With a load that depends on time (a wrench over the session's clock) nothing recurs, and the
session is computed the direct way (:func:`direct_dense`, and the stream over the whole).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from prs3opt.exceptions import VerificationError
from prs3opt.limits import Margin
from prs3opt.session_trajectory import JoinedReference, Segment, SessionTrajectory
from prs3opt.verify import DenseTrajectory, dense_grid, sample_dense, with_ankle

__all__ = ["STATE_TOLERANCE", "Slot", "Assembled", "AssembledDense", "AssembledSetpoints",
           "JOIN_FIELDS", "on_cycle", "session_slots", "slot_problem", "direct_dense",
           "session_dense", "session_margins", "session_ankle_report",
           "session_stream", "merge_margins", "merge_stops"]

#: Largest difference (m, m/s, m/s^2) between a slot's last setpoint and the next slot's
#: first accepted for the copies to be exact: both are the rest state, computed twice.
STATE_TOLERANCE = 1e-12


def on_cycle(t: float, rate: float) -> float:
    """The first control-cycle time k / rate at or after ``t`` (s; within 1e-6 of a cycle
    counts as on it)."""
    n = t * rate
    k = round(n)
    if abs(n - k) > 1e-6:
        k = math.ceil(n)
    return k / rate


@dataclass(frozen=True)
class Slot:
    """A part of the session between two control cycles, at rest at both ends.

    Attributes
    ----------
    key : tuple
        Equal for slots with the same parts (the same plans and rests, on their own clock).
    start, duration : float
        On the session clock, s: k / rate and n / rate for whole cycles k and n (the
        duration the same float wherever the slot recurs).
    ref_start : float
        On the joined reference's clock, s.
    segments : tuple of Segment
        The slot's parts on its own clock (from 0).
    """

    key: tuple
    start: float
    duration: float
    ref_start: float
    segments: tuple[Segment, ...]


def _cycle(t: float, rate: float) -> int:
    return round(on_cycle(t, rate) * rate)


def session_slots(segments: tuple[Segment, ...], rate: float) -> tuple[Slot, ...]:
    """The session's timeline cut at every repetition's start and at the first control
    cycle (``rate``, Hz) after each repetition's end."""
    end = segments[-1].start + segments[-1].duration
    cuts = {0, _cycle(end, rate)}
    for s in segments:
        if s.kind == "repetition":
            cuts |= {_cycle(s.start, rate), _cycle(s.start + s.duration, rate)}
    cuts_s = sorted(cuts)
    starts = np.array([s.start for s in segments])
    ends = starts + np.array([s.duration for s in segments])
    slots = []
    for a, b in zip(cuts_s[:-1], cuts_s[1:], strict=True):
        lo, hi = a / rate, b / rate
        parts, key = [], []
        ref0 = None
        first = max(int(np.searchsorted(ends, lo, side="left")) - 1, 0)
        last = int(np.searchsorted(starts, hi, side="right")) + 1
        for s in segments[first:last]:
            s0, s1 = max(s.start, lo), min(s.start + s.duration, hi)
            if s1 - s0 <= 1e-12 * max(1.0, hi):
                continue
            ref_at = s.ref_start + (s0 - s.start if s.plan is None else 0.0)
            ref0 = ref_at if ref0 is None else ref0
            local = dataclasses.replace(
                s, start=s0 - lo, duration=s1 - s0 if s.plan is None else s.duration,
                ref_start=ref_at - ref0,
                ref_duration=(s1 - s0) if s.plan is None else s.ref_duration)
            parts.append(local)
            key.append((s.kind, id(s.plan), s.scale, round(local.start, 9),
                        round(local.duration, 9)))
        if not parts:
            continue
        slots.append(Slot((b - a, *key), lo, (b - a) / rate, float(ref0), tuple(parts)))
    return tuple(slots)


def _rest_offset(segments: tuple[Segment, ...]) -> float:
    """The rests' height offset of the whole session (its first repetition's at its start)."""
    ref = next((s.plan.problem.reference for s in segments if s.plan is not None), None)
    return 0.0 if ref is None else float(ref.height_offset(np.array([0.0]))[0])


def slot_problem(problem: Any, slot: Slot, rest_offset: float) -> Any:
    """The session's problem with the slot's own reference (its parts on its own clock)."""
    return dataclasses.replace(problem, reference=JoinedReference(slot.segments,
                                                                  rest_offset=rest_offset))


def _grid(slot: Slot, rate: float) -> np.ndarray:
    return dense_grid(slot.duration, rate)


def _keep(i: int, n: int) -> slice:
    """Each slot's samples but its last (the next slot's first), the last slot's all."""
    return slice(None) if i == n - 1 else slice(0, -1)


class Assembled:
    """A whole-session table made of its distinct parts' arrays copied in order, each
    column joined only when it is read (so that the session's memory is its distinct parts,
    not its length).

    Parameters
    ----------
    parts : list
        The distinct parts (objects with array attributes, one row per sample).
    order : list of (int, float, float)
        Per slot of the session, in order: its part, its start on the session clock (s)
        and on the reference's clock (s), added to the ``t`` and ``progress`` columns.
    """

    #: The array attributes.
    FIELDS: tuple[str, ...] = ()

    def __init__(self, parts: list[Any], order: list[tuple[int, float, float]]) -> None:
        self.parts, self.order = parts, order

    def __getattr__(self, name: str) -> Any:
        if name in type(self).FIELDS and "parts" in self.__dict__:
            return self.column(name)
        raise AttributeError(name)

    def _pieces(self, name: str) -> list[np.ndarray] | None:
        n, out = len(self.order), []
        for i, (k, dt, dp) in enumerate(self.order):
            v = getattr(self.parts[k], name)
            if v is None:
                return None
            v = v[_keep(i, n)]
            out.append(v + dt if name == "t" else v + dp if name == "progress" else v)
        return out

    def column(self, name: str) -> np.ndarray | None:
        """One column over the whole session (None where the parts have none)."""
        pieces = self._pieces(name)
        return None if pieces is None else np.concatenate(pieces)

    def take(self, index: np.ndarray) -> dict[str, np.ndarray | None]:
        """Every column at the given whole-session sample indices (for figures)."""
        out = {}
        for name in type(self).FIELDS:
            col = self.column(name)
            out[name] = None if col is None else col[index]
        return out

    def chunks(self, names: tuple[str, ...]) -> Any:
        """The columns ``names`` slot by slot, in order (dicts of arrays, times shifted):
        the whole session without joining it."""
        for k, keep, dt, dp in self.spans():
            part = self.parts[k]
            out = {}
            for n in names:
                v = getattr(part, n)
                out[n] = None if v is None else (
                    v[keep] + dt if n == "t" else v[keep] + dp if n == "progress" else v[keep])
            yield out

    def spans(self) -> list[tuple[int, slice, float, float]]:
        """Per slot, in order: its part, the rows of the part it contributes, and its
        time and progress shifts (s)."""
        n = len(self.order)
        return [(k, _keep(i, n), dt, dp) for i, (k, dt, dp) in enumerate(self.order)]


class AssembledDense(Assembled):
    """The whole session's dense samples (:class:`~prs3opt.verify.DenseTrajectory`'s
    attributes, joined on access) from its distinct slots' samples."""

    FIELDS = tuple(f.name for f in dataclasses.fields(DenseTrajectory))

    def take(self, index: np.ndarray) -> DenseTrajectory:  # type: ignore[override]
        """The samples at the given whole-session indices, as a DenseTrajectory."""
        return DenseTrajectory(**super().take(index))

    def materialize(self) -> DenseTrajectory:
        """The whole session's samples as one DenseTrajectory (as much memory as its
        length)."""
        return DenseTrajectory(**{n: self.column(n) for n in self.FIELDS})


class AssembledSetpoints(Assembled):
    """The session's verified setpoint stream (duck-typed as
    :class:`~prs3opt.stream.Setpoints`: the same attributes and methods, its arrays
    joined on access) from its distinct slots' streams."""

    FIELDS = ("t", "H", "dH", "ddH", "dddH", "F", "thrust", "q", "dq", "ddq")

    def __init__(self, parts: list[Any], order: list[tuple[int, float, float]],
                 deviation: Any, margins: dict[str, Margin]) -> None:
        super().__init__(parts, order)
        first = parts[0]
        self.deviation, self.margins = deviation, margins
        self.rate, self.limits, self.load, self.lagging = (first.rate, first.limits,
                                                           first.load, 0)

    @property
    def header(self) -> list[str]:
        """Column names of :meth:`to_table`."""
        return self.parts[0].header

    def to_table(self) -> tuple[list[str], np.ndarray]:
        """The whole stream as (header, data (N, 22)) (see ``Setpoints.to_table``)."""
        from prs3opt.stream import Setpoints

        return Setpoints.to_table(self)  # type: ignore[arg-type]

    def to_dataframe(self) -> Any:
        """The whole stream as a :class:`pandas.DataFrame` (``Setpoints.to_dataframe``)."""
        from prs3opt.stream import Setpoints

        return Setpoints.to_dataframe(self)  # type: ignore[arg-type]

    def summary(self) -> dict[str, Any]:
        """Samples, rate, duration, deviation and margins, for report.json."""
        from prs3opt.stream import Setpoints

        return Setpoints.summary(self)  # type: ignore[arg-type]

    def __repr__(self) -> str:
        """One line, as ``Setpoints``'s."""
        from prs3opt.stream import Setpoints

        return Setpoints.__repr__(self)  # type: ignore[arg-type]


def session_dense(problem: Any, segments: tuple[Segment, ...], slots: tuple[Slot, ...],
                  rate: float, *, reuse: bool = True) -> tuple[DenseTrajectory, int]:
    """The whole session's dense samples, each distinct slot sampled once.

    Parameters
    ----------
    problem : OcpProblem
        The session's problem (its reference the joined one).
    segments, slots
        The timeline and its slots (:func:`session_slots`).
    rate : float
        Dense rate, Hz.
    reuse : bool
        False: sample every slot, recurring or not (for the proof that copies are exact).

    Returns
    -------
    DenseTrajectory, int
        The samples (with the patient's ankle, :func:`prs3opt.verify.with_ankle`) and the
        number of slots sampled.
    """
    offset = _rest_offset(segments)
    index: dict[tuple, int] = {}
    parts: list[DenseTrajectory] = []
    order = []
    for i, slot in enumerate(slots):
        key = slot.key if reuse else (i,)
        if key not in index:
            sub = slot_problem(problem, slot, offset)
            index[key] = len(parts)
            parts.append(with_ankle(sub, sample_dense(sub, SessionTrajectory(slot.segments),
                                                      rate, times=_grid(slot, rate))))
        order.append((index[key], slot.start, slot.ref_start))
    return AssembledDense(parts, order), len(parts)


#: The dense quantities that must agree where two slots meet for the copies to be exact.
JOIN_FIELDS = ("q", "dq", "ddq", "H", "dH", "ddH", "F")


def session_margins(problem: Any, dense: Any) -> dict[str, Margin] | None:
    """Every limit's smallest margin over the whole session, from its distinct parts.

    Each distinct slot is judged once (:func:`prs3opt.verify.dense_margins`, its own last
    sample and its last step included); where two slots meet, the last sample of one is
    the first of the next (checked for every join, :data:`JOIN_FIELDS` within
    :data:`STATE_TOLERANCE` relative to their scale), so that every sample and every step of
    the whole session is one of a part's, and the whole's margins are the parts' smallest
    (:func:`merge_margins`). ``rest_at_ends`` is judged on the session's own ends. None
    when a join does not hold (then judge the whole, :func:`prs3opt.verify.dense_margins`).
    """
    from prs3opt.limits import margin_of
    from prs3opt.verify import dense_margins

    spans = dense.spans()
    parts = dense.parts
    for (ka, *_a), (kb, *_b) in zip(spans[:-1], spans[1:], strict=True):
        a, b = parts[ka], parts[kb]
        for f in JOIN_FIELDS:
            x, y = getattr(a, f), getattr(b, f)
            if np.abs(x[-1] - y[0]).max() > STATE_TOLERANCE * max(1.0, float(np.abs(x).max())):
                return None
    own = [{k: m for k, m in dense_margins(p, problem.limits, problem.rom,
                                           problem.ankle).items() if k != "rest_at_ends"}
           for p in parts]
    offsets = np.cumsum([0] + [parts[k].t[keep].size for k, keep, _dt, _dp in spans[:-1]])
    out = merge_margins([(own[k], dt, int(o)) for (k, _keep, dt, _dp), o in
                         zip(spans, offsets, strict=True)])
    first, last = parts[spans[0][0]], parts[spans[-1][0]]
    ends = np.abs(np.vstack([first.dq[[0]], last.dq[[-1]], first.ddq[[0]], last.ddq[[-1]]]))
    t0, t1 = float(first.t[0] + spans[0][2]), float(last.t[-1] + spans[-1][2])
    out["rest_at_ends"] = margin_of("rest_at_ends", ends.max(axis=1), 0.0,
                                    np.array([t0, t1, t0, t1]))
    return out


def _merge_stats(parts: list[tuple[dict[str, Any], int]]) -> dict[str, float]:
    """``max`` and ``rms`` over parts of n samples each (the earliest largest wins)."""
    n = sum(c for _, c in parts)
    best = max(parts, key=lambda p: p[0]["max"])[0]  # max keeps the first of equals
    out = {"max": best["max"], "rms": float(np.sqrt(sum(c * p["rms"] ** 2
                                                           for p, c in parts) / n))}
    if "time" in best:
        out["time"] = best["time"]
    return out


def session_ankle_report(problem: Any, dense: Any) -> dict[str, Any]:
    """:func:`prs3opt.model.ankle.ankle_report` of a whole session, from its distinct parts
    (each part's report made once, on its first occurrence's clock, and merged over the
    copies: largest, root mean square over every sample, the time of the first largest);
    the direct report for samples that are not assembled."""
    from prs3opt.model.ankle import ankle_report

    if not hasattr(dense, "spans"):
        return ankle_report(problem, dense)
    own: dict[tuple[int, int], tuple[dict[str, Any], float]] = {}
    parts = []
    for k, keep, dt, dp in dense.spans():
        p = dense.parts[k]
        n = p.t[keep].size
        if (k, n) not in own:
            view = DenseTrajectory(**{f.name: None if getattr(p, f.name) is None else
                                      getattr(p, f.name)[keep] for f in
                                      dataclasses.fields(p)})
            view = dataclasses.replace(view, t=view.t + dt, progress=view.progress + dp)
            own[(k, n)] = (ankle_report(problem, view), dt)
        rep, first = own[(k, n)]
        parts.append((rep, n, dt - first))
    if not parts or not parts[0][0]:
        return {}
    out = parts[0][0]

    def shifted(key: str, sub: str | None = None) -> list[tuple[dict[str, Any], int]]:
        got = []
        for rep, n, shift in parts:
            d = rep[key] if sub is None else rep[key][sub]
            got.append(({**d, "time": d["time"] + shift} if "time" in d else d, n))
        return got

    mis = dict(out["ankle_misalignment"])
    mis.update(_merge_stats(shifted("ankle_misalignment")))
    for sub in ("horizontal", "vertical"):
        mis[sub] = _merge_stats(shifted("ankle_misalignment", sub))
    mis["directions"] = {d: max(rep["ankle_misalignment"]["directions"][d]
                                for rep, _n, _s in parts) for d in mis["directions"]}
    result = {**out, "ankle_misalignment": mis}
    if "foot_orientation" in out:
        result["foot_orientation"] = {**out["foot_orientation"],
                                      **_merge_stats(shifted("foot_orientation"))}
    return result


def direct_dense(problem: Any, segments: tuple[Segment, ...], slots: tuple[Slot, ...],
                 rate: float) -> DenseTrajectory:
    """The whole session's dense samples computed the direct way: every sample of the
    session's grid (the slots' grids joined) from the whole session's trajectory."""
    times = np.concatenate([_grid(s, rate)[_keep(i, len(slots))] + s.start
                            for i, s in enumerate(slots)])
    return with_ankle(problem, sample_dense(problem, SessionTrajectory(segments), rate,
                                            times=times))


def merge_margins(parts: list[tuple[dict[str, Margin], float, int]]) -> dict[str, Margin]:
    """Every limit's smallest margin over parts checked on their own: (margins, time
    offset s, sample offset) each, in time order; the earliest worst sample wins a tie, and
    the counts of samples beyond the bound add up."""
    out: dict[str, Margin] = {}
    for margins, dt, di in parts:
        for name, m in margins.items():
            m = dataclasses.replace(m, time=m.time + dt, index=m.index + di)
            old = out.get(name)
            if old is None or m.margin < old.margin:
                out[name] = dataclasses.replace(m, count=m.count + (old.count if old else 0))
            else:
                out[name] = dataclasses.replace(old, count=old.count + m.count)
    return out


def session_stream(problem: Any, dense: DenseTrajectory, segments: tuple[Segment, ...],
                   slots: tuple[Slot, ...], *, reuse: bool = True,
                   stream: Callable[..., Any] | None = None) -> tuple[Any, Any, int]:
    """The session's verified setpoint stream and safe stop, each distinct slot streamed
    once; None (and the slots streamed) where a slot's stream lags its plan or its ends are
    not the rest state of its neighbours (then the stream is made over the whole session).

    ``stream``: the function making a stream (default
    :func:`prs3opt.pipeline.stream_for`).

    Returns
    -------
    Setpoints or None, SafeStopEnvelope or None, int
    """
    from prs3opt.pipeline import stream_for, stream_limits

    stream = stream or stream_for
    from prs3opt.stream.setpoints import Deviation

    limits = stream_limits(problem.limits, dense)
    offset = _rest_offset(segments)
    cache: dict[tuple, Any] = {}
    for i, slot in enumerate(slots):
        key = slot.key if reuse else (i,)
        if key in cache:
            continue
        sub = slot_problem(problem, slot, offset)
        traj = SessionTrajectory(slot.segments)
        grid = _grid(slot, 1000.0)
        d = with_ankle(sub, sample_dense(sub, traj, 1000.0, times=grid[[0, -1]]))
        try:
            sp, _stop = stream(sub, d, traj, limits=limits, safe_stop=False)
        except VerificationError as exc:
            raise _on_session_clock(exc, slot.start) from None
        if sp.lagging or sp.deviation.extra_time > 1e-9:
            return None, None, len(cache) + 1
        cache[key] = sp
    n = len(slots)
    keys = [s.key if reuse else (i,) for i, s in enumerate(slots)]
    streams = [cache[k] for k in keys]
    for a, b in zip(streams[:-1], streams[1:], strict=True):
        last = np.concatenate([a.H[-1], a.dH[-1], a.ddH[-1]])
        first = np.concatenate([b.H[0], b.dH[0], b.ddH[0]])
        if np.abs(last - first).max() > STATE_TOLERANCE or np.abs(first[3:]).max() > \
                STATE_TOLERANCE:
            return None, None, len(cache)
    distinct = list(cache)
    parts = [cache[k] for k in distinct]
    order = [(distinct.index(k), slot.start, 0.0) for k, slot in zip(keys, slots, strict=True)]
    offsets = np.cumsum([0] + [sp.t.size - 1 for sp in streams[:-1]])
    margins = merge_margins([(sp.margins, slot.start, int(o)) for sp, slot, o in
                             zip(streams, slots, offsets, strict=True)])
    count = [sp.t.size for sp in streams]
    total = float(sum(count) - (n - 1))

    def rms(name: str) -> np.ndarray:
        # the joins' samples are at rest on the plan (deviation 0), counted once in the whole
        return np.sqrt(sum(c * np.square(getattr(sp.deviation, name))
                           for c, sp in zip(count, streams, strict=True)) / total)

    dev = Deviation(
        slider_max=np.max([sp.deviation.slider_max for sp in parts], axis=0),
        slider_rms=rms("slider_rms"), z_max=max(sp.deviation.z_max for sp in parts),
        z_rms=float(rms("z_rms")),
        angle_max=np.max([sp.deviation.angle_max for sp in parts], axis=0),
        angle_rms=rms("angle_rms"), extra_time=streams[-1].deviation.extra_time)
    whole = AssembledSetpoints(parts, order, dev, margins)
    stops = [_part_stop(sp, limits, slots[keys.index(k)].start)
             for k, sp in zip(distinct, parts, strict=True)]
    stop = merge_stops([(stops[k], slot.start, int(o)) for (k, _dt, _dp), slot, o in
                        zip(order, slots, offsets, strict=True)], int(total))
    return whole, stop, len(cache)


def _part_stop(sp: Any, limits: Any, start: float) -> Any:
    from prs3opt.stream import safe_stop_envelope

    try:
        return safe_stop_envelope(sp, limits=limits)
    except VerificationError as exc:
        raise _on_session_clock(exc, start) from None


def _on_session_clock(exc: VerificationError, start: float) -> VerificationError:
    """A part's failed check with its times on the session's clock (``start`` s later)."""
    return type(exc)(f"the part of the session from {start:.3f} s: {exc}",
                     violations=[{**v, "time": v["time"] + start}
                                 if v.get("time") is not None else v for v in exc.violations])


def merge_stops(parts: list[tuple[Any, float, int]], samples: int) -> Any:
    """The worst-case safe stop over parts evaluated on their own: (envelope, time offset
    s, sample offset) each, in time order (the earliest worst sample wins a tie); every
    sample of the whole was evaluated in its part."""
    first = parts[0][0]
    best = {"duration": (first.duration, first.worst_duration_sample + parts[0][2],
                         first.worst_duration_time + parts[0][1], first),
            "distance": (first.distance, first.worst_distance_sample + parts[0][2],
                         first.worst_distance_time + parts[0][1], first),
            "margin": (-first.stroke_margin, first.worst_margin_sample + parts[0][2],
                       first.worst_margin_time + parts[0][1], first)}
    for env, dt, di in parts[1:]:
        for key, value, sample, time in (
                ("duration", env.duration, env.worst_duration_sample, env.worst_duration_time),
                ("distance", env.distance, env.worst_distance_sample, env.worst_distance_time),
                ("margin", -env.stroke_margin, env.worst_margin_sample, env.worst_margin_time)):
            if value > best[key][0]:
                best[key] = (value, sample + di, time + dt, env)
    d, s, m = best["duration"], best["distance"], best["margin"]
    return dataclasses.replace(
        first, duration=d[0], distance=s[0], stroke_margin=-m[0], worst_duration_sample=d[1],
        worst_distance_sample=s[1], worst_margin_sample=m[1], worst_duration_time=d[2],
        worst_distance_time=s[2], worst_margin_time=m[2], check=s[3].check, samples=samples,
        margins=merge_margins([(env.margins, dt, di) for env, dt, di in parts]))
