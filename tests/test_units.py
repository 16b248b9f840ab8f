"""Units that cannot be mistaken: keys carry the unit, bare angles are refused with a hint,
values are converted exactly, and plausibility bounds refuse the other unit.

Expected values are typed (degrees converted with math.radians here); the old SI values of
the shipped patient files are typed from the files as they were.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from prs3opt.config import load_patient_config
from prs3opt.exceptions import ConfigError
from prs3opt.exercise import load_exercise
from prs3opt.programme import programme_from_dict
from prs3opt.session import session_from_dict
from prs3opt.units import file_keys, to_si

ITEM = {"movement": "dorsiflexion_plantarflexion", "dorsiflexion_deg": 5,
        "plantarflexion_deg": 8, "speed_deg_s": 20}


@pytest.mark.parametrize("key, value, si", [
    ("dorsiflexion_deg", 20, math.radians(20)), ("dorsiflexion_rad", 0.3, 0.3),
    ("speed_deg_s", 18, math.radians(18)), ("speed_rad_s", 0.5, 0.5),
    ("warmup_percent", [50, 75], [0.5, 0.75]), ("limit_margin_deg", 0.5, math.radians(0.5)),
])
def test_a_suffix_converts_to_si(key: str, value, si) -> None:
    out, renamed = to_si({key: value}, file="f.yaml")
    base = key.rsplit("_", 2 if key.endswith(("_deg_s", "_rad_s")) else 1)[0]
    assert out == {base: pytest.approx(si, rel=1e-15)}
    assert renamed[base][0] == key


@pytest.mark.parametrize("value, hint", [
    (10, r"did you mean dorsiflexion_deg: 10\?"),        # 10 rad = 573 deg: not an ankle
    (0.349066, r"did you mean dorsiflexion_deg: 20 \(0\.3491 read as radians\)\?"),
    (1.0, r"did you mean dorsiflexion_deg: 57\.3 "),     # 1 deg is below a measurable range
    (200, "write dorsiflexion_deg or dorsiflexion_rad"),  # neither unit is plausible
])
def test_a_bare_range_of_motion_is_refused_with_the_right_hint(value, hint) -> None:
    with pytest.raises(ConfigError, match=r"p\.yaml: range_of_motion\.dorsiflexion: .* has no"
                       r" unit.*" + hint):
        to_si({"range_of_motion": {"dorsiflexion": value}}, file="p.yaml", context="patient")


@pytest.mark.parametrize("data, hint", [
    ({"speed": 15}, r"did you mean speed_deg_s: 15\?"),           # 15 rad/s = 859 deg/s
    ({"speed": 0.35}, r"speed_deg_s: 0\.35 or speed_rad_s: 0\.35\?"),  # both plausible
    ({"speed_limit": 40}, r"speed_limit_deg_s: 40\?"),
    ({"warmup": [0.5, 0.75]}, r"warmup_percent: \[50, 75\]\?"),
    ({"range_step": 2}, r"range_step_deg: 2\?"),
    ({"limits": {"platform_speed": 1}}, r"limits\.platform_speed: 1 has no unit"),
])
def test_a_bare_session_value_is_refused_once_with_a_hint(data, hint) -> None:
    with pytest.raises(ConfigError, match=hint) as info:
        to_si(data, file="s.yaml")
    assert str(info.value).count("has no unit") == 1


def test_a_suffix_of_the_wrong_kind_is_an_unknown_key_with_the_right_one() -> None:
    with pytest.raises(ConfigError, match=r"items\[0\]\.speed_deg: unknown key.*did you mean"
                       r" 'speed_deg_s'\?$"):
        item = {k: v for k, v in ITEM.items() if k != "speed_deg_s"}
        session_from_dict({"items": [{**item, "speed_deg": 20}]}, file="s.yaml")
    assert file_keys("speed") == ("speed_deg_s", "speed_rad_s")
    assert file_keys("hold_s") == ("hold_s",)


@pytest.mark.parametrize("rom, message", [
    ({"dorsiflexion_deg": 0.35}, r"greater than or equal to 2 deg \(got 0\.35 deg\)"),
    ({"dorsiflexion_rad": 10}, r"less than or equal to 1\.5708 rad \(got 10 rad\)"),
    ({"plantarflexion_deg": 95}, r"less than or equal to 90 deg \(got 95 deg\)"),
    ({"working_fraction": 80}, r"did you mean 0\.8 \(80 %\)"),
])
def test_plausibility_bounds_refuse_the_other_unit(tmp_path: Path, rom, message) -> None:
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump({"range_of_motion": rom}))
    with pytest.raises(ConfigError, match=message):
        load_patient_config(p)


@pytest.mark.parametrize("data, message", [
    ({"items": [{**ITEM, "speed_deg_s": 400}]}, r"360 deg/s \(got 400 deg/s\)"),
    ({"items": [{**ITEM, "speed_deg_s": None, "speed_rad_s": 15}]},
     r"speed_rad_s: .* 6\.28319 rad/s \(got 15 rad/s\)"),
    ({"items": [ITEM], "speed_limit_deg_s": 1000}, r"speed_limit_deg_s: .* 360 deg/s"),
])
def test_session_speeds_have_plausibility_bounds(data, message) -> None:
    data = {**data, "items": [{k: v for k, v in i.items() if v is not None}
                              for i in data["items"]]}
    with pytest.raises(ConfigError, match=message):
        session_from_dict(data, file="s.yaml")


def test_programme_steps_have_plausibility_bounds() -> None:
    with pytest.raises(ConfigError, match=r"range_step_deg: .* 10 deg \(got 30 deg\)"):
        programme_from_dict({"session": "default", "range_step_deg": 30}, file="p.yaml")
    with pytest.raises(ConfigError, match=r"range_step_rad: .* 0\.174533 rad \(got 2 rad\)"):
        programme_from_dict({"session": "default", "range_step_rad": 2}, file="p.yaml")
    cfg = programme_from_dict({"session": "default", "range_step_deg": 1.5,
                               "speed_step_deg_s": 1, "start_percent": 60}, file="p.yaml")
    assert cfg.range_step == pytest.approx(math.radians(1.5), rel=1e-15)
    assert cfg.speed_step == pytest.approx(math.radians(1), rel=1e-15)
    assert cfg.start == pytest.approx(0.6, rel=1e-15)


#: The shipped patient files' ranges before they moved to degrees (rad, 6 decimals).
OLD = {"default": {"dorsiflexion": 0.349066, "plantarflexion": 0.872665,
                   "inversion": 0.610865, "eversion": 0.261799},
       "heavy": {"dorsiflexion": 0.261799, "plantarflexion": 0.698132,
                 "inversion": 0.523599, "eversion": 0.261799}}
DEGREES = {"default": {"dorsiflexion": 20, "plantarflexion": 50, "inversion": 35,
                       "eversion": 15},
           "heavy": {"dorsiflexion": 15, "plantarflexion": 40, "inversion": 30,
                     "eversion": 15}}


@pytest.mark.parametrize("name", sorted(OLD))
def test_shipped_patients_moved_to_degrees_with_the_same_values(name: str) -> None:
    rom = load_patient_config(name).range_of_motion
    for direction, old in OLD[name].items():
        got = getattr(rom, direction)
        assert got == pytest.approx(math.radians(DEGREES[name][direction]), rel=1e-15)
        assert abs(got - old) < 1e-6  # the old files' six decimals
    assert rom.working_fraction == 0.8


def test_exercise_files_are_si_without_suffixes(tmp_path: Path) -> None:
    p = tmp_path / "ex.yaml"
    p.write_text("robot: paper\nreference: {type: hold, duration: 1}\nspeed_limit_deg_s: 30\n")
    with pytest.raises(ConfigError, match=r"speed_limit_deg_s: unknown key.*'speed_limit'"):
        load_exercise(p)
    p.write_text("robot: paper\nreference: {type: hold, duration: 1}\nspeed_limit: 0.5\n")
    assert load_exercise(p).speed_limit == 0.5


def test_errors_speak_the_files_units() -> None:
    with pytest.raises(ConfigError, match=r"s\.yaml: items\[0\]\.plantarflexion_deg: Input"
                       r" should be less than or equal to 90 deg \(got 120 deg\)$"):
        session_from_dict({"items": [{**ITEM, "plantarflexion_deg": 120}]}, file="s.yaml")
    with pytest.raises(ConfigError, match=r"warmup_percent\[1\]: Input should be less than or"
                       r" equal to 100 % \(got 150 %\)"):
        session_from_dict({"items": [ITEM], "warmup_percent": [50, 150]}, file="s.yaml")
