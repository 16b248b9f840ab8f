"""The package's shape: no import cycles, imports that only go down the layers of
docs/architecture.md, no private names across modules, small modules, a light
``import prs3opt``.

Every module under prs3opt/ (and every test file, for private names) is parsed with ``ast``;
function-level imports count, imports under ``if TYPE_CHECKING:`` (types only) do not.
Importing ``a.b.c`` from outside the package ``a.b`` also runs ``a/b/__init__.py``, so it
counts as an import of ``a.b`` too (a package's ``__init__`` that re-exports its modules
closes a cycle with any module it reaches that imports back into the package).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "prs3opt"
TESTS = ROOT / "tests"

#: Longest module, in lines (the developers' guide).
MAX_LINES = 800

# ---------------------------------------------------------------------------------------------
# Allow-lists: files owned by other branches that still break a rule today. Each entry names
# what it excuses; the lead empties them after merging those branches. Nothing of the OCP,
# model, stream or oracles packages (nor verify, experiment, motion, simulation, workspace) may
# be listed here.
# ---------------------------------------------------------------------------------------------
#: Import edges (importer, imported) left out of the cycle check.
ALLOWED_EDGES: set[tuple[str, str]] = set()
#: Imports up the layers (importer, imported) allowed for now.
ALLOWED_UPWARD: set[tuple[str, str]] = set()
#: (file relative to the project, imported module, private name) allowed for now.
ALLOWED_PRIVATE: set[tuple[str, str, str]] = set()
#: Files allowed over MAX_LINES for now.
ALLOWED_LONG: set[str] = set()


#: The layers of docs/architecture.md, lowest first: a module imports only from its own layer
#: and the layers below. A name covers a module and, for a package, all its modules.
LAYERS = (
    ("foundation", ("prs3opt.exceptions", "prs3opt.interrupts", "prs3opt.diagnostics",
                    "prs3opt.limits", "prs3opt.budgets", "prs3opt.safe_yaml",
                    "prs3opt.config_errors", "prs3opt.config_types", "prs3opt.expressions",
                    "prs3opt.io", "prs3opt.tape",
                    "prs3opt.units", "prs3opt.config", "prs3opt.reference",
                    "prs3opt.exercise", "prs3opt.session_config", "prs3opt.progress",
                    "prs3opt.report_text")),
    ("model", ("prs3opt.model", "prs3opt.drive", "prs3opt.motion", "prs3opt.verify",
               "prs3opt.between_samples")),
    ("planning", ("prs3opt.ocp", "prs3opt.reachability", "prs3opt.jerk_stage",
                  "prs3opt.schedule", "prs3opt.stream",
                  "prs3opt.oracles", "prs3opt.simulation",
                  "prs3opt.workspace", "prs3opt.experiment")),
    ("plans and servo", ("prs3opt.plan", "prs3opt.plan_plots", "prs3opt.servo",
                         "prs3opt.control_plots", "prs3opt.plotting")),
    ("report", ("prs3opt.report",)),
    ("pipeline", ("prs3opt.pipeline",)),
    ("therapy", ("prs3opt.session", "prs3opt.session_trajectory", "prs3opt.session_assembly",
                 "prs3opt.session_diagnosis", "prs3opt.programme")),
    ("writer", ("prs3opt.tables", "prs3opt.outputs")),
    ("identification", ("prs3opt.identification",)),
    ("batch", ("prs3opt.batch",)),
    ("commands", ("prs3opt.cli", "prs3opt.cli_options", "prs3opt")),
)


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement, at any depth, except those under ``if TYPE_CHECKING:``."""
    out: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return out


def _base(node: ast.ImportFrom, importer: str, is_package: bool) -> str:
    """The absolute module an ``from ... import`` names (relative imports resolved)."""
    if not node.level:
        return node.module or ""
    parts = importer.split(".")
    keep = len(parts) - node.level + (1 if is_package else 0)
    return ".".join(parts[:keep] + ([node.module] if node.module else []))


def _known(name: str) -> str | None:
    """The longest prefix of a dotted name that is a prs3opt module, or None."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in MODULES:
            return ".".join(parts[:k])
    return None


def _targets(node: ast.Import | ast.ImportFrom, importer: str,
             is_package: bool) -> list[tuple[str, str | None]]:
    """(module, imported name or None) for every prs3opt module an import statement names."""
    out = []
    if isinstance(node, ast.Import):
        for alias in node.names:
            mod = _known(alias.name)
            if mod:
                out.append((mod, None))
        return out
    base = _base(node, importer, is_package)
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        if sub in MODULES:
            out.append((sub, None))
        elif (mod := _known(base)) is not None:
            out.append((mod, alias.name))
    return out


def _graph() -> dict[str, set[str]]:
    """Import edges among prs3opt's modules, the packages' ``__init__`` included."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for importer, path in MODULES.items():
        is_package = path.name == "__init__.py"
        for node in _imports(ast.parse(path.read_text(), str(path))):
            for target, _name in _targets(node, importer, is_package):
                edges = {target}
                parts = target.split(".")
                for k in range(1, len(parts)):
                    package = ".".join(parts[:k])
                    inside = importer == package or importer.startswith(package + ".")
                    if package in MODULES and not inside:
                        edges.add(package)  # importing a.b.c runs a/b/__init__.py
                graph[importer] |= {e for e in edges if e != importer}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return out


def _layer(module: str) -> int | None:
    """The index in :data:`LAYERS` of a module (its longest listed prefix), or None."""
    best, depth = None, -1
    for k, (_name, members) in enumerate(LAYERS):
        for m in members:
            inside = module == m or (m != "prs3opt" and module.startswith(m + "."))
            if inside and m.count(".") > depth:
                best, depth = k, m.count(".")
    return best


def _private_uses(path: Path) -> list[tuple[str, str]]:
    """(module, name) of every private name a file takes from a prs3opt module: imported
    (``from prs3opt.x import _y``) or reached as an attribute of an imported module
    (``import prs3opt.x as x; x._y``)."""
    tree = ast.parse(path.read_text(), str(path))
    importer = _module_name(path) if path.is_relative_to(PACKAGE) else ""
    is_package = path.name == "__init__.py"
    out: list[tuple[str, str]] = []
    aliases: dict[str, str] = {}
    for node in _imports(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if _known(alias.name) == alias.name:
                    aliases[alias.asname or alias.name] = (alias.name if alias.asname
                                                           else alias.name.split(".")[0])
            continue
        for target, name in _targets(node, importer, is_package):
            if name is None:
                local = next(a.asname or a.name for a in node.names
                             if target.endswith("." + a.name))
                aliases[local] = target
                if target.rsplit(".", 1)[1].startswith("_"):
                    out.append((target.rsplit(".", 1)[0], target.rsplit(".", 1)[1]))
            elif name.startswith("_") and not name.startswith("__") and target != importer:
                out.append((target, name))
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute):
            continue
        chain, value = [node.attr], node.value
        while isinstance(value, ast.Attribute):
            chain.append(value.attr)
            value = value.value
        if not isinstance(value, ast.Name) or value.id not in aliases:
            continue
        dotted = [aliases[value.id], *reversed(chain)]
        # walk down the dotted name while it names modules; the next part is a module's name
        mod = dotted[0]
        for part in dotted[1:]:
            if f"{mod}.{part}" in MODULES:
                mod = f"{mod}.{part}"
                continue
            if part.startswith("_") and not part.startswith("__") and mod != importer:
                out.append((mod, part))
            break
    return sorted(set(out))


def _relative(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


# ---------------------------------------------------------------------------------------------
def test_the_parser_sees_every_kind_of_import(tmp_path) -> None:
    # the helpers themselves, on a module written for the purpose: function-level imports
    # count, TYPE_CHECKING ones do not, relative imports resolve, private names are caught
    src = ("from typing import TYPE_CHECKING\n"
           "if TYPE_CHECKING:\n    from prs3opt.model.robot import Robot\n"
           "def f():\n    from prs3opt.verify import _margin\n    import prs3opt.ocp as o\n"
           "    return o.rows._inf3, o.solve_ocp\n")
    tree = ast.parse(src)
    names = [(n.module, [a.name for a in n.names]) for n in _imports(tree)
             if isinstance(n, ast.ImportFrom)]
    assert ("prs3opt.model.robot", ["Robot"]) not in names
    assert ("prs3opt.verify", ["_margin"]) in names
    probe = tmp_path / "probe.py"
    probe.write_text(src)
    assert _private_uses(probe) == [("prs3opt.ocp.rows", "_inf3"), ("prs3opt.verify", "_margin")]
    rel = ast.parse("from ..rows import block_bounds\nfrom . import condition\n")
    nodes = _imports(rel)
    assert _base(nodes[0], "prs3opt.ocp.transcriptions.bspline", False) == "prs3opt.ocp.rows"
    assert _targets(nodes[1], "prs3opt.ocp.rows", False) == [("prs3opt.ocp.condition", None)]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_layers_cover_packages_and_see_upward_imports() -> None:
    names = [name for name, _members in LAYERS]
    assert names[_layer("prs3opt.ocp.transcriptions.bspline")] == "planning"
    assert names[_layer("prs3opt.model.robot")] == "model"
    assert names[_layer("prs3opt")] == "commands"
    assert _layer("prs3opt.nowhere") is None
    # the pipeline writes through the report layer, not the other way round
    assert _layer("prs3opt.report") < _layer("prs3opt.pipeline")


def test_no_import_cycle() -> None:
    graph = _graph()
    for a, b in ALLOWED_EDGES:
        assert b in graph[a], f"allow-listed edge {a} -> {b} is gone: remove it from the list"
        graph[a].discard(b)
    assert _cycles(graph) == []


def test_every_module_has_a_layer() -> None:
    missing = [m for m in MODULES if _layer(m) is None]
    assert missing == [], (f"modules without a layer: {missing}; add them to LAYERS here and"
                           " to docs/architecture.md")


def test_imports_only_go_down_the_layers() -> None:
    graph = _graph()
    upward = sorted((a, b) for a in graph for b in graph[a]
                    if _layer(a) is not None and _layer(b) is not None
                    and _layer(b) > _layer(a))
    for edge in ALLOWED_UPWARD:
        assert edge in upward, f"allow-listed {edge} goes down now: remove it from the list"
    bad = [(a, LAYERS[_layer(a)][0], b, LAYERS[_layer(b)][0]) for a, b in upward
           if (a, b) not in ALLOWED_UPWARD]
    assert bad == [], f"imports up the layers (importer, its layer, imported, its layer): {bad}"


def test_a_package_init_that_reexports_closes_a_cycle_from_outside() -> None:
    # importing prs3opt.ocp.problem from outside the ocp package runs prs3opt/ocp/__init__.py
    graph = _graph()
    assert "prs3opt.ocp" in graph["prs3opt.plan"]
    assert "prs3opt.ocp.rows" in graph["prs3opt.ocp"]
    # from inside the package it does not (the package is initialised first)
    assert "prs3opt.ocp" not in graph["prs3opt.ocp.rows"]


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")) + sorted(TESTS.glob("*.py")),
                         ids=_relative)
def test_no_private_name_from_another_module(path: Path) -> None:
    rel = _relative(path)
    uses = [u for u in _private_uses(path) if (rel, *u) not in ALLOWED_PRIVATE]
    assert uses == [], f"{rel} uses private names of other modules: {uses}"


def test_the_private_allow_list_is_still_needed() -> None:
    for rel, module, name in ALLOWED_PRIVATE:
        assert (module, name) in _private_uses(ROOT / rel), (rel, module, name)


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=_relative)
def test_no_module_over_800_lines(path: Path) -> None:
    lines = len(path.read_text().splitlines())
    if _relative(path) in ALLOWED_LONG:
        assert lines > MAX_LINES, f"{_relative(path)} is short now: remove it from the list"
        return
    assert lines <= MAX_LINES, f"{_relative(path)} has {lines} lines"


def test_import_prs3opt_is_light() -> None:
    code = ("import sys, prs3opt\n"
            "print(sorted(m for m in ('matplotlib', 'mujoco', 'pandas') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"
