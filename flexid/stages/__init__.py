"""Stage modules: load config and upstream artifacts, call the numerical core, write artifacts.

Each stage module exposes ``run(ctx: StageContext) -> None``. Stages never parse the
command line; the CLI builds the :class:`StageContext` and calls them.
"""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Iterator

from flexid import interrupts
from flexid.plots.worker import PlotCalls, PlotWorker
from flexid.progress import Progress, progress
from flexid.settings import Config
from flexid.store import catalog
from flexid.store.commit import StageOutput, stage_output
from flexid.store.documents import read_document
from flexid.store.encoding import sha256_bytes
from flexid.store.folder import RunFolder
from flexid.store.mcap import (
    McapArtifact,
    McapSource,
    read_signals,
    signals_as_read,
    write_signals,
)

#: file formats a stage can draw its figures in (``--plot-format``)
PLOT_FORMATS = ("png", "svg", "pdf")


def _stderr(message: str) -> None:
    if sys.stderr is not None:
        try:
            print(message, file=sys.stderr, flush=True)
        except (OSError, ValueError):
            pass


def run_stage(ctx: "StageContext", stage: str) -> None:
    """Run the catalog's ``flexid.stages.<stage>.run(ctx)``; its manifest's wall time counts from here."""
    import importlib

    interrupts.raise_if_requested()
    ctx.session.started[stage] = (time.time(), time.perf_counter())
    for line in ctx.config.warnings(stage):  # valid settings that are probably not what was meant
        ctx.warn(line)
    try:
        importlib.import_module(catalog.STAGES[stage].module).run(ctx)
    except KeyboardInterrupt as exc:  # stopped before its output block: name the stage in the message
        raise interrupts.noted(exc, interrupts.not_committed(stage)) from None
    except Exception as exc:
        if not interrupts.STOP.requested:
            raise
        raise interrupts.Stopped(interrupts.not_committed(stage)) from exc  # a stop a library wrapped


@dataclass
class Session:
    """What one command's stages share while it runs (the only mutable part of a :class:`StageContext`)."""

    #: stage -> (epoch, perf_counter) when it started, so the manifest's wall time covers the whole stage
    started: dict = field(default_factory=dict)
    #: stage -> (its StageOutput, the function that commits it), for a stage whose figures are still drawn
    pending: dict = field(default_factory=dict)
    #: ``flexid run``: (stage, artifact, topic) -> the signals a stage wrote, as the next stage would read them
    written: dict = field(default_factory=dict)
    #: stage -> lines to print once it is committed (:meth:`StageContext.echo_committed`)
    after_commit: dict = field(default_factory=dict)
    #: stdout refused a line (:meth:`StageContext.echo`): the command goes on without its terminal output
    stdout_gone: bool = False


@dataclass(frozen=True)
class StageContext:
    """Everything a stage needs from the outside world; :attr:`session` is what its stages share."""

    config: Config
    config_text: str
    run: RunFolder
    quiet: bool = False
    #: the process that draws the figures (None: draw in this process)
    plot_worker: PlotWorker | None = None
    #: file format of the figures, one of :data:`PLOT_FORMATS`
    plot_format: str = "png"
    #: ``flexid run``: a stage's commit waits until the next stage starts writing (see :meth:`output`)
    defer_commits: bool = False
    #: fresh for every context (``dataclasses.replace`` makes a new one)
    session: Session = field(default_factory=Session, init=False, compare=False, repr=False)
    #: stage -> what the CLI computed for it before taking the run folder's lock (ingest's recordings;
    #: kept by ``dataclasses.replace``, so ``flexid run`` finds it)
    prepared: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def signals_stage(self) -> str:
        """The stage whose signals identify reads: ``ingest`` with an ``ingest`` section, else ``simulate``."""
        return catalog.source_of(self.config)

    @property
    def pending(self) -> dict:
        """Stage -> (output, commit) of the stage awaiting its commit (:attr:`Session.pending`)."""
        return self.session.pending

    def plots(self, module: str) -> PlotCalls:
        """The figure functions of ``flexid.plots.<module>``; with a plot worker they draw in its process.

        Call them inside :meth:`output` with paths from ``out.plot(...)``: the output block
        waits for every figure before it commits the stage.
        """
        return PlotCalls(f"flexid.plots.{module}", self.plot_worker)

    @property
    def config_sha256(self) -> str:
        return sha256_bytes(self.config_text.encode("utf-8"))

    def echo(self, message: str = "") -> None:
        """A line of human-facing output on stdout (suppressed by --quiet).

        If stdout cannot take it (a pager that quit, ``> /dev/full``, a closed stdout), that is
        said once on stderr and the stage goes on: the artifacts are the work, not the lines.
        """
        if self.quiet or self.session.stdout_gone:
            return
        try:
            print(message, file=sys.stdout, flush=True)
        except (OSError, ValueError, AttributeError) as exc:
            self.session.stdout_gone = True
            try:
                sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - for the rest of the process (no second warning)
            except OSError:
                pass
            why = getattr(exc, "strerror", None) or type(exc).__name__
            _stderr(f"warning: stdout cannot be written ({why}); the command goes on without its terminal output")

    def warn(self, message: str) -> None:
        """``warning: <message>`` on stderr, the one way a stage warns.

        Also under --quiet, which silences progress and the result lines but not what a user must
        act on (an unstable loop, a key that has no effect): 0.2 printed these under --quiet too.
        """
        _stderr(f"warning: {message}")

    def echo_committed(self, stage: str, message: str) -> None:
        """:meth:`echo` once ``stage`` is committed: now, or when ``flexid run`` commits it.

        For the line that names the stage folder (``identify: … -> runs/x/identify``): it is never
        printed for a stage that is still in its temporary folder (and never, if its commit fails).
        """
        if stage in self.session.pending:
            self.session.after_commit.setdefault(stage, []).append(message)
        else:
            self.echo(message)

    def progress(self, total: int, label: str) -> "contextmanager[Progress]":
        return progress(total, label, self.quiet)

    def _read_path(self, stage: str, key: str) -> Path:
        """Where ``stage``'s artifact ``key`` is read from: its temporary folder while it awaits its commit."""
        if stage in self.session.pending:
            out = self.session.pending[stage][0]
            return out.building / self.run.path(stage, key).relative_to(out.folder)
        return self.run.path(stage, key)

    def require_current(self, stage: str) -> None:
        """:meth:`RunFolder.require_current` for ``stage``; a stage this command just ran and has not committed yet is current."""
        if stage not in self.session.pending:
            self.run.require_current(stage, self.config)

    def source(self, stage: str, key: str) -> McapSource:
        """An upstream MCAP artifact with the command that recreates it."""
        return McapSource(self._read_path(stage, key), self.run.command(stage), shown=self.run.path(stage, key))

    def write_signals(self, artifact: McapArtifact, stage: str, key: str, topic: str, name: str,
                      columns: dict, sample_time: float, **options) -> None:
        """:func:`flexid.store.mcap.write_signals` into ``stage``'s artifact ``key``.

        In ``flexid run`` (:attr:`defer_commits`) the columns are also kept as
        :meth:`read_signals` would read them back, for the next stage of the same process.
        """
        write_signals(artifact, topic, name, columns, sample_time, **options)
        if self.defer_commits:
            kept = signals_as_read(columns, sample_time)
            if kept is not None:
                self.session.written[(stage, key, topic)] = kept

    def read_signals(self, stage: str, key: str, topic: str) -> dict:
        """The per-sample signals on ``topic`` of ``stage``'s artifact ``key`` (:func:`flexid.store.mcap.read_signals`).

        Taken from memory when this process wrote them (``flexid run``): the same arrays, without
        parsing the file again.
        """
        kept = self.session.written.pop((stage, key, topic), None)
        return kept if kept is not None else read_signals(self.source(stage, key), topic)

    def read_json(self, stage: str, key: str) -> dict:
        """An upstream JSON artifact as a dict, checked against its model (:meth:`read_document`)."""
        return self._document(stage, key)[0]

    def read_document(self, stage: str, key: str):
        """An upstream JSON artifact as its pydantic model (:data:`flexid.store.documents.DOCUMENTS`).

        Missing, corrupt or invalid content is an :class:`UpstreamError` naming the file, the key
        and the command that recreates it.
        """
        return self._document(stage, key)[1]

    def _document(self, stage: str, key: str) -> tuple:
        return read_document(self._read_path(stage, key), stage, key, self.run.command(stage),
                             shown=self.run.path(stage, key))

    def mcap(self, stream: IO[bytes], stage: str) -> McapArtifact:
        return McapArtifact(stream, stage=stage, config_text=self.config_text, config_sha256=self.config_sha256)

    @contextmanager
    def output(self, stage: str, inputs: list[Path]) -> Iterator[StageOutput]:
        """Atomic writer for ``stage``'s artifacts; see :func:`flexid.store.artifacts.stage_output`.

        Figures queued with :meth:`plots` are waited for before the stage commits; on any
        error (or Ctrl-C) the plot worker is killed first, so it writes nothing after the
        stage's temporary files are removed. With :attr:`defer_commits` (``flexid run``) the
        stage is committed when the next stage's output block opens (or by
        :meth:`commit_pending`): its figures are drawn while the next stage reads and computes,
        which reads its files from the temporary folder meanwhile.
        """
        self.commit_pending()
        defer = self._defer if self.defer_commits and self.plot_worker is not None else None
        with stage_output(self.run, stage, self.config, inputs, started=self.session.started.get(stage),
                          plot_format=self.plot_format, defer=defer) as out:
            try:
                yield out
                interrupts.raise_if_requested()  # stopped meanwhile: commit nothing
                if self.plot_worker is not None and defer is None:
                    self.plot_worker.wait()
            except BaseException:
                if self.plot_worker is not None:
                    self.plot_worker.abort()
                raise

    def _defer(self, out: StageOutput, commit) -> None:
        self.session.pending[out.stage] = (out, commit)

    def commit_pending(self) -> None:
        """Wait for the figures of the stage awaiting its commit and commit it (nothing if none is).

        If a figure fails (or the wait is interrupted) the plot worker is killed and the stage's
        temporary folder removed; the previous artifacts of the stage stay.
        """
        for stage in list(self.session.pending):
            out, commit = self.session.pending[stage]
            try:
                if self.plot_worker is not None:
                    self.plot_worker.wait()
                commit()
            except BaseException as exc:
                self.session.after_commit.pop(stage, None)
                if self.plot_worker is not None:
                    self.plot_worker.abort()
                named = out.failed(exc)
                if named is not None:
                    raise named from exc
                raise
            finally:
                del self.session.pending[stage]
            for line in self.session.after_commit.pop(stage, []):
                self.echo(line)
