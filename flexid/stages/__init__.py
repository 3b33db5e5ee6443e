"""Stage modules (``run(ctx: StageContext) -> None``): read upstream artifacts, call the numerical core,
write artifacts. The CLI builds the :class:`StageContext` and calls them through :func:`run_stage`."""

from __future__ import annotations

import hashlib
import importlib
import os
import sys
import time
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Iterator

from flexid import interrupts
from flexid.plots.worker import PlotCalls, PlotWorker
from flexid.progress import Progress, progress
from flexid.settings import Config
from flexid.store.commit import StageOutput, stage_output
from flexid.store.documents import read_document
from flexid.store.folder import RunFolder
from flexid.store.mcap import COMPRESSION, McapArtifact, McapSource


def run_stage(ctx: "StageContext", stage: str) -> None:
    """Run the catalog's ``flexid.stages.<stage>.run(ctx)``; its manifest's wall time counts from here."""
    interrupts.STOP.check()
    ctx.session.started[stage] = (time.time(), time.perf_counter())
    for line in ctx.config.warnings(stage):  # valid settings that are probably not what was meant
        ctx.warn(line)
    try:
        importlib.import_module(f"flexid.stages.{stage}").run(ctx)  # the catalog's stage, its module
    except (KeyboardInterrupt, Exception) as exc:  # a stop (or the error a library made of it): name the stage
        if not (isinstance(exc, KeyboardInterrupt) or interrupts.STOP.requested):
            raise
        raise interrupts.noted(exc, interrupts.not_committed(stage)) from None


@dataclass
class Session:
    """What one command's stages share while it runs (the mutable part of its :class:`StageContext`)."""

    #: stage -> (epoch, perf_counter) when it started, so the manifest's wall time covers the whole stage
    started: dict = field(default_factory=dict)
    #: stage -> (its StageOutput, lines to echo once committed) while its figures are drawn (:meth:`StageContext.output`)
    pending: dict = field(default_factory=dict)
    #: the stages this command committed, in order (what an interruption says it kept)
    committed: list = field(default_factory=list)
    #: stage -> what the CLI computed for it before taking the lock (ingest's recordings; the stage pops it)
    prepared: dict = field(default_factory=dict)


@dataclass(frozen=True)
class StageContext:
    """Everything a stage needs from the outside world; :attr:`session` is what its stages share."""

    config: Config
    config_text: str
    run: RunFolder
    quiet: bool = False
    #: the process that draws the figures (None: draw in this process)
    plot_worker: PlotWorker | None = None
    #: file format of the figures (``--plot-format``: png, svg or pdf)
    plot_format: str = "png"
    #: ``flexid run``: a stage's commit waits until the next stage starts writing (see :meth:`output`)
    defer_commits: bool = False
    #: one per command (``dataclasses.replace`` keeps it)
    session: Session = field(default_factory=Session, compare=False, repr=False)

    def plots(self, module: str) -> PlotCalls:
        """The figure functions of ``flexid.plots.<module>``, drawn by the plot worker (if any); call them
        inside :meth:`output` with paths from ``out.plot(...)`` (it waits for every figure before the commit)."""
        return PlotCalls(f"flexid.plots.{module}", self.plot_worker)

    def echo(self, message: str = "") -> None:
        """A line on stdout (not under --quiet); if stdout cannot take it (a pager that quit), that is said
        once on stderr and the stage goes on."""
        if self.quiet:
            return
        try:
            print(message, file=sys.stdout, flush=True)
        except (OSError, ValueError, AttributeError) as exc:
            with suppress(OSError):
                sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - for the rest of the process (no second warning)
            why = getattr(exc, "strerror", None) or type(exc).__name__
            self.warn(f"stdout cannot be written ({why}); the command goes on without its terminal output")

    def warn(self, message: str) -> None:
        """``warning: <message>`` on stderr, the one way a stage warns (also under --quiet, as in 0.2)."""
        with suppress(OSError, ValueError, AttributeError):  # None: started with stderr closed
            print(f"warning: {message}", file=sys.stderr, flush=True)

    def echo_committed(self, stage: str, message: str) -> None:
        """:meth:`echo` once ``stage`` is committed (now, or when ``flexid run`` commits it; never if that fails)."""
        if stage in self.session.pending:
            self.session.pending[stage][1].append(message)
        else:
            self.echo(message)

    def progress(self, total: int, label: str) -> "contextmanager[Progress]":
        return progress(total, label, self.quiet)

    def require_current(self, stage: str) -> None:
        """:meth:`RunFolder.require_current` for ``stage``; a stage this command just ran and has not committed yet is current."""
        if stage not in self.session.pending:
            self.run.require_current(stage, self.config)

    def source(self, stage: str, key: str) -> McapSource:
        """An upstream artifact with the command that recreates it, named by its final path; read from the
        stage's temporary folder while it awaits its commit."""
        final = path = self.run.path(stage, key)
        if stage in self.session.pending:
            out = self.session.pending[stage][0]
            path = out.building / final.relative_to(out.folder)
        return McapSource(path, self.run.command(stage), shown=final)

    def read_document(self, stage: str, key: str):
        """An upstream JSON artifact as its pydantic model (:func:`flexid.store.documents.read_document`)."""
        src = self.source(stage, key)
        return read_document(src.path, stage, key, src.command, shown=src.shown)[1]

    def mcap(self, stream: IO[bytes], stage: str, compression=COMPRESSION) -> McapArtifact:
        return McapArtifact(stream, stage=stage, config_text=self.config_text, compression=compression,
                            config_sha256=hashlib.sha256(self.config_text.encode("utf-8")).hexdigest())

    @contextmanager
    def output(self, stage: str, inputs: list[Path] | dict[Path, str]) -> Iterator[StageOutput]:
        """Atomic writer for ``stage``'s artifacts (:func:`flexid.store.commit.stage_output`).

        Figures queued with :meth:`plots` are waited for before the commit; on any error (or stop) the
        plot worker is killed first, so it writes nothing after the temporary files are removed. With
        :attr:`defer_commits` (``flexid run``) the stage is committed when the next stage's output opens
        (or by :meth:`commit_pending`): its figures are drawn while the next stage reads and computes.
        """
        self.commit_pending()
        defer = self.defer_commits and self.plot_worker is not None
        with stage_output(self.run, stage, self.config, inputs, started=self.session.started.get(stage),
                          plot_format=self.plot_format, defer=defer) as out:
            try:
                yield out
                interrupts.STOP.check()  # stopped meanwhile: commit nothing
                if self.plot_worker is not None and not defer:
                    self.plot_worker.wait()
            except BaseException:
                if self.plot_worker is not None:
                    self.plot_worker.abort()
                raise
        if defer:
            self.session.pending[stage] = (out, [])
        else:
            self.session.committed.append(stage)

    def commit_pending(self) -> None:
        """Wait for the figures of the stage awaiting its commit and commit it; if a figure fails (or the
        wait is stopped) the plot worker is killed and the temporary folder removed."""
        while self.session.pending:  # one stage at most: output() commits the last before it opens the next
            stage, (out, lines) = self.session.pending.popitem()
            try:
                self.plot_worker.wait()
                out.commit()
                self.session.committed.append(stage)
            except BaseException as exc:
                self.plot_worker.abort()
                out.fail(exc)
            for line in lines:  # only once committed
                self.echo(line)
