"""Progress of long work: one line per phase off a terminal, a live bar on one, on stdout;
nothing on stderr; silent in the Python API unless asked for."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import pytest
import yaml

from prs3opt.cli import main
from prs3opt.progress import Progress, phase, reporting, scope, steps

QUICK = {"name": "quick", "robot": "paper", "patient": "default", "mode": "shaped",
         "reference": {"type": "sequence", "parts": [
             {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.15]},
             {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
         "ocp": {"intervals": 30}}


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _phases(out: str, title: str) -> list[str]:
    """The text of every progress line of ``title`` (the clock stripped)."""
    return [line.split(f"{title}: ", 1)[1] for line in out.splitlines()
            if line.startswith("[") and f"] {title}: " in line]


def test_off_a_terminal_one_line_per_phase_and_per_step() -> None:
    out = io.StringIO()
    with reporting(Progress("work", stream=out)):
        phase("loading")
        with steps("planning", 2) as s:
            s.begin("first")
            phase("solving")            # the step's detail: not a line of its own
            s.begin("second")
        phase("writing")
    lines = out.getvalue().splitlines()
    assert [line.split("] ", 1)[1] for line in lines] == [
        "work: loading", "work: planning 1/2: first", "work: planning 2/2: second",
        "work: writing"]
    assert all(line.startswith("[") and " s] " in line for line in lines)  # the clock
    assert "\r" not in out.getvalue()


def test_on_a_terminal_a_live_bar_that_clears_itself() -> None:
    out = _Terminal()
    with reporting(Progress("work", stream=out)):  # live: stream is a terminal
        phase("loading")
        with steps("jobs", 3) as s:
            s.done("a: ok")
            s.done("b: ok")
    text = out.getvalue()
    assert "\r" in text and "work: loading" in text
    assert "2/3" in text and "b: ok" in text
    assert text.rstrip(" ").endswith("\r")  # the bar is cleared (leave=False)


def test_the_api_is_quiet_unless_asked(capsys) -> None:
    phase("nobody listens")
    with steps("nothing", 2) as s:
        s.begin("x")
    out = io.StringIO()
    with reporting(Progress("work", stream=out)):
        with scope("inner", enabled=False):  # progress=False silences the installed one
            phase("hidden")
        with scope("inner", enabled=True):   # progress=True reports to it
            phase("shown")
    assert "hidden" not in out.getvalue() and "shown" in out.getvalue()
    assert capsys.readouterr() == ("", "")


def test_the_ankles_work_is_a_phase(tmp_path, capsys) -> None:
    """pivot: ankle and anatomical angles map the reference before the feasibility check."""
    path = tmp_path / "ankle.yaml"
    path.write_text(yaml.safe_dump({**QUICK, "name": "ankle", "pivot": "ankle",
                                    "angles": "anatomical"}))
    assert main(["plan", str(path), "--out", str(tmp_path / "out")]) == 0
    phases = _phases(capsys.readouterr().out, "plan ankle")
    wanted = ["setting up ankle", "mapping the foot's anatomical angles to platform poses and"
              " keeping the ankle centre's height (pivot: ankle)",
              "checking that shaped planning can meet every limit"]
    assert [p for p in phases if p in wanted] == wanted, phases


@pytest.fixture()
def quick_file(tmp_path: Path) -> Path:
    path = tmp_path / "quick.yaml"
    path.write_text(yaml.safe_dump(QUICK))
    return path


def test_plan_command_reports_every_phase_on_stdout(quick_file, tmp_path, capsys) -> None:
    assert main(["plan", str(quick_file), "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    phases = _phases(captured.out, "plan quick")
    wanted = ["setting up quick", "checking that shaped planning can meet every limit",
              "solving with IPOPT (round 1)", "verifying every limit at 1 kHz",
              "making the setpoint stream", "drawing the figures", "writing 8 files into"]
    at = [next(i for i, p in enumerate(phases) if p.startswith(w)) for w in wanted]
    assert at == sorted(at), phases  # in that order
    assert not any("pivot" in p or "anatomical" in p for p in phases)  # no ankle work
    # the summary follows the progress
    assert captured.out.splitlines()[-1].startswith("wrote 8 files")  # ankle.png: a patient
    # --no-progress: the summary only
    assert main(["plan", str(quick_file), "--out", str(tmp_path / "out"),
                 "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert _phases(captured.out, "plan quick") == [] and captured.err == ""


def test_plan_command_on_a_terminal_draws_a_live_bar(quick_file, tmp_path, capsys,
                                                     monkeypatch) -> None:
    term = _Terminal()
    monkeypatch.setattr(sys, "stdout", term)
    assert main(["plan", str(quick_file), "--out", str(tmp_path / "out")]) == 0
    text = term.getvalue()
    assert "\rplan quick: solving with IPOPT (round 1)" in text
    assert _phases(text, "plan quick") == []  # no phase lines: the bar instead
    assert capsys.readouterr().err == ""


def test_session_command_reports_every_phase(tmp_path, capsys) -> None:
    session = {"name": "tiny", "patient": "default", "intervals": 30, "warmup_percent": [50],
               "rest_start_s": 0.5, "rest_end_s": 0.5,
               "items": [{"movement": "dorsiflexion_plantarflexion", "dorsiflexion_deg": 6,
                          "plantarflexion_deg": 8, "speed_deg_s": 30, "hold_s": 0.2,
                          "repetitions": 2}]}
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(session))
    assert main(["session", str(path), "--out", str(tmp_path / "out"), "--no-pdf"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    phases = _phases(captured.out, "session tiny")
    wanted = ["checking session tiny",
              "planning repetitions 1/2: item 1 (dorsiflexion / plantarflexion) at 50 %",
              "planning repetitions 2/2: item 1 (dorsiflexion / plantarflexion) at 100 %",
              "joining the repetitions", "verifying the whole session",
              "making the setpoint stream", "drawing the figures and the report (HTML)",
              "writing"]
    at = [next(i for i, p in enumerate(phases) if p.startswith(w)) for w in wanted]
    assert at == sorted(at), phases
    # the inner phases of each repetition are its details, not lines
    assert not any(p.startswith("solving with IPOPT") for p in phases)
    assert "1 items" not in captured.out and "2 repetitions (2 distinct plans)" in captured.out


def test_batch_reports_each_job_as_it_ends(quick_file, tmp_path, capsys) -> None:
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: broken\nreference: [1, 2\n")
    code = main(["batch", str(quick_file), str(broken), "--out", str(tmp_path / "out"),
                 "--workers", "1"])
    captured = capsys.readouterr()
    assert code == 2  # only the broken file fails, on its configuration; the other job runs
    phases = _phases(captured.out, "batch")
    assert phases[0].startswith("2 jobs on local process pool (1 worker)")
    done = [p for p in phases if p.startswith("jobs ")]
    assert len(done) == 2 and done[0].startswith("jobs 1/2 done: ")
    assert any("quick: ok in" in p for p in done) and any("broken: failed" in p for p in done)
    assert captured.err.count("\n") == 1  # the refusal line only
