"""The plumbing docs/architecture.md bounds: what a reader must understand before touching a stage stays within
2 100 lines (issue 20: 3 050 at 3c27dcf), and the table of its files there says each file's length as it is.

The files are read from the table, so the drawing and the code cannot drift apart; the table must list every
module of ``flexid/store/`` (a new store module is plumbing too) and the CLI's, the plot processes' and the
stage context's modules."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLEXID = ROOT / "flexid"
BOUND = 2_100
CORE = {"cli.py", "__main__.py", "interrupts.py", "plots/worker.py", "plots/fork_server.py", "stages/__init__.py",
        "stages/pipeline.py"}


def _table() -> dict[str, int]:
    """file -> lines, from the ``| file | lines | file | lines |`` table under docs/architecture.md's "The plumbing"."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    section = text.split("## The plumbing\n", 1)[1].split("\n## ", 1)[0]
    return {name: int(lines) for name, lines in re.findall(r"\| `([\w/.]+\.py)` \| (\d+) ", section)}


def _lines(name: str) -> int:
    return len((FLEXID / name).read_text(encoding="utf-8").splitlines())


def test_the_table_lists_the_plumbing():
    store = {f"store/{p.name}" for p in (FLEXID / "store").glob("*.py") if _lines(f"store/{p.name}")}
    assert set(_table()) == CORE | store


def test_the_table_says_each_files_length():
    wrong = {name: (shown, _lines(name)) for name, shown in _table().items() if _lines(name) != shown}
    assert not wrong, f"docs/architecture.md's plumbing table (shown, actual): {wrong}"


def test_the_plumbing_stays_within_its_bound():
    total = sum(_lines(name) for name in CORE) + sum(_lines(f"store/{p.name}") for p in (FLEXID / "store").glob("*.py"))
    assert total <= BOUND, f"the plumbing is {total} lines, over its bound of {BOUND} (docs/architecture.md)"
