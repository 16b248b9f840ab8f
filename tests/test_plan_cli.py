"""prs3opt plan end to end: files, consistency of plan and setpoints, dropped limits, failures."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from prs3opt.cli import main

ROOT = Path(__file__).resolve().parents[1]

EXERCISE = """\
robot: {root}/configs/robot/paper.yaml
patient: {root}/configs/patients/default.yaml
mode: shaped
reference:
  type: sine
  center: [0.0, 0.0, 0.05]
  amplitude: [0.0, 0.1, 0.12]
  period: 2.0
  cycles: 1
  fade: 0.5
ocp:
  intervals: 40
{extra}
"""


def _write(tmp_path: Path, extra: str = "") -> Path:
    p = tmp_path / "ex.yaml"
    p.write_text(EXERCISE.format(root=ROOT, extra=extra))
    return p


def _table(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as f:
        header = next(csv.reader(f))
    return header, np.loadtxt(path, delimiter=",", skiprows=1)


def test_plan_writes_consistent_plan_and_setpoints(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["plan", str(_write(tmp_path)), "--out", str(out)]) == 0
    ph, plan = _table(out / "plan.csv")
    sh, sp = _table(out / "setpoints.csv")
    assert sh[:16] == ("t,H1,H2,H3,dH1,dH2,dH3,ddH1,ddH2,ddH3,F1,F2,F3,z,alpha,beta"
                       .split(","))
    report = json.loads((out / "report.json").read_text())
    for key in ("mode", "duration", "objective", "solver_status", "iterations", "solve_time",
                "sliders", "margins", "tracking_deviation", "setpoints", "safe_stop"):
        assert key in report
    # The setpoints' feedforward forces (with the patient's payload and passive ankle) are
    # the plan's forces where the stream reproduces the plan (same 1 kHz grid here).
    f_plan = np.column_stack([np.interp(sp[:, 0], plan[:, 0], plan[:, ph.index(c)])
                              for c in ("F1", "F2", "F3")])
    inside = sp[:, 0] <= plan[-1, 0]
    np.testing.assert_allclose(sp[inside, 10:13], f_plan[inside], atol=0.05)
    # the ankle's moment matters: the forces differ from a bare payload's by newtons
    assert report["sliders"][0]["peak_abs_force"] > 0


def test_dropped_limits_give_null_margins_not_infinity(tmp_path: Path) -> None:
    # a robot file without force and jerk limits (an exercise may not drop the robot's)
    robot = (ROOT / "configs/robot/paper.yaml").read_text()
    for key in ("force_min", "force_max", "slider_jerk"):
        robot = "\n".join(line for line in robot.splitlines()
                          if not line.strip().startswith(key + ":"))
    (tmp_path / "free.yaml").write_text(robot + "\n")
    ex = _write(tmp_path).read_text().replace(f"{ROOT}/configs/robot/paper.yaml",
                                              str(tmp_path / "free.yaml"))
    (tmp_path / "ex.yaml").write_text(ex)
    out = tmp_path / "out"
    assert main(["plan", str(tmp_path / "ex.yaml"), "--out", str(out)]) == 0
    text = (out / "report.json").read_text()
    assert "Infinity" not in text and "NaN" not in text
    report = json.loads(text)
    assert report["limits"]["force_max"] is None
    assert report["sliders"][0]["margin_to_force_max"] is None


def test_infeasible_force_limit_exits_3_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    extra = "limits:\n  force_max: 20.0\n"  # below a third of the weight (26.3 N) at rest
    out = tmp_path / "out"
    assert main(["plan", str(_write(tmp_path, extra)), "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert err.startswith("prs3opt: InfeasiblePlan: force_max: ") and " deg " in err
    assert re.search(r"; to plan: force_max >= \d+\.\d N$", err.strip()), err
    assert len(err.splitlines()) == 1
    assert not out.exists()


def test_setpoint_forces_carry_the_ankle_moment_by_the_mujoco_prototype(tmp_path: Path) -> None:
    """The setpoints' F against an independent model: MuJoCo with the patient's ankle."""
    from prs3opt.oracles.prototype import Prototype
    from prs3opt.pipeline import prepare

    rp = prepare(_write(tmp_path))
    sp, load = rp.setpoints, rp.plan.problem.load
    assert load.has_ankle
    idx = np.arange(0, sp.t.size, 23)
    proto = Prototype(rp.plan.problem.robot.config, load.payload)
    args = (sp.t[idx], sp.q[idx], sp.dq[idx], sp.ddq[idx])
    ref = proto.inverse_dynamics(*args, ankle=(load.stiffness, load.damping)).force
    bare = proto.inverse_dynamics(*args).force
    assert np.abs(sp.F[idx] - ref).max() < 1e-9 * np.abs(ref).max()
    assert np.abs(sp.F[idx] - bare).max() > 1.0  # the ankle's moment is in them: newtons


def test_a_glyph_the_font_lacks_is_recorded_not_printed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ex = tmp_path / "ex.yaml"
    ex.write_text(EXERCISE.format(root=ROOT, extra="") + 'name: "foot \U0001F9B6"\n')
    out = tmp_path / "out"
    assert main(["plan", str(ex), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    warnings = json.loads((out / "report.json").read_text())["warnings"]
    assert any("Glyph 129462" in w for w in warnings)
    assert "warning: UserWarning: Glyph 129462" in captured.out


@pytest.mark.parametrize("argv", [["plan"], ["plan", "x.yaml", "--out", "o", "--mode", "fast"],
                                  ["bogus"]])
def test_a_bad_option_is_one_line_with_status_2(argv, capsys: pytest.CaptureFixture[str]
                                                ) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "error:" in err
