"""read_plan / read_table on files another writer made or that were damaged: one ConfigError
line each, never another exception; every column a float64."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from prs3opt.exceptions import ConfigError
from prs3opt.tables import read_plan, read_table


def _table(metadata: bytes | None = None, t: list | None = None) -> pa.Table:
    tab = pa.table({"t": t if t is not None else [0.0, 0.001], "progress": [0.0, 1.0]})
    return tab.replace_schema_metadata({b"prs3opt": metadata}) if metadata is not None else tab


@pytest.mark.parametrize("metadata", [b"[1, 2]", b'{"units": [1]}', b'{"units": {"t": 3}}',
                                      b"\xff\xfe", b"{not json"])
def test_foreign_metadata_gives_the_documented_units(tmp_path, metadata):
    path = tmp_path / "plan.parquet"
    pq.write_table(_table(metadata), path)
    df = read_plan(path)
    assert df.attrs["units"]["t"] == "s"  # the plan's documented unit, not the metadata's
    assert df["t"].tolist() == [0.0, 0.001]


def test_integer_columns_are_read_as_float(tmp_path):
    path = tmp_path / "plan.parquet"
    pq.write_table(pa.table({"t": [0, 1], "progress": [0, 1]}), path)
    df = read_plan(path)
    assert all(d == np.float64 for d in df.dtypes)


def test_a_text_column_is_refused(tmp_path):
    path = tmp_path / "plan.parquet"
    pq.write_table(_table(t=["a", "b"]), path)
    with pytest.raises(ConfigError, match=r"column t \(string\); allowed: numbers"):
        read_plan(path)


@pytest.mark.parametrize("content", [b"", b"t,progress\n", b"PAR1 not a parquet file"])
def test_a_damaged_parquet_file_is_refused(tmp_path, content):
    path = tmp_path / "plan.parquet"
    path.write_bytes(content)
    with pytest.raises(ConfigError, match="cannot be read as a table") as err:
        read_plan(tmp_path)
    assert "\n" not in str(err.value)


def test_an_unknown_format_is_named_once(tmp_path):
    path = tmp_path / "plan.yaml"
    path.write_text("t: 1\n")
    with pytest.raises(ConfigError) as err:
        read_table(path)
    assert str(err.value) == f"{path}: unknown table format '.yaml'; allowed: .csv, .parquet"


def test_auto_format_counts_the_setpoint_rows_too(tmp_path, monkeypatch, capsys):
    """At a control rate above the check's 1 kHz the setpoint table is the longer one:
    ``auto`` must not write it as a CSV longer than a spreadsheet opens."""
    import yaml

    from prs3opt import tables
    from prs3opt.cli import main

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    text = (root / "configs/robot/paper.yaml").read_text()
    assert "control_rate: 1000.0" in text
    robot = tmp_path / "fast.yaml"
    robot.write_text(text.replace("control_rate: 1000.0", "control_rate: 4000.0"))
    exercise = tmp_path / "quick.yaml"
    exercise.write_text(yaml.safe_dump({
        "name": "quick", "robot": str(robot), "patient": "default", "mode": "shaped",
        "reference": {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.1]},
        "ocp": {"intervals": 20}}))
    monkeypatch.setattr(tables, "AUTO_CSV_ROWS", 2500)  # plan ~1000 rows, setpoints ~4000
    assert main(["plan", str(exercise), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    assert capsys.readouterr().err == ""
    names = {p.name for p in (tmp_path / "o").iterdir()}
    assert {"plan.parquet", "setpoints.parquet"} <= names, names
    assert tables.read_plan(tmp_path / "o").shape[0] <= 2500
    assert tables.read_setpoints(tmp_path / "o").shape[0] > 2500
