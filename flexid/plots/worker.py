"""Draw a stage's figures in a second process while the stage writes its other artifacts.

A stage asks :meth:`flexid.stages.StageContext.plots` for a :class:`PlotCalls` of one plot
module (``flexid.plots.simulate`` …) and calls its functions as if they were local:
``plots.torque(out.plot("torque.png"), t, tau)``. With a :class:`PlotWorker` behind it the
call only queues the job: a process forked when the command started has already imported
matplotlib (about half a second) while the stage imported and computed, and it draws while
the stage encodes MCAP and JSON on the first core. :meth:`PlotWorker.wait` returns when
every queued figure is written and raises :class:`PlotError` (with the worker's traceback)
if one failed; the stage commits its files only after that, so a figure is never half
written under its real name. :meth:`PlotWorker.abort` kills the worker and waits for it
(Ctrl-C, SIGTERM, an error in the stage), after which the stage's temporary files can be
removed safely.

Where ``fork`` is unavailable (Windows, macOS' default), inside a daemonic process (dask,
multiprocessing pools) or with ``FLEXID_PLOT_PROCESS=0`` in the environment, the same calls
draw in the calling process: the figures are the same, only the overlap is lost.
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import Any

#: the environment variable that turns the plot process off ("0")
ENV_SWITCH = "FLEXID_PLOT_PROCESS"

#: modules the worker imports before its first job
WARM_MODULES = ("matplotlib.figure", "matplotlib.backends.backend_agg")


def plain(value: Any) -> Any:
    """``value`` with every dataclass instance replaced by a ``SimpleNamespace`` of its fields.

    Figure functions read result objects by attribute only; sent as namespaces, unpickling
    them does not import the module that defines them (``flexid.ident.validation`` pulls in
    scipy, half a second in the plot process). Containers (tuple, list, dict) are walked.
    """
    import dataclasses
    from types import SimpleNamespace

    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return SimpleNamespace(**{f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)})
    if isinstance(value, (list, tuple)) and not hasattr(value, "_fields"):
        return type(value)(plain(v) for v in value)
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    return value


class PlotError(RuntimeError):
    """A figure could not be drawn; the message holds the drawing process's traceback."""


def fork_available() -> bool:
    """Whether figures can be drawn in a forked process here (Linux, not a daemonic process)."""
    if os.environ.get(ENV_SWITCH, "1") == "0" or not sys.platform.startswith("linux"):
        return False
    import multiprocessing

    return "fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon


def _warm_up() -> None:
    import io

    os.environ.setdefault("MPLBACKEND", "Agg")
    for name in WARM_MODULES:
        importlib.import_module(name)
    from matplotlib.figure import Figure

    # the first text drawn loads the font and builds its cache: do it before the first job
    fig = Figure(figsize=(1, 1), dpi=20)
    fig.subplots().set_title("0.5")
    fig.savefig(io.BytesIO(), format="png")


def _serve(jobs, results, parent_end) -> None:
    import pickle
    import signal
    import traceback

    # the parent handles Ctrl-C, SIGTERM and SIGHUP and then kills this process; it must not unwind on its own
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
    parent_end.close()  # so that the parent's death (even SIGKILL) ends recv() below with EOFError
    try:
        _warm_up()
    except Exception:
        pass  # the first job then imports what it needs and reports any error itself
    while True:
        try:
            job = jobs.recv_bytes()
        except (EOFError, OSError):
            return
        key, module, func, args, kwargs = pickle.loads(job)
        try:
            getattr(importlib.import_module(module), func)(*args, **kwargs)
            results.send((key, None))
        except BaseException:
            results.send((key, traceback.format_exc()))


class PlotWorker:
    """One forked drawing process; jobs run in submission order.

    Use :meth:`start` early (before the heavy imports of a stage) so that its imports overlap
    the stage's; :meth:`submit` queues, :meth:`wait` collects, :meth:`abort` kills.
    """

    def __init__(self) -> None:
        self._proc = None
        self._send = None  # parent's end of the job pipe
        self._recv = None  # parent's end of the result pipe
        self._outbox = None  # pickled jobs for the sender thread (a pipe write blocks while the worker is busy)
        self._pending: dict[int, str] = {}
        self._next = 0

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive()

    def start(self) -> "PlotWorker":
        if self._proc is None:
            import multiprocessing
            import queue
            import threading

            mp = multiprocessing.get_context("fork")
            job_r, job_w = mp.Pipe(duplex=False)
            res_r, res_w = mp.Pipe(duplex=False)
            # daemon: killed at interpreter exit if the parent never calls close()
            self._proc = mp.Process(target=_serve, args=(job_r, res_w, job_w), name="flexid-plots", daemon=True)
            self._proc.start()
            job_r.close()
            res_w.close()
            self._send, self._recv = job_w, res_r
            self._outbox = queue.SimpleQueue()
            threading.Thread(target=_sender, args=(self._outbox, job_w), name="flexid-plot-sender", daemon=True).start()
        return self

    def submit(self, module: str, func: str, args: tuple, kwargs: dict) -> None:
        import pickle

        if self._proc is None:
            self.start()
        key = self._next
        self._next += 1
        self._pending[key] = f"{module}.{func}"
        # pickled now, so later changes to the caller's arrays cannot reach the figure
        job = (key, module, func, plain(args), plain(kwargs))
        self._outbox.put(pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL))

    def wait(self) -> None:
        """Block until every submitted figure is drawn; :class:`PlotError` for the first that failed."""
        failures = []
        while self._pending:
            try:
                ready = self._recv.poll(0.5)
                message = self._recv.recv() if ready else None
            except (EOFError, OSError):
                ready, message = False, None
            if message is None:
                if ready or not self._proc.is_alive():
                    names = ", ".join(self._pending.values())
                    code = self._proc.exitcode
                    self.abort()
                    raise PlotError(f"the plotting process died (exit code {code}) before drawing {names}")
                continue
            key, error = message
            name = self._pending.pop(key, "?")
            if error is not None:
                failures.append(f"{name}:\n{error}")
        if failures:
            raise PlotError("drawing a figure failed in the plotting process:\n" + "\n".join(failures))

    def abort(self) -> None:
        """Kill the process and wait for it, so that it writes no more files."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.join()
        self._pending.clear()
        self._reset()

    def close(self) -> None:
        """Let the process finish its queue and exit (call :meth:`wait` first to see errors).

        A process that was never given a job is killed instead: it may still be importing
        matplotlib, and nothing of it is needed (``flexid run`` with every stage current).
        """
        if self._proc is not None and self._next == 0:
            self.abort()
            return
        if self._proc is not None:
            self._outbox.put(None)  # the sender closes the pipe after the last job: EOF ends the worker
            self._proc.join(10.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join()
        self._reset()

    def _reset(self) -> None:
        for conn in (self._recv,):
            if conn is not None:
                conn.close()
        if self._outbox is not None and self._proc is not None and self._proc.exitcode is not None:
            self._outbox.put(None)
        self._proc = self._send = self._recv = self._outbox = None


def _sender(outbox, conn) -> None:
    try:
        while True:
            data = outbox.get()
            if data is None:
                break
            conn.send_bytes(data)
    except OSError:  # the worker was killed
        pass
    finally:
        conn.close()


class PlotCalls:
    """``plots.<function>(...)`` of one plot module, drawn by ``worker`` or, without one, right here.

    Parameters
    ----------
    module : str
        Dotted name of the plot module, e.g. ``"flexid.plots.tune"``.
    worker : PlotWorker or None
        Where to draw; ``None`` draws in this process.
    """

    def __init__(self, module: str, worker: PlotWorker | None):
        self._module = module
        self._worker = worker

    def __getattr__(self, func: str) -> Any:
        if func.startswith("_"):
            raise AttributeError(func)
        if self._worker is None:
            return getattr(importlib.import_module(self._module), func)

        def submit(*args, **kwargs):
            self._worker.submit(self._module, func, args, kwargs)

        submit.__name__ = func
        return submit
