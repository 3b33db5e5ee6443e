"""``flexid sweep``: every grid point as a full run on dask.distributed, then the aggregation.

Layout under ``DIR/<sweep name>/``:

* ``<point id>/config.yaml`` -- the point's config (the base with the grid values, ``name`` = the
  point id), so ``flexid run <point id>/config.yaml --runs-dir DIR/<sweep name>`` reruns one point
  by hand; ``<point id>/<stage>/`` -- the four stages' artifacts and manifests, as a single run;
  ``<point id>/sweep.log`` -- what the last sweep did there (stages run or skipped, the error,
  and for an internal failure its traceback).
* ``summary.csv``, ``summary.json`` (rows, statistics per optimiser), ``report.md``, ``plots/``;
  ``cross.csv``, ``cross.json`` with ``cross_evaluate: true``; ``run_log.json`` (per point the
  stages that ran and their wall times: the only file that changes between identical reruns).

Each point runs :func:`flexid.stages.pipeline.run`, so a point whose stages are current is
skipped stage by stage. Exit status (:attr:`SweepOutcome.exit_code`): 0 when every point ran;
1 when any point failed for an internal reason (a bug; its traceback is in its ``sweep.log``);
else 2 when some failed for bad input (config value, stale or corrupt input).
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import logging
import os
import sys
import time
import traceback
from collections import Counter
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path

from flexid import interrupts
from flexid.documents import Report, ShaperDocument, Summary
from flexid.errors import UpstreamError, UserError
from flexid.plots.worker import start_resource_tracker
from flexid.store.documents import read_document
from flexid.store.encoding import atomic_write_bytes, to_json_bytes
from flexid.store.folder import SWEEP_LOG, RunFolder
from flexid.sweep import summary as agg
from flexid.sweep.cross import CROSS_METRICS, cross_point, plant_key
from flexid.sweep.grid import Point, Sweep, one_line
from flexid.text import format_value

CONFIG = "config.yaml"


@dataclass(frozen=True)
class PointOutcome:
    """What happened to one point: ``status`` ok / failed; ``kind`` input / internal for a failure."""

    id: str
    status: str
    kind: str | None
    error: str | None
    stages: dict
    wall_time: float
    #: CPU time of the worker process on the point, s (below wall_time when the machine is shared)
    cpu_time: float = 0.0


@dataclass(frozen=True)
class SweepOutcome:
    root: Path
    points: list[PointOutcome]
    rows: list[dict]
    exit_code: int
    #: wall time, s, of the phases: ``cluster`` (start or connect), ``points``, ``cross``, ``aggregate``; and ``workers``
    timings: dict


def run_point(config_path: str, runs_dir: str, config_text: str | None = None) -> PointOutcome:
    """Run one point's pipeline (on a dask worker); never raises for a failing point.

    Parameters
    ----------
    config_path : str
        The point's ``config.yaml``.
    runs_dir : str
        The sweep folder (the point's run folder is ``runs_dir/<name>``).
    config_text : str, optional
        The point's config: written to ``config_path`` first (when it differs), so a point's
        folder appears when the point starts, not when the sweep is submitted.
    """
    from flexid.settings import load_config
    from flexid.stages import StageContext, pipeline

    t0, c0 = time.perf_counter(), time.process_time()
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    log = io.StringIO()
    stages: dict = {}
    kind = error = None
    pid = Path(config_path).parent.name
    try:
        if config_text is not None:
            write_config(Path(config_path), config_text)
        config, text = load_config(config_path)
        pid = config.name
        run = RunFolder(Path(runs_dir), config.name, Path(config_path), default_runs_dir=False)
        ctx = StageContext(config=config, config_text=text, run=run, quiet=True)
        # as `flexid run`: hold the point's run folder, repair what a killed run left, then run
        with run.lock(0.0), contextlib.redirect_stderr(log):  # stage warnings go to the point's log
            for line in run.recover():
                log.write(f"note: {line}\n")
            stages = pipeline.run(ctx)
    except (UserError, OSError) as exc:
        kind, error = "input", one_line(exc)
    except Exception as exc:  # a bug: keep the sweep going, the traceback goes to the point's log
        kind, error = "internal", one_line(f"{type(exc).__name__}: {exc}")
        log.write(traceback.format_exc())
    wall = time.perf_counter() - t0
    head = [f"sweep point {pid}, started {started}, {wall:.2f} s"]
    head += [f"{s}: " + ("skipped (up to date)" if t is None else f"ran in {t:.2f} s") for s, t in stages.items()]
    head.append("status: ok" if error is None else f"status: failed ({kind}): {error}")
    with contextlib.suppress(OSError):
        atomic_write_bytes(Path(config_path).parent / SWEEP_LOG, ("\n".join(head) + "\n" + log.getvalue()).encode())
    return PointOutcome(id=pid, status="ok" if error is None else "failed", kind=kind, error=error,
                        stages=stages, wall_time=wall, cpu_time=time.process_time() - c0)


def write_config(path: Path, text: str) -> None:
    """Write a point's ``config.yaml`` (only when its text changed, so a current point stays current)."""
    data = text.encode("utf-8")
    if not (path.is_file() and path.read_bytes() == data):
        atomic_write_bytes(path, data)


#: most local worker processes per CPU this process may use: the points are CPU-bound, so more processes than
#: cores only share them (and each costs its memory and start-up); ``--workers 1000000`` tried to start that many
MAX_WORKERS_PER_CPU = 4


def local_workers(requested: int | None, points: int, cpus: int) -> int:
    """Worker processes of the local cluster for ``points`` points to run on ``cpus`` CPUs.

    ``requested`` (``--workers``; None: one per CPU), never more than the points to run (a worker
    without a point only costs its start-up), at least 1. :class:`UserError` (exit 2) for a request
    above :data:`MAX_WORKERS_PER_CPU` × ``cpus``.
    """
    limit = MAX_WORKERS_PER_CPU * cpus
    if requested is not None and requested > limit:
        raise UserError(f"--workers {requested}: at most {limit} ({MAX_WORKERS_PER_CPU} per CPU this process may use, "
                        f"{cpus} here): the points are CPU-bound, more processes than cores only share them")
    return max(1, min(requested or cpus, points))


def _client(scheduler: str | None, workers: int | None, dashboard: bool):
    """A dask client: to ``scheduler`` if given, else to a new LocalCluster of ``workers`` worker processes."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError) as exc:
            raise UserError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        except (ValueError, TypeError) as exc:  # distributed parses the address before connecting
            raise UserError(f"--scheduler {scheduler!r}: not a dask scheduler address ({exc}); give one such as "
                            f"tcp://host:8786") from None
    import dask

    from flexid.threads import PLANT_THREADS_VARIABLE, available_cpus

    # without the dashboard the scheduler still serves its health routes: on a free port, not 8787
    http = {"dashboard_address": ":8787"} if dashboard else {"scheduler_kwargs": {"dashboard": False, "dashboard_address": ":0"}}
    spawn = worker_environ(os.environ, dask.config.get("distributed.nanny.pre-spawn-environ", None) or {})
    # each worker's share of the cores for RobustCost's plant threads, unless the user chose (flexid.threads)
    spawn[PLANT_THREADS_VARIABLE] = os.environ.get(PLANT_THREADS_VARIABLE, str(max(1, available_cpus() // workers)))
    with dask.config.set({"distributed.nanny.pre-spawn-environ": spawn}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               silence_logs=logging.CRITICAL, **http)
    return Client(cluster), cluster


@contextlib.contextmanager
def _dask(scheduler: str | None, workers: int | None, dashboard: bool):
    """The sweep's dask client (:func:`_client`), closed on the way out, client first, then the local cluster.

    A stop signal while the cluster starts, or while client and cluster close, is held back
    (:meth:`flexid.interrupts.StopState.deferred`) until that call returns: raised inside
    ``LocalCluster(...)`` it left a half-started cluster to distributed's exit hook, which printed
    an ``AssertionError: Status.init`` traceback after the ``interrupted:`` line and left a worker
    process behind (4 in 6 SIGTERMs 2.9-3.5 s into a sweep). The stop then takes effect: a cluster
    that had started is closed before the exception leaves. SIGTERM stays unblocked in the workers:
    the nanny ends them with it.
    """
    stop = interrupts.STOP
    client = cluster = None
    try:
        with stop.deferred():
            if not scheduler:
                start_resource_tracker()  # first: its start unblocks SIGINT in this thread; SIGHUP stays blocked in it
            # the cluster's threads and worker processes start with the terminal's signals blocked (a mask
            # threads and exec keep): Ctrl-C or a hang-up reaches the whole process group, and a worker that
            # took it printed a KeyboardInterrupt traceback; the workers are stopped by closing the cluster
            with interrupts.held(interrupts.TERMINAL_SIGNALS):
                client, cluster = _client(scheduler, workers, dashboard=dashboard)
        yield client
    finally:
        with stop.deferred():
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()


def worker_environ(environ, pre_spawn: dict) -> dict:
    """dask's ``pre-spawn-environ`` for the sweep's workers, with this process's BLAS thread counts.

    dask sets ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS`` and ``OPENBLAS_NUM_THREADS`` to 1 in its
    workers; the CLI has already chosen the counts (:mod:`flexid.threads`: 1, or the user's
    choice), and a point must compute with the same as ``flexid run`` does, or its last digits
    differ. So the workers get exactly this process's values of those variables, and none it lacks.
    """
    from flexid.threads import BLAS_THREAD_VARIABLES

    env = {k: v for k, v in pre_spawn.items() if k not in BLAS_THREAD_VARIABLES}
    env.update({k: environ[k] for k in BLAS_THREAD_VARIABLES if k in environ})
    return env


#: the documents a point's summary row reads: key -> stage
ROW_DOCUMENTS = {"model": "identify", "result": "tune", "report": "evaluate"}
#: the documents the cross-evaluation reads of a controller point: the beam, the controllers, the shaper
CROSS_DOCUMENTS = (("simulate", "summary"), ("evaluate", "report"), ("tune", "result"))


def _read_artifact(root: Path, pid: str, stage: str, key: str):
    """Point ``pid``'s JSON artifact ``key`` of ``stage`` as its document (:func:`flexid.store.documents.read_document`):
    :class:`UpstreamError` naming the file, and the stage command that rewrites it, when it is missing, unreadable or
    invalid."""
    folder = RunFolder(root, pid, root / pid / CONFIG, default_runs_dir=False)
    return read_document(folder.path(stage, key), stage, key, folder.command(stage))[1]


def _row_documents(root: Path, o: PointOutcome) -> tuple[PointOutcome, dict]:
    """An ok point's row documents (:data:`ROW_DOCUMENTS`, key -> document) with its outcome; a point whose document is
    missing, unreadable or invalid is failed (input), the error naming the file, rather than a row without its numbers.
    A failed point has no documents to read."""
    if o.status != "ok":
        return o, {}
    try:
        return o, {key: _read_artifact(root, o.id, stage, key) for key, stage in ROW_DOCUMENTS.items()}
    except UpstreamError as exc:
        return replace(o, status="failed", kind="input", error=one_line(exc)), {}


def _stderr(line: str) -> None:
    """A warning or failure line of the sweep on stderr (also under --quiet; a closed stderr loses it)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        print(line, file=sys.stderr, flush=True)


def run_sweep(sweep: Sweep, runs_dir: Path, *, scheduler: str | None = None, workers: int | None = None,
              quiet: bool = False, echo=print, warn=_stderr) -> SweepOutcome:
    """Run every point of ``sweep`` on dask and aggregate (see the module docstring).

    Parameters
    ----------
    sweep : Sweep
        From :func:`flexid.sweep.grid.load_sweep`.
    runs_dir : Path
        ``DIR``; the sweep's folder is ``DIR/<sweep.name>``.
    scheduler : str, optional
        Address of an existing dask scheduler (its workers must see ``DIR`` at the same path).
    workers : int, optional
        Worker processes of the local cluster (default: the cores this process may use).
    quiet : bool
        No progress bar and no echo.
    echo, warn : callable
        Where the progress lines go (``echo``, silenced by ``quiet``), and the warning and failed-point lines
        (``warn``, default stderr; never silenced: docs/contract.md).
    """
    if scheduler and workers:
        raise UserError("--workers sizes the local cluster; with --scheduler the cluster's own workers run the points")
    if not scheduler:
        from flexid.threads import available_cpus

        local_workers(workers, len(sweep.points), available_cpus())  # a request the machine cannot hold: before anything
    say = (lambda *_: None) if quiet else echo
    root = (Path(runs_dir) / sweep.name).resolve()
    from flexid.api import is_run_folder

    if is_run_folder(root):  # its points, summary and plots would land among that run's stage folders
        raise UserError(f"{root}: a run's folder (it holds stage folders), not a sweep's: the sweep would write its "
                        f"points and summary among them; give the sweep another name (name: in {sweep.path}) or "
                        f"another --runs-dir")
    tally = Tally(len(sweep.points), root=root, started=time.time() - 0.05, ids=tuple(p.id for p in sweep.points))
    try:
        # one sweep at a time in a sweep folder (the points' own folders are locked by their runs)
        with RunFolder(root.parent, sweep.name, sweep.path, default_runs_dir=False).lock(0.0):
            return _run_locked(sweep, root, scheduler, workers, quiet, say, warn, tally)
    except KeyboardInterrupt:
        raise interrupts.Stopped(tally.interrupted(sweep.name)) from None
    except Exception as exc:
        if not interrupts.STOP.requested:
            raise
        # a stop dask turned into another error (a cancelled future, a closed comm)
        raise interrupts.Stopped(tally.interrupted(sweep.name)) from exc


@dataclass
class Tally:
    """How far a sweep got, for the message of an interruption."""

    total: int
    #: cluster (starting or connecting), points, cross, aggregate
    phase: str = "cluster"
    finished: int = 0
    ok: int = 0
    #: the sweep folder and the time.time() the sweep started: a point whose sweep.log was written
    #: since then has finished, even if its result had not reached this process when it stopped
    root: Path | None = None
    started: float = 0.0
    ids: tuple = ()

    def count_logs(self) -> None:
        """Raise ``finished``/``ok`` to what the points' ``sweep.log`` files written since the start say."""
        if self.root is None:
            return
        finished = ok = 0
        for pid in self.ids:
            log = self.root / pid / SWEEP_LOG
            try:
                if log.stat().st_mtime < self.started:
                    continue
                text = log.read_text(encoding="utf-8", errors="replace")
            except OSError:
                continue
            finished += 1
            ok += "\nstatus: ok\n" in text
        if finished > self.finished:
            self.finished, self.ok = finished, ok

    def interrupted(self, name: str) -> str:
        """What an interruption left: which points are committed, and what to do."""
        self.count_logs()
        if self.phase in ("cross", "aggregate"):
            return (f"sweep {name}: all {self.total} points had finished ({self.ok} ok) and are committed; the "
                    f"{'cross-evaluation' if self.phase == 'cross' else 'summary'} was not finished and summary.csv "
                    f"is not updated: rerun the sweep (its finished points are skipped)")
        if self.finished == 0 and self.phase == "cluster":
            return f"sweep {name}: no point had started (the dask cluster was starting); nothing was run"
        if self.finished >= self.total:  # stopped while the cluster closed, before the summary
            return (f"sweep {name}: all {self.total} points had finished ({self.ok} ok) and are committed; summary.csv "
                    f"is not updated: rerun the sweep (its finished points are skipped)")
        return (f"sweep {name}: {self.finished} of {self.total} points had finished ({self.ok} ok) and are committed; "
                f"the other {self.total - self.finished} had not started or not finished (a point keeps the stages it "
                f"committed) and summary.csv is not updated: rerun the sweep to finish (finished points are skipped)")


def _fail_invalid_points(sweep: Sweep, root: Path, outcomes: dict, tally: Tally) -> list[Point]:
    """Fail every invalid point at once (its folder holds its config and the message); the valid points."""
    for p in sweep.points:
        if p.error is not None:
            outcomes[p.id] = PointOutcome(p.id, "failed", "input", p.error, {}, 0.0)
            write_config(root / p.id / CONFIG, p.config_text)
            atomic_write_bytes(root / p.id / SWEEP_LOG, f"sweep point {p.id}\nstatus: failed (input): {p.error}\n".encode())
            tally.finished += 1
    return [p for p in sweep.points if p.error is None]


def _run_points(client, sweep: Sweep, root: Path, todo: list[Point], quiet: bool, outcomes: dict, tally: Tally) -> None:
    """Submit the points to the cluster and collect their outcomes as they finish (progress bar on a TTY)."""
    from distributed import as_completed

    from flexid.progress import progress

    futures = [client.submit(run_point, str(root / p.id / CONFIG), str(root), p.config_text,
                             key=f"flexid-{sweep.name}-{p.id}", pure=False) for p in todo]
    with progress(len(futures), "sweep points", quiet) as bar:
        for fut in as_completed(futures):
            try:
                res = fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or could not unpickle
                if interrupts.STOP.requested:
                    raise
                pid = str(fut.key).removeprefix(f"flexid-{sweep.name}-")
                res = PointOutcome(pid, "failed", "internal", one_line(f"{type(exc).__name__}: {exc}"), {}, 0.0)
            outcomes[res.id] = res
            tally.finished += 1
            tally.ok += res.status == "ok"
            bar.update(1)


def _on_cluster(sweep: Sweep, root: Path, todo: list[Point], scheduler: str | None, workers: int | None, quiet: bool,
                say, warn, tally: Tally, outcomes: dict, timings: dict) -> list[dict] | None:
    """Run ``todo`` (and the cross-evaluation) on a dask cluster; the cross entries (None without cross_evaluate)."""
    t0 = time.perf_counter()
    tty = sys.stderr.isatty() and not quiet
    # the dashboard's pages need bokeh (the "dashboard" extra): here for the local cluster, there for a remote scheduler
    local_dashboard = tty and not scheduler and importlib.util.find_spec("bokeh") is not None
    cross = None
    if not scheduler:
        from flexid.threads import available_cpus

        workers = local_workers(workers, len(todo), available_cpus())
    with _dask(scheduler, workers, local_dashboard) as client:  # closed (client, then cluster) on any way out
        timings["cluster"] = time.perf_counter() - t0
        if local_dashboard or (tty and scheduler and _serves_dashboard(client)):
            say(f"sweep: dask dashboard {client.dashboard_link}")
        timings["workers"] = w = len(client.scheduler_info().get("workers", {}))
        say(f"sweep {sweep.name}: on {w} worker{'s' * (w != 1)}")
        t1 = time.perf_counter()
        tally.phase = "points"
        _run_points(client, sweep, root, todo, quiet, outcomes, tally)
        timings["points"] = time.perf_counter() - t1
        if sweep.cross_evaluate:
            t3 = time.perf_counter()
            tally.phase = "cross"
            cross = _cross(client, sweep, root, outcomes, warn)
            timings["cross"] = time.perf_counter() - t3
    return cross


def _serves_dashboard(client) -> bool:
    """Whether the scheduler of ``client`` serves the dashboard's pages: it has bokeh (else its page only says "Dask
    needs bokeh"); asked on the scheduler (a lambda, pickled by value: the scheduler need not have flexid)."""
    try:
        return bool(client.run_on_scheduler(lambda: importlib.util.find_spec("bokeh") is not None))
    except Exception:  # a scheduler that refuses to run functions (distributed.scheduler.pickle: false): no address
        return False


def _run_locked(sweep: Sweep, root: Path, scheduler: str | None, workers: int | None, quiet: bool, say, warn,
                tally: Tally) -> SweepOutcome:
    outcomes: dict[str, PointOutcome] = {}
    todo = _fail_invalid_points(sweep, root, outcomes, tally)
    n = len(sweep.points)
    say(f"sweep {sweep.name}: {n} point{'s' * (n != 1)} ({len(todo)} to run or check, {n - len(todo)} invalid) -> {root}")
    t0 = time.perf_counter()
    timings = {"cluster": 0.0, "points": 0.0, "cross": 0.0, "aggregate": 0.0, "workers": 0}
    cross = _on_cluster(sweep, root, todo, scheduler, workers, quiet, say, warn, tally, outcomes, timings) if todo else None
    tally.phase = "aggregate"
    t2 = time.perf_counter()
    ordered, rows = aggregate(sweep, root, [outcomes[p.id] for p in sweep.points], cross)
    timings["aggregate"] = time.perf_counter() - t2
    wall = time.perf_counter() - t0
    _write_run_log(root, sweep, ordered, wall, scheduler, timings)
    failed = [o for o in ordered if o.status != "ok"]
    ran = sum(any(t is not None for t in o.stages.values()) for o in ordered if o.status == "ok")
    say(f"sweep {sweep.name}: {len(ordered) - len(failed)} ok ({ran} ran, {len(ordered) - len(failed) - ran} up to date), "
        f"{len(failed)} failed in {wall:.1f} s -> {root / 'summary.csv'}")
    for o in failed:  # errors are printed even with --quiet
        warn(f"  failed {o.id}: {o.error}")
    code = 0 if not failed else (1 if any(o.kind == "internal" for o in failed) else 2)
    return SweepOutcome(root=root, points=ordered, rows=rows, exit_code=code, timings=timings)


def plant_labels(groups: list[list[Point]]) -> list[str]:
    """A label per FD beam of the sweep (``groups``: the points on each beam, one list per beam), unique.

    The ``simulate.*`` grid values every point on the beam shares (``simulate.payload_mass=0.02``); a beam
    of one point without them is named by its point id; a beam that the points share with no such value
    (a grid of seeds or identify/tune keys: one beam) is ``beam`` (``beam 1``, ``beam 2``, … if more are). The
    first point's values alone had named a beam shared by points of other values (``tuned on seed=1`` for a
    controller tuned at seed 2).
    """
    labels = []
    for group in groups:
        first = group[0].values
        common = {k: v for k, v in first.items() if (k == "simulate" or k.startswith("simulate."))
                  and all(q.values.get(k) == v for q in group)}
        label = ",".join(f"{k}={format_value(v)}" for k, v in common.items())
        labels.append(label or (group[0].id if len(group) == 1 else "beam"))
    counts, seen = Counter(labels), Counter()
    for i, label in enumerate(labels):
        seen[label] += 1
        if counts[label] > 1:
            labels[i] = f"{label} {seen[label]}"
    return labels


def _cross(client, sweep: Sweep, root: Path, outcomes: dict, warn) -> list[dict]:
    """Cross-evaluation on the cluster, one task per controller point; a point whose documents it cannot read or use
    is left out with a warning (the rest still count)."""
    beams: dict[bytes, tuple[Summary, list[Point]]] = {}  # plant key -> (summary.json, the points on that beam)
    beam_of: dict[str, bytes] = {}
    reports: dict[str, Report] = {}
    shapers: dict[str, ShaperDocument | None] = {}  # tune.shaper, on the reference of the controller as evaluated
    for p in [p for p in sweep.points if outcomes[p.id].status == "ok"]:
        try:
            summary, report, result = (_read_artifact(root, p.id, stage, key) for stage, key in CROSS_DOCUMENTS)
        except UpstreamError as exc:
            warn(f"warning: cross-evaluation of {p.id} skipped: {one_line(exc)}")
            continue
        beam_of[p.id] = key = plant_key(summary)
        beams.setdefault(key, (summary, []))[1].append(p)
        reports[p.id], shapers[p.id] = report, result.shaper
    names = dict(zip(beams, plant_labels([group for _, group in beams.values()])))
    label_of = {pid: names[key] for pid, key in beam_of.items()}
    plant_list = [(names[key], summary) for key, (summary, _) in beams.items()]
    futures = {pid: client.submit(cross_point, pid, label_of[pid], report, str(root / pid / CONFIG), plant_list,
                                  shapers[pid], pure=False)
               for pid, report in reports.items()}
    entries: list[dict] = []
    for pid, fut in futures.items():
        try:
            entries.extend(fut.result())
        except Exception as exc:  # one point's documents the cross table cannot use: the rest still count
            warn(f"warning: cross-evaluation of {pid} failed: {one_line(f'{type(exc).__name__}: {exc}')}")
    return entries


def aggregate(sweep: Sweep, root: Path, outcomes: list[PointOutcome],
              cross: list[dict] | None = None) -> tuple[list[PointOutcome], list[dict]]:
    """Read the ok points' documents, write summary.csv/json, report.md, plots (and the cross table).

    Returns the outcomes (an ok point whose document is missing, unreadable or invalid now failed, the error naming
    the file: :func:`_row_documents`) and the rows.
    """
    read = [_row_documents(root, o) for o in outcomes]
    outcomes = [o for o, _ in read]
    rows = [agg.point_row(p.values, p.id, o.status, o.error, **docs) for p, (o, docs) in zip(sweep.points, read)]
    cols = agg.columns(rows, sweep.keys)
    rows = agg.complete(rows, cols)
    stats = agg.statistics(rows, sweep.keys)
    figures = _plots(root, sweep, rows, cross)
    doc = {"sweep": sweep.name, "base": sweep.base.name, "overrides": sweep.overrides, "grid": sweep.grid,
           "columns": cols, "rows": rows,
           "failed": [{"point": r["point"], "error": r["error"]} for r in rows if r["status"] != "ok"],
           "statistics": stats}
    atomic_write_bytes(root / "summary.json", to_json_bytes(doc))
    atomic_write_bytes(root / "summary.csv", agg.to_csv(rows, cols).encode("utf-8"))
    if cross is not None:
        ccols = ["controller", "optimizer", "tuned_on", "plant", "stable", "spectral_radius", *CROSS_METRICS, "error"]
        atomic_write_bytes(root / "cross.json", to_json_bytes({"sweep": sweep.name, "entries": cross}))
        atomic_write_bytes(root / "cross.csv", agg.to_csv(cross, ccols).encode("utf-8"))
    atomic_write_bytes(root / "report.md",
                       agg.render_report(sweep.name, sweep.grid, rows, stats, figures, cross).encode("utf-8"))
    return outcomes, rows


def _plots(root: Path, sweep: Sweep, rows: list[dict], cross: list[dict] | None) -> list[str]:
    """Draw the sweep's figures into ``root/plots`` (each written atomically); return their names."""
    from flexid.plots import sweep as plots

    out: list[str] = []

    def save(name: str, fig) -> None:
        if fig is None:
            return
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        atomic_write_bytes(root / "plots" / name, buf.getvalue())
        out.append(name)

    ok = agg.as_samples([r for r in rows if r["status"] == "ok"])  # an unstable loop's metrics are not drawn
    if not ok:
        return out
    opts = agg.optimizers_of(rows[:1])
    save("cost_boxplot.png", plots.cost_boxplot(ok, opts, agg.group_keys(sweep.keys)))
    save("feasible_rate.png", plots.feasible_rate(ok, opts))
    if "simulate.payload_mass" in sweep.grid:
        save("metrics_vs_payload.png", plots.metrics_against(ok, opts, "simulate.payload_mass", "payload mass, kg"))
    if cross:
        for opt in agg.optimizer_order(c["optimizer"] for c in cross):
            tuned, run, med, stab = agg.cross_matrix(cross, opt)
            save(f"cross_{opt}.png", plots.cross_heatmap(tuned, run, med, stab, opt))
    return out


def _write_run_log(root: Path, sweep: Sweep, outcomes: list[PointOutcome], wall: float,
                   scheduler: str | None, timings: dict) -> None:
    atomic_write_bytes(root / "run_log.json", to_json_bytes({
        "sweep": sweep.name,
        "finished_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_time_s": round(wall, 3),
        "scheduler": scheduler or "local",
        "workers": timings["workers"],
        "phases_s": {k: round(timings[k], 3) for k in ("cluster", "points", "cross", "aggregate")},
        "points": {o.id: {"status": o.status, "kind": o.kind, "error": o.error, "wall_time_s": round(o.wall_time, 3), "cpu_time_s": round(o.cpu_time, 3),
                          "stages": {s: (None if t is None else round(t, 3)) for s, t in o.stages.items()}}
                   for o in outcomes},
    }))
