"""Batch planning: every file into its own folder, failures reported, the others go on."""

from __future__ import annotations

import csv
import json

import pytest
import yaml

from prs3opt.batch import discover, plan_batch
from prs3opt.cli import main
from prs3opt.exceptions import ConfigError
from prs3opt.io import MANIFEST

QUICK = {"name": "quick", "robot": "paper", "patient": "default", "mode": "shaped",
         "reference": {"type": "sequence", "parts": [
             {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.15]},
             {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
         "ocp": {"intervals": 30}}
# holding the home pose needs about 34 N per slider with the default patient: infeasible
WEAK = {**QUICK, "name": "weak", "limits": {"force_max": 10.0}}
BROKEN = {**QUICK, "name": "broken", "repetitons": 2}


@pytest.fixture
def folder(tmp_path):
    d = tmp_path / "in"
    d.mkdir()
    for name, data in (("quick", QUICK), ("weak", WEAK), ("broken", BROKEN)):
        (d / f"{name}.yaml").write_text(yaml.safe_dump(data))
    return d


def test_one_failure_is_reported_and_the_rest_go_on(folder, tmp_path) -> None:
    out = tmp_path / "out"
    result = plan_batch(folder, out, workers=2, progress=False)
    status = {r["name"]: r for r in result.records}
    assert status["quick"]["status"] == "ok"
    assert status["weak"]["status"] == "failed"
    assert status["weak"]["error_type"] == "InfeasiblePlan"
    assert "force_max" in status["weak"]["message"]
    assert status["broken"]["error_type"] == "ConfigError"
    assert "repetitons: unknown key" in status["broken"]["message"]
    assert not result.ok and len(result.failed) == 2
    assert {"plan.csv", "setpoints.csv", "report.json", "report.html"} <= {
        p.name for p in (out / "quick").iterdir()}
    assert not (out / "weak").exists() and not (out / "broken").exists()
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [r["name"] for r in rows] == ["broken", "quick", "weak"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] == 1 and summary["failed"] == 2 and summary["jobs"] == 3
    # the diagnosis travels with the record: the limit, its requirement (N) and the phrase
    weak = next(r for r in summary["records"] if r["name"] == "weak")["diagnosis"]
    assert weak["limit"] == "force_max" and 30.0 < weak["required"] < 40.0
    assert weak["suggestions"][0].startswith("force_max >= ")
    assert f"to plan: {weak['suggestions'][0]}" in status["weak"]["message"]
    # the batch folder is replaced as a whole: a job of an earlier batch leaves no folder
    again = tmp_path / "again.yaml"
    again.write_text(yaml.safe_dump({**QUICK, "name": "again"}))
    plan_batch(again, out, workers=1, progress=False, format="parquet")
    assert {p.name for p in out.iterdir()} == {"again", "summary.csv", "summary.json",
                                                MANIFEST}
    from prs3opt import read_plan

    assert {"plan.parquet", "setpoints.parquet"} <= {p.name for p in (out / "again").iterdir()}
    assert not (out / "again" / "plan.csv").exists()
    assert read_plan(out / "again").shape[0] > 2000
    assert (out / "again" / MANIFEST).is_file() and (out / "again" / "report.json").is_file()
    assert not [p for p in tmp_path.iterdir() if ".prs3opt-" in p.name]


def test_cli_batch_exit_status_and_dask_scheduler(folder, tmp_path, capsys) -> None:
    distributed = pytest.importorskip("dask.distributed")
    # all succeed on a Dask cluster reached by its address: exit 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        code = main(["batch", str(folder / "quick.yaml"), "--out", str(tmp_path / "a"),
                     "--scheduler", cluster.scheduler_address, "--no-progress"])
    assert code == 0
    rep = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert rep["scheduler"].startswith("Dask scheduler tcp://") and rep["ok"] == 1
    # some fail: exit 3 (glob pattern, local process pool)
    capsys.readouterr()
    code = main(["batch", str(folder / "[wb]*.yaml"), "--out", str(tmp_path / "b"),
                 "--workers", "2", "--no-progress"])
    assert code == 3
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [
        f"prs3opt: batch: 2 of 2 plans failed; see {tmp_path / 'b' / 'summary.csv'}"]
    assert "FAILED weak" in captured.out and "FAILED broken" in captured.out
    # nothing matches: a configuration error, exit 2
    assert main(["batch", str(tmp_path / "none*.yaml"), "--out", str(tmp_path / "c")]) == 2


def test_discover_and_patients(folder) -> None:
    assert [p.name for p in discover(folder)] == ["broken.yaml", "quick.yaml", "weak.yaml"]
    with pytest.raises(ConfigError, match="no exercise or session file found"):
        discover(folder / "missing")
    from prs3opt.batch import jobs_for

    jobs = jobs_for(folder / "quick.yaml", patients=["default", "heavy"])
    assert [j.name for j in jobs] == ["quick__default", "quick__heavy"]
    from prs3opt.config import CONFIG_DIR

    jobs = jobs_for(CONFIG_DIR / "programmes" / "three_weeks.yaml")
    assert len(jobs) == 9 and all(j.kind == "session" for j in jobs)


def test_batch_of_only_invalid_files_is_a_configuration_error(folder, tmp_path, capsys) -> None:
    from prs3opt.config import CONFIG_DIR

    robot = tmp_path / "robot.yaml"
    robot.write_text((CONFIG_DIR / "robot" / "paper.yaml").read_text())
    code = main(["batch", str(folder / "broken.yaml"), str(robot), "--out",
                 str(tmp_path / "o"), "--workers", "1", "--no-progress"])
    assert code == 2
    captured = capsys.readouterr()
    assert "FAILED robot" in captured.out and "this is a robot file" in captured.out
    assert "1 worker)" in captured.out
    assert len(captured.err.splitlines()) == 1
