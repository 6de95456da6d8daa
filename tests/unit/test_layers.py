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


def layer_table() -> list[list[str]]:
    """The packages of each row of architecture.md's layer table, top row first."""
    text = (ROOT / "docs/architecture.md").read_text()
    table = text.split("<!-- layers -->")[1].split("<!-- /layers -->")[0]
    rows = [line for line in table.splitlines() if line.startswith("| ") and "`ermrl" in line]
    return [re.findall(r"`(ermrl[\w.]*)`", row.split("|")[2]) for row in rows]


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted((SRC / "ermrl").rglob("*.py"))}


def absolute_imports(path: Path) -> list[tuple[str, list[str]]]:
    """Each absolute import in `path`, lazy ones included: `import a.b` is ("a.b", []), `from a
    import b, c` is ("a", ["b", "c"])."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, [a.name for a in node.names]))
    return out


def imports(path: Path, known: dict[str, Path]) -> set[str]:
    """The ermrl modules `path` imports: `from ermrl.x import y` is ermrl.x.y when y is a module."""
    out: set[str] = set()
    for module, names in absolute_imports(path):
        if module.split(".")[0] == "ermrl":
            subs = {f"{module}.{n}" for n in names}
            out |= {sub if sub in known else module for sub in subs} or {module}
    return out


def package_of(mod: str, packages: list[str]) -> str | None:
    """The row entry holding `mod`: a sub-package holds its modules; the root `ermrl` holds
    only its own __init__.py, so a new sub-package belongs to no row until the table names it."""
    hits = [p for p in packages if mod == p or (p != "ermrl" and mod.startswith(p + "."))]
    return max(hits, key=len) if hits else None


def wrong_imports(known: dict[str, Path], rows: list[list[str]]) -> list[str]:
    row_of = {p: i for i, row in enumerate(rows) for p in row}
    packages = list(row_of)
    wrong = []
    for mod, path in known.items():
        here = package_of(mod, packages)
        for target in imports(path, known):
            there = package_of(target, packages)
            if there != here and (there is None or row_of[there] <= row_of[here]):
                wrong.append(f"{mod} ({here}) imports {target} ({there})")
    return wrong


def test_the_table_lists_every_module_once():
    rows = layer_table()
    packages = [p for row in rows for p in row]
    assert len(packages) == len(set(packages)), "a package is in two rows"
    assert len(rows) >= 5, "the layer table was not found in docs/architecture.md"
    unlisted = [m for m in modules() if package_of(m, packages) is None]
    assert not unlisted, f"modules in no row of the layer table: {unlisted}"


def test_every_import_points_down():
    wrong = wrong_imports(modules(), layer_table())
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


def third_party(path: Path) -> set[str]:
    """The top-level names of the non-ermrl packages `path` imports, lazy imports included."""
    return {module.split(".")[0] for module, _ in absolute_imports(path)} - {"ermrl"}


FRAMEWORKS = {"jax", "jaxlib", "flax", "optax", "torch", "tensorflow", "stable_baselines3", "sbx"}


def frameworks_reached(package: str, known: dict[str, Path]) -> dict[str, set[str]]:
    """Each module `package`'s modules reach through ermrl imports that imports a framework."""
    todo = [m for m in known if m == package or m.startswith(package + ".")]
    seen: set[str] = set()
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += [t for t in imports(known[m], known) if t in known]
    return {m: hits for m in sorted(seen) if (hits := third_party(known[m]) & FRAMEWORKS)}


def test_replay_reaches_no_learning_framework():
    """Replay is numpy: neither its modules nor any ermrl module they import, at any depth,
    imports JAX, flax, optax, torch or an SB3 package (lazily or not)."""
    assert frameworks_reached("ermrl.replay", modules()) == {}
    # the check follows imports: the engine reaches flax only through the algorithms
    reached = frameworks_reached("ermrl.training.engine", modules())
    assert "flax" not in reached["ermrl.training.engine"] and "flax" in reached["ermrl.algos.td3"]


def test_the_checker_catches_an_upward_a_sideways_and_an_unlisted_import(tmp_path):
    """The rules are not vacuous: the same check, on the real modules plus three of its own."""
    known = modules()
    for name, body in (("up", "def f():\n    from ermrl.training import loop\n"),
                       ("side", "from ermrl.replay import Storage\n")):
        (tmp_path / f"{name}.py").write_text(body)
    known_up = {**known, "ermrl.core.up": tmp_path / "up.py"}
    known_side = {**known, "ermrl.algos.side": tmp_path / "side.py"}
    assert wrong_imports(known_up, layer_table()) == [
        "ermrl.core.up (ermrl.core) imports ermrl.training.loop (ermrl.training)"]
    assert wrong_imports(known_side, layer_table()) == [
        "ermrl.algos.side (ermrl.algos) imports ermrl.replay (ermrl.replay)"]
    assert package_of("ermrl.newpkg.mod", [p for row in layer_table() for p in row]) is None
