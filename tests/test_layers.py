"""The layers point one way: sortenv <- solvers <- benchmarks, and no benchmark imports another.

Every module's imports are read from its source (``ast``, function-level imports included, relative
imports resolved), so an import hidden in a function body counts as much as one at the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sortenv", "solvers", "benchmarks")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> list[tuple[int, str]]:
    """``(line, imported module)`` for every import in the file; ``from pkg import name`` also
    yields ``pkg.name`` (it may be a submodule)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
    return out


def violation(importer: str, imported: str) -> str | None:
    """Why ``importer`` must not import ``imported`` (``None``: allowed)."""
    top, top_i = importer.split(".")[0], imported.split(".")[0]
    if top == "sortenv" and top_i in ("solvers", "benchmarks"):
        return "the env layer (sortenv) imports nothing of the solvers or the benchmarks"
    if top == "solvers" and top_i == "benchmarks":
        return "the solver layer imports no benchmark (the installed wheel has none)"
    if top == "benchmarks" and top_i == "benchmarks":
        parts = imported.split(".")
        if len(parts) >= 2 and parts[1] != "_common" and importer.split(".")[:2] != parts[:2]:
            return "a benchmark imports no other benchmark, only benchmarks._common (shared code goes to the library)"
    return None


def _files():
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def test_the_layers_point_one_way():
    bad = []
    for path in _files():
        importer = _module_name(path)
        for line, imported in imports_of(path):
            why = violation(importer, imported)
            if why:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {imported}: {why}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("importer,imported,allowed", [
    ("sortenv.team", "solvers.agents", False),
    ("sortenv.mujoco.base", "benchmarks._common", False),
    ("solvers.method", "sortenv.team", True),
    ("solvers.cli", "benchmarks.solo_vs_team", False),
    ("benchmarks.solo_vs_team", "benchmarks._common", True),
    ("benchmarks.render_demo", "benchmarks.physics_throughput", False),
    ("benchmarks.rl_baselines", "solvers.method", True),
    ("benchmarks", "benchmarks", True),
])
def test_the_rule_itself(importer, imported, allowed):
    assert (violation(importer, imported) is None) == allowed


def test_function_level_and_relative_imports_are_seen(tmp_path, monkeypatch):
    pkg = tmp_path / "sortenv"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    f = pkg / "x.py"
    f.write_text("from . import task\n\ndef g():\n    from solvers.agents import ExpertAgent\n    import benchmarks._common\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    found = {m for _, m in imports_of(f)}
    assert {"sortenv.task", "solvers.agents", "solvers.agents.ExpertAgent", "benchmarks._common"} <= found


def test_no_library_function_is_longer_than_60_lines():
    import ast

    long = []
    for path in sorted((ROOT / "sortenv").rglob("*.py")) + sorted((ROOT / "solvers").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > 60:
                long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)")
    assert long == [], long
