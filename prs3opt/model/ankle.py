"""The patient's ankle on the platform: where its centre goes, and the foot's anatomical axes.

Conventions (MODEL.md, "The patient's ankle centre"): c = ``ankle.centre`` in the platform
frame (m); its world position is

    A(q) = p + R c,    p = (x, y, z),  R = Rx(alpha) Ry(beta) Rz(gamma),

with x, y and gamma the closed-form parasitic motion of q = (z, alpha, beta)
(:mod:`prs3opt.model.geometry`). At the home pose A = c. The misalignment at time t is
|A(t) - (c + (0, 0, z_off(t)))|, z_off the reference's height offset. Its vertical part
can be made zero by choosing z: since p_z = z exactly,

    A_z = z + (R c)_z  =>  z(t) = c_z + z_off(t) - (R(alpha, beta, gamma) c)_z

keeps the ankle centre at the height c_z + z_off(t) (``pivot: ankle``,
:func:`pivot_height`). Its horizontal part cannot: x and y are not actuated.

Anatomical angles: the foot turns about the talocrural axis u_tc (dorsi/plantarflexion,
positive plantarflexion) and, distal to it, the subtalar axis u_st (inversion/eversion,
positive inversion); its orientation is R_f = Rot(u_tc, theta_tc) Rot(u_st, theta_st), both
axes given at the neutral pose (:func:`axis_directions`, mirrored for a left foot). The
platform cannot turn about every axis (gamma is not free); :func:`best_platform_angles`
gives the reachable pose nearest to R_f in the geodesic metric (the largest
tr(R(alpha, beta)^T R_f)), and :func:`orientation_residual` the angle left between them.

Symbolic expressions are CasADi SX; numeric functions are NumPy, independent of the CasADi
model (the dense check and the stream re-check use them).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from prs3opt.model.geometry import rotation
from prs3opt.reference import Reference

if TYPE_CHECKING:
    from prs3opt.config import AnatomicalAxes, PatientConfig
    from prs3opt.model.robot import Robot

__all__ = [
    "PIVOTS",
    "ANGLE_KINDS",
    "NEWTON_STEPS",
    "MAPPING_TOLERANCE",
    "AnkleTarget",
    "AnkleTrack",
    "PlatformReference",
    "ankle_function",
    "pivot_height",
    "axis_directions",
    "axis_rotation",
    "foot_rotation",
    "best_platform_angles",
    "rotation_matrices",
    "platform_rotations",
    "ankle_positions",
    "misalignment_parts",
    "ankle_displacement",
    "orientation_residual",
    "platform_reference",
    "ankle_target",
    "ankle_report",
]

#: Where a reference's rotations are centred: the platform centre (the reference's z is the
#: platform's height) or the ankle centre (the reference's z is the ankle centre's height
#: offset, and the platform's z keeps it).
PIVOTS = ("platform", "ankle")
#: What a reference's angles are: the platform's (alpha, beta) or anatomical angles about
#: the subtalar and talocrural axes (inversion, plantarflexion).
ANGLE_KINDS = ("platform", "anatomical")
#: Newton steps of :func:`best_platform_angles` (quadratic convergence from the sole's
#: normal, Inman's axes: the gradient is below 1e-14 after 4 in the default patient's working
#: range, 2e-7 at its anatomical limits (35 deg of inversion with 50 deg of
#: plantarflexion), and below 1e-15 there and at 45 deg with 45 deg after 6).
NEWTON_STEPS = 6
#: Largest gradient of tr(R^T R_f) (per rad) accepted at the mapped pose: the mapping has
#: converged to round-off (:meth:`PlatformReference.check_mapping`).
MAPPING_TOLERANCE = 1e-9

_EZ = np.array([0.0, 0.0, 1.0])


# ====================================================================== the ankle's target
@dataclass(frozen=True)
class AnkleTarget:
    """The patient's ankle centre and how an exercise treats it.

    Attributes
    ----------
    centre : tuple of float
        c, the ankle joint centre in the platform frame, m.
    pivot : {"platform", "ankle"}
        The exercise's ``pivot:`` (in ``track``, ``ankle`` puts the ankle centre's deviation
        into the objective).
    axes : tuple of numpy.ndarray, optional
        (u_tc, u_st) of :func:`axis_directions`, when the exercise is in anatomical angles.
    side : {"right", "left"}
        The patient's foot: which way the platform's y axis points for the foot (medial for
        a right foot, lateral for a left; :func:`ankle_displacement`).
    """

    centre: tuple[float, float, float]
    pivot: str = "platform"
    axes: tuple[np.ndarray, np.ndarray] | None = field(default=None, compare=False)
    side: str = field(default="right", compare=False)

    def __post_init__(self) -> None:
        if self.pivot not in PIVOTS:
            raise ValueError(f"pivot must be one of {PIVOTS}, got {self.pivot!r}")
        if self.side not in ("right", "left"):
            raise ValueError(f"side must be 'right' or 'left', got {self.side!r}")

    def targets(self, offset: np.ndarray) -> np.ndarray:
        """Where the ankle centre belongs: c + (0, 0, z_off), (N, 3), m."""
        off = np.asarray(offset, dtype=float).reshape(-1, 1)
        return np.asarray(self.centre, dtype=float)[None, :] + off * _EZ[None, :]


def ankle_target(patient: PatientConfig | None, pivot: str = "platform",
                 anatomical: bool = False) -> AnkleTarget | None:
    """The ankle target of a patient (None without a patient: there is no foot), with the
    axes of its anatomical angles when ``anatomical``."""
    if patient is None:
        return None
    axes = axis_directions(patient.ankle.axes, patient.side) if anatomical else None
    return AnkleTarget(patient.ankle.position, pivot, axes, patient.side)


@dataclass(frozen=True)
class AnkleTrack:
    """The ankle's target along a plan, for checks that have only their own samples (the
    setpoint stream): the centre, the plan's times and the height offsets there.

    Attributes
    ----------
    centre : numpy.ndarray, shape (3,)
        c, m.
    t : numpy.ndarray, shape (M,)
        Plan times, s (increasing).
    offset : numpy.ndarray, shape (M,)
        z_off at those times, m.
    """

    centre: np.ndarray
    t: np.ndarray
    offset: np.ndarray

    def targets(self, t: np.ndarray) -> np.ndarray:
        """c + (0, 0, z_off(t)) at times t (s; the offset interpolated linearly, held past
        the ends), (N, 3), m."""
        off = np.interp(np.asarray(t, dtype=float), self.t, self.offset)
        return AnkleTarget(tuple(self.centre)).targets(off)


# ====================================================================== symbolic
_ANKLE: dict[str, ca.Function] = {}


def ankle_function(robot: Robot) -> ca.Function:
    """``ankle(q, c) -> A``: the ankle centre in G (m) at the pose q = (z, alpha, beta) for
    the centre c in the platform frame, A = p + R c with the robot's parasitic motion (built
    once per robot model)."""
    model = robot.model
    if model.key not in _ANKLE:
        chain = model.chain
        c = ca.SX.sym("c", 3)
        _ANKLE[model.key] = ca.Function("ankle", [chain.q, c],
                                        [chain.position + chain.rot @ c], ["q", "c"], ["A"])
    return _ANKLE[model.key]


def pivot_height(alpha: Any, beta: Any, centre: Any, offset: Any) -> Any:
    """The platform height z (m) that puts the ankle centre at c_z + offset at the tilt
    (alpha, beta), rad: z = c_z + offset - (R c)_z with R = Rx Ry Rz(gamma(alpha, beta)),
    the parasitic spin included (SX)."""
    _gamma, rot = rotation(alpha, beta)
    c = ca.DM(np.asarray(centre, dtype=float).reshape(3))
    return c[2] + offset - ca.dot(rot[2, :].T, c)


def axis_directions(axes: AnatomicalAxes | None, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (u_tc, u_st) of the talocrural and subtalar axes in the platform frame.

    For the right foot u_tc is along (tan d, 1, tan i) and u_st along (1, tan d, tan i)
    (:class:`~prs3opt.config.TalocruralAxis`, :class:`~prs3opt.config.SubtalarAxis`);
    ``None`` takes the literature's means. A left foot mirrors the foot across the x-z
    plane: a rotation R becomes M R M with M = diag(1, -1, 1), so an axis u becomes
    -M u = (-u_x, u_y, -u_z), and a positive angle is still plantarflexion and inversion.
    """
    from prs3opt.config import AnatomicalAxes

    ax = axes if axes is not None else AnatomicalAxes()
    tc, st = ax.talocrural, ax.subtalar
    u_tc = np.array([np.tan(tc.deviation), 1.0, np.tan(tc.inclination)])
    u_st = np.array([1.0, np.tan(st.deviation), np.tan(st.inclination)])
    out = []
    for u in (u_tc, u_st):
        u = u / np.linalg.norm(u)
        out.append(u if side == "right" else np.array([-u[0], u[1], -u[2]]))
    return out[0], out[1]


def axis_rotation(axis: Any, angle: Any) -> ca.SX:
    """Rot(u, theta) = I + sin(theta) [u]x + (1 - cos(theta)) [u]x^2 for a unit axis u (SX)."""
    u = ca.DM(np.asarray(axis, dtype=float).reshape(3))
    k = ca.skew(u)
    return ca.DM.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * (k @ k)


def foot_rotation(axes: tuple[np.ndarray, np.ndarray], talocrural: Any,
                  subtalar: Any) -> ca.SX:
    """R_f = Rot(u_tc, theta_tc) Rot(u_st, theta_st): the foot's orientation for the
    anatomical angles (rad; plantarflexion and inversion positive), both axes at the
    neutral pose (the subtalar joint is distal to the talocrural)."""
    return axis_rotation(axes[0], talocrural) @ axis_rotation(axes[1], subtalar)


@functools.cache
def _newton_step() -> ca.Function:
    """One Newton step on (alpha, beta) for the largest tr(R(alpha, beta)^T R_f), and the
    gradient's norm before it."""
    x = ca.SX.sym("x", 2)
    rf = ca.SX.sym("rf", 3, 3)
    _gamma, rp = rotation(x[0], x[1])
    cost = -ca.sum1(ca.sum2(rp * rf))
    g = ca.gradient(cost, x)
    h = ca.hessian(cost, x)[0]
    det = h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0]
    step = ca.vertcat(h[1, 1] * g[0] - h[0, 1] * g[1], h[0, 0] * g[1] - h[1, 0] * g[0]) / det
    return ca.Function("newton_step", [x, rf], [x - step, ca.norm_2(g)])


def best_platform_angles(r_foot: Any, steps: int = NEWTON_STEPS) -> tuple[Any, Any, Any]:
    """The platform angles (alpha, beta), rad, whose orientation R = Rx Ry Rz(gamma(alpha,
    beta)) is nearest to R_f (the largest tr(R^T R_f), i.e. the smallest rotation angle
    between them), and the gradient's norm at the last step (SX).

    Newton's method from the pose whose normal R e_z is the sole's R_f e_z (exact in
    alpha and beta up to the spin the platform cannot give), ``steps`` steps unrolled, so
    that the result is one expression whose derivatives are those of the optimum up to
    the iteration's round-off.
    """
    n = r_foot[:, 2]
    x = ca.vertcat(ca.atan2(-n[1], n[2]), ca.atan2(n[0], ca.sqrt(n[1] ** 2 + n[2] ** 2)))
    step = _newton_step()
    grad = None
    for _ in range(steps):
        x, grad = step(x, r_foot)
    return x[0], x[1], grad


# ====================================================================== the reference
@dataclass(frozen=True, eq=False)
class PlatformReference(Reference):
    """A reference in the exercise's terms turned into platform poses (z, alpha, beta).

    The inner reference's angles are the platform's or, with ``axes``, anatomical angles
    (inversion about the subtalar axis, plantarflexion about the talocrural axis, rad)
    mapped to the reachable pose nearest to the foot's orientation
    (:func:`best_platform_angles`). Its z is the platform's height (``pivot: platform``) or,
    with ``pivot: ankle``, the ankle centre's height offset, and the platform's height is
    the one that keeps the ankle centre there (:func:`pivot_height`). Every derivative is
    automatic, as for any reference.

    Parameters
    ----------
    inner : Reference
        The reference as the exercise gives it.
    pivot : {"platform", "ankle"}
        The centre of the rotations.
    centre : tuple of float, optional
        The ankle centre in the platform frame, m (required for ``pivot: ankle``).
    axes : tuple of numpy.ndarray, optional
        (u_tc, u_st) of :func:`axis_directions` for anatomical angles; None: platform angles.
    """

    inner: Reference
    pivot: str = "platform"
    centre: tuple[float, float, float] | None = None
    axes: tuple[np.ndarray, np.ndarray] | None = None
    duration: float = field(init=False)

    def __post_init__(self) -> None:
        if self.pivot not in PIVOTS:
            raise ValueError(f"pivot must be one of {PIVOTS}, got {self.pivot!r}")
        if self.pivot == "ankle" and self.centre is None:
            raise ValueError("pivot: ankle needs the ankle centre")
        object.__setattr__(self, "duration", float(self.inner.duration))

    def segments(self):  # noqa: D102
        return self.inner.segments()

    def angles(self, v: ca.SX) -> tuple[Any, Any]:
        """The platform angles of the inner reference's values ``v`` (3,) (SX)."""
        if self.axes is None:
            return v[1], v[2]
        alpha, beta, _grad = best_platform_angles(foot_rotation(self.axes, v[2], v[1]))
        return alpha, beta

    def expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        v = self.inner.expression(t)
        alpha, beta = self.angles(v)
        z = pivot_height(alpha, beta, self.centre, v[0]) if self.pivot == "ankle" else v[0]
        return ca.vertcat(z, alpha, beta)

    def height_offset_expression(self, t: ca.SX) -> ca.SX:  # noqa: D102
        return self.inner.expression(t)[0]

    def height_offset(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        return self.inner.evaluate(t)[0][:, 0]

    def foot_rotations(self, t: np.ndarray) -> np.ndarray | None:
        """The foot's orientation the exercise asks for at reference times t (s), (N, 3, 3);
        None for platform angles (the platform's own orientation is then the target)."""
        if self.axes is None:
            return None
        return _foot_rotations(self.axes, self.inner.evaluate(t)[0])

    @functools.cached_property
    def _mapping_check(self) -> ca.Function:
        s = ca.SX.sym("v", 3)
        return ca.Function("mapping_check", [s], [best_platform_angles(
            foot_rotation(self.axes, s[2], s[1]))[2]])

    def check_mapping(self, rate: float = 100.0) -> float:
        """The largest gradient of the mapping's objective on a grid of ``rate`` Hz
        (0 for platform angles).

        Raises
        ------
        ValueError
            Where the anatomical pose could not be mapped to round-off (the gradient passes
            :data:`MAPPING_TOLERANCE`), naming the time and the angles.
        """
        if self.axes is None:
            return 0.0
        t = np.linspace(0.0, self.duration, max(int(np.ceil(self.duration * rate)) + 1, 2))
        v = self.inner.evaluate(t)[0]
        g = np.asarray(self._mapping_check.map(t.size)(v.T)).ravel()
        bad = ~(g <= MAPPING_TOLERANCE)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(
                f"the foot's orientation at t = {t[i]:.4g} s (inversion {np.degrees(v[i, 1]):.4g}"
                f" deg, plantarflexion {np.degrees(v[i, 2]):.4g} deg) has no nearest platform"
                f" pose to round-off (gradient {g[i]:.3g})")
        return float(g.max())


def _foot_rotations(axes: tuple[np.ndarray, np.ndarray], v: np.ndarray) -> np.ndarray:
    """R_f of anatomical values v (N, 3) = (z, inversion, plantarflexion), NumPy."""
    out = []
    for u, theta in ((axes[0], v[:, 2]), (axes[1], v[:, 1])):
        k = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
        out.append(np.eye(3)[None] + s * k[None] + (1 - c) * (k @ k)[None])
    return out[0] @ out[1]


def platform_reference(inner: Reference, *, pivot: str = "platform", angles: str = "platform",
                       patient: PatientConfig | None = None) -> Reference:
    """The exercise's reference as platform poses: ``inner`` itself for platform angles about
    the platform centre, else a :class:`PlatformReference` with the patient's ankle centre
    and axes (the literature's means where the patient file gives none).

    Raises
    ------
    ValueError
        Without a patient for ``pivot: ankle`` or anatomical angles, or where an anatomical
        pose cannot be mapped.
    """
    if pivot not in PIVOTS or angles not in ANGLE_KINDS:
        raise ValueError(f"pivot must be one of {PIVOTS} and angles one of {ANGLE_KINDS}")
    if pivot == "platform" and angles == "platform":
        return inner
    if patient is None:
        raise ValueError("pivot: ankle and anatomical angles need a patient (its ankle)")
    axes = axis_directions(patient.ankle.axes, patient.side) if angles == "anatomical" else None
    ref = PlatformReference(inner, pivot, patient.ankle.position, axes)
    ref.check_mapping()
    return ref


# ====================================================================== numeric
def rotation_matrices(alpha: np.ndarray, beta: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """R = Rx(alpha) Ry(beta) Rz(gamma), (N, 3, 3), NumPy."""
    a, b, g = (np.asarray(v, dtype=float).reshape(-1) for v in (alpha, beta, gamma))
    ca_, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    one, zero = np.ones_like(a), np.zeros_like(a)
    rx = np.stack([one, zero, zero, zero, ca_, -sa, zero, sa, ca_], -1).reshape(-1, 3, 3)
    ry = np.stack([cb, zero, sb, zero, one, zero, -sb, zero, cb], -1).reshape(-1, 3, 3)
    rz = np.stack([cg, -sg, zero, sg, cg, zero, zero, zero, one], -1).reshape(-1, 3, 3)
    return rx @ ry @ rz


def platform_rotations(q: np.ndarray) -> np.ndarray:
    """The platform's orientation R = Rx Ry Rz(gamma) at poses q (N, 3), gamma the
    closed-form parasitic spin, (N, 3, 3), NumPy."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    a, b = q[:, 1], q[:, 2]
    return rotation_matrices(a, b, np.arctan2(-np.sin(a) * np.sin(b), np.cos(a) + np.cos(b)))


def ankle_positions(x: np.ndarray, y: np.ndarray, q: np.ndarray, gamma: np.ndarray,
                    centre: Any) -> np.ndarray:
    """A = p + R c at N poses, (N, 3), m: p = (x, y, z) and R = Rx Ry Rz(gamma) from the
    parasitic motion (x, y m, gamma rad, each (N,)) and q = (z, alpha, beta) (N, 3)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    rot = rotation_matrices(q[:, 1], q[:, 2], gamma)
    p = np.column_stack([np.ravel(x), np.ravel(y), q[:, 0]])
    return p + rot @ np.asarray(centre, dtype=float).reshape(3)


def misalignment_parts(ankle: np.ndarray, targets: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(total, horizontal, vertical) distance of the ankle centre from its targets, (N,)
    each, m: |A - T|, |(A - T)_xy| and |(A - T)_z|."""
    d = np.asarray(ankle, dtype=float) - np.asarray(targets, dtype=float)
    return np.linalg.norm(d, axis=1), np.linalg.norm(d[:, :2], axis=1), np.abs(d[:, 2])


def ankle_displacement(ankle: np.ndarray, targets: np.ndarray, side: str) -> np.ndarray:
    """The ankle centre's displacement from its targets in the foot's words, (N, 3), m:
    toward the toes (+x), toward the inside of the foot (medial: +y for a right foot, -y
    for a left; the left foot mirrors the right across the x-z plane) and up (+z)."""
    d = np.asarray(ankle, dtype=float) - np.asarray(targets, dtype=float)
    return d * np.array([1.0, 1.0 if side == "right" else -1.0, 1.0])


def orientation_residual(rot: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The rotation angle between orientations R and R_f, (N,), rad: atan2(|w|, (tr M -
    1) / 2) of M = R^T R_f, with w the axial vector of M's antisymmetric part."""
    m = np.swapaxes(np.asarray(rot), 1, 2) @ np.asarray(target)
    w = 0.5 * np.stack([m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0],
                        m[:, 1, 0] - m[:, 0, 1]], axis=1)
    return np.arctan2(np.linalg.norm(w, axis=1), 0.5 * (np.trace(m, axis1=1, axis2=2) - 1.0))


# ====================================================================== the report
def _stats(v: np.ndarray) -> dict[str, float]:
    return {"max": float(v.max()), "rms": float(np.sqrt(np.mean(v**2)))}


def ankle_report(problem: Any, dense: Any) -> dict[str, Any]:
    """report.json's ankle keys of a verified plan (empty without a patient).

    ``ankle_misalignment``: the 3-D distance of the ankle centre from its place (the home
    centre raised by the reference's height offset), ``max`` and ``rms`` (m), the time of
    the largest, and its ``horizontal`` and ``vertical`` parts (``max``, ``rms``, m), with
    the centre, the pivot, the limit (m or None), the foot's ``side`` and ``directions``:
    the largest displacement toward the toes (``forward``), the heel (``backward``), the
    inside and the outside of the foot (``medial``, ``lateral``), ``up`` and ``down`` (m,
    >= 0; :func:`ankle_displacement`). With anatomical angles,
    ``foot_orientation``: the angle between the foot's orientation the exercise asks for
    and the platform's (``max``, ``rms``, rad, and the time of the largest), and the axes
    used (unit vectors in the platform frame).
    """
    target = problem.ankle
    if target is None or getattr(dense, "ankle", None) is None:
        return {}
    targets = target.targets(dense.ankle_offset)
    total, horizontal, vertical = misalignment_parts(dense.ankle, targets)
    shift = ankle_displacement(dense.ankle, targets, target.side)
    i = int(np.argmax(total))
    directions = {}
    for j, (pos, neg) in enumerate((("forward", "backward"), ("medial", "lateral"),
                                    ("up", "down"))):
        directions[pos] = max(0.0, float(shift[:, j].max()))
        directions[neg] = max(0.0, float(-shift[:, j].min()))
    out: dict[str, Any] = {"ankle_misalignment": {
        **_stats(total), "time": float(dense.t[i]),
        "horizontal": _stats(horizontal), "vertical": _stats(vertical),
        "centre": [float(v) for v in target.centre], "pivot": target.pivot,
        "limit": problem.limits.ankle_misalignment_max, "side": target.side,
        "directions": directions}}
    wanted = getattr(problem.reference, "foot_rotations", None)
    foot = wanted(dense.progress) if wanted is not None else None
    if foot is not None:
        rot = rotation_matrices(dense.q[:, 1], dense.q[:, 2], dense.gamma)
        residual = orientation_residual(rot, foot)
        k = int(np.argmax(residual))
        axes = target.axes
        out["foot_orientation"] = {
            **_stats(residual), "time": float(dense.t[k]),
            "axes": None if axes is None else {"talocrural": [float(v) for v in axes[0]],
                                               "subtalar": [float(v) for v in axes[1]]}}
    return out
