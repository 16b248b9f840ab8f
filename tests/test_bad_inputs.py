"""The bad-input corpus: every file or option a user can get wrong is refused cleanly.

Each case runs the command line in-process (``prs3opt.cli.main``) and asserts the exit
status (2: configuration), exactly one line on stderr (no traceback, no "internal error"),
and an output folder left byte for byte as it was (it is pre-filled with an earlier run's
output, manifest included).
Where the message must say something specific (the key, a line number, a hint, the robot's
value) the case gives a pattern. A few cases run through a subprocess to prove the real
exit status and stderr.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

from prs3opt.cli import main
from prs3opt.config import CONFIG_DIR
from prs3opt.io import write_folder

ROOT = Path(__file__).resolve().parents[1]
SENTINEL = b"an earlier run's file: must survive every refusal\n"

EXERCISE = {
    "robot": "paper", "patient": "default", "mode": "shaped",
    "reference": {"type": "sequence", "parts": [
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.1]},
        {"type": "ramp", "duration": 1.0, "to": [0.0, 0.0, 0.0]}]},
    "ocp": {"intervals": 30},
}
MOTION = {"robot": "paper", "motion": {"duration": 2.0, "samples": 201,
                                       "alpha": "0.1*sin(pi*t)"}}
PATIENT = {"name": "p", "side": "right",
           "range_of_motion": {"dorsiflexion_deg": 20, "plantarflexion_deg": 50,
                               "inversion_deg": 35, "eversion_deg": 15}}
SESSION = {"name": "s", "patient": "default", "intervals": 30, "items": [
    {"movement": "dorsiflexion_plantarflexion", "dorsiflexion_deg": 5,
     "plantarflexion_deg": 8, "speed_deg_s": 20, "repetitions": 1}]}
ROBOT = yaml.safe_load((CONFIG_DIR / "robot" / "paper.yaml").read_text())
#: The paper robot's hardware limits (configs/robot/paper.yaml), typed in, and a looser value.
LOOSER = {"force_min": (-250, -300), "force_max": (250, 400), "stroke_min": (0.1, 0.05),
          "stroke_max": (0.35, 0.4), "slider_velocity": (0.25, 1.0),
          "slider_acceleration": (3, 10.0), "slider_jerk": (60, 100.0),
          "platform_speed": (3, 5.0), "link_angle_max": (1, 1.2),
          "spherical_cone": (0.8, 1.0), "condition_max": (20, 30.0)}
#: The limits whose session/command-line keys carry a unit (value above in rad or rad/s).
ANGULAR = {"platform_speed": "_rad_s", "link_angle_max": "_rad", "spherical_cone": "_rad"}


def _set(base: dict, changes: dict) -> dict:
    """A deep copy of base with dotted keys set (None deletes with DROP)."""
    data = copy.deepcopy(base)
    for dotted, value in changes.items():
        *parents, last = dotted.split(".")
        node = data
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node.setdefault(key, {})
        if value is DROP:
            del node[last]
        elif isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return data


DROP = object()


def _file(tmp: Path, name: str, content: dict | str | bytes) -> str:
    p = tmp / "in" / name
    p.parent.mkdir(exist_ok=True)
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content if isinstance(content, str)
                     else yaml.safe_dump(content, sort_keys=False))
    return str(p)


def _out(tmp: Path) -> str:
    return str(tmp / "out")


def plan(content: dict | str | bytes, *extra: str) -> Callable[[Path], list[str]]:
    return lambda t: ["plan", _file(t, "ex.yaml", content), "--out", _out(t), *extra]


def session(content: dict | str | bytes, *extra: str) -> Callable[[Path], list[str]]:
    return lambda t: ["session", _file(t, "s.yaml", content), "--out", _out(t),
                      "--no-pdf", "--no-progress", *extra]


def patient_plan(content: dict | str) -> Callable[[Path], list[str]]:
    def build(t: Path) -> list[str]:
        p = _file(t, "patient.yaml", content)
        return ["plan", _file(t, "ex.yaml", {**EXERCISE, "patient": p}), "--out", _out(t)]
    return build


def robot_ws(content: dict | str) -> Callable[[Path], list[str]]:
    return lambda t: ["workspace", _file(t, "robot.yaml", content), "--out", _out(t),
                      "--points", "5"]


def args(*argv: str) -> Callable[[Path], list[str]]:
    return lambda t: [a.replace("{out}", _out(t)) for a in argv]


def ex(**changes) -> dict:
    return _set(EXERCISE, {k.replace("__", "."): v for k, v in changes.items()})


def se(**changes) -> dict:
    return _set(SESSION, {k.replace("__", "."): v for k, v in changes.items()})


PLAN_EX = str(CONFIG_DIR / "exercises" / "circumduction.yaml")
SESSION_FILE = str(CONFIG_DIR / "sessions" / "default.yaml")
GOOD = yaml.safe_dump(EXERCISE, sort_keys=False)
N = GOOD.count("\n") + 1  # the first line after GOOD

CASES: list = []


def case(name: str, build: Callable[[Path], list[str]], pattern: str | None = None,
         code: int = 2, marks=()) -> None:
    CASES.append(pytest.param(build, code, pattern, id=name, marks=marks))


# ---------------------------------------------------------------------- YAML itself
case("dup-key-top", plan(GOOD + "mode: track\n"),
     rf"line {N}, column 1: duplicate key 'mode' at line {N}, first given at line 3")
case("dup-key-limits", plan(GOOD + "limits:\n  force_max: 30\n  force_max: 250\n"),
     rf"duplicate key 'force_max' at line {N + 2}, first given at line {N + 1}")
case("dup-key-flow", plan(GOOD + "rest: {start: 1, start: 2}\n"), "duplicate key 'start'")
case("alias", plan(GOOD + "a: &x 1\nb: *x\n"), "anchors")
case("alias-only", plan(GOOD + "speed_limit: *x\n"), "alias")
case("merge-key", plan(GOOD + "rest:\n  <<: {start: 1}\n"), r"rest\.<<: unknown key")
case("alias-bomb", plan(
    "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n"
    + "".join(f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n"
              for p, c in zip("abcdefgh", "bcdefghi", strict=True))), "anchors")
case("deep-list", plan("robot: " + "[" * 20000 + "]" * 20000 + "\n"), "nested deeper than 50")
case("deep-map", plan("robot: " + "{a: " * 20000 + "1" + "}" * 20000 + "\n"),
     "nested deeper than 50")
case("not-utf8", plan(GOOD.encode() + b"name: caf\xe9\n"),
     rf"not UTF-8 text: byte 0xe9 at byte offset {len(GOOD) + 9} \(line {N}\)")
case("utf16", plan(GOOD.encode("utf-16")), "not UTF-8")
case("nul-byte", plan(GOOD + "name: a\x00b\n"), "not valid YAML.*#x0000")
case("tab-indent", plan("robot: paper\nreference:\n\ttype: hold\n"), "not valid YAML")
case("unclosed", plan("robot: [paper\n"), r"not valid YAML at line 2")
case("two-documents", plan(GOOD + "---\nrobot: paper\n"), "not valid YAML")
case("python-tag", plan(GOOD + "name: !!python/object/apply:os.system [ls]\n"), "tag")
case("binary-tag", plan(GOOD + "name: !!binary aGVsbG8=\n"), "tag")
case("set-tag", plan(GOOD + "name: !!set {a, b}\n"), "tag")
case("timestamp-tag", plan(GOOD + "name: !!timestamp 2024-01-01\n"), "tag")
case("int-key", plan(GOOD + "1: one\n"), "not a text")
case("bool-key", plan(GOOD + "true: yes\n"), "not a text")
case("empty-file", plan(""), "expected a mapping.*empty file")
case("scalar-top", plan("just text\n"), "expected a mapping.*str")
case("list-top", plan("- robot\n- paper\n"), "expected a mapping.*list")
case("too-large", plan(GOOD + "description: '" + "x" * 1_000_100 + "'\n"), "file too large")
case("yaml11-bool-is-text", plan(ex(ocp__screening="yes")), r"ocp\.screening")
case("yaml11-sexagesimal-is-text", plan(GOOD + "rest: {start: 1:30}\n"),
     r"rest\.start: Input should be a number, not a text")

# ---------------------------------------------------------------------- paths
case("missing-file", args("plan", "no_such_exercise.yaml", "--out", "{out}"), "not found")
case("folder-as-file", lambda t: ["plan", str(t), "--out", _out(t)], "is a folder")
case("name-300", args("plan", "a" * 300 + ".yaml", "--out", "{out}"), "name too long")
case("bare-name-300", args("plan", "b" * 300, "--out", "{out}"), "name too long")
case("path-5000", args("plan", "/".join(["d" * 200] * 25) + ".yaml", "--out", "{out}"),
     "path too long")
case("through-a-file", lambda t: ["plan", _file(t, "f.yaml", GOOD) + "/x.yaml", "--out",
                                  _out(t)], "not found")
case("dangling-symlink", lambda t: ["plan", _symlink(t), "--out", _out(t)], "not found")
case("dev-null", args("plan", "/dev/null", "--out", "{out}"), "not found|regular")
case("empty-name", args("plan", "", "--out", "{out}"), "empty name")
case("robot-missing", plan(ex(robot="no_such_robot")), "robot.*not found")
case("patient-missing", plan(ex(patient="no_such_patient")), "patient.*not found")
case("robot-name-300", plan(ex(robot="r" * 300)), "too long")
case("unreadable", lambda t: ["plan", _unreadable(t), "--out", _out(t)], "cannot read",
     marks=pytest.mark.skipif(os.geteuid() == 0, reason="root reads every file"))


def _symlink(t: Path) -> str:
    (t / "in").mkdir(exist_ok=True)
    link = t / "in" / "link.yaml"
    link.symlink_to(t / "in" / "nowhere.yaml")
    return str(link)


def _unreadable(t: Path) -> str:
    p = _file(t, "secret.yaml", GOOD)
    os.chmod(p, 0)
    return p


# ---------------------------------------------------------------------- numbers are strict
for name, value, pattern in (
    ("true", True, "not a boolean"), ("text", "10", "not a text"), ("nan", float("nan"), "finite"),
    ("inf", float("inf"), "finite"), ("1e300", 1e300, "duration budget"),
    ("negative", -1.0, "greater than 0"), ("zero", 0, "greater than 0"),
    ("list", [1, 2], "number"), ("null", None, "number"),
):
    case(f"duration-{name}", plan(ex(reference={"type": "hold", "duration": value})),
         r"reference\.duration: .*" + pattern)
case("duration-yaml-true", plan(GOOD.replace("duration: 1.0", "duration: true", 1)),
     "not a boolean")
case("duration-1e999", plan(GOOD.replace("duration: 1.0", "duration: 1e999", 1)), "finite")
case("rest-2e4", plan(ex(rest={"start": 2e4})), r"rest\.start: .*duration budget")
case("rest-negative", plan(ex(rest={"between": -1})), r"rest\.between")
case("rest-unknown", plan(ex(rest={"middle": 1})), r"rest\.middle: unknown key.*allowed")
case("repetitions-x-duration", plan(ex(repetitions=1000, reference={
    "type": "hold", "duration": 100.0})), "repetitions: the exercise .* duration budget")
case("repetitions-1001", plan(ex(repetitions=1001)), "repetitions")
case("repetitions-fraction", plan(ex(repetitions=2.5)), "whole number")
case("repetitions-true", plan(ex(repetitions=True)), "not a boolean")
case("repetitions-text", plan(ex(repetitions="3")), "not a text")
case("cycles-budget", plan(ex(reference={"type": "sine", "amplitude": [0, 0, 0.1],
                                          "period": 100.0, "cycles": 1000})),
     "cycles x period .* duration budget")
case("period-zero", plan(ex(reference={"type": "sine", "amplitude": [0, 0, 0.1],
                                        "period": 0})), "period")
case("fade-too-long", plan(ex(reference={"type": "sine", "amplitude": [0, 0, 0.1],
                                          "period": 2, "fade": 5})), "fade")
case("parts-budget", plan(ex(reference={"type": "sequence", "parts": [
    {"type": "hold", "duration": 0.01} for _ in range(1001)]})), "parts")
case("parts-empty", plan(ex(reference={"type": "sequence", "parts": []})), "parts")
case("samples-budget", plan(ex(verify={"rate": 1e6}, rest={"start": 60})), "samples budget")
case("verify-rate-low", plan(ex(verify={"rate": 10})), r"verify\.rate: .*check rate budget")
case("intervals-3", plan(ex(ocp={"intervals": 3})),
     r"ocp\.intervals: 3 is outside the intervals budget of 10 \.\. 4000")
case("intervals-0", plan(ex(ocp={"intervals": 0})), r"ocp\.intervals")
case("intervals-negative", plan(ex(ocp={"intervals": -5})), r"ocp\.intervals")
case("intervals-million", plan(ex(ocp={"intervals": 1000000})), r"intervals budget")
case("intervals-text", plan(ex(ocp={"intervals": "100"})), "not a text")
case("screening-int", plan(ex(ocp={"screening": 1})), r"ocp\.screening")
case("max-iter-zero", plan(ex(ocp={"max_iter": 0})), r"ocp\.max_iter")
case("tolerance-negative", plan(ex(ocp={"tolerance": -1e-8})), r"ocp\.tolerance")
case("hessian-bad", plan(ex(ocp={"hessian": "newton"})), r"ocp\.hessian")
case("speed-limit-deg", plan(ex(speed_limit=40)), r"speed_limit: .*did you mean 0\.698")
case("speed-limit-bool", plan(ex(speed_limit=True)), "not a boolean")
case("pose-degrees", plan(ex(reference={"type": "ramp", "duration": 1.0, "to": [0, 0, 30]})),
     r"beta = 30 rad .*did you mean 0\.5236")
case("pose-mm", plan(ex(reference={"type": "ramp", "duration": 1.0, "to": [10, 0, 0]})),
     r"z = 10 m .*\(10 mm\)")
case("semi-axes-degrees", plan(ex(reference={"type": "circumduction", "semi_axes": [10, 12],
                                              "period": 4})), "rad is not an ankle angle")
case("pose-length", plan(ex(reference={"type": "ramp", "duration": 1.0, "to": [0, 0]})),
     r"reference\.to")
case("amplitude-nan", plan(ex(reference={"type": "sine", "amplitude": [0, float("nan"), 0],
                                          "period": 2})), "finite")
case("name-too-long", plan(ex(name="n" * 200)), "name")
case("name-multiline", plan(ex(name="a\nb")), "name")
case("description-long", plan(ex(description="d" * 20000)), "description")
case("reference-list", plan(ex(reference=[1, 2])), "reference")
case("reference-type", plan(ex(reference={"type": "spiral", "duration": 1})), "spiral")
case("typo-top", plan(ex(repetitons=2)), r"repetitons: unknown key.*did you mean 'repetitions'")
case("typo-nested", plan(ex(reference={"type": "sine", "amplitude": [0, 0, 0.1],
                                        "perid": 2})), r"reference\.perid.*did you mean 'period'")
case("typo-ramp", plan(ex(reference={"type": "ramp", "duration": 1, "too": [0, 0, 0]})),
     r"reference\.too: unknown key.*did you mean 'to'")
case("mode-bad", plan(ex(mode="fast")), r"mode: .*'track'")
case("motion-and-reference", plan({**EXERCISE, **MOTION}), "motion: or reference:")
case("expression-injection", plan(ex(reference={
    "type": "expression", "duration": 1, "alpha": "__import__('os').system('true')"})),
     "__import__")
case("expression-unknown-name", plan(ex(reference={
    "type": "expression", "duration": 1, "alpha": "omega*t"})), "omega")
case("expression-log-t", plan(ex(reference={"type": "expression", "duration": 1,
                                             "alpha": "0.1*log(t)"})),
     r"reference\.alpha: '0\.1\*log\(t\)' is not finite at t = 0 s")
case("expression-sqrt", plan(ex(reference={"type": "expression", "duration": 2,
                                           "beta": "0.1*sqrt(t - 1)"})), "not finite")
case("wrench-1-over-t", patient_plan({**PATIENT, "wrench": {"force": ["1/t", 0, 0]}}),
     r"wrench\.force\[0\]: '1/t' is not finite at t = 0 s")
case("wrench-later", patient_plan({**PATIENT, "wrench": {"moment": [0, "log(1.5 - t)", 0]}}),
     r"wrench\.moment\[1\]: .* not finite at t = 1\.5")
case("motion-wrench", lambda t: ["simulate", _file(t, "m.yaml", {
    **MOTION, "patient": _file(t, "p.yaml", {**PATIENT, "wrench": {"force": [0, 0, "1/t"]}})}),
    "--out", _out(t)], r"wrench\.force\[2\]: '1/t' is not finite")
case("expression-bool", plan(ex(reference={"type": "expression", "duration": 1,
                                            "alpha": True})), "not a boolean")

# ---------------------------------------------------------------------- limits only tighten
for key, (hard, loose) in LOOSER.items():
    shown = f"{hard:g}"
    case(f"exercise-loosens-{key}", plan(ex(limits={key: loose})),
         rf"limits\.{key}: .* would loosen the robot's hardware limit {key} = {shown}\b"
         rf".*paper\.yaml: limits\.{key}")
    case(f"exercise-drops-{key}", plan(ex(limits={key: None})),
         rf"limits\.{key}: null would drop the robot's hardware limit {key} = {shown}\b")
    flag = key + ANGULAR.get(key, "")
    case(f"cli-loosens-{key}", args("plan", PLAN_EX, "--out", "{out}", "--limit",
                                    f"{flag}={loose}"),
         rf"command line: --limit {flag}: .* would loosen .* {key} = {shown}\b")
case("exercise-stroke-1e308", plan(ex(limits={"stroke_min": -1.0e308})), "would loosen")
case("exercise-per-slider", plan(ex(limits={"force_max": [200, 260, 200]})),
     r"\[200, 260, 200\] N would loosen")
case("exercise-force-length", plan(ex(limits={"force_max": [200, 200]})), "three numbers")
case("exercise-force-inverted", plan(ex(limits={"force_min": 10, "force_max": 5})),
     "force_min = 10 N must be less than force_max")
case("exercise-limit-typo", plan(ex(limits={"force_maximum": 100})),
     r"limits\.force_maximum: unknown key.*did you mean 'force_max'")
case("exercise-limit-bool", plan(ex(limits={"force_max": True})), "not a boolean")
case("session-loosens-force", session(se(limits={"force_max": 400})),
     r"s\.yaml: limits\.force_max: 400 N would loosen .* = 250 N")
case("session-loosens-speed", session(se(limits={"platform_speed_deg_s": 400})),
     r"limits\.platform_speed_deg_s: 400 deg/s would loosen .* = 3 rad/s = 171\.887 deg/s")
case("session-loosens-cone", session(se(limits={"spherical_cone_deg": 60})),
     r"limits\.spherical_cone_deg: 60 deg would loosen")
case("session-drops-condition", session(se(limits={"condition_max": None})), "would drop")
case("session-bare-speed-limit", session(se(limits={"platform_speed": 1.0})), "has no unit")
case("session-item-loosens", session(se(items=[{"exercise": ex(limits={"slider_jerk": 100})}])),
     r"items\[0\]\.exercise\.limits\.slider_jerk: 100 m/s\^3 would loosen")
case("session-cli-loosens", args("session", SESSION_FILE, "--out", "{out}", "--limit",
                                 "force_max=300"), "would loosen .* = 250 N")

# ---------------------------------------------------------------------- the patient's units
for name, rom, pattern in (
    ("bare-deg", {"dorsiflexion": 10}, r"dorsiflexion: 10 has no unit.*did you mean"
                                        r" dorsiflexion_deg: 10\?"),
    ("bare-rad", {"dorsiflexion": 0.349066}, r"did you mean dorsiflexion_deg: 20 "),
    ("deg-is-rad", {"dorsiflexion_deg": 0.35}, r"dorsiflexion_deg: .* 2 deg \(got 0\.35 deg\)"),
    ("rad-is-deg", {"dorsiflexion_deg": DROP, "dorsiflexion_rad": 10},
     r"dorsiflexion_rad: .* 1\.5708 rad \(got 10 rad\)"),
    ("deg-120", {"plantarflexion_deg": 120}, r"90 deg \(got 120 deg\)"),
    ("both-units", {"eversion_deg": 15, "eversion_rad": 0.26}, "not both"),
    ("wrong-kind", {"inversion_deg_s": 30}, r"inversion_deg_s: unknown key.*'inversion_deg'"),
    ("typo", {"dorsiflection_deg": 20}, r"did you mean 'dorsiflexion_deg'"),
    ("text", {"eversion_deg": "fifteen"}, "expected a finite number of degrees"),
    ("working-percent", {"working_fraction": 80}, r"did you mean 0\.8"),
):
    case(f"patient-{name}", patient_plan(_set(PATIENT, {f"range_of_motion.{k}": v
                                                        for k, v in rom.items()})), pattern)
case("patient-negative-mass", patient_plan({**PATIENT, "payload": {
    "mass": -1.5, "inertia": [0.001, 0.006, 0.006]}}), r"payload\.mass")
case("patient-side", patient_plan({**PATIENT, "side": "middle"}), "side")
case("patient-as-exercise", args("plan", str(CONFIG_DIR / "patients" / "default.yaml"),
                                 "--out", "{out}"), "this is a patient file")
case("patient-dup-key", patient_plan(yaml.safe_dump(PATIENT) + "side: left\n"),
     "duplicate key 'side'")
# the ankle (docs/ankle.md): lengths in m, axes' angles with their unit, the patient's limit
case("patient-ankle-centre-mm", patient_plan({**PATIENT, "ankle": {"centre": [0, 0, 80]}}),
     r"ankle\.centre\[2\]: 80 m is not an ankle position.*did you mean 0\.08 \(80 mm\)")
case("patient-ankle-centre-and-height", patient_plan(
    {**PATIENT, "ankle": {"centre": [0, 0, 0.08], "height": 0.09}}), "not both")
case("patient-ankle-axis-bare", patient_plan(
    {**PATIENT, "ankle": {"axes": {"subtalar": {"inclination": 42}}}}),
     r"inclination: 42 has no unit.*did you mean inclination_deg: 42\?")
case("patient-misalignment-mm", patient_plan(
    {**PATIENT, "limits": {"ankle_misalignment_max": 25}}), r"did you mean 0\.025 \(25 mm\)")
case("patient-limits-force", patient_plan({**PATIENT, "limits": {"force_max": 100}}),
     r"limits\.force_max: unknown key.*allowed: ankle_misalignment_max")
case("exercise-pivot-without-patient", plan(ex(pivot="ankle", patient=DROP)),
     "pivot: ankle: needs a patient")
case("exercise-angles-unknown", plan(ex(patient="default", angles="degrees")), "angles")
case("robot-misalignment", robot_ws(_set(ROBOT, {"limits.ankle_misalignment_max": 0.02})),
     "the ankle's misalignment is the patient's limit")

# ---------------------------------------------------------------------- sessions
case("session-bare-speed", session(se(**{"items.0.speed": 20, "items.0.speed_deg_s": DROP})),
     r"items\[0\]\.speed: 20 has no unit.*did you mean speed_deg_s: 20\?")
case("session-speed-rad-s-15", session(se(**{"items.0.speed_deg_s": DROP,
                                              "items.0.speed_rad_s": 15})),
     r"items\[0\]\.speed_rad_s: .* 6\.28319 rad/s \(got 15 rad/s\)")
case("session-speed-1000", session(se(**{"items.0.speed_deg_s": 1000})), "360 deg/s")
case("session-bare-speed-limit-15", session(se(speed_limit=15)),
     r"speed_limit: 15 has no unit.*speed_limit_deg_s: 15\?")
case("session-bare-warmup", session(se(warmup=[0.5, 0.75])),
     r"did you mean warmup_percent: \[50, 75\]")
case("session-warmup-150", session(se(warmup_percent=[150])), r"warmup_percent\[0\]")
case("session-warmup-many", session(se(warmup_percent=[50] * 25)), "warmup")
case("session-no-items", session(se(items=[])), "items")
case("session-101-items", session(se(items=[dict(SESSION["items"][0]) for _ in range(101)])),
     "items")
case("session-reps-1001", session(se(**{"items.0.repetitions": 1001})), "repetitions")
case("session-hold-1e5", session(se(**{"items.0.hold_s": 1e5})), "duration budget")
case("session-rest-bool", session(se(rest_between_items_s=True)), "not a boolean")
case("session-beyond-working", session(se(**{"items.0.dorsiflexion_deg": 30})),
     r"items\[0\]\.dorsiflexion_deg: 30 deg is beyond the patient's working limit of 16 deg")
case("session-beyond-90", session(se(**{"items.0.plantarflexion_deg": 100})), "90 deg")
case("session-typo", session(se(**{"items.0.speeds_deg_s": 20})),
     r"items\[0\]\.speeds_deg_s: unknown key.*'speed_deg_s'")
case("session-movement-typo", session(se(**{"items.0.movement": "dorsiflexion"})),
     "movement")
case("session-both-kinds", session(se(**{"items.0.exercise": "circumduction"})), "exactly one")
case("session-exercise-missing", session(se(items=[{"exercise": "no_such_exercise"}])),
     r"items\[0\]\.exercise: .*not found")
case("session-too-long", session(se(**{"items.0.repetitions": 200, "items.0.hold_s": 30})),
     "items: the session .* duration budget")
case("session-intervals-3", session(se(intervals=3)), "intervals")
case("session-rate-10", session(se(rate=10)), "rate")
case("session-robot-missing", session(se(robot="no_such_robot")), "robot.*not found")
case("session-patient-missing", session(se(patient="no_such_patient")), "patient.*not found")
case("session-as-exercise", args("plan", SESSION_FILE, "--out", "{out}"),
     r"this is a session file, not an exercise file: .*prs3opt session")
case("exercise-as-session", args("session", PLAN_EX, "--out", "{out}"),
     r"this is an exercise file, not a session file: .*prs3opt plan")
case("programme-as-session", args("session", str(CONFIG_DIR / "programmes" / "three_weeks.yaml"),
                                  "--out", "{out}"), "this is a programme file")
case("programme-as-exercise", args("plan", str(CONFIG_DIR / "programmes" / "three_weeks.yaml"),
                                   "--out", "{out}"), r"programme file.*prs3opt batch")
case("session-inline-bad", session(se(items=[{"exercise": ex(ocp={"intervals": 2})}])),
     r"items\[0\]\.exercise\.ocp\.intervals")

# ---------------------------------------------------------------------- robot files
for name, changes, pattern in (
    ("control-rate-1e-9", {"drive.control_rate": 1e-9},
     r"drive\.control_rate: 1e-09 Hz is outside the control rate budget of 100 \.\. 100000 Hz"),
    ("control-rate-text", {"drive.control_rate": "fast"}, "not a text"),
    ("sensor-rate-zero", {"drive.sensor_rate": 0}, r"drive\.sensor_rate"),
    ("gravity-negative", {"gravity": -9.81}, "gravity"),
    ("stroke-inverted", {"limits.stroke_min": 0.4}, "stroke_min"),
    ("link-negative", {"geometry.link_length": -0.25}, r"geometry\.link_length"),
    ("condition-half", {"limits.condition_max": 0.5}, "condition_max"),
    ("force-two", {"limits.force_max": [250, 250]}, "three numbers"),
    ("mass-bool", {"masses.platform": True}, "not a boolean"),
    ("typo", {"geometry.link_lenght": 0.25}, r"did you mean 'link_length'"),
    ("name-long", {"name": "r" * 500}, "name"),
):
    case(f"robot-{name}", robot_ws(_set(ROBOT, changes)), pattern)
case("robot-as-session", args("workspace", SESSION_FILE, "--out", "{out}"),
     "this is a session file, not a robot file")

# ---------------------------------------------------------------------- motion files
case("motion-samples-budget", lambda t: ["kinematics", _file(t, "m.yaml", _set(
    MOTION, {"motion.samples": 10**8})), "--out", _out(t)], "samples")
case("motion-duration-1e300", lambda t: ["simulate", _file(t, "m.yaml", _set(
    MOTION, {"motion.duration": 1e300})), "--out", _out(t)], "duration budget")
case("reference-to-kinematics", args("kinematics", PLAN_EX, "--out", "{out}"),
     "takes a motion file")
case("reference-to-validate", args("validate", PLAN_EX, "--out", "{out}"),
     "takes a motion file")

# ---------------------------------------------------------------------- options
for value, pattern in (("3", "3 is outside the intervals budget of 10 \\.\\. 4000"),
                       ("0", "got 0"), ("-5", "got -5"), ("1000000", "4000"),
                       ("abc", "not a text"), ("true", "not a boolean"),
                       ("2.5", "whole number")):
    case(f"plan-intervals-{value}", args("plan", PLAN_EX, "--out", "{out}", "--intervals",
                                         value), "--intervals: .*" + pattern)
case("session-option-intervals", args("session", SESSION_FILE, "--out", "{out}",
                                      "--intervals", "3"), "--intervals")
case("batch-intervals", args("batch", PLAN_EX, "--out", "{out}", "--intervals", "0"),
     "--intervals")
case("servo-intervals", args("servo", PLAN_EX, "--out", "{out}", "--intervals", "-1"),
     "--intervals")
case("mode-bad", args("plan", PLAN_EX, "--out", "{out}", "--mode", "fast"), "invalid choice")
for value, pattern in (("0", "greater than or equal to 1"), ("-1", "got -1"),
                       ("100000", "256"), ("many", "not a text")):
    case(f"workers-{value}", args("batch", PLAN_EX, "--out", "{out}", "--workers", value),
         "--workers: .*" + pattern)
case("scheduler-bad", args("batch", PLAN_EX, "--out", "{out}", "--scheduler", "not an address"),
     "--scheduler")
case("batch-patient-missing", args("batch", PLAN_EX, "--out", "{out}", "--patient", "nobody"),
     "--patient nobody: .*not found")
case("batch-nothing", args("batch", "no_such_folder/*.yaml", "--out", "{out}"), "no exercise")
for flag, value, pattern in (("--z", "nan", "not a text"), ("--z", ".nan", "finite"),
                             ("--z", "5", "less than or equal to 1"), ("--z", "1e400", "finite"),
                             ("--points", "2", "3"), ("--points", "1000000", "1001"),
                             ("--points", "abc", "not a text"), ("--extent", "0", "greater"),
                             ("--extent", "-1", "greater"), ("--extent", "true", "boolean"),
                             ("--extent", "10", "1\\.5708 \\(got 10\\)")):
    case(f"workspace{flag}-{value}", args("workspace", "paper", "--out", "{out}", flag, value),
         f"{flag}: .*{pattern}")
for item, pattern in (("force_max", "KEY=VALUE"), ("=3", "KEY=VALUE"),
                      ("force_max=[1,", "not valid YAML"),
                      ("force_maximum=100", "did you mean 'force_max'"),
                      ("platform_speed=0.5", "has no unit"),
                      ("platform_speed_deg_s=fast", "expected a finite number"),
                      ("force_max=true", "not a boolean"), ("force_max=nan", "not a text")):
    case(f"limit-{item}", args("plan", PLAN_EX, "--out", "{out}", "--limit", item), pattern)
case("limit-twice", args("plan", PLAN_EX, "--out", "{out}", "--limit", "force_max=100",
                         "--limit", "force_max=90"), "given twice")
case("out-empty", args("plan", PLAN_EX, "--out", ""), "empty path")
case("out-name-300", args("plan", PLAN_EX, "--out", "o" * 300), "name too long")
case("out-missing", args("plan", PLAN_EX), "required")
case("unknown-option", args("plan", PLAN_EX, "--out", "{out}", "--fast"), "unrecognized")
case("no-command", args(), "required")
case("unknown-command", args("optimise", PLAN_EX), "invalid choice")
case("mjcf-patient-missing", args("export-mjcf", "paper", "--out", "{out}/m.xml", "--patient",
                                  "nobody"), "not found")
# a file cannot say it was read from elsewhere: the loader records its source
case("source-exercise", plan(ex(source="elsewhere.yaml")), "source: unknown key")
case("source-patient", patient_plan({**PATIENT, "source": "x"}), "source: unknown key")
case("source-robot", robot_ws({**ROBOT, "source": "x"}), "source: unknown key")
case("source-session", session(se(source="x")), "source: unknown key")
# the writer branch refuses an --out that is a file or lies under one, before any work
case("out-is-a-file", lambda t: ["plan", PLAN_EX, "--out", _file(t, "f.txt", "x")])
case("out-under-a-file", lambda t: ["plan", PLAN_EX, "--out", _file(t, "f.txt", "x") + "/o"])
# a setpoint stream that fails its re-check names the limit, with exit 3: here the drive's
# thrust, which no plan bounds (a drive rated below what the exercise needs). (The case that
# stood here, `slider_acceleration: 0.1`, now plans: its Ruckig failure was Ruckig's
# round-off piling up cycle by cycle; tests/test_nominal_limits.py runs it.)
case("stream-drive-thrust", lambda t: ["plan", _file(t, "ex.yaml", {
    **EXERCISE, "robot": _file(t, "robot.yaml", _set(ROBOT, {"drive.force_limit": 30.0}))}),
    "--out", _out(t)], r"drive_thrust at t = .* beyond it by", code=3)


def _old_output(out: Path) -> dict[str, bytes]:
    """Fill ``out`` with an earlier run's complete output (prs3opt's, with its manifest) and
    return its snapshot: a refusal must leave it exactly as it is."""
    write_folder(out, {"plan.csv": SENTINEL, "report.json": b"{}\n"}, command="plan")
    return _snapshot(out)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code if isinstance(exc.code, int) else 2
    out, err = capsys.readouterr()
    return code, out, err


def test_the_corpus_is_large() -> None:
    assert len(CASES) >= 150


@pytest.mark.parametrize(("build", "code", "pattern"), CASES)
def test_bad_input_is_refused_in_one_line_and_writes_nothing(
    build, code: int, pattern: str | None, tmp_path: Path, capsys, monkeypatch
) -> None:
    import re

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    before = _old_output(out)
    argv = build(tmp_path)
    t0 = time.process_time()  # CPU time: a loaded machine does not stretch it
    got, _stdout, err = _run(argv, capsys)
    cpu = time.process_time() - t0
    assert got == code, err
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert "Traceback" not in err and "internal error" not in err
    if pattern is not None:
        assert re.search(pattern, err), err
    assert _snapshot(out) == before
    assert cpu < 5.0  # refused before any work (planning takes CPU seconds to minutes)


# ---------------------------------------------------------------------- through a process
SUBPROCESS = [
    ("dup-key", GOOD + "mode: track\n", [], "duplicate key 'mode'"),
    ("alias-bomb", "a: &a [lol, lol]\nb: &b [*a, *a, *a]\nc: &c [*b, *b, *b]\n", [], "anchors"),
    ("deep", "robot: " + "[" * 20000 + "]" * 20000 + "\n", [], "nested deeper"),
    ("intervals", GOOD, ["--intervals", "3"], "--intervals"),
    ("loosen", yaml.safe_dump(ex(limits={"force_max": 400})), [], "would loosen"),
]


@pytest.mark.parametrize(("text", "extra", "pattern"), [s[1:] for s in SUBPROCESS],
                         ids=[s[0] for s in SUBPROCESS])
def test_a_real_process_exits_2_with_one_line(tmp_path: Path, text: str, extra: list[str],
                                              pattern: str) -> None:
    path = tmp_path / "ex.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    before = _old_output(out)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    res = subprocess.run([sys.executable, "-m", "prs3opt.cli", "plan", str(path), "--out",
                          str(out), *extra], capture_output=True, text=True, env=env,
                         timeout=120, cwd=ROOT)
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and pattern in res.stderr, res.stderr
    assert res.stdout == ""
    assert _snapshot(out) == before


# ---------------------------------------------------------------------- budgets fit therapy
@pytest.mark.parametrize("reps, minutes", [((100, 100, 50), (20, 35)),
                                           ((200, 200, 200), (50, 90))])
def test_long_sessions_are_within_the_budgets(monkeypatch, reps, minutes) -> None:
    """Sessions of half an hour and of an hour (issue 15's) pass every budget: planning is
    reached (stopped there), nothing is refused."""
    import prs3opt.session as sm
    from prs3opt.exercise import reference_duration

    class Reached(Exception):
        pass

    def stop(*_a, **_k):
        raise Reached

    data = yaml.safe_load(Path(SESSION_FILE).read_text())
    for item, n in zip(data["items"], reps, strict=True):
        item["repetitions"] = n
    cfg = sm.session_from_dict(data, file="long.yaml")
    total = sum(n * reference_duration(sm.movement_reference(item, "right"))
                for item, n in zip(cfg.items, reps, strict=True))
    assert minutes[0] * 60 < total < minutes[1] * 60
    monkeypatch.setattr(sm, "plan_exercise", stop)
    with pytest.raises(Reached):
        sm.plan_session(cfg, progress=False)
