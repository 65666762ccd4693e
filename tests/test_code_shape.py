"""The code stays easy to read: no function in src/ longer than 100 lines, train.py within 400."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
LONGEST = 100  # lines per function, decorators and docstring included
TRAIN_PY_LINES = 400


def _functions(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
            assert node.end_lineno is not None
            yield node.name, node.end_lineno - first + 1


def test_no_function_in_src_is_longer_than_100_lines():
    files = sorted(SRC.rglob("*.py"))
    assert len(files) > 10
    too_long = [
        f"{path.relative_to(SRC)}:{name} ({lines} lines)"
        for path in files
        for name, lines in _functions(path)
        if lines > LONGEST
    ]
    assert not too_long, too_long


def test_train_py_stays_short():
    assert len((SRC / "dqnrepro" / "train.py").read_text().splitlines()) <= TRAIN_PY_LINES
