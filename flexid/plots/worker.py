"""Draw a stage's figures in other processes while the stage writes its other artifacts.

A stage calls ``ctx.plots("simulate").torque(out.plot("torque.png"), t, tau)`` (a :class:`PlotCalls`)
as if the plot module were local; with a :class:`PlotWorker` the call is pickled and submitted to a
:class:`concurrent.futures.ProcessPoolExecutor` over multiprocessing's ``forkserver``: one server process
imports matplotlib and the command's figure modules while the stage computes, and every drawing process
is forked from it warm (a second one costs a fork, not a second import of matplotlib). The stage commits
after :meth:`PlotWorker.wait`, so no figure is half written. Without ``forkserver`` (not Linux), in a
daemonic process (dask) or with ``FLEXID_PLOT_PROCESS=0`` the same calls draw in the calling process;
``FLEXID_PLOT_PROCESS=N`` (N ≥ 1) sets the number of drawing processes.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import select
import signal
import sys
import threading
import time
import traceback
from contextlib import AbstractContextManager, contextmanager, nullcontext
from types import SimpleNamespace
from typing import Any

from flexid import interrupts

#: the environment variable that turns the plot processes off ("0") or sets how many there are ("1", "2", …)
ENV_SWITCH = "FLEXID_PLOT_PROCESS"
#: set (to the command's pid) for the fork server's start only: it then ends without tearing matplotlib down
SERVER_VARIABLE = "FLEXID_FORK_SERVER"
#: niceness increment of the drawing processes: while the stage still computes, its work comes first
NICE = 5
#: most drawing processes a command starts by default, and most :data:`ENV_SWITCH` may ask for
MAX_PROCESSES, MAX_CONFIGURED = 4, 32


def plain(value: Any) -> Any:
    """``value`` with every dataclass instance (in tuples, lists, dicts) a ``SimpleNamespace`` of its fields.

    Figure functions read result objects by attribute only; unpickling a namespace does not import the
    module that defines the class (``flexid.ident.validation`` pulls in scipy: half a second).
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return SimpleNamespace(**{f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)})
    if isinstance(value, (list, tuple)) and not hasattr(value, "_fields"):
        return type(value)(plain(v) for v in value)
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    return value


class PlotError(RuntimeError):
    """A figure could not be drawn; the message holds the drawing process's traceback."""


class PlotProcessDied(PlotError):
    """A plot process ended before drawing its figures (killed from outside, e.g. by the OOM killer)."""


def drawing_processes() -> int:
    """Drawing processes of a command: :data:`ENV_SWITCH` (1 to :data:`MAX_CONFIGURED`), else one per available core,
    1 to :data:`MAX_PROCESSES` (each a fork of the warm server: docs/performance.md); any other value of
    :data:`ENV_SWITCH` (``abc``, ``-1``, ``600``) is said on stderr and the default used."""
    value = os.environ.get(ENV_SWITCH, "").strip()
    if value.isdigit() and 1 <= int(value) <= MAX_CONFIGURED:
        return int(value)
    default = max(1, min(MAX_PROCESSES, len(os.sched_getaffinity(0))))  # Linux: fork_available()
    if value not in ("", "0"):
        print(f"warning: {ENV_SWITCH}={value!r} is not 0 (no plot processes) or a number of plot processes from 1 "
              f"to {MAX_CONFIGURED}; using the default ({default})", file=sys.stderr)
    return default


def fork_available() -> bool:
    """Whether figures can be drawn in plot processes here (Linux, not a daemonic process, not turned off)."""
    import multiprocessing

    return (os.environ.get(ENV_SWITCH, "1").strip() != "0" and sys.platform.startswith("linux")
            and not multiprocessing.current_process().daemon)


@contextmanager
def _child_interpreter(**variables: str):
    """For the body, the stop signals held (:func:`flexid.interrupts.held`), ``PYTHONSAFEPATH=1`` and ``variables`` in
    the environment: an interpreter multiprocessing starts in it (its resource tracker, the fork server) inherits the
    mask, and is started with ``python -c``, which would put the current folder first on its import path (a
    ``flexid/`` or ``matplotlib/`` folder there, not the installed package, would draw the figures)."""
    variables = {"PYTHONSAFEPATH": "1", **variables}
    previous = {name: os.environ.get(name) for name in variables}
    os.environ.update(variables)
    try:
        with interrupts.held():
            yield
    finally:
        for name, value in previous.items():
            if value is None:
                del os.environ[name]
            else:
                os.environ[name] = value


def start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (once) as :func:`_child_interpreter` says: with SIGHUP blocked in it
    too, a hang-up sent to the process group (a closed terminal) does not kill it (whoever shares it, the plot
    processes or a dask cluster, restarted it with a warning or a traceback per shared-memory name)."""
    from multiprocessing import resource_tracker

    with _child_interpreter():  # it blocks SIGINT and SIGTERM itself, and unblocks them here
        resource_tracker.ensure_running()


def _exit_when_orphaned(command: int) -> None:
    """End this process once process ``command`` has ended (killed: nobody will collect a figure).

    The command is not this process's parent: the fork server is, and it lives while this process does.
    """
    try:
        select.select([os.pidfd_open(command)], [], [])  # readable once the command has ended
    except OSError:  # a kernel without pidfd (before Linux 5.3): look every 0.5 s
        while os.path.exists(f"/proc/{command}"):
            time.sleep(0.5)
    os._exit(0)


def _start_process(command: int) -> None:
    """The executor's initializer: take the signals, watch the command, yield the CPU to it (:data:`NICE`).

    Forked from a server started with the signals blocked (:meth:`PlotWorker.start`), a process ignores
    Ctrl-C (the command handles the stops and kills it) and dies of SIGTERM and SIGHUP (unless ignored:
    ``nohup``) from here.
    """
    os.nice(NICE)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in interrupts.STOP_SIGNALS - {signal.SIGINT}:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, interrupts.STOP_SIGNALS)
    threading.Thread(target=_exit_when_orphaned, args=(command,), name="flexid-orphan-check", daemon=True).start()


def _draw(job: bytes) -> None:
    """Draw one pickled ``(module, function, args, kwargs)``; an error comes back with this process's
    traceback, an ``OSError`` (a full disk) as itself (the command reports it as a file system error)."""
    import pickle

    module, func, args, kwargs = pickle.loads(job)
    try:
        getattr(importlib.import_module(module), func)(*args, **kwargs)
    except OSError:
        raise
    except BaseException:
        raise PlotError(f"{module}.{func}:\n{traceback.format_exc()}") from None


class PlotWorker(AbstractContextManager):
    """The plot processes of one command: :meth:`start` starts their fork server, :meth:`submit` queues a
    figure (for the first idle drawing process), :meth:`wait` collects, :meth:`abort` kills, :meth:`close`
    ends; as a context, it aborts on an error and closes otherwise.

    Parameters
    ----------
    processes : int, optional
        Drawing processes at most (default :func:`drawing_processes`).
    modules : tuple of str
        Figure modules the fork server imports before it forks the first (``"flexid.plots.tune"``).
    """

    def __init__(self, processes: int | None = None, modules: tuple[str, ...] = ()) -> None:
        self.processes = drawing_processes() if processes is None else max(1, int(processes))
        self.modules = tuple(modules)
        self._executor = None
        self._children: list = []  # the executor's processes (multiprocessing.Process), to kill them
        self._known: set = set()  # multiprocessing children seen: the command's own at start, then ours
        self._pending: list = []  # (name, future) of each figure not yet collected by wait()
        #: exit code of each plot process once they have ended (negative: killed by that signal)
        self.exitcodes: list[int | None] = []

    @property
    def pids(self) -> list[int]:
        """Process ids of the drawing processes forked so far (none before the first :meth:`submit`, and after
        :meth:`abort`/:meth:`close`)."""
        return [child.pid for child in self._children]

    def start(self) -> "PlotWorker":
        """Start the fork server now (once), with the stop signals held back (:func:`flexid.interrupts.held`):
        it inherits them blocked while it imports matplotlib and the figure modules, and ignores SIGINT from
        then on; the drawing processes are forked from it at the first figures (:meth:`submit`)."""
        if self._executor is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor
            from multiprocessing import forkserver

            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload(["flexid.plots.fork_server", *self.modules])  # matplotlib first
            start_resource_tracker()  # first: its start unblocks SIGINT and SIGTERM
            with _child_interpreter(**{SERVER_VARIABLE: str(os.getpid())}):
                forkserver.ensure_running()  # returns at once; the server imports on the other core
                self._known = set(multiprocessing.active_children())
                self._executor = ProcessPoolExecutor(max_workers=self.processes, mp_context=context,
                                                     initializer=_start_process, initargs=(os.getpid(),))
        return self

    def submit(self, module: str, func: str, args: tuple, kwargs: dict) -> None:
        """Queue ``module.func(*args, **kwargs)``; the arguments are pickled now (later changes cannot reach the figure).

        The executor forks a drawing process here while none is idle (up to :attr:`processes`; the first waits
        until the server has imported matplotlib); its threads start here, with the stop signals blocked.
        """
        import multiprocessing
        import pickle

        self.start()
        job = pickle.dumps((module, func, plain(args), plain(kwargs)), protocol=pickle.HIGHEST_PROTOCOL)
        with interrupts.held():  # a stop arrives once the process it forks is known to abort()
            self._pending.append((f"{module}.{func}", self._executor.submit(_draw, job)))
            self._children += [p for p in multiprocessing.active_children() if p not in self._known]
            self._known.update(self._children)

    def wait(self) -> None:
        """Block until every submitted figure is drawn.

        Raises
        ------
        OSError
            A process could not write a figure (a full disk), as if this process had written it.
        PlotProcessDied
            A process ended before drawing its figures (the others are killed).
        PlotError
            A figure failed (each failure's traceback in the message).
        """
        from concurrent.futures.process import BrokenProcessPool

        pending, self._pending = self._pending, []
        errors = [(name, future.exception()) for name, future in pending if future.exception() is not None]  # each waits
        died = [name for name, exc in errors if isinstance(exc, BrokenProcessPool)]
        if died:
            how = self._how_one_ended()
            self.abort()
            raise PlotProcessDied(f"a plotting process ended ({how}) before drawing {', '.join(died)}")
        for _, exc in errors:
            if isinstance(exc, OSError):
                raise OSError(exc.errno, exc.strerror, exc.filename)
        if errors:
            raise PlotError("drawing a figure failed in the plotting process:\n" + "\n".join(str(e) for _, e in errors))

    def _how_one_ended(self) -> str:
        """How the first plot process that ended by itself ended. The broken executor terminates the others
        (SIGTERM) and collects every status; its shutdown waits for that, so this reads each status after it
        (a second reader of a fork-server child's status gets none: CPython then records 255)."""
        self._executor.shutdown(wait=True)
        codes = [c.exitcode for c in self._children if c.exitcode not in (None, -signal.SIGTERM)]
        if not codes:
            return "killed or crashed"
        return f"killed by signal {-codes[0]}" if codes[0] < 0 else f"exit code {codes[0]}"

    def abort(self) -> None:
        """Kill every plot process and wait until each is gone, so that none writes another file."""
        for child in self._children:
            child.kill()
        for child in self._children:
            child.join()
        self.close(cancel=True)

    def close(self, cancel: bool = False) -> None:
        """Let the processes finish their figures (with ``cancel``: those begun, for :meth:`abort`) and exit (call
        :meth:`wait` first to see errors). Without a figure (``flexid run`` with every stage current) there is none:
        the fork server, maybe still importing, ends by itself once this process has ended."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=cancel)
            self.exitcodes = [child.exitcode for child in self._children]
        self._executor, self._children, self._pending = None, [], []

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


def plot_worker(modules: tuple[str, ...] = ()):
    """The command's plot processes (not started yet) as a context, importing ``modules``; where
    :func:`fork_available` is false a context that gives None (the figures are drawn in this process)."""
    return PlotWorker(modules=modules) if fork_available() else nullcontext()


class PlotCalls:
    """``plots.<function>(...)`` of the plot ``module`` (``"flexid.plots.tune"``), submitted to ``worker``
    or, without one (``None``), drawn right here."""

    def __init__(self, module: str, worker: PlotWorker | None):
        self.module = module
        self.worker = worker

    def __getattr__(self, func: str) -> Any:
        if func.startswith("_"):
            raise AttributeError(func)
        if self.worker is None:
            return getattr(importlib.import_module(self.module), func)
        return lambda *args, **kwargs: self.worker.submit(self.module, func, args, kwargs)
