"""The prs3opt command line: outputs, headers, figures, and clean failures that write nothing."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from prs3opt.cli import main
from prs3opt.experiment import KINEMATICS_HEADER, TRAJECTORY_HEADER

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "exercises" / "paper_eq24.yaml"


def _header(path: Path) -> list[str]:
    with path.open() as f:
        return next(csv.reader(f))


def test_kinematics_command(tmp_path: Path) -> None:
    out = tmp_path / "kin"
    assert main(["kinematics", str(PAPER), "--out", str(out)]) == 0
    assert _header(out / "kinematics.csv") == KINEMATICS_HEADER
    data = np.loadtxt(out / "kinematics.csv", delimiter=",", skiprows=1)
    assert data.shape == (401, len(KINEMATICS_HEADER))
    # The motion columns are the paper's Eq. (24), typed here independently.
    t = data[:, 0]
    np.testing.assert_allclose(data[:, 2], 0.2 * np.sin(np.pi * t), atol=1e-15)
    np.testing.assert_allclose(data[:, 3], 0.2 * np.cos(np.pi * t), atol=1e-15)
    np.testing.assert_allclose(data[:, 5], 0.2 * np.pi * np.cos(np.pi * t), atol=1e-14)
    np.testing.assert_allclose(data[:, 6], -0.2 * np.pi * np.sin(np.pi * t), atol=1e-14)
    for name in ("slider_displacement.png", "slider_velocity.png", "parasitic_motion.png"):
        assert (out / name).stat().st_size > 1000


def test_simulate_command(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    assert main(["simulate", str(PAPER), "--out", str(out)]) == 0
    header = _header(out / "trajectory.csv")
    assert header[:25] == TRAJECTORY_HEADER[:25]
    assert header[22:25] == ["F1", "F2", "F3"]
    data = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    # Total actuator force balances the weight plus the vertical inertia force; the platform
    # centre stays at z = 0, so on average over whole periods sum F is close to the weight.
    weight = (5.514 + 3 * (0.624 + 0.22)) * 9.81
    assert abs(data[:-1, 22:25].sum(axis=1).mean() - weight) < 0.05 * weight
    for name in ("slider_displacement.png", "slider_velocity.png", "slider_force.png",
                 "platform_pose.png"):
        assert (out / name).stat().st_size > 1000


def test_workspace_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ws"
    assert main(["workspace", "paper", "--out", str(out), "--points", "41"]) == 0
    assert _header(out / "workspace.csv") == ["alpha", "beta", "reachable", "margin"]
    assert (out / "workspace.png").stat().st_size > 1000
    assert "largest tilt disc" in capsys.readouterr().out


def test_help_for_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in ([], ["kinematics"], ["simulate"], ["workspace"], ["validate"], ["export-mjcf"]):
        with pytest.raises(SystemExit) as exc:
            main([*cmd, "--help"])
        assert exc.value.code == 0
        assert "usage: prs3opt" in capsys.readouterr().out


BAD_EXERCISES = {
    "unknown_key": "robot: paper\nmotion: {duration: 1, samples: 5, alpha: '0', speed: 2}\n",
    "bad_expression": "robot: paper\nmotion: {duration: 1, samples: 5,"
    " alpha: \"__import__('os').system('touch HACKED')\"}\n",
    "samples": "robot: paper\nmotion: {duration: 1, samples: 1}\n",
    "duration": "robot: paper\nmotion: {duration: 0, samples: 5}\n",
    "missing_robot": "robot: no_such_robot\nmotion: {duration: 1, samples: 5}\n",
    "not_yaml": "robot: [paper\n",
}


@pytest.mark.parametrize("name", sorted(BAD_EXERCISES))
@pytest.mark.parametrize("command", ["kinematics", "simulate"])
def test_bad_exercise_exits_2_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, command: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    bad = tmp_path / f"{name}.yaml"
    bad.write_text(BAD_EXERCISES[name])
    out = tmp_path / "out"
    assert main([command, str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(bad) in err
    assert not out.exists()
    assert not (tmp_path / "HACKED").exists()


def test_unreachable_motion_names_the_sample(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ex = tmp_path / "far.yaml"
    ex.write_text(f"robot: {ROOT / 'configs/robot/paper.yaml'}\n"
                  "motion: {duration: 2.0, samples: 201, alpha: '1.2*t/2'}\n")
    out = tmp_path / "out"
    assert main(["simulate", str(ex), "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "WorkspaceError" in err and "sample " in err and "t = " in err
    assert not out.exists()


def test_an_unknown_table_format_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                         ) -> None:
    for command in (["plan", "circumduction"], ["session", "default"]):
        assert main([*command, "--out", str(tmp_path / "o"), "--format", "xlsx"]) == 2
        err = capsys.readouterr().err
        assert "--format" in err and "parquet" in err
    assert not (tmp_path / "o").exists()


def test_auto_format_is_csv_for_a_spreadsheet_and_parquet_beyond(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
        ) -> None:
    import yaml

    from prs3opt import tables
    from prs3opt.exceptions import ConfigError

    assert tables.resolve_format("auto", tables.AUTO_CSV_ROWS) == "csv"
    assert tables.resolve_format("auto", tables.AUTO_CSV_ROWS + 1) == "parquet"
    assert tables.resolve_format("csv", 10**8) == "csv"
    assert tables.resolve_format("parquet", 1) == "parquet"
    with pytest.raises(ConfigError, match="auto, csv, parquet"):
        tables.resolve_format("xlsx", 1)
    exercise = tmp_path / "quick.yaml"
    exercise.write_text(yaml.safe_dump({
        "name": "quick", "robot": "paper", "patient": "default", "mode": "shaped",
        "reference": {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.1]},
        "ocp": {"intervals": 20}}))
    assert main(["plan", str(exercise), "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    assert "tables in Parquet" not in capsys.readouterr().out
    assert {"plan.csv", "setpoints.csv"} <= {p.name for p in (tmp_path / "a").iterdir()}
    # a table longer than the spreadsheet's rows (made short here) goes to Parquet, said once
    monkeypatch.setattr(tables, "AUTO_CSV_ROWS", 100)
    assert main(["plan", str(exercise), "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert out.count("tables in Parquet") == 1
    names = {p.name for p in (tmp_path / "b").iterdir()}
    assert {"plan.parquet", "setpoints.parquet"} <= names and "plan.csv" not in names
    assert tables.read_plan(tmp_path / "b").shape[0] > 100
    # --format csv forces CSV at any length
    assert main(["plan", str(exercise), "--out", str(tmp_path / "c"), "--no-progress",
                 "--format", "csv"]) == 0
    assert "plan.csv" in {p.name for p in (tmp_path / "c").iterdir()}


def test_the_tightest_limit_is_printed_in_the_units_people_read() -> None:
    import math

    from prs3opt.cli import readable_units

    assert readable_units(math.radians(2.0), math.radians(40.0), "rad/s") == pytest.approx(
        (2.0, 40.0, "deg/s"))
    margin, bound, unit = readable_units(0.02649, 60.0, "m/s^3")
    assert unit == "mm/s^3" and margin == pytest.approx(26.49) and bound == pytest.approx(6e4)
    assert readable_units(0.004, 0.2, "m")[2] == "mm"
    assert readable_units(1.5, 250.0, "N") == (1.5, 250.0, "N")
