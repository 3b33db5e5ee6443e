"""The ``flexid`` command line: one subcommand per stage, plus ``run`` for the pipeline.

Exit codes: 0 success; 2 bad usage, bad config or missing/stale/corrupt input (a message,
no traceback); 1 an unexpected internal failure.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from contextlib import contextmanager
from enum import Enum
from pathlib import Path

import typer

from flexid import __version__, interrupts
from flexid.deferred import defer_numpy_extras
from flexid.errors import ConfigError, UpstreamError, UserError
from flexid.plots.worker import PlotProcessDied
from flexid.threads import single_threaded_blas

DEFAULT_RUNS_DIR = Path("runs")
#: the options that print a command's help
HELP_OPTIONS = ("-h", "--help")

app = typer.Typer(
    name="flexid",
    help=(
        "Flexible-manipulator pipeline (Gol Zardian, Mat Darus & Miveh): simulate a flexible "
        "link by finite differences, identify an ARX model by RLS, tune a discrete PID (eq. 24 or "
        "2-DOF) by GA, PSO and DE, and evaluate the loops on the model and on the simulated beam. Artifacts go "
        "to RUNS_DIR/<name>/<stage>/ (MCAP + JSON + plots)."
    ),
    epilog=(
        "Exit codes: 0 success; 2 bad usage, bad config, or missing/stale/corrupt input (the message "
        "names the file, the key and the command to run first); 1 internal error; 130 interrupted. See README.md and docs/."
    ),
    no_args_is_help=True,
    context_settings={"help_option_names": list(HELP_OPTIONS)},
    add_completion=True,
    pretty_exceptions_enable=False,
)

ConfigArg = typer.Argument(..., help="YAML config file (see configs/paper.yaml for every key).", show_default=False)


def _runs_dir(value) -> Path:
    if not str(value).strip():
        raise typer.BadParameter("must name a folder (an empty value would write into the current folder; use '.' for that)")
    return Path(value)


RunsDirOpt = typer.Option(str(DEFAULT_RUNS_DIR), "--runs-dir", help="folder that holds the run folders", parser=_runs_dir)
QuietOpt = typer.Option(False, "--quiet", "-q", help="no progress bars or tables; errors are still printed")
WaitOpt = typer.Option(
    0.0, "--wait", min=0.0, max=86400.0,
    help="seconds to wait for a run folder another flexid process is working in (0: exit 2 at once, naming it)",
)


class PlotFormat(str, Enum):
    """File format of the figures in <stage>/plots/ (the values of flexid.stages.PLOT_FORMATS)."""

    png = "png"
    svg = "svg"
    pdf = "pdf"


PlotFormatOpt = typer.Option(PlotFormat.png, "--plot-format", help="file format of the figures in <stage>/plots/",
                             case_sensitive=False)


#: the pipeline's stages in order (flexid.settings.STAGES, not imported here: --help stays light)
_STAGES = ("simulate", "identify", "tune", "evaluate")


@contextmanager
def _plot_process(stages=_STAGES):
    """Plot processes started before anything heavy is imported (None where fork is unavailable).

    The first imports matplotlib and the figure modules of ``stages`` while this process
    imports numpy/scipy, reads the config and computes, then forks the others; they are
    killed on any error (and on Ctrl-C/SIGTERM) and closed at the end.
    """
    from flexid.plots.worker import PlotWorker, configured_processes, fork_available

    modules = tuple(f"flexid.plots.{stage}" for stage in stages)
    worker = None
    try:
        with interrupts.held():  # a stop cannot fall between taking (or forking) the lanes and holding them here
            worker = _EARLY_WORKER.pop() if _EARLY_WORKER else None
            if worker is not None and worker.modules != modules:  # not the command main() expected (cannot happen via main)
                worker.abort()
                worker = None
            if worker is None and fork_available():
                worker = PlotWorker(processes=configured_processes(), modules=modules).start()
        yield worker
    except BaseException:
        if worker is not None:
            worker.abort()
        raise
    if worker is not None:
        worker.close()


def _context(config_path: Path, runs_dir: Path, quiet: bool, plot_worker=None, plot_format: str = "png"):
    from flexid.settings import load_config
    from flexid.stages import StageContext
    from flexid.store.artifacts import RunFolder

    config, text = load_config(config_path)
    run = RunFolder(runs_dir, config.name, config_path, default_runs_dir=(runs_dir == DEFAULT_RUNS_DIR))
    return StageContext(config=config, config_text=text, run=run, quiet=quiet, plot_worker=plot_worker,
                        plot_format=PlotFormat(plot_format).value)


def _locked(ctx, wait: float, body) -> None:
    """Run ``body()`` holding the run folder's lock, after repairing what a killed run left."""
    config_path = ctx.run.config_path
    with ctx.run.lock(wait, notify=lambda msg: typer.echo(f"waiting: {msg}", err=True)):
        for line in ctx.run.recover():
            typer.echo(f"note: {line}", err=True)
        try:
            body()
        except ConfigError as exc:  # raised while running (a key that only the artifacts can check)
            if not str(exc).startswith(str(config_path)):
                raise ConfigError(f"{config_path}: {exc}") from None
            raise


def _interrupted(note: str) -> typer.Exit:
    """Say ``interrupted: note`` (once per command) and return the exit to raise (130)."""
    _REPORTED.append(True)
    typer.echo(f"interrupted: {note}", err=True)
    return typer.Exit(130)


def _guarded(fn, *args) -> None:
    """Run ``fn``; user errors become a message and exit 2, anything else exit 1."""
    _STARTED.append(True)
    running = interrupts.not_committed("the stage that was running")
    try:
        fn(*args)
    except UserError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(exc.exit_code) from None
    except KeyboardInterrupt as exc:
        raise _interrupted(getattr(exc, "stage_note", None) or running) from None
    except typer.Exit:
        raise
    except PlotProcessDied as exc:  # killed from outside (OOM killer, kill -9): not a bug in flexid
        typer.echo(f"error: {exc}; the stage was not committed (its previous artifacts, if any, are unchanged)",
                   err=True)
        raise typer.Exit(1) from None
    except OSError as exc:  # the file system refused (runs dir is a file, disk full, permissions)
        where = f": {exc.filename}" if exc.filename else ""
        typer.echo(f"error: {exc.strerror or exc}{where}", err=True)
        raise typer.Exit(2) from None
    except Exception:
        if interrupts.requested() is not None:  # the stop, turned into another error on its way (flexid/interrupts.py)
            raise _interrupted(running) from None
        typer.echo("internal error (a bug in flexid; please report it with this traceback):", err=True)
        traceback.print_exc(file=sys.stderr)
        raise typer.Exit(1) from None
    if interrupts.requested() is not None:  # a stop a library swallowed, after the last check: not a success
        raise _interrupted(interrupts.AFTER_LAST_COMMIT)


def _prepare_before_lock(ctx, stages, force: bool = True) -> None:
    """Read a recording before the run folder is locked (so a bad one leaves the runs folder as it was);
    for ``run`` (``force=False``) only when ingest will run."""
    if "ingest" in stages and ctx.config.ingest is not None and (force or ctx.run.staleness("ingest", ctx.config)):
        from flexid.stages import ingest

        ctx.prepared["ingest"] = ingest.prepare(ctx)


def _stage_command(stage: str, summary: str):
    def command(config: Path = ConfigArg, runs_dir: Path = RunsDirOpt, quiet: bool = QuietOpt,
                wait: float = WaitOpt, plot_format: PlotFormat = PlotFormatOpt) -> None:
        def go():
            _FAST_EXIT.append(True)
            with _plot_process((stage,)) as worker:
                from flexid.stages import run_stage

                ctx = _context(config, runs_dir, quiet, worker, plot_format)
                _prepare_before_lock(ctx, (stage,))
                _locked(ctx, wait, lambda: run_stage(ctx, stage))

        _guarded(go)

    command.__doc__ = summary
    command.__name__ = stage
    return command


app.command("simulate")(
    _stage_command(
        "simulate",
        "Simulate the hub-beam-payload by finite differences under the simulate.torque excitation "
        "(bang_bang, prbs, multisine, chirp), and the optional simulate.validation experiment. Writes "
        "signals.mcap (topic /signals), validation.mcap, summary.json (natural frequencies, λ²) and plots.",
    )
)
app.command("ingest")(
    _stage_command(
        "ingest",
        "Read the recordings of ingest.estimation (and ingest.validation) -- delimited text, .mat or MCAP "
        "(JSON or ROS 2 CDR) -- check, trim, grid, scale and detrend them. Writes signals.mcap (/signals: t and "
        "one field per channel), validation.mcap, summary.json (jitter, clipping, gaps, excited band) and plots.",
    )
)
app.command("identify")(
    _stage_command(
        "identify",
        "Fit ARX models of every order in identify.orders by recursive least squares on the "
        "simulated torque and tip signals, validate them, and pick the best. Writes model.json, fit.mcap, plots.",
    )
)
app.command("tune")(
    _stage_command(
        "tune",
        "Tune a discrete PID (eq. 24, or 2-DOF with tune.controller: pid2dof) by the optimisers in "
        "tune.optimizers (GA and PSO of the paper, DE) on the identified model and optionally FD beam "
        "variants, with tune.cost (eq. 25's MSE by default) and tune.constraints. Writes result.json, history.mcap, plots.",
    )
)
app.command("evaluate")(
    _stage_command(
        "evaluate",
        "Test the tuned loops on the ARX model and on the FD beam, with and without the repeating-sequence "
        "disturbance; step metrics, margins, report.json, report.md, responses.mcap, plots.",
    )
)


@app.command("run")
def run(
    config: Path = ConfigArg,
    runs_dir: Path = RunsDirOpt,
    quiet: bool = QuietOpt,
    force: bool = typer.Option(False, "--force", help="rerun every stage even if its artifacts are current"),
    wait: float = WaitOpt,
    plot_format: PlotFormat = PlotFormatOpt,
) -> None:
    """Run simulate (or ingest, for a config with an ingest section), identify, tune and evaluate; a stage whose artifacts are current (same config section, same input hashes) is skipped, a stale one reruns with everything downstream."""

    def go():
        _FAST_EXIT.append(True)
        with _plot_process() as worker:
            from flexid.stages import pipeline

            ctx = _context(config, runs_dir, quiet, worker, plot_format)
            _prepare_before_lock(ctx, ("ingest",), force)
            _locked(ctx, wait, lambda: pipeline.run(ctx, force=force))

    _guarded(go)


@app.command("export")
def export(config: Path = ConfigArg, runs_dir: Path = RunsDirOpt, quiet: bool = QuietOpt, wait: float = WaitOpt) -> None:
    """Write RUNS_DIR/<name>/export/model.mat (MATLAB: A, B for idpoly(A, B, 1, 1, 1, 0, Ts), Ts, nk, u_scale, y_scale, a struct per optimiser with Kp, Ki, Kd, b, N, Ts, cost, feasible) and model.npz; notes an infeasible controller; identify and tune must be current."""

    def go():
        from flexid.api import Run
        from flexid.export import export_run, infeasible_notes

        ctx = _context(config, runs_dir, quiet)

        def body():
            paths = export_run(ctx.run, ctx.config)
            ctx.echo(f"export: {paths['mat']}, {paths['npz'].name}")
            for note in infeasible_notes(Run(ctx.run, ctx.config)):
                typer.echo(note, err=True)

        _locked(ctx, wait, body)

    _guarded(go)


@app.command("runs")
def runs(runs_dir: Path = RunsDirOpt) -> None:
    """List every run folder under RUNS_DIR with each stage's status (current / stale / missing / failed / running) and its headline numbers (order, fit %, cost per optimiser, FD stability)."""

    def go():
        from flexid.runs_table import runs_table

        typer.echo(runs_table(runs_dir))

    _guarded(go)


@app.command("show")
def show(config: Path = ConfigArg, runs_dir: Path = RunsDirOpt) -> None:
    """Print one run's summary: stage status (config sections included), model and its modes, controllers, step metrics on the model and the FD beam."""

    def go():
        from flexid.api import Run
        from flexid.runs_table import show_text

        ctx = _context(config, runs_dir, True)
        if not ctx.run.root.is_dir():
            raise UpstreamError(f"{ctx.run.root}: no run folder", ctx.run.command("run"))
        typer.echo(show_text(Run(ctx.run, ctx.config)))

    _guarded(go)


@app.command("sweep")
def sweep(
    sweep_file: Path = typer.Argument(..., help="sweep YAML: {name, base: CONFIG, grid: {dotted.key: \\[values]}} (docs/sweep.md)",
                                      show_default=False),
    scheduler: str = typer.Option(None, "--scheduler", help="address of a running dask scheduler, e.g. tcp://host:8786 "
                                  "(default: a local cluster of worker processes)"),
    workers: int = typer.Option(None, "--workers", min=1, help="worker processes of the local cluster (default: one per core)"),
    runs_dir: Path = RunsDirOpt,
    quiet: bool = QuietOpt,
) -> None:
    """Run every point of a grid of configs as a full run in RUNS_DIR/<sweep>/<point id>/ on dask.distributed (current points are skipped), then write summary.csv, summary.json, report.md and plots. Exit 0 when every point ran, 2 when some failed for bad input, 1 when one failed internally."""
    code = {}

    def go():
        from flexid.sweep import load_sweep, run_sweep

        code["exit"] = run_sweep(load_sweep(sweep_file), runs_dir, scheduler=scheduler, workers=workers, quiet=quiet,
                                 echo=typer.echo).exit_code

    _guarded(go)
    if code.get("exit"):
        raise typer.Exit(code["exit"])


def _version(value: bool) -> None:
    if value:
        typer.echo(f"flexid {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(False, "--version", "-V", callback=_version, is_eager=True, help="print the version and exit"),
) -> None:
    pass


def _terminate(signum, frame):
    # SIGTERM (CI timeouts, kill) and SIGHUP (a closed terminal or ssh session) unwind like
    # Ctrl-C, so a stage removes its temporary folder and the lock is released; the request is
    # also recorded, so a library that swallows the exception only delays it (flexid/interrupts.py)
    interrupts.request(signum)
    if not _ENDED:
        raise KeyboardInterrupt


#: set by the stage commands and ``run``: end the process without the interpreter's teardown
_FAST_EXIT: list[bool] = []
#: set when a command's body starts, and once an "interrupted:" line is printed (a second
#: signal while exiting prints no other)
_STARTED: list[bool] = []
_REPORTED: list[bool] = []


#: set by ``main`` once the command has ended
_ENDED: list[bool] = []


def _exit_now(code) -> None:
    """Flush stdout and stderr and end the process with ``code`` (``SystemExit`` semantics).

    The interpreter's teardown (every module's objects collected one by one) costs ~0.1 s
    after a stage; there is nothing left for it to do: artifacts are closed and committed, the
    lock is released and the plot processes have ended when a command returns.
    """
    if code is None:
        code = 0
    elif not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:  # None: the command was started with the stream closed
                stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


#: the commands that draw figures, and the stages whose figure modules their plot processes import
_FIGURE_COMMANDS = {**{stage: (stage,) for stage in _STAGES}, "ingest": ("ingest",), "run": _STAGES}
#: plot processes :func:`main` started before typer parsed the command line (taken by ``_plot_process``)
_EARLY_WORKER: list = []


def _start_plot_processes_early(argv: list[str]) -> None:
    """Fork the plot processes now if ``argv`` names a command that draws figures.

    Typer's parsing imports pydantic and click (~0.12 s); started before it, the first plot
    process imports matplotlib while this one parses, imports numpy and computes
    (docs/performance.md). Not for ``--help``/``-h``; a command line typer then refuses leaves
    them unused, and :func:`main` kills them.
    """
    if not argv or argv[0] not in _FIGURE_COMMANDS or any(a in HELP_OPTIONS for a in argv[1:]):
        return
    from flexid.plots.worker import PlotWorker, configured_processes, fork_available

    if fork_available():
        modules = tuple(f"flexid.plots.{stage}" for stage in _FIGURE_COMMANDS[argv[0]])
        with interrupts.held():  # a stop during the fork arrives once main() can kill what it forked
            _EARLY_WORKER.append(PlotWorker(processes=configured_processes(), modules=modules).start())


def _kill_early_workers() -> None:
    """Kill the plot processes :func:`_start_plot_processes_early` started that no command took."""
    while _EARLY_WORKER:
        _EARLY_WORKER.pop().abort()


def main() -> None:
    single_threaded_blas()  # before numpy is imported (flexid/threads.py)
    defer_numpy_extras()  # before scipy is imported (flexid/deferred.py)
    for name in ("SIGTERM", "SIGHUP"):  # not one the command was started with ignored (nohup ignores SIGHUP)
        if signal.getsignal(getattr(signal, name)) is not signal.SIG_IGN:
            signal.signal(getattr(signal, name), _terminate)
    sigint = signal.getsignal(signal.SIGINT)
    if sigint is signal.default_int_handler or interrupts.is_early_handler(sigint):  # not if started with it ignored (&)
        signal.signal(signal.SIGINT, _terminate)
    sys.unraisablehook = interrupts.unraisable_hook(sys.unraisablehook)  # a stop fired in a __del__: not printed
    escaped = False
    try:
        try:
            _start_plot_processes_early(sys.argv[1:])
            app()
            code = 0
        except SystemExit as exc:
            code = exc.code
        finally:
            _ENDED.append(True)  # from here a late signal is recorded, not raised: no traceback on the way out
            _kill_early_workers()  # typer refused the command line, or a signal came before the command began
    except KeyboardInterrupt:  # a signal after the command had ended (or was already ending), or before it began
        code, escaped = 130, True
        _ENDED.append(True)
        _kill_early_workers()
    # typer exits 130 silently on a Ctrl-C before the command's body; a stop may also escape the body
    if code == 130 and not _REPORTED and (escaped or interrupts.requested() is not None):
        typer.echo("interrupted: " + (interrupts.BEFORE_START if not _STARTED else
                                      interrupts.AFTER_LAST_COMMIT), err=True)
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):  # ignored, not just quiet: teardown would restore the defaults
        signal.signal(getattr(signal, name), signal.SIG_IGN)
    # not under a profiler or tracer (cProfile, coverage): they write their results at interpreter exit
    if _FAST_EXIT and sys.getprofile() is None and sys.gettrace() is None:
        _exit_now(code)
    raise SystemExit(code)
