"""The physically consistent fit: exact recovery, base parameters, constraints."""

import numpy as np
import pytest
import scipy.optimize

from prs3opt import Motion, load_robot
from prs3opt.identification import (
    NAMES,
    config_with_parameters,
    fit_parameters,
    parameter_scales,
    parameter_vector,
    perturbed_robot,
    physical_constraints,
    thrust_regressor,
)


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


@pytest.fixture(scope="module")
def motion():
    """A motion of all three coordinates at once, 4 s at 200 Hz (exact states)."""
    m = Motion("0.015*sin(2*pi*0.7*t)", "0.25*sin(2*pi*0.5*t)+0.05*sin(2*pi*1.7*t)",
               "0.2*cos(2*pi*0.4*t)-0.2+0.04*sin(2*pi*1.3*t)").sample(np.linspace(0, 4, 801))
    return m.q, m.dq, m.ddq


def test_noise_free_recovery_of_the_base_parameters(robot, motion):
    """Thrusts of a perturbed robot (its own inverse dynamics and drive) at exact states:
    the fit recovers every base parameter to 1e-8 (relative)."""
    truth = load_robot(perturbed_robot(robot.config, seed=4))
    u = truth.drive_thrust(*motion)
    y = thrust_regressor(robot).evaluate(*motion)
    nominal = parameter_vector(robot.config)
    fit = fit_parameters(y, u, nominal, parameter_scales(robot.config))
    assert not fit.constrained
    assert fit.unexcited == ("link_inertia",)  # structurally a combination of the others
    assert fit.theta[3] == nominal[3]
    got, want = fit.base.values(fit.theta), fit.base.values(parameter_vector(truth.config))
    np.testing.assert_allclose(got, want, rtol=1e-8)
    assert fit.residual_rms < 1e-9


def test_a_vertical_motion_keeps_the_unexcited_parameters_nominal(robot):
    m = Motion("0.03*sin(2*pi*0.8*t)+0.01*sin(2*pi*1.9*t)", 0, 0).sample(
        np.linspace(0, 4, 801))
    truth = load_robot(perturbed_robot(robot.config, seed=5))
    u = truth.drive_thrust(m.q, m.dq, m.ddq)
    nominal = parameter_vector(robot.config)
    fit = fit_parameters(thrust_regressor(robot).evaluate(m.q, m.dq, m.ddq), u, nominal,
                         parameter_scales(robot.config))
    assert fit.base.rank == 4
    assert {"link_inertia", "platform_inertia_x", "platform_inertia_y",
            "platform_inertia_z"} <= set(fit.unexcited)
    kept = ~fit.identified
    np.testing.assert_array_equal(fit.theta[kept], nominal[kept])
    np.testing.assert_allclose(fit.base.values(fit.theta),
                               fit.base.values(parameter_vector(truth.config)), rtol=1e-8)
    # the recovered combination is the physical one: m_N + 3 m_L + 3 m_h
    tt = parameter_vector(truth.config)
    th = fit.theta
    assert th[0] + 3 * th[1] + 3 * th[2] == pytest.approx(tt[0] + 3 * tt[1] + 3 * tt[2],
                                                          rel=1e-8)


def test_noise_marks_weak_parameters_as_not_excited(robot, motion):
    """With 0.5 N noise on 800 samples, parameters whose relative standard error exceeds the
    threshold keep their nominal values, and the reason is given."""
    truth = load_robot(perturbed_robot(robot.config, seed=6))
    rng = np.random.default_rng(0)
    u = truth.drive_thrust(*motion) + 0.5 * rng.standard_normal((motion[0].shape[0], 3))
    nominal = parameter_vector(robot.config)
    fit = fit_parameters(thrust_regressor(robot).evaluate(*motion), u, nominal,
                         parameter_scales(robot.config), max_relative_error=0.1)
    assert "platform_inertia_z" in fit.unexcited
    assert "not excited enough" in fit.reasons["platform_inertia_z"]
    rel = fit.relative_errors()
    assert np.all(rel[fit.identified] <= 0.1)
    # the well excited ones are close to the truth (within 5 standard errors)
    tt = parameter_vector(truth.config)
    ok = fit.identified & (np.arange(10) >= 7)  # the drive's parameters are not mixed
    assert np.all(np.abs(fit.theta[ok] - tt[ok]) <= 5 * fit.standard_errors[ok])


def _independent_qp(w, target, c, lo, free, phi):
    """The same constrained least squares by scipy's SLSQP (an independent solver)."""
    fixed = ~free
    shift = c[:, fixed] @ phi[fixed]
    m = w.shape[0]

    def fun(x):
        r = w[:, free] @ x - target
        return 0.5 * r @ r / m, w[:, free].T @ r / m

    cons = {"type": "ineq", "fun": lambda x: c[:, free] @ x + shift - lo,
            "jac": lambda x: c[:, free]}
    res = scipy.optimize.minimize(fun, np.maximum(phi[free], 0.01), jac=True, method="SLSQP",
                                  constraints=[cons], options={"ftol": 1e-15, "maxiter": 1000})
    return res.x, res.fun


def test_physical_consistency_is_enforced(robot, motion):
    """Unphysical truths (negative Coulomb friction; a platform breaking the triangle
    inequality): the fit satisfies every physical constraint, some active, and reaches the
    optimum an independent solver (SLSQP) finds."""
    y = thrust_regressor(robot).evaluate(*motion)
    scales = parameter_scales(robot.config)
    nominal = parameter_vector(robot.config)
    c, lo, _ = physical_constraints(scales)
    w = y.reshape(-1, 10) * scales
    for k, value in ((9, -2.0), (6, 2.0 * (nominal[4] + nominal[5]))):
        theta = nominal.copy()
        theta[k] = value
        u = (y @ theta).reshape(-1)
        fit = fit_parameters(y, u.reshape(-1, 3), nominal, scales)
        assert fit.constrained and fit.active
        phi = fit.theta / scales
        assert np.all(c @ phi >= lo - 1e-12)
        free = fit.identified
        target = u - w[:, ~free] @ phi[~free]
        x_ref, f_ref = _independent_qp(w, target, c, lo, free, phi)
        r = w[:, free] @ phi[free] - target
        f_fit = 0.5 * r @ r / w.shape[0]
        assert f_fit <= f_ref * (1 + 1e-6) + 1e-12
        np.testing.assert_allclose(phi[free], x_ref, rtol=1e-3, atol=1e-4)
        config_with_parameters(robot.config, fit.theta)  # a loadable robot
    assert fit.theta[4] + fit.theta[5] >= fit.theta[6]


def test_parameters_round_trip_through_a_robot_file(robot):
    theta = parameter_vector(perturbed_robot(robot.config, seed=9))
    cfg = config_with_parameters(robot.config, theta, name="x")
    np.testing.assert_allclose(parameter_vector(cfg), theta, rtol=1e-14)
    d, d0 = cfg.drive, robot.config.drive
    assert d.motor_inertia / d.screw_inertia == pytest.approx(d0.motor_inertia / d0.screw_inertia)
    assert cfg.name == "x" and cfg.geometry == robot.config.geometry
    assert len(NAMES) == 10
