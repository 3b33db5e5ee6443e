"""Draw a stage's figures in forked processes while the stage writes its other artifacts.

A stage asks :meth:`flexid.stages.StageContext.plots` for a :class:`PlotCalls` of one plot
module (``flexid.plots.simulate`` …) and calls its functions as if they were local:
``plots.torque(out.plot("torque.png"), t, tau)``. With a :class:`PlotWorker` behind it the
call only queues the job. The worker's first process ("lane") is forked when the command
starts and imports matplotlib (about half a second) while the stage imports and computes;
it then forks the other lanes from itself, one per core, so matplotlib is imported once.
Each figure goes to the first idle lane, so the figures of a stage are drawn side by side
while the stage encodes MCAP and JSON. :meth:`PlotWorker.wait` returns when every queued
figure is written and raises :class:`PlotError` (with the lane's traceback) if one failed;
the stage commits its files only after that, so a figure is never half written under its
real name. :meth:`PlotWorker.abort` kills every lane and waits until each is gone (Ctrl-C,
SIGTERM, an error in the stage), after which the stage's temporary files can be removed
safely. A lane is killed with the first (Linux's parent-death signal) and sees EOF when the
command dies, so none outlives it.

Where ``fork`` is unavailable (Windows, macOS' default), inside a daemonic process (dask,
multiprocessing pools) or with ``FLEXID_PLOT_PROCESS=0`` in the environment, the same calls
draw in the calling process: the figures are the same, only the overlap is lost.
``FLEXID_PLOT_PROCESS=N`` (N ≥ 1) sets the number of lanes.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
from typing import Any

from flexid import interrupts

#: the environment variable that turns the plot processes off ("0") or sets how many there are ("1", "2", …)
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


class PlotProcessDied(PlotError):
    """A plot process ended before drawing its figures (killed from outside, e.g. by the OOM killer)."""


#: most lanes :data:`ENV_SWITCH` may ask for
MAX_CONFIGURED = 32


def configured_processes() -> int | None:
    """Lanes asked for by :data:`ENV_SWITCH` (1 to :data:`MAX_CONFIGURED`), else ``None`` (the default).

    Any other value (``abc``, ``-1``, ``600``) is said on stderr and the default is used.
    """
    value = os.environ.get(ENV_SWITCH, "").strip()
    if not value or value == "0":
        return None
    if value.isdigit() and 1 <= int(value) <= MAX_CONFIGURED:
        return int(value)
    print(f"warning: {ENV_SWITCH}={value!r} is not 0 (no plot processes) or a number of plot processes from 1 to "
          f"{MAX_CONFIGURED}; using the default ({default_processes()})", file=sys.stderr)
    return None


def fork_available() -> bool:
    """Whether figures can be drawn in forked processes here (Linux, not a daemonic process)."""
    if os.environ.get(ENV_SWITCH, "1").strip() == "0" or not sys.platform.startswith("linux"):
        return False
    import multiprocessing

    return "fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon


def _warm_up(modules: tuple[str, ...] = ()) -> None:
    import io

    os.environ.setdefault("MPLBACKEND", "Agg")
    for name in WARM_MODULES + tuple(modules):
        importlib.import_module(name)
    from matplotlib.figure import Figure

    # the first text drawn loads the font and builds its cache, and the first mathtext label
    # (log-axis ticks such as 10^-1 in cost_history) builds mathtext's parser (~50 ms): both
    # here, in the first lane's idle time before any job, and inherited by the lanes forked after;
    # mathtext only for a module that says its figures use it (MATHTEXT = True)
    fig = Figure(figsize=(1, 1), dpi=20)
    ax = fig.subplots()
    ax.set_title("0.5")
    if any(getattr(sys.modules.get(name), "MATHTEXT", False) for name in modules):
        ax.set_xlabel(r"$\mathdefault{10^{-1}}$")
    fig.savefig(io.BytesIO(), format="png")


def _serve(jobs, results) -> None:
    """Draw the jobs arriving on ``jobs`` until EOF, one result per job on ``results``."""
    import pickle
    import traceback

    while True:
        try:
            job = jobs.recv_bytes()
        except (EOFError, OSError):
            return
        key, module, func, args, kwargs = pickle.loads(job)
        try:
            getattr(importlib.import_module(module), func)(*args, **kwargs)
            message = (key, None, None)
        except OSError as exc:  # the file system refused (a full disk): the command reports it as such
            message = (key, traceback.format_exc(), (exc.errno, exc.strerror, exc.filename))
        except BaseException:
            message = (key, traceback.format_exc(), None)
        try:
            results.send(message)
        except OSError:  # the command is gone (killed): nobody to tell
            return


def _keep_only(ends, *keep) -> None:
    for conn in ends:
        if not any(conn is k for k in keep):
            conn.close()


def _die_with_parent(parent: int) -> None:
    """Ask Linux to SIGKILL this process when its parent (the first lane) dies (``prctl(PR_SET_PDEATHSIG)``)."""
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(0)


def _lanes_main(lane_ends, all_ends, nice: int, modules: tuple[str, ...] = ()) -> None:
    """The first lane: import matplotlib, fork the other lanes from itself (warm), then draw.

    ``lane_ends[k]`` is lane k's ``(jobs, results)`` pair of child ends; ``all_ends`` every pipe
    end of every lane. Each lane keeps only its own two: the parent's death (even SIGKILL)
    ends every lane's ``recv`` with EOF, and a lane's death closes its result pipe, which is
    how the parent sees it.
    """

    # the parent handles Ctrl-C, SIGTERM and SIGHUP and then kills the lanes; they must not unwind on their
    # own. Forked with the three blocked (PlotWorker.start), the lane takes them only from here: a Ctrl-C
    # to the process group just after the fork no longer meets the parent's handler. SIGTERM and SIGHUP
    # end the lane unless the command was started with them ignored (nohup), which the lane keeps.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in ("SIGTERM", "SIGHUP"):
        if hasattr(signal, name) and signal.getsignal(getattr(signal, name)) is not signal.SIG_IGN:
            signal.signal(getattr(signal, name), signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, interrupts.STOP_SIGNALS)
    children = [end for pair in lane_ends[1:] for end in pair]
    _keep_only(all_ends, *lane_ends[0], *children)
    if nice:
        try:
            os.nice(nice)  # the stage's own work (and its imports) come first while both compete for a core
        except OSError:
            pass
    try:
        _warm_up(modules)
    except Exception:
        pass  # the first job then imports what it needs and reports any error itself
    me = os.getpid()
    pids = []
    for jobs, results in lane_ends[1:]:
        pid = os.fork()
        if pid == 0:  # a further lane: matplotlib is already imported, nothing to warm up
            try:
                _die_with_parent(me)
                _keep_only(children + list(lane_ends[0]), jobs, results)
                _serve(jobs, results)
            finally:
                os._exit(0)
        pids.append(pid)
        jobs.close()
        results.close()
    _serve(*lane_ends[0])
    lane_ends[0][1].close()
    for pid in pids:
        try:
            os.waitpid(pid, 0)
        except ChildProcessError:
            pass


def default_processes() -> int:
    """Drawing processes by default: one per available core, at most :data:`MAX_PROCESSES`."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(MAX_PROCESSES, cores))


#: most drawing processes a command starts
MAX_PROCESSES = 4
#: niceness increment of the drawing processes (0: none)
NICE = 5


class _Lane:
    """One drawing process as the parent sees it: its two pipe ends and the job it is drawing."""

    def __init__(self, send, recv):
        self.send, self.recv = send, recv
        self.job: int | None = None
        self.dead = False


class PlotWorker:
    """Drawing processes ("lanes") forked when the command starts; each figure goes to the first idle one.

    The first lane imports matplotlib (while this process imports numpy and scipy and
    computes) and then forks the others from itself, so matplotlib is imported once. Use
    :meth:`start` early; :meth:`submit` queues, :meth:`wait` collects, :meth:`abort` kills. A
    thread of this process hands queued jobs to idle lanes and collects their results, so
    figures are drawn while the stage goes on computing and writing. Which lane draws a
    figure does not change its bytes.

    Parameters
    ----------
    processes : int, optional
        Lanes (default :func:`default_processes`: one per core, at most 4).
    nice : int
        Niceness added to the lanes, so that the stage's process keeps its core while they
        import and draw (default :data:`NICE`).
    modules : tuple of str
        Plot modules the first lane imports before it forks the others (``"flexid.plots.tune"``):
        imported once for all lanes, not by each lane's first job.
    """

    def __init__(self, processes: int | None = None, nice: int = NICE, modules: tuple[str, ...] = ()) -> None:
        self.processes = default_processes() if processes is None else max(1, int(processes))
        self.nice = int(nice)
        self.modules = tuple(modules)
        self._proc = None  # the first lane (the other lanes are its children)
        self._lanes: list[_Lane] = []
        self._jobs = None  # deque of (key, pickled job); None in it: close after the last one
        self._lock = None
        self._wake_r = self._wake_w = None  # a pipe whose bytes wake the dispatcher
        self._results = None  # queue.Queue of (key, error | None) and ("died", detail)
        self._dispatcher = None
        self._stop = False
        self._pending: dict[int, str] = {}
        self._next = 0

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive() and not any(lane.dead for lane in self._lanes)

    def start(self) -> "PlotWorker":
        """Fork the first lane and start the dispatcher (once), with the stop signals held back meanwhile.

        A stop sent during the start takes effect when it returns, with the worker whole (the
        caller holds :func:`flexid.interrupts.held` too if it must also take the worker first).
        """
        if self._proc is None:
            with interrupts.held():
                self._start()
        return self

    def _start(self) -> None:
        import collections
        import multiprocessing
        import queue
        import threading

        mp = multiprocessing.get_context("fork")
        pipes = [(mp.Pipe(duplex=False), mp.Pipe(duplex=False)) for _ in range(self.processes)]
        all_ends = [end for pair in pipes for pipe in pair for end in pipe]
        lane_ends = [(job_r, res_w) for (job_r, _), (_, res_w) in pipes]
        # daemon: killed at interpreter exit if the parent never calls close()
        self._proc = mp.Process(target=_lanes_main, args=(lane_ends, all_ends, self.nice, self.modules),
                                name="flexid-plots", daemon=True)
        self._proc.start()
        for (job_r, job_w), (res_r, res_w) in pipes:
            job_r.close()
            res_w.close()
            self._lanes.append(_Lane(job_w, res_r))
        self._jobs = collections.deque()
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = os.pipe()
        self._results = queue.Queue()
        self._stop = False
        # started after the fork: the lane is never forked while this thread holds a lock
        self._dispatcher = threading.Thread(target=self._dispatch, name="flexid-plot-dispatcher", daemon=True)
        self._dispatcher.start()

    def submit(self, module: str, func: str, args: tuple, kwargs: dict) -> None:
        import pickle

        if self._proc is None:
            self.start()
        key = self._next
        self._next += 1
        self._pending[key] = f"{module}.{func}"
        # pickled now, so later changes to the caller's arrays cannot reach the figure
        job = (key, module, func, plain(args), plain(kwargs))
        self._post((key, pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL)))

    def _post(self, item) -> None:
        with self._lock:
            self._jobs.append(item)
        os.write(self._wake_w, b"j")

    def _dispatch(self) -> None:
        from multiprocessing.connection import wait

        # Ctrl-C, SIGTERM and SIGHUP go to the main thread only: there they interrupt a wait at
        # once, and the commit's brief signal block (StageOutput._swap) holds for the whole process
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_BLOCK, interrupts.STOP_SIGNALS)
        closing = False
        lanes = list(self._lanes)
        try:
            while not self._stop:
                with self._lock:
                    while self._jobs and self._jobs[0] is None:
                        self._jobs.popleft()
                        closing = True
                    idle = [lane for lane in lanes if lane.job is None and not lane.dead]
                    handed = []
                    while self._jobs and idle and self._jobs[0] is not None:
                        handed.append((idle.pop(0), self._jobs.popleft()))
                for lane, (key, data) in handed:
                    lane.job = key
                    lane.send.send_bytes(data)  # blocks while the lane reads a large job
                if closing and not self._jobs and all(lane.job is None for lane in lanes):
                    for lane in lanes:
                        lane.send.close()  # EOF: each lane exits after its last job
                    return
                ready = wait([self._wake_r] + [lane.recv for lane in lanes if not lane.dead])
                for obj in ready:
                    if obj == self._wake_r:
                        os.read(self._wake_r, 4096)
                        continue
                    lane = next(lane for lane in lanes if lane.recv is obj)
                    try:
                        key, error, oserror = lane.recv.recv()
                    except (EOFError, OSError):
                        lane.dead = True
                        if not self._stop:
                            self._results.put(("died", lanes.index(lane)))
                        continue
                    lane.job = None
                    self._results.put((key, error, oserror))
        except OSError:  # a lane died while a job was sent to it
            if not self._stop:
                self._results.put(("died", None))

    def wait(self) -> None:
        """Block until every submitted figure is drawn; :class:`PlotError` for the first that failed."""
        import queue

        failures, refused = [], None
        while self._pending:
            try:
                message = self._results.get(timeout=0.5)
            except queue.Empty:
                if self._dispatcher.is_alive():
                    continue
                message = ("died", None)
            if message[0] == "died":
                names = ", ".join(self._pending.values())
                self._proc.join(0.5)  # the first lane's own end (the others die with it), before abort() kills it
                code = self._proc.exitcode
                self.abort()
                how = (f"killed by signal {-code}" if code is not None and code < 0
                       else f"exit code {code}" if code is not None else "killed or crashed")
                raise PlotProcessDied(f"a plotting process ended ({how}) before drawing {names}")
            key, error, oserror = message
            name = self._pending.pop(key, "?")
            if oserror is not None and refused is None:
                refused = oserror
            elif error is not None:
                failures.append(f"{name}:\n{error}")
        if refused is not None:
            raise OSError(*refused)  # as if this process had written the figure
        if failures:
            raise PlotError("drawing a figure failed in the plotting process:\n" + "\n".join(failures))

    def abort(self) -> None:
        """Kill every lane and wait until each is gone, so that none writes another file."""
        self._stop = True
        if self._proc is not None:
            self._proc.kill()  # the other lanes get SIGKILL with it (their parent-death signal)
            self._proc.join()
            self._stop_dispatcher()
            for lane in self._lanes:
                self._until_gone(lane)
        self._pending.clear()
        self._reset()

    @staticmethod
    def _until_gone(lane: _Lane, timeout: float = 10.0) -> None:
        # a lane's death closes the last write end of its result pipe: recv then raises EOFError
        import time

        deadline = time.monotonic() + timeout
        while not lane.dead and time.monotonic() < deadline:
            try:
                if lane.recv.poll(0.2):
                    lane.recv.recv()
            except (EOFError, OSError):
                lane.dead = True

    def close(self) -> None:
        """Let the lanes finish their queue and exit (call :meth:`wait` first to see errors).

        Lanes that were never given a job are killed instead: they may still be importing
        matplotlib, and nothing of them is needed (``flexid run`` with every stage current).
        """
        if self._proc is not None and self._next == 0:
            self.abort()
            return
        if self._proc is not None:
            self._post(None)  # the dispatcher closes the job pipes after the last job: EOF ends the lanes
            self._proc.join(10.0)
            if self._proc.is_alive():
                self.abort()
                return
        self._reset()

    def _stop_dispatcher(self) -> None:
        if self._dispatcher is not None:
            self._stop = True
            try:
                os.write(self._wake_w, b"s")
            except OSError:
                pass
            self._dispatcher.join(5.0)

    def _reset(self) -> None:
        self._stop_dispatcher()
        for lane in self._lanes:
            for conn in (lane.send, lane.recv):
                try:
                    conn.close()
                except OSError:
                    pass
        for fd in (self._wake_r, self._wake_w):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._proc = None
        self._lanes = []
        self._jobs = self._lock = self._wake_r = self._wake_w = self._results = self._dispatcher = None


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
