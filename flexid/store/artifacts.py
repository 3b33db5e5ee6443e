"""Run folders, atomic artifact writing, hashing and manifests (DESIGN.md §3).

This is the one place that binds artifact names to files (the "catalog"): stages ask
:class:`RunFolder` for paths and write through :class:`StageOutput`, which writes every
file under a temporary name in the destination folder and moves it into place only when
the whole stage has succeeded; the manifest is written last. An interrupted stage thus
leaves the previous artifacts intact and never a half-written file under a real name.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator

import orjson

from flexid import __version__
from flexid.errors import UpstreamError

#: artifact key -> file name, per stage (DESIGN.md §3)
STAGE_FILES: dict[str, dict[str, str]] = {
    "simulate": {"signals": "signals.mcap", "summary": "summary.json", "validation": "validation.mcap"},
    "identify": {"model": "model.json", "fit": "fit.mcap"},
    "tune": {"result": "result.json", "history": "history.mcap"},
    "evaluate": {"report": "report.json", "report_md": "report.md", "responses": "responses.mcap"},
}

#: the stages whose artifacts each stage reads (the DAG of the pipeline)
UPSTREAM: dict[str, tuple[str, ...]] = {
    "simulate": (),
    "identify": ("simulate",),
    "tune": ("identify",),
    "evaluate": ("tune", "identify", "simulate"),
}

#: stages that draw random numbers, so the run's seed is part of their parameters
USES_SEED = {"simulate", "tune"}

MANIFEST = "manifest.json"
PLOTS = "plots"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


_hash_cache: dict[tuple[str, int, int], str] = {}


def sha256_file(path: Path) -> str:
    """sha256 of a file's bytes, cached on (path, mtime, size) within the process."""
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    cached = _hash_cache.get(key)
    if cached is None:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        cached = _hash_cache[key] = h.hexdigest()
    return cached


def to_json_bytes(obj: Any) -> bytes:
    """Canonical JSON (sorted keys, indented) for artifacts people read and diff.

    Non-finite floats are written as the strings "inf", "-inf", "nan" rather than
    silently becoming null: an unstable model's MSE of +inf stays readable.
    """
    return json.dumps(_json_safe(obj), indent=2, sort_keys=True, ensure_ascii=False).encode() + b"\n"


def _json_safe(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return "inf" if v > 0 else "-inf"
        return v
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, complex):
        return {"re": obj.real, "im": obj.imag}
    return obj


def from_json_float(v: Any) -> float:
    """Inverse of the non-finite encoding of :func:`to_json_bytes`."""
    return float(v)  # float("inf"), float("nan") parse the strings


def _temp_name(final: Path) -> Path:
    # same folder (so os.replace is atomic), suffix kept so tools infer the format
    return final.with_name(f".{final.stem}.tmp-{secrets.token_hex(4)}{final.suffix}")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def stage_parameters(config: Any, stage: str) -> dict:
    """The part of the config a stage depends on: its own section, plus the seed if it draws random numbers."""
    params = {stage: getattr(config, stage).model_dump(mode="json")}
    if stage in USES_SEED:
        params["seed"] = config.seed
    return params


def parameters_sha256(params: dict) -> str:
    return sha256_bytes(orjson.dumps(params, option=orjson.OPT_SORT_KEYS))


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

    def path(self, stage: str, key: str) -> Path:
        return self.stage_dir(stage) / STAGE_FILES[stage][key]

    def manifest_path(self, stage: str) -> Path:
        return self.stage_dir(stage) / MANIFEST

    def command(self, stage: str) -> str:
        cmd = f"flexid {stage} {self.config_path}"
        if not self.default_runs_dir:
            cmd += f" --runs-dir {self.runs_dir}"
        return cmd

    def relative(self, path: Path) -> str:
        return path.relative_to(self.root).as_posix()

    def read_manifest(self, stage: str) -> dict | None:
        path = self.manifest_path(stage)
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
            return None

    def staleness(self, stage: str, config: Any) -> str | None:
        """Why the stage's artifacts are not current for ``config`` (None if they are).

        Current means: a manifest exists; it was made with the same parameters; every
        output and every input it lists still has the recorded sha256; and every upstream
        stage is current too.
        """
        manifest = self.read_manifest(stage)
        if manifest is None:
            return f"{stage} has not been run (no {self.relative(self.manifest_path(stage))})"
        if manifest.get("config_sha256") != parameters_sha256(stage_parameters(config, stage)):
            return f"{stage} was run with a different '{stage}' config section"
        for kind in ("outputs", "inputs"):
            for rel, digest in manifest.get(kind, {}).items():
                path = self.root / rel
                if not path.is_file():
                    return f"{stage}: {kind[:-1]} {rel} is missing"
                if sha256_file(path) != digest:
                    return f"{stage}: {kind[:-1]} {rel} changed since {stage} ran"
        for up in UPSTREAM[stage]:
            why = self.staleness(up, config)
            if why is not None:
                return why
        return None

    def require_current(self, stage: str, config: Any) -> dict:
        """Raise :class:`UpstreamError` naming the command to run unless ``stage`` is current."""
        why = self.staleness(stage, config)
        if why is not None:
            # name the most upstream stale stage: that is the command to run first
            first = stage
            for up in _ancestors(stage):
                if self.staleness(up, config) is not None:
                    first = up
            raise UpstreamError(f"{self.root}: {why}", self.command(first))
        return self.read_manifest(stage)  # type: ignore[return-value]


def _ancestors(stage: str) -> list[str]:
    """Upstream stages of ``stage``, nearest first."""
    seen: list[str] = []
    todo = list(UPSTREAM[stage])
    while todo:
        s = todo.pop(0)
        if s not in seen:
            seen.append(s)
            todo.extend(UPSTREAM[s])
    return seen


@dataclass
class StageOutput:
    """Collects a stage's files under temporary names; :meth:`commit` moves them into place."""

    run: RunFolder
    stage: str
    _pending: list[tuple[Path, Path]] = field(default_factory=list)
    #: file format of the figures: ``plot("torque.png")`` becomes ``plots/torque.<plot_format>``
    plot_format: str = "png"

    @property
    def folder(self) -> Path:
        return self.run.stage_dir(self.stage)

    def temp_path(self, final: Path) -> Path:
        """A temporary path that becomes ``final`` on commit; write to it however you like."""
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = _temp_name(final)
        self._pending.append((tmp, final))
        return tmp

    def artifact(self, key: str) -> Path:
        """Temporary path for the stage artifact ``key`` of :data:`STAGE_FILES`."""
        return self.temp_path(self.run.path(self.stage, key))

    def plot(self, name: str) -> Path:
        """Temporary path for ``plots/<name>`` (e.g. ``"torque.png"``), in the stage's plot format."""
        return self.temp_path((self.folder / PLOTS / name).with_suffix("." + self.plot_format))

    def write_bytes(self, final: Path, data: bytes) -> None:
        tmp = self.temp_path(final)
        with open(tmp, "wb") as f:
            f.write(data)

    def write_json(self, key: str, obj: Any) -> None:
        self.write_bytes(self.run.path(self.stage, key), to_json_bytes(obj))

    def write_text(self, key: str, text: str) -> None:
        self.write_bytes(self.run.path(self.stage, key), text.encode("utf-8"))

    def discard(self) -> None:
        for tmp, _ in self._pending:
            tmp.unlink(missing_ok=True)
        self._pending.clear()

    def sweep_leftovers(self) -> None:
        """Remove temporary files that a killed earlier run (SIGKILL, power loss) left behind."""
        if self.folder.is_dir():
            for leftover in self.folder.rglob(".*.tmp-*"):
                leftover.unlink(missing_ok=True)

    def commit(self, manifest: dict) -> None:
        for tmp, _ in self._pending:
            if not tmp.is_file():
                raise RuntimeError(f"stage {self.stage} reserved {tmp.name} but never wrote it")
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        outputs = {}
        for tmp, final in self._pending:
            os.replace(tmp, final)
            outputs[self.run.relative(final)] = sha256_file(final)
        self._pending.clear()
        # a plot an earlier run drew but this one did not (e.g. a plant dropped) would otherwise
        # stay beside the current ones, looking current
        plots = self.folder / PLOTS
        if plots.is_dir():
            for old in plots.iterdir():
                if old.is_file() and self.run.relative(old) not in outputs:
                    old.unlink()
        manifest["outputs"] = dict(sorted(outputs.items()))
        atomic_write_bytes(self.run.manifest_path(self.stage), to_json_bytes(manifest))


@contextmanager
def stage_output(
    run: RunFolder, stage: str, config: Any, inputs: list[Path], started: tuple[float, float] | None = None,
    plot_format: str = "png",
) -> Iterator[StageOutput]:
    """Write a stage's artifacts atomically and record its manifest.

    Inputs are hashed before the stage body runs, so the manifest records what was read.
    On any exception every temporary file is removed and the previous artifacts stay.
    ``started`` = (epoch s, perf_counter s) when the stage began, if before this call (the
    manifest's start and wall time then cover the computation too, not only the writing).
    """
    started, t0 = started if started is not None else (time.time(), time.perf_counter())
    params = stage_parameters(config, stage)
    manifest = {
        "stage": stage,
        "flexid_version": __version__,
        "config": params,
        "config_sha256": parameters_sha256(params),
        "seed": config.seed,
        "inputs": {run.relative(p): sha256_file(p) for p in sorted(inputs)},
        "started_at": datetime.fromtimestamp(started, timezone.utc).isoformat(timespec="seconds"),
    }
    out = StageOutput(run, stage, plot_format=plot_format)
    out.sweep_leftovers()
    try:
        yield out
    except BaseException:
        out.discard()
        raise
    manifest["wall_time_s"] = round(time.perf_counter() - t0, 3)
    out.commit(manifest)
