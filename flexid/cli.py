"""The ``flexid`` command line: one subcommand per stage, plus ``run`` for the pipeline.

Exit codes: 0 success; 2 bad usage, bad config or missing/stale/corrupt input (a message,
no traceback); 1 an unexpected internal failure.
"""

from __future__ import annotations

import signal
import sys
import traceback
from contextlib import contextmanager
from enum import Enum
from pathlib import Path

import typer

from flexid import __version__
from flexid.errors import UserError

DEFAULT_RUNS_DIR = Path("runs")

app = typer.Typer(
    name="flexid",
    help=(
        "Flexible-manipulator pipeline (Gol Zardian, Mat Darus & Miveh): simulate a flexible "
        "link by finite differences, identify an ARX model by RLS, tune a discrete PID by GA "
        "and PSO, and evaluate the loops on the model and on the simulated beam. Artifacts go "
        "to RUNS_DIR/<name>/<stage>/ (MCAP + JSON + plots)."
    ),
    epilog=(
        "Exit codes: 0 success; 2 bad usage, bad config, or missing/stale/corrupt input (the message "
        "names the file, the key and the command to run first); 1 internal error. See README.md and docs/."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

ConfigArg = typer.Argument(..., help="YAML config file (see configs/paper.yaml for every key).", show_default=False)
RunsDirOpt = typer.Option(DEFAULT_RUNS_DIR, "--runs-dir", help="folder that holds the run folders")
QuietOpt = typer.Option(False, "--quiet", "-q", help="no progress bars or tables; errors are still printed")


class PlotFormat(str, Enum):
    """File format of the figures in <stage>/plots/ (the values of flexid.stages.PLOT_FORMATS)."""

    png = "png"
    svg = "svg"
    pdf = "pdf"


PlotFormatOpt = typer.Option(PlotFormat.png, "--plot-format", help="file format of the figures in <stage>/plots/",
                             case_sensitive=False)


@contextmanager
def _context(config_path: Path, runs_dir: Path, quiet: bool, plot_format: PlotFormat = PlotFormat.png):
    """The stage context, with a plot process started before anything heavy is imported.

    The plot process imports matplotlib while this one imports numpy/scipy, reads the config
    and computes; it is killed on any error and closed at the end.
    """
    from flexid.plots.worker import PlotWorker, fork_available

    worker = PlotWorker().start() if fork_available() else None
    try:
        from flexid.settings import load_config
        from flexid.stages import StageContext
        from flexid.store.artifacts import RunFolder

        config, text = load_config(config_path)
        run = RunFolder(runs_dir, config.name, config_path, default_runs_dir=(runs_dir == DEFAULT_RUNS_DIR))
        yield StageContext(config=config, config_text=text, run=run, quiet=quiet, plot_worker=worker,
                           plot_format=PlotFormat(plot_format).value)
    except BaseException:
        if worker is not None:
            worker.abort()
        raise
    if worker is not None:
        worker.close()


def _guarded(fn, *args) -> None:
    """Run ``fn``; user errors become a message and exit 2, anything else exit 1."""
    try:
        fn(*args)
    except UserError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(exc.exit_code) from None
    except KeyboardInterrupt:
        typer.echo("interrupted; artifacts of the unfinished stage were not written", err=True)
        raise typer.Exit(130) from None
    except typer.Exit:
        raise
    except OSError as exc:  # the file system refused (runs dir is a file, disk full, permissions)
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    except Exception:
        typer.echo("internal error (a bug in flexid; please report it with this traceback):", err=True)
        traceback.print_exc(file=sys.stderr)
        raise typer.Exit(1) from None


def _stage_command(stage: str, summary: str):
    def command(config: Path = ConfigArg, runs_dir: Path = RunsDirOpt, quiet: bool = QuietOpt,
                plot_format: PlotFormat = PlotFormatOpt) -> None:
        def go():
            with _context(config, runs_dir, quiet, plot_format) as ctx:
                from flexid.stages import run_stage

                run_stage(ctx, stage)

        _guarded(go)

    command.__doc__ = summary
    command.__name__ = stage
    return command


app.command("simulate")(
    _stage_command(
        "simulate",
        "Simulate the hub-beam-payload by finite differences under a bang-bang torque. "
        "Writes signals.mcap (topic /signals), summary.json (natural frequencies, λ²) and plots.",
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
        "Tune a discrete PID (eq. 24) on the identified ARX model with the GA and PSO of the paper "
        "(cost: MSE of the step error, eq. 25). Writes result.json, history.mcap, plots.",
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
    plot_format: PlotFormat = PlotFormatOpt,
) -> None:
    """Run simulate, identify, tune and evaluate; a stage whose artifacts are current (same config section, same input hashes) is skipped, a stale one reruns with everything downstream."""

    def go():
        with _context(config, runs_dir, quiet, plot_format) as ctx:
            from flexid.stages import pipeline

            pipeline.run(ctx, force=force)

    _guarded(go)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"flexid {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="print the version and exit"),
) -> None:
    pass


def _terminate(signum, frame):
    # SIGTERM (CI timeouts, kill) unwinds like Ctrl-C, so a stage removes its temporary files
    raise KeyboardInterrupt


def main() -> None:
    signal.signal(signal.SIGTERM, _terminate)
    app()
