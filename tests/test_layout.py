"""The layout rules of docs/architecture.md, kept by a test: module and function sizes, and no
private name imported from another module (what another module needs is public).

The package, benchmarks and scripts are held to all three rules. The test modules (and their
helper modules, tests/*.py) are held to the module size and import no private names either, from
the package or from the helpers beside them; their functions' size is not checked."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted(p for d in ("ocs_workbench", "benchmarks", "scripts") for p in (ROOT / d).rglob("*.py"))
TESTS = sorted((ROOT / "tests").glob("*.py"))
# modules the tests import by name (pytest puts tests/ on sys.path): not test modules, not conftest
TEST_HELPERS = tuple(p.stem for p in TESTS if not p.stem.startswith("test_") and p.stem != "conftest")
MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 100


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def test_the_package_is_found():
    assert len(SOURCES) > 50 and any(p.name == "pipeline.py" or p.parent.name == "pipeline" for p in SOURCES)


def test_the_tests_are_found():
    names = {p.name for p in TESTS}
    assert {"conftest.py", "test_layout.py"} <= names and len(names) > 20 and "reader_files" in TEST_HELPERS


@pytest.mark.parametrize("path", SOURCES + TESTS, ids=lambda p: str(p.relative_to(ROOT)))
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


def _private_imports(tree: ast.Module, packages: tuple[str, ...] = ("ocs_workbench",)) -> list[str]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.level > 0 or (node.module or "").startswith(packages)):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    out.append(f"from {'.' * node.level}{node.module or ''} import {alias.name} (line {node.lineno})")
    return out


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_function_size_and_private_imports(path):
    tree = _tree(path)
    assert not _long_functions(tree), f"{path.relative_to(ROOT)}: functions over {MAX_FUNCTION_LINES} lines"
    assert not _private_imports(tree), f"{path.relative_to(ROOT)}: private names imported from another module"


@pytest.mark.parametrize("path", TESTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_tests_import_no_private_names(path):
    found = _private_imports(_tree(path), ("ocs_workbench", *TEST_HELPERS))
    assert not found, f"{path.relative_to(ROOT)}: private names imported from another module: {found}"


def test_the_checks_find_what_they_look_for():
    body = "\n".join(["def f():"] + ["    x = 1"] * MAX_FUNCTION_LINES)
    tree = ast.parse(body + "\nfrom .model import _Problem, Public\nfrom ocs_workbench.io import _x\n")
    assert _long_functions(tree) == [f"f ({MAX_FUNCTION_LINES + 1} lines, line 1)"]
    assert [s.split(" (")[0] for s in _private_imports(tree)] == [
        "from .model import _Problem",
        "from ocs_workbench.io import _x",
    ]
    helper = ast.parse("from reader_files import _columns, message\nfrom reader_files import message as _m\n")
    assert _private_imports(helper) == []
    assert [s.split(" (")[0] for s in _private_imports(helper, ("reader_files",))] == [
        "from reader_files import _columns"
    ]
