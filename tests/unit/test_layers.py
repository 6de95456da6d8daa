"""The package's layers as docs/architecture.md draws them: every import in src/ermrl (lazy ones
inside functions included) points to the importer's own package or to a layer below, no two
modules import each other even through others, and the size limits hold."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"
MAX_MODULE, MAX_CLASS = 300, 160


def layer_table() -> list[list[str]]:
    """The packages of each row of architecture.md's layer table, top row first."""
    text = (ROOT / "docs/architecture.md").read_text()
    table = text.split("<!-- layers -->")[1]
    rows = [line for line in table.splitlines() if line.startswith("| ") and "`ermrl" in line]
    return [re.findall(r"`(ermrl[\w.]*)`", row.split("|")[2]) for row in rows]


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted((SRC / "ermrl").rglob("*.py"))}


def imports(path: Path, known: dict[str, Path]) -> set[str]:
    """The ermrl modules `path` imports: `from ermrl.x import y` is ermrl.x.y when y is a module."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "ermrl"}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.split(".")[0] == "ermrl":
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in known else node.module)
    return out


def package_of(mod: str, packages: list[str]) -> str | None:
    hits = [p for p in packages if mod == p or mod.startswith(p + ".")]
    return max(hits, key=len) if hits else None


def test_the_table_lists_every_module_once():
    rows = layer_table()
    packages = [p for row in rows for p in row]
    assert len(packages) == len(set(packages)), "a package is in two rows"
    assert len(rows) >= 5, "the layer table was not found in docs/architecture.md"
    unlisted = [m for m in modules() if package_of(m, packages) is None]
    assert not unlisted, f"modules in no row of the layer table: {unlisted}"


def test_every_import_points_down():
    rows = layer_table()
    row_of = {p: i for i, row in enumerate(rows) for p in row}
    packages = list(row_of)
    known = modules()
    wrong = []
    for mod, path in known.items():
        here = package_of(mod, packages)
        for target in imports(path, known):
            there = package_of(target, packages)
            if there != here and row_of[there] <= row_of[here]:
                wrong.append(f"{mod} ({here}) imports {target} ({there})")
    assert not wrong, "imports that do not point down the layer table:\n" + "\n".join(wrong)


def test_no_import_circle():
    known = modules()
    graph = {m: {t for t in imports(p, known) if t in known and t != m} for m, p in known.items()}
    # a package's __init__ is imported before its modules: a module importing its own package's
    # __init__ (which imports it back) is a circle too
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                pytest.fail("import circle: " + " -> ".join([*path[path.index(t):], t]))
            if t not in state:
                visit(t)
        path.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_sizes():
    too_long = []
    for mod, path in modules().items():
        text = path.read_text()
        n = len(text.splitlines())
        if n > MAX_MODULE:
            too_long.append(f"module {mod}: {n} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > MAX_CLASS:
                too_long.append(f"class {mod}.{node.name}: {node.end_lineno - node.lineno + 1}")
    assert not too_long, f"over {MAX_MODULE} lines a module or {MAX_CLASS} a class: {too_long}"


def test_the_checker_catches_an_upward_import(tmp_path):
    """The rule is not vacuous: a core module importing the training layer is caught."""
    rows = layer_table()
    row_of = {p: i for i, row in enumerate(rows) for p in row}
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from ermrl.training import loop\n")
    targets = imports(bad, modules())
    assert targets == {"ermrl.training.loop"}
    there = package_of("ermrl.training.loop", list(row_of))
    assert row_of[there] < row_of["ermrl.core"]
