"""Tests of the MuJoCo virtual prototype in prs3opt.oracles.prototype.

Expected values come from the geometry of MODEL.md derived by hand here (closed-form parasitic
motion, slider heights, static equilibrium), from finite differences of the prototype's own
positions, and from MuJoCo's energy, never from the prototype's inverse dynamics itself.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from numpy.testing import assert_allclose

from prs3opt.config import Payload, Wrench, load_robot_config
from prs3opt.exceptions import KinematicsError
from prs3opt.oracles.mjcf import build_mjcf, export_mjcf
from prs3opt.oracles.prototype import NEWTON_TOLERANCE, Prototype
from prs3opt.oracles.rotations import euler_xyz, quat_xyz

G = 9.81
R_PLAT, R_BASE, LENGTH = 0.150, 0.250, 0.250
M_PLAT, M_LINK, M_SLIDER, J_LINK = 5.514, 0.624, 0.22, 1.150e-3
PHI = np.deg2rad([0.0, 120.0, 240.0])
PAYLOAD = Payload(mass=3.0, centroid=(0.02, -0.01, 0.08), inertia=(0.02, 0.03, 0.01))
WRENCH = Wrench(
    force=(5.0, "3*cos(t)", "-50 - 10*sin(2*t)"),
    moment=("0.5*t", 0.0, -1.0),
    point=(0.05, 0.0, 0.02),
    frame="platform",
)


@pytest.fixture(scope="module")
def robot():
    return load_robot_config("paper")


@pytest.fixture(scope="module")
def proto(robot):
    return Prototype(robot)


@pytest.fixture(scope="module")
def proto_payload(robot):
    return Prototype(robot, PAYLOAD)


def rot_xyz(a: float, b: float, g: float) -> np.ndarray:
    """R = Rx(a) Ry(b) Rz(g), written out independently of the module."""
    ca, sa, cb, sb, cg, sg = (
        math.cos(a),
        math.sin(a),
        math.cos(b),
        math.sin(b),
        math.cos(g),
        math.sin(g),
    )
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cg, -sg, 0], [sg, cg, 0], [0, 0, 1]])
    return rx @ ry @ rz


def closed_form(z: float, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """(x, y, gamma) and H_i from "N_i lies in the vertical radial plane of rail i".

    Rail 1 gives y = -r R10; rails 2 and 3 added give R01 = R10, that is
    tan(gamma) = -sin(a) sin(b) / (cos(a) + cos(b)); subtracted they give x = r (R00 - R11) / 2.
    Then H_i = N_i,z + sqrt(L^2 - (R - rho_i)^2).
    """
    g = math.atan2(-math.sin(a) * math.sin(b), math.cos(a) + math.cos(b))
    rot = rot_xyz(a, b, g)
    p = np.array([0.5 * R_PLAT * (rot[0, 0] - rot[1, 1]), -R_PLAT * rot[1, 0], z])
    heights = []
    for phi in PHI:
        e_r = np.array([math.cos(phi), math.sin(phi), 0.0])
        n_i = p + rot @ (R_PLAT * e_r)
        rho = n_i @ e_r
        heights.append(n_i[2] + math.sqrt(LENGTH**2 - (R_BASE - rho) ** 2))
    return np.array([p[0], p[1], g]), np.array(heights)


def paper_motion(t: np.ndarray, z_amp: float = 0.0):
    """alpha = 0.2 sin(pi t), beta = 0.2 cos(pi t), z = z_amp sin(pi t) and derivatives."""
    w = math.pi
    s, c = np.sin(w * t), np.cos(w * t)
    q = np.column_stack([z_amp * s, 0.2 * s, 0.2 * c])
    dq = np.column_stack([z_amp * w * c, 0.2 * w * c, -0.2 * w * s])
    return q, dq, -(w**2) * q


# ------------------------------------------------------------------------------ the model


@pytest.mark.parametrize("payload", [None, PAYLOAD])
def test_mjcf_compiles_with_the_config_masses(robot, payload):
    model = mujoco.MjModel.from_xml_string(build_mjcf(robot, payload))
    extra = 0.0 if payload is None else payload.mass
    assert model.body_mass.sum() == pytest.approx(
        M_PLAT + 3 * (M_LINK + M_SLIDER) + extra, rel=1e-15
    )
    assert model.body("platform").mass[0] == pytest.approx(M_PLAT)
    assert_allclose(model.body("platform").inertia, [3.110e-3, 3.110e-3, 6.200e-3])
    for i in range(1, 4):
        assert model.body(f"slider{i}").mass[0] == pytest.approx(M_SLIDER)
        link = model.body(f"link{i}")
        assert link.mass[0] == pytest.approx(M_LINK)
        assert_allclose(link.ipos, [0.0, 0.0, -LENGTH / 2])  # centroid at mid-link
        assert link.inertia[1] == pytest.approx(J_LINK)  # about the hinge axis (local y)
        assert_allclose(model.joint(f"hinge{i}").axis, [0, 1, 0])
        assert model.actuator(f"actuator{i}").gear[0] == 1.0
    assert (model.nq, model.nv, model.nu, model.neq) == (13, 12, 3, 3)
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
    assert np.all(model.dof_damping == 0) and np.all(model.dof_armature == 0)
    assert not np.any(model.jnt_limited)
    assert_allclose(model.opt.gravity, [0, 0, -G])
    if payload is not None:
        assert model.body("payload").mass[0] == pytest.approx(payload.mass)


def test_export_mjcf_writes_atomically(robot, tmp_path: Path):
    path = export_mjcf(robot, tmp_path / "prs3.xml")
    assert path == tmp_path / "prs3.xml"
    assert [p.name for p in tmp_path.iterdir()] == ["prs3.xml"]  # no temporary file left
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_fwdPosition(model, data)
    assert np.abs(data.efc_pos).max() < 1e-15  # the home keyframe is assembled


def test_quaternion_and_angles_round_trip():
    rng = np.random.default_rng(3)
    angles = rng.uniform(-1.2, 1.2, size=(20, 3))
    quats = quat_xyz(angles[:, 0], angles[:, 1], angles[:, 2])
    for a, q in zip(angles, quats, strict=True):
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, q)
        assert_allclose(mat.reshape(3, 3), rot_xyz(*a), atol=1e-15)
    assert_allclose(euler_xyz(quats), angles, atol=1e-14)


# ------------------------------------------------------------------------------ kinematics


def test_home_pose(proto):
    sol = proto.solve_pose(0.0, 0.0, 0.0)
    assert_allclose(sol.H[0], [0.229128784747792] * 3, rtol=0, atol=1e-14)
    assert_allclose(np.sin(sol.theta[0]), [0.4] * 3, rtol=0, atol=1e-14)
    assert_allclose(sol.parasitic[0], [0.0, 0.0, 0.0], atol=1e-15)


def test_random_poses_match_the_closed_form(proto):
    rng = np.random.default_rng(7)
    z, a, b = rng.uniform(-0.03, 0.03, 25), rng.uniform(-0.3, 0.3, 25), rng.uniform(-0.3, 0.3, 25)
    sol = proto.solve_pose(z, a, b)
    model, data = proto.model, mujoco.MjData(proto.model)
    for k in range(z.size):
        data.qpos[:] = sol.qpos[k]
        mujoco.mj_fwdPosition(model, data)
        assert np.abs(data.efc_pos).max() < 1e-12  # MuJoCo's connect residual
        parasitic, heights = closed_form(z[k], a[k], b[k])
        assert_allclose(sol.parasitic[k], parasitic, rtol=0, atol=1e-13)
        assert_allclose(sol.H[k], heights, rtol=0, atol=1e-13)
        assert_allclose(data.xpos[model.body("platform").id][2], z[k], atol=1e-15)
        # Link frames obey N_i = Q_i + L (-sin(theta) e_r - cos(theta) e_z).
        for i, phi in enumerate(PHI):
            e_r = np.array([math.cos(phi), math.sin(phi), 0.0])
            th = sol.theta[k, i]
            tip = R_BASE * e_r + np.array([0, 0, sol.H[k, i]])
            tip += LENGTH * (-math.sin(th) * e_r - math.cos(th) * np.array([0, 0, 1.0]))
            assert_allclose(data.site_xpos[model.site(f"anchor{i + 1}").id], tip, atol=1e-13)
    assert sol.residual.max() < NEWTON_TOLERANCE


def test_unreachable_pose_raises_naming_the_sample(proto):
    # beta = 1.5 rad puts N_1 at the radial distance r (1.5 cos(beta) - 0.5) = -0.059 m, farther
    # than L from rail 1 (R - rho > L): no slider height reaches it.
    with pytest.raises(KinematicsError, match="sample 1.*beta = 1.5"):
        proto.solve_pose([0.0, 0.0], [0.0, 0.0], [0.0, 1.5])
    proto.solve_pose(0.0, 0.0, 1.2)  # still reachable: R - rho = 0.2435 m < L


def test_velocities_and_accelerations_match_finite_differences(proto):
    t = np.linspace(0.0, 1.0, 9)
    h = 1e-5
    sol = proto.solve_motion(*paper_motion(t, z_amp=0.01))
    plus = proto.solve_motion(*paper_motion(t + h, z_amp=0.01))
    minus = proto.solve_motion(*paper_motion(t - h, z_amp=0.01))
    pose_p = proto.solve_pose(*paper_motion(t + h, z_amp=0.01)[0].T)
    pose_m = proto.solve_pose(*paper_motion(t - h, z_amp=0.01)[0].T)
    for name in ("H", "theta", "parasitic"):
        fd = (getattr(pose_p, name) - getattr(pose_m, name)) / (2 * h)
        rate = getattr(sol, "d" + name)
        assert np.abs(rate).max() > 1e-3
        assert_allclose(rate, fd, rtol=0, atol=1e-7 * np.abs(rate).max())
        fd2 = (getattr(plus, "d" + name) - getattr(minus, "d" + name)) / (2 * h)
        acc = getattr(sol, "dd" + name)
        assert_allclose(acc, fd2, rtol=0, atol=1e-7 * np.abs(acc).max())
    fd_qvel = (plus.qvel - minus.qvel) / (2 * h)
    assert_allclose(sol.qacc, fd_qvel, rtol=0, atol=1e-7 * np.abs(sol.qacc).max())
    # The platform's true angular velocity (in D) against dR/dt from the solved poses.
    fa = proto.model.joint("platform").qposadr[0]
    for k in range(t.size):
        mats = []
        for qpos in (pose_p.qpos[k], pose_m.qpos[k], sol.qpos[k]):
            m = np.zeros(9)
            mujoco.mju_quat2Mat(m, qpos[fa + 3 : fa + 7])
            mats.append(m.reshape(3, 3))
        skew = mats[2].T @ (mats[0] - mats[1]) / (2 * h)
        omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        assert_allclose(sol.qvel[k, 9:12], omega, atol=1e-8)


# ------------------------------------------------------------------------------ dynamics


def test_static_home_forces_carry_a_third_of_the_weight(proto):
    res = proto.inverse_dynamics([0.0], [[0, 0, 0]], [[0, 0, 0]], [[0, 0, 0]])
    expected = (5.514 + 3 * (0.624 + 0.22)) * 9.81 / 3
    assert expected == pytest.approx(26.31042)
    assert_allclose(res.force[0], [expected] * 3, rtol=1e-9)
    # The links hang the platform: each pulls it up by a third of its weight.
    assert_allclose(-res.reaction[0, 2::3], [M_PLAT * G / 3] * 3, rtol=1e-9)


def test_payload_at_the_centre_and_off_centre(robot, proto_payload):
    centred = Prototype(robot, Payload(mass=4.0, centroid=(0.0, 0.0, 0.1), inertia=(0.03,) * 3))
    weight = (M_PLAT + 3 * (M_LINK + M_SLIDER) + 4.0) * G
    res = centred.inverse_dynamics([0.0], [[0, 0, 0]], [[0, 0, 0]], [[0, 0, 0]])
    assert_allclose(res.force[0], [weight / 3] * 3, rtol=1e-9)
    res = proto_payload.inverse_dynamics([0.0], [[0.01, 0.1, -0.05]], [[0, 0, 0]], [[0, 0, 0]])
    weight = (M_PLAT + 3 * (M_LINK + M_SLIDER) + PAYLOAD.mass) * G
    assert res.force[0].sum() == pytest.approx(weight, rel=1e-9)
    assert np.ptp(res.force[0]) > 1.0  # off-centre: the sliders share it unequally


def test_wrench_frames_agree(proto):
    q = np.array([[0.01, 0.15, -0.1]])
    pose = proto.solve_pose(*q.T)
    gamma = pose.parasitic[0, 2]
    rot = rot_xyz(q[0, 1], q[0, 2], gamma)
    f_w, m_w = np.array([3.0, -2.0, -40.0]), np.array([0.5, 1.0, -0.3])
    world = Wrench(force=tuple(f_w), moment=tuple(m_w), point=(0.03, 0.02, 0.05))
    local = Wrench(
        force=tuple(rot.T @ f_w),
        moment=tuple(rot.T @ m_w),
        point=(0.03, 0.02, 0.05),
        frame="platform",
    )
    zero = np.zeros((1, 3))
    a = proto.inverse_dynamics([0.0], q, zero, zero, wrench=world)
    b = proto.inverse_dynamics([0.0], q, zero, zero, wrench=local)
    c = proto.inverse_dynamics([0.0], q, zero, zero)
    assert_allclose(a.force, b.force, rtol=1e-12)
    # Static vertical balance: the sliders take the weight and the wrench's vertical force.
    assert a.force.sum() - c.force.sum() == pytest.approx(-f_w[2], rel=1e-9)


def test_transverse_link_inertia_does_not_enter(robot):
    t = np.linspace(0.0, 1.0, 5)
    base = Prototype(robot)
    ref = base.inverse_dynamics(t, *paper_motion(t, 0.01)).force
    changed = Prototype(robot)
    for i in range(1, 4):
        changed.model.body(f"link{i}").inertia[[0, 2]] = [5 * J_LINK, 4 * J_LINK]
    assert_allclose(changed.inverse_dynamics(t, *paper_motion(t, 0.01)).force, ref, rtol=1e-12)
    for i in range(1, 4):  # the moment about the hinge axis does enter (the test can fail)
        changed.model.body(f"link{i}").inertia[1] = 2 * J_LINK
    other = changed.inverse_dynamics(t, *paper_motion(t, 0.01)).force
    assert np.abs(other - ref).max() > 1e-4  # N; the slow link rotation makes it small


def _energy(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Kinetic + potential energy computed here: 1/2 v'Mv + sum m g z_com."""
    data = mujoco.MjData(model)
    mass = np.zeros((model.nv, model.nv))
    out = np.zeros(qpos.shape[0])
    for k in range(qpos.shape[0]):
        data.qpos[:], data.qvel[:] = qpos[k], qvel[k]
        mujoco.mj_fwdPosition(model, data)
        mujoco.mj_fullM(model, data, mass)
        potential = G * (model.body_mass * data.xipos[:, 2]).sum()
        out[k] = 0.5 * qvel[k] @ mass @ qvel[k] + potential
    return out


def test_power_balance_with_payload_and_wrench(proto_payload):
    proto = proto_payload
    t = np.linspace(0.0, 2.0, 11)
    h = 1e-4
    res = proto.inverse_dynamics(t, *paper_motion(t, 0.01), wrench=WRENCH)
    ends = [proto.solve_motion(*paper_motion(t + s, 0.01)) for s in (-h, h)]
    energies = [_energy(proto.model, e.qpos, e.qvel) for e in ends]
    d_energy = (energies[1] - energies[0]) / (2 * h)
    # External power from the pose, computed here: f . v_point + m . omega (all in G).
    fa = proto.model.joint("platform").qposadr[0]
    fd = proto.model.joint("platform").dofadr[0]
    p_ext = np.zeros(t.size)
    for k, tk in enumerate(t):
        m = np.zeros(9)
        mujoco.mju_quat2Mat(m, res.qpos[k, fa + 3 : fa + 7])
        rot = m.reshape(3, 3)
        force = rot @ [5.0, 3 * math.cos(tk), -50 - 10 * math.sin(2 * tk)]
        moment = rot @ [0.5 * tk, 0.0, -1.0]
        omega = rot @ res.qvel[k, fd + 3 : fd + 6]
        v_point = res.qvel[k, fd : fd + 3] + np.cross(omega, rot @ np.array(WRENCH.point))
        p_ext[k] = force @ v_point + moment @ omega
    power = (res.force * res.dH).sum(axis=1) + p_ext
    assert np.abs(power).max() > 1.0
    assert_allclose(power, d_energy, rtol=0, atol=1e-6 * np.abs(power).max())
    # MuJoCo's own energy agrees with the one computed here.
    mj = proto.energy(ends[0].qpos, ends[0].qvel).sum(axis=1)
    assert_allclose(mj, energies[0], rtol=1e-12)


def test_forward_simulation_follows_the_motion(proto):
    """Open-loop, the drift comes from the linear interpolation of F between samples.

    Its error is at most dt^2/8 |F''|, so the drift must shrink like dt^2 (ideally 100x for 10x
    denser samples); the rigid model agrees with MuJoCo's own integration in that limit.
    """
    drifts, violations = [], []
    for n in (101, 1001):
        t = np.linspace(0.0, 1.0, n)
        q, dq, ddq = paper_motion(t, 0.01)
        res = proto.inverse_dynamics(t, q, dq, ddq)
        sim = proto.simulate(t, res.force, q[0], dq[0])
        drifts.append(np.abs(sim.q - q)[:, 1:].max())
        violations.append(sim.violation.max())
        assert_allclose(sim.parasitic[-1], res.parasitic[-1], atol=10 * drifts[-1])
    assert drifts[0] < 1e-4  # rad, samples every 10 ms
    assert drifts[1] < 1e-6  # rad, samples every 1 ms
    assert drifts[0] / drifts[1] > 30
    assert max(violations) < 1e-8  # m
