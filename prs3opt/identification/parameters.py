"""The ten dynamic parameters of the robot and its drives, and their place in a robot file.

The slider thrust is linear in theta = (m_N, m_L, m_h, J_L, Jx, Jy, Jz, m_r, b, F_c): the seven
inertial parameters of the mechanism (MODEL.md) and the three of the drive
(:mod:`prs3opt.drive`). Geometry and gravity are known and stay fixed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import ValidationError

from prs3opt.config import RobotConfig, format_validation_error
from prs3opt.exceptions import ConfigError

__all__ = [
    "Parameter",
    "PARAMETERS",
    "NAMES",
    "parameter_vector",
    "parameter_scales",
    "config_with_parameters",
    "physical_constraints",
]


@dataclass(frozen=True)
class Parameter:
    """One identified parameter.

    Attributes
    ----------
    name : str
        Name in reports (``platform_mass``).
    symbol : str
        Symbol in MODEL.md (``m_N``).
    unit : str
        SI unit.
    key : str
        Where it lives in a robot file (``masses.platform``).
    floor : float
        Scale used when the nominal value is zero (the drive's friction), in the unit.
    """

    name: str
    symbol: str
    unit: str
    key: str
    floor: float = 0.0


#: The parameters, in the order of the regressor's columns.
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("platform_mass", "m_N", "kg", "masses.platform"),
    Parameter("link_mass", "m_L", "kg", "masses.link"),
    Parameter("slider_mass", "m_h", "kg", "masses.slider"),
    Parameter("link_inertia", "J_L", "kg m^2", "inertias.link"),
    Parameter("platform_inertia_x", "Jx", "kg m^2", "inertias.platform[0]"),
    Parameter("platform_inertia_y", "Jy", "kg m^2", "inertias.platform[1]"),
    Parameter("platform_inertia_z", "Jz", "kg m^2", "inertias.platform[2]"),
    Parameter("reflected_inertia", "m_r", "kg",
              "drive: (motor_inertia + screw_inertia) (2 pi / screw_lead)^2", 1.0),
    Parameter("viscous_friction", "b", "N s/m", "drive.viscous_friction", 1.0),
    Parameter("coulomb_friction", "F_c", "N", "drive.coulomb_friction", 1.0),
)

#: The parameter names, in order.
NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)

#: Indices of the parameters that must be positive (masses, inertias, reflected inertia);
#: the two frictions need only be non-negative.
_POSITIVE = (0, 1, 2, 3, 4, 5, 6, 7)
#: Smallest value of a positive parameter in the fit, relative to its scale.
POSITIVE_FLOOR = 1e-3


def parameter_vector(config: RobotConfig) -> np.ndarray:
    """theta (10,) of a robot file, SI units (kg, kg m^2, kg, N s/m, N)."""
    m, i, d = config.masses, config.inertias, config.drive
    return np.array([m.platform, m.link, m.slider, i.link, *i.platform,
                     d.reflected_inertia(), d.viscous_friction, d.coulomb_friction])


def parameter_scales(config: RobotConfig) -> np.ndarray:
    """The scale of each parameter (10,): its nominal value, or the floor where that is zero.

    The regressor's columns are multiplied by these scales, so that its singular values
    and condition number compare relative changes of the parameters.
    """
    theta = np.abs(parameter_vector(config))
    floors = np.array([p.floor for p in PARAMETERS])
    return np.where(theta > 0, theta, floors)


def config_with_parameters(config: RobotConfig, theta: np.ndarray, *,
                           name: str | None = None) -> RobotConfig:
    """The robot file with the parameters theta (10,) written into it, validated.

    The reflected inertia is written by scaling the motor and screw inertias by one factor
    (their ratio and the lead are kept): the data identify only their sum.

    Raises
    ------
    ConfigError
        When theta is not physically valid for a robot file (the message names the key).
    """
    th = [float(v) for v in np.asarray(theta, dtype=float).reshape(len(PARAMETERS))]
    if not all(math.isfinite(v) for v in th):
        bad = NAMES[[math.isfinite(v) for v in th].index(False)]
        raise ConfigError(f"identified parameter {bad} is not finite")
    data = config.model_dump()
    data["name"] = name or config.name
    data["masses"] = {"platform": th[0], "link": th[1], "slider": th[2]}
    data["inertias"] = {"link": th[3], "platform": [th[4], th[5], th[6]]}
    d = config.drive
    factor = th[7] / d.reflected_inertia()
    data["drive"] = {**data["drive"], "motor_inertia": d.motor_inertia * factor,
                     "screw_inertia": d.screw_inertia * factor,
                     "viscous_friction": th[8], "coulomb_friction": th[9]}
    try:
        out = RobotConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, "<identified robot>")) from None
    return out


def physical_constraints(scales: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear constraints lo <= C phi <= hi of physical consistency in scaled parameters.

    phi = theta / scales. Rows: every mass, inertia and the reflected inertia at least
    :data:`POSITIVE_FLOOR` of its scale; the two frictions non-negative; the platform's
    principal inertias satisfying the triangle inequalities Jx + Jy >= Jz, Jy + Jz >= Jx,
    Jz + Jx >= Jy (with J_L > 0 and the masses > 0 this is exactly a physically realisable,
    positive-definite set of bodies for this model).

    Returns
    -------
    C : numpy.ndarray, shape (13, 10)
    lo, hi : numpy.ndarray, shape (13,)
    """
    n = len(PARAMETERS)
    rows, lo = [], []
    for k in range(n):
        e = np.zeros(n)
        e[k] = 1.0
        rows.append(e)
        lo.append(POSITIVE_FLOOR if k in _POSITIVE else 0.0)
    for a, b, c in ((4, 5, 6), (5, 6, 4), (6, 4, 5)):
        e = np.zeros(n)
        e[a], e[b], e[c] = scales[a], scales[b], -scales[c]
        rows.append(e / scales[c])
        lo.append(0.0)
    big = np.full(len(rows), math.inf)
    return np.array(rows), np.array(lo), big
