"""Threads: one BLAS thread per flexid process, unless the user has chosen a number; and the
threads :class:`flexid.control.robust.RobustCost` runs its plants on (:class:`TaskThreads`).

OpenBLAS (numpy's and scipy's wheels) splits long dot products and matrix products across
threads, and the order in which the partial sums are added depends on the number of threads,
so the same config and seed gave results that differed in the last digits from one machine to
another (identify's fit and residual statistics: measured, 2 threads against 1). flexid's
matrices are small (at most a few hundred columns), so the threads saved no time either; they
took CPU from the plot processes (docs/performance.md). Dask's workers are started with one
thread each for the same reason, so ``flexid sweep`` and ``flexid run`` now agree bit for bit.

:func:`single_threaded_blas` must run before numpy is first imported: the libraries read the
variables once, when they are loaded. The CLI calls it first thing; API users who want the
same bits set the variables themselves.

The plant threads are another matter: the tuning cost's plants are independent (each one's
compiled kernel, Nyquist scan, Ms refinement and eigenvalue problems read shared inputs and write
only their own arrays), so running them side by side changes when each is computed, never what;
the numbers are the same bit for bit whatever their count (``tests/test_plant_threads.py``). Their
count is :data:`PLANT_THREADS_VARIABLE` (``FLEXID_PLANT_THREADS``) if set, else the CPUs this
process may run on less those busy with other work (the load average), at most the number of
plants; a sweep's worker processes get their share of
the cores (``flexid/sweep/runner.py``: 1 each with as many workers as cores). docs/performance.md.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

#: the variables OpenBLAS, OpenMP, MKL and BLIS read for their number of threads
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


def single_threaded_blas(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Set every variable of :data:`BLAS_THREAD_VARIABLES` to ``"1"`` unless one of them is set.

    Returns ``True`` if it set them, ``False`` if the user had chosen (any one set counts as a
    choice, and is left to the library that reads it).
    """
    if any(name in environ for name in BLAS_THREAD_VARIABLES):
        return False
    environ.update(dict.fromkeys(BLAS_THREAD_VARIABLES, "1"))
    return True


#: the variable that sets how many threads :class:`flexid.control.robust.RobustCost` runs its
#: plants on (a positive integer; unset: the CPUs this process may run on). docs/performance.md
PLANT_THREADS_VARIABLE = "FLEXID_PLANT_THREADS"


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity mask; ``os.cpu_count()`` where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def plant_threads(tasks: int, environ: MutableMapping[str, str] = os.environ, load: float | None = None) -> int:
    """Threads for ``tasks`` independent per-plant computations: :data:`PLANT_THREADS_VARIABLE` if
    set, else the CPUs not busy with other work: :func:`available_cpus` less the others' share of
    the 1-minute load average (``load``, default ``os.getloadavg()[0]``; this process counts 1),
    rounded; at most ``tasks``, at least 1.

    Threads gain only on idle cores: each population waits for its slowest plant, and on a busy
    machine a thread that loses its core holds the others up (measured at load 7-8 on 2 cores:
    0.73x the one-thread speed). The thread count changes no number (module docstring).

    Raises
    ------
    UserError
        If the variable is set to anything but a positive integer.
    """
    value = environ.get(PLANT_THREADS_VARIABLE, "").strip()
    if not value:
        if load is None:
            try:
                load = os.getloadavg()[0]
            except (AttributeError, OSError):  # not available on this platform
                load = 0.0
        wanted = available_cpus() - max(0, round(load - 1.0))
    else:
        wanted = int(value) if value.isdigit() else 0
        if wanted < 1:
            from flexid.errors import UserError

            raise UserError(f"{PLANT_THREADS_VARIABLE}={environ[PLANT_THREADS_VARIABLE]!r}: must be a positive integer "
                            f"(the threads the tuning cost runs its plants on), or unset for the CPUs this process may use")
    return max(1, min(wanted, int(tasks)))


def _block_stop_signals() -> None:
    """A task thread's first act: keep the stop signals for the main thread (:mod:`flexid.interrupts`)."""
    import signal

    from flexid.interrupts import STOP_SIGNALS

    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)


class TaskThreads:
    """Independent tasks side by side on up to ``threads`` threads (a ``ThreadPoolExecutor``, started
    on first use), results in the order of the tasks.

    Meant for compiled loops that release the GIL (numba ``nogil``): each task must write only its
    own arrays, so the results are the same, bit for bit, whatever the number of threads. With one
    thread, or one task, the tasks run in the calling thread, in order.
    """

    def __init__(self, threads: int):
        self.threads = max(1, int(threads))
        self._pool = None

    def map(self, fn, items) -> list:
        """``[fn(x) for x in items]``, the calls spread over the threads."""
        items = list(items)
        if self.threads == 1 or len(items) < 2:
            return [fn(x) for x in items]
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="flexid-plants",
                                            initializer=_block_stop_signals)
        return list(self._pool.map(fn, items))
