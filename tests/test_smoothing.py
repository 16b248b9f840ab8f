"""Setpoint smoothing with Ruckig: limits checked from the stream itself, the re-check, the
safe stop.

Expected values come from the limits in configs/robot/paper.yaml, from finite differences of
the written stream, from the robot's own kinematics and dynamics (not the code under test)
and from Ruckig called directly.
"""

from __future__ import annotations

import numpy as np
import pytest
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization, Trajectory

from prs3opt.config import load_patient_config
from prs3opt.exceptions import ConfigError, VerificationError
from prs3opt.model.load import Load
from prs3opt.motion import Motion
from prs3opt.stream import (
    SETPOINT_HEADER,
    resample,
    safe_stop,
    safe_stop_envelope,
    smooth_setpoints,
    stop_profiles,
    write_setpoints,
)

# configs/robot/paper.yaml, typed by hand
V_MAX, A_MAX, J_MAX = 0.25, 3.0, 60.0
STROKE = (0.100, 0.350)
FORCE = (-250.0, 250.0)
DT = 1e-3

# Ruckig is given the limits times (1 - 1e-8); finite differences of positions stored with
# 17 significant digits carry round-off of a few ulp(0.35 m) = 5.6e-17 m divided by dt^k:
# about 1e-13 m/s, 1e-10 m/s^2 and 5e-7 m/s^3 for k = 1, 2, 3.
ROUND_OFF = {1: 1e-12, 2: 1e-9, 3: 1e-6}


def circle_plan(robot, duration: float = 4.0):
    """The paper's circle alpha = 0.2 sin(phi), beta = 0.2 cos(phi), two turns, with
    phi = pi (t - D / (2 pi) sin(2 pi t / D)) so that it starts and ends at rest."""
    phi = f"pi*(t - {duration}/(2*pi)*sin(2*pi*t/{duration}))"
    m = Motion(0, f"0.2*sin({phi})", f"0.2*cos({phi})").sample(
        np.linspace(0.0, duration, int(round(duration / DT)) + 1))
    s = robot.slider_motion(m.q, m.dq, m.ddq, m.dddq)
    return m, s


@pytest.fixture(scope="module")
def load() -> Load:
    return Load.from_patient(load_patient_config("default"))


@pytest.fixture(scope="module")
def plan(robot):
    return circle_plan(robot)


@pytest.fixture(scope="module")
def setpoints(robot, plan, load):
    m, s = plan
    return smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH, load=load, seed=m.q[0])


@pytest.fixture(scope="module")
def table(setpoints, tmp_path_factory):
    path = write_setpoints(setpoints, tmp_path_factory.mktemp("sp") / "setpoints.csv")
    header = path.read_text().splitlines()[0].split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1)


def _differences(h: np.ndarray, order: int) -> np.ndarray:
    return np.diff(h, n=order, axis=0) / DT**order


def _check_kinematic_limits(h: np.ndarray, dh: np.ndarray, ddh: np.ndarray) -> None:
    """v, a, j limits from the stream itself: by differences of H (the mean value theorem
    and B-spline averaging: a difference quotient of order k is a weighted mean of the k-th
    derivative, so it obeys the same bound), and of dH and ddH."""
    for order, bound in ((1, V_MAX), (2, A_MAX), (3, J_MAX)):
        assert np.abs(_differences(h, order)).max() <= bound + ROUND_OFF[order]
    assert np.abs(_differences(dh, 1)).max() <= A_MAX + ROUND_OFF[2]
    assert np.abs(_differences(ddh, 1)).max() <= J_MAX + ROUND_OFF[3]
    assert np.abs(dh).max() <= V_MAX and np.abs(ddh).max() <= A_MAX


def test_header_and_shape(table):
    header, data = table
    assert header[:16] == ("t,H1,H2,H3,dH1,dH2,dH3,ddH1,ddH2,ddH3,F1,F2,F3,z,alpha,beta"
                           .split(","))
    assert tuple(header[:16]) == SETPOINT_HEADER
    assert data.shape[1] == len(header)
    assert np.allclose(np.diff(data[:, 0]), DT, rtol=0, atol=1e-12)


def test_stream_satisfies_slider_limits_by_differences(table):
    _, data = table
    _check_kinematic_limits(data[:, 1:4], data[:, 4:7], data[:, 7:10])


def test_stream_within_stroke(table):
    _, data = table
    h = data[:, 1:4]
    assert h.min() >= STROKE[0] and h.max() <= STROKE[1]


def test_forces_recomputed_within_limits(robot, table, load):
    """F from inverse dynamics at the written poses, with dq = J^-1 dH and ddq by central
    differences of dq (not the stream's formula); the written F agree and lie in bounds."""
    _, data = table
    t, h, dh, q = data[:, 0], data[:, 1:4], data[:, 4:7], data[:, 13:16]
    ik = robot.inverse_kinematics(q[:, 0], q[:, 1], q[:, 2])
    assert np.abs(ik.H - h).max() < 1e-11  # the written pose is the FK of the setpoint
    dq = np.linalg.solve(ik.jacobian, dh[:, :, None])[:, :, 0]
    ddq = np.gradient(dq, DT, axis=0)
    inner = slice(2, -2)
    force = robot.inverse_dynamics(q[inner], dq[inner], ddq[inner], load=load, t=t[inner])
    # central differences of dq err by ~ dt^2 / 6 |dddq| ~ 1e-6 rad/s^2: << 1e-3 N
    assert np.abs(force - data[inner, 10:13]).max() < 1e-3
    assert data[:, 10:13].min() >= FORCE[0] and data[:, 10:13].max() <= FORCE[1]


def test_feasible_plan_is_reproduced(setpoints, plan):
    """The circle is within every limit, so the stream reproduces it to Ruckig's 1e-8 m."""
    m, s = plan
    assert setpoints.lagging == 0
    assert setpoints.H.shape == s.H.shape
    assert np.abs(setpoints.H - s.H).max() < 1e-8
    assert setpoints.deviation.slider_max.max() < 1e-8
    assert np.abs(setpoints.q - m.q).max() < 1e-7


def test_tight_jerk_limit_lags_but_stays_within_limits(robot, plan):
    """With a jerk limit below the plan's peak jerk the stream lags, still within limits."""
    m, s = plan
    peak = np.abs(s.dddH).max()
    jerk = 0.9 * peak
    limits = robot.limits.merged({"slider_jerk": jerk})
    sp = smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH, limits=limits, seed=m.q[0])
    assert sp.lagging > 0
    assert sp.deviation.slider_max.max() > 1e-5
    assert np.abs(np.diff(sp.ddH, axis=0)).max() / DT <= jerk + ROUND_OFF[3]
    assert np.abs(np.diff(sp.H, n=3, axis=0)).max() / DT**3 <= jerk + ROUND_OFF[3]
    with pytest.raises(VerificationError, match="max_deviation"):
        smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH, limits=limits, seed=m.q[0],
                         max_deviation=1e-5)


def test_stroke_violation_raises(robot, plan):
    m, s = plan
    limits = robot.limits.merged({"stroke_max": float(s.H.max()) - 1e-3})
    with pytest.raises(VerificationError, match="stroke_max") as info:
        smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH, limits=limits, seed=m.q[0])
    assert any(v["limit"] == "stroke_max" for v in info.value.violations)


def test_force_violation_raises(robot, plan, load):
    m, s = plan
    limits = robot.limits.merged({"force_max": 30.0})
    with pytest.raises(VerificationError, match="force_max"):
        smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH, load=load, limits=limits, seed=m.q[0])


def test_range_of_motion_checked(robot, plan):
    m, s = plan
    with pytest.raises(VerificationError, match="range_of_motion_alpha_max"):
        smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH, seed=m.q[0],
                         angle_bounds=((-0.3, 0.1), (-0.3, 0.3)))


def test_dropped_jerk_limit_refused(robot, plan):
    m, s = plan
    with pytest.raises(ConfigError, match="slider_jerk"):
        smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH,
                         limits=robot.limits.merged({"slider_jerk": None}))


def test_resample_reproduces_quintic(rng):
    coef = rng.normal(size=(6, 3))
    t = np.sort(rng.uniform(0.0, 1.0, 7))
    tn = rng.uniform(t[0], t[-1], 50)

    def poly(x, d):
        p = np.polynomial.polynomial
        return np.stack([p.polyval(x, p.polyder(coef[:, i], d)) for i in range(3)], axis=1)

    h, dh, ddh = resample(t, poly(t, 0), poly(t, 1), poly(t, 2), tn)
    for got, d in ((h, 0), (dh, 1), (ddh, 2)):
        np.testing.assert_allclose(got, poly(tn, d), rtol=0, atol=1e-9)


def _ruckig_stop(v0: float, a0: float) -> tuple[float, float]:
    inp = InputParameter(1)
    inp.control_interface = ControlInterface.Velocity
    inp.synchronization = Synchronization.No
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v0], [a0]
    inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [V_MAX], [A_MAX], [J_MAX]
    traj = Trajectory(1)
    assert Ruckig(1).calculate(inp, traj) in (Result.Working, Result.Finished)
    return traj.duration, traj.at_time(traj.duration)[0][0]


def test_stop_profiles_equal_ruckig(rng):
    v0 = rng.uniform(-V_MAX, V_MAX, 200)
    a0 = rng.uniform(-A_MAX, A_MAX, 200)
    prof = stop_profiles(v0, a0, A_MAX, J_MAX)
    ref = np.array([_ruckig_stop(v, a) for v, a in zip(v0, a0, strict=True)])
    np.testing.assert_allclose(prof.duration, ref[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(prof.displacement, ref[:, 1], rtol=0, atol=1e-10)
    assert (prof.low <= np.minimum(prof.displacement, 0) + 1e-15).all()
    assert (prof.high >= np.maximum(prof.displacement, 0) - 1e-15).all()


def test_safe_stop_from_worst_state(setpoints):
    env = safe_stop_envelope(setpoints)
    k = env.worst_distance_sample
    stop = safe_stop(setpoints.H[k], setpoints.dH[k], setpoints.ddH[k], setpoints.limits)
    # reaches rest
    assert np.abs(stop.dH[-1]).max() < 1e-12 and np.abs(stop.ddH[-1]).max() < 1e-9
    # within the stroke, sampled and by Ruckig's extrema
    assert stop.H.min() >= STROKE[0] and stop.H.max() <= STROKE[1]
    assert stop.low.min() >= STROKE[0] and stop.high.max() <= STROKE[1]
    # jerk-limited and acceleration-limited, by differences of the 1 kHz samples
    assert np.abs(np.diff(stop.ddH[:-1], axis=0)).max() / DT <= J_MAX * (1 + 1e-9)
    assert np.abs(stop.ddH).max() <= A_MAX * (1 + 1e-9)
    assert env.distance == pytest.approx(np.abs(stop.H[-1] - stop.H[0]).max(), abs=1e-9)
    assert 0.0 < env.duration < 1.0 and env.stroke_margin > 0.0


def test_safe_stop_envelope_is_the_worst_case(setpoints):
    """Ruckig from every 20th sample never stops later or further than the envelope."""
    env = safe_stop_envelope(setpoints)
    worst_t, worst_d = 0.0, 0.0
    for k in range(0, setpoints.t.size, 20):
        for i in range(3):
            d, x = _ruckig_stop(setpoints.dH[k, i], setpoints.ddH[k, i])
            worst_t, worst_d = max(worst_t, d), max(worst_d, abs(x))
    assert worst_t <= env.duration + 1e-9
    assert worst_d <= env.distance + 1e-9
    assert worst_t > 0.9 * env.duration  # the subsample comes close to the envelope


def test_safe_stop_leaving_the_stroke_is_reported(robot, plan):
    """With the stroke end 0.5 mm above the highest setpoint and gentle stop limits
    (0.3 m/s^2, 3 m/s^3: slower than the plan's own deceleration of about 1.4 m/s^2), a stop
    from the upward motion below the top must overshoot the stroke; the envelope says so."""
    m, s = plan
    limits = robot.limits.merged({"stroke_max": float(s.H.max()) + 5e-4})
    sp = smooth_setpoints(robot, m.t, s.H, s.dH, s.ddH, limits=limits, seed=m.q[0])
    safe_stop_envelope(sp)  # with the stream's own limits the stop fits
    gentle = limits.merged({"slider_acceleration": 0.3, "slider_jerk": 3.0})
    with pytest.raises(VerificationError, match="safe stop would leave the stroke") as info:
        safe_stop_envelope(sp, gentle)
    (v,) = info.value.violations
    assert v["limit"] == "safe_stop_stroke_max" and v["bound"] == limits.stroke_max
    assert v["excess"] > 0 and v["value"] == pytest.approx(v["bound"] + v["excess"])
