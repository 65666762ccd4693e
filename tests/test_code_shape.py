"""The code stays easy to read: no function in src/, analysis/ or benchmarks/ longer than 100 lines,
train.py within 400."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
CAPPED = ("src", "analysis", "benchmarks")  # the project's code; tests/ and examples/ are not
LONGEST = 100  # lines per function, decorators and docstring included
TRAIN_PY_LINES = 400


def _functions(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
            assert node.end_lineno is not None
            yield node.name, node.end_lineno - first + 1


def test_no_function_in_the_project_is_longer_than_100_lines():
    files = sorted(path for folder in CAPPED for path in (ROOT / folder).rglob("*.py"))
    for folder in CAPPED:
        assert any(path.is_relative_to(ROOT / folder) for path in files), folder
    assert len(files) > 10
    too_long = [
        f"{path.relative_to(ROOT)}:{name} ({lines} lines)"
        for path in files
        for name, lines in _functions(path)
        if lines > LONGEST
    ]
    assert not too_long, too_long


def test_train_py_stays_short():
    assert len((SRC / "dqnrepro" / "train.py").read_text().splitlines()) <= TRAIN_PY_LINES
