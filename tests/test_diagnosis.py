"""Diagnoses that say what would work: every suggestion is planned, and a value 2 % on the
wrong side of it is not.

For each kind of infeasibility (force, speed, range of motion, stroke, workspace) the test
reads the suggestion phrase of the error, converts it back to SI by hand (the units a user
writes: N, mm, deg, deg/s, %), plans the exercise with it (the plan passes the independent
dense check of prs3opt.verify) and plans it again 2 % on the wrong side, which must fail.
Where a closed form exists the requirement is checked against it (the working range of
motion: 0.8 x 15 deg of eversion for the default patient).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from prs3opt.exceptions import InfeasiblePlan
from prs3opt.exercise import PlanningExercise
from prs3opt.model.robot import load_robot
from prs3opt.ocp.feasibility import phrase, pose_words
from prs3opt.plan import plan_exercise
from prs3opt.session import plan_session, scale_reference, session_from_dict

#: The unit a suggestion is written in -> its SI factor (typed here, not taken from prs3opt).
TO_SI = {"N": 1.0, "mm": 1e-3, "mm/s": 1e-3, "mm/s^2": 1e-3, "mm/s^3": 1e-3,
         "deg": math.pi / 180, "deg/s": math.pi / 180,
         "%": 0.01, "": 1.0}
PHRASE = re.compile(r"^(?P<name>\S+) (?P<op>>=|<=) (?P<value>-?\d+(\.\d+)?)(?: (?P<unit>\S+))?$")


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


def ramp_hold_ramp(alpha: float, beta: float, ramp: float = 1.0) -> dict:
    return {"type": "sequence", "parts": [
        {"type": "ramp", "duration": ramp, "to": [0.0, alpha, beta]},
        {"type": "hold", "duration": 0.5},
        {"type": "ramp", "duration": ramp, "to": [0.0, 0.0, 0.0]}]}


def exercise(reference: dict, limits: dict | None = None, patient: str | None = "default",
             intervals: int = 30, mode: str = "shaped", **more) -> PlanningExercise:
    return PlanningExercise.model_validate({
        "robot": "paper", "patient": patient, "mode": mode, "reference": reference,
        "limits": limits or {}, "ocp": {"intervals": intervals, **more.pop("ocp", {})},
        **more})


def parse(text: str) -> tuple[str, str, float]:
    """(name, op, value in SI) of a suggestion phrase."""
    m = PHRASE.match(text)
    assert m, f"not a suggestion phrase: {text!r}"
    return m["name"], m["op"], float(m["value"]) * TO_SI[m["unit"] or ""]


def refused(ex: PlanningExercise, robot, limit: str) -> InfeasiblePlan:
    with pytest.raises(InfeasiblePlan) as err:
        plan_exercise(ex, robot=robot)
    assert err.value.limit.startswith(limit), str(err.value)
    return err.value


def wrong_side(op: str, value: float) -> float:
    """2 % on the side that does not plan: below a ``>=``, above a ``<=`` (for a positive
    value)."""
    return value * (0.98 if op == ">=" else 1.02)


def assert_one_line_with(err: InfeasiblePlan, suggestion: str) -> None:
    text = str(err)
    assert "\n" not in text and f"to plan: {suggestion}" in text


# ---------------------------------------------------------------------- the phrases
def test_phrases_round_in_the_safe_direction() -> None:
    assert phrase("force_max", ">=", 52.31, "N") == "force_max >= 52.4 N"
    assert phrase("force_min", "<=", -40.31, "N") == "force_min <= -40.4 N"
    assert phrase("stroke_min", "<=", 0.0998567, "m") == "stroke_min <= 99.85 mm"
    assert phrase("platform_speed", ">=", math.radians(5.561), "rad/s") == \
        "platform_speed >= 5.57 deg/s"
    assert phrase("amplitude", "<=", 0.83777, "%") == "amplitude <= 83.7 %"
    assert parse("stroke_min <= 99.85 mm") == ("stroke_min", "<=", pytest.approx(0.09985))


def test_poses_are_in_anatomical_words_by_side() -> None:
    assert pose_words([0.0, 0.1, 0.2], "right") == \
        "11.46 deg plantarflexion, 5.73 deg inversion (right foot)"
    assert pose_words([0.0, 0.1, -0.2], "left") == \
        "11.46 deg dorsiflexion, 5.73 deg eversion (left foot)"
    assert pose_words([0.005, 0.0, 0.0]) == "neutral, height +5.0 mm (right foot)"


# ---------------------------------------------------------------------- force
def test_force_suggestion_plans_and_two_percent_less_does_not(robot) -> None:
    ref = ramp_hold_ramp(0.1, 0.3)
    err = refused(exercise(ref, {"force_max": 33.0}), robot, "force_max")
    assert len(err.suggestions) == 1
    name, op, value = parse(err.suggestions[0])
    assert (name, op) == ("force_max", ">=")
    assert err.required > 33.0 and value >= err.required
    assert_one_line_with(err, err.suggestions[0])
    # the whole reference's peak, not the first crossing: at the held end pose
    assert err.details["time"] == pytest.approx(1.0, abs=0.51)
    plan = plan_exercise(exercise(ref, {"force_max": value}), robot=robot)
    peak = max(m.value for k, m in plan.verification.margins.items()
               if k.startswith("force_max"))
    # the dense check's own forces: the plan holds the end pose, where the need peaks
    assert err.required * (1 - 1e-4) <= peak <= value * (1 + 1e-9)
    refused(exercise(ref, {"force_max": wrong_side(op, value)}), robot, "force_max")


# ---------------------------------------------------------------------- speed
def test_speed_suggestion_plans_and_two_percent_less_does_not(robot) -> None:
    ref = ramp_hold_ramp(0.0, 0.3)
    err = refused(exercise(ref, intervals=200, speed_limit=0.09), robot, "platform_speed")
    name, op, value = parse(err.suggestions[0])
    assert (name, op) == ("speed_limit", ">=")  # the exercise's key: it is the bound in force
    assert err.required > 0.09 and value >= err.required
    plan = plan_exercise(exercise(ref, intervals=200, speed_limit=value), robot=robot)
    assert plan.duration <= 3.0 * 2.5 * (1 + 1e-6)
    refused(exercise(ref, intervals=200, speed_limit=wrong_side(op, value)), robot,
            "platform_speed")


@pytest.mark.parametrize("intervals", [20, 30])
def test_speed_suggestion_plans_on_a_coarse_grid(robot, intervals) -> None:
    # the continuous requirement is a lower bound (2 % below it fails the diagnosis); the
    # NLP's spline of 20 or 30 intervals needs 21 % or 11 % more, and the suggestion's grid
    # allowance covers it (so the suggestion plans, a little above what is needed)
    ref = ramp_hold_ramp(0.0, 0.3)
    err = refused(exercise(ref, intervals=intervals, speed_limit=0.09), robot,
                  "platform_speed")
    name, op, value = parse(err.suggestions[0])
    assert (name, op) == ("speed_limit", ">=")
    assert {20: 1.2, 30: 1.1}[intervals] < value / err.required < 1.35
    plan_exercise(exercise(ref, intervals=intervals, speed_limit=value), robot=robot)
    refused(exercise(ref, intervals=intervals, speed_limit=0.98 * err.required), robot,
            "platform_speed")


def test_speed_beyond_the_robot_asks_for_a_longer_exercise(tmp_path) -> None:
    # the robot file's platform speed cannot be raised: lengthen the exercise (max_stretch)
    slow = load_robot(_robot_file(tmp_path, "platform_speed: 3.0 ", "platform_speed: 0.09"))
    ref = ramp_hold_ramp(0.0, 0.3)
    err = refused(exercise(ref, intervals=200), slow, "platform_speed")
    assert "beyond the robot file's limit: the exercise must be slower or longer" in str(err)
    name, op, value = parse(err.suggestions[0])
    assert (name, op) == ("max_stretch", ">=") and value > 3.0
    plan = plan_exercise(exercise(ref, intervals=200, ocp={"max_stretch": value}), robot=slow)
    assert 3.0 * 2.5 < plan.duration <= value * 2.5 * (1 + 1e-6)
    refused(exercise(ref, intervals=200, ocp={"max_stretch": wrong_side(op, value)}), slow,
            "platform_speed")


# ---------------------------------------------------------------------- range of motion
def test_range_suggests_the_amplitude_that_fits(robot) -> None:
    # eversion (alpha < 0, right foot) to 0.25 rad against 0.8 x 15 deg = 12 deg
    ref = ramp_hold_ramp(-0.25, 0.0)
    err = refused(exercise(ref), robot, "range_of_motion_alpha_min")
    assert err.required == pytest.approx(-0.25)
    assert err.details["bound"] == pytest.approx(-0.8 * math.radians(15))
    assert "deg of eversion" in str(err) and "working limit of 12.00 deg" in str(err)
    name, op, value = parse(err.suggestions[0])
    assert (name, op) == ("amplitude", "<=")
    fits = 0.8 * math.radians(15) / 0.25
    assert fits - 2.5e-3 <= value <= fits  # the margin (0.1 %), then down to 0.1 %
    plan_exercise(exercise(scale_reference(_spec(ref), value, (0.0, 0.0, 0.0))), robot=robot)
    refused(exercise(scale_reference(_spec(ref), wrong_side(op, value), (0.0, 0.0, 0.0))),
            robot, "range_of_motion")


def _spec(ref: dict):
    return PlanningExercise.model_validate({"reference": ref}).reference


# ---------------------------------------------------------------------- stroke
def test_stroke_suggestion_plans_and_two_percent_higher_does_not(robot) -> None:
    ref = ramp_hold_ramp(0.0, 0.5)
    err = refused(exercise(ref, {"stroke_min": 0.15}), robot, "stroke_min")
    name, op, value = parse(err.suggestions[0])
    assert (name, op) == ("stroke_min", "<=") and value <= err.required < 0.15
    plan = plan_exercise(exercise(ref, {"stroke_min": value}), robot=robot)
    lowest = plan.verification.margins["stroke_min"]
    assert lowest.margin >= 0
    assert lowest.value == pytest.approx(err.required, abs=1e-6)  # the held pose, densely
    refused(exercise(ref, {"stroke_min": wrong_side(op, value)}), robot, "stroke_min")


# ---------------------------------------------------------------------- workspace
def test_workspace_limit_suggestion_plans_and_two_percent_less_does_not(robot) -> None:
    ref = ramp_hold_ramp(0.2, 0.3)
    err = refused(exercise(ref, {"spherical_cone": 0.5}), robot, "spherical_cone")
    name, op, value = parse(err.suggestions[0])
    assert (name, op) == ("spherical_cone", ">=") and value >= err.required > 0.5
    plan = plan_exercise(exercise(ref, {"spherical_cone": value}), robot=robot)
    cone = plan.verification.margins["spherical_cone"]
    assert cone.value == pytest.approx(err.required, abs=1e-6) and cone.margin >= 0
    refused(exercise(ref, {"spherical_cone": wrong_side(op, value)}), robot, "spherical_cone")


def test_beyond_the_hardware_the_exercise_must_change(robot) -> None:
    # far plantarflexion: the robot file's own workspace limits cannot be loosened
    ref = ramp_hold_ramp(0.0, 1.0)
    err = refused(exercise(ref, patient=None), robot, "")
    assert "the exercise must change" in str(err)
    assert [s.split()[0] for s in err.suggestions] == ["amplitude"]
    name, op, value = parse(err.suggestions[0])
    plan_exercise(exercise(scale_reference(_spec(ref), value, (0.0, 0.0, 0.0)), patient=None),
                  robot=robot)
    refused(exercise(scale_reference(_spec(ref), wrong_side(op, value), (0.0, 0.0, 0.0)),
                     patient=None), robot, "")


# ---------------------------------------------------------------------- track: rest to rest
def _ruckig_duration(d: float, v: float, a: float, j: float) -> float:
    """The least rest-to-rest duration over d, by Ruckig (an independent library)."""
    from ruckig import InputParameter, Ruckig, Trajectory

    inp = InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [d]
    inp.current_velocity = inp.current_acceleration = [0.0]
    inp.target_velocity = inp.target_acceleration = [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    traj = Trajectory(1)
    Ruckig(1).calculate(inp, traj)
    return traj.duration


def test_rest_to_rest_time_is_ruckigs_least_duration() -> None:
    from itertools import product

    from prs3opt.ocp.feasibility import rest_to_rest_time

    for d, v, a, j in product([1e-3, 0.05, 0.2], [0.05, 0.25, 10.0], [0.1, 3.0, 100.0],
                              [1.0, 60.0, 1e4]):
        assert rest_to_rest_time(d, v, a, j) == pytest.approx(_ruckig_duration(d, v, a, j),
                                                              rel=1e-9)
    assert rest_to_rest_time(0.1, acceleration=0.4) == pytest.approx(1.0)  # 2 sqrt(d / a)
    assert rest_to_rest_time(0.1, jerk=3.2) == pytest.approx(1.0)  # (32 d / j)^(1/3)
    assert rest_to_rest_time(0.0, 0.1, 0.1, 0.1) == 0.0


RAMP = {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.3]}


@pytest.mark.parametrize("key, low", [("slider_acceleration", 0.1), ("slider_jerk", 0.5)])
def test_track_rest_to_rest_requirement_is_named_before_the_solve(robot, key, low) -> None:
    # track keeps the reference's 1 s: every slider must go from rest to rest over its
    # distance in it; the requirement is exact (Ruckig's least duration at it is 1 s), 2 %
    # less is refused before the solve, and the suggestion (with the grid's allowance) plans
    ex = exercise(RAMP, {key: low}, mode="track")
    err = refused(ex, robot, key)
    assert err.limit == key and "in track mode the timing is the reference's" in str(err)
    name, op, value = parse(err.suggestions[0])
    assert (name, op) == (key, ">=") and err.suggestions[0].endswith(
        "mm/s^2" if key == "slider_acceleration" else "mm/s^3")
    assert "\n" not in str(err) and "mode: shaped" in str(err)
    d = err.details["distance"]
    limits = {"v": 0.25, "a": 3.0, "j": 60.0}  # the paper robot's (configs/robot/paper.yaml)
    limits["a" if key == "slider_acceleration" else "j"] = err.required
    assert _ruckig_duration(d, limits["v"], limits["a"], limits["j"]) == pytest.approx(
        1.0, rel=1e-7)
    assert 0.04 < d < 0.06 and err.details["slider"] in (1, 2, 3)
    refused(exercise(RAMP, {key: 0.98 * err.required}, mode="track"), robot, key)
    plan = plan_exercise(exercise(RAMP, {key: value}, mode="track"), robot=robot)
    assert plan.duration == pytest.approx(1.0)
    # shaped (the alternative named): the time is free, and the low limit plans
    assert plan_exercise(exercise(RAMP, {key: low}), robot=robot).duration > 1.0


def test_track_beyond_the_robots_acceleration_asks_for_a_smaller_amplitude(tmp_path) -> None:
    # the robot file's slider acceleration cannot be raised: a smaller movement, or shaped
    slow = load_robot(_robot_file(tmp_path, "slider_acceleration: 3.0 ",
                                  "slider_acceleration: 0.1 "))
    err = refused(exercise(RAMP, mode="track"), slow, "slider_acceleration")
    assert "beyond the robot file's limit" in str(err) and "mode: shaped" in str(err)
    name, op, value = parse(err.suggestions[0])
    assert (name, op) == ("amplitude", "<=") and 0.3 < value < 0.5

    def ramp(scale: float) -> dict:
        return {**RAMP, "to": [0.0, 0.0, 0.3 * scale]}

    plan_exercise(exercise(ramp(value), mode="track"), robot=slow)
    refused(exercise(ramp(1.25 * value), mode="track"), slow, "slider_acceleration")


def test_track_motion_back_to_its_start_needs_nothing_of_the_sliders(robot) -> None:
    # a plan that returns to its start pose can always meet the slider limits (it may
    # deviate from the reference): no rest-to-rest requirement
    from prs3opt.ocp.feasibility import diagnose
    from prs3opt.plan import build_problem

    ex = exercise(ramp_hold_ramp(0.0, 0.3), {"slider_acceleration": 0.01}, mode="track")
    assert diagnose(build_problem(ex, robot=robot)[0]) == []


# ---------------------------------------------------------------------- sessions
def _left_patient(tmp_path: Path) -> str:
    text = (Path(__file__).parents[1] / "configs" / "patients" / "default.yaml").read_text()
    path = tmp_path / "left.yaml"
    path.write_text(text.replace("side: right", "side: left"))
    return str(path)


def _robot_file(tmp_path: Path, old: str, new: str) -> str:
    """The paper robot's file with one limit of its own changed."""
    text = (Path(__file__).parents[1] / "configs" / "robot" / "paper.yaml").read_text()
    assert old in text
    path = tmp_path / "robot.yaml"
    path.write_text(text.replace(old, new))
    return str(path)


def _tight_robot(tmp_path: Path) -> str:
    return _robot_file(tmp_path, "spherical_cone: 0.8 ", "spherical_cone: 0.45")


def _session(tmp_path: Path, inversion: float, eversion: float) -> dict:
    return {"name": "left", "robot": _tight_robot(tmp_path), "patient": _left_patient(tmp_path),
            "warmup_percent": [50], "rest_start_s": 0.5, "rest_end_s": 0.5, "intervals": 30,
            "items": [{"movement": "inversion_eversion", "inversion_deg": inversion,
                       "eversion_deg": eversion, "speed_deg_s": 20, "hold_s": 0.2,
                       "repetitions": 3}]}


def test_session_names_item_repetitions_and_degrees_for_a_left_foot(tmp_path) -> None:
    # the warm-up at 50 % fits the tightened ball joints, the full range does not
    cfg = session_from_dict(_session(tmp_path, 4.0, 2.0), file="s.yaml")
    with pytest.raises(InfeasiblePlan) as err:
        plan_session(cfg, progress=False)
    text = str(err.value)
    assert re.search(r"s.yaml: items\[0\] \(inversion / eversion, repetitions 2 and 3 of 3,"
                     r" amplitude 100 %\): spherical_cone", text), text
    assert "(left foot)" in text and " deg inversion" in text
    assert err.value.details["item"] == 0 and err.value.details["repetitions"] == [2, 3]
    found = dict(parse(s)[0::2] for s in err.value.suggestions)
    assert set(found) == {"items[0].inversion", "items[0].eversion"}
    inv, ev = (math.degrees(found[f"items[0].{k}"]) for k in ("inversion", "eversion"))
    assert 2.0 < inv < 4.0 and 1.0 < ev < 2.0 and inv / 4.0 == pytest.approx(ev / 2.0, abs=3e-3)
    plan_session(session_from_dict(_session(tmp_path, inv, ev), file="s.yaml"), progress=False)
    with pytest.raises(InfeasiblePlan, match="spherical_cone"):
        plan_session(session_from_dict(_session(tmp_path, 1.02 * inv, 1.02 * ev),
                                       file="s.yaml"), progress=False)


def test_a_session_item_error_keeps_its_cause_and_the_cli_one_line(tmp_path, capsys) -> None:
    import yaml

    from prs3opt.cli import main

    cfg = session_from_dict(_session(tmp_path, 4.0, 2.0), file="s.yaml")
    with pytest.raises(InfeasiblePlan) as err:
        plan_session(cfg, progress=False)
    cause = err.value.__cause__
    # the repetition's own diagnosis, before the session's words were added
    assert isinstance(cause, InfeasiblePlan) and cause.limit == "spherical_cone"
    assert not str(cause).startswith("s.yaml") and str(err.value).startswith("s.yaml")
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(_session(tmp_path, 4.0, 2.0)))
    assert main(["session", str(path), "--out", str(tmp_path / "out")]) == 3
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "spherical_cone" in lines[0] and "Traceback" not in lines[0]
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------- IPOPT
def test_an_ipopt_failure_names_the_active_limits(robot) -> None:
    # 2 % above the speed requirement on a coarse grid: the diagnosis passes, IPOPT does not
    ref = ramp_hold_ramp(0.0, 0.3)
    ex = exercise(ref, intervals=30, speed_limit=0.1, ocp={"max_iter": 150})
    with pytest.raises(InfeasiblePlan, match="limits active at its last iterate: .*platform_speed"
                       ) as err:
        plan_exercise(ex, robot=robot)
    assert err.value.limit == "solver" and "platform_speed" in err.value.details["active"]


def test_session_exercise_item_gets_an_amplitude_in_percent(tmp_path) -> None:
    # an engineer's exercise item in dorsiflexion (beta < 0) beyond 0.8 x 20 deg = 16 deg
    body = {"type": "sequence", "parts": [
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, -0.3]},
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]}

    def session(scale: float) -> dict:
        ref = PlanningExercise.model_validate({"reference": body}).reference
        item = {"name": "dip", "robot": "paper", "mode": "shaped",
                "reference": scale_reference(ref, scale, (0.0, 0.0, 0.0)).model_dump()}
        return {"name": "left", "patient": _left_patient(tmp_path), "rest_start_s": 0.5,
                "rest_end_s": 0.5, "intervals": 30, "items": [{"exercise": item}]}

    with pytest.raises(InfeasiblePlan) as err:
        plan_session(session_from_dict(session(1.0), file="s.yaml"), progress=False)
    text = str(err.value)
    assert text.startswith("s.yaml: items[0] (dip, repetition 1 of 1, amplitude 100 %):"
                           " range_of_motion_beta_min: the exercise reaches 17.19 deg of"
                           " dorsiflexion"), text
    assert "(left foot)" in text and "working limit of 16.00 deg in dorsiflexion" in text
    name, op, value = parse(err.value.suggestions[0])
    assert (name, op) == ("items[0].amplitude", "<=")
    assert value == pytest.approx(0.8 * math.radians(20) / 0.3, abs=2.5e-3)
    plan_session(session_from_dict(session(value), file="s.yaml"), progress=False)
    with pytest.raises(InfeasiblePlan, match="range_of_motion_beta_min"):
        plan_session(session_from_dict(session(1.02 * value), file="s.yaml"), progress=False)


#: Session movements too fast for the session's speed limit (deg, deg/s), at 40 deg/s.
FAST = {"inversion_eversion": ({"inversion_deg": 8, "eversion_deg": 8}, 3),
        "dorsiflexion_plantarflexion": ({"dorsiflexion_deg": 8, "plantarflexion_deg": 12}, 5)}


@pytest.mark.slow  # 15 to 45 s each: the error's search plans 6 to 8 times, then two plans
@pytest.mark.parametrize("movement, intervals", [
    ("inversion_eversion", 20), ("inversion_eversion", 30),
    ("dorsiflexion_plantarflexion", 20), ("dorsiflexion_plantarflexion", 30)])
def test_session_movement_too_fast_gets_the_speed_that_plans(movement, intervals) -> None:
    # the continuous speed check's largest speed is 12 % to 21 % too fast for the OCP's grid
    # at 30 and 20 intervals: the speed suggested is one that planned on the grid, and 2 %
    # faster does not plan
    ranges, limit = FAST[movement]

    def session(speed: float) -> dict:
        return {"name": "fast", "patient": "default", "rest_start_s": 0.5, "rest_end_s": 0.5,
                "speed_limit_deg_s": limit, "intervals": intervals,
                "items": [{"movement": movement, **ranges, "speed_deg_s": speed,
                           "hold_s": 0.2}]}

    with pytest.raises(InfeasiblePlan) as err:
        plan_session(session_from_dict(session(40.0), file="s.yaml"), progress=False)
    assert err.value.limit == "platform_speed"
    assert err.value.suggestions[0].startswith("speed_limit >= ")
    found = [a for a in err.value.details["alternatives"] if a.startswith("items[0].speed")]
    assert found and f"(or: {found[0]})" in str(err.value)
    name, op, value = parse(found[0])
    assert op == "<=" and math.radians(limit) < value < math.radians(40)
    fast = math.degrees(value)
    plan_session(session_from_dict(session(fast), file="s.yaml"), progress=False)
    with pytest.raises(InfeasiblePlan, match="platform_speed"):
        plan_session(session_from_dict(session(1.02 * fast), file="s.yaml"), progress=False)


@pytest.mark.slow  # 25 to 45 s: the search plans 6 to 8 times, then two plans
def test_session_movement_too_fast_for_the_grid_gets_the_speed_that_plans() -> None:
    # 15 deg/s passes the continuous speck check (up to 16.09 deg/s) but not the OCP's grid
    # of 30 intervals: IPOPT fails at the speed limit, and the line ends with the speed
    # that planned
    ranges, limit = FAST["inversion_eversion"]

    def session(speed: float) -> dict:
        return {"name": "fast", "patient": "default", "rest_start_s": 0.5, "rest_end_s": 0.5,
                "speed_limit_deg_s": limit, "intervals": 30,
                "items": [{"movement": "inversion_eversion", **ranges, "speed_deg_s": speed,
                           "hold_s": 0.2}]}

    with pytest.raises(InfeasiblePlan) as err:
        plan_session(session_from_dict(session(15.0), file="s.yaml"), progress=False)
    assert err.value.limit == "solver" and "platform_speed" in err.value.details["active"]
    (found,) = err.value.suggestions
    assert str(err.value).endswith(f"; to plan: {found}") and "\n" not in str(err.value)
    name, op, value = parse(found)
    assert (name, op) == ("items[0].speed", "<=") and math.radians(13) < value < \
        math.radians(15)
    fast = math.degrees(value)
    plan_session(session_from_dict(session(fast), file="s.yaml"), progress=False)
    with pytest.raises(InfeasiblePlan, match="platform_speed"):
        plan_session(session_from_dict(session(1.02 * fast), file="s.yaml"), progress=False)


def test_a_programme_names_the_session_and_keeps_the_diagnosis(monkeypatch) -> None:
    import prs3opt.session
    from prs3opt.programme import plan_programme

    def fails(config, **_):
        raise InfeasiblePlan("s.yaml: items[0] (...): force_max: ...; to plan: force_max >="
                             " 40.0 N", limit="force_max", required=39.9,
                             suggestions=["force_max >= 40.0 N"], details={"item": 0})

    monkeypatch.setattr(prs3opt.session, "plan_session", fails)
    with pytest.raises(InfeasiblePlan) as err:
        plan_programme("three_weeks", which=[4], progress=False)
    assert re.match(r"\S*three_weeks.yaml: session 5 \(week 2, session 2\): s.yaml: items\[0\]",
                    str(err.value)), str(err.value)
    assert (err.value.limit, err.value.required, err.value.suggestions) == (
        "force_max", 39.9, ["force_max >= 40.0 N"])
    assert err.value.details == {"item": 0, "session": 4}


def test_a_path_at_the_bound_itself_is_not_refused(robot) -> None:
    # the working limit as written (0.8 x 15 deg of eversion), reached to floating-point
    # rounding: the diagnosis judges as the dense check does (prs3opt.limits' tolerance)
    from prs3opt.ocp.feasibility import diagnose
    from prs3opt.plan import build_problem

    at = -0.8 * math.radians(15)
    problem = build_problem(exercise(ramp_hold_ramp(at, 0.0)), robot=robot)[0]
    assert diagnose(problem) == []
    beyond = build_problem(exercise(ramp_hold_ramp(at * (1 + 1e-6), 0.0)), robot=robot)[0]
    assert [r.limit for r in diagnose(beyond)] == ["range_of_motion_alpha_min"]
