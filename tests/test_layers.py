"""Imports only point down (docs/architecture.md): every flexid module imports modules of lower layers only.

The layers are read from docs/architecture.md's table, so the drawing and the code cannot drift apart; a
cycle (two units importing each other, as plots/sweep.py and sweep/ once did) is an upward import too.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _layers() -> dict[str, int]:
    """unit -> layer from the ``| layer | units |`` table of docs/architecture.md (higher imports lower)."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    layers = {}
    for level, units in re.findall(r"^\| (\d+) \| ([^|]+) \|", text, re.M):
        for unit in re.findall(r"`([a-z_]+)`", units):
            layers[unit] = int(level)
    return layers


def _imports() -> set[tuple[str, str, str]]:
    """(importing unit, imported unit, file) for every ``flexid.<unit>`` import, at module level or in a function."""
    package = ROOT / "flexid"
    units = {p.stem if p.is_file() else p.name for p in package.iterdir() if p.suffix == ".py" or (p / "__init__.py").exists()}
    found = set()
    for path in package.rglob("*.py"):
        rel = path.relative_to(package)
        unit = rel.parts[0].removesuffix(".py")
        if unit == "__init__":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "flexid":
                parts = node.module.split(".")
                names = [parts[1]] if len(parts) > 1 else [a.name for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name.split(".")[1] for a in node.names if a.name.startswith("flexid.")]
            found |= {(unit, name, rel.as_posix()) for name in names if name in units and name != unit}
    return found


def test_every_unit_has_a_layer():
    layers = _layers()
    assert {u for u, _v, _f in _imports()} | {v for _u, v, _f in _imports()} <= set(layers), set(layers)


def test_imports_point_down_only():
    layers = _layers()
    upward = sorted(f"{f}: {u} (layer {layers[u]}) imports {v} (layer {layers[v]})"
                    for u, v, f in _imports() if layers.get(u, 99) <= layers.get(v, -1))
    assert not upward, "\n".join(upward)


def test_flexid_imports_itself_by_absolute_names_only():
    """The layer checks read ``flexid.<unit>`` names; a relative import (``from ..settings import Config``) would pass
    them unseen, so there is none."""
    relative = sorted(f"{path.relative_to(ROOT)}:{node.lineno}" for path in (ROOT / "flexid").rglob("*.py")
                      for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
                      if isinstance(node, ast.ImportFrom) and node.level > 0)
    assert not relative, relative
