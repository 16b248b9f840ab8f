"""Forward simulation of the model's dynamics with a CasADi integrator (CVODES)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from prs3opt.model.dynamics import LOAD_FIELDS
from prs3opt.model.load import Load, ankle_moment
from prs3opt.model.robot import Robot

__all__ = ["Simulator", "SimulationResult"]

_MX = LOAD_FIELDS.index("moment_platform_x")


@dataclass(frozen=True)
class SimulationResult:
    """States at the sample times: t (N,), q and dq (N, 3)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray


def _ankle(load: Load | None) -> np.ndarray:
    """(K_x, K_y, D_x, D_y) of a load's passive ankle (zeros without)."""
    if load is None:
        return np.zeros(4)
    return np.array([*load.stiffness, *load.damping], dtype=float)


class Simulator:
    """Integrates ddq = f(q, dq, F, load) with CVODES, the force held over each step.

    Parameters
    ----------
    robot : Robot
        The robot whose symbolic model is integrated (built once, shared).
    abstol, reltol : float
        CVODES tolerances (absolute in SI units of the state, relative).
    """

    def __init__(self, robot: Robot, *, abstol: float = 1e-12, reltol: float = 1e-12) -> None:
        self.robot = robot
        chain, dyn = robot.model.chain, robot.model.dynamics
        x = ca.vertcat(chain.q, chain.dq)
        # The ankle's passive moment depends on the state: stiffness and damping are
        # parameters, and the moment enters the load inside the ODE (prs3opt.model.load).
        k, d = ca.SX.sym("K", 2), ca.SX.sym("D", 2)
        mx, my = ankle_moment(chain.q, chain.dq, (k[0], k[1]), (d[0], d[1]))
        extra = ca.SX.zeros(dyn.load.numel())
        extra[_MX], extra[_MX + 1] = mx, my
        acc = ca.substitute(dyn.accelerations, dyn.load, dyn.load + extra)
        p = ca.vertcat(dyn.F, dyn.load, k, d)
        dt = ca.SX.sym("dt")
        ode = dt * ca.vertcat(chain.dq, acc)  # time scaled to [0, 1]
        dae = {"x": x, "p": ca.vertcat(p, dt), "ode": ode}
        opts = {"abstol": abstol, "reltol": reltol, "max_num_steps": 100000}
        self._step = ca.integrator("prs3opt_step", "cvodes", dae, 0.0, 1.0, opts)
        xs, ps = ca.MX.sym("x0", 6), ca.MX.sym("p", p.numel() + 1)
        self._one = ca.Function("one_step", [xs, ps], [self._step(x0=xs, p=ps)["xf"]])
        self._chains: dict[int, ca.Function] = {}

    def _chain(self, n: int) -> ca.Function:
        if n not in self._chains:
            self._chains[n] = self._one.mapaccum(n)
        return self._chains[n]

    def step(self, q: np.ndarray, dq: np.ndarray, F: np.ndarray, dt: float,
             load_vector: np.ndarray | None = None, ankle: Load | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """Advance one step of dt seconds under the constant force F (3,), N.

        ``load_vector`` is the load without the ankle; ``ankle`` a Load whose passive ankle
        stiffness and damping act along the step (its moment follows the state).
        """
        size = self.robot.model.dynamics.load.numel()
        lv = np.zeros(size) if load_vector is None else np.ravel(load_vector)
        x0 = np.concatenate([np.asarray(q, float).ravel(), np.asarray(dq, float).ravel()])
        out = self._step(x0=x0, p=np.concatenate([np.ravel(F), lv, _ankle(ankle), [dt]]))
        xf = np.asarray(out["xf"]).ravel()
        return xf[:3], xf[3:]

    def run(self, t: np.ndarray, q0, dq0, F: np.ndarray, load: Load | None = None
            ) -> SimulationResult:
        """Simulate over the grid t under forces F (N, 3) held constant on [t_k, t_k+1).

        The load's ankle moment follows the state inside the integrator; its wrench is
        evaluated at the start of each interval.

        The load's wrench is evaluated at the start of each interval. All steps are chained
        inside CasADi (``mapaccum``), not in a Python loop.
        """
        t = np.asarray(t, dtype=float).ravel()
        force = np.asarray(F, dtype=float).reshape(-1, 3)
        n = t.size - 1
        if n < 1:
            raise ValueError("simulate needs at least two sample times")
        bare = None if load is None else dataclasses.replace(load, stiffness=(0.0, 0.0),
                                                             damping=(0.0, 0.0))
        loads = self.robot.load_vectors(bare, n, t[:-1])
        loads = np.broadcast_to(loads, (n, loads.shape[-1]))
        kd = np.broadcast_to(_ankle(load), (n, 4))
        p = np.column_stack([force[:n], loads, kd, np.diff(t)])
        x0 = np.concatenate([np.ravel(q0), np.ravel(dq0)]).astype(float)
        xs = np.asarray(self._chain(n)(x0, p.T)).T
        x = np.vstack([x0, xs])
        return SimulationResult(t, x[:, :3], x[:, 3:])
