"""A stage's output, all or nothing (docs/artifacts.md): :class:`StageOutput` builds the whole stage folder
(artifacts, plots, manifest) in a sibling ``.<stage>.tmp-*`` and, once the stage has succeeded, swaps it in:

1. ``<stage>`` → ``.<stage>.old-*`` (if there is a previous stage folder);
2. ``.<stage>.tmp-*`` → ``<stage>``; then ``.<stage>.old-*`` is removed.

The stop signals are held during the swap. If step 2 fails, step 1 is undone; if the process is
killed between the two, :meth:`flexid.store.folder.RunFolder.recover` (run by every command, under the
run lock) renames the previous folder back.
"""

from __future__ import annotations

import os
import secrets
import shutil
import time
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator, NoReturn

from flexid import __version__
from flexid.documents import check_written
from flexid.errors import UserError
from flexid.interrupts import held, not_committed, noted
from flexid.store import catalog
from flexid.store.encoding import parameters_sha256, sha256_file, to_json_bytes
from flexid.store.folder import (
    ARTIFACT_FORMAT,
    MANIFEST,
    PLOTS,
    RunFolder,
    stage_parameters,
)


def _fsync_dir(path: Path) -> None:
    with suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@dataclass
class StageOutput:
    """Builds the stage folder ``folder`` in ``building`` (``.<stage>.tmp-*``); the paths it hands out
    (:meth:`artifact`, :meth:`plot`, :meth:`temp_path`) are in there under their final names. ``state``:
    ``building``, then ``committed``; ``recoverable`` when a failed swap could not put the previous folder back."""

    run: RunFolder
    stage: str
    #: the manifest written on commit (:func:`stage_output` fills it in)
    manifest: dict = field(default_factory=dict)
    #: file format of the figures: ``plot("torque.png")`` becomes ``plots/torque.<plot_format>``
    plot_format: str = "png"
    state: str = field(default="building", init=False)
    last_file: Path | None = field(default=None, init=False)
    _pending: list[Path] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        self.folder = self.run.stage_dir(self.stage)
        self.building = self.run.root / f".{self.stage}.tmp-{secrets.token_hex(4)}"

    def temp_path(self, final: Path) -> Path:
        """Where to write the file that becomes ``final`` (a path in the stage folder) on commit."""
        tmp = self.building / Path(final).relative_to(self.folder)
        tmp.parent.mkdir(parents=True, exist_ok=True)
        self._pending.append(tmp)
        self.last_file = Path(final)
        return tmp

    def artifact(self, key: str) -> Path:
        """Temporary path for the stage artifact ``key`` of the catalog."""
        return self.temp_path(self.run.path(self.stage, key))

    def plot(self, name: str) -> Path:
        """Temporary path for ``plots/<name>`` (e.g. ``"torque.png"``), in the stage's plot format."""
        return self.temp_path((self.folder / PLOTS / name).with_suffix("." + self.plot_format))

    def seal(self, tmp: Path) -> str:
        """Sync ``tmp`` (a path from this object, written in full) and return its sha256 (hex); called early
        (e.g. while the figures are drawn), :meth:`commit` finds the hash in :func:`sha256_file`'s cache."""
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        return sha256_file(tmp)

    def write_json(self, key: str, obj: Any) -> None:
        self.artifact(key).write_bytes(to_json_bytes(obj))

    def write_document(self, key: str, doc: Any) -> None:
        """Write ``doc``, the document of the JSON artifact ``key`` (:func:`check_written`), with the keys it was built with."""
        self.artifact(key).write_bytes(to_json_bytes(check_written(self.stage, key, doc)))

    def fail(self, exc: BaseException) -> NoReturn:
        """Remove the temporary folder after ``exc`` ended the stage before its commit, and raise what says it.

        A ``KeyboardInterrupt`` that says nothing yet becomes a :class:`~flexid.interrupts.Stopped` saying
        what is true for ``state``; a file system error on a temporary file is said with the file's final
        name (the temporary folder is gone by the time anyone reads it), one without a file name (a full
        disk) with the file being written.
        """
        shutil.rmtree(self.building, ignore_errors=True)  # nothing there once committed (it is the stage folder)
        if isinstance(exc, KeyboardInterrupt):
            raise noted(exc, self._interrupted())
        if isinstance(exc, OSError) and exc.filename is None and self.last_file is not None:
            raise OSError(exc.errno, f"{exc.strerror} (writing {self.last_file})") from exc
        if isinstance(exc, OSError) and exc.filename is not None and Path(exc.filename).is_relative_to(self.building):
            rel = Path(exc.filename).relative_to(self.building)
            raise OSError(exc.errno, f"{exc.strerror} (writing {self.folder / rel})") from exc
        raise exc

    def _interrupted(self) -> str:
        """What an interruption left, true for the current ``state`` (printed by the CLI)."""
        if self.state == "committed":
            return f"{self.stage} had been committed just before the interruption"
        if self.state == "recoverable":
            return (f"{self.stage} was not committed; its previous artifacts are in {self.run.root}/.{self.stage}.old-* "
                    f"and the next flexid command on this run puts them back")
        return not_committed(self.stage)

    def _user_files(self, outputs: dict[str, str]) -> list[Path]:
        """Files of the current stage folder that flexid did not write, then or now (``outputs``): kept across the swap."""
        manifest, _ = self.run.load_manifest(self.stage)  # none, and no files, for a folder not written yet
        written = {self.run.relative(self.run.manifest_path(self.stage)), *outputs}
        if manifest is not None and isinstance(manifest.get("outputs"), dict):
            written |= set(manifest["outputs"])
        else:  # no record of what flexid wrote: keep everything but the named artifacts
            written |= {f"{self.stage}/{name}" for name in catalog.STAGES[self.stage].files.values()}
        return [p for p in self.folder.rglob("*")
                if p.is_file() and ".tmp-" not in p.name and self.run.relative(p) not in written]

    def commit(self) -> None:
        """Record every file's sha256 in the manifest, sync them and swap the folder in (the module's two renames)."""
        outputs = {}
        for tmp in self._pending:
            if not tmp.is_file():
                raise RuntimeError(f"stage {self.stage} reserved {tmp.name} but never wrote it")
            outputs[f"{self.stage}/{tmp.relative_to(self.building).as_posix()}"] = self.seal(tmp)
        for user in self._user_files(outputs):
            kept = self.building / user.relative_to(self.folder)
            kept.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(user, kept)  # the old folder keeps its link until the swap succeeded
            except OSError:
                shutil.copy2(user, kept)
        self.manifest["outputs"] = dict(sorted(outputs.items()))
        (self.building / MANIFEST).write_bytes(to_json_bytes(self.manifest))
        self.seal(self.building / MANIFEST)
        for d in {self.building, *(p.parent for p in self.building.rglob("*") if p.is_file())}:
            _fsync_dir(d)
        old = self.run.root / f".{self.stage}.old-{secrets.token_hex(4)}"
        with held():  # a stop arrives after both renames, never between them
            had_old = self.folder.exists()
            if had_old:
                os.rename(self.folder, old)
            try:
                os.rename(self.building, self.folder)
            except BaseException:
                if had_old:
                    try:
                        os.rename(old, self.folder)
                    except BaseException:
                        self.state = "recoverable"
                raise
            self.state = "committed"
            _fsync_dir(self.run.root)
        shutil.rmtree(old, ignore_errors=True)  # the previous folder, if there was one


@contextmanager
def stage_output(run: RunFolder, stage: str, config: Any, inputs: list[Path] | dict[Path, str],
                 started: tuple[float, float] | None = None, plot_format: str = "png",
                 defer: bool = False) -> Iterator[StageOutput]:
    """Write a stage's artifacts as one folder and record its manifest (all or nothing).

    Inputs are hashed before the stage body runs, so the manifest records what was read; ``inputs``
    as path → sha256 (hex) gives hashes the stage computed itself while it read them. On any
    exception the temporary folder is removed and the previous stage folder stays
    (:meth:`StageOutput.fail`). ``started`` = (epoch s, perf_counter s) when the stage began, if before
    this call (the manifest's start and wall time then cover the computation too). With ``defer`` a
    body that ends without an exception is not committed here: the caller calls ``out.commit()`` (or
    ``out.fail(exc)``) later, e.g. once figures drawn elsewhere are written.
    """
    started, t0 = started if started is not None else (time.time(), time.perf_counter())
    params = stage_parameters(config, stage)
    manifest = {
        "stage": stage,
        "flexid_version": __version__,
        "artifact_format": ARTIFACT_FORMAT,
        "config": params,
        "config_sha256": parameters_sha256(params),
        "seed": config.seed,
        "inputs": {run.relative(p): inputs[p] if isinstance(inputs, dict) else sha256_file(p) for p in sorted(inputs)},
        "started_at": datetime.fromtimestamp(started, timezone.utc).isoformat(timespec="seconds"),
    }
    run.root.mkdir(parents=True, exist_ok=True)
    out = StageOutput(run, stage, manifest, plot_format=plot_format)
    if out.folder.exists() and not out.folder.is_dir():
        raise UserError(f"{out.folder}: a file, where flexid writes the {stage} stage folder; move or delete it")
    out.building.mkdir()
    try:
        yield out
        manifest["wall_time_s"] = round(time.perf_counter() - t0, 3)
        if not defer:
            out.commit()
    except BaseException as exc:
        out.fail(exc)
