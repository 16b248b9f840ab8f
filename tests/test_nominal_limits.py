"""The nominal limit is the limit: exported plans and streams meet each bound as written.

For each limit a plan is made to bind (a tightened limit, or a reference that touches it), the
largest value on the check grid of plan.csv and of setpoints.csv must lie within
floating-point rounding (1e-9 relative) of the bound and never beyond it, and close to it
(the plan binds: otherwise the test proves nothing). The values are recomputed independently
of the code under test: with the MuJoCo virtual prototype (poses, joint rates, actuator
forces with the patient's payload and passive ankle) from the files' columns, or read from
the files' columns where the limit bounds the column itself (a setpoint's dH, an angle).

The prototype is evaluated at every sample within 0.1 % of the bound (where the largest value
must lie) and at every 7th sample elsewhere; its agreement with the file's column there shows
that the samples it skips are as far from the bound as the file says.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import PAPER, rot_xyz

from prs3opt.cli import main
from prs3opt.config import load_patient_config, load_robot_config
from prs3opt.exercise import PlanningExercise
from prs3opt.limits import LIMITS, RELATIVE_TOLERANCE, passed
from prs3opt.model.ankle import ankle_positions
from prs3opt.model.robot import load_robot
from prs3opt.oracles.prototype import Prototype
from prs3opt.outputs import robot_plan_files
from prs3opt.pipeline import prepare
from prs3opt.plan import plan_exercise

#: How close to its bound a binding limit's largest value must come (relative).
BINDS = 1e-3
#: Samples of the prototype away from the bound: every SKIP-th.
SKIP = 7
#: The prototype and the files' columns agree to this (relative to the bound): both are
#: exact up to round-off and the CSV's 10 significant digits.
AGREE = 1e-7

ROBOT = load_robot("paper", compiled=False)

Z_RAMP = {"type": "sequence", "parts": [
    {"type": "ramp", "duration": 0.3, "to": [0.02, 0.0, 0.0]},
    {"type": "ramp", "duration": 0.3, "to": [0.0, 0.0, 0.0]}]}
TILT = {"type": "sequence", "parts": [
    {"type": "ramp", "duration": 0.4, "to": [0.0, 0.1, 0.12]},
    {"type": "ramp", "duration": 0.4, "to": [0.0, 0.0, 0.0]}]}
#: The pose limits are touched at a hold, where a track plan comes to them.
Z_HOLD = {"type": "sequence", "parts": [
    {"type": "ramp", "duration": 0.3, "to": [0.02, 0.0, 0.0]}, {"type": "hold", "duration": 0.2},
    {"type": "ramp", "duration": 0.3, "to": [0.0, 0.0, 0.0]}]}
TILT_HOLD = {"type": "sequence", "parts": [
    {"type": "ramp", "duration": 0.4, "to": [0.0, 0.1, 0.12]}, {"type": "hold", "duration": 0.2},
    {"type": "ramp", "duration": 0.4, "to": [0.0, 0.0, 0.0]}]}


def _exercise(mode: str, ref: dict, patient: str = "default", n: int = 30) -> PlanningExercise:
    return PlanningExercise.model_validate({"robot": "paper", "patient": patient, "mode": mode,
                                            "reference": ref, "ocp": {"intervals": n}})


def _table(text: bytes) -> dict[str, np.ndarray]:
    data = np.loadtxt(io.BytesIO(text), delimiter=",", skiprows=1, ndmin=2)
    header = text.split(b"\n", 1)[0].decode().split(",")
    return {name: data[:, i] for i, name in enumerate(header)}


def _cols(table: dict[str, np.ndarray], *names: str) -> np.ndarray:
    return np.column_stack([table[n] for n in names])


@pytest.fixture(scope="module")
def proto() -> Prototype:
    patient = load_patient_config("default")
    return Prototype(load_robot_config("paper"), patient.payload)


@pytest.fixture(scope="module")
def ankle() -> tuple:
    a = load_patient_config("default").ankle
    return (tuple(a.stiffness), tuple(a.damping))


@pytest.fixture(scope="module")
def free() -> dict[str, object]:
    """The plans with the robot's own limits, whose peaks the tightened limits cut."""
    return {"z": plan_exercise(_exercise("shaped", Z_RAMP)),
            "tilt": plan_exercise(_exercise("shaped", TILT))}


# ---------------------------------------------------------------------- the prototype's values
def _jacobian(proto: Prototype, q: np.ndarray) -> np.ndarray:
    """dH/dq at poses q (N, 3) from the prototype's velocity kinematics, (N, 3, 3)."""
    cols = [proto.solve_motion(q, np.tile(e, (q.shape[0], 1))).dH for e in np.eye(3)]
    return np.stack(cols, axis=2)


def _rates(proto: Prototype, q: np.ndarray, dH: np.ndarray, ddH: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """dq and ddq of the platform from the sliders' rates: dH = J dq, ddH = J ddq + dJ dq."""
    jac = _jacobian(proto, q)
    dq = np.linalg.solve(jac, dH[:, :, None])[:, :, 0]
    bias = proto.solve_motion(q, dq, np.zeros_like(q)).ddH
    ddq = np.linalg.solve(jac, (ddH - bias)[:, :, None])[:, :, 0]
    return dq, ddq


def _cone(proto_pose, q: np.ndarray) -> np.ndarray:
    """The ball-joint angle of every leg (N, 3), rad: between the link, from its platform
    joint up to its slider (MODEL.md: sin(theta) e_r + cos(theta) e_z), and the platform's
    normal R e_z, with R = Rx(alpha) Ry(beta) Rz(gamma) from the prototype's gamma."""
    phi = np.deg2rad([0.0, 120.0, 240.0])
    th = proto_pose.theta
    link = np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th)], axis=2)
    a, b = q[:, 1], q[:, 2]
    normal = np.column_stack([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)])
    return np.arccos(np.clip(np.einsum("nki,ni->nk", link, normal), -1.0, 1.0))


def _quantity(key: str, proto: Prototype, ankle: tuple, t: np.ndarray, q: np.ndarray,
              dH: np.ndarray | None = None, ddH: np.ndarray | None = None,
              dq: np.ndarray | None = None, ddq: np.ndarray | None = None) -> np.ndarray:
    """The quantity ``key`` bounds, from the prototype, at poses q (with the platform's or
    the sliders' rates): (N, 3) per slider or (N,)."""
    if dq is None and dH is not None:
        dq, ddq = _rates(proto, q, dH, ddH)
    if key in ("force_max", "force_min"):
        return proto.inverse_dynamics(t, q, dq, ddq, ankle=ankle).force
    if key in ("slider_velocity", "slider_acceleration"):
        m = proto.solve_motion(q, dq, ddq)
        return np.abs(m.dH if key == "slider_velocity" else m.ddH)
    if key == "platform_speed":
        # R = Rx(alpha) Ry(beta) Rz(gamma): omega = e_x da + Rx e_y db + Rx Ry e_z dg, with
        # the parasitic spin's rate dg from the prototype
        dg = proto.solve_motion(q, dq).dparasitic[:, 2]
        a, b, da, db = q[:, 1], q[:, 2], dq[:, 1], dq[:, 2]
        omega = np.column_stack([da + np.sin(b) * dg,
                                 np.cos(a) * db - np.sin(a) * np.cos(b) * dg,
                                 np.sin(a) * db + np.cos(a) * np.cos(b) * dg])
        return np.linalg.norm(omega, axis=1)
    pose = proto.solve_pose(*q.T)
    if key == "stroke_max":
        return pose.H
    if key == "link_angle_max":
        return np.abs(pose.theta)
    if key == "spherical_cone":
        return _cone(pose, q)
    if key == "condition_max":
        return np.linalg.cond(_jacobian(proto, q))
    raise KeyError(key)


def _check(key: str, bound: float, column: np.ndarray, reference) -> float:
    """Assert the limit holds within rounding and binds; returns the relative margin."""
    upper = LIMITS[key].upper
    value = column if upper else -column
    b = bound if upper else -bound
    worst = value.max(axis=1) if value.ndim == 2 else value
    near = np.flatnonzero(worst >= b - BINDS * abs(b))
    assert near.size, f"{key}: the plan does not bind ({worst.max()} against {b})"
    idx = np.union1d(near, np.arange(0, worst.size, SKIP))
    ref = np.asarray(reference(idx))
    ref = ref if upper else -ref
    ref_worst = ref.max(axis=1) if ref.ndim == 2 else ref
    assert np.abs(ref_worst - worst[idx]).max() <= AGREE * abs(b), key
    peak = float(ref_worst.max())
    assert peak <= b + RELATIVE_TOLERANCE * abs(b), f"{key}: {peak} beyond {b}"
    assert peak >= b - BINDS * abs(b), f"{key}: {peak} does not bind {b}"
    return (b - peak) / abs(b)


# ---------------------------------------------------------------------- the cases
def _motion_limit(free, name: str, key: str, fraction: float) -> float:
    d = free[name].dense
    peak = {"slider_velocity": np.abs(d.dH).max(), "slider_acceleration": np.abs(d.ddH).max(),
            "slider_jerk": np.abs(d.dddH).max(),
            "platform_speed": np.linalg.norm(d.omega, axis=1).max()}[key]
    return float(fraction * peak)


def _force_limit(free, key: str) -> float:
    """Half-way between the static and the dynamic need of the Z ramp: the plan must slow
    down for it (the static need at rest, which no timing changes, stays within it)."""
    f = free["z"].dense.F
    static = f[0]  # at rest at home
    if key == "force_max":
        return float(static.max() + 0.5 * (f.max() - static.max()))
    return float(static.min() - 0.5 * (static.min() - f.min()))


CASES = [  # (key, mode, reference, how the bound is chosen)
    ("force_max", "shaped", Z_RAMP, "force"),
    ("force_min", "shaped", Z_RAMP, "force"),
    ("slider_velocity", "shaped", Z_RAMP, "motion"),
    ("slider_acceleration", "shaped", Z_RAMP, "motion"),
    ("slider_jerk", "time_optimal", Z_RAMP, "motion"),
    ("platform_speed", "shaped", TILT, "motion"),
    ("stroke_max", "track", Z_HOLD, "touch"),
    ("link_angle_max", "track", TILT_HOLD, "touch"),
    ("spherical_cone", "track", TILT_HOLD, "touch"),
    ("condition_max", "track", TILT_HOLD, "cut"),
]


def _touching(ex: PlanningExercise, key: str) -> float:
    """The reference's own peak of a pose limit, sampled at 20 kHz (the diagnosis samples at
    1 kHz): a bound the reference touches, which a track plan must keep by deviating."""
    ref = ex.build_reference()
    q = ref.evaluate(np.linspace(0.0, ref.duration, int(ref.duration * 20000) + 1))[0]
    values = ROBOT.workspace_values(q)[key]
    return float(np.abs(values).max())


@pytest.mark.parametrize(("key", "mode", "ref", "how"), CASES, ids=[c[0] for c in CASES])
def test_exported_plans_and_streams_meet_the_nominal_limit(key, mode, ref, how, free, proto,
                                                          ankle) -> None:
    ex = _exercise(mode, ref)
    name = "z" if ref is Z_RAMP else "tilt"
    if how == "force":
        bound = _force_limit(free, key)
    elif how == "motion":
        bound = _motion_limit(free, name, key, 0.8)
    elif how == "touch":
        bound = _touching(ex, key)
    else:
        bound = 0.999 * _touching(ex, key)
    rp = prepare(ex, limits={key: bound})
    files = robot_plan_files(rp, figures=False)
    plan, stream = _table(files["plan.csv"]), _table(files["setpoints.csv"])

    # plan.csv: the prototype at its poses and rates
    t = plan["t"]
    q = _cols(plan, "z", "alpha", "beta")
    dq, ddq = _cols(plan, "dz", "dalpha", "dbeta"), _cols(plan, "ddz", "ddalpha", "ddbeta")
    if key == "slider_jerk":
        # the file's jerks, and the prototype's slider accelerations' difference quotients
        # (the mean jerk over each step: never beyond a bound the jerk keeps)
        column = np.abs(_cols(plan, "dddH1", "dddH2", "dddH3"))
        _check(key, bound, column, lambda i: column[i])
        acc = proto.solve_motion(q, dq, ddq).ddH
        quotient = np.abs(np.diff(acc, axis=0)) / np.diff(t)[:, None]
        assert quotient.max() <= bound * (1 + RELATIVE_TOLERANCE)
    else:
        column = _code_values(key, plan, q, dq)
        _check(key, bound, column, lambda i: _quantity(key, proto, ankle, t[i], q[i],
                                                      dq=dq[i], ddq=ddq[i]))

    # setpoints.csv: the setpoints themselves, and the prototype at the stream's poses
    ts = stream["t"]
    qs = _cols(stream, "z", "alpha", "beta")
    hs = _cols(stream, "H1", "H2", "H3")
    dhs, ddhs = _cols(stream, "dH1", "dH2", "dH3"), _cols(stream, "ddH1", "ddH2", "ddH3")
    # the stream's poses are its heights' (forward kinematics checked by the prototype)
    sub = np.arange(0, ts.size, 50)
    assert np.abs(proto.solve_pose(*qs[sub].T).H - hs[sub]).max() < 1e-10
    if key == "slider_jerk":
        jerk = np.abs(np.diff(ddhs, axis=0)) * (ts.size - 1) / (ts[-1] - ts[0])
        _check(key, bound, jerk, lambda i: jerk[i])
    elif key in ("slider_velocity", "slider_acceleration"):
        column = np.abs(dhs if key == "slider_velocity" else ddhs)
        _check(key, bound, column, lambda i: column[i])
    elif key == "stroke_max":
        _check(key, bound, hs, lambda i: hs[i])
    else:
        dqs = np.linalg.solve(ROBOT.jacobian(*qs.T), dhs[:, :, None])[:, :, 0]
        column = _code_values(key, stream, qs, dqs)
        _check(key, bound, column, lambda i: _quantity(key, proto, ankle, ts[i], qs[i],
                                                      dH=dhs[i], ddH=ddhs[i]))


def _code_values(key: str, table: dict[str, np.ndarray], q: np.ndarray,
                 dq: np.ndarray) -> np.ndarray:
    """The code's own values of the quantity at a file's samples: its columns where it has
    them, else prs3opt's kinematics. They only pick the samples the prototype checks (and
    must agree with it there); the prototype's values are the ones asserted."""
    if key in ("force_max", "force_min"):
        return _cols(table, "F1", "F2", "F3")
    if key in ("slider_velocity", "slider_acceleration"):
        return np.abs(_cols(table, *(f"{'d' if key == 'slider_velocity' else 'dd'}H{j}"
                                     for j in (1, 2, 3))))
    if key == "platform_speed":
        return np.linalg.norm(ROBOT.slider_motion(q, dq, np.zeros_like(q)).omega, axis=1)
    v = ROBOT.workspace_values(q)[key]
    return np.abs(v) if LIMITS[key].symmetric else v


# ---------------------------------------------------------------------- the patient's ankle
#: A tilt with a rise, held: the ankle centre's target rises with the reference's z (pivot:
#: platform), and the tilt drags the centre away from it (R c and the parasitic x, y).
ANKLE_TILT = {"type": "sequence", "parts": [
    {"type": "ramp", "duration": 0.4, "to": [0.005, 0.1, 0.12]}, {"type": "hold", "duration": 0.2},
    {"type": "ramp", "duration": 0.4, "to": [0.0, 0.0, 0.0]}]}


def _closed_form_ankle(q: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """A = p + R c at poses q (N, 3), NumPy: MODEL.md's closed-form parasitic motion
    (gamma = atan2(-sin a sin b, cos a + cos b), x = r (R_00 - R_11) / 2, y = -r R_10) and
    R = Rx Ry Rz(gamma) typed element by element (conftest)."""
    a, b = q[:, 1], q[:, 2]
    rot = rot_xyz(a, b, np.arctan2(-np.sin(a) * np.sin(b), np.cos(a) + np.cos(b)))
    x = 0.5 * PAPER["r"] * (rot[:, 0, 0] - rot[:, 1, 1])
    y = -PAPER["r"] * rot[:, 1, 0]
    return np.column_stack([x, y, q[:, 0]]) + rot @ centre


def _misalignment(ankle: np.ndarray, centre: np.ndarray, z_off: np.ndarray) -> np.ndarray:
    """|A - (c + z_off e_z)|, (N,), m."""
    return np.linalg.norm(ankle - centre - np.outer(z_off, [0.0, 0.0, 1.0]), axis=1)


def test_exported_plans_and_streams_meet_the_ankle_misalignment_limit(proto) -> None:
    """ankle_misalignment_max, bound at 80 % of what the reference needs, in track: the
    largest misalignment of plan.csv and of setpoints.csv, from their poses and MODEL.md's
    closed form alone, lies within 1e-9 relative of the bound, never beyond it."""
    key = "ankle_misalignment_max"
    centre = np.array([0.0, 0.0, 0.08])  # configs/patients/default.yaml's ankle.centre
    assert load_patient_config("default").ankle.position == tuple(centre)
    ex = _exercise("track", ANKLE_TILT)
    ref = ex.build_reference()
    t_ref = np.linspace(0.0, ref.duration, int(ref.duration * 20000) + 1)
    q_ref = ref.evaluate(t_ref)[0]
    need = _misalignment(_closed_form_ankle(q_ref, centre), centre, q_ref[:, 0]).max()
    bound = float(0.8 * need)
    rp = prepare(ex, limits={key: bound})
    files = robot_plan_files(rp, figures=False)
    plan, stream = _table(files["plan.csv"]), _table(files["setpoints.csv"])

    # plan.csv: its ankle columns pick the samples; the closed form at its poses judges
    q, z_off = _cols(plan, "z", "alpha", "beta"), plan["z_ref"]  # track: z_off = z_ref(t)
    column = _misalignment(_cols(plan, "ankle_x", "ankle_y", "ankle_z"), centre, z_off)
    _check(key, bound, column,
           lambda i: _misalignment(_closed_form_ankle(q[i], centre), centre, z_off[i]))

    # setpoints.csv: at the plan's own 1 kHz times (track: the plan's duration is the
    # reference's, 1 s), its forward-kinematics poses, checked by the prototype's heights
    ts = stream["t"]
    assert ts.size == plan["t"].size and np.abs(ts - plan["t"]).max() < 1e-12
    qs, hs = _cols(stream, "z", "alpha", "beta"), _cols(stream, "H1", "H2", "H3")
    sub = np.arange(0, ts.size, 50)
    assert np.abs(proto.solve_pose(*qs[sub].T).H - hs[sub]).max() < 1e-10
    k = ROBOT.inverse_kinematics(*qs.T)
    code = _misalignment(ankle_positions(k.x, k.y, qs, k.gamma, centre), centre, z_off)
    _check(key, bound, code,
           lambda i: _misalignment(_closed_form_ankle(qs[i], centre), centre, z_off[i]))
    # the stream's own re-check judged the same limit, and found it met
    assert not rp.setpoints.margins[key].violated
    assert rp.setpoints.margins[key].value == pytest.approx(code.max(), rel=1e-7)


# ---------------------------------------------------------------------- the stream
def test_a_plan_at_a_low_acceleration_limit_streams_within_it(tmp_path: Path, capsys) -> None:
    """``slider_acceleration: 0.1`` once ended in a Ruckig failure: Ruckig's round-off (up
    to 2e-9 m) piled up cycle by cycle until a cycle's problem had no solution. The stream
    now takes every target it reaches as the setpoint itself, and plans and streams."""
    ex = {"robot": "paper", "patient": "default", "mode": "shaped",
          "reference": {"type": "sequence", "parts": [
              {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.1]},
              {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
          "ocp": {"intervals": 30}, "limits": {"slider_acceleration": 0.1}}
    path = tmp_path / "ex.yaml"
    path.write_text(yaml.safe_dump(ex))
    out = tmp_path / "out"
    assert main(["plan", str(path), "--out", str(out)]) == 0, capsys.readouterr().err
    stream = _table((out / "setpoints.csv").read_bytes())
    acc = np.abs(_cols(stream, "ddH1", "ddH2", "ddH3"))
    assert acc.max() <= 0.1 * (1 + RELATIVE_TOLERANCE)
    plan = _table((out / "plan.csv").read_bytes())
    # the stream is the plan: at the plan's own times the heights agree to round-off
    h = np.column_stack([np.interp(plan["t"], stream["t"], stream[f"H{j}"]) for j in (1, 2, 3)])
    assert np.abs(h - _cols(plan, "H1", "H2", "H3")).max() < 1e-6  # linear interpolation
    assert json.loads((out / "report.json").read_text())["setpoints"]["lagging_cycles"] == 0


def test_a_stream_ruckig_cannot_make_names_the_limit_in_one_line(monkeypatch) -> None:
    """A plan far beyond the velocity limit: the stream, held to the limit, lags and does
    not settle; the error names slider_velocity, the plan's value and the excess."""
    import importlib

    from prs3opt.exceptions import SetpointError
    from prs3opt.stream import smooth_setpoints

    ruckig_stream = importlib.import_module("prs3opt.stream.ruckig_stream")
    monkeypatch.setattr(ruckig_stream, "SETTLE_MAX", 0.5)  # s: fail sooner

    t = np.linspace(0.0, 0.5, 501)
    s = t / 0.5
    h = 0.2291 + 0.03 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    dh = 0.03 * (30 * s**2 - 60 * s**3 + 30 * s**4) / 0.5
    ddh = 0.03 * (60 * s - 180 * s**2 + 120 * s**3) / 0.25
    three = [np.column_stack([x] * 3) for x in (h, dh, ddh)]
    lim = ROBOT.limits.merged({"slider_velocity": 0.005})
    with pytest.raises(SetpointError) as info:
        smooth_setpoints(ROBOT, t, *three, limits=lim, check_thrust=False)
    msg = str(info.value)
    assert "\n" not in msg and "[ruckig]" not in msg and "inp." not in msg
    (v,) = info.value.violations
    assert v["limit"] == "slider_velocity" and v["bound"] == 0.005
    assert v["value"] == pytest.approx(0.03 * 1.875 / 0.5, rel=1e-6)  # the ramp's peak
    assert v["excess"] == pytest.approx(v["value"] - 0.005)
    assert "slider_velocity" in msg and f"{v['excess']:.3g}" in msg


def test_a_stream_that_passes_a_limit_the_plan_meets_is_replanned(monkeypatch) -> None:
    """Where the stream's re-check finds a limit passed, the plan is solved again with that
    limit's back-off raised by the excess, so that the stream and the plan agree."""
    import prs3opt.pipeline as pipeline
    from prs3opt.exceptions import VerificationError

    ex = _exercise("shaped", Z_RAMP)
    first = plan_exercise(ex, limits={"force_max": 34.5})
    peak = first.dense.F.max()
    excess = 0.01  # N: what the (simulated) stream passes force_max by
    real, calls = pipeline.setpoints_for, []

    def failing_once(plan):
        calls.append(plan)
        if len(calls) == 1:
            j = int(np.argmax(plan.dense.F.max(axis=0)))
            raise VerificationError("the stream passes force_max", violations=[{
                "limit": f"force_max_{j + 1}", "sample": 10, "time": 0.1, "slider": j + 1,
                "value": 34.5 + excess, "bound": 34.5, "excess": excess, "unit": "N",
                "tolerance": 34.5 * RELATIVE_TOLERANCE, "count": 1}])
        return real(plan)

    monkeypatch.setattr(pipeline, "setpoints_for", failing_once)
    plan, sp, _stop = pipeline.stream_within_limits(first)
    assert len(calls) == 2 and plan is not first
    raised = [r for r in plan.backoff.raised if r["check"] == "stream"]
    assert [r["limit"] for r in raised] == ["force_max"]
    # the plan now leaves at least the stream's excess, with the safety factor, below it
    assert plan.dense.F.max() <= 34.5 - 2 * excess + 1e-9
    assert plan.dense.F.max() < peak
    assert plan.report()["backoff"]["limits"]["force_max"]["amount"] >= 2 * excess
    assert sp.F.max() <= 34.5 * (1 + RELATIVE_TOLERANCE)
    # a limit the OCP cannot back off (the drive's thrust) is not re-planned
    err = VerificationError("x", violations=[{
        "limit": "drive_thrust", "sample": 0, "time": 0.0, "slider": 1, "value": 31.0,
        "bound": 30.0, "excess": 1.0, "unit": "N", "tolerance": 3e-8, "count": 1}])
    assert pipeline.stream_backoff(first, err) is None
    assert passed(err.violations)[0].name == "drive_thrust"


# ---------------------------------------------------------------------- sessions
SESSION = {"name": "s", "robot": "paper", "patient": "default", "intervals": 30,
           "limits": {"platform_speed_deg_s": 15}, "items": [
    {"movement": "dorsiflexion_plantarflexion", "dorsiflexion_deg": 5,
     "plantarflexion_deg": 8, "speed_deg_s": 20, "repetitions": 1}]}


SPEED = np.deg2rad(15.0)  # rad/s


def _session(tmp_path: Path) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(SESSION))
    return path


def _failure(limit: str, time: float, excess: float, bound: float, unit: str = "N"):
    from prs3opt.exceptions import VerificationError

    return VerificationError(f"the stream passes {limit}", violations=[{
        "limit": limit, "sample": int(1000 * time), "time": time, "slider": 1,
        "value": bound + excess, "bound": bound, "excess": excess, "unit": unit,
        "tolerance": bound * RELATIVE_TOLERANCE, "count": 1}])


def test_a_session_replans_the_repetition_whose_stream_passes_a_limit(tmp_path,
                                                                       monkeypatch) -> None:
    import prs3opt.session as session

    real, calls = session.stream_for, []

    def failing_once(problem, dense, trajectory=None, **kwargs):
        calls.append(trajectory)
        if len(calls) == 1:  # inside the repetition (the session rests 1 s first)
            raise _failure("platform_speed", 1.3, 1e-4, SPEED, "rad/s")
        return real(problem, dense, trajectory, **kwargs)

    monkeypatch.setattr(session, "stream_for", failing_once)
    sp = session.plan_session(_session(tmp_path), progress=False)
    assert len(calls) >= 2  # failed, re-planned, streamed again (part by part)
    (rep,) = sp.repetitions
    assert [(r["limit"], r["check"]) for r in rep.plan.backoff.raised
            if r["check"] == "session"] == [("platform_speed", "session")]
    item = sp.summary()["items"][0]["plans"][0]
    assert item["backoff"]["limits"]["platform_speed"]["amount"] >= 2e-4
    speed = np.linalg.norm(rep.plan.dense.omega, axis=1).max()
    assert speed <= SPEED - 2e-4 + 1e-12
    assert speed >= SPEED - 1e-2  # it binds


@pytest.mark.parametrize(("time", "where"), [
    (1.3, r"items\[0\] \(dorsiflexion / plantarflexion, repetition 1 at 100 %, 0\.300 s into"),
    (0.5, r"the rest from 0\.000 s to 1\.000 s"),
])
def test_a_session_that_cannot_be_replanned_names_the_item(tmp_path, monkeypatch, time,
                                                           where) -> None:
    import re

    import prs3opt.session as session
    from prs3opt.exceptions import VerificationError

    def failing(problem, dense, trajectory=None, **kwargs):
        raise _failure("drive_thrust", time, 1.0, 30.0)  # no OCP row: not re-planned

    monkeypatch.setattr(session, "stream_for", failing)
    with pytest.raises(VerificationError) as info:
        session.plan_session(_session(tmp_path), progress=False)
    assert re.search(where, str(info.value)), str(info.value)
    assert "drive_thrust" in str(info.value) and "\n" not in str(info.value)
