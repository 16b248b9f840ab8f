"""The TOPP-RA reachability stage (prs3opt.reachability) against independent computations.

* toppra (Pham & Pham's library) on the same grid, with its constraint coefficients from the
  robot's numeric model (tests/toppra_check.py), not from prs3opt.ocp.path_coefficients;
* a brute-force parametrisation on the same grid: bisection on the greatest admissible b with
  every limit evaluated by ``Robot.inverse_dynamics`` and ``Robot.slider_motion`` along q(s)
  at the candidate speeds, the ankle's damping exactly (no linear bound);
* the returned profile checked at every grid point through the robot's own inverse dynamics,
  with both one-sided accelerations; holds, rests and stops checked on the schedule.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import robot_without

from prs3opt.exercise import load_exercise
from prs3opt.plan import build_problem
from prs3opt.reachability import (
    Profile,
    ReachabilityUnavailable,
    reachability_profile,
    run_grid,
    stretches,
)

toppra_check = pytest.importorskip("toppra_check")

FORCE_ONLY = {"slider_velocity": None, "slider_acceleration": None, "slider_jerk": None,
              "platform_speed": None}
NO_JERK = {"slider_jerk": None}
STEP = 0.01


def _problem(name_or_path, limits, *, speed=True):
    """The time_optimal problem of an exercise; limits given as None are left out of the
    robot file (an exercise may only tighten the hardware's), the others tighten them."""
    ex = load_exercise(name_or_path)
    if not speed:
        ex = ex.model_copy(update={"speed_limit": None})
    dropped = [k for k, v in limits.items() if v is None]
    tighter = {k: v for k, v in limits.items() if v is not None}
    return build_problem(ex, mode="time_optimal", robot=robot_without(*dropped),
                         limits=tighter)[0]


def _undamped(problem):
    return dataclasses.replace(problem, load=dataclasses.replace(problem.load,
                                                                 damping=(0.0, 0.0)))


def _write(tmp_path: Path, name: str, data: dict) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _ramps(tmp_path: Path, patient: str = "heavy", **extra) -> Path:
    """A ramp out, a hold and a ramp back, between rests (invented)."""
    data = {"name": "ramps", "patient": patient, "mode": "time_optimal",
            "reference": {"type": "sequence", "parts": [
                {"type": "ramp", "duration": 1.0, "to": [0.0, 0.15, -0.1]},
                {"type": "hold", "duration": 0.7},
                {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
            "rest": {"start": 0.3, "end": 0.4}}
    data.update(extra)
    return _write(tmp_path, "ramps", data)


def _run_b(profile: Profile, run) -> np.ndarray:
    """b at a run's grid points, from the profile."""
    b = profile.b()
    k = np.flatnonzero((profile.sigma >= run.start - 1e-12) & (profile.sigma <= run.end + 1e-12))
    return b[k], profile.sigma[k]


def _run_time(sigma: np.ndarray, b: np.ndarray) -> float:
    rb = np.sqrt(b)
    return float(np.sum(2 * np.diff(sigma) / (rb[:-1] + rb[1:])))


# ---------------------------------------------------------------------- toppra
CASES = {
    "circumduction-forces": ("circumduction", FORCE_ONLY, False),
    "dorsiflexion-all-but-jerk": ("dorsiflexion_plantarflexion", NO_JERK, True),
    "inversion-eversion-all-but-jerk": ("inversion_eversion", NO_JERK, True),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_same_grid_as_toppra(case) -> None:
    """Each run: toppra on the same grid from the same end speeds gives the same profile and
    duration (the same discrete problem); toppra from rest to rest is never faster."""
    name, limits, speed = CASES[case]
    pb = _undamped(_problem(name, limits, speed=speed))
    prof = reachability_profile(pb, step=STEP)
    for run in (s for s in stretches(pb.reference) if not s.hold):
        b, sigma = _run_b(prof, run)
        np.testing.assert_allclose(sigma, run_grid(run, STEP)[0], rtol=0, atol=1e-12)
        ours = _run_time(sigma, b)
        theirs, sd = toppra_check.toppra_duration(pb, sigma, np.sqrt(b[0]), np.sqrt(b[-1]))
        assert theirs == pytest.approx(ours, rel=1e-6)
        np.testing.assert_allclose(sd**2, b, rtol=1e-6, atol=1e-6 * b.max())
        rest, _sd = toppra_check.toppra_duration(pb, sigma)
        assert rest >= ours * (1 - 1e-9)


def test_asymmetric_forces_heavy_patient_against_toppra(tmp_path) -> None:
    """Invented: the heavy patient, per-slider asymmetric force limits that bind, the slider
    limits as the robot's; toppra on the same grid agrees."""
    path = _ramps(tmp_path, limits={"force_max": [60.0, 75.0, 70.0],
                                    "force_min": [-20.0, 15.0, 10.0]})
    pb = _undamped(_problem(path, NO_JERK))
    prof = reachability_profile(pb, step=STEP)
    forces = _grid_forces(pb, prof)
    lo, hi = (np.asarray(x) for x in pb.limits.force_bounds())
    assert ((forces > hi - 0.05) | (forces < lo + 0.05)).any(), "no force limit binds"
    for run in (s for s in stretches(pb.reference) if not s.hold):
        b, sigma = _run_b(prof, run)
        theirs, _sd = toppra_check.toppra_duration(pb, sigma, np.sqrt(b[0]), np.sqrt(b[-1]))
        assert theirs == pytest.approx(_run_time(sigma, b), rel=1e-6)


def test_platform_speed_bound_path(tmp_path) -> None:
    """Invented: a tilt whose platform speed binds (speed_limit 0.5 rad/s, nothing else near
    its limit): the profile reaches the limit and agrees with toppra."""
    path = _ramps(tmp_path, patient="default", speed_limit=0.5)
    pb = _undamped(_problem(path, {**NO_JERK, "slider_velocity": None}))
    prof = reachability_profile(pb, step=STEP)
    q, dq, _ddq = _grid_motion(pb, prof)[:3]
    omega = np.linalg.norm(pb.robot.slider_motion(q, dq, np.zeros_like(q)).omega, axis=1)
    assert omega.max() == pytest.approx(0.5, rel=1e-6)
    for run in (s for s in stretches(pb.reference) if not s.hold):
        b, sigma = _run_b(prof, run)
        theirs, _sd = toppra_check.toppra_duration(pb, sigma, np.sqrt(b[0]), np.sqrt(b[-1]))
        assert theirs == pytest.approx(_run_time(sigma, b), rel=1e-6)


# ---------------------------------------------------------------------- the profile's limits
def _grid_motion(pb, prof: Profile):
    """q, dq, ddq at every grid point of the runs, once with the acceleration of the interval
    before it and once with that of the interval after it (both one-sided values). A point
    where two pieces meet is evaluated on the later piece (q, q' are continuous there; where
    q'' jumps the profile stops, b = 0)."""
    b = prof.b()
    qs, dqs, ddqs = [], [], []
    moving = np.flatnonzero(~prof.hold)
    for k in (moving, moving + 1):
        sd = np.sqrt(b[k])
        sdd = prof.sdd[moving]
        q, q1, q2, _q3 = pb.reference.evaluate(prof.sigma[k])
        qs.append(q)
        dqs.append(q1 * sd[:, None])
        ddqs.append(q2 * sd[:, None] ** 2 + q1 * sdd[:, None])
    return np.vstack(qs), np.vstack(dqs), np.vstack(ddqs)


def _grid_forces(pb, prof: Profile) -> np.ndarray:
    q, dq, ddq = _grid_motion(pb, prof)
    return pb.robot.inverse_dynamics(q, dq, ddq, load=pb.load)


@pytest.mark.parametrize("name,patient_damped", [("circumduction", True),
                                                 ("inversion_eversion", True)])
def test_profile_keeps_every_limit_at_the_grid_points(name, patient_damped) -> None:
    """Forces (the ankle's damping included, exactly), slider velocity and acceleration and
    platform speed at every grid point, with both one-sided accelerations, evaluated by the
    robot's own numeric model: within the limits (round-off), and some limit binds."""
    pb = _problem(name, NO_JERK)
    assert patient_damped == pb.load.has_ankle
    prof = reachability_profile(pb, step=STEP)
    q, dq, ddq = _grid_motion(pb, prof)
    lim = pb.limits
    forces = pb.robot.inverse_dynamics(q, dq, ddq, load=pb.load)
    lo, hi = (np.asarray(x) for x in lim.force_bounds())
    assert (forces <= hi + 1e-7).all() and (forces >= lo - 1e-7).all()
    sm = pb.robot.slider_motion(q, dq, ddq)
    v = np.abs(sm.dH).max() / lim.slider_velocity
    a = np.abs(sm.ddH).max() / lim.slider_acceleration
    w = np.linalg.norm(sm.omega, axis=1).max() / lim.platform_speed
    assert max(v, a, w) <= 1 + 1e-9
    assert max(v, a, w) >= 1 - 1e-6, "no limit binds: not the fastest profile"


def test_damping_bound_is_conservative_and_tight(tmp_path) -> None:
    """The heavy patient (ankle damping 0.3, 0.6 N m s/rad) with force limits that bind: the
    true forces (damping exactly) stay within the limits, the bound costs almost nothing
    against the brute force with the exact damping, and damping changes the duration."""
    path = _ramps(tmp_path, limits={"force_max": 60.0, "force_min": -60.0})
    pb = _problem(path, FORCE_ONLY, speed=False)
    prof = reachability_profile(pb, step=0.02)
    forces = _grid_forces(pb, prof)
    assert np.abs(forces).max() <= 60.0 + 1e-7
    assert np.abs(forces).max() >= 60.0 - 1e-3
    assert prof.passes >= 2
    brute = sum(_brute_force(pb, run, 0.02) for run in stretches(pb.reference) if not run.hold)
    holds = sum(s.end - s.start for s in stretches(pb.reference) if s.hold)
    assert prof.duration - holds == pytest.approx(brute, rel=1e-3)
    undamped = reachability_profile(_undamped(pb), step=0.02).duration
    assert abs(undamped - prof.duration) > 1e-4 * prof.duration


# ---------------------------------------------------------------------- brute force
def _rows_ok(pb, q, q1, q2, b, a) -> np.ndarray:
    """Every limit at poses q with path derivatives q1, q2, speeds b and accelerations a
    (arrays (n,) each), by the robot's numeric model; True where all hold."""
    sd = np.sqrt(np.maximum(b, 0.0))[:, None]
    dq, ddq = q1 * sd, q2 * sd**2 + q1 * a[:, None]
    lim = pb.limits
    f = pb.robot.inverse_dynamics(q, dq, ddq, load=pb.load)
    lo, hi = (np.asarray(x) for x in lim.force_bounds())
    ok = (f <= hi).all(axis=1) & (f >= lo).all(axis=1) & (b >= 0)
    sm = pb.robot.slider_motion(q, dq, ddq)
    if lim.slider_velocity is not None:
        ok &= (np.abs(sm.dH) <= lim.slider_velocity).all(axis=1)
    if lim.slider_acceleration is not None:
        ok &= (np.abs(sm.ddH) <= lim.slider_acceleration).all(axis=1)
    if lim.platform_speed is not None:
        ok &= np.linalg.norm(sm.omega, axis=1) <= lim.platform_speed
    return ok


def _stage_ok(pb, pts, i, delta, b, y) -> np.ndarray:
    """Stage i: both ends' limits at (b, y) pairs (interpolation discretisation)."""
    a = (y - b) / (2 * delta)
    q, q1, q2 = (np.repeat(x[i:i + 2], b.size, axis=0).reshape(2, b.size, 3)
                 for x in pts)
    return (_rows_ok(pb, q[0], q1[0], q2[0], b, a) & _rows_ok(pb, q[1], q1[1], q2[1], y, a))


def _brute_force(pb, run, step: float) -> float:
    """The run's duration on its grid, by bisection on the greatest admissible b at each
    stage (backward) and on the greatest reachable next b (forward), with a dense scan of
    the other speed; free ends where q' and q'' vanish (as the ramps here)."""
    sigma = run_grid(run, step)[0]
    q, q1, q2, _q3 = pb.reference.evaluate(sigma)
    pts = (q, q1, q2)
    n = sigma.size - 1
    delta = np.diff(sigma)
    cap, scan = 1e5, np.linspace(0.0, 1.0, 201)
    upper = np.zeros(n + 1)
    upper[n] = cap
    for i in range(n - 1, -1, -1):
        ys = scan * upper[i + 1]
        lo, hi = 0.0, cap
        for _ in range(48):
            mid = 0.5 * (lo + hi)
            ok = _stage_ok(pb, pts, i, delta[i], np.full(ys.size, mid), ys).any()
            lo, hi = (mid, hi) if ok else (lo, mid)
        upper[i] = lo
    b = np.zeros(n + 1)
    b[0] = upper[0]
    for i in range(n):
        ys = scan * upper[i + 1]
        ok = _stage_ok(pb, pts, i, delta[i], np.full(ys.size, b[i]), ys)
        k = int(np.flatnonzero(ok).max())
        lo, hi = ys[k], (ys[k + 1] if k + 1 < ys.size else ys[k])
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            good = _stage_ok(pb, pts, i, delta[i], np.array([b[i]]), np.array([mid]))[0]
            lo, hi = (mid, hi) if good else (lo, mid)
        b[i + 1] = lo
    return _run_time(sigma, b)


@pytest.mark.slow
def test_brute_force_all_limits_heavy_patient(tmp_path) -> None:
    """The invented ramps with the heavy patient, every limit but the jerk, the damping
    exact: the brute force on the same grid agrees within 0.1 %."""
    path = _ramps(tmp_path, limits={"force_max": [80.0, 90.0, 85.0]})
    pb = _problem(path, NO_JERK)
    prof = reachability_profile(pb, step=0.02)
    brute = sum(_brute_force(pb, run, 0.02) for run in stretches(pb.reference) if not run.hold)
    holds = sum(s.end - s.start for s in stretches(pb.reference) if s.hold)
    assert prof.duration - holds == pytest.approx(brute, rel=1e-3)


# ---------------------------------------------------------------------- the schedule
def test_holds_and_rests_keep_their_durations() -> None:
    """inversion_eversion: the rests (0.5, 1.0, 0.5 s) keep their lengths in the schedule,
    the runs are hurried, and the schedule is one continuous sigma(t) from 0 to T_ref."""
    pb = _problem("inversion_eversion", NO_JERK)
    prof = reachability_profile(pb)
    holds = [s for s in stretches(pb.reference) if s.hold]
    assert [round(s.end - s.start, 9) for s in holds] == [0.5, 1.0, 0.5]
    for s in holds:
        k = int(np.flatnonzero(np.isclose(prof.sigma, s.start, atol=1e-12))[0])
        assert prof.hold[k]
        assert prof.t[k + 1] - prof.t[k] == pytest.approx(s.end - s.start, abs=1e-12)
    assert prof.sigma[0] == 0.0 and prof.sigma[-1] == pytest.approx(pb.reference.duration)
    assert prof.duration < 0.6 * pb.reference.duration
    t = np.linspace(0.0, prof.duration, 20001)
    sig, sd, _sdd = prof.sample(t)
    assert np.all(np.diff(sig) >= -1e-12)
    # each interval's quadratic ends where the next one starts, at its end rate
    dt = np.diff(prof.t)
    ends = prof.sigma[:-1] + prof.sd_start * dt + 0.5 * prof.sdd * dt**2
    np.testing.assert_allclose(ends, prof.sigma[1:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(prof.sd_start + prof.sdd * dt, prof.sd_end, rtol=1e-9,
                               atol=1e-9)
    # the rates are sigma(t)'s derivative: over a step within one interval, the difference
    # quotient of a quadratic is its rate at the step's middle
    k = np.clip(np.searchsorted(prof.t, t, side="right") - 1, 0, prof.hold.size - 1)
    same = k[1:] == k[:-1]
    mid = 0.5 * (t[1:] + t[:-1])
    fd = np.diff(sig) / np.diff(t)
    sd_mid = prof.sample(mid)[1]
    assert same.sum() > 0.5 * same.size
    assert np.abs(fd - sd_mid)[same].max() <= 1e-6 * sd_mid.max()


def test_stops_where_the_acceleration_jumps(tmp_path) -> None:
    """A sine that starts at its peak after a rest (q'' jumps from 0 there) and a ramp into a
    hold (q'' continuous, q' = q'' = 0): b = 0 at the jump, b > 0 at the ramp's end."""
    data = {"name": "peak", "patient": "default", "mode": "time_optimal",
            "reference": {"type": "sequence", "parts": [
                {"type": "ramp", "duration": 1.0, "to": [0.0, 0.1, 0.0]},
                {"type": "hold", "duration": 0.5},
                {"type": "sine", "center": [0.0, 0.0, 0.0], "amplitude": [0.0, 0.1, 0.0],
                 "period": 2.0, "cycles": 1.0, "phase": 1.5707963267948966},
                {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]}}
    pb = _problem(_write(tmp_path, "peak", data), NO_JERK)
    prof = reachability_profile(pb, step=STEP)
    b = prof.b()
    at = {round(float(s), 9) for s in prof.stops}
    assert 1.5 in at                                   # the sine starts at its peak
    k = int(np.flatnonzero(np.isclose(prof.sigma, 1.5))[0])
    assert b[k] == 0.0 and prof.sd_start[k] == 0.0
    end_of_ramp = int(np.flatnonzero(np.isclose(prof.sigma, 1.0))[0])
    assert 1.0 not in at and b[end_of_ramp] > 1.0     # arrives at the hold at speed
    assert prof.sd_end[end_of_ramp - 1] > 1.0
    # the sine's end meets the ramp with a jump of q'' as well
    assert 3.5 in at


def test_time_varying_wrench_is_refused(tmp_path) -> None:
    """A wrench that depends on time cannot enter a path parametrisation: a clear error."""
    patient = yaml.safe_load(Path("configs/patients/default.yaml").read_text())
    patient["wrench"] = {"force": [0.0, 0.0, "-5*sin(t)"]}
    ppath = _write(tmp_path, "windy", patient)
    pb = _problem(_ramps(tmp_path, patient=str(ppath)), NO_JERK)
    with pytest.raises(ReachabilityUnavailable, match="wrench depends on time"):
        reachability_profile(pb)


def test_bad_step_is_refused() -> None:
    pb = _problem("circumduction", NO_JERK)
    for step in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="step must be a positive"):
            reachability_profile(pb, step=step)
