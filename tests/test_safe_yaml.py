"""The one YAML reader: YAML 1.2 numbers, refusals of what configs never need, in bounded time.

Scalars are compared with ruamel.yaml, an independent YAML 1.2 implementation, and with the
YAML 1.2 core schema's tables typed in (yaml.org/spec/1.2.2, 10.3.2).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from ruamel.yaml import YAML

from prs3opt.config import read_yaml
from prs3opt.exceptions import ConfigError
from prs3opt.safe_yaml import MAX_FILE_BYTES, check_path, load_yaml_file, load_yaml_text

#: YAML 1.2 core schema: text -> value (typed from the spec's tables).
CORE = {
    "1e3": 1000.0, "1E3": 1000.0, "-2.5e-3": -0.0025, "+12.5e-2": 0.125, ".5": 0.5,
    "1.": 1.0, "0.": 0.0, "010": 10, "0o17": 15, "0x1F": 31, "+1": 1, "-0": 0,
    "true": True, "True": True, "TRUE": True, "false": False, "FALSE": False,
    "null": None, "Null": None, "NULL": None, "~": None, "": None,
    "yes": "yes", "no": "no", "on": "on", "off": "off", "y": "y",
    "1:30": "1:30", "e3": "e3", "0x": "0x", "0o8": "0o8", "+0x1F": "+0x1F", "1e": "1e",
}
#: Where ruamel.yaml goes beyond the core schema (a signed hexadecimal): not compared.
RUAMEL_EXTENDS = {"+0x1F"}
#: The YAML 1.1 readings of the same texts that PyYAML's safe_load gives (the trap).
YAML11 = {"1e3": "1e3", "010": 8, "yes": True, "on": True, "1:30": 90}


def _one(text: str):
    return load_yaml_text(f"a: {text}\n", "t.yaml")["a"]


@pytest.mark.parametrize("text", sorted(CORE))
def test_scalars_resolve_by_the_yaml_12_core_schema(text: str) -> None:
    got = _one(text)
    assert got == CORE[text] and type(got) is type(CORE[text])
    if text not in RUAMEL_EXTENDS:  # ruamel.yaml (YAML 1.2) agrees
        ref = YAML(typ="safe", pure=True).load(f"a: {text}\n")["a"]
        assert ref == got and type(ref) is type(got)


def test_pyyaml_would_have_read_these_otherwise() -> None:
    import yaml

    for text, old in YAML11.items():
        assert yaml.safe_load(f"a: {text}\n")["a"] == old != _one(text)


@pytest.mark.parametrize("text", [".inf", "-.inf", ".nan", "1e999"])
def test_non_finite_numbers_are_numbers_the_models_refuse(text: str) -> None:
    v = _one(text)
    assert isinstance(v, float) and not math.isfinite(v)


def test_duplicate_keys_name_both_lines() -> None:
    text = "a: 1\nb:\n  c: 1\n  d: 2\n  c: 3\n"
    with pytest.raises(ConfigError, match=r"t\.yaml: line 5, column 3: duplicate key 'c' at"
                       r" line 5, first given at line 3"):
        load_yaml_text(text, "t.yaml")


@pytest.mark.parametrize("text, what", [
    ("a: &x 1\nb: 2\n", "anchors"), ("a: *x\n", "aliases"),
    ("a: !!python/name:os.system x\n", "tag"), ("a: !!binary aGk=\n", "tag"),
    ("a: !!set {x}\n", "tag"), ("1: x\n", "not a text"), ("[a]: x\n", "not valid YAML|text"),
    ("a: 1\n---\nb: 2\n", "not valid YAML"), ("a: [1\n", "not valid YAML at line 2"),
    ("a: \x07\n", "#x0007"),
])
def test_what_a_config_never_needs_is_refused(text: str, what: str) -> None:
    with pytest.raises(ConfigError, match=what) as info:
        load_yaml_text(text, "t.yaml")
    assert "\n" not in str(info.value)


def test_an_alias_bomb_is_answered_at_once() -> None:
    lines = ["a: &a [" + ", ".join(["lol"] * 10) + "]"]
    for prev, name in zip("abcdefghi", "bcdefghij", strict=True):
        lines.append(f"{name}: &{name} [" + ", ".join([f"*{prev}"] * 10) + "]")
    t0 = time.process_time()
    with pytest.raises(ConfigError, match="anchors"):
        load_yaml_text("\n".join(lines) + "\n", "bomb.yaml")
    assert time.process_time() - t0 < 0.1


@pytest.mark.parametrize("opening, closing", [("[", "]"), ("{a: ", "}")])
def test_deep_nesting_is_answered_quickly_in_one_line(opening: str, closing: str) -> None:
    text = "a: " + opening * 20000 + ("1" if closing == "}" else "") + closing * 20000 + "\n"
    t0 = time.process_time()  # CPU time: the answer is cheap whatever else runs
    with pytest.raises(ConfigError, match="nested deeper than 50 levels") as info:
        load_yaml_text(text, "deep.yaml")
    assert time.process_time() - t0 < 1.0 and "\n" not in str(info.value)
    fifty = "a: " + "[" * 49 + "]" * 49 + "\n"  # 50 levels with the top mapping: accepted
    assert load_yaml_text(fifty, "ok.yaml")["a"] is not None


def test_files_not_utf8_too_large_or_not_files(tmp_path: Path) -> None:
    p = tmp_path / "latin.yaml"
    p.write_bytes(b"name: ok\ndescription: caf\xe9\n")
    with pytest.raises(ConfigError, match=r"byte 0xe9 at byte offset 25 \(line 2\)"):
        load_yaml_file(p)
    bom = tmp_path / "bom.yaml"
    bom.write_bytes(b"\xef\xbb\xbfname: ok\n")
    assert load_yaml_file(bom) == {"name": "ok"}  # a UTF-8 byte order mark is fine
    big = tmp_path / "big.yaml"
    big.write_bytes(b"a: '" + b"x" * MAX_FILE_BYTES + b"'\n")
    with pytest.raises(ConfigError, match="file too large"):
        load_yaml_file(big)
    with pytest.raises(ConfigError, match="is a folder"):
        load_yaml_file(tmp_path)
    with pytest.raises(ConfigError, match="file not found"):
        load_yaml_file(tmp_path / "none.yaml")
    with pytest.raises(ConfigError, match="expected a mapping"):
        p.write_text("- a\n")
        read_yaml(p)


def test_paths_the_file_system_cannot_hold() -> None:
    with pytest.raises(ConfigError, match=r"name too long \(300 bytes"):
        check_path("x" * 296 + ".yml")
    with pytest.raises(ConfigError, match="path too long"):
        check_path("/".join(["d" * 100] * 50))
    with pytest.raises(ConfigError, match="NUL"):
        check_path("a\x00b")
    assert check_path("configs/robot/paper.yaml") == Path("configs/robot/paper.yaml")
