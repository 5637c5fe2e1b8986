"""The layout rules of docs/architecture.md, kept by a test: module and function sizes, and no
private name imported from another module (what another module needs is public)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted(p for d in ("ocs_workbench", "benchmarks", "scripts") for p in (ROOT / d).rglob("*.py"))
MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 100


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def test_the_package_is_found():
    assert len(SOURCES) > 50 and any(p.name == "pipeline.py" or p.parent.name == "pipeline" for p in SOURCES)


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_module_size(path):
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_MODULE_LINES, f"{path.relative_to(ROOT)}: {n} lines > {MAX_MODULE_LINES}"


def _long_functions(tree: ast.Module) -> list[str]:
    return [
        f"{node.name} ({node.end_lineno - node.lineno + 1} lines, line {node.lineno})"
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
    ]


def _private_imports(tree: ast.Module) -> list[str]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.level > 0 or (node.module or "").startswith("ocs_workbench")):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    out.append(f"from {'.' * node.level}{node.module or ''} import {alias.name} (line {node.lineno})")
    return out


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_function_size_and_private_imports(path):
    tree = _tree(path)
    assert not _long_functions(tree), f"{path.relative_to(ROOT)}: functions over {MAX_FUNCTION_LINES} lines"
    assert not _private_imports(tree), f"{path.relative_to(ROOT)}: private names imported from another module"


def test_the_checks_find_what_they_look_for():
    body = "\n".join(["def f():"] + ["    x = 1"] * MAX_FUNCTION_LINES)
    tree = ast.parse(body + "\nfrom .model import _Problem, Public\nfrom ocs_workbench.io import _x\n")
    assert _long_functions(tree) == [f"f ({MAX_FUNCTION_LINES + 1} lines, line 1)"]
    assert [s.split(" (")[0] for s in _private_imports(tree)] == [
        "from .model import _Problem",
        "from ocs_workbench.io import _x",
    ]
