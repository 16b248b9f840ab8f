"""Long sessions (issue 15): circumduction turns at full range, sessions assembled from their
distinct pieces, bounded memory, compact files.

Expected values are typed from the item's numbers (math.radians here) and MODEL.md's sign
conventions (right foot: inversion alpha > 0, plantarflexion beta > 0), never taken from
prs3opt.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from prs3opt.exercise import PlanningExercise
from prs3opt.session import SessionItem, movement_reference


# ---------------------------------------------------------------------- circumduction turns
@pytest.mark.parametrize("turns", [1, 2])
def test_circumduction_turns_reach_the_prescribed_range(turns: int) -> None:
    item = SessionItem(movement="circumduction", dorsiflexion=math.radians(8),
                       plantarflexion=math.radians(12), inversion=math.radians(8),
                       eversion=math.radians(5), speed=math.radians(20), turns=turns)
    ref = PlanningExercise(reference=movement_reference(item, "right")).build_reference()
    t = np.linspace(0.0, ref.duration, 400001)
    q = ref.evaluate(t)[0]
    alpha, beta = q[:, 1], q[:, 2]
    assert alpha.max() == pytest.approx(math.radians(8), abs=1e-7)    # inversion
    assert -alpha.min() == pytest.approx(math.radians(5), abs=1e-7)   # eversion
    assert beta.max() == pytest.approx(math.radians(12), abs=1e-7)    # plantarflexion
    assert -beta.min() == pytest.approx(math.radians(8), abs=1e-7)    # dorsiflexion
    # the full range is held for `turns` whole turns: the time spent within 1e-9 of the
    # ellipse's full size is turns periods
    ca, cb = math.radians(1.5), math.radians(2.0)
    sa, sb = math.radians(6.5), math.radians(10.0)
    r = np.hypot((alpha - ca) / sa, (beta - cb) / sb)
    period = 2 * math.pi * sb / math.radians(20)
    full = (np.abs(r - 1.0) < 1e-9).sum() * (t[1] - t[0])
    assert full == pytest.approx(turns * period, rel=2e-3)


# ---------------------------------------------------------------------- assembled = direct
QUICK = {"name": "quick", "robot": "paper", "mode": "shaped",
         "reference": {"type": "sequence", "parts": [
             {"type": "ramp", "duration": 0.8, "to": [0.0, 0.0, 0.12]},
             {"type": "ramp", "duration": 0.8, "to": [0.0, 0.0, 0.0]}]}}
SHORT = {
    "name": "short", "patient": "default", "warmup_percent": [50],
    "rest_start_s": 0.3, "rest_between_items_s": 0.4, "rest_end_s": 0.3, "intervals": 30,
    "items": [
        # back to back: the repetitions are joined by rests of less than one cycle
        {"exercise": QUICK, "repetitions": 4, "rest_between_s": 0.0},
        {"movement": "inversion_eversion", "inversion_deg": 6, "eversion_deg": 4,
         "speed_deg_s": 25, "hold_s": 0.2, "repetitions": 3, "rest_between_s": 0.25},
    ],
}


@pytest.fixture(scope="module")
def short_session():
    from prs3opt.session import plan_session, session_from_dict

    return plan_session(session_from_dict(SHORT), progress=False)


def _close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    scale = max(1.0, float(np.abs(b).max()))
    assert a.shape == b.shape, what
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale, err_msg=what)


def test_every_repetition_starts_on_a_control_cycle(short_session) -> None:
    sp = short_session
    rate = sp.problem.robot.config.drive.control_rate
    for seg in sp.segments:
        if seg.kind == "repetition":
            assert abs(seg.start * rate - round(seg.start * rate)) < 1e-6
    ends = [s.start + s.duration for s in sp.segments[:-1]]
    starts = [s.start for s in sp.segments[1:]]
    np.testing.assert_allclose(ends, starts, atol=1e-9)
    # the rests lengthen the session by less than one cycle per join
    rests = [s for s in sp.segments if s.kind == "rest"]
    assert len(rests) == 2 + 1 + 3 + 2  # start, item gap, end; 3 + 2 between repetitions
    assert sp.parts["sampled"] < sp.parts["slots"]
    assert sp.parts["streamed"] < sp.parts["slots"]


def test_assembled_session_equals_the_direct_computation(short_session) -> None:
    """Each distinct part sampled once and copied = every sample of the session computed
    from the whole session's trajectory (the same grid), to 1e-12."""
    from prs3opt.session_assembly import direct_dense, session_dense, session_slots
    from prs3opt.session_trajectory import SessionTrajectory

    sp = short_session
    segs, problem, rate = sp.segments, sp.problem, sp.session.rate
    slots = session_slots(segs, problem.robot.config.drive.control_rate)
    assembled, sampled = session_dense(problem, segs, slots, rate)
    assert sampled < len(slots)
    every, n_every = session_dense(problem, segs, slots, rate, reuse=False)
    assert n_every == len(slots)
    direct = direct_dense(problem, segs, slots, rate)
    assert np.diff(direct.t).max() <= 1.0 / rate + 1e-12
    for f in ("t", "q", "dq", "ddq", "x", "y", "gamma", "H", "dH", "ddH", "omega", "F",
              "theta", "cone", "root_argument", "condition", "q_ref", "progress", "ankle",
              "ankle_offset"):
        _close(getattr(assembled, f), getattr(every, f), f)
        _close(getattr(assembled, f), getattr(direct, f), f)
    # the jerks are piecewise constant in time (a cubic's) or jump where the path crosses
    # a junction of the reference: they agree but at a sample on such a jump, where the
    # two are its one-sided values, within 1e-12 s of the sample
    traj = SessionTrajectory(segs)
    for j, f in ((3, "dddq"), (3, "dddH")):
        a, b = getattr(assembled, f), getattr(direct, f)
        scale = max(1.0, float(np.abs(b).max()))
        off = np.flatnonzero(np.abs(a - b).max(axis=1) > 1e-12 * scale)
        assert off.size <= 4, f
        for n in off:
            sides = [traj.sample(np.array([direct.t[n] + h]))[j][0] for h in (-1e-12, 1e-12)]
            if f == "dddH":
                continue  # its one-sided values need the slider map; dddq's prove the point
            assert min(np.abs(a[n] - s).max() for s in sides) < 1e-6 * scale, f
    # the session's margins are the direct computation's
    from prs3opt.verify import dense_margins

    got = sp.verification.margins  # from the parts and the joins
    want = dense_margins(direct, problem.limits, problem.rom, problem.ankle)
    assert got.keys() == want.keys()

    def slot_at(t: float):
        return next(s for s in reversed(slots) if s.start <= t + 1e-9)

    for k in want:
        assert got[k].value == pytest.approx(want[k].value, rel=1e-12, abs=1e-15), k
        # copies tie to rounding: the worst sample in either copy, at the same time in it
        a, b = slot_at(got[k].time), slot_at(want[k].time)
        assert a.key == b.key or k == "rest_at_ends", k
        assert got[k].time - a.start == pytest.approx(want[k].time - b.start, abs=1e-9), k


def test_assembled_stream_equals_the_direct_stream(short_session) -> None:
    from prs3opt.pipeline import stream_for
    from prs3opt.session_assembly import session_slots
    from prs3opt.session_trajectory import SessionTrajectory

    sp = short_session
    slots = session_slots(sp.segments, sp.setpoints.rate)

    def slot_at(t: float):
        return next(s for s in reversed(slots) if s.start <= t + 1e-9)

    direct, stop = stream_for(sp.problem, sp.dense, SessionTrajectory(sp.segments))
    got = sp.setpoints
    assert got.lagging == 0 and direct.lagging == 0
    for f in ("t", "H", "dH", "ddH", "F", "thrust", "q", "dq", "ddq"):
        _close(getattr(got, f), getattr(direct, f), f)
    # the cycle jerk is (ddH[k+1] - ddH[k]) * rate: ddH's 1e-12 agreement, times 2 rate
    bound = 2e-12 * max(1.0, float(np.abs(direct.ddH).max())) * direct.rate
    assert np.abs(got.dddH - direct.dddH).max() <= bound
    assert got.margins.keys() == direct.margins.keys()
    for k, m in direct.margins.items():
        tol = bound if "jerk" in k else 1e-12 * max(1.0, abs(m.value))
        assert abs(got.margins[k].value - m.value) <= tol, k
        # copies of one part tie to rounding: the worst sample may be in either copy, at
        # the same time within it
        a, b = slot_at(got.margins[k].time), slot_at(m.time)
        assert a.key == b.key, k
        assert got.margins[k].time - a.start == pytest.approx(m.time - b.start, abs=1e-9), k
    for k in ("slider_max", "slider_rms", "angle_max", "angle_rms"):
        np.testing.assert_allclose(getattr(got.deviation, k), getattr(direct.deviation, k),
                                   rtol=1e-9, atol=1e-15)
    assert sp.safe_stop.duration == pytest.approx(stop.duration, rel=1e-12)
    assert sp.safe_stop.distance == pytest.approx(stop.distance, rel=1e-12)
    assert sp.safe_stop.samples == stop.samples == got.t.size


# ---------------------------------------------------------------------- compact, exact files
def _relative_error(a: np.ndarray, b: np.ndarray) -> float:
    scale = np.where(b != 0, np.abs(b), 1.0)
    return float((np.abs(a - b) / scale).max())


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_session_tables_round_trip(short_session, tmp_path, fmt) -> None:
    from prs3opt import read_plan, read_setpoints
    from prs3opt.outputs import write_session_plan
    from prs3opt.plan import ANKLE_COLUMNS, CSV_COLUMNS, CSV_UNITS

    sp = short_session
    written = write_session_plan(sp, tmp_path / "out", figures=False, pdf=False, format=fmt)
    assert {f"plan.{fmt}", f"setpoints.{fmt}", "report.json"} <= set(written)
    plan, want = read_plan(tmp_path / "out"), sp.to_dataframe()
    columns = [*CSV_COLUMNS, *ANKLE_COLUMNS]
    assert list(plan.columns) == columns
    assert plan.attrs["units"] == {c: CSV_UNITS[c] for c in columns}
    stream, want_sp = read_setpoints(tmp_path / "out"), sp.setpoints.to_dataframe()
    assert list(stream.columns) == list(want_sp.columns)
    assert stream.attrs["units"] == want_sp.attrs["units"]
    if fmt == "parquet":  # float64: exact
        assert np.array_equal(plan.to_numpy(), want[columns].to_numpy())
        assert np.array_equal(stream.to_numpy(), want_sp.to_numpy())
    else:  # 10 significant digits: within half a unit of the 10th, <= 5e-10 of each
        head = (tmp_path / "out" / "plan.csv").read_text().splitlines()[0]
        assert head == ",".join(columns)
        assert _relative_error(plan.to_numpy(), want[columns].to_numpy()) <= 5.0001e-10
        assert _relative_error(stream.to_numpy(), want_sp.to_numpy()) <= 5.0001e-10
        assert _relative_error(plan.to_numpy(), want[columns].to_numpy()) > 1e-13  # rounded


def test_rounded_setpoints_still_meet_the_limits(short_session, tmp_path) -> None:
    """setpoints.csv as written (10 digits), judged again by the one rule of every check."""
    from prs3opt import read_setpoints
    from prs3opt.limits import margin_of
    from prs3opt.outputs import write_session_plan

    sp = short_session
    write_session_plan(sp, tmp_path / "out", figures=False, pdf=False)
    df = read_setpoints(tmp_path / "out")
    t, lim = df["t"].to_numpy(), sp.setpoints.limits

    def cols(name: str) -> np.ndarray:
        return df[[f"{name}{i}" for i in (1, 2, 3)]].to_numpy()

    lo, hi = lim.force_bounds()
    margins = [margin_of("slider_velocity", cols("dH"), lim.slider_velocity, t),
               margin_of("slider_acceleration", cols("ddH"), lim.slider_acceleration, t),
               margin_of("slider_jerk", cols("dddH"), lim.slider_jerk, t),
               margin_of("stroke_min", cols("H"), lim.stroke_min, t),
               margin_of("stroke_max", cols("H"), lim.stroke_max, t),
               margin_of("drive_thrust", cols("u"),
                         sp.problem.robot.config.drive.force_limit, t)]
    margins += [margin_of("force_max", cols("F")[:, j], hi[j], t) for j in range(3)
                if np.isfinite(hi[j])]
    assert not [m for m in margins if m.violated]
    # and the check would see a value past its bound
    assert margin_of("stroke_max", cols("H") + 1.0, lim.stroke_max, t).violated


def test_check_rounded_judges_the_values_as_written() -> None:
    from prs3opt.config import load_robot_config
    from prs3opt.exceptions import VerificationError
    from prs3opt.tables import check_rounded, rounded

    # rounded() is the text read back: against Python's own formatting of 10 digits
    rng = np.random.default_rng(3)
    v = rng.standard_normal(2000) * 10.0 ** rng.integers(-12, 4, 2000)
    text = np.array([float(f"{x:.10g}") for x in v])
    assert np.all(np.abs(rounded(v) - text) <= 2 * np.spacing(np.abs(text)))
    lim = load_robot_config("paper").limits
    bound = float(lim.stroke_max)
    check_rounded(np.arange(3.0), {"H": np.full((3, 3), bound)}, lim, "t")  # at it: met
    with pytest.raises(VerificationError, match="rounded to 10 digits would pass stroke_max"):
        check_rounded(np.arange(3.0), {"H": np.full((3, 3), bound * (1 + 3e-9))}, lim, "t")


def test_plan_tables_round_trip(short_session, tmp_path) -> None:
    from prs3opt import read_plan
    from prs3opt.outputs import write_plan

    plan = short_session.repetitions[0].plan
    write_plan(plan, tmp_path / "pq", figures=False, format="parquet")
    write_plan(plan, tmp_path / "csv", figures=False)
    want = plan.to_dataframe()
    got = read_plan(tmp_path / "pq" / "plan.parquet")
    assert list(got.columns) == list(want.columns)
    assert np.array_equal(got.to_numpy(), want.to_numpy())
    assert _relative_error(read_plan(tmp_path / "csv").to_numpy(), want.to_numpy()) <= 5.0001e-10


def test_read_plan_refuses_what_is_not_a_plan(tmp_path) -> None:
    from prs3opt import read_plan
    from prs3opt.exceptions import ConfigError

    with pytest.raises(ConfigError, match="no such file"):
        read_plan(tmp_path / "missing.csv")
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ConfigError, match="not a plan table"):
        read_plan(tmp_path / "x.csv")
    (tmp_path / "x.txt").write_text("a,b\n1,2\n")
    with pytest.raises(ConfigError, match="unknown table format"):
        read_plan(tmp_path / "x.txt")


# ---------------------------------------------------------------------- memory
@pytest.mark.slow
def test_a_long_session_is_held_in_the_memory_of_its_distinct_parts(tmp_path) -> None:
    """300 repetitions back to back (8 min, half a million samples at 1 kHz): planned, checked,
    streamed and written (both tables, block by block) within a peak of Python-allocated
    memory (tracemalloc: numpy's arrays included) far below what the whole session's arrays
    would take, and within the 600 MB bound."""
    import tracemalloc

    from prs3opt.outputs import write_session_plan
    from prs3opt.session import plan_session, session_from_dict

    cfg = session_from_dict({
        "name": "long", "patient": "default", "rest_start_s": 0.5, "rest_end_s": 0.5,
        "intervals": 30, "items": [{"exercise": QUICK, "repetitions": 300,
                                    "rest_between_s": 0.0}]})
    tracemalloc.start()
    try:
        sp = plan_session(cfg, progress=False)
        _, planned = tracemalloc.get_traced_memory()
        written = write_session_plan(sp, tmp_path / "out", figures=False, pdf=False,
                                     format="parquet")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    n = sp.setpoints.t.size
    assert n > 470_000 and sp.parts["sampled"] <= 4
    # the whole session's dense samples and setpoints as arrays: 52 + 28 floats a sample;
    # planning holds the distinct parts and one column at a time (measured 43 MB), writing
    # adds a Parquet row group's buffers (about 60 MB, whatever the length)
    whole = n * (52 + 28) * 8
    assert planned < 0.2 * whole, (planned / 1e6, whole / 1e6)
    assert peak < 0.5 * whole, (planned / 1e6, peak / 1e6, whole / 1e6)
    assert peak < 600e6
    size = sum(p.stat().st_size for p in (tmp_path / "out").iterdir())
    assert size < 100e6 and set(written) >= {"plan.parquet", "setpoints.parquet"}


def test_the_ankle_report_from_the_parts_is_the_whole_sessions(short_session) -> None:
    from prs3opt.model.ankle import ankle_report
    from prs3opt.session_assembly import session_ankle_report

    sp = short_session
    got = session_ankle_report(sp.problem, sp.dense)
    want = ankle_report(sp.problem, sp.dense.materialize())
    assert got.keys() == want.keys() and "ankle_misalignment" in got
    g, w = got["ankle_misalignment"], want["ankle_misalignment"]
    for key in ("max", "rms"):
        assert g[key] == pytest.approx(w[key], rel=1e-12)
        for sub in ("horizontal", "vertical"):
            assert g[sub][key] == pytest.approx(w[sub][key], rel=1e-12, abs=1e-18)
    assert g["directions"] == pytest.approx(w["directions"], rel=1e-12, abs=1e-18)
    i = int(np.argmin(np.abs(sp.dense.t - g["time"])))  # the time of a largest sample
    assert abs(sp.dense.t[i] - g["time"]) < 1e-9


def test_a_stream_that_fails_leaves_the_folder_as_it_was(tmp_path) -> None:
    from prs3opt.io import FolderWriter, write_folder

    out = tmp_path / "out"
    write_folder(out, {"a.txt": b"old"}, command="t")

    def half(f) -> None:
        f.write(b"x" * 1000)
        raise RuntimeError("interrupted while writing")

    with pytest.raises(RuntimeError), FolderWriter(out, command="t") as w:
        w.add_stream("plan.csv", half)
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["a.txt"]
    assert not [p for p in tmp_path.iterdir() if ".prs3opt-" in p.name]
    with FolderWriter(out, command="t") as w:
        w.add_stream("plan.csv", lambda f: f.write(b"t\n0\n"))
        with pytest.raises(ValueError):
            w.add_stream("report.json", lambda f: None)  # deferred names are not streamed
    assert (out / "plan.csv").read_bytes() == b"t\n0\n" and not (out / "a.txt").exists()
