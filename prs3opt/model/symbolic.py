"""The symbolic model of one robot config: its named CasADi Functions, built once and cached.

The symbolic model (:mod:`prs3opt.model.geometry`, :mod:`prs3opt.model.dynamics`) is built
once per robot config and kept in a process-wide cache. Numeric evaluation goes through its
named ``casadi.Function`` objects (on CasADi's virtual machine, or compiled to C by
:mod:`prs3opt.model.cache`).
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field
from importlib.metadata import version

import casadi as ca

from prs3opt.config import Geometry, Inertias, Masses, RobotConfig
from prs3opt.model.dynamics import Dynamics, build_dynamics
from prs3opt.model.geometry import Chain, build_chain

__all__ = ["VERSION", "SymbolicModel", "symbolic_model", "model_key"]

#: prs3opt's version (the installed distribution's metadata), part of the cache keys.
VERSION = version("prs3opt")


@dataclass(frozen=True)
class SymbolicModel:
    """The symbolic model of one robot and its named Functions (CasADi virtual machine)."""

    chain: Chain
    dynamics: Dynamics
    functions: dict[str, ca.Function] = field(default_factory=dict)
    key: str = ""


def _flat(m: ca.SX) -> ca.SX:
    """A 3x3 matrix as a 9-vector in row-major order."""
    return ca.reshape(m.T, m.numel(), 1)


def _functions(chain: Chain, dyn: Dynamics) -> dict[str, ca.Function]:
    q, dq, ddq, dddq, load, force = chain.q, chain.dq, chain.ddq, chain.dddq, dyn.load, dyn.F
    opts = {"cse": True}
    x, y = chain.position[0], chain.position[1]
    fns = {
        "kinematics": ca.Function(
            "kinematics",
            [q],
            [x, y, chain.gamma, chain.H, chain.theta, chain.root_argument, chain.cone,
             _flat(chain.jacobian)],
            ["q"],
            ["x", "y", "gamma", "H", "theta", "root_argument", "cone", "jacobian"],
            opts,
        ),
        "derivatives": ca.Function(
            "derivatives",
            [q, dq, ddq, dddq],
            [chain.H, chain.dH, chain.ddH, chain.dddH, chain.omega],
            ["q", "dq", "ddq", "dddq"],
            ["H", "dH", "ddH", "dddH", "omega"],
            opts,
        ),
        "inverse_dynamics": ca.Function(
            "inverse_dynamics", [q, dq, ddq, load], [dyn.forces],
            ["q", "dq", "ddq", "load"], ["F"], opts,
        ),
        "forward_dynamics": ca.Function(
            "forward_dynamics", [q, dq, force, load], [dyn.accelerations],
            ["q", "dq", "F", "load"], ["ddq"], opts,
        ),
        "mass_matrix": ca.Function(
            "mass_matrix", [q, load], [_flat(dyn.mass_matrix)], ["q", "load"], ["M"], opts
        ),
        "energy": ca.Function(
            "energy", [q, dq, load], [dyn.kinetic, dyn.potential, dyn.external_power],
            ["q", "dq", "load"], ["T", "V", "P_ext"], opts,
        ),
        "terms": ca.Function(
            "terms", [q, dq, load],
            [_flat(dyn.mass_matrix), dyn.velocity_terms, dyn.gravity_terms, dyn.external],
            ["q", "dq", "load"], ["M", "h", "g", "tau_ext"], opts,
        ),
    }
    return fns


@functools.lru_cache(maxsize=16)
def _build(key: str) -> SymbolicModel:
    data = json.loads(key)
    g = Geometry.model_validate(data["geometry"])
    masses = Masses.model_validate(data["masses"])
    inertias = Inertias.model_validate(data["inertias"])
    chain = build_chain(g.platform_radius, g.base_radius, g.link_length)
    dyn = build_dynamics(
        chain,
        platform_mass=masses.platform,
        link_mass=masses.link,
        slider_mass=masses.slider,
        link_inertia=inertias.link,
        platform_inertia=inertias.platform,
        gravity=float(data["gravity"]),
    )
    digest = hashlib.sha256(f"{key}|{VERSION}|{ca.__version__}".encode()).hexdigest()[:16]
    return SymbolicModel(chain, dyn, _functions(chain, dyn), digest)


def model_key(config: RobotConfig) -> str:
    """The canonical text of the values that define the model: geometry, masses, inertias
    and gravity (names, limits and drives do not enter it)."""
    return config.model_dump_json(include={"geometry", "masses", "inertias", "gravity"})


def symbolic_model(config: RobotConfig) -> SymbolicModel:
    """The symbolic model of a robot config, built on first use and cached.

    Two configs with the same geometry, masses, inertias and gravity share one model
    (names, limits and drives do not enter it).
    """
    return _build(model_key(config))
