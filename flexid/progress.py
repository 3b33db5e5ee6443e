"""Progress bars for long work: drawn on stderr when it is a terminal, silent otherwise."""

from __future__ import annotations

import sys
from contextlib import contextmanager
from typing import Iterator, Protocol


class Progress(Protocol):
    def update(self, n: int = 1) -> None: ...


class _Silent:
    def update(self, n: int = 1) -> None:
        pass


class _RichBar:
    def __init__(self, bar, task):
        self._bar, self._task = bar, task

    def update(self, n: int = 1) -> None:
        self._bar.advance(self._task, n)


@contextmanager
def progress(total: int, label: str, quiet: bool = False) -> Iterator[Progress]:
    """A bar of ``total`` steps labelled ``label``; ``update(n)`` advances it by ``n``.

    Quiet when ``quiet`` is set or stderr is not a TTY (CI logs, pipes, tests).
    """
    if quiet or sys.stderr is None or not sys.stderr.isatty() or total <= 0:
        yield _Silent()
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeRemainingColumn,
    )
    from rich.progress import Progress as RichProgress

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with RichProgress(*columns, console=Console(stderr=True), transient=True) as bar:
        yield _RichBar(bar, bar.add_task(label, total=total))
