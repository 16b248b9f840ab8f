"""Hardware limits only tighten: from an exercise, a session, a programme, the API and the
command line a looser value (or null for a limit the robot sets) is refused with the robot's
value; tighter values apply, and where several places give one limit the strictest holds.

The robot's values are typed from configs/robot/paper.yaml; nothing here is computed by the
code under test.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from prs3opt.cli import main
from prs3opt.config import CONFIG_DIR, load_robot_config
from prs3opt.exceptions import ConfigError
from prs3opt.exercise import PlanningExercise, combine_overrides, strictest
from prs3opt.pipeline import prepare
from prs3opt.plan import build_problem, plan_exercise
from prs3opt.programme import load_programme
from prs3opt.session import load_session, plan_session, session_from_dict

#: configs/robot/paper.yaml's limits, a looser and a tighter value of each.
PAPER = {"force_min": (-250.0, -300.0, -200.0), "force_max": (250.0, 400.0, 120.0),
         "stroke_min": (0.1, 0.05, 0.12), "stroke_max": (0.35, 0.4, 0.3),
         "slider_velocity": (0.25, 1.0, 0.2), "slider_acceleration": (3.0, 10.0, 2.0),
         "slider_jerk": (60.0, 100.0, 40.0), "platform_speed": (3.0, 5.0, 1.0),
         "link_angle_max": (1.0, 1.2, 0.9), "spherical_cone": (0.8, 1.0, 0.7),
         "condition_max": (20.0, 30.0, 15.0)}
#: Keys that a session file or --limit gives with a unit (the values above are rad, rad/s).
UNIT = {"platform_speed": "_rad_s", "link_angle_max": "_rad", "spherical_cone": "_rad"}
QUICK = {"name": "quick", "robot": "paper", "mode": "shaped",
         "reference": {"type": "sequence", "parts": [
             {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.15]},
             {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
         "ocp": {"intervals": 30}}
SESSION = {"name": "s", "patient": "default", "intervals": 30, "rest_start_s": 0.2,
           "rest_end_s": 0.2, "items": [
               {"movement": "dorsiflexion_plantarflexion", "dorsiflexion_deg": 5,
                "plantarflexion_deg": 8, "speed_deg_s": 20, "repetitions": 1}]}


def _robot_says(key: str) -> str:
    """The message's account of the robot's limit: key, value, the robot file's key path."""
    return (rf"robot's hardware limit {key} = {PAPER[key][0]:g}\b.*"
            rf"paper\.yaml: limits\.{key}\)")


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _session_key(key: str) -> str:
    return key + UNIT.get(key, "")


# ---------------------------------------------------------------------- loosening refused
@pytest.mark.parametrize("key", sorted(PAPER))
@pytest.mark.parametrize("how", ["looser", "null"])
def test_an_exercise_file_may_not_loosen(tmp_path: Path, key: str, how: str) -> None:
    from prs3opt.exercise import load_exercise

    value = PAPER[key][1] if how == "looser" else None
    path = _write(tmp_path / "ex.yaml", {**QUICK, "limits": {key: value}})
    word = "loosen" if how == "looser" else "drop"
    with pytest.raises(ConfigError, match=rf"ex\.yaml: limits\.{key}: .* would {word} the "
                       + _robot_says(key)):
        load_exercise(path)


@pytest.mark.parametrize("key", sorted(PAPER))
def test_the_api_may_not_loosen(key: str) -> None:
    ex = PlanningExercise.model_validate(QUICK)
    pattern = rf"limits argument: {key}: .* would loosen the " + _robot_says(key)
    for fn in (plan_exercise, prepare, build_problem):
        with pytest.raises(ConfigError, match=pattern):
            fn(ex, limits={key: PAPER[key][1]})
    with pytest.raises(ConfigError, match=rf"{key}: null would drop"):
        plan_exercise(ex, limits={key: None})
    # an exercise built in memory is held to the robot's limits too
    loose = PlanningExercise.model_validate({**QUICK, "limits": {key: PAPER[key][1]}})
    with pytest.raises(ConfigError, match=rf"<memory>: limits\.{key}: .*" + _robot_says(key)):
        plan_exercise(loose)


@pytest.mark.parametrize("key", sorted(PAPER))
def test_a_session_file_may_not_loosen(tmp_path: Path, key: str) -> None:
    path = _write(tmp_path / "s.yaml", {**SESSION, "limits": {
        _session_key(key): PAPER[key][1]}})
    with pytest.raises(ConfigError, match=rf"s\.yaml: limits\.{_session_key(key)}: .* would"
                       r" loosen the " + _robot_says(key)):
        load_session(path)


def test_a_session_gives_angular_limits_in_its_own_unit(tmp_path: Path) -> None:
    path = _write(tmp_path / "s.yaml", {**SESSION, "limits": {"platform_speed_deg_s": 200}})
    # 3 rad/s = 171.887 deg/s (configs/robot/paper.yaml)
    with pytest.raises(ConfigError, match=r"platform_speed_deg_s: 200 deg/s would loosen .*"
                       r" = 3 rad/s = 171\.887 deg/s"):
        load_session(path)
    ok = _write(tmp_path / "ok.yaml", {**SESSION, "limits": {"platform_speed_deg_s": 90}})
    assert load_session(ok).limits.platform_speed == pytest.approx(math.radians(90), rel=1e-15)


@pytest.mark.parametrize("key", sorted(PAPER))
def test_a_programme_may_not_loosen(tmp_path: Path, key: str) -> None:
    _write(tmp_path / "tiny.yaml", SESSION)
    path = _write(tmp_path / "p.yaml", {"session": str(tmp_path / "tiny.yaml"), "weeks": 1,
                                        "limits": {_session_key(key): PAPER[key][1]}})
    with pytest.raises(ConfigError, match=rf"p\.yaml: limits\.{_session_key(key)}: .* would"
                       r" loosen the " + _robot_says(key)):
        load_programme(path)


@pytest.mark.parametrize("key", sorted(PAPER))
def test_the_command_line_may_not_loosen(tmp_path: Path, key: str, capsys) -> None:
    ex = _write(tmp_path / "ex.yaml", QUICK)
    for cmd, target in (("plan", str(ex)), ("session", str(CONFIG_DIR / "sessions"
                                                           / "default.yaml"))):
        code = main([cmd, target, "--out", str(tmp_path / "out"), "--limit",
                     f"{_session_key(key)}={PAPER[key][1]}"])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1
        assert f"--limit {_session_key(key)}" in err and "would loosen" in err
        assert f"limits.{key} = " not in err and f"limit {key} = {PAPER[key][0]:g}" in err
    assert not (tmp_path / "out").exists()


def test_the_patients_range_is_not_a_robot_limit() -> None:
    ex = PlanningExercise.model_validate(QUICK)
    with pytest.raises(ConfigError, match="range_of_motion_beta_max: unknown key"):
        plan_exercise(ex, limits={"range_of_motion_beta_max": 1.0})
    with pytest.raises(ConfigError, match="beyond the patient's working limit of 40 deg"):
        # default patient: plantarflexion 50 deg x 0.8
        plan_session(session_from_dict({**SESSION, "items": [
            {**SESSION["items"][0], "plantarflexion_deg": 45}]}), progress=False)


# ---------------------------------------------------------------------- tightening applies
@pytest.mark.parametrize("key", sorted(PAPER))
def test_a_tighter_value_is_the_value_in_force(key: str) -> None:
    robot = load_robot_config("paper")
    tight = PAPER[key][2]
    ex = PlanningExercise.model_validate({**QUICK, "limits": {key: tight}})
    lim = ex.limits_for(robot.limits, robot_file=robot.source)
    assert getattr(lim, key) == tight
    for other in PAPER:  # the others stay the robot's
        if other != key:
            assert getattr(lim, other) == PAPER[other][0]


def test_a_robot_file_may_leave_a_limit_out(tmp_path: Path) -> None:
    data = yaml.safe_load((CONFIG_DIR / "robot" / "paper.yaml").read_text())
    del data["limits"]["slider_jerk"]
    robot = load_robot_config(_write(tmp_path / "r.yaml", data))
    assert robot.limits.slider_jerk is None
    for value in (None, 500.0):  # a limit the hardware has not: anything goes
        ex = PlanningExercise.model_validate({**QUICK, "limits": {"slider_jerk": value}})
        assert ex.limits_for(robot.limits).slider_jerk == value


def test_the_strictest_of_several_holds() -> None:
    # upper bounds: the lower value; lower bounds: the higher; per slider, slider by slider
    assert strictest("force_max", 100.0, 150.0) == 100.0
    assert strictest("force_min", -100.0, -50.0) == -50.0
    assert strictest("stroke_min", 0.12, 0.11) == 0.12
    assert strictest("force_max", (100.0, 200.0, 150.0), 120.0) == (100.0, 120.0, 120.0)
    assert strictest("slider_jerk", None, 40.0) == 40.0
    assert combine_overrides({"force_max": 100.0, "slider_jerk": 50.0},
                             {"force_max": 150.0}, {"slider_jerk": 45.0}) == {
        "force_max": 100.0, "slider_jerk": 45.0}
    robot = load_robot_config("paper")
    ex = PlanningExercise.model_validate({**QUICK, "limits": {"force_max": 100.0}})
    for api, want in ((150.0, 100.0), (80.0, 80.0)):
        problem, _ = build_problem(ex, limits={"force_max": api})
        assert problem.limits.force_max == want
    assert robot.limits.force_max == 250.0


def test_a_tightened_plan_meets_its_limits_on_the_dense_grid(tmp_path: Path) -> None:
    ex = PlanningExercise.model_validate({**QUICK, "patient": "default"})
    free = plan_exercise(ex)
    w = float(0.8 * np.degrees(np.linalg.norm(free.dense.omega, axis=1).max()))  # deg/s
    out = tmp_path / "out"
    path = _write(tmp_path / "ex.yaml", {**QUICK, "patient": "default"})
    assert main(["plan", str(path), "--out", str(out), "--limit", "force_max=200",
                 "--limit", f"platform_speed_deg_s={w}"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["limits"]["force_max"] == 200.0
    assert report["limits"]["platform_speed"] == pytest.approx(math.radians(w), rel=1e-12)
    table = np.loadtxt(out / "plan.csv", delimiter=",", skiprows=1)
    header = (out / "plan.csv").read_text().splitlines()[0].split(",")
    peak = table[:, header.index("omega")].max()  # |omega| on the 1 kHz grid, rad/s
    assert peak <= math.radians(w) + report["margins"]["platform_speed"]["tolerance"]
    assert peak > 0.98 * math.radians(w)  # it binds: the limit written is the limit in force


def test_a_tightened_session_plans(tmp_path: Path) -> None:
    path = _write(tmp_path / "s.yaml", {**SESSION, "limits": {"platform_speed_deg_s": 15}})
    sp = plan_session(load_session(path), progress=False)
    bound = math.radians(15)
    assert sp.problem.limits.platform_speed == pytest.approx(bound, rel=1e-15)
    speed = np.linalg.norm(sp.dense.omega, axis=1).max()
    assert speed <= bound + sp.verification.margins["platform_speed"].tolerance
    assert speed > 0.98 * bound  # the item asks for 20 deg/s: the limit binds
