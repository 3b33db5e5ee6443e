"""Ctrl-C, SIGTERM and SIGHUP that no library can swallow.

The CLI's handler (:func:`flexid.cli.main`) raises ``KeyboardInterrupt`` wherever the main thread
happens to be. Code that catches broadly can lose it there: in 1 of 40 to 60 trials a SIGHUP sent
within 0.1 s after ``flexid run`` printed "simulate: running" ended in exit 0, the whole run done;
the handler had fired while numpy imported ``numpy.random._generator`` (the initialisation of an
extension module), and the exception went no further. So the handler also records the request
here, and the stages check it where stopping is safe: :func:`flexid.stages.run_stage` before a
stage starts, :meth:`flexid.stages.StageContext.output` before a stage commits, and the CLI before
it reports success. An interrupt can be delayed by a library, never lost.

:func:`held` keeps the stop signals back for the few statements that must not be split (a fork
and the line that takes the forked process); after a :func:`requested` stop every error counts as
the stop, and :func:`unraisable_hook` silences the one Python can only print.
"""

from __future__ import annotations

import signal
from contextlib import contextmanager

#: the signals that ask the command to stop (Ctrl-C, SIGTERM, SIGHUP; those this platform has)
STOP_SIGNALS = frozenset(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))

_requested: list[int] = []

#: what the CLI says when a stop took effect after the command's last commit
AFTER_LAST_COMMIT = "the stop took effect after the last commit; what ran is committed"
#: what the CLI says when a stop came before the command's body began
BEFORE_START = "before the command started; nothing was changed"


def not_committed(what: str) -> str:
    """The interruption message for a stage (``what``) whose previous artifacts are untouched."""
    return f"{what} was not committed; its previous artifacts (if any) are unchanged"


def request(signum: int) -> None:
    """Record that signal ``signum`` asked the command to stop (called by the signal handler)."""
    _requested.append(int(signum))


def requested() -> int | None:
    """The first signal that asked the command to stop, or ``None``.

    Once a stop is requested, every error that surfaces is reported as the stop (exit 130): Python
    and libraries do not always let the handler's ``KeyboardInterrupt`` through as itself. Python
    3.11 wraps what ``__set_name__`` raises in ``RuntimeError`` (the handler firing while pydantic
    builds a class), and a stop inside the import system has surfaced as ``TypeError: expected a
    message argument`` with no ``KeyboardInterrupt`` left in the chain (a SIGHUP during
    ``import scipy``, seen once in CI). The user asked to stop, and whatever broke on the way is a
    consequence; without a request, an error is an error.
    """
    return _requested[0] if _requested else None


def raise_if_requested() -> None:
    """Raise ``KeyboardInterrupt`` if a stop was requested (its first raise may have been swallowed)."""
    if _requested:
        raise KeyboardInterrupt


@contextmanager
def held():
    """Block :data:`STOP_SIGNALS` in this thread for the ``with`` body; one sent meanwhile arrives after it.

    A process forked inside the body starts with them blocked (the signal mask is inherited):
    it unblocks them once its own handlers are set, so a Ctrl-C sent to the whole process group
    in between cannot unwind it with this process's handler. Does nothing where signals cannot be
    blocked (Windows).
    """
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def unraisable_hook(fallback):
    """A ``sys.unraisablehook`` that drops a requested stop's ``KeyboardInterrupt`` and passes the rest to ``fallback``.

    The handler may fire in a weakref callback or a ``__del__``, where Python can only print what
    it raises ("Exception ignored in: …"); the stop is recorded (:func:`request`) and takes effect
    at the next check, so the message says nothing the "interrupted:" line does not.
    """

    def hook(unraisable) -> None:
        if _requested and isinstance(unraisable.exc_type, type) and issubclass(unraisable.exc_type, KeyboardInterrupt):
            return
        fallback(unraisable)

    return hook


def _stop_now(signum, frame) -> None:
    request(signum)
    raise KeyboardInterrupt


def handle_stops_early() -> None:
    """Unwind on SIGINT, SIGTERM and SIGHUP from the first line of the command (``flexid.__main__``).

    Until :func:`flexid.cli.main` installs its own handler (after typer and the CLI are imported,
    ~50–90 ms), a stop is recorded and raised as ``KeyboardInterrupt``, which the entry point
    turns into exit 130 and an "interrupted:" line, instead of Python's traceback (Ctrl-C) or
    silent death (SIGTERM, SIGHUP). A signal the command was started with ignored (``nohup``,
    a background job's Ctrl-C) stays ignored.
    """
    for sig in STOP_SIGNALS:
        current = signal.getsignal(sig)
        if current is signal.SIG_IGN or (sig == signal.SIGINT and current is not signal.default_int_handler):
            continue
        signal.signal(sig, _stop_now)


def is_early_handler(handler) -> bool:
    """Whether ``handler`` is the one :func:`handle_stops_early` installed."""
    return handler is _stop_now
