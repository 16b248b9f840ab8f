"""Slider servo: plant, python-control design, margins and the nonlinear closed loop.

Each slider is driven by a ball screw; seen at the slider the drive is a mass
m = m_r + m_H (the rotor and screw inertia reflected through the lead, plus the mechanism's
mass reflected to that slider: the diagonal of M_H = J^-T M(q) J^-1 over the exercise)
with viscous friction b, pushed by a thrust limited to the drive's peak force:

    m s^2 X = U - b s X,      P(s) = 1 / (m s^2 + b s).

The controller is the feedforward thrust of the setpoint stream (inverse dynamics with the
load, plus m_r ddH + b dH + F_c s(dH)) plus a state feedback on the position error
x = H - H_ref, its rate and its integral, designed by pole placement with python-control
(Ackermann's formula, a triple real closed-loop pole at -omega, for the mean mass) and
implemented at the control
rate: the position error is sampled each cycle, its rate is the backward difference, the
integral is forward Euler with conditional-integration anti-windup, and the command is
applied at the next cycle (one sample of computation delay, zero-order hold). The margins,
bandwidth and step responses are those of this discrete implementation, computed by
python-control at the smallest, mean and largest reflected mass.

The closed loop is simulated on the nonlinear model: the drives' thrusts u act on the
sliders, whose rotor inertia and friction are added to the mechanism's dynamics,

    (M + m_r J^T J) ddq = J^T (u - b dH - F_c s(dH) - m_r dJ dq) + tau_ext - h - g,

(the drive model of :mod:`prs3opt.drive`, with its smoothed Coulomb friction F_c s(dH)),
integrated with RK4 over each 1 ms cycle with the thrust held, the controller inside the same
CasADi step function, and the whole run chained with ``mapaccum``.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import control as ct
import numpy as np

from prs3opt.drive import friction_force
from prs3opt.exceptions import ConfigError
from prs3opt.model.dynamics import LOAD_FIELDS
from prs3opt.model.load import Load, ankle_moment
from prs3opt.model.robot import Robot
from prs3opt.stream import Setpoints

#: Index of the platform-frame moment about x in a load vector.
_ANKLE = LOAD_FIELDS.index("moment_platform_x")

__all__ = [
    "Plant",
    "ServoTarget",
    "LoopMargins",
    "ServoDesign",
    "Tracking",
    "ServoReport",
    "reflected_masses",
    "plant_model",
    "design_gains",
    "loop_margins",
    "design_servo",
    "drive_dynamics",
    "simulate_servo",
    "servo_study",
]

#: Range of natural frequencies (rad/s) the design searches, and its relative tolerance.
OMEGA_RANGE = (5.0, 1000.0)
OMEGA_TOLERANCE = 0.005


# ====================================================================== plant
@dataclass(frozen=True)
class Plant:
    """The per-slider plant seen by one drive.

    Attributes
    ----------
    reflected_inertia : float
        Rotor and screw inertia at the slider, (J_m + J_s) (2 pi / lead)^2, kg.
    mechanism_mass : numpy.ndarray, shape (3, 3)
        Rows: sliders; columns: smallest, mean, largest diagonal entry of
        M_H = J^-T M J^-1 over the exercise, kg (includes the slider itself).
    viscous_friction : float
        b, N s/m at the slider.
    force_limit : float
        Peak thrust, N.
    rate : float
        Control rate, Hz.
    sensor_rate : float
        Encoder sampling rate, Hz.
    """

    reflected_inertia: float
    mechanism_mass: np.ndarray
    viscous_friction: float
    force_limit: float
    rate: float
    sensor_rate: float

    @property
    def dt(self) -> float:
        """Control period, s."""
        return 1.0 / self.rate

    @property
    def delay(self) -> int:
        """Loop delay in control samples: one of computation, plus the worst-case age of
        the encoder sample when the sensor is slower than the loop."""
        return 1 + max(int(math.ceil(self.rate / self.sensor_rate - 1e-9)) - 1, 0)

    @property
    def masses(self) -> tuple[float, float, float]:
        """Smallest, mean and largest total mass m_r + m_H over sliders and exercise, kg."""
        mm = self.mechanism_mass
        m = self.reflected_inertia
        return (m + float(mm[:, 0].min()), m + float(mm[:, 1].mean()),
                m + float(mm[:, 2].max()))

    def continuous(self, mass: float) -> ct.TransferFunction:
        """P(s) = 1 / (m s^2 + b s), position (m) over thrust (N)."""
        return ct.tf([1.0], [mass, self.viscous_friction, 0.0])

    def discrete(self, mass: float) -> ct.TransferFunction:
        """P(z): the plant behind a zero-order hold at the control rate."""
        return ct.c2d(self.continuous(mass), self.dt, "zoh")

    def to_dict(self) -> dict[str, Any]:
        """The plant for the design JSON (SI)."""
        lo, mean, hi = self.masses
        return {
            "reflected_inertia_kg": self.reflected_inertia,
            "mechanism_mass_kg": {"min": self.mechanism_mass[:, 0].tolist(),
                                  "mean": self.mechanism_mass[:, 1].tolist(),
                                  "max": self.mechanism_mass[:, 2].tolist()},
            "total_mass_kg": {"min": lo, "mean": mean, "max": hi},
            "viscous_friction_N_s_per_m": self.viscous_friction,
            "force_limit_N": self.force_limit, "rate_hz": self.rate,
            "sensor_rate_hz": self.sensor_rate, "delay_samples": self.delay,
        }


def reflected_masses(robot: Robot, q: np.ndarray, load: Load | None = None) -> np.ndarray:
    """The mechanism's mass reflected to each slider, diag(J^-T M J^-1), kg, shape (N, 3).

    Parameters
    ----------
    robot : Robot
        The robot.
    q : numpy.ndarray, shape (N, 3)
        Poses (z, alpha, beta).
    load : Load, optional
        Payload on the platform (its mass and inertia enter M).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    mass = robot.mass_matrix(q, load)
    jinv = np.linalg.inv(robot.jacobian(q[:, 0], q[:, 1], q[:, 2]))
    return np.einsum("nji,njk,nki->ni", jinv, mass, jinv)


def plant_model(robot: Robot, q: np.ndarray, load: Load | None = None) -> Plant:
    """The per-slider plant over an exercise (poses ``q`` (N, 3)) from the robot config."""
    diag = reflected_masses(robot, q, load)
    d = robot.config.drive
    stats = np.column_stack([diag.min(axis=0), diag.mean(axis=0), diag.max(axis=0)])
    return Plant(d.reflected_inertia(), stats, d.viscous_friction, d.force_limit,
                 d.control_rate, d.sensor_rate)


# ====================================================================== design
@dataclass(frozen=True)
class ServoTarget:
    """The design target, met at every mass of the plant's range.

    Attributes
    ----------
    phase_margin : float
        Smallest phase margin, deg.
    gain_margin : float
        Smallest gain margin (gain increase, and gain decrease for the conditionally stable
        loop the integral action makes), dB.
    mass_uncertainty : float
        Relative uncertainty of the mechanism's reflected mass (patients differ from the
        planning load); the design is also checked at m_r + (1 -+ u) m_H at both ends.
    """

    phase_margin: float = 45.0
    gain_margin: float = 6.0
    mass_uncertainty: float = 0.5


@dataclass(frozen=True)
class LoopMargins:
    """Margins of the discrete loop at one mass.

    Attributes
    ----------
    mass : float
        Total mass at the slider, kg.
    gain_margin : float
        Gain increase to instability, dB (inf if none).
    lower_gain_margin : float
        Gain decrease to instability, dB (negative; -inf if none).
    phase_margin : float
        Phase margin, deg.
    crossover : float
        Gain crossover frequency, Hz.
    bandwidth : float
        -3 dB bandwidth of the position loop (reference to position, feedback only), Hz.
    stable : bool
        Whether the closed loop is stable.
    """

    mass: float
    gain_margin: float
    lower_gain_margin: float
    phase_margin: float
    crossover: float
    bandwidth: float
    stable: bool

    def meets(self, target: ServoTarget) -> bool:
        """Whether these margins meet the target."""
        return bool(self.stable and self.phase_margin >= target.phase_margin
                    and self.gain_margin >= target.gain_margin
                    and self.lower_gain_margin <= -target.gain_margin)


@dataclass(frozen=True)
class ServoDesign:
    """A servo design: gains, poles and the loop's margins over the mass range.

    Attributes
    ----------
    kp : float
        Position gain, N/m.
    kv : float
        Velocity gain, N s/m.
    ki : float
        Integral gain, N/(m s).
    natural_frequency : float
        omega of the triple closed-loop pole (continuous design), rad/s.
    design_mass : float
        Mass the poles were placed for, kg.
    plant : Plant
        The plant.
    target : ServoTarget
        The design target.
    margins : list of LoopMargins
        At the smallest, mean and largest mass of the exercise, then at the uncertain
        extremes m_r + (1 - u) m_H,min and m_r + (1 + u) m_H,max.
    """

    kp: float
    kv: float
    ki: float
    natural_frequency: float
    design_mass: float
    plant: Plant
    target: ServoTarget
    margins: list[LoopMargins]

    @property
    def meets_target(self) -> bool:
        """Whether every mass meets the target."""
        return all(m.meets(self.target) for m in self.margins)

    def controller(self) -> ct.TransferFunction:
        """C(z) = ki T / (z - 1) + kp + kv (z - 1) / (T z), thrust (N) over position error,
        as one rational function [ki T^2 z + kp T z (z - 1) + kv (z - 1)^2] / [T z (z - 1)]."""
        dt = self.plant.dt
        num = (self.ki * dt**2 * np.array([0.0, 1.0, 0.0])
               + self.kp * dt * np.array([1.0, -1.0, 0.0])
               + self.kv * np.array([1.0, -2.0, 1.0]))
        return ct.tf(num, dt * np.array([1.0, -1.0, 0.0]), dt)

    def loop(self, mass: float) -> ct.TransferFunction:
        """The loop gain L(z) = C(z) z^-d P(z) at a mass, broken at the plant input."""
        c, p = self.controller(), self.plant.discrete(mass)
        num = np.polymul(c.num[0][0], p.num[0][0])
        den = np.polymul(np.polymul(c.den[0][0], p.den[0][0]),
                         np.r_[1.0, np.zeros(self.plant.delay)])
        return ct.tf(num, den, self.plant.dt)

    def closed_loop(self, mass: float) -> ct.TransferFunction:
        """T(z) = L / (1 + L): position reference to position, feedback only."""
        return ct.feedback(self.loop(mass), 1)

    def to_dict(self) -> dict[str, Any]:
        """Gains, poles, margins and the target, for the design JSON."""
        return {
            "method": "state feedback on (integral, position, rate) of the slider error;"
                      " triple pole at -omega by Ackermann's formula (control.acker);"
                      " discrete implementation with backward-difference rate, one-sample"
                      " delay, zero-order hold",
            "kp_N_per_m": self.kp, "kv_N_s_per_m": self.kv, "ki_N_per_m_s": self.ki,
            "natural_frequency_rad_s": self.natural_frequency,
            "natural_frequency_hz": self.natural_frequency / (2 * math.pi),
            "design_mass_kg": self.design_mass,
            "target": {"phase_margin_deg": self.target.phase_margin,
                       "gain_margin_db": self.target.gain_margin,
                       "mass_uncertainty": self.target.mass_uncertainty},
            "meets_target": self.meets_target,
            "margins": [
                {"mass_kg": m.mass, "gain_margin_db": m.gain_margin,
                 "lower_gain_margin_db": m.lower_gain_margin,
                 "phase_margin_deg": m.phase_margin, "crossover_hz": m.crossover,
                 "bandwidth_hz": m.bandwidth, "stable": m.stable}
                for m in self.margins
            ],
        }


def design_gains(mass: float, friction: float, omega: float) -> tuple[float, float, float]:
    """Gains (kp, kv, ki) placing the triple pole -omega for m xdd + b xd = u.

    The state is (integral of x, x, x rate), u = -(ki, kp, kv) . state; the gains come from
    python-control's Ackermann formula, so that the closed-loop characteristic polynomial is
    (s + omega)^3, i.e. kv = 3 m omega - b, kp = 3 m omega^2, ki = m omega^3.
    """
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -friction / mass]])
    b = np.array([[0.0], [0.0], [1.0 / mass]])
    k = np.asarray(ct.acker(a, b, [-omega] * 3), dtype=float).ravel()
    return float(k[1]), float(k[2]), float(k[0])


def _bandwidth(sys: ct.TransferFunction, dt: float) -> float:
    """First frequency (Hz) where |T| drops 3 dB below its DC gain (up to Nyquist)."""
    w = np.geomspace(1e-2, math.pi / dt * 0.999, 4000)
    mag = np.abs(sys(np.exp(1j * w * dt)))
    below = np.flatnonzero(mag < abs(mag[0]) / math.sqrt(2))
    return float(w[below[0]] / (2 * math.pi)) if below.size else math.inf


def loop_margins(design: ServoDesign, mass: float, *, bandwidth: bool = True) -> LoopMargins:
    """Margins, crossover, bandwidth and stability of a design's discrete loop at a mass.

    Gain and phase margins are python-control's ``stability_margins`` of L(z) (all
    crossings: the integral action makes the loop conditionally stable, so both the gain
    increase and the gain decrease to instability are reported); stability from the roots
    of the closed loop's characteristic polynomial; the bandwidth (skipped with
    ``bandwidth=False``, then NaN) from T(z) = L / (1 + L) on a frequency grid up to Nyquist.
    """
    lp = design.loop(mass)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, _, _, wgc, _ = ct.stability_margins(lp, returnall=True)
    gm, pm, wgc = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (gm, pm, wgc))
    db = 20 * np.log10(gm[np.isfinite(gm) & (gm > 0)])
    upper = float(db[db > 0].min()) if (db > 0).any() else math.inf
    lower = float(db[db < 0].max()) if (db < 0).any() else -math.inf
    phase = float(np.min(pm)) if pm.size else math.inf
    cross = float(wgc[np.argmin(pm)] / (2 * math.pi)) if pm.size else math.nan
    num, den = lp.num[0][0], lp.den[0][0]
    char = np.polyadd(den, num)
    stable = bool(np.all(np.abs(np.roots(char)) < 1.0))
    bw = _bandwidth(design.closed_loop(mass), design.plant.dt) if bandwidth else math.nan
    return LoopMargins(mass, upper, lower, phase, cross, bw, stable)


def _check_masses(plant: Plant, target: ServoTarget) -> list[float]:
    lo, mean, hi = plant.masses
    m_r, mm, u = plant.reflected_inertia, plant.mechanism_mass, target.mass_uncertainty
    return [lo, mean, hi, m_r + (1 - u) * float(mm[:, 0].min()),
            m_r + (1 + u) * float(mm[:, 2].max())]


def design_servo(plant: Plant, target: ServoTarget | None = None,
                 natural_frequency: float | None = None) -> ServoDesign:
    """Design the slider servo for a plant.

    Parameters
    ----------
    plant : Plant
        The plant (mass range, friction, rates).
    target : ServoTarget, optional
        Margins to meet at every mass (default 45 deg, 6 dB, mass uncertainty 0.5).
    natural_frequency : float, optional
        omega of the triple pole, rad/s. Default: the largest omega in :data:`OMEGA_RANGE`
        (bisection, to :data:`OMEGA_TOLERANCE`) whose discrete loop meets the target at
        every mass; the margins shrink as omega grows, since the delay's phase lag grows
        with the crossover. If even the lowest omega fails, that design is returned and
        ``meets_target`` says so.

    Returns
    -------
    ServoDesign
        Gains, margins at the smallest, mean and largest mass and at the uncertain extremes.
    """
    target = target or ServoTarget()
    m_design = plant.masses[1]
    masses = _check_masses(plant, target)

    def build(omega: float, bandwidth: bool) -> ServoDesign:
        kp, kv, ki = design_gains(m_design, plant.viscous_friction, omega)
        d = ServoDesign(kp, kv, ki, float(omega), m_design, plant, target, [])  # no margins
        return ServoDesign(kp, kv, ki, float(omega), m_design, plant, target,
                           [loop_margins(d, m, bandwidth=bandwidth) for m in masses])

    if natural_frequency is not None:
        return build(float(natural_frequency), True)
    lo, hi = OMEGA_RANGE
    if not build(lo, False).meets_target:
        return build(lo, True)
    if build(hi, False).meets_target:
        return build(hi, True)
    while hi / lo > 1.0 + OMEGA_TOLERANCE:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if build(mid, False).meets_target else (lo, mid)
    return build(round(lo, 3), True)


# ====================================================================== closed loop
@dataclass(frozen=True)
class Tracking:
    """The simulated closed loop following a setpoint stream.

    Attributes
    ----------
    t : numpy.ndarray, shape (N,)
        Times, s.
    H, q : numpy.ndarray, shape (N, 3)
        Simulated slider heights (m) and platform pose (z m, alpha rad, beta rad).
    error_H : numpy.ndarray, shape (N, 3)
        H - H_ref, m.
    error_q : numpy.ndarray, shape (N, 3)
        q - q_ref (q_ref: the setpoints' forward kinematics), m and rad.
    thrust : numpy.ndarray, shape (N, 3)
        Thrust commanded at each cycle (applied over the next), N.
    saturated : numpy.ndarray, shape (N, 3), bool
        Where the command hit the force limit.
    force_limit : float
        The drive's peak thrust used, N.
    wall_time : float
        Wall time of the simulation, s.
    """

    t: np.ndarray
    H: np.ndarray
    q: np.ndarray
    error_H: np.ndarray
    error_q: np.ndarray
    thrust: np.ndarray
    saturated: np.ndarray
    force_limit: float
    wall_time: float = field(default=0.0, compare=False)

    @property
    def saturated_cycles(self) -> int:
        """Number of cycles in which at least one drive saturated."""
        return int(self.saturated.any(axis=1).sum())

    @property
    def is_saturated(self) -> bool:
        """Whether any drive saturated."""
        return self.saturated_cycles > 0

    def stats(self) -> dict[str, Any]:
        """RMS and largest tracking errors (mm, deg), saturation, for the design JSON."""
        eh, eq = self.error_H, self.error_q
        rms = np.sqrt(np.mean(eh**2, axis=0))
        qrms = np.sqrt(np.mean(eq**2, axis=0))
        return {
            "slider_error_rms_mm": (1e3 * rms).tolist(),
            "slider_error_max_mm": (1e3 * np.abs(eh).max(axis=0)).tolist(),
            "z_error_rms_mm": 1e3 * float(qrms[0]),
            "z_error_max_mm": 1e3 * float(np.abs(eq[:, 0]).max()),
            "alpha_beta_error_rms_deg": np.degrees(qrms[1:]).tolist(),
            "alpha_beta_error_max_deg": np.degrees(np.abs(eq[:, 1:]).max(axis=0)).tolist(),
            "saturated": self.is_saturated,
            "saturated_cycles": self.saturated_cycles,
            "cycles": int(self.t.size),
            "peak_thrust_N": float(np.abs(self.thrust).max()),
            "force_limit_N": self.force_limit,
            "wall_time_s": self.wall_time,
        }


_PARAMS = ("kp", "kv", "ki", "m_r", "b", "force_limit", "dt", "ankle_kx", "ankle_ky",
           "ankle_dx", "ankle_dy", "F_c")
_LOOPS: dict[tuple[str, int, int], ca.Function] = {}


def drive_dynamics(robot: Robot) -> ca.Function:
    """The mechanism with its drives: ddq = f(q, dq, u, load, m_r, b, F_c).

    (M + m_r J^T J) ddq = J^T (u - b J dq - F_c s(J dq) - m_r dJ dq) + tau_ext - h - g, with
    u the three drive thrusts (N), m_r the reflected rotor inertia (kg), b the viscous
    friction (N s/m) and F_c the Coulomb friction (N) at each slider, s the smoothed sign of
    :func:`prs3opt.drive.coulomb_sign` (the drive model of :mod:`prs3opt.drive`).
    """
    chain, dyn = robot.model.chain, robot.model.dynamics
    u, m_r, b = ca.SX.sym("u", 3), ca.SX.sym("m_r"), ca.SX.sym("b")
    f_c = ca.SX.sym("F_c")
    jac = chain.jacobian
    jdq = ca.substitute(chain.ddH, chain.ddq, ca.SX.zeros(3))
    mass = dyn.mass_matrix + m_r * (jac.T @ jac)
    rhs = jac.T @ (u - friction_force(jac @ chain.dq, b, f_c) - m_r * jdq)
    rhs += dyn.external - dyn.velocity_terms - dyn.gravity_terms
    ddq = ca.solve(mass, rhs)
    return ca.Function("drive_dynamics", [chain.q, chain.dq, u, dyn.load, m_r, b, f_c], [ddq],
                       ["q", "dq", "u", "load", "m_r", "b", "F_c"], ["ddq"], {"cse": True})


def _loop_step(robot: Robot, substeps: int) -> ca.Function:
    """One control cycle: sample, control law, RK4 of the plant under the held thrust."""
    f = drive_dynamics(robot)
    heights = ca.Function("H", [robot.model.chain.q], [robot.model.chain.H])
    x, c = ca.SX.sym("x", 6), ca.SX.sym("c", 9)
    ref, uff, lv = ca.SX.sym("ref", 3), ca.SX.sym("uff", 3), ca.SX.sym("load", 25)
    par = ca.SX.sym("par", len(_PARAMS))
    kp, kv, ki, m_r, b, fmax, dt, akx, aky, adx, ady, f_c = (
        par[i] for i in range(len(_PARAMS)))
    sigma, e_prev, u_held = c[0:3], c[3:6], c[6:9]
    y = heights(x[0:3])
    err = y - ref
    raw = uff - (ki * sigma + kp * err + kv * (err - e_prev) / dt)
    cmd = ca.fmin(ca.fmax(raw, -fmax), fmax)
    sat = ca.fabs(raw) > fmax
    sigma_next = sigma + dt * err * (1 - sat)
    h = dt / substeps

    def rate(s: ca.SX) -> ca.SX:
        # the patient's passive ankle moment follows the simulated state (prs3opt.model.load)
        mx, my = ankle_moment(s[0:3], s[3:6], (akx, aky), (adx, ady))
        extra = ca.SX.zeros(25)
        extra[_ANKLE], extra[_ANKLE + 1] = mx, my
        return ca.vertcat(s[3:6], f(s[0:3], s[3:6], u_held, lv + extra, m_r, b, f_c))

    s = x
    for _ in range(substeps):
        k1 = rate(s)
        k2 = rate(s + h / 2 * k1)
        k3 = rate(s + h / 2 * k2)
        k4 = rate(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    c_next = ca.vertcat(sigma_next, err, cmd)
    return ca.Function("servo_cycle", [x, c, ref, uff, lv, par],
                       [s, c_next, cmd, sat, y], ["x", "c", "ref", "uff", "load", "par"],
                       ["x_next", "c_next", "u", "saturated", "H"])


def _closed_loop(robot: Robot, n: int, substeps: int) -> ca.Function:
    key = (robot.model.key, n, substeps)
    if key not in _LOOPS:
        if len(_LOOPS) > 8:
            _LOOPS.clear()
        _LOOPS[key] = _loop_step(robot, substeps).mapaccum("servo_run", n, 2, {})
    return _LOOPS[key]


def _feedforward(setpoints: Setpoints, delay: int, enabled: bool) -> np.ndarray:
    """Thrust for the interval the command of cycle k acts on: [t_k+d, t_k+d+1), the
    mean of the stream's feedforward thrust at both ends."""
    u = setpoints.thrust if enabled else np.zeros_like(setpoints.thrust)
    n = u.shape[0]
    i = np.minimum(np.arange(n) + delay, n - 1)
    j = np.minimum(i + 1, n - 1)
    return 0.5 * (u[i] + u[j])


def simulate_servo(robot: Robot, setpoints: Setpoints, design: ServoDesign, *,
                   load: Load | None = None, feedforward: bool = True,
                   substeps: int = 2) -> Tracking:
    """Simulate the drives following a setpoint stream on the nonlinear model.

    Parameters
    ----------
    robot : Robot
        The robot (geometry, masses and its drive's force limit, inertia and friction).
    setpoints : Setpoints
        The stream; its forces F (with its own load) are the feedforward.
    design : ServoDesign
        The feedback gains.
    load : Load, optional
        The load acting on the simulated robot (default: the stream's load). A load
        differing from the stream's shows how the feedback rejects the mismatch.
    feedforward : bool
        Use the stream's feedforward thrust (default True); False: feedback only.
    substeps : int
        RK4 steps per control cycle (default 2, 0.5 ms at 1 kHz).

    Returns
    -------
    Tracking
        Simulated motion, errors, commanded thrust and saturation.

    Raises
    ------
    ConfigError
        When the sensor is slower than the control loop (not simulated).
    """
    drive = robot.config.drive
    if drive.sensor_rate < setpoints.rate:
        raise ConfigError(
            f"drive.sensor_rate = {drive.sensor_rate:g} Hz is below the setpoint rate"
            f" {setpoints.rate:g} Hz: the closed-loop simulation samples the encoder every"
            " control cycle")
    started = time.perf_counter()
    load = setpoints.load if load is None else load
    n = setpoints.t.size
    dt = 1.0 / setpoints.rate
    delay = 1
    uff = _feedforward(setpoints, delay, feedforward)
    bare = None if load is None else dataclasses.replace(load, stiffness=(0.0, 0.0),
                                                         damping=(0.0, 0.0))
    lv = np.broadcast_to(robot.load_vectors(bare, n, setpoints.t), (n, 25))
    ankle = (0.0,) * 4 if load is None else (*load.stiffness, *load.damping)
    par = np.array([design.kp, design.kv, design.ki, drive.reflected_inertia(),
                    drive.viscous_friction, drive.force_limit, dt, *ankle,
                    drive.coulomb_friction])
    x0 = np.concatenate([setpoints.q[0], setpoints.dq[0]])
    u0 = np.clip(0.5 * (setpoints.thrust[0] + setpoints.thrust[min(1, n - 1)])
                 if feedforward else np.zeros(3), -drive.force_limit, drive.force_limit)
    c0 = np.concatenate([np.zeros(6), u0])
    run = _closed_loop(robot, n, substeps)
    out = run(x0, c0, setpoints.H.T, uff.T, np.ascontiguousarray(lv).T,
              np.tile(par[:, None], (1, n)))
    xs = np.asarray(out[0]).T
    q = np.vstack([x0[None, :3], xs[:-1, :3]])
    heights = np.asarray(out[4]).T
    return Tracking(
        t=setpoints.t.copy(), H=heights, q=q, error_H=heights - setpoints.H,
        error_q=q - setpoints.q, thrust=np.asarray(out[2]).T,
        saturated=np.asarray(out[3]).T > 0.5, force_limit=float(drive.force_limit),
        wall_time=time.perf_counter() - started)


# ====================================================================== study
@dataclass(frozen=True)
class ServoReport:
    """Plant, design and closed-loop tracking of one setpoint stream.

    Attributes
    ----------
    plant : Plant
        The per-slider plant over the exercise.
    design : ServoDesign
        Gains and margins.
    tracking : Tracking
        The nonlinear closed loop following the stream.
    timings : dict of str to float
        Wall times of the design and the simulation, s.
    """

    plant: Plant
    design: ServoDesign
    tracking: Tracking
    timings: dict[str, float]

    @property
    def ok(self) -> bool:
        """The design meets its target and no drive saturated."""
        return self.design.meets_target and not self.tracking.is_saturated

    def to_dict(self) -> dict[str, Any]:
        """Everything for servo.json."""
        return {"plant": self.plant.to_dict(), "design": self.design.to_dict(),
                "tracking": self.tracking.stats(), "timings_s": dict(self.timings),
                "ok": self.ok}


def servo_study(robot: Robot, setpoints: Setpoints, load: Load | None = None, *,
                target: ServoTarget | None = None,
                natural_frequency: float | None = None) -> ServoReport:
    """Plant over the exercise, servo design, and the closed loop following the stream.

    Parameters
    ----------
    robot : Robot
        The robot (its drive config gives the plant and the force limit).
    setpoints : Setpoints
        The verified stream (:func:`prs3opt.stream.smooth_setpoints`).
    load : Load, optional
        The load on the simulated robot and in the plant's mass (default the stream's).
    target : ServoTarget, optional
        Design target (default 45 deg phase margin, 6 dB gain margin).
    natural_frequency : float, optional
        Force the triple-pole frequency, rad/s (default: the design's choice).

    Returns
    -------
    ServoReport
        A saturating drive is reported (``tracking.is_saturated``, ``saturated_cycles``),
        never hidden and never an exception.
    """
    load = setpoints.load if load is None else load
    t0 = time.perf_counter()
    plant = plant_model(robot, setpoints.q, load)
    design = design_servo(plant, target, natural_frequency)
    t1 = time.perf_counter()
    tracking = simulate_servo(robot, setpoints, design, load=load)
    t2 = time.perf_counter()
    return ServoReport(plant, design, tracking, {"design": t1 - t0, "simulation": t2 - t1})
