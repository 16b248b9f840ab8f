"""Patient loads: a payload fixed on the platform and an external wrench, as load vectors."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from prs3opt.config import PatientConfig, Payload, Wrench
from prs3opt.expressions import to_casadi
from prs3opt.model.dynamics import LOAD_FIELDS, LOAD_SIZE

__all__ = ["Load", "ankle_moment"]

_MX = LOAD_FIELDS.index("moment_platform_x")


def ankle_moment(q, dq, stiffness, damping):
    """The passive ankle's moment on the platform about its x and y axes, N m.

    ``-(K_x alpha + D_x dalpha, K_y beta + D_y dbeta)``: a pure moment (a linear spring and
    damper about the platform's axes), so its point of application does not matter.
    Works on numpy arrays (N, 3) and on CasADi vectors (3,).
    """
    kx, ky = stiffness
    dx, dy = damping
    return (-(kx * q[..., 1] + dx * dq[..., 1]), -(ky * q[..., 2] + dy * dq[..., 2])) \
        if isinstance(q, np.ndarray) else (-(kx * q[1] + dx * dq[1]), -(ky * q[2] + dy * dq[2]))


@dataclass(frozen=True)
class Load:
    """A patient's load on the platform.

    Parameters
    ----------
    payload : Payload or None
        The rigid body on the platform (foot and shoe).
    wrench : Wrench or None
        The external wrench (constant or a function of time).
    where : str
        Where the load was defined (a file name), for error messages.
    """

    payload: Payload | None = None
    wrench: Wrench | None = None
    where: str = "<load>"
    stiffness: tuple[float, float] = (0.0, 0.0)
    """Passive ankle stiffness about the platform's x and y axes, N m/rad."""
    damping: tuple[float, float] = (0.0, 0.0)
    """Passive ankle damping about the platform's x and y axes, N m s/rad."""
    time_offset: float = 0.0
    """s added to the time before the wrench is evaluated: the load of a part of a plan
    that starts this late (``time_optimal``'s runs, :mod:`prs3opt.schedule`)."""

    @classmethod
    def from_patient(cls, patient: PatientConfig | None) -> Load:
        """The load of a patient config (no load for ``None``)."""
        if patient is None:
            return cls()
        return cls(payload=patient.payload, wrench=patient.wrench, where=patient.source,
                   stiffness=tuple(patient.ankle.stiffness),
                   damping=tuple(patient.ankle.damping))

    @property
    def is_empty(self) -> bool:
        """True when there is no payload, no wrench and no ankle spring or damper."""
        return self.payload is None and self.wrench is None and not self.has_ankle

    @property
    def has_ankle(self) -> bool:
        """True when the ankle's passive moment (depending on q and dq) is not zero."""
        return any(self.stiffness) or any(self.damping)

    @property
    def mass(self) -> float:
        """Payload mass, kg (0 without a payload)."""
        return 0.0 if self.payload is None else float(self.payload.mass)

    def symbolic(self, t: ca.SX | ca.MX, q=None, dq=None) -> ca.SX | ca.MX:
        """The load vector (LOAD_SIZE,) as a CasADi expression of time ``t`` and, for the
        ankle's passive moment, of the pose ``q`` and rates ``dq`` (omitted: no ankle)."""
        vec = self._time_part(t)
        if q is None or not self.has_ankle:
            return vec
        mx, my = ankle_moment(q, dq, self.stiffness, self.damping)
        extra = [t * 0] * LOAD_SIZE
        extra[_MX], extra[_MX + 1] = mx, my
        return vec + ca.vertcat(*extra)

    def function(self) -> ca.Function:
        """``load(t, q, dq) -> load vector``: :meth:`symbolic` as a Function of time ``t``
        (s), the pose ``q`` (m, rad) and its rates ``dq`` (m/s, rad/s), with the passive
        ankle moment."""
        t, q, dq = ca.SX.sym("t"), ca.SX.sym("q", 3), ca.SX.sym("dq", 3)
        return ca.Function("load", [t, q, dq], [self.symbolic(t, q, dq)],
                           ["t", "q", "dq"], ["load"])

    def _time_part(self, t: ca.SX | ca.MX) -> ca.SX | ca.MX:
        zero = t * 0
        t = t + self.time_offset if self.time_offset else t
        parts = [zero + v for v in self._payload_values()]
        w = self.wrench
        if w is None:
            parts += [zero] * 15
        else:
            comps = [
                to_casadi(e, {"t": t}, where=f"{self.where}: wrench.{key}[{k}]")
                for key in ("force", "moment")
                for k, e in enumerate(getattr(w, key))
            ]
            none = [zero] * 6
            parts += comps + none if w.frame == "world" else none + comps
            parts += [zero + v for v in w.point]
        return ca.vertcat(*parts)

    def _payload_values(self) -> list[float]:
        p = self.payload
        if p is None:
            return [0.0] * 10
        m = p.inertia_matrix()
        return [p.mass, *p.centroid, m[0][0], m[1][1], m[2][2], m[0][1], m[0][2], m[1][2]]

    def vectors(self, t: np.ndarray, q: np.ndarray | None = None,
                dq: np.ndarray | None = None) -> np.ndarray:
        """Load vectors at the times ``t`` (s), shape (N, LOAD_SIZE).

        With the poses ``q`` and rates ``dq`` (N, 3) the ankle's passive moment is included.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.wrench is None:
            out = np.zeros((t.size, LOAD_SIZE))
            out[:, :10] = self._payload_values()
        else:
            ts = ca.SX.sym("t")
            fun = ca.Function("load", [ts], [self._time_part(ts)])
            out = np.asarray(fun.map(t.size)(t.reshape(1, -1))).T.reshape(t.size, LOAD_SIZE)
        if q is not None and self.has_ankle:
            q = np.asarray(q, dtype=float).reshape(-1, 3)
            dq = np.zeros_like(q) if dq is None else np.asarray(dq, dtype=float).reshape(-1, 3)
            out = np.broadcast_to(out, (q.shape[0], LOAD_SIZE)).copy()
            mx, my = ankle_moment(q, dq, self.stiffness, self.damping)
            out[:, _MX] += mx
            out[:, _MX + 1] += my
        return out
