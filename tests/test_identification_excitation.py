"""The excitation: Fourier motion, D-optimal design, its plan through the pipeline."""

import json

import numpy as np
import pytest

from prs3opt import load_robot
from prs3opt.cli import main
from prs3opt.identification import (
    FourierMotion,
    condition_number,
    design_excitation,
    excitation_files,
    multisine,
    plan_excitation,
    structural_base,
    write_files,
)
from prs3opt.identification.excitation import limit_margin
from prs3opt.plan import CSV_COLUMNS
from prs3opt.reference import ExpressionReference
from prs3opt.stream import SETPOINT_HEADER


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


def test_fourier_motion_derivatives_and_rest_at_home(robot):
    ms = multisine(robot, 4.0, 3)
    t = np.linspace(0.0, 8.0, 8001)
    q, dq, ddq, dddq = ms.sample(t)
    for lower, upper in ((q, dq), (dq, ddq), (ddq, dddq)):  # central differences
        fd = (lower[2:] - lower[:-2]) / (t[2] - t[0])
        assert np.abs(fd - upper[1:-1]).max() <= 1e-4 * np.abs(upper).max()
    for x in (q, dq, ddq):  # at rest at home at every period's start
        np.testing.assert_allclose(x[[0, 4000, 8000]], 0.0, atol=1e-12)
    ref = ExpressionReference(4.0, *ms.expressions())
    rq = ref.evaluate(t[:4001])[0]
    np.testing.assert_allclose(rq, q[:4001], rtol=0, atol=1e-12)
    frac, _ = limit_margin(robot, ms)
    assert frac == pytest.approx(0.9, abs=1e-6)  # scaled to the margin


def test_design_is_better_conditioned_than_the_multisine(robot):
    design = design_excitation(robot, period=4.0, harmonics=3, samples=60, max_iter=25)
    t = np.linspace(0.0, 4.0, 400, endpoint=False)
    base = structural_base(robot)
    kappa = condition_number(robot, *design.motion.sample(t)[:3], base)
    start = condition_number(robot, *design.start.sample(t)[:3], base)
    ms = condition_number(robot, *multisine(robot, 4.0, 3).sample(t)[:3], base)
    assert kappa < 0.5 * min(start, ms)
    frac, which = limit_margin(robot, design.motion)
    assert frac <= 0.95, which  # within every limit, with the design's head-room


def test_excitation_is_planned_verified_and_written(robot, tmp_path):
    exc = plan_excitation(robot, duration=8.0, period=4.0, harmonics=3, max_iter=25,
                          samples=60)
    assert exc.condition < exc.multisine_condition
    rp = exc.plan
    assert rp.plan.duration == pytest.approx(8.0)
    assert rp.plan.mode == "track"
    files = excitation_files(exc, figures=False)
    written = write_files(files, tmp_path / "exc")
    assert set(written) == {"plan.csv", "setpoints.csv", "report.json"}
    plan_head = (tmp_path / "exc" / "plan.csv").read_text().splitlines()[0]
    assert plan_head == ",".join(CSV_COLUMNS)
    sp_head = (tmp_path / "exc" / "setpoints.csv").read_text().splitlines()[0].split(",")
    assert sp_head[: len(SETPOINT_HEADER)] == list(SETPOINT_HEADER)
    # both tables as every command writes them: at most 10 significant digits, read back
    # to within 5e-10 of the setpoints themselves
    header, table = rp.setpoints.to_table()
    for name in ("plan.csv", "setpoints.csv"):
        rows = (tmp_path / "exc" / name).read_text().splitlines()[1:]
        digits = max(len(x.lstrip("-").split("e")[0].replace(".", "").lstrip("0"))
                     for row in rows[::97] for x in row.split(",")[1:])
        assert digits == 10, name
    back = np.loadtxt(tmp_path / "exc" / "setpoints.csv", delimiter=",", skiprows=1)
    assert back.shape == table.shape
    np.testing.assert_allclose(back, table, rtol=5.1e-10, atol=1e-300)
    assert not np.array_equal(back[:, 1:], table[:, 1:])  # rounded, not 17 digits
    rep = json.loads((tmp_path / "exc" / "report.json").read_text())
    assert rep["excitation"]["condition_number"] == pytest.approx(exc.condition)
    assert rep["excitation"]["repetitions"] == 2
    # every limit of the dense check holds (within its stated tolerance)
    assert all(m["margin"] is None or m["margin"] >= -m["tolerance"]
               for m in rep["margins"].values())


def test_excitation_options_are_checked(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["excitation", "--robot", "paper", "--out", str(out), "--duration", "90"]) == 2
    assert "duration <= 60 s" in capsys.readouterr().err
    assert main(["excitation", "--robot", "paper", "--out", str(out), "--duration", "10",
                 "--period", "4"]) == 2
    assert "whole number of periods" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("harmonics", [1, 2])
def test_too_few_harmonics_are_refused_before_the_design(tmp_path, capsys, harmonics):
    """1 or 2 harmonics cannot excite every base parameter (the multi-sine's regressor is
    singular: its condition number is infinite, the design's about 1e167): refused with the
    reason and what works, exit 2, before the design's IPOPT, nothing written."""
    import time

    out = tmp_path / "x"
    start = time.process_time()
    assert main(["excitation", "--robot", "paper", "--out", str(out), "--duration", "15",
                 "--harmonics", str(harmonics)]) == 2
    err = capsys.readouterr().err
    assert f"--harmonics {harmonics}" in err and "--harmonics 3 or more" in err
    assert "condition number is inf" in err
    assert len(err.strip().splitlines()) == 1
    assert time.process_time() - start < 10.0
    assert not out.exists()


def test_fourier_round_trip():
    a = np.arange(6.0).reshape(3, 2)
    m = FourierMotion(3.0, a, -a)
    back = FourierMotion.from_coefficients(3.0, m.coefficients())
    np.testing.assert_array_equal(back.a, m.a)
    np.testing.assert_array_equal(back.b, m.b)


def test_excitation_command_writes_a_verified_plan(tmp_path, capsys):
    # 3 harmonics: the fewest whose design conditions the base regressor (with 2, the
    # condition number is ~1e167, the multi-sine's infinite, and IPOPT's 10 iterations take
    # most of a minute on that degenerate problem)
    out = tmp_path / "exc"
    assert main(["excitation", "--robot", "paper", "--out", str(out), "--duration", "4",
                 "--period", "4", "--harmonics", "3", "--max-iter", "10"]) == 0
    for name in ("plan.csv", "setpoints.csv", "report.json", "excitation.png", "angles.png"):
        assert (out / name).is_file()
    text = capsys.readouterr().out
    assert "condition number of the base regressor" in text
    rep = json.loads((out / "report.json").read_text())
    assert rep["mode"] == "track" and rep["excitation"]["motion"]["harmonics"] == 3
    kappa, ms = (rep["excitation"][k] for k in ("condition_number", "multisine_condition_number"))
    assert np.isfinite(ms) and kappa < ms  # a finite comparison: both excite every base parameter
    assert all(m["margin"] is None or m["margin"] >= -m["tolerance"]
               for m in rep["margins"].values())
