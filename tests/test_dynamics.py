"""Dynamics of the 3-PRS robot: statics, energies, power balance, identities, compiled path.

References are derived here: MODEL.md's masses typed in, energies rebuilt with numpy from
the body points and finite differences in time, the energy derivative by automatic
differentiation along the exact motion.
"""

from __future__ import annotations

import dataclasses
import subprocess

import casadi as ca
import numpy as np
import pytest
from conftest import PAPER, bodies, d_dt, random_poses

from prs3opt.config import Payload, Wrench
from prs3opt.model.cache import COMPILED, cache_dir, compiled_functions, find_compiler
from prs3opt.model.dynamics import LOAD_SIZE, lagrange_expression
from prs3opt.model.load import Load
from prs3opt.model.robot import load_robot
from prs3opt.model.symbolic import symbolic_model

G = PAPER["g"]
ROBOT_MASS = PAPER["m_N"] + 3 * (PAPER["m_L"] + PAPER["m_h"])  # every body carried by the sliders

PAYLOAD = Payload(mass=2.5, centroid=(0.03, -0.02, 0.08),  # a foot: full inertia matrix
                  inertia=((0.020, 0.002, -0.001), (0.002, 0.018, 0.0015),
                           (-0.001, 0.0015, 0.006)))
WRENCH = Wrench(force=("3*sin(t)", "0", "-20"), moment=("0.5", "0", "cos(2*t)"),
                point=(0.05, 0, 0.02), frame="platform")
WRENCH_WORLD = Wrench(force=("2*cos(3*t)", "-4", "5*sin(t)"), moment=("0", "0.3*t", "-0.2"),
                      point=(-0.04, 0.06, 0.01), frame="world")


def _wrench_values(wrench: Wrench, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The test's own numbers for the two wrenches above: (force, moment), each (N, 3)."""
    z = np.zeros_like(t)
    if wrench is WRENCH:
        return (np.column_stack([3 * np.sin(t), z, z - 20]),
                np.column_stack([z + 0.5, z, np.cos(2 * t)]))
    assert wrench is WRENCH_WORLD
    return (np.column_stack([2 * np.cos(3 * t), z - 4, 5 * np.sin(t)]),
            np.column_stack([z, 0.3 * t, z - 0.2]))


def _motion(fz, fa, fb):
    """q(t) and its exact derivatives (CasADi AD), and the symbolic pieces for composition."""
    t = ca.SX.sym("t")
    q = ca.vertcat(fz(t), fa(t), fb(t))
    dq = ca.jacobian(q, t)
    ddq = ca.jacobian(dq, t)
    fun = ca.Function("motion", [t], [q, dq, ddq])

    def at(times):
        times = np.atleast_1d(np.asarray(times, dtype=float))
        return [np.asarray(o).T for o in fun.map(times.size)(times.reshape(1, -1))]

    at.symbolic = (t, q, dq)
    return at


MOTIONS = {
    "paper": (_motion(lambda t: 0 * t, lambda t: 0.2 * ca.sin(np.pi * t),
                      lambda t: 0.2 * ca.cos(np.pi * t)), np.linspace(0, 4, 401)),
    "fast": (_motion(lambda t: 0.005 * ca.sin(9 * t), lambda t: 0.25 * ca.sin(4 * np.pi * t),
                     lambda t: 0.2 * ca.cos(3 * np.pi * t + 0.3)), np.linspace(0, 1, 201)),
    "moves_z": (_motion(lambda t: 0.03 * ca.sin(2 * np.pi * t), lambda t: 0.1 * ca.sin(np.pi * t),
                        lambda t: 0.05 + 0 * t), np.linspace(0, 2, 201)),
}


def _payload_vector(payload: Payload | None) -> np.ndarray:
    return Load(payload=payload).vectors(np.zeros(1))[0] if payload else np.zeros(LOAD_SIZE)


def _random_payload(rng: np.random.Generator) -> Payload:
    """A random rigid body: principal moments obeying the triangle inequality, rotated."""
    a, b = rng.uniform(0.004, 0.03, size=2)
    c = rng.uniform(abs(a - b) + 1e-4, a + b - 1e-4)
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    inertia = rot @ np.diag([a, b, c]) @ rot.T
    inertia = 0.5 * (inertia + inertia.T)
    return Payload(mass=rng.uniform(0.5, 5.0), centroid=tuple(rng.uniform(-0.1, 0.1, size=3)),
                   inertia=tuple(tuple(row) for row in inertia))


def _random_states(rng, n):
    q = random_poses(rng, n)
    dq = rng.normal(size=(n, 3)) * [0.05, 1.0, 1.0]
    ddq = rng.normal(size=(n, 3)) * [0.5, 5.0, 5.0]
    return q, dq, ddq


# ---------------------------------------------------------------------------- independent energies
def _reference_energy(robot, motion, t, payload=None):
    """T and V of MODEL.md's bodies, from numpy points and 8th-order differences in time."""
    def part(name):
        return lambda tt: bodies(robot, motion(tt)[0])[name]

    b = bodies(robot, motion(t)[0])
    v_p, d_rot = d_dt(part("p"), t), d_dt(part("R"), t)
    v_c, d_h, d_theta = d_dt(part("C"), t), d_dt(part("H"), t), d_dt(part("theta"), t)
    w_hat_body = np.einsum("nji,njk->nik", b["R"], d_rot)  # R^T dR/dt
    w_b = np.column_stack([w_hat_body[:, 2, 1], w_hat_body[:, 0, 2], w_hat_body[:, 1, 0]])
    kin = 0.5 * PAPER["m_N"] * (v_p**2).sum(1)
    kin += 0.5 * np.einsum("ni,i,ni->n", w_b, np.array(PAPER["J_N"]), w_b)
    kin += (0.5 * PAPER["m_h"] * d_h**2 + 0.5 * PAPER["J_L"] * d_theta**2).sum(1)
    kin += 0.5 * PAPER["m_L"] * (v_c**2).sum(axis=(1, 2))
    pot = G * (PAPER["m_N"] * b["p"][:, 2] + PAPER["m_h"] * b["H"].sum(1)
               + PAPER["m_L"] * b["C"][:, :, 2].sum(1))
    if payload is not None:
        c = np.array(payload.centroid)

        def point(tt):
            bb = bodies(robot, motion(tt)[0])
            return bb["p"] + bb["R"] @ c

        v_pay = d_dt(point, t)
        inertia = np.array(payload.inertia_matrix())
        kin += 0.5 * payload.mass * (v_pay**2).sum(1)
        kin += 0.5 * np.einsum("ni,ij,nj->n", w_b, inertia, w_b)
        pot += G * payload.mass * point(t)[:, 2]
    return kin, pot


def _reference_external_power(robot, motion, t, wrench):
    """f . v_P + m . omega for the wrench, with P and omega from numpy differences."""
    a = np.array(wrench.point)

    def point(tt):
        bb = bodies(robot, motion(tt)[0])
        return bb["p"] + bb["R"] @ a

    rot = bodies(robot, motion(t)[0])["R"]
    w_hat = np.einsum("nij,nkj->nik", d_dt(lambda tt: bodies(robot, motion(tt)[0])["R"], t), rot)
    omega = np.column_stack([w_hat[:, 2, 1], w_hat[:, 0, 2], w_hat[:, 1, 0]])
    force, moment = _wrench_values(wrench, t)
    if wrench.frame == "platform":
        force, moment = np.einsum("nij,nj->ni", rot, force), np.einsum("nij,nj->ni", rot, moment)
    return (force * d_dt(point, t)).sum(1) + (moment * omega).sum(1)


@pytest.mark.parametrize("name", list(MOTIONS))
@pytest.mark.parametrize("with_payload", [False, True], ids=["bare", "payload"])
def test_energies_match_the_bodies(robot, name, with_payload):
    motion, t = MOTIONS[name]
    t = t[::10]
    payload = PAYLOAD if with_payload else None
    q, dq, _ = motion(t)
    kin, pot, _ = robot.energy(q, dq, Load(payload=payload), t)
    kin_ref, pot_ref = _reference_energy(robot, motion, t, payload)
    # Round-off of the 8th-order differences ~ 1e-12 of the velocities; 1e-9 of the scale.
    assert np.abs(kin - kin_ref).max() < 1e-9 * np.abs(kin_ref).max()
    assert np.abs(pot - pot_ref).max() < 1e-12 * np.abs(pot_ref).max()


@pytest.mark.parametrize("wrench", [WRENCH, WRENCH_WORLD], ids=["platform", "world"])
def test_external_power_matches_the_wrench(robot, wrench):
    motion, t = MOTIONS["moves_z"]
    t = t[::5]
    q, dq, _ = motion(t)
    p_ext = robot.energy(q, dq, Load(payload=PAYLOAD, wrench=wrench), t)[2]
    ref = _reference_external_power(robot, motion, t, wrench)
    assert np.abs(p_ext - ref).max() < 1e-9 * np.abs(ref).max()


# ---------------------------------------------------------------------------- statics
def test_static_home_pose_carries_a_third_of_the_weight_each(robot):
    f = robot.inverse_dynamics(np.zeros(3), np.zeros(3), np.zeros(3))
    expected = (5.514 + 3 * (0.624 + 0.22)) * 9.81 / 3
    assert round(expected, 2) == 26.31
    np.testing.assert_allclose(f[0], expected, rtol=1e-9)


def test_payload_at_the_centre_adds_its_weight_evenly(robot):
    load = Load(payload=Payload(mass=3.0, centroid=(0, 0, 0), inertia=(0.01, 0.01, 0.01)))
    f = robot.inverse_dynamics(np.zeros(3), np.zeros(3), np.zeros(3), load)
    np.testing.assert_allclose(f[0], (ROBOT_MASS + 3.0) * G / 3, rtol=1e-9)


def test_at_rest_the_sliders_carry_the_total_weight(robot, rng):
    # Rails are vertical and the prismatic joints frictionless: the rails push only
    # horizontally, so vertical balance of the whole robot gives sum F = total weight, at any
    # pose and for any payload offset.
    q = random_poses(rng, 50)
    zero = np.zeros_like(q)
    for payload in (None, PAYLOAD, _random_payload(rng)):
        mass = ROBOT_MASS + (payload.mass if payload else 0.0)
        f = robot.inverse_dynamics(q, zero, zero, Load(payload=payload))
        np.testing.assert_allclose(f.sum(axis=1), mass * G, rtol=1e-12)


def _grad8(f, q, h=1e-4):
    """Gradient (N, m, 3) of f(q) -> (N, m) by 8th-order central differences."""
    cols = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        cols.append(sum(c * (f(q + k * e) - f(q - k * e)) for k, c in
                        {1: 4 / 5, 2: -1 / 5, 3: 4 / 105, 4: -1 / 280}.items()) / h)
    return np.stack(cols, axis=-1)


def test_moment_balance_at_rest_by_virtual_work(robot, rng):
    # At rest, for every virtual displacement dq: sum_i F_i dH_i = dV, i.e. J^T F = grad V.
    # The alpha and beta rows are the moment balances about the tilt axes. J and grad V are
    # rebuilt here by differences of the heights and of the bodies' potential energy.
    q = random_poses(rng, 40)
    payload = Payload(mass=4.0, centroid=(0.06, -0.03, 0.05), inertia=(0.02, 0.02, 0.01))
    c = np.array(payload.centroid)

    def potential(qq):
        b = bodies(robot, qq)
        z_pay = (b["p"] + b["R"] @ c)[:, 2]
        v = G * (PAPER["m_N"] * b["p"][:, 2] + PAPER["m_h"] * b["H"].sum(1)
                 + PAPER["m_L"] * b["C"][:, :, 2].sum(1) + payload.mass * z_pay)
        return v[:, None]

    grad_v = _grad8(potential, q)[:, 0, :]
    jac = _grad8(lambda qq: bodies(robot, qq)["H"], q)
    f_ref = np.linalg.solve(np.swapaxes(jac, 1, 2), grad_v[:, :, None])[:, :, 0]
    f = robot.inverse_dynamics(q, np.zeros_like(q), np.zeros_like(q), Load(payload=payload))
    np.testing.assert_allclose(f, f_ref, rtol=1e-8, atol=1e-8 * np.abs(f_ref).max())
    # the offset payload really does load the sliders unevenly
    assert np.ptp(f[0]) > 1.0


# ---------------------------------------------------------------------------- power balance
def _energy_rate(robot, motion, times, payload):
    """d(T + V)/dt along the motion, by CasADi AD of the energy Function through t."""
    t, q, dq = motion.symbolic
    kin, pot, _ = robot.function("energy")(q, dq, ca.DM(_payload_vector(payload)))
    rate = ca.Function("rate", [t], [ca.jacobian(kin + pot, t)])
    return np.asarray(rate.map(times.size)(times.reshape(1, -1))).ravel()


CASES = [("paper", None, None), ("fast", None, None), ("moves_z", None, None),
         ("paper", PAYLOAD, WRENCH), ("fast", PAYLOAD, WRENCH), ("moves_z", PAYLOAD, WRENCH_WORLD)]


@pytest.mark.parametrize(("name", "payload", "wrench"), CASES,
                         ids=[f"{c[0]}-{'load' if c[1] else 'bare'}" for c in CASES])
def test_power_balance(robot, name, payload, wrench):
    motion, t = MOTIONS[name]
    q, dq, ddq = motion(t)
    load = Load(payload=payload, wrench=wrench)
    f = robot.inverse_dynamics(q, dq, ddq, load, t)
    dh = robot.slider_motion(q, dq, ddq).dH
    p_ext = robot.energy(q, dq, load, t)[2]
    actuator = (f * dh).sum(axis=1)
    # The scale: the largest power flowing in the motion. AD is exact up to round-off, which
    # is ~1e-15 of that scale per operation, so 1e-9 leaves orders of magnitude of margin
    # while a wrong mass, inertia or load term shows as ~1e-3 .. 1 of it.
    scale = np.abs(actuator).max() + np.abs(p_ext).max()
    rate = _energy_rate(robot, motion, t, payload)
    assert np.abs(actuator + p_ext - rate).max() < 1e-9 * scale
    # Cross-check of the AD rate with an 8th-order difference of robot.energy in time.
    sub = t[1:-1:20]

    def energy(tt):
        qq, dd, _ = motion(tt)
        kin, pot, _ = robot.energy(qq, dd, load, tt)
        return kin + pot

    assert np.abs(d_dt(energy, sub) - rate[1:-1:20]).max() < 1e-8 * scale
    if wrench is not None:
        assert np.abs(p_ext).max() > 0.1  # the wrench does work along this motion


# ---------------------------------------------------------------------------- identities
def _load_vectors(rng, n, with_wrench=False):
    out = np.zeros((n, LOAD_SIZE))
    for i in range(n):
        out[i] = _payload_vector(_random_payload(rng)) if i % 4 else 0.0
    if with_wrench:
        out[:, 10:22] = rng.normal(size=(n, 12)) * 10
        out[:, 22:25] = rng.uniform(-0.1, 0.1, size=(n, 3))
    return out


def test_fast_euler_lagrange_equals_direct_lagrangian_ad(robot, rng):
    model = robot.model
    chain, dyn = model.chain, model.dynamics
    args = [chain.q, chain.dq, chain.ddq, dyn.load]
    fast = ca.Function("fast", args, [dyn.euler_lagrange])
    slow = ca.Function("slow", args, [lagrange_expression(dyn, chain)])
    n = 200
    q, dq, ddq = _random_states(rng, n)
    loads = _load_vectors(rng, n)
    a = np.asarray(fast.map(n)(q.T, dq.T, ddq.T, loads.T)).T
    b = np.asarray(slow.map(n)(q.T, dq.T, ddq.T, loads.T)).T
    scale = np.abs(b).max(axis=1, keepdims=True)
    assert np.all(np.abs(a - b) <= 1e-11 * scale)
    # and both differ from the gravity term alone: the motion terms are really in them
    assert np.abs(b[:, 1:]).max() > 1.0


@pytest.mark.parametrize("with_payload", [False, True], ids=["bare", "payload"])
def test_mass_matrix_is_spd_and_the_hessian_of_t(robot, rng, with_payload):
    n = 250
    q = random_poses(rng, n)
    payload = _random_payload(rng) if with_payload else None
    load = Load(payload=payload)
    m = robot.mass_matrix(q, load)
    assert m.shape == (n, 3, 3)
    scale = np.abs(m).max(axis=(1, 2))
    assert np.all(np.abs(m - np.swapaxes(m, 1, 2)).max(axis=(1, 2)) <= 1e-14 * scale)
    assert np.linalg.eigvalsh(m).min() > 0
    # T is quadratic in dq: T = dq^T M dq / 2, and second differences are exact, so
    # M_jj = 2 T(e_j) and M_jk = T(e_j + e_k) - T(e_j) - T(e_k).
    def kinetic(v):
        return robot.energy(q, np.broadcast_to(v, q.shape), load)[0]

    eye = np.eye(3)
    t_unit = [kinetic(eye[j]) for j in range(3)]
    for j in range(3):
        np.testing.assert_allclose(m[:, j, j], 2 * t_unit[j], rtol=1e-12)
        for k in range(j + 1, 3):
            hess = kinetic(eye[j] + eye[k]) - t_unit[j] - t_unit[k]
            np.testing.assert_allclose(m[:, j, k], hess, rtol=0, atol=1e-12 * scale.max())
    dq = rng.normal(size=(n, 3))
    kin = robot.energy(q, dq, load)[0]
    np.testing.assert_allclose(kin, 0.5 * np.einsum("ni,nij,nj->n", dq, m, dq), rtol=1e-12)
    # the payload is in M: it adds at least its mass to M_zz
    if payload is not None:
        bare = robot.mass_matrix(q)
        np.testing.assert_allclose(m[:, 0, 0] - bare[:, 0, 0], payload.mass, rtol=1e-12)


def test_forward_dynamics_inverts_inverse_dynamics(robot, rng):
    n = 200
    q, dq, ddq = _random_states(rng, n)
    loads = _load_vectors(rng, n, with_wrench=True)
    f = robot.evaluate("inverse_dynamics", q, dq, ddq, loads)[0]
    back = robot.evaluate("forward_dynamics", q, dq, f, loads)[0]
    tol = 1e-9 * np.maximum(1.0, np.abs(ddq).max(axis=1, keepdims=True))
    assert np.all(np.abs(back - ddq) <= tol)
    # the same through the public API with a time-varying wrench
    t = np.linspace(0, 2, n)
    load = Load(payload=PAYLOAD, wrench=WRENCH)
    f = robot.inverse_dynamics(q, dq, ddq, load, t)
    back = robot.forward_dynamics(q, dq, f, load, t)
    assert np.abs(back - ddq).max() <= 1e-9 * max(1.0, np.abs(ddq).max())


def test_wrench_time_dependence_reaches_the_forces(robot):
    # A time-varying wrench must be evaluated at each sample's own t: at rest at home, the
    # z row of J^T F = grad V - tau_ext reads sum F = weight - f_z (platform frame = world
    # frame at home, f_z = -20 N); the alpha and beta rows carry the moments.
    t = np.linspace(0, 3, 7)
    zero = np.zeros((7, 3))
    f = robot.inverse_dynamics(zero, zero, zero, Load(wrench=WRENCH), t)
    np.testing.assert_allclose(f.sum(axis=1), ROBOT_MASS * G + 20.0, rtol=1e-12)
    f0 = robot.inverse_dynamics(zero, zero, zero)
    assert np.abs(f - f0).std(axis=0).max() > 0.01  # changes with t (3 sin t, cos 2t)


# ---------------------------------------------------------------------------- compiled path
needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler found")


@pytest.fixture(scope="module")
def compiled_robot(tmp_path_factory):
    if find_compiler() is None:
        pytest.skip("no C compiler found")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PRS3OPT_CACHE", str(tmp_path_factory.mktemp("prs3opt_cache")))
        robot = load_robot("paper", compiled=True)
        assert robot.compiled is not None  # compiled here, into the temporary cache
    return robot


@needs_cc
def test_compiled_and_virtual_machine_agree(compiled_robot, rng):
    n = 300
    q, dq, ddq = _random_states(rng, n)
    dddq = rng.normal(size=(n, 3)) * 10
    loads = _load_vectors(rng, n, with_wrench=True)
    forces = rng.normal(size=(n, 3)) * 50
    inputs = {
        "kinematics": (q,),
        "derivatives": (q, dq, ddq, dddq),
        "inverse_dynamics": (q, dq, ddq, loads),
        "forward_dynamics": (q, dq, forces, loads),
        "mass_matrix": (q, loads),
    }
    assert set(inputs) == set(COMPILED)
    for name, args in inputs.items():
        cc = compiled_robot.evaluate(name, *args, compiled=True)
        vm = compiled_robot.evaluate(name, *args, compiled=False)
        assert len(cc) == len(vm)
        for a, b in zip(cc, vm, strict=True):
            assert a.shape == b.shape
            scale = np.abs(b).max(axis=1, keepdims=True) + 1e-300
            assert np.all(np.abs(a - b) <= 1e-12 * scale), name
    # The public API takes the compiled path by default and broadcasts a single load.
    load = Load(payload=PAYLOAD)
    f_cc = compiled_robot.inverse_dynamics(q, dq, ddq, load)
    f_vm = compiled_robot.inverse_dynamics(q, dq, ddq, load, compiled=False)
    np.testing.assert_allclose(f_cc, f_vm, rtol=1e-12, atol=1e-12 * np.abs(f_vm).max())


@needs_cc
def test_compiled_cache_is_reused(robot, tmp_path, monkeypatch):
    monkeypatch.setenv("PRS3OPT_CACHE", str(tmp_path))
    assert cache_dir() == tmp_path
    first = compiled_functions(robot.model, rebuild=True)
    assert first is not None
    files = sorted(tmp_path.iterdir())
    libs = [p for p in files if p.suffix == ".so"]
    # the library, its manifest and the lock its check and build ran under
    assert len(libs) == 1 and [p.name for p in files] == [libs[0].name, libs[0].name + ".json",
                                                          libs[0].name + ".lock"]
    before = libs[0].stat().st_mtime_ns

    def no_compiler(*args, **kwargs):
        raise AssertionError(f"compiled again: {args}")

    monkeypatch.setattr(subprocess, "run", no_compiler)
    monkeypatch.setattr(ca, "CodeGenerator", no_compiler)
    again = compiled_functions(robot.model)
    assert again is not None and set(again) == set(COMPILED)
    assert sorted(tmp_path.iterdir()) == files and libs[0].stat().st_mtime_ns == before
    q = random_poses(np.random.default_rng(1), 5)
    np.testing.assert_allclose(again["kinematics"](q)[3], robot.inverse_kinematics(*q.T).H,
                               rtol=1e-13)


def test_cache_key_changes_with_the_model(robot):
    cfg = robot.config
    heavier = cfg.model_copy(update={"masses": cfg.masses.model_copy(update={"platform": 6.0})})
    assert symbolic_model(heavier).key != robot.model.key
    assert symbolic_model(cfg) is robot.model  # built once per config


def test_limits_and_name_do_not_enter_the_model(robot):
    cfg = robot.config
    other = cfg.model_copy(update={"limits": cfg.limits.merged({"condition_max": 30.0}),
                                   "name": "renamed"})
    assert symbolic_model(other) is robot.model


@needs_cc
def test_cache_key_covers_the_generated_code(robot, tmp_path, monkeypatch):
    monkeypatch.setenv("PRS3OPT_CACHE", str(tmp_path))
    model = robot.model
    assert compiled_functions(model, rebuild=True) is not None
    # The same config with different Functions, as after an edit of prs3opt/model/dynamics.py.
    q, load = ca.SX.sym("q", 3), ca.SX.sym("load", LOAD_SIZE)
    doubled = ca.Function("mass_matrix", [q, load], [2 * model.functions["mass_matrix"](q, load)],
                          ["q", "load"], ["M"])
    edited = dataclasses.replace(model, functions={**model.functions, "mass_matrix": doubled})
    lib = compiled_functions(edited)
    q0 = random_poses(np.random.default_rng(2), 4)
    got = lib["mass_matrix"](q0, np.zeros(LOAD_SIZE))[0]
    np.testing.assert_allclose(got, 2 * robot.mass_matrix(q0).reshape(4, 9), rtol=1e-12)
