"""The log format, its refusals, and the state estimation from encoder heights."""

import numpy as np
import pytest

from prs3opt import Motion, load_robot
from prs3opt.cli import main
from prs3opt.identification import (
    LOG_COLUMNS,
    Log,
    LogError,
    check_log,
    choose_cutoff,
    estimate_states,
    log_csv_text,
    log_parquet_bytes,
    read_log,
)


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


@pytest.fixture(scope="module")
def motion(robot):
    t = np.arange(0.0, 3.0 + 1e-9, 1e-3)
    m = Motion("0.01*sin(2*pi*0.9*t)", "0.2*sin(2*pi*0.6*t)", "0.15*sin(2*pi*0.8*t+0.5)").sample(t)
    return m


@pytest.fixture(scope="module")
def log(robot, motion):
    H = robot.inverse_kinematics(*motion.q.T).H
    u = robot.drive_thrust(motion.q, motion.dq, motion.ddq)
    return Log(motion.t, H, u, "<test>")


def _write(tmp_path, log, name="log.csv"):
    path = tmp_path / name
    path.write_text(log_csv_text(log))
    return path


def test_csv_and_parquet_round_trip(tmp_path, log):
    back = read_log(_write(tmp_path, log))
    np.testing.assert_array_equal(back.table(), log.table())
    pq = tmp_path / "log.parquet"
    pq.write_bytes(log_parquet_bytes(log))
    np.testing.assert_array_equal(read_log(pq).table(), log.table())
    assert back.rate == pytest.approx(1000.0)
    assert log_csv_text(log).splitlines()[0] == ",".join(LOG_COLUMNS)


def _edit(tmp_path, log, row, col, value):
    lines = log_csv_text(log).splitlines()
    cells = lines[row + 1].split(",")
    cells[col] = value
    lines[row + 1] = ",".join(cells)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("row, col, value, match", [
    (41, 2, "nan", r"row 42 \(line 43\): column H2: value nan is not a finite number"),
    (7, 5, "abc", r"row 8 \(line 9\): column u2: value 'abc' is not a number"),
    (100, 0, "0.1004", r"row 101 \(line 102\): column t: .*sample interval"),
    (100, 0, "0.0985", r"row 101 \(line 102\): column t: value 0.0985 s does not increase"),
])
def test_bad_values_are_refused_with_the_row(tmp_path, log, row, col, value, match):
    with pytest.raises(LogError, match=match):
        read_log(_edit(tmp_path, log, row, col, value))


def test_gaps_headers_and_files_are_refused(tmp_path, log):
    keep = np.r_[0:500, 520:log.t.size]
    gap = Log(log.t[keep], log.H[keep], log.u[keep])
    with pytest.raises(LogError, match=r"row 501 \(line 502\): column t: .*a gap of 0.021 s"
                                       r" \(20 samples missing\)"):
        read_log(_write(tmp_path, gap))
    (tmp_path / "h.csv").write_text("t,H1,H2,H3,F1,F2,F3\n0,0,0,0,0,0,0\n")
    with pytest.raises(LogError, match="line 1: header .*allowed: exactly t,H1,H2,H3,u1,u2,u3"):
        read_log(tmp_path / "h.csv")
    with pytest.raises(LogError, match="rows; a log needs at least 100"):
        read_log(_write(tmp_path, log.part(0, 50)))
    with pytest.raises(LogError, match="no such log file"):
        read_log(tmp_path / "missing.csv")
    (tmp_path / "log.txt").write_text("x")
    with pytest.raises(LogError, match="unknown log format '.txt'"):
        read_log(tmp_path / "log.txt")


def test_a_log_outside_the_robot_is_refused(tmp_path, robot, log):
    mm = Log(log.t, 1e3 * log.H, log.u, "mm.csv")
    with pytest.raises(LogError, match=r"mm.csv: row 1 \(line 2\): column H1: value [0-9.]+ m is"
                                       r" outside the stroke .*allowed \[0.1, 0.35\] m"):
        check_log(mm, robot.config)
    big = log.u.copy()
    big[300, 2] = 400.0
    with pytest.raises(LogError, match=r"row 301: column u3: value 400 N is outside the drive's"):
        check_log(Log(log.t, log.H, big, "x.parquet"), robot.config)


def test_cli_refuses_a_bad_log_with_status_2(tmp_path, log, capsys):
    bad = _edit(tmp_path, log, 41, 2, "nan")
    out = tmp_path / "out"
    assert main(["identify", str(bad), "--robot", "paper", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "row 42 (line 43): column H2" in err[0]
    assert not out.exists()
    good = _write(tmp_path, log)
    assert main(["identify", str(good), "--robot", "paper", "--out", str(out),
                 "--holdout", "1.5"]) == 2
    assert main(["identify", str(good), "--robot", "paper", "--out", str(out),
                 "--cutoff", "900"]) == 2
    assert not out.exists()


def test_cutoff_from_the_spectrum(robot, log):
    """A 1 um encoder: the noise floor is the quantisation's q^2 / 12 spread over the
    Nyquist band, and the cut-off lies above the motion's frequencies."""
    rng = np.random.default_rng(0)
    q = 1e-6
    H = np.round((log.H + rng.uniform(-0.5, 0.5, 3) * q) / q) * q
    choice = choose_cutoff(H, 1000.0)
    assert choice.noise_floor == pytest.approx(q**2 / 12 / 500.0, rel=0.3)
    assert 2.0 < choice.cutoff < 200.0
    exact = choose_cutoff(log.H, 1000.0)
    assert exact.cutoff > choice.cutoff  # no noise: the filter opens up to rate / 5
    assert exact.cutoff == pytest.approx(200.0)


def test_states_from_encoder_heights(robot, motion, log):
    """Forward kinematics and the zero-phase derivatives reproduce the analytic motion."""
    st = estimate_states(log, robot)
    idx = st.index
    assert idx[0] > 0 and idx[-1] < log.t.size - 1
    # far below the encoder's own resolution (1 um / 0.15 m ~ 7e-6 rad)
    np.testing.assert_allclose(st.q, motion.q[idx], rtol=0, atol=1e-7)
    scale = np.abs(motion.dq).max(axis=0)
    assert np.all(np.abs(st.dq - motion.dq[idx]).max(axis=0) < 1e-4 * scale)
    scale = np.abs(motion.ddq).max(axis=0)
    assert np.all(np.abs(st.ddq - motion.ddq[idx]).max(axis=0) < 1e-3 * scale)
    given = estimate_states(log, robot, cutoff=20.0)
    assert given.cutoff.method == "given" and given.cutoff.cutoff == 20.0
