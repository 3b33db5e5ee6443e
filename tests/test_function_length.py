"""The structure docs/architecture.md promises: no function in ``flexid/stages/`` or ``flexid/control/tuning.py``
longer than 60 lines (def to its last line, docstring included): a stage reads, computes and writes through
functions a reader can hold in view."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

FLEXID = Path(__file__).resolve().parents[1] / "flexid"
FILES = sorted((FLEXID / "stages").glob("*.py")) + [FLEXID / "control" / "tuning.py"]
LIMIT = 60


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.relative_to(FLEXID).as_posix())
def test_no_function_is_longer_than_60_lines(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    long = [f"{node.name} (line {node.lineno}): {node.end_lineno - node.lineno + 1} lines" for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > LIMIT]
    assert not long, long
