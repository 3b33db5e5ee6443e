"""Ctrl-C, SIGTERM and SIGHUP: one handler, one record of the stop, one exception that says what it left.

:data:`STOP`'s handler records the first signal and raises :class:`Stopped` in the main thread. Code
that catches broadly can swallow it (numpy initialising an extension module once did, and the run
exited 0), so the record is checked again where stopping is safe (:meth:`StopState.check`): a stop
can be delayed by a library, never lost. :func:`held` keeps the signals back where nothing may split.
"""

from __future__ import annotations

import signal
from contextlib import contextmanager

#: the signals that ask the command to stop (Ctrl-C, SIGTERM, SIGHUP)
STOP_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM, signal.SIGHUP})
#: the stop signals a terminal sends to its whole foreground process group (Ctrl-C, a hang-up), child processes included
TERMINAL_SIGNALS = frozenset({signal.SIGINT, signal.SIGHUP})

#: what the CLI says when a stop took effect after the command's last commit
AFTER_LAST_COMMIT = "the stop took effect after the last commit; what ran is committed"
#: what the CLI says when a stop came before the command's body began
BEFORE_START = "before the command started; nothing was changed"
#: what the CLI says of a stop no stage named (a stage's stop says what it left: :func:`noted`): before a stage or after a commit
BEFORE_STAGES = "no stage was running; the artifacts are as last committed"


def not_committed(what: str) -> str:
    """The interruption message for a stage (``what``) whose previous artifacts are untouched."""
    return f"{what} was not committed; its previous artifacts (if any) are unchanged"


class Stopped(KeyboardInterrupt):
    """A requested stop on its way out of the command; ``note`` says what it left (``None``: not known yet)."""

    def __init__(self, note: str | None = None) -> None:
        super().__init__(note)
        self.note = note


def noted(exc: BaseException, note: str) -> Stopped:
    """``exc`` (a ``KeyboardInterrupt``, or the error a stop became) as a :class:`Stopped` saying ``note``,
    unless it is one that already has a note (the code nearest the stop wrote it and knows best)."""
    return exc if isinstance(exc, Stopped) and exc.note is not None else Stopped(note)


class StopState:
    """The first signal that asked the command to stop, and where the command is.

    ``began``: the command's body started (a stop before it changed nothing); ``ended``: the command
    is over (a late signal is then recorded, not raised: no traceback on the way out); ``note``: what
    the CLI says in its ``interrupted:`` line.
    """

    def __init__(self) -> None:
        self.signal: int | None = None
        self.began = self.ended = False
        self.note: str | None = None
        self.deferring = 0  # how many deferred() blocks the main thread is in (a stop is recorded, not raised)

    def handler(self, signum, frame) -> None:
        """The signal handler: record the stop and unwind (SIGTERM and SIGHUP like Ctrl-C)."""
        if signum in signal.pthread_sigmask(signal.SIG_BLOCK, ()):  # held here (held()), taken by another thread:
            return signal.raise_signal(signum)  # sent again, to this thread: it arrives once the mask is restored
        self.request(signum)
        if not self.ended and not self.deferring:
            raise Stopped()

    def install(self) -> None:
        """Make :meth:`handler` the handler of :data:`STOP_SIGNALS`, except those the command was started with ignored.

        ``nohup`` ignores SIGHUP and a shell's background job SIGINT (Python then leaves SIGINT's
        ignored disposition alone, so any handler but Python's default one means "not ours to take").
        """
        for sig in STOP_SIGNALS:
            current = signal.getsignal(sig)
            if current is not signal.SIG_IGN and (sig != signal.SIGINT or current in (signal.default_int_handler,
                                                                                      self.handler)):
                signal.signal(sig, self.handler)

    def request(self, signum: int) -> None:
        """Record that signal ``signum`` asked the command to stop (the first one counts)."""
        if self.signal is None:
            self.signal = int(signum)

    @property
    def requested(self) -> bool:
        """Whether a stop was asked for: from then on every error is the stop (exit 130); a library may
        turn the handler's exception into another one (pydantic's class creation wraps it in ``RuntimeError``)."""
        return self.signal is not None

    def check(self) -> None:
        """Raise :class:`Stopped` if a stop was asked for (its first raise may have been swallowed)."""
        if self.requested:
            raise Stopped()

    @contextmanager
    def deferred(self):
        """Record a stop during the ``with`` body without raising it; raise it when the body ends.

        For library calls that must not be split but may take seconds and start processes (dask's
        ``LocalCluster`` starting or closing left a worker process behind when stopped inside). Unlike
        :func:`held` the signals are not blocked, so the processes started meanwhile get the normal mask.
        """
        self.deferring += 1
        try:
            yield
        finally:
            self.deferring -= 1
        if not self.deferring:
            self.check()

    def unraisable_hook(self, fallback):
        """A ``sys.unraisablehook`` that drops a requested stop's exception (the handler fired in a ``__del__``
        or a weakref callback, where Python can only print it; the next check raises it) and passes on the rest."""

        def hook(unraisable) -> None:
            if not (self.requested and isinstance(unraisable.exc_value, KeyboardInterrupt)):
                fallback(unraisable)

        return hook


#: the stops of this process (a signal disposition is the process's, so is the record of it)
STOP = StopState()


@contextmanager
def held(signals: frozenset = STOP_SIGNALS):
    """Block ``signals`` in this thread for the ``with`` body; one sent meanwhile arrives after it, also one a thread
    started without the mask takes (pyarrow's: :meth:`StopState.handler`). A process or thread started inside inherits
    the mask: the plot processes unblock them once their handlers are set, the executor's threads keep them blocked."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, signals)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
