"""The patient's ankle: its centre's kinematics, pivot: ankle, anatomical angles, the
misalignment limit in every checker, and the outputs.

Independent references: the ankle centre is rebuilt with NumPy from q and MODEL.md's
closed-form parasitic motion (conftest's ``rot_xyz``, typed element by element); derivatives
against finite differences; the anatomical mapping against scipy's minimiser of the rotation
angle; the stream's ankle from the stream's own forward kinematics.
"""

from __future__ import annotations

import io
import json

import casadi as ca
import numpy as np
import pytest
from conftest import PAPER, d_dt, rot_xyz
from scipy.optimize import minimize

from prs3opt.config import (
    CONFIG_DIR,
    AnatomicalAxes,
    PatientConfig,
    load_patient_config,
    load_robot_config,
)
from prs3opt.exceptions import ConfigError, InfeasiblePlan
from prs3opt.exercise import PlanningExercise
from prs3opt.model.ankle import (
    PlatformReference,
    ankle_function,
    axis_directions,
    best_platform_angles,
    foot_rotation,
    orientation_residual,
    pivot_height,
)
from prs3opt.pipeline import prepare
from prs3opt.plan import ANKLE_COLUMNS, CSV_COLUMNS, plan_exercise
from prs3opt.reference import SineReference
from prs3opt.stream import recheck_stream

CENTRE = (0.02, -0.01, 0.085)  # m: ahead of, beside and above the platform centre

PATIENT = f"""name: p
side: {{side}}
payload: {{{{mass: 1.5, centroid: [0.04, 0.0, 0.05], inertia: [0.0012, 0.0065, 0.0060]}}}}
ankle:
  centre: [{CENTRE[0]}, {{y}}, {CENTRE[2]}]
  stiffness: [5.0, 10.0]
  damping: [0.1, 0.2]
  {{axes}}
"""


def _patient(tmp_path, side: str = "right", axes: str = "", name: str = "p.yaml",
             y: float = CENTRE[1]) -> str:
    path = tmp_path / name
    path.write_text(PATIENT.format(side=side, axes=axes, y=y))
    return str(path)


def _numpy_ankle(q: np.ndarray, centre) -> np.ndarray:
    """A = p + R c from q alone: MODEL.md's closed-form parasitic motion, NumPy."""
    a, b = q[:, 1], q[:, 2]
    g = np.arctan2(-np.sin(a) * np.sin(b), np.cos(a) + np.cos(b))
    rot = rot_xyz(a, b, g)
    x = 0.5 * PAPER["r"] * (rot[:, 0, 0] - rot[:, 1, 1])
    y = -PAPER["r"] * rot[:, 1, 0]
    return np.column_stack([x, y, q[:, 0]]) + rot @ np.asarray(centre)


#: A short motion that moves every coordinate: a 4 mm swing of z and an ellipse of tilts.
MOTION = {"type": "sequence", "parts": [
    {"type": "ramp", "duration": 0.8, "to": [0.0, 0.05, 0.1]},
    {"type": "sine", "center": [0.0, 0.05, 0.1], "amplitude": [0.004, 0.1, 0.2],
     "period": 3.0, "cycles": 1, "fade": 0.75},
    {"type": "ramp", "duration": 0.8, "to": [0.0, 0.0, 0.0]}]}


def _exercise(patient: str, **kw) -> PlanningExercise:
    data = {"robot": "paper", "patient": patient, "mode": "shaped", "reference": MOTION,
            "ocp": {"intervals": 50}, **kw}
    return PlanningExercise.model_validate(data)


# ====================================================================== kinematics
def test_ankle_function_is_p_plus_r_c_with_the_parasitic_motion(robot, rng) -> None:
    q = np.column_stack([rng.uniform(-0.03, 0.03, 200), rng.uniform(-0.4, 0.4, (200, 2))])
    c = rng.uniform(-0.05, 0.1, 3)
    got = np.asarray(ankle_function(robot).map(200)(q.T, np.tile(c, (200, 1)).T)).T
    assert np.abs(got - _numpy_ankle(q, c)).max() < 1e-15
    home = np.asarray(ankle_function(robot)(np.zeros(3), c)).ravel()
    assert np.abs(home - c).max() == 0.0  # at the home pose A = c


def test_ankle_jacobian_matches_finite_differences(robot, rng) -> None:
    f = ankle_function(robot)
    q_s, c_s = ca.SX.sym("q", 3), ca.SX.sym("c", 3)
    jac = ca.Function("j", [q_s, c_s], [ca.jacobian(f(q_s, c_s), q_s)])
    def along(q, c, k):
        return lambda s: _numpy_ankle(q + s[:, None] * np.eye(3)[k], c)

    for _ in range(5):
        q, c = rng.uniform(-0.3, 0.3, 3) * [0.1, 1, 1], rng.uniform(0, 0.1, 3)
        num = np.column_stack([d_dt(along(q, c, k), np.zeros(1), 1e-3)[0] for k in range(3)])
        assert np.abs(np.asarray(jac(q, c)) - num).max() < 1e-10


def test_pivot_height_puts_the_ankle_at_its_height(rng) -> None:
    a, b = rng.uniform(-0.5, 0.5, (2, 100))
    c, off = rng.uniform(-0.05, 0.1, 3), rng.uniform(-0.02, 0.02, 100)
    fz = ca.Function("z", [x := ca.SX.sym("x", 3)], [pivot_height(x[0], x[1], c, x[2])])
    z = np.asarray(fz.map(100)(np.vstack([a, b, off]))).ravel()
    ankle = _numpy_ankle(np.column_stack([z, a, b]), c)
    assert np.abs(ankle[:, 2] - (c[2] + off)).max() < 1e-15


# ====================================================================== anatomical axes
def test_default_axes_are_inmans_means_and_mirror_for_a_left_foot() -> None:
    u_tc, u_st = axis_directions(None, "right")
    assert u_st[2] / u_st[0] == pytest.approx(np.tan(np.radians(42.0)), rel=1e-12)
    assert u_st[1] / u_st[0] == pytest.approx(np.tan(np.radians(23.0)), rel=1e-12)
    assert u_tc[2] / u_tc[1] == pytest.approx(np.tan(np.radians(7.3)), rel=1e-12)
    assert u_tc[0] / u_tc[1] == pytest.approx(np.tan(np.radians(6.0)), rel=1e-12)
    left = axis_directions(AnatomicalAxes(), "left")
    m = np.diag([1.0, -1.0, 1.0])
    for ang in ((0.3, 0.0), (0.0, 0.4), (-0.2, 0.35)):
        r_right = np.asarray(ca.DM(foot_rotation((u_tc, u_st), *ang)))
        r_left = np.asarray(ca.DM(foot_rotation(left, *ang)))
        assert np.abs(r_left - m @ r_right @ m).max() < 1e-15  # the mirror image
        a_r, b_r, _ = (float(v) for v in best_platform_angles(ca.DM(r_right)))
        a_l, b_l, _ = (float(v) for v in best_platform_angles(ca.DM(r_left)))
        assert a_l == pytest.approx(-a_r, abs=1e-13) and b_l == pytest.approx(b_r, abs=1e-13)


def _residual(x: np.ndarray, r_foot: np.ndarray) -> float:
    a, b = x
    g = np.arctan2(-np.sin(a) * np.sin(b), np.cos(a) + np.cos(b))
    return float(orientation_residual(rot_xyz(a, b, g), r_foot[None])[0])


@pytest.mark.parametrize("angles", [(0.35, 0.0), (0.0, -0.3), (-0.2, 0.4), (0.5, 0.6),
                                    (-0.25, -0.2)])
def test_mapped_pose_is_the_nearest_reachable_orientation(angles) -> None:
    """inversion, plantarflexion (rad) about Inman's axes: the mapping reaches scipy's
    minimum of the rotation angle between the platform and the foot."""
    axes = axis_directions(None, "right")
    r_foot = np.asarray(ca.DM(foot_rotation(axes, angles[1], angles[0])))
    a, b, grad = (float(v) for v in best_platform_angles(ca.DM(r_foot)))
    assert grad < 1e-12
    best = minimize(_residual, [0.0, 0.0], args=(r_foot,), method="Nelder-Mead",
                    options={"xatol": 1e-11, "fatol": 1e-15, "maxiter": 4000})
    assert np.abs(np.array([a, b]) - best.x).max() < 1e-7
    assert _residual(np.array([a, b]), r_foot) <= best.fun + 1e-14


def test_axes_along_the_platform_axes_map_to_the_platform_angles() -> None:
    ex, ey = np.eye(3)[0], np.eye(3)[1]
    for inv, pf, want in ((0.3, 0.0, (0.3, 0.0)), (0.0, -0.25, (0.0, -0.25))):
        a, b, _ = best_platform_angles(foot_rotation((ey, ex), pf, inv))
        assert (float(a), float(b)) == pytest.approx(want, abs=1e-15)


def test_mapped_reference_derivatives_match_finite_differences() -> None:
    inner = SineReference((0.0, 0.1, 0.1), (0.005, 0.3, 0.25), 3.0, 1.0, fade=0.75)
    ref = PlatformReference(inner, "ankle", CENTRE, axis_directions(None, "left"))
    t = np.linspace(0.3, 2.7, 9)
    q, dq, ddq, dddq = ref.evaluate(t)
    for k, deriv in enumerate((dq, ddq, dddq)):
        num = d_dt(lambda s, k=k: ref.evaluate(s)[k], t, 1e-3)
        assert np.abs(num - deriv).max() < 1e-9 * max(1.0, np.abs(deriv).max())
    assert ref.check_mapping() < 1e-12


# ====================================================================== configuration
@pytest.mark.parametrize(("ankle", "message"), [
    ("centre: [0, 0, 80]", r"ankle.centre\[2\]: 80 m is not an ankle position.*0.08 \(80 mm\)"),
    ("height: 90", r"ankle.height: 90 m is not an ankle height"),
    ("{height: 0.08, centre: [0, 0, 0.08]}", "give ankle.centre or ankle.height"),
    ("axes: {subtalar: {inclination: 42}}", r"did you mean inclination_deg: 42\?"),
    ("axes: {subtalar: {inclination_deg: 0.73}}", "greater than or equal to 10 deg"),
])
def test_bad_ankle_is_refused(tmp_path, ankle, message) -> None:
    body = ankle if ankle.startswith("{") else "{" + ankle + "}"
    (tmp_path / "p.yaml").write_text(f"name: p\nankle: {body}\n")
    with pytest.raises(ConfigError, match=message):
        load_patient_config(tmp_path / "p.yaml")


def test_height_is_the_shorthand_of_the_centre(tmp_path) -> None:
    (tmp_path / "p.yaml").write_text("name: p\nankle: {height: 0.09}\n")
    assert load_patient_config(tmp_path / "p.yaml").ankle.position == (0.0, 0.0, 0.09)
    assert PatientConfig().ankle.position == (0.0, 0.0, 0.08)


def test_misalignment_limit_is_the_patients(tmp_path) -> None:
    (tmp_path / "p.yaml").write_text("name: p\nlimits: {ankle_misalignment_max: 20}\n")
    with pytest.raises(ConfigError, match=r"did you mean 0.02 \(20 mm\)"):
        load_patient_config(tmp_path / "p.yaml")
    robot = (CONFIG_DIR / "robot" / "paper.yaml").read_text()
    (tmp_path / "r.yaml").write_text(robot.replace(
        "limits:\n", "limits:\n  ankle_misalignment_max: 0.02\n"))
    with pytest.raises(ConfigError, match="r.yaml: limits.ankle_misalignment_max: the ankle's"
                                          " misalignment is the patient's limit"):
        load_robot_config(tmp_path / "r.yaml")
    with pytest.raises(ConfigError, match="needs a patient"):
        PlanningExercise.model_validate({"reference": MOTION, "pivot": "ankle"}
                                        ).check_patient(None)


def test_the_stricter_of_patient_and_exercise_holds(tmp_path) -> None:
    path = _patient(tmp_path)
    text = open(path).read() + "limits: {ankle_misalignment_max: 0.05}\n"
    open(path, "w").write(text)
    for given, want in ((0.04, 0.04), (0.06, 0.05)):
        with pytest.raises(InfeasiblePlan) as err:
            plan_exercise(_exercise(path, limits={"ankle_misalignment_max": given}),
                          limits={"ankle_misalignment_max": 0.001})
        assert err.value.details["bound"] == 0.001  # the command line's, strictest of all
        p = plan_exercise(_exercise(path, limits={"ankle_misalignment_max": given}))
        assert p.problem.limits.ankle_misalignment_max == want


# ====================================================================== planning
@pytest.fixture(scope="module")
def patient_file(tmp_path_factory):
    return _patient(tmp_path_factory.mktemp("patient"))


@pytest.mark.parametrize("mode", ["shaped", "time_optimal"])
def test_pivot_ankle_keeps_the_ankle_at_the_references_height(patient_file, mode) -> None:
    plan = plan_exercise(_exercise(patient_file, pivot="ankle", mode=mode))
    d = plan.dense
    offset = plan.problem.reference.height_offset(d.progress)
    ankle = _numpy_ankle(d.q, CENTRE)
    assert np.abs(ankle[:, 2] - (CENTRE[2] + offset)).max() < 1e-9
    assert np.abs(offset).max() > 3e-3 and np.abs(d.q[:, 0] - offset).max() > 3e-3
    assert plan.report()["ankle_misalignment"]["vertical"]["max"] < 1e-9


def test_ankle_columns_against_numpy(patient_file) -> None:
    plan = plan_exercise(_exercise(patient_file, pivot="ankle"))
    d = plan.dense
    assert np.abs(d.ankle - _numpy_ankle(d.q, CENTRE)).max() < 1e-12
    text = plan.csv_text()
    header = text.splitlines()[0].split(",")
    assert header == [*CSV_COLUMNS, *ANKLE_COLUMNS]
    table = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1)
    csv_ankle = table[:, len(CSV_COLUMNS):]
    assert np.abs(csv_ankle - _numpy_ankle(table[:, 1:4], CENTRE)).max() < 1e-10  # 10 digits
    assert np.abs(csv_ankle[0] - CENTRE).max() < 1e-12  # at home, the centre itself


def test_without_a_patient_there_is_no_ankle() -> None:
    ex = PlanningExercise.model_validate({"reference": MOTION, "ocp": {"intervals": 30}})
    plan = plan_exercise(ex)
    assert plan.dense.ankle is None and "ankle_misalignment" not in plan.report()
    assert plan.csv_text().splitlines()[0].split(",") == list(CSV_COLUMNS)


def _path_misalignment(plan_like) -> tuple[float, float]:
    """The reference's largest misalignment and its horizontal part, from the reference's
    poses alone (NumPy)."""
    ref = plan_like.problem.reference
    t = np.linspace(0.0, ref.duration, 4001)
    ankle = _numpy_ankle(ref.evaluate(t)[0], CENTRE)
    target = np.asarray(CENTRE) + np.outer(ref.height_offset(t), [0.0, 0.0, 1.0])
    d = ankle - target
    return float(np.linalg.norm(d, axis=1).max()), float(np.linalg.norm(d[:, :2], axis=1).max())


@pytest.mark.parametrize("pivot", ["platform", "ankle"])
def test_path_modes_refuse_a_path_that_needs_more(patient_file, pivot) -> None:
    free = plan_exercise(_exercise(patient_file, pivot=pivot))
    need, need_h = _path_misalignment(free)
    assert free.report()["ankle_misalignment"]["max"] == pytest.approx(need, rel=1e-6)
    with pytest.raises(InfeasiblePlan, match="ankle_misalignment_max >= ") as err:
        plan_exercise(_exercise(patient_file, pivot=pivot),
                      limits={"ankle_misalignment_max": 0.98 * need})
    assert err.value.limit == "ankle_misalignment_max"
    assert err.value.details["required"] == pytest.approx(need, rel=1e-6)
    assert err.value.details["required_pivot_ankle"] == pytest.approx(need_h, rel=1e-6)
    phrase = err.value.suggestions[0]  # "ankle_misalignment_max >= 26.04 mm"
    assert phrase.startswith("ankle_misalignment_max >= ") and phrase.endswith(" mm")
    suggested = 1e-3 * float(phrase.split()[2])
    assert need <= suggested <= need * 1.002 + 1e-5
    ok = plan_exercise(_exercise(patient_file, pivot=pivot),
                       limits={"ankle_misalignment_max": suggested})
    assert ok.verification.margins["ankle_misalignment_max"].margin >= 0


@pytest.mark.parametrize(("pivot", "transcription"), [("platform", "bspline"),
                                                      ("ankle", "bspline"),
                                                      ("ankle", "multiple_shooting_jerk")])
def test_misalignment_limit_binds_in_track(patient_file, pivot, transcription) -> None:
    free = plan_exercise(_exercise(patient_file, pivot=pivot, mode="track"))
    need = free.report()["ankle_misalignment"]["max"]
    bound = 0.75 * need
    ex = _exercise(patient_file, pivot=pivot, mode="track",
                   ocp={"intervals": 50, "transcription": transcription})
    rp = prepare(ex, limits={"ankle_misalignment_max": bound})
    d = rp.plan.dense
    ankle = _numpy_ankle(d.q, CENTRE)
    target = np.asarray(CENTRE) + np.outer(rp.plan.problem.reference.height_offset(d.progress),
                                           [0.0, 0.0, 1.0])
    worst = np.linalg.norm(ankle - target, axis=1).max()
    assert 0.995 * bound <= worst <= bound  # active within 0.5 %, never beyond
    assert rp.setpoints.margins["ankle_misalignment_max"].margin >= 0  # the stream's own
    assert rp.plan.deviation()["max_abs"][2] > 0.01  # the plan left the reference to meet it


def test_track_about_the_ankle_tracks_the_ankle_centre(patient_file) -> None:
    """With pivot: ankle the track objective measures the ankle centre's deviation: where
    the misalignment limit makes the plan leave the reference's tilt, the ankle keeps its
    height far better than about the platform centre."""
    out = {}
    for pivot in ("platform", "ankle"):
        free = plan_exercise(_exercise(patient_file, pivot=pivot, mode="track"))
        assert free.report()["ankle_misalignment"]["vertical"]["max"] < (
            1e-4 if pivot == "ankle" else 1.0)
        bound = 0.75 * free.report()["ankle_misalignment"]["horizontal"]["max"]
        plan = plan_exercise(_exercise(patient_file, pivot=pivot, mode="track"),
                             limits={"ankle_misalignment_max": bound})
        out[pivot] = plan.report()["ankle_misalignment"]["vertical"]["max"]
    assert out["ankle"] < 0.2 * out["platform"]


def test_anatomical_exercise_mirrors_for_a_left_foot(tmp_path) -> None:
    plans = {}
    for side, y in (("right", CENTRE[1]), ("left", -CENTRE[1])):  # the foot's mirror image
        path = _patient(tmp_path, side=side, axes="axes: {}", name=f"{side}.yaml", y=y)
        plans[side] = plan_exercise(_exercise(path, pivot="ankle", angles="anatomical"))
    r, left = plans["right"].dense, plans["left"].dense
    assert r.t.size == left.t.size
    assert np.abs(left.q[:, 1] + r.q[:, 1]).max() < 1e-7
    assert np.abs(left.q[:, [0, 2]] - r.q[:, [0, 2]]).max() < 1e-7
    rep = plans["left"].report()
    assert rep["foot_orientation"]["max"] > np.radians(2.0)  # the spin the plate cannot give
    assert rep["foot_orientation"]["max"] == pytest.approx(
        plans["right"].report()["foot_orientation"]["max"], abs=1e-7)


def test_stream_recheck_refuses_a_misaligned_stream(patient_file) -> None:
    rp = prepare(_exercise(patient_file))
    sp, worst = rp.setpoints, rp.plan.report()["ankle_misalignment"]["max"]
    limits = rp.plan.problem.limits.model_copy(update={"ankle_misalignment_max": 0.9 * worst})
    from prs3opt.pipeline import ankle_track

    track = ankle_track(rp.plan.problem, rp.plan.dense, rp.plan.solution.trajectory, sp.t)
    check = recheck_stream(rp.plan.problem.robot, sp.t, sp.H, sp.dH, sp.ddH,
                           load=rp.plan.problem.load, limits=limits, ankle=track)
    bad = [m for m in check.violations if m.name == "ankle_misalignment_max"]
    assert bad and bad[0].value > 0.9 * worst and bad[0].count > 0
    stream_ankle = _numpy_ankle(check.q, CENTRE)  # from the stream's forward kinematics
    own = np.linalg.norm(stream_ankle - track.targets(sp.t), axis=1)
    assert 0.9 * worst - check.margins["ankle_misalignment_max"].margin == pytest.approx(
        own.max(), rel=1e-9)
    assert bad[0].value == pytest.approx(own[bad[0].index], rel=1e-9)
    assert bad[0].count == int((own > 0.9 * worst + bad[0].tolerance).sum())


def test_report_says_it_in_mm(patient_file) -> None:
    from prs3opt.outputs import exercise_files

    rp = prepare(_exercise(patient_file, pivot="ankle"),
                 limits={"ankle_misalignment_max": 0.05})
    files = exercise_files(rp, pdf=False)
    rep = json.loads(files["report.json"])
    a = rep["ankle_misalignment"]
    assert set(a) >= {"max", "rms", "horizontal", "vertical", "limit", "pivot", "centre"}
    assert a["max"] >= a["rms"] > 0 and a["limit"] == 0.05
    page = files["report.html"].decode()
    assert "The ankle&#x27;s alignment" in page or "The ankle's alignment" in page
    assert f"{1e3 * a['max']:.1f} mm" in page and "keeps its height" in page
    assert "ankle.png" in files and files["ankle.png"][:4] == b"\x89PNG"


def test_cli_refuses_in_one_line_with_what_the_path_needs(tmp_path, capsys) -> None:
    from prs3opt.cli import main

    code = main(["plan", str(CONFIG_DIR / "exercises" / "dorsiflexion_plantarflexion.yaml"),
                 "--limit", "ankle_misalignment_max=0.02", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 3 and len(err.splitlines()) == 1
    assert err.endswith("; to plan: ankle_misalignment_max >= 26.04 mm") and "25.2 mm" in err
    assert not (tmp_path / "o").exists()
    code = main(["plan", str(CONFIG_DIR / "exercises" / "paper_eq24.yaml"), "--limit",
                 "ankle_misalignment_max=20", "--out", str(tmp_path / "o")])
    assert code == 2 and "did you mean 0.02 (20 mm)" in capsys.readouterr().err


def test_session_about_the_ankle_with_the_patients_axes(tmp_path) -> None:
    """A session's movements go about the patient's axes when the patient file has them,
    and its pivot keeps the ankle centre's height over the whole session."""
    from prs3opt.session import plan_session, session_from_dict

    patient = _patient(tmp_path, side="left", axes="axes: {}")
    items = [{"movement": "inversion_eversion", "inversion_deg": 10, "eversion_deg": 5,
              "speed_deg_s": 20, "repetitions": 1}]
    sp = plan_session(session_from_dict({"patient": patient, "pivot": "ankle",
                                         "items": items, "intervals": 30},
                                        file="s.yaml"), progress=False)
    d, rep = sp.dense, sp.summary()
    ankle = _numpy_ankle(d.q, (CENTRE[0], CENTRE[1], CENTRE[2]))
    assert np.abs(ankle - d.ankle).max() < 1e-12
    assert np.abs(ankle[:, 2] - CENTRE[2]).max() < 1e-9  # pivot: ankle, no height offset
    assert rep["ankle_misalignment"]["pivot"] == "ankle"
    assert rep["foot_orientation"]["max"] > np.radians(2.0)  # inversion about the subtalar axis
    # a left foot's inversion is alpha < 0 and the subtalar axis couples plantarflexion to it
    i = int(np.argmin(d.q[:, 1]))
    assert d.q[i, 1] < -0.1 and d.q[i, 2] > 0.01
