"""The drive model, the exact regressor and the base parameters."""

import numpy as np
import pytest

from prs3opt import load_robot
from prs3opt.drive import COULOMB_SMOOTHING, coulomb_sign, drive_thrust
from prs3opt.identification import (
    NAMES,
    base_parameters,
    config_with_parameters,
    parameter_scales,
    parameter_vector,
    structural_base,
    thrust_regressor,
)
from prs3opt.servo import drive_dynamics


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


def _random_parameters(robot, rng):
    theta = parameter_vector(robot.config) * rng.uniform(0.5, 1.5, len(NAMES))
    theta[9] = rng.uniform(0.0, 5.0)
    theta[6] = min(theta[6], theta[4] + theta[5])
    return theta


def _states(rng, n):
    q = rng.uniform([-0.03, -0.3, -0.3], [0.03, 0.3, 0.3], (n, 3))
    return q, rng.normal(0.0, 1.0, (n, 3)), rng.normal(0.0, 3.0, (n, 3))


def test_regressor_times_parameters_is_the_inverse_dynamics(robot):
    """Y theta = F + m_r ddH + b dH + F_c s(dH) to 1e-12 (relative), at random poses, rates
    and parameters; the reference is each random robot's own inverse dynamics."""
    rng = np.random.default_rng(7)
    reg = thrust_regressor(robot)
    for _ in range(4):
        theta = _random_parameters(robot, rng)
        other = load_robot(config_with_parameters(robot.config, theta))
        np.testing.assert_allclose(parameter_vector(other.config), theta, rtol=1e-14)
        q, dq, ddq = _states(rng, 40)
        u = other.drive_thrust(q, dq, ddq)
        y = reg.evaluate(q, dq, ddq)
        assert y.shape == (40, 3, 10)
        assert np.abs(y @ theta - u).max() <= 1e-12 * np.abs(u).max()


def test_drive_thrust_adds_the_drive_terms(robot):
    rng = np.random.default_rng(3)
    cfg = robot.config.model_copy(update={"drive": robot.config.drive.model_copy(
        update={"coulomb_friction": 4.0})})
    other = load_robot(cfg)
    q, dq, ddq = _states(rng, 20)
    s = other.slider_motion(q, dq, ddq)
    force = other.inverse_dynamics(q, dq, ddq)
    expected = (force + cfg.drive.reflected_inertia() * s.ddH + 40.0 * s.dH
                + 4.0 * np.tanh(s.dH / COULOMB_SMOOTHING))
    np.testing.assert_allclose(other.drive_thrust(q, dq, ddq), expected, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(drive_thrust(cfg.drive, force, s.dH, s.ddH), expected,
                               rtol=1e-13, atol=1e-12)


def test_coulomb_sign_smoothing_as_documented():
    v = np.linspace(1.15e-3, 0.3, 500)
    assert np.all(np.abs(coulomb_sign(v) - 1.0) <= 0.02)
    assert np.all(np.abs(coulomb_sign(np.linspace(3.8e-3, 0.3, 50)) - 1.0) <= 1e-6)
    np.testing.assert_allclose(coulomb_sign(-v), -coulomb_sign(v), rtol=0, atol=0)
    assert coulomb_sign(0.0) == 0.0


def test_servo_plant_has_the_same_drive_model(robot):
    """With Coulomb friction in the servo's plant, the force reaching the mechanism,
    u - b dH - F_c s(dH) - m_r ddH, satisfies the robot's inverse dynamics."""
    rng = np.random.default_rng(5)
    f = drive_dynamics(robot)
    m_r, b, f_c = 10.0, 40.0, 3.0
    for _ in range(4):
        q, dq, _ = _states(rng, 1)
        u = rng.uniform(10.0, 60.0, 3)
        ddq = f(q[0], dq[0], u, np.zeros(25), m_r, b, f_c).full().ravel()
        s = robot.slider_motion(q, dq, ddq[None, :])
        force = robot.inverse_dynamics(q, dq, ddq[None, :])[0]
        reach = u - b * s.dH[0] - f_c * coulomb_sign(s.dH[0]) - m_r * s.ddH[0]
        np.testing.assert_allclose(force, reach, rtol=1e-9, atol=1e-8)


def test_vertical_motion_has_four_base_parameters(robot):
    """Moving only z, every slider carries (m_N / 3 + m_L + m_h)(ddz + g) + m_r ddz + b dz
    + F_c s(dz): the base parameters are m_N + 3 m_L + 3 m_h, m_r, b and F_c."""
    rng = np.random.default_rng(2)
    n = 200
    q = np.zeros((n, 3))
    dq = np.zeros((n, 3))
    ddq = np.zeros((n, 3))
    q[:, 0] = rng.uniform(-0.03, 0.03, n)
    dq[:, 0] = rng.normal(0.0, 0.1, n)
    ddq[:, 0] = rng.normal(0.0, 2.0, n)
    y = thrust_regressor(robot).evaluate(q, dq, ddq).reshape(-1, 10)
    base = base_parameters(y, parameter_scales(robot.config))
    assert base.rank == 4
    names = {NAMES[i] for i in base.independent}
    assert {"reflected_inertia", "viscous_friction", "coulomb_friction"} <= names
    coef = base.coefficients()
    masses = [r for r in coef if np.any(np.abs(r[:3]) > 1e-9)]
    assert len(masses) == 1
    row = masses[0][:3] / masses[0][0]
    np.testing.assert_allclose(row, [1.0, 3.0, 3.0], rtol=1e-9)
    assert np.all(np.abs(masses[0][3:]) < 1e-9)


def test_structural_dependency_holds_on_unseen_states(robot):
    """The base parameters found at random states describe a dependency of the model
    itself: on other random states the dependent columns are the same combination."""
    base = structural_base(robot)
    assert base.rank == 9 and [NAMES[i] for i in base.dependent] == ["link_inertia"]
    rng = np.random.default_rng(11)
    q, dq, ddq = _states(rng, 100)
    w = thrust_regressor(robot).evaluate(q, dq, ddq).reshape(-1, 10) * base.scales
    ind, dep = list(base.independent), list(base.dependent)
    residual = w[:, dep] - w[:, ind] @ base.combination
    assert np.abs(residual).max() <= 1e-10 * np.abs(w).max()
    # and so a robot with those parameters changed along the null direction is the same
    theta = parameter_vector(robot.config)
    null = np.zeros(10)
    null[dep] = 1.0
    null[ind] = -base.combination[:, 0]
    other = theta + 2e-4 * null * base.scales
    y = thrust_regressor(robot).evaluate(q, dq, ddq)
    np.testing.assert_allclose(y @ other, y @ theta, rtol=1e-11, atol=1e-10)


@pytest.mark.parametrize("geometry", [None, {"platform_radius": 0.12, "base_radius": 0.22,
                                             "link_length": 0.2}])
def test_link_inertia_regroups_as_the_links_equivalent_point_masses(robot, geometry):
    """A link moving in its plane is dynamically equal to masses 2 J_L / L^2 at both ends and
    -4 J_L / L^2 at its centroid; the end at N_i rides on the platform at radius r. So J_L
    is not identifiable, and the base parameters are m_N + 6 J_L / L^2, m_L - 4 J_L / L^2,
    m_h + 2 J_L / L^2, Jx + 3 r^2 J_L / L^2, Jy + 3 r^2 J_L / L^2, Jz + 6 r^2 J_L / L^2."""
    cfg = robot.config
    if geometry is not None:
        data = cfg.model_dump()
        data["geometry"] = geometry
        data["limits"] = {**data["limits"], "stroke_min": 0.05}
        cfg = type(cfg).model_validate(data)
    other = load_robot(cfg)
    g = cfg.geometry
    base = structural_base(other)
    assert [NAMES[i] for i in base.dependent] == ["link_inertia"]
    coef = {NAMES[k]: row[3] for row, k in zip(base.coefficients(), base.independent,
                                                  strict=True)}
    L2, r2 = g.link_length**2, g.platform_radius**2
    expected = {"platform_mass": 6 / L2, "link_mass": -4 / L2, "slider_mass": 2 / L2,
                "platform_inertia_x": 3 * r2 / L2, "platform_inertia_y": 3 * r2 / L2,
                "platform_inertia_z": 6 * r2 / L2, "reflected_inertia": 0.0,
                "viscous_friction": 0.0, "coulomb_friction": 0.0}
    for name, value in expected.items():
        assert coef[name] == pytest.approx(value, rel=1e-8, abs=1e-9), name
