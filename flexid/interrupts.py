"""Ctrl-C, SIGTERM and SIGHUP that no library can swallow.

The CLI's handler (:func:`flexid.cli.main`) raises ``KeyboardInterrupt`` wherever the main thread
happens to be. Code that catches broadly can lose it there: in 1 of 40 to 60 trials a SIGHUP sent
within 0.1 s after ``flexid run`` printed "simulate: running" ended in exit 0, the whole run done;
the handler had fired while numpy imported ``numpy.random._generator`` (the initialisation of an
extension module), and the exception went no further. So the handler also records the request
here, and the stages check it where stopping is safe: :func:`flexid.stages.run_stage` before a
stage starts, :meth:`flexid.stages.StageContext.output` before a stage commits, and the CLI before
it reports success. An interrupt can be delayed by a library, never lost.
"""

from __future__ import annotations

_requested: list[int] = []

#: what the CLI says when a stop took effect after the command's last commit
AFTER_LAST_COMMIT = "the stop took effect after the last commit; what ran is committed"


def not_committed(what: str) -> str:
    """The interruption message for a stage (``what``) whose previous artifacts are untouched."""
    return f"{what} was not committed; its previous artifacts (if any) are unchanged"


def request(signum: int) -> None:
    """Record that signal ``signum`` asked the command to stop (called by the signal handler)."""
    _requested.append(int(signum))


def requested() -> int | None:
    """The first signal that asked the command to stop, or ``None``."""
    return _requested[0] if _requested else None


def raise_if_requested() -> None:
    """Raise ``KeyboardInterrupt`` if a stop was requested (its first raise may have been swallowed)."""
    if _requested:
        raise KeyboardInterrupt
