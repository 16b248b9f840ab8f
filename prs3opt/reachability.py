"""The jerk-free time-optimal profile along an exercise's path (TOPP-RA reachability stage).

Along the reference's path q = p(sigma) (sigma the reference's own time, s), with
a = d2 sigma/dt2 and b = (d sigma/dt)^2, the limits that do not involve the jerk are linear
in (a, b) at every point of the path (Verscheure et al. 2009), up to the ankle's damping:

* actuator forces ``F = m a + c b + d sqrt(b) + g`` per slider, within per-slider
  ``force_min`` and ``force_max`` (the patient's payload, the ankle's stiffness and, through
  ``d``, its damping included; coefficients from :func:`prs3opt.ocp.path_coefficients`);
* slider velocity ``v^2 b <= v_max^2``; slider acceleration ``|v a + w b| <= a_max``;
* platform speed ``|W|^2 b <= w_max^2``.

The path is cut into the reference's smooth pieces (:meth:`Reference.segments`). Holds and
rests (pieces where the pose stands still) are not part of the path to hurry through: they
keep their prescribed durations. The moving pieces between two holds form a *run*; each
piece gets a uniform grid of step about ``step`` s of reference time, with grid points at
the pieces' ends. The profile is piecewise constant in a between grid points
(b_{i+1} = b_i + 2 Delta_i a_i) and the limits hold at both ends of every grid interval
with that interval's (a, b) ("interpolation" discretisation of Pham & Pham 2018), each end
with the coefficients of the piece the interval lies in. The discrete problem is solved
exactly by reachability analysis (Pham & Pham 2018, "TOPP-RA"): a backward pass computes the
greatest controllable b at every grid point, a forward pass takes the greatest reachable b.
Every stage's two-variable linear program is solved in closed form: y = b + 2 Delta a is
eliminated by Fourier-Motzkin for the stage's greatest b once for all stages (vectorised),
and in the passes the greatest b and the next b are minima of a few affine functions.

The ankle's damping adds ``d sqrt(b)`` to the forces, which is not linear in b. It is bounded
soundly: where it adds to a row, by the tangent of sqrt at the previous pass's b (above sqrt
everywhere); where it subtracts, by the chords of sqrt through 0, the previous b and the
point's greatest admissible b (below sqrt there, and b is bounded by that greatest value).
The passes are repeated until the duration no longer changes; every pass's profile keeps the
true forces within their limits, and the tangents and chords touch sqrt at the final b.

Where the reference's acceleration q'' jumps
(:func:`prs3opt.ocp.transcriptions.junctions.jumps`), the path is crossed at rest (b = 0).
At the ends of a run (next to a hold or at the ends of the path) b = 0 unless the path's own
q' and q'' vanish there (a ramp's ends), where the plan is at rest for any b and the profile
may arrive and leave at speed.

A wrench that depends on time cannot enter a path parametrisation (the forces would depend
on when a point is passed): such a problem raises :class:`ReachabilityUnavailable`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from prs3opt.exceptions import InfeasiblePlan, Prs3Error
from prs3opt.limits import nominal_bounds
from prs3opt.ocp import OcpProblem, backed_off_bounds, path_coefficients, time_invariant_load
from prs3opt.ocp.transcriptions.junctions import jumps

__all__ = [
    "ReachabilityUnavailable",
    "Stretch",
    "Profile",
    "stretches",
    "run_grid",
    "reachability_profile",
    "applicable",
    "DEFAULT_STEP",
    "B_CAP",
    "MAX_PASSES",
]

#: Default grid step along the path, s of reference time (docs/planning.md, "TOPP-RA
#: stage": the discrete duration converges to the continuous one at first order in the
#: step; 5 ms gives 1600 to 2800 grid points a run on the shipped exercises).
DEFAULT_STEP = 0.005
#: Largest b = (d sigma/dt)^2 anywhere (sigma at most 1e4 times the reference's pace): bounds
#: points where no limit bounds the speed (the path's q' and q'' vanish).
B_CAP = 1e8
#: Largest number of passes for the ankle-damping bound.
MAX_PASSES = 8
#: The passes stop when the duration changes by less than this, relative.
PASS_TOLERANCE = 1e-6
#: A piece is sampled this far (relative to the reference's duration) inside its ends, so
#: that the coefficients there are the piece's own (one-sided) ones.
_INSIDE = 1e-9
#: |q'| and |q''| below this (rad or m per s of reference time, and per s^2) at a run's end:
#: the plan is at rest there at any b.
_REST = 1e-6
#: Samples per piece to decide whether a piece stands still.
_STILL_SAMPLES = 17


class ReachabilityUnavailable(Prs3Error):
    """The reachability stage cannot handle this problem (a wrench that depends on time)."""


@dataclass(frozen=True)
class Stretch:
    """A part of the reference's schedule: a hold (kept at its duration) or a run of moving
    pieces (hurried through).

    Attributes
    ----------
    start, end : float
        Reference times, s.
    hold : bool
        The pose stands still over the whole stretch (a hold or a rest).
    pieces : tuple of (float, float)
        The smooth pieces (sigma_start, sigma_end), s, of a run; ``((start, end),)`` for a hold.
    """

    start: float
    end: float
    hold: bool
    pieces: tuple[tuple[float, float], ...]


def stretches(reference) -> tuple[Stretch, ...]:
    """The reference's schedule: holds and runs of moving pieces, in order.

    A piece is a hold when the reference says so (:class:`~prs3opt.reference.HoldReference`)
    or when the pose does not move over it (q' = 0 at every sample); adjacent holds merge,
    and so do adjacent moving pieces (into one run).
    """
    eps = _INSIDE * reference.duration
    segs = [g for g in reference.segments() if g.end - g.start > eps]
    still = []
    for g in segs:
        if g.hold:
            still.append(True)
            continue
        s = np.linspace(g.start + eps, g.end - eps, _STILL_SAMPLES)
        still.append(bool(np.abs(reference.evaluate(s)[1]).max() <= _REST))
    out: list[Stretch] = []
    for g, h in zip(segs, still, strict=True):
        piece = (float(g.start), float(g.end))
        if out and out[-1].hold == h:
            last = out[-1]
            pieces = ((last.start, piece[1]),) if h else last.pieces + (piece,)
            out[-1] = Stretch(last.start, piece[1], h, pieces)
        else:
            out.append(Stretch(piece[0], piece[1], h, (piece,)))
    return tuple(out)


def run_grid(run: Stretch, step: float) -> tuple[np.ndarray, np.ndarray]:
    """The grid of a run: sigma (n + 1,), s, uniform on each piece with a step of at most
    ``step`` (at least 2 intervals a piece), and the piece (n,) each grid interval lies in."""
    parts, owner = [], []
    for k, (a, b) in enumerate(run.pieces):
        n = max(int(np.ceil((b - a) / step - 1e-9)), 2)
        parts.append(np.linspace(a, b, n + 1)[:-1])
        owner.append(np.full(n, k))
    sigma = np.concatenate(parts + [[run.pieces[-1][1]]])
    return sigma, np.concatenate(owner)


def applicable(problem: OcpProblem) -> bool:
    """True when the stage can run: the patient's load does not depend on time."""
    return time_invariant_load(problem)


# ====================================================================== rows
@dataclass(frozen=True)
class _Bounds:
    """The bounds the stage imposes: per-slider force bounds (N), slider velocity (m/s) and
    acceleration (m/s^2) and platform speed (rad/s); inf where a limit is dropped."""

    force_lo: np.ndarray
    force_hi: np.ndarray
    velocity: float
    acceleration: float
    speed: float


def _bounds(problem: OcpProblem, backoff: bool) -> _Bounds:
    """The limits as written, or backed off as the OCP's (:func:`prs3opt.ocp.backed_off_bounds`)."""
    b = backed_off_bounds(problem) if backoff else nominal_bounds(problem.limits, problem.rom)
    return _Bounds(np.asarray(b.get("force_min", (-np.inf,) * 3), dtype=float),
                   np.asarray(b.get("force_max", (np.inf,) * 3), dtype=float),
                   float(b.get("slider_velocity", np.inf)),
                   float(b.get("slider_acceleration", np.inf)),
                   float(b.get("platform_speed", np.inf)))


@dataclass(frozen=True)
class _Coefficients:
    """Path coefficients of one run at both ends of every grid interval (each (n, 3) or (n,))."""

    m: np.ndarray
    c: np.ndarray
    d: np.ndarray
    g: np.ndarray
    v: np.ndarray
    w: np.ndarray
    w2: np.ndarray


def _coefficients(problem: OcpProblem, sigma: np.ndarray) -> _Coefficients:
    """The coefficients at the grid points (one vectorised evaluation).

    At a point where two pieces meet the reference is evaluated on the later piece. The
    coefficients depend on q, q' and q'' only; q and q' are continuous there, and where q''
    jumps the point is a stop (b = 0), so that only the terms in b differ, which vanish:
    both pieces' rows are the same at every admissible (a, b).
    """
    k = path_coefficients(problem, sigma)
    return _Coefficients(m=k[:, 0:3], c=k[:, 3:6], d=k[:, 6:9], g=k[:, 9:12], v=k[:, 12:15],
                         w=k[:, 15:18], w2=k[:, 24])


def _caps(co: _Coefficients, lim: _Bounds) -> np.ndarray:
    """The greatest b each point allows by the slider velocity and platform speed (and
    :data:`B_CAP`): the exact b-only rows v^2 b <= v_max^2, |W|^2 b <= w_max^2."""
    cap = np.full(co.w2.shape, B_CAP)
    with np.errstate(divide="ignore"):
        if np.isfinite(lim.velocity):
            cap = np.minimum(cap, lim.velocity**2 / (co.v**2).max(axis=1))
        if np.isfinite(lim.speed):
            cap = np.minimum(cap, lim.speed**2 / co.w2)
    return cap


def _damped_rows(ca: np.ndarray, cb: np.ndarray, cs: np.ndarray, r: np.ndarray,
                 b0: np.ndarray, cap: np.ndarray) -> tuple[np.ndarray, ...]:
    """Two linear rows (ca a + cb' b <= r') that imply ``ca a + cb b + cs sqrt(b) <= r`` for
    every b in [0, cap]: for cs >= 0 the tangent of sqrt at b0 (the second row a copy), for
    cs < 0 the chords of sqrt through 0, b0 and cap. Every input is (n, k)."""
    cap = np.broadcast_to(cap[:, None], ca.shape)
    # the tangent point keeps (a, b) = (0, 0) admissible with half of the static margin
    with np.errstate(divide="ignore", invalid="ignore"):
        top = np.where(cs > 0, (r / np.where(cs > 0, cs, 1.0)) ** 2, np.inf)
    bt = np.clip(b0, 1e-12, np.maximum(top, 1e-12))
    rt = np.sqrt(bt)
    tan_b, tan_r = cb + cs / (2 * rt), r - cs * rt / 2
    # chords: through (0, 0) and (bc, sqrt bc), and through (bc, sqrt bc) and (cap, sqrt cap)
    bc = np.clip(b0, 0.0, cap)
    single = (bc <= 1e-12 * cap) | (bc >= cap * (1 - 1e-9))
    bc = np.where(single, cap, bc)
    rc, rcap = np.sqrt(bc), np.sqrt(cap)
    k2 = 1.0 / (rc + rcap)
    ch1_b = cb + cs / rc
    ch2_b = np.where(single, ch1_b, cb + cs * k2)
    ch2_r = np.where(single, r, r - cs * (rc - k2 * bc))
    neg = cs < 0
    row1_b = np.where(neg, ch1_b, tan_b)
    row1_r = np.where(neg, r, tan_r)
    row2_b = np.where(neg, ch2_b, tan_b)
    row2_r = np.where(neg, ch2_r, tan_r)
    return row1_b, row1_r, row2_b, row2_r


def _point_rows(co: _Coefficients, lim: _Bounds, b0: np.ndarray, cap: np.ndarray,
                damping: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows ca a + cb b <= r at n points, (n, k) each: forces (with the damping bound),
    slider accelerations and b <= cap. Rows of a dropped limit have r = inf."""
    lo, hi = lim.force_lo, lim.force_hi
    ca, cb, r, second = [], [], [], []
    for sign, bound in ((1.0, hi), (-1.0, lo)):
        # sign (m a + c b + d sqrt b + g) <= sign bound
        rr = sign * (bound[None, :] - co.g)
        a_, b_ = sign * co.m, sign * co.c
        ca.append(a_)
        if damping:
            b1, r1, b2, r2 = _damped_rows(a_, b_, sign * co.d, rr, b0[:, None], cap)
            cb.append(b1)
            r.append(r1)
            second.append((a_, b2, r2))
        else:
            cb.append(b_)
            r.append(rr)
    if damping:
        # the second chord, on the side where the damping subtracts (-d for the upper bound)
        up = co.d < 0
        ca.append(np.where(up, second[0][0], second[1][0]))
        cb.append(np.where(up, second[0][1], second[1][1]))
        r.append(np.where(up, second[0][2], second[1][2]))
    acc = lim.acceleration
    for sign in (1.0, -1.0):
        ca.append(sign * co.v)
        cb.append(sign * co.w)
        r.append(np.full(co.v.shape, acc))
    ca.append(np.zeros((cap.size, 1)))
    cb.append(np.ones((cap.size, 1)))
    r.append(cap[:, None])
    out = np.hstack(ca), np.hstack(cb), np.hstack(r)
    keep = np.isfinite(out[2])
    return (np.where(keep, out[0], 0.0), np.where(keep, out[1], 0.0),
            np.where(keep, out[2], np.inf))


# ====================================================================== the stage LPs
def _stage_rows(points: list[tuple[float, tuple]], delta: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every stage's rows P b + Q y <= R in (b, y = b + 2 Delta a), (n, k) each, normalised
    by max(|P|, |Q|); with b >= 0 and y >= 0.

    ``points`` holds, for each check point of the interval at the fraction ``lam`` of it
    (0: its start, 1: its end), the rows ``(ca, cb, r)`` of :func:`_point_rows` there: with
    a = (y - b) / (2 Delta) and the b there (1 - lam) b + lam y, every row stays linear.
    """
    h = (0.5 / delta)[:, None]
    n = delta.size
    ps = [cb * (1.0 - lam) - ca * h for lam, (ca, cb, _r) in points]
    qs = [cb * lam + ca * h for lam, (ca, cb, _r) in points]
    p = np.hstack(ps + [-np.ones((n, 1)), np.zeros((n, 1))])
    q = np.hstack(qs + [np.zeros((n, 1)), -np.ones((n, 1))])
    r = np.hstack([rows[2] for _lam, rows in points] + [np.zeros((n, 2))])
    scale = np.maximum(np.abs(p), np.abs(q))
    live = np.isfinite(r) & (scale > 0)
    scale = np.where(live, scale, 1.0)
    p, q = np.where(live, p / scale, 0.0), np.where(live, q / scale, 0.0)
    q = np.where(np.abs(q) < 1e-13, 0.0, q)
    return p, q, np.where(live, r / scale, np.inf)


def _by_sign(x0: np.ndarray, x1: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, ...]:
    """The entries of (x0, x1) where ``mask`` holds, first in each row, trimmed to the
    largest count (x0 = inf, x1 = 0 in the padding)."""
    order = np.argsort(~mask, axis=1, kind="stable")
    width = max(int(mask.sum(axis=1).max()), 1)
    order = order[:, :width]
    keep = np.take_along_axis(mask, order, 1)
    return (np.where(keep, np.take_along_axis(x0, order, 1), np.inf),
            np.where(keep, np.take_along_axis(x1, order, 1), 0.0))


def _stage_data(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> tuple:
    """For every stage: its greatest b (y eliminated by Fourier-Motzkin), the pieces of the
    greatest b given y <= u (b <= c0 + c1 u, rows with Q < 0 < P) and of the greatest y
    given b (y <= d0 + d1 b, rows with Q > 0), the last two as lists of lists."""
    neg, pos, live = q < 0, q > 0, np.isfinite(r)
    with np.errstate(divide="ignore", invalid="ignore"):
        rn, pn = _by_sign(r / -q, p / -q, neg & live)
        rp, pp = _by_sign(r / q, p / q, pos & live)
        coef = pn[:, :, None] + pp[:, None, :]
        rhs = rn[:, :, None] + rp[:, None, :]
        pair = np.where(coef > 0, rhs / coef, np.inf).min(axis=(1, 2))
        flat = np.where((q == 0) & (p > 0) & live, r / p, np.inf).min(axis=1)
        up = neg & (p > 0) & live
        c0, c1 = np.where(up, r / p, np.inf), np.where(up, -q / p, 0.0)
        d0, d1 = np.where(pos & live, r / q, np.inf), np.where(pos & live, -p / q, 0.0)
    bstar = np.minimum(np.minimum(pair, flat), B_CAP)
    # a piece that cannot be the least on the domain of its argument is left out: for the
    # backward pass c1 >= 0 and u_i <= bstar_i; in the forward pass b_i <= bstar_i and the
    # next b is at most bstar_{i+1}
    c_keep = c0 < bstar[:, None]
    d_low = np.minimum(d0, d0 + d1 * bstar[:, None])
    nxt = np.append(bstar[1:], B_CAP)
    d_keep = np.isfinite(d0) & (d_low < nxt[:, None])
    return (bstar.tolist(), *_ragged(c0, c1, c_keep), *_ragged(d0, d1, d_keep))


def _ragged(x0: np.ndarray, x1: np.ndarray, keep: np.ndarray) -> tuple[list, list]:
    """Per row, the pairs (x0, x1) where ``keep`` holds, as two lists of lists (a row with
    none gets the piece (inf, 0))."""
    keep = keep.copy()
    empty = ~keep.any(axis=1)
    x0 = np.where(empty[:, None], np.inf, x0)
    keep[empty, 0] = True
    ends = np.cumsum(keep.sum(axis=1)).tolist()
    flat0 = x0[keep].tolist()
    flat1 = np.where(empty[:, None], 0.0, x1)[keep].tolist()
    starts = [0] + ends[:-1]
    return ([flat0[a:b] for a, b in zip(starts, ends, strict=True)],
            [flat1[a:b] for a, b in zip(starts, ends, strict=True)])


def _passes(bstar: list, c0: list, c1: list, d0: list, d1: list, stops: np.ndarray,
            b_start: float | None, b_end: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Backward pass (greatest controllable b, from b_end or free) and forward pass
    (greatest reachable b from b_start, or the greatest controllable one)."""
    n = len(bstar)
    stop = stops.tolist()
    upper = [0.0] * (n + 1)
    u = upper[n] = B_CAP if b_end is None else b_end
    for i in range(n - 1, -1, -1):
        if stop[i]:
            u = 0.0
        else:
            u = min(bstar[i], min([a + b * u for a, b in zip(c0[i], c1[i], strict=True)]))
        upper[i] = u
    b = [0.0] * (n + 1)
    x = b[0] = upper[0] if b_start is None else min(b_start, upper[0])
    for i in range(n):
        x = min(upper[i + 1], min([a + k * x for a, k in zip(d0[i], d1[i], strict=True)]))
        x = b[i + 1] = x if x > 0.0 else 0.0
    return np.array(b), np.array(upper)


def _run_duration(sigma: np.ndarray, b: np.ndarray) -> float:
    den = np.sqrt(b[:-1]) + np.sqrt(b[1:])
    if np.any(den <= 0):
        return np.inf
    return float(np.sum(2 * np.diff(sigma) / den))


def _run_ends(problem: OcpProblem, run: Stretch) -> tuple[float | None, float | None]:
    """b at the run's start and end: 0 unless the path's q' and q'' vanish there (free)."""
    eps = _INSIDE * problem.reference.duration
    _q, q1, q2, _q3 = problem.reference.evaluate(np.array([run.start + eps, run.end - eps]))
    rest = (np.abs(q1).max(axis=1) <= _REST) & (np.abs(q2).max(axis=1) <= _REST)
    return (None if rest[0] else 0.0), (None if rest[1] else 0.0)


@dataclass(frozen=True)
class _RunResult:
    sigma: np.ndarray
    b: np.ndarray
    stops: np.ndarray
    passes: int


def _static_check(lim: _Bounds, co: _Coefficients, at: np.ndarray) -> None:
    lo, hi = lim.force_lo, lim.force_hi
    for name, excess, bound in (("force_max", co.g - hi, hi), ("force_min", lo - co.g, lo)):
        bad = np.argwhere(excess >= 0)
        if bad.size:
            i, j = (int(v) for v in bad[0])
            raise InfeasiblePlan(
                f"{name}: holding the pose at sigma = {at[i]:.6g} s of the reference needs"
                f" {co.g[i, j]:.5g} N on slider {j + 1} against gravity and the patient load"
                f" alone, against {name} = {bound[j]:.5g} N; the path cannot be parametrised",
                limit=name, details={"sigma": float(at[i]), "slider": j + 1,
                                     "value": float(co.g[i, j]), "bound": float(bound[j])})


def _settle_rows(problem: OcpProblem, sigma: np.ndarray, owner: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows P b + Q y <= R, (n, 1) each, that keep b from falling over an interval that
    leaves a point where the path stands still (q' = q'' = 0) and from rising over one that
    arrives at such a point (R = inf elsewhere).

    There the rows bound nothing, and a profile that passes the point fast and slows down
    over the next interval passes the slider acceleration between the grid points (by
    about 2.4 times its limit, at every step); with b monotone towards the point, the
    acceleration's rows at the interval's far end bound it over the whole interval.
    """
    eps = _INSIDE * problem.reference.duration
    # each grid point on the piece of the interval after it (the last on its own)
    at = np.clip(sigma, sigma[0] + eps, sigma[-1] - eps)
    _q, q1, q2, _q3 = problem.reference.evaluate(at)
    still = (np.abs(q1).max(axis=1) <= _REST) & (np.abs(q2).max(axis=1) <= _REST)
    n = sigma.size - 1
    p, q, r = np.zeros((n, 1)), np.zeros((n, 1)), np.full((n, 1), np.inf)
    leave, arrive = still[:-1], still[1:] & ~still[:-1]
    p[leave, 0], q[leave, 0], r[leave, 0] = 1.0, -1.0, 0.0     # y >= b
    p[arrive, 0], q[arrive, 0], r[arrive, 0] = -1.0, 1.0, 0.0  # y <= b
    return p, q, r


def _solve_run(problem: OcpProblem, run: Stretch, step: float, max_passes: int,
               lim: _Bounds, inner: int, settle: bool) -> _RunResult:
    sigma, owner = run_grid(run, step)
    co = _coefficients(problem, sigma)
    _static_check(lim, co, sigma)
    cap = _caps(co, lim)
    delta = np.diff(sigma)
    # the interior check points: at the fractions lam of every grid interval
    lams = np.arange(1, inner + 1) / (inner + 1)
    co_in = [_coefficients(problem, sigma[:-1] + lam * delta) for lam in lams]
    for lam, c in zip(lams, co_in, strict=True):
        _static_check(lim, c, sigma[:-1] + lam * delta)
    cap_in = [_caps(c, lim) for c in co_in]
    joints = sigma[1:-1][np.diff(owner) != 0]
    stop_at = jumps(problem.reference, joints)[0] if joints.size else np.zeros(0, bool)
    stops = np.zeros(sigma.size, dtype=bool)
    stops[1:-1][np.diff(owner) != 0] = stop_at
    b_start, b_end = _run_ends(problem, run)
    stops[0] |= b_start == 0.0
    stops[-1] |= b_end == 0.0
    forces = bool(np.isfinite(lim.force_lo).any() or np.isfinite(lim.force_hi).any())
    damped = forces and bool(np.abs(co.d).max() > 0)
    extra = _settle_rows(problem, sigma, owner) if settle else ()

    def solve(b_ref: np.ndarray | None) -> np.ndarray:
        use = b_ref is not None
        ref = np.zeros(sigma.size) if b_ref is None else b_ref
        ca, cb, r = _point_rows(co, lim, ref, cap, use)
        points = [(0.0, (ca[:-1], cb[:-1], r[:-1])), (1.0, (ca[1:], cb[1:], r[1:]))]
        for lam, c, cp in zip(lams, co_in, cap_in, strict=True):
            points.append((float(lam), _point_rows(c, lim, (1 - lam) * ref[:-1] + lam * ref[1:],
                                                   cp, use)))
        rows = _stage_rows(points, delta)
        if settle:
            rows = tuple(np.hstack([a, b]) for a, b in zip(rows, extra, strict=True))
        data = _stage_data(*rows)
        return _passes(*data, stops[:-1], b_start, b_end)[0]

    b = solve(None)
    passes = 1
    if damped:
        # the damping-free profile only places the first tangents; every pass after it
        # bounds the damping soundly
        t_prev = _run_duration(sigma, b)
        for passes in range(1, max_passes + 1):  # noqa: B007
            b = solve(b)
            t = _run_duration(sigma, b)
            if abs(t - t_prev) <= PASS_TOLERANCE * t:
                break
            t_prev = t
    b[stops] = 0.0
    if not np.isfinite(_run_duration(sigma, b)):
        raise InfeasiblePlan(
            f"the path between sigma = {run.start:.6g} s and {run.end:.6g} s cannot be"
            " traversed within the limits (the greatest admissible speed is zero over a grid"
            " interval)", limit="reachability", details={"start": run.start, "end": run.end})
    return _RunResult(sigma, b, np.flatnonzero(stops), passes)


# ====================================================================== the profile
@dataclass(frozen=True)
class Profile:
    """The jerk-free time-optimal schedule of a whole reference: runs at the greatest
    admissible speed, holds and rests at their prescribed durations.

    The schedule is a sequence of intervals of the reference time sigma. On the grid
    intervals of a run, sigma's acceleration is constant (sigma(t) is a quadratic); on a
    hold, sigma runs at the reference's pace (d sigma/dt = 1: the pose stands still, so
    this has no effect on the motion) for the hold's own duration. d sigma/dt jumps at the
    ends of a hold where a run arrives or leaves at speed (where the path's q' and q'' vanish,
    so the motion is at rest either way).

    Attributes
    ----------
    sigma : numpy.ndarray
        (M + 1,) reference times at the intervals' ends, s.
    t : numpy.ndarray
        (M + 1,) plan times there, s.
    sd_start, sd_end : numpy.ndarray
        (M,) d sigma/dt at the start (right limit) and at the end (left limit) of each
        interval (dimensionless: s of reference per s).
    sdd : numpy.ndarray
        (M,) d2 sigma/dt2 on each interval, 1/s.
    hold : numpy.ndarray
        (M,) bool: the interval is a hold or a rest.
    stops : numpy.ndarray
        Reference times, s, where the profile is at rest (d sigma/dt = 0) by constraint.
    passes : int
        Largest number of passes of the damping bound over the runs (1 without damping).
    compute_time : float
        Wall time of the stage, s.
    """

    sigma: np.ndarray
    t: np.ndarray
    sd_start: np.ndarray
    sd_end: np.ndarray
    sdd: np.ndarray
    hold: np.ndarray
    stops: np.ndarray
    passes: int = 1
    compute_time: float = field(default=0.0, compare=False)

    @property
    def duration(self) -> float:
        """The schedule's duration, s."""
        return float(self.t[-1])

    @property
    def grid(self) -> np.ndarray:
        """Indices into :attr:`sigma` of the grid points of the runs (the moving parts)."""
        k = np.flatnonzero(~self.hold)
        return np.unique(np.concatenate([k, k + 1]))

    def b(self) -> np.ndarray:
        """(M + 1,) (d sigma/dt)^2 at the intervals' ends, the runs' values (the left limit
        where a run ends next to a hold)."""
        out = np.concatenate([self.sd_start, [self.sd_end[-1]]]) ** 2
        left = np.concatenate([[False], ~self.hold])
        end_of_run = left & np.concatenate([self.hold, [True]])
        out[end_of_run] = self.sd_end[np.flatnonzero(end_of_run) - 1] ** 2
        return out

    def time_at(self, sigma: np.ndarray | float) -> np.ndarray:
        """The plan time, s, where the profile passes reference times ``sigma`` (s),
        interpolated linearly between the intervals' ends."""
        return np.interp(sigma, self.sigma, self.t)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """sigma (s), d sigma/dt and d2 sigma/dt2 (1/s) at plan times ``t`` (s), each (n,);
        right-continuous at the intervals' ends."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.sdd.size - 1)
        tau = t - self.t[k]
        a = self.sdd[k]
        sd = self.sd_start[k] + a * tau
        sig = self.sigma[k] + self.sd_start[k] * tau + 0.5 * a * tau**2
        return np.minimum(sig, self.sigma[k + 1]), sd, a.copy()


def _assemble(parts: list[tuple[Stretch, _RunResult | None]], passes: int,
              elapsed: float) -> Profile:
    sig, t, s0, s1, acc, hold, stops = [], [], [], [], [], [], []
    clock = 0.0
    for st, res in parts:
        if res is None:
            sig.append(np.array([st.start]))
            t.append(np.array([clock]))
            s0.append([1.0])
            s1.append([1.0])
            acc.append([0.0])
            hold.append([True])
            clock += st.end - st.start
            continue
        rb = np.sqrt(np.maximum(res.b, 0.0))
        ds = np.diff(res.sigma)
        dt = 2 * ds / (rb[:-1] + rb[1:])
        sig.append(res.sigma[:-1])
        t.append(clock + np.concatenate([[0.0], np.cumsum(dt)[:-1]]))
        s0.append(rb[:-1])
        s1.append(rb[1:])
        acc.append(np.diff(res.b) / (2 * ds))
        hold.append(np.zeros(ds.size, dtype=bool))
        stops.append(res.sigma[res.stops])
        clock += float(dt.sum())
    end = parts[-1][0].end
    return Profile(
        sigma=np.concatenate(sig + [[end]]), t=np.concatenate(t + [[clock]]),
        sd_start=np.concatenate(s0), sd_end=np.concatenate(s1), sdd=np.concatenate(acc),
        hold=np.concatenate(hold), stops=np.concatenate(stops) if stops else np.zeros(0),
        passes=passes, compute_time=elapsed)


def reachability_profile(problem: OcpProblem, *, step: float = DEFAULT_STEP,
                         max_passes: int = MAX_PASSES, backoff: bool = False,
                         inner: int = 0, settle: bool = False) -> Profile:
    """The jerk-free time-optimal schedule of a path-mode problem (TOPP-RA).

    Parameters
    ----------
    problem : OcpProblem
        The problem (its reference, robot, load and limits; the mode is not used). The
        slider jerk limit and the pose-only limits are not part of this stage (the pose-only
        ones depend on the path alone: :func:`prs3opt.ocp.check_feasibility`).
    step : float
        Largest grid step along the path, s of reference time (every piece of the path gets
        at least 2 grid intervals).
    max_passes : int
        Largest number of passes of the ankle-damping bound.
    backoff : bool
        Impose the bounds backed off as the OCP does (:func:`prs3opt.ocp.backed_off_bounds`,
        the problem's ``backoff``: for a profile that is a plan) instead of as written (for
        the jerk-free bound).
    inner : int
        Check points inside every grid interval, at its fractions 1 / (inner + 1), ...
        (the limits are then imposed there too, with the interval's constant acceleration:
        next to a point where the path stands still they would otherwise pass far beyond
        their bounds between the grid points).
    settle : bool
        Keep b from falling over an interval that leaves a point where the path stands
        still, and from rising over one that arrives at one (:func:`_settle_rows`: for a
        profile that is a plan; the bound leaves it out).

    Returns
    -------
    Profile

    Raises
    ------
    ReachabilityUnavailable
        When the patient's wrench depends on time.
    InfeasiblePlan
        When a pose of the path cannot be held at rest within the force limits, or a part of
        the path cannot be traversed.
    ValueError
        For a step that is not positive and finite, or ``max_passes`` < 1.
    """
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"step must be a positive number of seconds, got {step!r}")
    if max_passes < 1:
        raise ValueError(f"max_passes must be at least 1, got {max_passes!r}")
    if inner < 0:
        raise ValueError(f"inner must be at least 0, got {inner!r}")
    if not applicable(problem):
        raise ReachabilityUnavailable(
            "the patient's wrench depends on time: a path parametrisation cannot include a"
            " load that depends on when a pose is passed, so the reachability stage does not"
            " apply (plan with the NLP alone)")
    start = time.perf_counter()
    lim = _bounds(problem, backoff)
    parts: list[tuple[Stretch, _RunResult | None]] = []
    passes = 1
    for st in stretches(problem.reference):
        if st.hold:
            parts.append((st, None))
            continue
        res = _solve_run(problem, st, step, max_passes, lim, inner, settle)
        passes = max(passes, res.passes)
        parts.append((st, res))
    return _assemble(parts, passes, time.perf_counter() - start)
