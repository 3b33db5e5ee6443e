"""Stage modules: load config and upstream artifacts, call the numerical core, write artifacts.

Each stage module exposes ``run(ctx: StageContext) -> None``. Stages never parse the
command line; the CLI builds the :class:`StageContext` and calls them.
"""

from __future__ import annotations

import json
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Iterator

from flexid.errors import UpstreamError
from flexid.plots.worker import PlotCalls, PlotWorker
from flexid.progress import Progress, progress
from flexid.settings import Config
from flexid.store.artifacts import RunFolder, StageOutput, sha256_bytes, stage_output
from flexid.store.documents import validate_document
from flexid.store.mcap import McapArtifact, McapSource

#: file formats a stage can draw its figures in (``--plot-format``)
PLOT_FORMATS = ("png", "svg", "pdf")


def run_stage(ctx: "StageContext", stage: str) -> None:
    """Run ``flexid.stages.<stage>.run(ctx)``; its manifest's wall time counts from here."""
    import importlib

    ctx.stage_started[stage] = (time.time(), time.perf_counter())
    importlib.import_module(f"flexid.stages.{stage}").run(ctx)


@dataclass(frozen=True)
class StageContext:
    """Everything a stage needs from the outside world."""

    config: Config
    config_text: str
    run: RunFolder
    quiet: bool = False
    #: stage -> (epoch, perf_counter) when it started, so the manifest's wall time covers the whole stage
    stage_started: dict = field(default_factory=dict)
    #: the process that draws the figures (None: draw in this process)
    plot_worker: PlotWorker | None = None
    #: file format of the figures, one of :data:`PLOT_FORMATS`
    plot_format: str = "png"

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
        """A line of human-facing output on stdout (suppressed by --quiet)."""
        if not self.quiet:
            print(message, file=sys.stdout, flush=True)

    def progress(self, total: int, label: str) -> "contextmanager[Progress]":
        return progress(total, label, self.quiet)

    def source(self, stage: str, key: str) -> McapSource:
        """An upstream MCAP artifact with the command that recreates it."""
        return McapSource(self.run.path(stage, key), self.run.command(stage))

    def read_json(self, stage: str, key: str) -> dict:
        """An upstream JSON artifact, checked against :data:`flexid.store.documents.DOCUMENTS`.

        Missing, corrupt or invalid content is an :class:`UpstreamError` naming the file, the key
        and the command that recreates it.
        """
        path = self.run.path(stage, key)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise UpstreamError(f"{path}: missing", self.run.command(stage)) from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise UpstreamError(f"{path}: corrupt JSON ({exc})", self.run.command(stage)) from None
        if not isinstance(doc, dict):
            raise UpstreamError(f"{path}: expected a JSON object, got {type(doc).__name__}", self.run.command(stage))
        problems = validate_document(stage, key, doc)
        if problems:
            shown = problems[:10] + ([f"… and {len(problems) - 10} more"] if len(problems) > 10 else [])
            raise UpstreamError(f"{path}: unexpected content\n  " + "\n  ".join(shown), self.run.command(stage))
        return doc

    @contextmanager
    def parsing(self, stage: str, key: str) -> Iterator[None]:
        """Turn a malformed upstream document (missing key, wrong type) into an :class:`UpstreamError`.

        Wrap only the code that picks fields out of the document: an artifact whose hash matches
        its manifest can still be malformed if an older flexid or a person wrote it.
        """
        try:
            yield
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            what = f"missing key {exc}" if isinstance(exc, KeyError) else f"{type(exc).__name__}: {exc}"
            raise UpstreamError(f"{self.run.path(stage, key)}: unexpected content ({what})", self.run.command(stage)) from None

    def mcap(self, stream: IO[bytes], stage: str) -> McapArtifact:
        return McapArtifact(stream, stage=stage, config_text=self.config_text, config_sha256=self.config_sha256)

    @contextmanager
    def output(self, stage: str, inputs: list[Path]) -> Iterator[StageOutput]:
        """Atomic writer for ``stage``'s artifacts; see :func:`flexid.store.artifacts.stage_output`.

        Figures queued with :meth:`plots` are waited for before the stage commits; on any
        error (or Ctrl-C) the plot worker is killed first, so it writes nothing after the
        stage's temporary files are removed.
        """
        with stage_output(self.run, stage, self.config, inputs, started=self.stage_started.get(stage),
                          plot_format=self.plot_format) as out:
            try:
                yield out
                if self.plot_worker is not None:
                    self.plot_worker.wait()
            except BaseException:
                if self.plot_worker is not None:
                    self.plot_worker.abort()
                raise
