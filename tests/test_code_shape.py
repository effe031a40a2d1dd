"""The code stays readable in one screen: no function over 80 lines, no class over 250,
in the toolkit and the Gymnasium side."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MOST = {ast.FunctionDef: 80, ast.AsyncFunctionDef: 80, ast.ClassDef: 250}


@pytest.mark.parametrize("package", ["skills", "loki_gym"])
def test_no_function_over_80_lines_and_no_class_over_250(package):
    long = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            most = MOST.get(type(node))
            if most is not None and node.end_lineno - node.lineno + 1 > most:
                where = f"{path.relative_to(ROOT)}:{node.lineno}"
                long.append(f"{where} {node.name} ({node.end_lineno - node.lineno + 1} lines)")
    assert not long, f"over the limit: {long}"
