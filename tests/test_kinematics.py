"""Kinematics of the 3-PRS robot against references rebuilt from MODEL.md's geometry.

Every expected value is derived in this file (numpy geometry, finite differences, symmetry),
never taken from prs3opt itself.
"""

from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pytest
from conftest import E_R, PAPER, U_T, bodies, d_dt, random_poses

from prs3opt.exceptions import KinematicsError, WorkspaceError
from prs3opt.limits import LIMITS

N_POSES = 1200


@pytest.fixture
def poses(rng: np.random.Generator) -> np.ndarray:
    return random_poses(rng, N_POSES)


def _motion(fz, fa, fb):
    """A motion q(t) = (fz, fa, fb)(t) and its exact derivatives up to the third (CasADi AD)."""
    t = ca.SX.sym("t")
    q = ca.vertcat(fz(t), fa(t), fb(t))
    dq = ca.jacobian(q, t)
    ddq = ca.jacobian(dq, t)
    dddq = ca.jacobian(ddq, t)
    fun = ca.Function("motion", [t], [q, dq, ddq, dddq])

    def at(times):
        times = np.atleast_1d(np.asarray(times, dtype=float))
        out = fun.map(times.size)(times.reshape(1, -1))
        return [np.asarray(o).T for o in out]

    return at


# A smooth motion that moves every coordinate, with different frequencies.
WOBBLE = _motion(
    lambda t: 0.03 * ca.sin(2.1 * t + 0.3),
    lambda t: 0.25 * ca.sin(1.7 * t) * ca.cos(0.4 * t),
    lambda t: 0.2 * ca.cos(2.3 * t - 0.5),
)
PAPER_MOTION = _motion(
    lambda t: 0 * t, lambda t: 0.2 * ca.sin(np.pi * t), lambda t: 0.2 * ca.cos(np.pi * t)
)


# ---------------------------------------------------------------------------- parasitic motion
def test_poses_are_reachable(robot, poses):
    k = robot.inverse_kinematics(poses[:, 0], poses[:, 1], poses[:, 2])
    assert poses.shape[0] >= 1000
    assert np.all(k.root_argument > 0)
    assert np.all(np.isfinite(k.H))


def test_parasitic_closed_form_satisfies_the_constraints(robot, poses):
    b = bodies(robot, poses)
    n, big_q = b["N"], b["Q"]
    # N_i in the vertical radial plane of rail i: N_i . u_i = 0 (m).
    in_plane = np.einsum("nki,ki->nk", n, U_T)
    assert np.abs(in_plane).max() < 1e-12
    # Link length |Q_i - N_i| = L.
    length = np.linalg.norm(big_q - n, axis=2)
    assert np.abs(length - PAPER["L"]).max() < 1e-12
    # The link points down from the slider: N_i below Q_i.
    assert np.all(n[:, :, 2] < big_q[:, :, 2])
    # Radial distance of N_i is R - L sin(theta_i) and N_i,z = H_i - L cos(theta_i) (MODEL.md).
    rho = np.einsum("nki,ki->nk", n, E_R)
    theta = b["theta"]
    assert np.abs(rho - (PAPER["R"] - PAPER["L"] * np.sin(theta))).max() < 1e-12
    assert np.abs(n[:, :, 2] - (b["H"] - PAPER["L"] * np.cos(theta))).max() < 1e-12


def test_root_argument_and_cone_match_the_geometry(robot, poses):
    b = bodies(robot, poses)
    k = b["k"]
    rho = np.einsum("nki,ki->nk", b["N"], E_R)
    assert np.abs(k.root_argument - (PAPER["L"] ** 2 - (PAPER["R"] - rho) ** 2)).max() < 1e-14
    up = (b["Q"] - b["N"]) / PAPER["L"]
    normal = b["R"][:, :, 2]
    cone = np.arccos(np.clip(np.einsum("nki,ni->nk", up, normal), -1, 1))
    assert np.abs(k.cone - cone).max() < 1e-7  # arccos near 0.4 rad: conditioning ~ 1/sin


def test_inverse_kinematics_accepts_scalars_and_arrays(robot):
    one = robot.inverse_kinematics(0.01, 0.1, -0.05)
    many = robot.inverse_kinematics([0.0, 0.01], [0.0, 0.1], [0.0, -0.05])
    assert one.H.shape == (1, 3) and one.x.shape == (1,) and one.jacobian.shape == (1, 3, 3)
    assert many.H.shape == (2, 3) and many.cone.shape == (2, 3)
    np.testing.assert_array_equal(many.H[1], one.H[0])


# ---------------------------------------------------------------------------- forward kinematics
def test_ik_fk_round_trip_from_home(robot, poses):
    h = robot.inverse_kinematics(poses[:, 0], poses[:, 1], poses[:, 2]).H
    f = robot.forward_kinematics(h, mode="home")
    assert np.abs(f.q - poses).max() < 1e-10
    assert f.residual.max() < 1e-12
    k = robot.inverse_kinematics(poses[:, 0], poses[:, 1], poses[:, 2])
    assert np.abs(f.x - k.x).max() < 1e-10 and np.abs(f.y - k.y).max() < 1e-10
    assert np.abs(f.gamma - k.gamma).max() < 1e-10


def test_ik_fk_round_trip_along_a_smooth_path(robot):
    for motion, t in ((PAPER_MOTION, np.linspace(0, 4, 401)), (WOBBLE, np.linspace(0, 6, 601))):
        q = motion(t)[0]
        h = robot.inverse_kinematics(q[:, 0], q[:, 1], q[:, 2]).H
        f = robot.forward_kinematics(h, mode="previous", seed=q[0])
        assert np.abs(f.q - q).max() < 1e-10


def test_fk_converges_from_a_perturbed_seed(robot, rng):
    for q in random_poses(rng, 15):
        h = robot.inverse_kinematics(*q).H
        seed = q + rng.uniform([-0.01, -0.05, -0.05], [0.01, 0.05, 0.05])
        f = robot.forward_kinematics(h, seed=seed, mode="home")
        assert np.abs(f.q[0] - q).max() < 1e-10


def test_fk_unreachable_heights_name_the_sample(robot):
    good = robot.inverse_kinematics([0.0, 0.01, 0.0, 0.0], [0.0, 0.1, 0.0, 0.0],
                                    [0.0, 0.0, 0.1, 0.0]).H
    h = good.copy()
    h[2] = [0.10, 0.35, 0.2291]  # sliders 0.25 m apart: no platform of radius 0.15 fits
    with pytest.raises(KinematicsError, match=r"\bsample 2\b"):
        robot.forward_kinematics(h, mode="home")


# ---------------------------------------------------------------------------- derivatives
def test_jacobian_matches_central_differences(robot, rng):
    q = random_poses(rng, 200)
    jac = robot.jacobian(q[:, 0], q[:, 1], q[:, 2])
    # Central difference, step 1e-6: truncation ~ h^2 |H'''| / 6 ~ 1e-13, round-off
    # ~ eps |H| / h ~ 5e-11; 1e-8 leaves a factor 200 while a wrong entry is O(0.01 .. 1).
    h = 1e-6
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        plus = robot.inverse_kinematics(*(q + e).T).H
        minus = robot.inverse_kinematics(*(q - e).T).H
        fd = (plus - minus) / (2 * h)
        assert np.abs(jac[:, :, j] - fd).max() < 1e-8
    # dH/dz = 1 exactly: a vertical translation lifts every point of the chain by dz.
    assert np.abs(jac[:, :, 0] - 1.0).max() < 1e-13


def test_dh_equals_jacobian_times_dq(robot, rng):
    q = random_poses(rng, 300)
    dq = rng.normal(size=(300, 3)) * [0.05, 1.0, 1.0]
    ddq = rng.normal(size=(300, 3))
    jac = robot.jacobian(q[:, 0], q[:, 1], q[:, 2])
    s = robot.slider_motion(q, dq, ddq)
    np.testing.assert_allclose(s.dH, np.einsum("nij,nj->ni", jac, dq), rtol=0, atol=1e-14)
    np.testing.assert_allclose(s.H, robot.inverse_kinematics(*q.T).H, rtol=0, atol=1e-15)


@pytest.mark.parametrize("which", ["ddH", "dddH"])
def test_higher_derivatives_match_finite_differences_along_a_motion(robot, which):
    t = np.linspace(0.1, 5.9, 59)

    def field(name):
        def f(times):
            return getattr(robot.slider_motion(*WOBBLE(times)), name)
        return f

    lower = {"ddH": "dH", "dddH": "ddH"}[which]
    reference = d_dt(field(lower), t)
    value = field(which)(t)
    # 8th-order difference with h = 1e-3: truncation ~ (2.3 h)^8 ~ 1e-21 of the scale,
    # round-off ~ 2 eps |f| / h ~ 1e-12 of it; 1e-9 relative to the largest value.
    assert np.abs(value - reference).max() < 1e-9 * np.abs(value).max()
    # and the first derivative of H likewise
    dh = d_dt(field("H"), t)
    assert np.abs(field("dH")(t) - dh).max() < 1e-9 * np.abs(dh).max()


def test_omega_is_the_true_angular_velocity(robot):
    t = np.linspace(0.0, 6.0, 61)

    def rot(times):
        q = WOBBLE(times)[0]
        return bodies(robot, q)["R"]

    r_now = rot(t)
    w_hat = np.einsum("nij,nkj->nik", d_dt(rot, t), r_now)  # dR/dt R^T
    assert np.abs(w_hat + np.swapaxes(w_hat, 1, 2)).max() < 1e-10  # skew, as it must be
    omega_ref = np.column_stack([w_hat[:, 2, 1], w_hat[:, 0, 2], w_hat[:, 1, 0]])
    omega = robot.slider_motion(*WOBBLE(t)).omega
    assert np.abs(omega - omega_ref).max() < 1e-10 * np.abs(omega_ref).max()
    # It is not (alpha_dot, beta_dot, gamma_dot) (MODEL.md: the paper's eq. (10) error).
    dq = WOBBLE(t)[1]
    assert np.abs(omega[:, :2] - dq[:, 1:]).max() > 1e-3


# ---------------------------------------------------------------------------- MODEL.md facts
def test_home_pose_facts(robot):
    k = robot.inverse_kinematics(0.0, 0.0, 0.0)
    big_r, r, length = PAPER["R"], PAPER["r"], PAPER["L"]
    assert (big_r - r) / length == pytest.approx(0.4, abs=1e-15)
    np.testing.assert_allclose(np.sin(k.theta[0]), 0.4, rtol=1e-14)
    h_home = np.sqrt(0.25**2 - 0.1**2)
    assert round(h_home, 4) == 0.2291
    np.testing.assert_allclose(k.H[0], h_home, rtol=1e-14)
    np.testing.assert_allclose(k.H[0], length * np.cos(np.arcsin(0.4)), rtol=1e-14)
    assert abs(k.x[0]) < 1e-16 and abs(k.y[0]) < 1e-16 and abs(k.gamma[0]) < 1e-16
    np.testing.assert_allclose(k.cone[0], np.arcsin(0.4), rtol=1e-8)  # normal = e_z at home


def _tilt_of(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(alpha, beta) of R = Rx Ry Rz from its third column (sin b, -sin a cos b, cos a cos b)."""
    beta = np.arcsin(normal[:, 0])
    alpha = np.arctan2(-normal[:, 1], normal[:, 2])
    return alpha, beta


def test_rotating_the_pose_by_120_degrees_permutes_the_sliders(robot, rng):
    # The mechanism is invariant under Rz(120 deg), which maps rail i to rail i+1. The pose
    # (p, R) maps to (Rz p, Rz R Rz^T): same z, platform normal rotated by 120 deg. So the
    # rotated pose has H'_{i+1} = H_i, and its parasitic x, y rotate with it.
    q = random_poses(rng, 300)
    c = np.deg2rad(120.0)
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    b = bodies(robot, q)
    for turn in (rz, rz @ rz):
        shift = 1 if turn is rz else 2
        alpha2, beta2 = _tilt_of(b["R"][:, :, 2] @ turn.T)
        b2 = bodies(robot, np.column_stack([q[:, 0], alpha2, beta2]))
        np.testing.assert_allclose(b2["H"], np.roll(b["H"], shift, axis=1), rtol=0, atol=1e-13)
        np.testing.assert_allclose(b2["p"], b["p"] @ turn.T, rtol=0, atol=1e-15)
        r_rot = turn @ b["R"] @ turn.T
        np.testing.assert_allclose(b2["R"], r_rot, rtol=0, atol=1e-13)


def test_mirror_in_the_xz_plane_swaps_sliders_2_and_3(robot, rng):
    # The plane y = 0 contains rail 1 and swaps rails 2 and 3. Mirroring the platform normal
    # (n_x, n_y, n_z) -> (n_x, -n_y, n_z) means alpha -> -alpha, beta unchanged.
    q = random_poses(rng, 200)
    h = robot.inverse_kinematics(q[:, 0], q[:, 1], q[:, 2]).H
    h2 = robot.inverse_kinematics(q[:, 0], -q[:, 1], q[:, 2]).H
    np.testing.assert_allclose(h2, h[:, [0, 2, 1]], rtol=0, atol=1e-13)


# ---------------------------------------------------------------------------- workspace
def _reference_margins(robot, q, limits):
    """Every workspace margin rebuilt from the test's geometry (positive: satisfied)."""
    b = bodies(robot, q)
    rho = np.einsum("nki,ki->nk", b["N"], E_R)
    arg = PAPER["L"] ** 2 - (PAPER["R"] - rho) ** 2
    h = b["H"]
    up = (b["Q"] - b["N"]) / PAPER["L"]
    theta = np.arccos(np.clip(up[:, :, 2], -1, 1))  # angle between link and vertical rail
    cone = np.arccos(np.clip(np.einsum("nki,ni->nk", up, b["R"][:, :, 2]), -1, 1))
    # Condition number (2-norm) of dH/dq in SI units, from finite differences
    # (the limit of the robot config), central differences of H.
    jac = np.empty((len(q), 3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-6
        jac[:, :, j] = (bodies(robot, q + e)["H"] - bodies(robot, q - e)["H"]) / 2e-6
    s = np.linalg.svd(jac, compute_uv=False)
    return {
        "reachability": arg.min(axis=1),
        "stroke_min": (h - limits.stroke_min).min(axis=1),
        "stroke_max": (limits.stroke_max - h).min(axis=1),
        "link_angle_max": limits.link_angle_max - theta.max(axis=1),
        "spherical_cone": limits.spherical_cone - cone.max(axis=1),
        "condition_max": limits.condition_max - s[:, 0] / s[:, -1],
    }


def test_reachable_motion_passes(robot):
    t = np.linspace(0, 4, 401)
    robot.check_workspace(t, PAPER_MOTION(t)[0])


def test_unreachable_sample_names_the_first_bad_sample(robot):
    t = np.linspace(0.0, 2.0, 21)
    q = np.column_stack([np.zeros(21), 0.1 * np.sin(t), 0.05 * np.ones(21)])
    q[13, 1] = 1.2
    q[17, 1] = 1.3
    with pytest.raises(WorkspaceError) as info:
        robot.check_workspace(t, q)
    err = info.value
    assert err.index == 13 and err.time == pytest.approx(t[13], abs=1e-12)
    assert err.excess > 0
    assert re.search(r"\bsample 13\b", str(err)) and "t = 1.3 s" in str(err)
    assert err.condition in str(err)


def test_alpha_ramp_fails_where_the_geometry_says(robot):
    t = np.linspace(0.0, 1.0, 101)
    q = np.column_stack([np.zeros_like(t), 1.2 * t, np.zeros_like(t)])
    ref = _reference_margins(robot, q, robot.config.limits)
    bad = np.flatnonzero(np.min(np.column_stack(list(ref.values())), axis=1) < 0)
    assert bad.size  # alpha = 1.2 rad is outside the workspace
    with pytest.raises(WorkspaceError) as info:
        robot.check_workspace(t, q)
    assert info.value.index == bad[0]
    assert ref[info.value.condition][bad[0]] < 0
    assert info.value.excess == pytest.approx(-ref[info.value.condition][bad[0]], rel=1e-6)


def test_margins_match_the_reference(robot, rng):
    q = random_poses(rng, 100)
    lim = robot.config.limits
    got = robot.workspace_margins(q)
    ref = _reference_margins(robot, q, lim)
    for key, value in ref.items():
        np.testing.assert_allclose(got[key], value, rtol=1e-6, atol=1e-9, err_msg=key)


# Each condition triggered on its own, by tightening one limit just past a chosen pose; the
# message names it in the limits table's words.
TIGHTEN = {k: LIMITS[k].words for k in ("stroke_max", "stroke_min", "link_angle_max",
                                         "spherical_cone", "condition_max")}


@pytest.mark.parametrize("condition", list(TIGHTEN))
def test_each_workspace_condition_can_be_triggered(robot, condition):
    base = robot.config.limits
    t = np.linspace(0.0, 1.0, 11)
    # z rises and the tilt grows along the motion: every measure grows monotonically
    q = np.column_stack([0.02 * t if condition != "stroke_min" else -0.02 * t,
                         0.25 * t, 0.1 * t])
    ref0 = _reference_margins(robot, q, base)
    assert all(np.all(v > 0) for v in ref0.values())  # passes the shipped limits
    # Tighten the one limit so that sample 7 just fails (halfway between samples 6 and 7).
    used = {
        "stroke_max": lambda m: base.stroke_max - m,
        "stroke_min": lambda m: base.stroke_min + m,
        "link_angle_max": lambda m: base.link_angle_max - m,
        "spherical_cone": lambda m: base.spherical_cone - m,
        "condition_max": lambda m: base.condition_max - m,
    }[condition]
    margin = ref0[condition]
    new_value = used(0.5 * (margin[6] + margin[7]))
    limits = base.merged({condition: new_value})
    ref = _reference_margins(robot, q, limits)
    assert ref[condition][6] > 0 > ref[condition][7]
    with pytest.raises(WorkspaceError) as info:
        robot.check_workspace(t, q, limits)
    err = info.value
    assert err.condition == condition and err.index == 7
    assert err.time == pytest.approx(0.7, abs=1e-12)
    assert TIGHTEN[condition] in str(err) and re.search(r"\bsample 7\b", str(err))
    assert err.excess == pytest.approx(-ref[condition][7], rel=1e-5)
