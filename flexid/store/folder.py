"""Run folders: paths from the catalog, manifests, staleness, status and recovery (docs/artifacts.md).

A run folder is ``<runs_dir>/<name>/<stage>/<file>`` (:mod:`flexid.store.catalog` names the files).
A stage is current when its manifest records this flexid version and artifact format, the same
parameters, and the sha256 of every input and output it lists, and its upstream stages are current.
:meth:`RunFolder.recover` repairs what an interrupted commit left (:mod:`flexid.store.commit`).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from flexid import __version__
from flexid.errors import UpstreamError
from flexid.store import catalog, lock
from flexid.store.encoding import TEMP_GLOB, parameters_sha256, sha256_file

MANIFEST = "manifest.json"
PLOTS = "plots"
#: version of the artifact layout and JSON conventions (docs/artifacts.md says what each changed); a manifest
#: with another one is stale
ARTIFACT_FORMAT = 4


def stage_parameters(config: Any, stage: str) -> dict:
    """The part of the config a stage depends on: its own section (``{}`` for ``export``, which has none),
    plus the seed if it draws random numbers."""
    section = getattr(config, stage, None)
    params = {stage: section.model_dump(mode="json") if section is not None else {}}
    if catalog.STAGES[stage].seeded:
        params["seed"] = config.seed
    return params


#: what ``flexid sweep`` writes in each point folder of a sweep (:mod:`flexid.sweep.runner`)
SWEEP_LOG = "sweep.log"


@dataclass(frozen=True)
class RunFolder:
    """``<runs_dir>/<name>/<stage>/<file>``, and the command that recreates each stage."""

    runs_dir: Path
    name: str
    config_path: Path
    default_runs_dir: bool = True

    @property
    def root(self) -> Path:
        return self.runs_dir / self.name

    def stage_dir(self, stage: str) -> Path:
        return self.root / stage

    def holds_a_sweep(self) -> bool:
        """Whether the folder is a sweep's (``flexid sweep``: a point folder with its :data:`SWEEP_LOG`): a run of the
        sweep's name would write its stages among the points."""
        return any(p.is_file() for p in self.root.glob(f"*/{SWEEP_LOG}"))

    def path(self, stage: str, key: str) -> Path:
        return self.stage_dir(stage) / catalog.STAGES[stage].files[key]

    def manifest_path(self, stage: str) -> Path:
        return self.stage_dir(stage) / MANIFEST

    def command(self, stage: str) -> str:
        return f"flexid {stage} {self.config_path}" + ("" if self.default_runs_dir else f" --runs-dir {self.runs_dir}")

    def relative(self, path: Path) -> str:
        """``path`` relative to the run folder; a file outside it (a recording) by its absolute path."""
        return (path.relative_to(self.root) if path.is_relative_to(self.root) else path.resolve()).as_posix()

    def load_manifest(self, stage: str) -> tuple[dict | None, str | None]:
        """``(manifest, problem)``: the parsed manifest, or None and why (None if it is just missing)."""
        path = self.manifest_path(stage)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None, None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            return None, f"{self.relative(path)} is corrupt ({type(exc).__name__}: {str(exc)[:120]})"
        if not isinstance(doc, dict):
            return None, f"{self.relative(path)} is corrupt (a JSON {type(doc).__name__}, not an object)"
        return doc, None

    def staleness(self, stage: str, config: Any | None, figures: bool = True) -> str | None:
        """Why the stage's artifacts are not current for ``config`` (None if they are; module docstring).

        ``config=None`` (``flexid runs``, without the config file) skips the parameter check;
        ``figures=False`` skips the stage's figures, which are never checked for upstream stages.
        """
        manifest, problem = self.load_manifest(stage)
        if problem is not None:
            return f"{stage}: {problem}"
        if manifest is None:
            return f"{stage} has not been run (no {self.relative(self.manifest_path(stage))})"
        version = manifest.get("flexid_version")
        if version != __version__:
            return f"{stage} was written by flexid {version} (this is flexid {__version__})"
        if manifest.get("artifact_format") != ARTIFACT_FORMAT:
            return (f"{stage} was written in artifact format {manifest.get('artifact_format', 1)} "
                    f"(this flexid writes format {ARTIFACT_FORMAT})")
        if config is not None and manifest.get("config_sha256") != parameters_sha256(stage_parameters(config, stage)):
            return f"{stage} was run with a different '{stage}' config section"
        for kind in ("outputs", "inputs"):
            entries = manifest.get(kind, {})
            if not isinstance(entries, dict):
                return f"{stage}: {self.relative(self.manifest_path(stage))} is corrupt ('{kind}' is not a mapping)"
            for rel, digest in entries.items():
                if not figures and rel.startswith(f"{stage}/{PLOTS}/"):
                    continue
                path = self.root / rel
                if not path.is_file():
                    return f"{stage}: {kind[:-1]} {rel} is missing"
                if sha256_file(path) != digest:
                    return f"{stage}: {kind[:-1]} {rel} changed since {stage} ran"
        ups = catalog.upstream_of(stage, config, self.root)
        for rel in manifest.get("inputs", {}):
            made_by = rel.split("/", 1)[0]
            if made_by in catalog.SOURCES and made_by not in ups:
                return f"{stage} read {rel}, but the run's signals now come from {catalog.source_of(config, self.root)}"
        return next(filter(None, (self.staleness(up, config, figures=False) for up in ups)), None)

    def require_current(self, stage: str, config: Any, figures: bool = True) -> None:
        """Raise :class:`UpstreamError` naming the command to run unless ``stage`` is current (see :meth:`staleness`)."""
        why = self.staleness(stage, config, figures)
        if why is not None:  # name the most upstream stale stage: that is the command to run first
            raise UpstreamError(f"{self.root}: {why}", self.command(self._first_stale(stage, config)))

    def _first_stale(self, stage: str, config: Any) -> str:
        for up in reversed(catalog.upstream_of(stage, config, self.root)):  # the farthest first
            if self.staleness(up, config, figures=False) is not None:  # as staleness() checks an upstream stage
                return self._first_stale(up, config)
        return stage

    def leftovers(self, stage: str) -> list[Path]:
        """What an interrupted write of ``stage`` left, sorted: temporary files in its folder, and
        ``.<stage>.tmp-*`` / ``.<stage>.old-*`` beside it."""
        return sorted([*self.stage_dir(stage).rglob(TEMP_GLOB), *self.root.glob(f".{stage}.tmp-*"),
                       *self.root.glob(f".{stage}.old-*")])  # pathlib finds nothing in a missing folder

    def recover(self) -> list[str]:
        """Repair what an interrupted or killed command left (call it holding :meth:`lock`); a line per repair.

        A stage folder absent while ``.<stage>.old-*`` exists (killed between the two renames of a
        commit) gets its previous folder back; every other ``.<stage>.old-*`` and ``.<stage>.tmp-*``
        folder, and every temporary file ``.*.tmp-*`` in a stage folder, is removed.
        """
        done: list[str] = []
        for stage in catalog.STAGES:
            olds = sorted(self.root.glob(f".{stage}.old-*"), key=lambda p: p.stat().st_mtime)
            if olds and not self.stage_dir(stage).exists():
                os.rename(olds[-1], self.stage_dir(stage))
                done.append(f"{stage}: restored the previous artifacts from {olds[-1].name} (a commit was interrupted)")
            for leftover in self.leftovers(stage):
                if leftover.is_dir():
                    shutil.rmtree(leftover, ignore_errors=True)
                else:
                    leftover.unlink(missing_ok=True)
        return done

    def lock(self, wait: float = 0.0, notify=None):
        """:func:`flexid.store.lock.hold` on this run folder."""
        return lock.hold(self.root, wait, notify)


@dataclass(frozen=True)
class StageStatus:
    """What :func:`stage_status` found, and why (None when current)."""

    status: Literal["current", "stale", "missing", "failed", "running"]
    reason: str | None = None


def stage_status(run: RunFolder, stage: str, config: Any | None = None) -> StageStatus:
    """The state of one stage folder of a run: ``missing`` (no folder, or one without manifest and
    artifacts), ``running`` (temporary files of a write, and the run folder's lock held by a live
    process), ``failed`` (temporary files of an interrupted write, a corrupt manifest, or artifacts
    without one), ``stale`` (:meth:`RunFolder.staleness` gives a reason) or ``current``."""
    folder = run.stage_dir(stage)
    left = run.leftovers(stage)
    if left:
        holder = lock.live_lock_holder(run.root)
        if holder is not None:
            return StageStatus("running", lock.describe_holder(holder))
        return StageStatus("failed", f"an interrupted run left {len(left)} temporary file(s), e.g. {run.relative(left[0])}")
    if not folder.is_dir():
        return StageStatus("missing", f"no {run.relative(folder)}/")
    manifest, problem = run.load_manifest(stage)
    if problem is not None:
        return StageStatus("failed", problem)
    if manifest is None:
        mpath = run.manifest_path(stage)
        if any((folder / name).exists() for name in catalog.STAGES[stage].files.values()):
            return StageStatus("failed", f"artifacts without {run.relative(mpath)} (the stage did not finish)")
        return StageStatus("missing", f"no {run.relative(mpath)}")
    why = run.staleness(stage, config)
    return StageStatus("current") if why is None else StageStatus("stale", why)
