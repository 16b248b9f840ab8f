"""The slider drive: thrust from the mechanism's force, the rotor's inertia and friction.

Each slider is driven by a ball screw. The thrust the drive produces on slider i (the motor
current times the force constant, referred to the slider) is

    u_i = F_i + m_r ddH_i + b dH_i + F_c s(dH_i),     s(v) = tanh(v / v_s),

with F_i the mechanism's slider force (inverse dynamics), m_r = (J_motor + J_screw)
(2 pi / lead)^2 the reflected rotor inertia (kg), b the viscous friction (N s/m) and F_c the
Coulomb friction (N), all referred to the slider (``drive:`` in the robot file). The sign of
the slider speed is smoothed over v_s = :data:`COULOMB_SMOOTHING` (0.5 mm/s): s(v) is within
2 % of sgn(v) above 1.15 mm/s, within 1e-6 above 3.8 mm/s, odd, and its slope F_c / v_s
keeps the closed-loop simulation's integrator stable. This is the one drive model: the robot's
:meth:`~prs3opt.model.robot.Robot.drive_thrust`, the setpoint stream's thrust check, the servo's
plant and the identification regressor all use these functions.

The model is linear in (m_r, b, F_c): u - F = [ddH, dH, s(dH)] (m_r, b, F_c)^T
(:func:`drive_columns`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from prs3opt.config import Drive

__all__ = [
    "COULOMB_SMOOTHING",
    "DRIVE_PARAMETERS",
    "coulomb_sign",
    "friction_force",
    "drive_columns",
    "drive_thrust",
]

#: Speed over which the sign of the slider speed is smoothed in the Coulomb term, m/s.
COULOMB_SMOOTHING = 5e-4

#: The drive's parameters, in the order of :func:`drive_columns`: m_r (kg), b (N s/m), F_c (N).
DRIVE_PARAMETERS = ("reflected_inertia", "viscous_friction", "coulomb_friction")


def _is_symbolic(x: Any) -> bool:
    return isinstance(x, ca.SX | ca.MX | ca.DM)


def coulomb_sign(speed: Any) -> Any:
    """The smoothed sign of a slider speed, tanh(v / v_s) (NumPy array or CasADi expression).

    Parameters
    ----------
    speed : array_like or casadi.SX or casadi.MX
        Slider speed dH/dt, m/s.

    Returns
    -------
    Same kind as ``speed``
        Values in (-1, 1), dimensionless.
    """
    if _is_symbolic(speed):
        return ca.tanh(speed / COULOMB_SMOOTHING)
    return np.tanh(np.asarray(speed, dtype=float) / COULOMB_SMOOTHING)


def friction_force(speed: Any, viscous: Any, coulomb: Any) -> Any:
    """Friction of the drive against the slider's motion, b dH + F_c s(dH), N.

    Parameters
    ----------
    speed : array_like or casadi expression
        Slider speed dH/dt, m/s.
    viscous : float or casadi expression
        b, N s/m.
    coulomb : float or casadi expression
        F_c, N.
    """
    return viscous * speed + coulomb * coulomb_sign(speed)


def drive_columns(dH: Any, ddH: Any) -> Any:
    """The drive's regressor: u - F = columns @ (m_r, b, F_c).

    Parameters
    ----------
    dH, ddH : array_like of shape (..., 3), or casadi column vectors (3, 1)
        Slider speeds (m/s) and accelerations (m/s^2).

    Returns
    -------
    numpy.ndarray of shape (..., 3, 3), or casadi (3, 3)
        Rows: sliders; columns: ddH (m/s^2), dH (m/s), s(dH) (1).
    """
    if _is_symbolic(dH) or _is_symbolic(ddH):
        return ca.horzcat(ddH, dH, coulomb_sign(dH))
    dH, ddH = np.asarray(dH, dtype=float), np.asarray(ddH, dtype=float)
    return np.stack([ddH, dH, coulomb_sign(dH)], axis=-1)


def drive_thrust(drive: Drive, force: np.ndarray, dH: np.ndarray, ddH: np.ndarray
                 ) -> np.ndarray:
    """The drives' thrust u = F + m_r ddH + b dH + F_c s(dH), N.

    Parameters
    ----------
    drive : Drive
        The robot's drive data (reflected inertia, viscous and Coulomb friction).
    force : numpy.ndarray, shape (N, 3)
        Mechanism slider forces F (inverse dynamics), N.
    dH, ddH : numpy.ndarray, shape (N, 3)
        Slider speeds (m/s) and accelerations (m/s^2).

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Thrust, N.
    """
    return (np.asarray(force, dtype=float) + drive.reflected_inertia() * np.asarray(ddH)
            + friction_force(np.asarray(dH, dtype=float), drive.viscous_friction,
                             drive.coulomb_friction))
