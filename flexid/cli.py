"""The ``flexid`` command line: one command per stage of the catalog, ``run`` (the pipeline), ``export``,
``runs``, ``show`` and ``sweep``; the exit codes are the app's epilog."""

from __future__ import annotations

import functools
import os
import signal
import sys
import traceback
from contextlib import suppress
from pathlib import Path
from typing import Literal

import typer

from flexid import __version__, interrupts
from flexid.errors import ConfigError, UpstreamError, UserError
from flexid.plots.worker import PlotProcessDied, plot_worker
from flexid.store import catalog
from flexid.threads import single_threaded_blas

DEFAULT_RUNS_DIR = Path("runs")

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
    context_settings={"help_option_names": ["-h", "--help"]},
    pretty_exceptions_enable=False,
)

ConfigArg = typer.Argument(..., help="YAML config file (see configs/paper.yaml for every key; configs/recording.yaml "
                           "and docs/recordings.md for a rig's recording).", show_default=False, metavar="CONFIG")


class _Command(typer.core.TyperCommand):
    """The class of every command: its body runs under :func:`_guarded` (exit codes, the stop's note), and its
    usage line names a required argument by its metavar, as README.md and the docs write it
    (``flexid ingest [OPTIONS] CONFIG``): typer writes one as ``{metavar}``, which reads like a set of values."""

    def invoke(self, ctx) -> None:
        _guarded(functools.partial(super().invoke, ctx))

    def collect_usage_pieces(self, ctx) -> list[str]:
        pieces = [self.options_metavar] if self.options_metavar else []
        for param in self.get_params(ctx):
            plain = param.param_type_name == "argument" and param.required and param.metavar and param.nargs == 1
            pieces.extend([param.metavar] if plain else param.get_usage_pieces(ctx))
        return pieces


def _runs_dir(value) -> Path:
    if not str(value).strip():
        raise typer.BadParameter("must name a folder (an empty value would write into the current folder; use '.' for that)")
    if Path(value).exists() and not Path(value).is_dir():
        raise typer.BadParameter(f"{value} is a file, not a folder of runs")
    return Path(value)


RunsDirOpt = typer.Option(str(DEFAULT_RUNS_DIR), "--runs-dir", help="folder that holds the run folders", parser=_runs_dir)
QuietOpt = typer.Option(False, "--quiet", "-q", help="no progress bars or tables; errors are still printed")


def _wait_seconds(value: float) -> float:
    """``--wait``: a finite number of seconds from 0 to 86400 (NaN passes every comparison, so it is named)."""
    if not 0.0 <= value <= 86400.0:  # also False for nan
        raise typer.BadParameter(f"must be a number of seconds from 0 to 86400 (one day), got {value:g}")
    return value


WaitOpt = typer.Option(0.0, "--wait", callback=_wait_seconds, help="seconds to wait for a run folder another flexid "
                       "process is working in (0: exit 2 at once, naming it)")
PlotFormat = Literal["png", "svg", "pdf"]
PlotFormatOpt = typer.Option("png", "--plot-format", help="file format of the figures in <stage>/plots/",
                             case_sensitive=False)


def _context(config_path: Path, runs_dir: Path, quiet: bool, plot_worker=None, plot_format: str = "png"):
    """The StageContext of a command; its plot processes' fork server (if any) is started first: it imports
    matplotlib while this process imports and builds the settings (0.3 s), not after."""
    if plot_worker is not None:
        plot_worker.start()
    from flexid.settings import load_config
    from flexid.stages import StageContext
    from flexid.store.folder import RunFolder

    config, text = load_config(config_path)
    run = RunFolder(runs_dir, config.name, config_path, default_runs_dir=(runs_dir == DEFAULT_RUNS_DIR))
    if run.holds_a_sweep():  # its stages would land among the sweep's points (and `flexid runs` list them as a run)
        raise ConfigError(f"{config_path}: name: {config.name!r}: {run.root} is a sweep's folder (flexid sweep), not a "
                          f"run's; give the config another name or another --runs-dir")
    return StageContext(config=config, config_text=text, run=run, quiet=quiet, plot_worker=plot_worker,
                        plot_format=plot_format)


def _locked(ctx, wait: float, body) -> None:
    """Run ``body(ctx)`` holding the run folder's lock, after repairing what a killed run left."""
    with ctx.run.lock(wait, notify=lambda msg: typer.echo(f"waiting: {msg}", err=True)):
        for line in ctx.run.recover():
            typer.echo(f"note: {line}", err=True)
        try:
            body(ctx)
        except ConfigError as exc:  # raised while running (a key that only the artifacts can check)
            if not str(exc).startswith(str(ctx.run.config_path)):
                raise ConfigError(f"{ctx.run.config_path}: {exc}") from None
            raise


def _guarded(fn, stop: interrupts.StopState = interrupts.STOP) -> None:
    """``fn()``; a user error or the file system's becomes a message and exit 2, a stop exit 130, anything else
    exit 1 (with the traceback, unless a plot process was killed from outside).

    A stop's note (what it left) is kept in ``stop`` for :func:`main`'s one ``interrupted:`` line.
    """
    stop.began = True
    try:
        fn()
    except UserError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(exc.exit_code) from None
    except typer.Exit:
        raise
    except (KeyboardInterrupt, Exception) as exc:  # a stop, or once one was asked for any error (flexid/interrupts.py)
        if isinstance(exc, KeyboardInterrupt) or stop.requested:
            stop.note = interrupts.noted(exc, interrupts.BEFORE_STAGES).note
            raise typer.Exit(130) from None
        if isinstance(exc, PlotProcessDied):  # killed from outside (OOM killer, kill -9): not a bug in flexid
            typer.echo(f"error: {exc}; the stage was not committed (its previous artifacts, if any, are unchanged)",
                       err=True)
            raise typer.Exit(1) from None
        if isinstance(exc, OSError):  # the file system refused (runs dir is a file, disk full, permissions)
            where = f": {exc.filename}" if exc.filename else ""
            typer.echo(f"error: {exc.strerror or exc}{where}", err=True)
            raise typer.Exit(2) from None
        typer.echo("internal error (a bug in flexid; please report it with this traceback):", err=True)
        traceback.print_exception(exc, file=sys.stderr)
        raise typer.Exit(1) from None
    if stop.requested:  # a stop a library swallowed, after the last check: not a success
        stop.note = interrupts.AFTER_LAST_COMMIT
        raise typer.Exit(130)


def _run_locked(config, runs_dir, quiet, wait, plot_format, stage: str | None, force: bool = True) -> None:
    """``flexid <stage>``, or ``flexid run`` for ``stage=None``: plot processes, context, then the stage or
    the pipeline under the lock. A config's recordings are read before the lock (a bad one leaves the runs
    folder as it was); by ``run`` without ``force`` only when ingest will run."""
    # run: every stage it may run (ingest, adapt: the config is read once the fork server has started)
    stages = [s for s in catalog.STAGES.values() if s.pipeline] if stage is None else [catalog.STAGES[stage]]
    with plot_worker(tuple(f"flexid.plots.{s.plots}" for s in stages if s.plots)) as worker:
        ctx = _context(config, runs_dir, quiet, worker, plot_format)  # starts the plot processes' server first
        from flexid.stages import pipeline, run_stage
        if stage in (None, "ingest") and ctx.config.ingest is not None and (
                force or ctx.run.staleness("ingest", ctx.config)):
            from flexid.stages import ingest

            ctx.session.prepared["ingest"] = ingest.prepare(ctx)  # a stop here: "no stage was running" (_guarded)
        _locked(ctx, wait, lambda ctx: pipeline.run(ctx, force=force) if stage is None else run_stage(ctx, stage))


def _stage(command: typer.Context, config: Path = ConfigArg, runs_dir: Path = RunsDirOpt, quiet: bool = QuietOpt,
           wait: float = WaitOpt, plot_format: PlotFormat = PlotFormatOpt) -> None:
    _run_locked(config, runs_dir, quiet, wait, plot_format, command.info_name)  # the stage the command is named after


for _s in catalog.STAGES.values():  # one command per stage of the catalog with a summary (not export)
    if _s.summary:
        app.command(_s.name, help=_s.summary, cls=_Command)(_stage)


@app.command("run", cls=_Command)
def run(
    config: Path = ConfigArg,
    runs_dir: Path = RunsDirOpt,
    quiet: bool = QuietOpt,
    force: bool = typer.Option(False, "--force", help="rerun every stage even if its artifacts are current"),
    wait: float = WaitOpt,
    plot_format: PlotFormat = PlotFormatOpt,
) -> None:
    """Run simulate (or ingest, for a config with an ingest section), identify, tune and evaluate (and adapt, for a config with an adapt section); a stage whose artifacts are current (same config section, same input hashes) is skipped, a stale one reruns with everything downstream."""
    _run_locked(config, runs_dir, quiet, wait, plot_format, None, force)


@app.command("export", cls=_Command)
def export(config: Path = ConfigArg, runs_dir: Path = RunsDirOpt, quiet: bool = QuietOpt, wait: float = WaitOpt) -> None:
    """Write RUNS_DIR/<name>/export/model.mat (MATLAB: A, B for idpoly(A, B, 1, 1, 1, 0, Ts), Ts, nk, u_scale, y_scale, a struct per optimiser with controller, Kp, Ki, Kd, b, N, Ts, cost, feasible), model.npz, controller.json (each controller's state-space and difference equations) and flexid_controller.h/.c (C99: init, init_at and step with the saturation); notes an infeasible controller, one tune found unstable, and one whose loop a current evaluate found unstable; identify and tune must be current."""
    from flexid.api import Run
    from flexid.export import export_run, infeasible_notes, limit_notes, unstable_notes

    def body(ctx):
        first, *rest = export_run(ctx.run, ctx.config).values()
        ctx.echo(f"export: {first}, {', '.join(p.name for p in rest)}")
        run = Run(ctx.run, ctx.config)
        for note in limit_notes(ctx.config) + infeasible_notes(run) + unstable_notes(run):
            typer.echo(note, err=True)

    _locked(_context(config, runs_dir, quiet), wait, body)


@app.command("runs", cls=_Command)
def runs(runs_dir: Path = RunsDirOpt) -> None:
    """List every run folder under RUNS_DIR with each stage's status (current / stale / missing / failed / running) and its headline numbers (order, fit %, cost per optimiser, FD stability)."""
    from flexid.runs_table import runs_table

    typer.echo(runs_table(runs_dir))


@app.command("show", cls=_Command)
def show(config: Path = ConfigArg, runs_dir: Path = RunsDirOpt) -> None:
    """Print one run's summary: stage status (config sections included), model and its modes, controllers, step metrics on the model and the FD beam. Exit status 3 when a stage is stale or failed (its lines end in \\[stale] or \\[failed]) or an artifact is unreadable (a last unreadable: line names it)."""
    from flexid.api import Run
    from flexid.runs_table import show as show_run

    ctx = _context(config, runs_dir, True)
    if not ctx.run.root.is_dir():
        raise UpstreamError(f"{ctx.run.root}: no run folder", ctx.run.command("run"))
    text, code = show_run(Run(ctx.run, ctx.config))
    typer.echo(text)
    if code:  # a stage is stale or failed: its lines end in [stale] / [failed]
        raise typer.Exit(code)


@app.command("sweep", cls=_Command)
def sweep(
    sweep_file: Path = typer.Argument(..., help="sweep YAML: {name, base: CONFIG, grid: {dotted.key: \\[values]}} (docs/sweep.md)",
                                      show_default=False, metavar="SWEEP_FILE"),
    scheduler: str = typer.Option(None, "--scheduler", help="address of a running dask scheduler, e.g. tcp://host:8786 "
                                  "(default: a local cluster of worker processes)"),
    workers: int = typer.Option(None, "--workers", min=1, help="worker processes of the local cluster (default: one per core)"),
    runs_dir: Path = RunsDirOpt,
    quiet: bool = QuietOpt,
) -> None:
    """Run every point of a grid of configs as a full run in RUNS_DIR/<sweep>/<point id>/ on dask.distributed (current points are skipped), then write summary.csv, summary.json, report.md and plots. Exit 0 when every point ran, 2 when some failed for bad input, 1 when one failed internally."""
    from flexid.sweep import load_sweep, run_sweep

    code = run_sweep(load_sweep(sweep_file), runs_dir, scheduler=scheduler, workers=workers, quiet=quiet,
                     echo=typer.echo).exit_code
    if code:
        raise typer.Exit(code)


@app.callback(invoke_without_command=True)  # flexid --version alone
def _main(
    version: bool = typer.Option(False, "--version", "-V", help="print the version and exit"),
) -> None:
    if version:
        typer.echo(f"flexid {__version__}")
        raise typer.Exit()


#: the commands that end without the interpreter's teardown (the others may leave it work: dask's cluster)
FAST_EXIT_COMMANDS = frozenset(s.name for s in catalog.STAGES.values() if s.summary) | {"run"}  # every stage command


def main() -> None:
    """The ``flexid`` command: :data:`app` with the stop signals handled (:mod:`flexid.interrupts`).

    Exit 130 on a stop, with one ``interrupted:`` line saying what was committed.
    """
    single_threaded_blas()  # before numpy is imported (flexid/threads.py)
    # pydantic's documented switch, unless the user has set it (an empty value too): flexid's models want no plugin
    # (logfire's, say), and pydantic would look for them in every installed distribution's entry points at the
    # first model, 13 ms of each command in make's .venv (70 distributions), more in a larger environment
    os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
    stop = interrupts.STOP
    stop.install()  # again: also when main() is called without flexid.__main__
    sys.unraisablehook = stop.unraisable_hook(sys.unraisablehook)  # a stop fired in a __del__: not printed
    escaped = False
    try:
        try:
            app()
            code = 0
        except SystemExit as exc:
            code = exc.code
        finally:
            stop.ended = True  # from here a late signal is recorded, not raised: no traceback on the way out
    except KeyboardInterrupt:  # a signal after the command had ended (or was already ending), or before it began
        code, escaped = 130, True
    # typer exits 130 silently on a Ctrl-C before the command's body; a stop may also escape the body
    if code == 130 and (escaped or stop.requested or stop.note is not None):
        note = stop.note or (interrupts.AFTER_LAST_COMMIT if stop.began else interrupts.BEFORE_START)
        typer.echo(f"interrupted: {note}", err=True)
    for sig in interrupts.STOP_SIGNALS:  # ignored, not just quiet: teardown would restore the defaults
        signal.signal(sig, signal.SIG_IGN)
    # not under a profiler or tracer (cProfile, coverage): they write their results at interpreter exit
    # (and a code that is not a number: SystemExit prints it)
    if isinstance(code, int) and sys.argv[1:2] and sys.argv[1] in FAST_EXIT_COMMANDS and sys.getprofile() is None \
            and sys.gettrace() is None:
        # end without the interpreter's teardown (~0.1 s after a stage, with nothing left to do: the artifacts
        # are committed, the lock released and the plot processes ended when a command returns)
        for stream in (sys.stdout, sys.stderr):
            with suppress(OSError, ValueError, AttributeError):  # None: started with the stream closed
                stream.flush()
        os._exit(code)
    raise SystemExit(code)
