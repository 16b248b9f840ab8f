"""Config loading and validation: bad files give one ConfigError naming file and key path."""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path

import pytest
import yaml

from prs3opt.config import (
    CONFIG_DIR,
    load_exercise_config,
    load_patient_config,
    load_robot_config,
)
from prs3opt.exceptions import ConfigError

ROBOT = yaml.safe_load((CONFIG_DIR / "robot" / "paper.yaml").read_text())
PATIENT = {
    "name": "test",
    "payload": {"mass": 1.5, "centroid": [0.04, 0.0, 0.05], "inertia": [0.0012, 0.0065, 0.006]},
    "wrench": {"force": ["3*sin(t)", 0, -20], "moment": [0.5, 0, "cos(2*t)"],
               "point": [0.05, 0, 0.02], "frame": "platform"},
}
EXERCISE = {
    "robot": "paper",
    "motion": {"duration": 4.0, "samples": 401, "z": "0", "alpha": "0.2*sin(pi*t)",
               "beta": "0.2*cos(pi*t)"},
}
DROP = object()  # marker: delete the key


def _mutated(base: dict, changes: dict) -> dict:
    """A deep copy of base with dotted keys set (or dropped with DROP)."""
    data = copy.deepcopy(base)
    for dotted, value in changes.items():
        *parents, last = dotted.split(".")
        node = data
        for key in parents:
            node = node.setdefault(key, {})
        if value is DROP:
            del node[last]
        else:
            node[last] = value
    return data


def _write(path: Path, data) -> Path:
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


def _expect(path: Path, key: str | None, *also: str) -> str:
    """Pattern: the file name, then (if given) the key path, then each further text in order."""
    pattern = re.escape(str(path)) + ".*"
    if key is not None:
        pattern += re.escape(key) + r"(?!\w)"  # the whole key, not a longer name
    return pattern + "".join(".*" + re.escape(a) for a in also)


# (id, robot changes, key path in the message, further texts: value and what is allowed)
BAD_ROBOTS = [
    ("unknown-top-key", {"colour": "red"}, "colour", "unknown key"),
    ("unknown-geometry-key", {"geometry.diameter": 0.3}, "geometry.diameter", "unknown key"),
    ("unknown-limit-key", {"limits.speed_max": 1.0}, "limits.speed_max", "unknown key"),
    ("length-wrong-type", {"geometry.link_length": "long"}, "geometry.link_length", "'long'"),
    ("mass-wrong-type", {"masses.platform": [1, 2]}, "masses.platform", "[1, 2]"),
    ("limit-wrong-type", {"limits.slider_velocity": "fast"}, "limits.slider_velocity", "fast"),
    ("negative-radius", {"geometry.platform_radius": -0.15}, "geometry.platform_radius",
     "greater than 0", "-0.15"),
    ("zero-base-radius", {"geometry.base_radius": 0}, "geometry.base_radius", "greater than 0"),
    ("nan-length", {"geometry.link_length": math.nan}, "geometry.link_length", "finite"),
    ("negative-link-mass", {"masses.link": -0.624}, "masses.link", "greater than 0", "-0.624"),
    ("zero-slider-mass", {"masses.slider": 0.0}, "masses.slider", "greater than 0"),
    ("missing-mass", {"masses.platform": DROP}, "masses.platform", "required"),
    ("negative-link-inertia", {"inertias.link": -1e-3}, "inertias.link", "greater than 0"),
    ("negative-platform-inertia", {"inertias.platform": [3.11e-3, -3.11e-3, 6.2e-3]},
     "inertias.platform", "greater than 0"),
    ("inertia-triangle", {"inertias.platform": [1e-3, 1e-3, 5e-3]}, "inertias.platform",
     "triangle"),
    ("platform-inertia-length", {"inertias.platform": [1e-3, 1e-3]}, "inertias.platform", ""),
    ("negative-gravity", {"gravity": -9.81}, "gravity", "greater than or equal to 0"),
    ("link-too-short", {"geometry.link_length": 0.05}, "geometry", "home pose unreachable",
     "0.05"),
    ("stroke-inverted", {"limits.stroke_min": 0.4}, "limits", "stroke_min", "stroke_max"),
    ("stroke-equal", {"limits.stroke_min": 0.35}, "limits", "stroke_min = 0.35"),
    ("force-inverted", {"limits.force_min": 300.0}, "limits", "force_min = 300", "force_max"),
    ("force-per-slider", {"limits.force_min": [-250.0, -250.0, 260.0]}, "limits", "slider 3"),
    ("force-list-length", {"limits.force_max": [250.0, 250.0]}, "limits.force_max",
     "[250.0, 250.0]"),
    ("condition-below-one", {"limits.condition_max": 0.5}, "limits.condition_max",
     "greater than 1"),
    ("link-angle-negative", {"limits.link_angle_max": -1.0}, "limits.link_angle_max",
     "greater than 0"),
    ("home-above-stroke-min", {"limits.stroke_min": 0.25}, "limits.stroke_min",
     "home pose unreachable", "0.25"),
    ("home-below-stroke-max", {"limits.stroke_max": 0.2}, "limits.stroke_max",
     "home pose unreachable", "0.2"),
]


def _params(cases):
    """(id, data, key, *texts) rows, plain or pytest.param, as params (name, data, key, texts)."""
    out = []
    for case in cases:
        values, marks = (case.values, case.marks) if hasattr(case, "values") else (case, ())
        out.append(pytest.param(*values[:3], values[3:], marks=marks, id=values[0]))
    return out


@pytest.mark.parametrize(("name", "changes", "key", "also"), _params(BAD_ROBOTS))
def test_bad_robot_config(tmp_path, name, changes, key, also):
    path = _write(tmp_path / f"robot_{name}.yaml", _mutated(ROBOT, changes))
    with pytest.raises(ConfigError, match=_expect(path, key, *also)) as info:
        load_robot_config(path)
    assert "\n" not in str(info.value) and "Traceback" not in str(info.value)


# (id, exercise data or raw text, key path or None, further texts)
BAD_EXERCISES = [
    ("one-sample", _mutated(EXERCISE, {"motion.samples": 1}), "motion.samples",
     "greater than or equal to 2", "got 1"),
    ("fractional-samples", _mutated(EXERCISE, {"motion.samples": 2.5}), "motion.samples", "2.5"),
    ("zero-duration", _mutated(EXERCISE, {"motion.duration": 0}), "motion.duration",
     "greater than 0"),
    ("negative-duration", _mutated(EXERCISE, {"motion.duration": -4.0}), "motion.duration",
     "-4.0"),
    ("missing-motion", _mutated(EXERCISE, {"motion": DROP}), "motion", "required"),
    ("unknown-motion-key", _mutated(EXERCISE, {"motion.gamma": "0"}), "motion.gamma",
     "unknown key"),
    ("unknown-top-key", _mutated(EXERCISE, {"robbot": "paper"}), "robbot", "unknown key"),
    ("missing-robot-file", _mutated(EXERCISE, {"robot": "no_such_robot"}), "robot",
     "'no_such_robot'", "not found"),
    ("missing-patient-file", _mutated(EXERCISE, {"patient": "no_such_patient"}), "patient",
     "'no_such_patient'", "not found"),
    ("import-os-system", _mutated(EXERCISE, {
        "motion.alpha": "__import__('os').system('echo hacked')"}), "motion.alpha",
     "__import__"),
    ("dunder-class", _mutated(EXERCISE, {"motion.z": "t.__class__"}), "motion.z",
     "attribute access"),
    ("eval-call", _mutated(EXERCISE, {"motion.beta": "eval('1')"}), "motion.beta", "eval"),
    ("unknown-name", _mutated(EXERCISE, {"motion.alpha": "0.2*sin(omega*t)"}), "motion.alpha",
     "omega"),
    ("unparsable", _mutated(EXERCISE, {"motion.alpha": "0.2*sin("}), "motion.alpha",
     "cannot parse"),
    ("non-mapping", "- robot\n- paper\n", None, "mapping", "list"),
    ("scalar-yaml", "just a string\n", None, "mapping", "str"),
    ("empty-file", "", None, "mapping"),
    ("yaml-syntax", "robot: paper\nmotion: {duration: 4, samples: [1, 2\n", None,
     "not valid YAML", "line"),
    ("yaml-tab-indent", "robot: paper\nmotion:\n\tduration: 4\n", None, "not valid YAML"),
]


@pytest.mark.parametrize(("name", "data", "key", "also"), _params(BAD_EXERCISES))
def test_bad_exercise_config(tmp_path, capfd, name, data, key, also):
    path = _write(tmp_path / f"exercise_{name}.yaml", data)
    with pytest.raises(ConfigError, match=_expect(path, key, *also)) as info:
        load_exercise_config(path)
    assert "\n" not in str(info.value)
    out, err = capfd.readouterr()
    assert "hacked" not in out + err  # nothing from the config ever ran


def test_missing_files_are_named(tmp_path):
    for loader in (load_exercise_config, load_robot_config, load_patient_config):
        path = tmp_path / "does_not_exist.yaml"
        with pytest.raises(ConfigError, match=re.escape(str(path)) + ".*not found"):
            loader(path)


BAD_PATIENTS = [
    ("negative-payload-mass", {"payload.mass": -1.5}, "payload.mass", "greater than 0"),
    ("payload-centroid-length", {"payload.centroid": [0.0, 0.0]}, "payload.centroid", ""),
    ("payload-inertia-not-spd", {"payload.inertia": [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, -1e-3]]},
     "payload.inertia", "positive definite"),
    ("payload-inertia-asymmetric",
     {"payload.inertia": [[1e-3, 2e-4, 0], [0, 1e-3, 0], [0, 0, 1e-3]]}, "payload.inertia",
     "symmetric"),
    ("payload-inertia-triangle", {"payload.inertia": [1e-3, 1e-3, 5e-3]}, "payload.inertia",
     "triangle"),
    ("payload-unknown-key", {"payload.colour": "red"}, "payload.colour", "unknown key"),
    ("bad-side", {"side": "middle"}, "side", "middle"),
    ("wrench-frame", {"wrench.frame": "body"}, "wrench.frame", "body"),
    ("wrench-expression", {"wrench.force": ["__import__('os').system('echo hacked')", 0, 0]},
     "wrench.force[0]", "__import__"),
]


@pytest.mark.parametrize(("name", "changes", "key", "also"), _params(BAD_PATIENTS))
def test_bad_patient_config(tmp_path, capfd, name, changes, key, also):
    path = _write(tmp_path / f"patient_{name}.yaml", _mutated(PATIENT, changes))
    with pytest.raises(ConfigError, match=_expect(path, key, *also)):
        load_patient_config(path)
    out, err = capfd.readouterr()
    assert "hacked" not in out + err


def test_bad_wrench_expression_is_refused_whatever_its_key_path(tmp_path, capfd):
    changes = {"wrench.force": ["__import__('os').system('echo hacked')", 0, 0]}
    path = _write(tmp_path / "patient.yaml", _mutated(PATIENT, changes))
    with pytest.raises(ConfigError, match=_expect(path, "force[0]", "__import__")):
        load_patient_config(path)
    assert "hacked" not in "".join(capfd.readouterr())


# ---------------------------------------------------------------------------- good configs
def test_paper_robot_matches_model_md():
    cfg = load_robot_config("paper")
    # MODEL.md, "Parameters of the paper's robot (Table 1 in SI)", typed in.
    assert cfg.geometry.platform_radius == 0.150
    assert cfg.geometry.base_radius == 0.250
    assert cfg.geometry.link_length == 0.250
    assert cfg.masses.platform == 5.514
    assert cfg.masses.link == 0.624
    assert cfg.masses.slider == 0.22
    assert cfg.inertias.link == 1.150e-3
    assert tuple(cfg.inertias.platform) == (3.110e-3, 3.110e-3, 6.200e-3)
    assert cfg.gravity == 9.81
    lim = cfg.limits
    assert lim.stroke_min < math.sqrt(0.25**2 - 0.1**2) < lim.stroke_max  # home in stroke
    for key in ("force_min", "force_max", "stroke_min", "stroke_max", "slider_velocity",
                "slider_acceleration", "slider_jerk", "platform_speed", "link_angle_max",
                "spherical_cone", "condition_max"):
        assert getattr(lim, key) is not None, key
    assert lim.link_angle_max > math.asin(0.4) and lim.spherical_cone > math.asin(0.4)
    lo, hi = lim.force_bounds()
    assert all(a < 26.31 < b for a, b in zip(lo, hi, strict=True))  # holds the robot at home
    assert cfg.source.endswith("paper.yaml")


def test_robot_from_a_path_and_limits_variants(tmp_path):
    path = _write(tmp_path / "custom.yaml", _mutated(ROBOT, {
        "name": DROP, "limits.force_min": [-100.0, -120.0, -140.0], "limits.force_max": 200,
        "limits.condition_max": None}))
    cfg = load_robot_config(path)
    assert cfg.name == "custom"  # defaults to the file name
    assert cfg.limits.force_bounds() == ((-100.0, -120.0, -140.0), (200.0, 200.0, 200.0))
    assert cfg.limits.condition_max is None
    merged = cfg.limits.merged({"stroke_min": None, "slider_jerk": None})
    assert merged.stroke_min == cfg.limits.stroke_min and merged.slider_jerk is None


def test_good_exercise_loads(tmp_path):
    robot_path = _write(tmp_path / "my_robot.yaml", ROBOT)
    patient_path = _write(tmp_path / "my_patient.yaml", PATIENT)
    path = _write(tmp_path / "exercise.yaml", _mutated(EXERCISE, {
        "robot": robot_path.name, "patient": patient_path.name, "motion.z": 0.01,
        "motion.samples": 2}))
    cfg = load_exercise_config(path)
    assert cfg.robot == "my_robot.yaml" and cfg.patient == "my_patient.yaml"
    assert cfg.motion.samples == 2 and cfg.motion.duration == 4.0
    assert cfg.motion.alpha == "0.2*sin(pi*t)" and cfg.motion.z == 0.01


def test_shipped_paper_exercise_and_patient_load():
    path = CONFIG_DIR / "exercises" / "paper_eq24.yaml"
    if not path.is_file():
        pytest.skip("configs/exercises/paper_eq24.yaml not shipped yet")
    cfg = load_exercise_config(path)
    assert (cfg.motion.duration, cfg.motion.samples) == (4.0, 401)
    assert cfg.motion.alpha.replace(" ", "") == "0.2*sin(pi*t)"
    assert cfg.motion.beta.replace(" ", "") == "0.2*cos(pi*t)"


def test_good_patient_loads(tmp_path):
    path = _write(tmp_path / "p.yaml", _mutated(PATIENT, {
        "payload.inertia": [[2e-3, 1e-4, 0], [1e-4, 6e-3, 0], [0, 0, 6e-3]]}))
    cfg = load_patient_config(path)
    assert cfg.payload.mass == 1.5 and cfg.payload.inertia_matrix()[0][1] == 1e-4
    assert cfg.wrench.frame == "platform" and cfg.wrench.force[0] == "3*sin(t)"


# ---------------------------------------------------------------------------- strict numbers
def _models():
    from pydantic import BaseModel

    import prs3opt.config as config
    import prs3opt.exercise as exercise
    import prs3opt.programme as programme
    import prs3opt.session as session

    out = []
    for mod in (config, exercise, session, programme):
        for name in mod.__all__:
            obj = getattr(mod, name)
            if isinstance(obj, type) and issubclass(obj, BaseModel) and obj not in out:
                out.append(obj)
    return out


_CANDIDATES = [1, 1.0, 0.5, 2, 10, 100, 1000, 1500, 0.1, 0.01, 1e-4, 1e-8, 0, 0.2]


def _accepts(adapter, value) -> bool:
    from pydantic import ValidationError

    try:
        adapter.validate_python(value)
    except ValidationError:
        return False
    return True


def _field_cases():
    cases = []
    for model in _models():
        for name in model.model_fields:
            cases.append(pytest.param(model, name, id=f"{model.__name__}.{name}"))
    return cases


def _numeric_shape(adapter):
    """A number and a shape (scalar, pair, triple) the field takes, or None."""
    for c in _CANDIDATES:
        for shape in (lambda v: v, lambda v: [v, v], lambda v: [v, v, v]):
            if _accepts(adapter, shape(c)):
                return c, shape
    return None


def _adapter(model, name):
    from pydantic import TypeAdapter

    return TypeAdapter(model.model_fields[name].rebuild_annotation())


@pytest.mark.parametrize(("model", "name"), _field_cases())
def test_no_field_takes_a_boolean_for_a_number_or_a_number_for_a_boolean(model, name) -> None:
    adapter = _adapter(model, name)
    found = _numeric_shape(adapter)
    if found is not None:
        c, shape = found
        assert not _accepts(adapter, shape(True)), f"{name} takes true for {c}"
        if not _accepts(adapter, shape("t")):  # expressions take texts by design
            assert not _accepts(adapter, shape(str(c))), f"{name} takes the text '{c}'"
        for bad in (math.nan, math.inf):
            assert not _accepts(adapter, shape(bad)), f"{name} takes {bad}"
    if _accepts(adapter, True):  # a flag: true or false only
        assert not _accepts(adapter, 1) and not _accepts(adapter, "yes")


def test_the_walk_above_finds_the_numeric_fields() -> None:
    models = {m.__name__: m for m in _models()}
    for must in ("PlanningExercise.repetitions", "OcpOptions.intervals", "Drive.control_rate",
                 "SessionItem.speed", "ProgrammeConfig.range_step", "Limits.force_max",
                 "RangeOfMotion.dorsiflexion", "Wrench.force", "SineSpec.amplitude"):
        model, name = must.split(".")
        assert _numeric_shape(_adapter(models[model], name)) is not None, must
    assert _accepts(_adapter(models["OcpOptions"], "screening"), True)


# ---------------------------------------------------------------------------- messages
@pytest.mark.parametrize("data, message", [
    ({"reference": {"duration": 1}},
     r"^e\.yaml: reference: give its type: one of expression, sine, circumduction, hold, ramp,"
     r" sequence$"),
    ({"reference": {"type": "ramp", "duration": 1, "to": [0, 0]}},
     r"^e\.yaml: reference\.to: item \[2\] is missing \(got \[0, 0\]\)$"),
    ({"reference": {"type": "hold", "duration": 1}, "aa": 1, "bb": 2},
     r"^e\.yaml: aa: unknown key \(got 1\); allowed: .*; bb: unknown key \(got 2\)$"),
    ({"reference": {"type": "sequence", "parts": [{"type": "ramp", "duration": 1,
                                                    "too": [0, 0, 0]}]}},
     r"reference\.parts\[0\]\.too: unknown key \(got \[0, 0, 0\]\); did you mean 'to'\?"),
])
def test_messages_name_the_files_keys_once(data, message) -> None:
    from prs3opt.config import validate_model
    from prs3opt.exercise import PlanningExercise

    with pytest.raises(ConfigError, match=message):
        validate_model(PlanningExercise, data, file="e.yaml")


def test_one_key_with_two_readings_is_one_message() -> None:
    from prs3opt.session import session_from_dict

    with pytest.raises(ConfigError, match=r"^s\.yaml: items\[0\]\.exercise: Input should be a"
                       r" valid string or a valid dictionary \(got 5\)$"):
        session_from_dict({"items": [{"exercise": 5}]}, file="s.yaml")
