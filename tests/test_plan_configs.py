"""Validation of exercise files for planning (prs3opt.exercise)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from prs3opt.exceptions import ConfigError
from prs3opt.exercise import load_exercise

SHIPPED = ["circumduction", "dorsiflexion_plantarflexion", "inversion_eversion"]


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "ex.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_exercises_load_and_start_at_home_at_rest(name: str) -> None:
    ex = load_exercise(name)
    ref = ex.build_reference()
    q, dq, ddq, _ = ref.evaluate(np.array([0.0, ref.duration]))
    assert np.abs(q).max() < 1e-12
    assert np.abs(dq).max() < 1e-12 and np.abs(ddq).max() < 1e-9


#: Exercise files that loading refuses: (id, file text, what the error must say).
REFUSED = [
    ("unknown_key", "robot: paper\nreference: {type: hold, duration: 1}\nspeed: 3\n",
     r"ex\.yaml: speed: unknown key"),
    ("bad_mode_lists_the_allowed",
     "robot: paper\nmode: fast\nreference: {type: hold, duration: 1}\n", "mode.*'track'"),
    ("bad_expression_names_the_key",
     "robot: paper\nreference: {type: expression, duration: 1, alpha: 'import os'}\n",
     "reference.alpha"),
    ("motion_file_error_names_motion",
     "robot: paper\nmotion: {duration: -1, samples: 3}\n", "motion.duration"),
]


@pytest.mark.parametrize(("text", "message"), [r[1:] for r in REFUSED],
                         ids=[r[0] for r in REFUSED])
def test_bad_file_is_refused_with_the_key_named(tmp_path: Path, text: str,
                                                message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_exercise(_write(tmp_path, text))


def test_sequence_with_a_jump_is_refused(tmp_path: Path) -> None:
    p = _write(tmp_path, "robot: paper\nreference:\n  type: sequence\n  parts:\n"
               "    - {type: hold, duration: 1, pose: [0, 0, 0]}\n"
               "    - {type: hold, duration: 1, pose: [0, 0.1, 0]}\n")
    with pytest.raises(ConfigError, match=r"parts\[1\].*position jumps by 0\.1"):
        load_exercise(p).build_reference()


def test_repetitions_need_a_closed_reference(tmp_path: Path) -> None:
    p = _write(tmp_path, "robot: paper\nrepetitions: 2\n"
               "reference: {type: ramp, duration: 1, to: [0, 0.1, 0]}\n")
    with pytest.raises(ConfigError, match="ends where it starts"):
        load_exercise(p).build_reference()


def test_inconsistent_force_override(tmp_path: Path) -> None:
    p = _write(tmp_path, "robot: paper\nlimits: {force_min: 10, force_max: 5}\n"
               "reference: {type: hold, duration: 1}\n")
    with pytest.raises(ConfigError, match="force_min = 10 N must be less than force_max"):
        load_exercise(p)  # refused at loading, against the robot's limits


def test_motion_file_is_read_as_expression_reference(tmp_path: Path) -> None:
    p = _write(tmp_path, "robot: paper\nmotion:\n  duration: 4.0\n  samples: 401\n"
               "  alpha: 0.2*sin(pi*t)\n  beta: 0.2*cos(pi*t)\n")
    ex = load_exercise(p)
    assert ex.mode == "track" and ex.reference.type == "expression"
    q = ex.build_reference().evaluate(np.array([0.5]))[0][0]
    np.testing.assert_allclose(q, [0.0, 0.2, 0.0], atol=1e-12)


def test_tightened_limits_and_speed_limit_apply(tmp_path: Path) -> None:
    from prs3opt.model.robot import load_robot

    # configs/robot/paper.yaml: slider_jerk 60 m/s^3, stroke_max 0.35 m, platform_speed 3
    p = _write(tmp_path, "robot: paper\nlimits: {slider_jerk: 30, stroke_max: 0.3}\n"
               "speed_limit: 0.5\nreference: {type: hold, duration: 1}\n")
    lim = load_exercise(p).limits_for(load_robot("paper").limits)
    assert lim.slider_jerk == 30 and lim.stroke_max == 0.3 and lim.platform_speed == 0.5
