"""Run folders, atomic artifact writing, hashing and manifests (docs/contract.md §3).

This is the one place that binds artifact names to files (the "catalog"): stages ask
:class:`RunFolder` for paths and write through :class:`StageOutput`, which builds the whole
stage folder (artifacts, plots, manifest) in a sibling temporary folder ``.<stage>.tmp-*`` and
swaps it in by two renames only when the stage has succeeded (docs/artifacts.md):

1. ``<stage>`` → ``.<stage>.old-*`` (if there is a previous stage folder);
2. ``.<stage>.tmp-*`` → ``<stage>``; then ``.<stage>.old-*`` is removed.

Catchable signals are blocked during the swap. If step 2 fails, step 1 is undone; if the process
is killed between the two, :meth:`RunFolder.recover` (run by every command, under the run lock)
renames the previous folder back. At every instant the real name thus holds the previous or the
new complete stage, or is absent with the previous one beside it under ``.<stage>.old-*``.

A run folder is locked by :meth:`RunFolder.lock` (``flock`` on ``<run>/.flexid.lock``, which
records the holder) for as long as a command works in it.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
import secrets
import shutil
import socket
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterator

import orjson

from flexid import __version__
from flexid.errors import UpstreamError, UserError
from flexid.interrupts import held, not_committed

#: artifact key -> file name, per stage (docs/contract.md §3)
STAGE_FILES: dict[str, dict[str, str]] = {
    "simulate": {"signals": "signals.mcap", "summary": "summary.json", "validation": "validation.mcap"},
    # the first stage of a config with an `ingest` section, in place of simulate (same artifact keys)
    "ingest": {"signals": "signals.mcap", "summary": "summary.json", "validation": "validation.mcap"},
    "identify": {"model": "model.json", "fit": "fit.mcap"},
    "tune": {"result": "result.json", "history": "history.mcap"},
    "evaluate": {"report": "report.json", "report_md": "report.md", "responses": "responses.mcap"},
    # made on request from current identify and tune (`flexid export`), not by `flexid run`
    # (whose stages are flexid.settings.STAGES); manifest and staleness as for a stage
    "export": {"mat": "model.mat", "npz": "model.npz", "controller": "controller.json",
               "c_header": "flexid_controller.h", "c_source": "flexid_controller.c"},
}

#: the stages whose artifacts each stage reads (the DAG of the pipeline)
UPSTREAM: dict[str, tuple[str, ...]] = {
    "simulate": (),
    "ingest": (),
    "identify": ("simulate",),
    "tune": ("identify",),
    "evaluate": ("tune", "identify", "simulate"),
    "export": ("tune", "identify"),
}

#: the stages that make a run's signals; UPSTREAM names simulate, a config with `ingest` reads ingest instead
SOURCES = ("simulate", "ingest")


def source_of(config: Any | None, root: Path | None = None) -> str:
    """The stage that made the signals: ``ingest`` for a config with an ``ingest`` section, else ``simulate``.

    Without a config (``flexid runs``) it is the source identify's manifest lists inputs of, else the
    one whose folder exists (simulate when both or neither do).
    """
    if config is not None:
        return "ingest" if getattr(config, "ingest", None) is not None else "simulate"
    if root is not None:
        try:
            inputs = json.loads((root / "identify" / MANIFEST).read_text(encoding="utf-8")).get("inputs", {})
            for rel in inputs:
                if rel.split("/", 1)[0] in SOURCES:
                    return rel.split("/", 1)[0]
        except (OSError, ValueError, AttributeError):
            pass
        if (root / "ingest").is_dir() and not (root / "simulate").is_dir():
            return "ingest"
    return "simulate"


def upstream_of(stage: str, config: Any | None, root: Path | None = None) -> tuple[str, ...]:
    """:data:`UPSTREAM` of ``stage`` with simulate replaced by the config's source stage (:func:`source_of`)."""
    source = source_of(config, root)
    return tuple(source if up == "simulate" else up for up in UPSTREAM[stage])


#: what :func:`stage_status` reports for a stage folder
STATUSES = ("current", "stale", "missing", "failed", "running")

#: stages that draw random numbers, so the run's seed is part of their parameters
USES_SEED = {"simulate", "tune"}

MANIFEST = "manifest.json"
PLOTS = "plots"
LOCK = ".flexid.lock"
#: version of the artifact layout and JSON conventions; a manifest with another one is stale
#: (2: non-finite numbers are null beside an explicit status, no longer the strings "inf"/"nan")
ARTIFACT_FORMAT = 2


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

    Non-finite floats are written as null (strings like "inf" would break numeric typing in
    pandas and MATLAB's ``jsondecode``); every place that can produce one also writes an
    explicit status beside it (``stable``, ``diverged``, ``settled`` ...).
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
        return v if v - v == 0 else None  # inf - inf and nan - nan are nan
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, complex):
        return {"re": obj.real, "im": obj.imag}
    return obj


def from_json_float(v: Any) -> float:
    """A JSON number of an artifact as a float; null (a non-finite value) becomes nan."""
    return float("nan") if v is None else float(v)


#: glob of the temporary names :func:`_temp_name` makes
TEMP_GLOB = ".*.tmp-*"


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
    """The part of the config a stage depends on: its own section, plus the seed if it draws random numbers.

    An output without a config section of its own (``export``) depends on its inputs only: ``{stage: {}}``.
    """
    section = getattr(config, stage, None)
    params = {stage: section.model_dump(mode="json") if section is not None else {}}
    if stage in USES_SEED:
        params["seed"] = config.seed
    return params


def parameters_sha256(params: dict) -> str:
    return sha256_bytes(orjson.dumps(params, option=orjson.OPT_SORT_KEYS))


class RunLocked(UserError):
    """Another process works in the run folder."""


def _holder_record() -> dict:
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "command": _command_line()[:300],
        "since": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def _command_line() -> str:
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "python"
    if prog in ("__main__.py", "flexid"):  # python -m flexid, or the console script
        prog = "flexid"
    return " ".join([prog, *sys.argv[1:]])


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _describe_holder(holder: dict | None) -> str:
    if not holder:
        return "another process (it has not recorded itself yet)"
    text = f"PID {holder.get('pid')} on host {holder.get('host')}"
    if holder.get("command"):
        text += f" ({holder['command']})"
    if holder.get("since"):
        text += f", since {holder['since']}"
    return text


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
        """``path`` relative to the run folder; a file outside it (a recording) by its absolute path."""
        try:
            return path.relative_to(self.root).as_posix()
        except ValueError:
            return path.resolve().as_posix()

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

    def read_manifest(self, stage: str) -> dict | None:
        return self.load_manifest(stage)[0]

    def staleness(self, stage: str, config: Any | None) -> str | None:
        """Why the stage's artifacts are not current for ``config`` (None if they are).

        Current means: a readable manifest exists, written by this flexid version in this
        artifact format; it was made with the same parameters; every output and every input it
        lists still has the recorded sha256; and every upstream stage is current too. With
        ``config=None`` (a run folder looked at without its config file, as ``flexid runs``
        does) the parameter check is skipped: the files must still agree with the manifests.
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
                path = self.root / rel
                if not path.is_file():
                    return f"{stage}: {kind[:-1]} {rel} is missing"
                if sha256_file(path) != digest:
                    return f"{stage}: {kind[:-1]} {rel} changed since {stage} ran"
        ups = upstream_of(stage, config, self.root)
        for rel in manifest.get("inputs", {}):
            made_by = rel.split("/", 1)[0]
            if made_by in SOURCES and made_by not in ups:
                return f"{stage} read {rel}, but the run's signals now come from {source_of(config, self.root)}"
        for up in ups:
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
            for up in _ancestors(stage, config, self.root):
                if self.staleness(up, config) is not None:
                    first = up
            raise UpstreamError(f"{self.root}: {why}", self.command(first))
        return self.read_manifest(stage)  # type: ignore[return-value]

    def leftovers(self, stage: str) -> list[Path]:
        """What an interrupted write of ``stage`` left, sorted: temporary files (:func:`_temp_name`)
        in its folder, and ``.<stage>.tmp-*`` / ``.<stage>.old-*`` beside it."""
        folder = self.stage_dir(stage)
        found = list(folder.rglob(TEMP_GLOB)) if folder.is_dir() else []
        if self.root.is_dir():
            found += [*self.root.glob(f".{stage}.tmp-*"), *self.root.glob(f".{stage}.old-*")]
        return sorted(found)


    # -- recovery and locking ------------------------------------------------------------

    def recover(self) -> list[str]:
        """Repair what an interrupted or killed command left; call it holding :meth:`lock`.

        * a stage folder that is absent while ``.<stage>.old-*`` exists (killed between the two
          renames of a commit) gets its previous folder back;
        * every other ``.<stage>.old-*`` and ``.<stage>.tmp-*`` folder, and every temporary file
          ``.*.tmp-*`` inside a stage folder, is removed, also when the stage is current.

        Returns a line per repair (the caller may print them).
        """
        done: list[str] = []
        if not self.root.is_dir():
            return done
        for stage in STAGE_FILES:
            folder = self.stage_dir(stage)
            olds = sorted(self.root.glob(f".{stage}.old-*"), key=lambda p: p.stat().st_mtime, reverse=True)
            if olds and not folder.exists():
                os.rename(olds[0], folder)
                done.append(f"{stage}: restored the previous artifacts from {olds[0].name} (a commit was interrupted)")
                olds = olds[1:]
            for leftover in [*olds, *self.root.glob(f".{stage}.tmp-*")]:
                shutil.rmtree(leftover, ignore_errors=True)
                if leftover.exists() and not leftover.is_dir():
                    leftover.unlink(missing_ok=True)
            if folder.is_dir():
                for leftover in folder.rglob(TEMP_GLOB):
                    if leftover.is_file():
                        leftover.unlink(missing_ok=True)
        return done

    @contextmanager
    def lock(self, wait: float = 0.0, notify=None) -> Iterator[None]:
        """Hold the run folder for this process (``flock`` on ``<run>/.flexid.lock``).

        The lock belongs to the open file, so the kernel releases it when the process ends in
        any way (SIGKILL included) and the next process takes it over; that also holds for
        processes in other PID namespaces on the same machine, whose PIDs mean nothing here.
        The file records the holder (PID, host, command, start) for the message a second
        process prints. Where the file system refuses ``flock``, the record alone is the lock:
        it is taken over when its holder was on this host and its PID is gone.

        Parameters
        ----------
        wait : float
            Seconds to wait for a busy lock (0: fail at once), s.
        notify : callable, optional
            ``notify(message)`` once when starting to wait.

        Raises
        ------
        RunLocked
            The folder stays busy (exit 2), naming the holder.
        """
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.root / LOCK
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            use_flock = True
            deadline = time.monotonic() + max(0.0, wait)
            told = False
            while True:
                if use_flock:
                    try:
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                        break
                    except BlockingIOError:
                        pass
                    except OSError as exc:
                        if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                            raise
                        use_flock = False
                        continue
                holder = _read_holder(path)
                if not use_flock and _record_is_stale(holder):
                    break
                if time.monotonic() >= deadline:
                    hint = "wait for it to finish, or pass --wait SECONDS" if wait <= 0 else f"waited {wait:g} s"
                    extra = ""
                    if not use_flock and holder and holder.get("host") != socket.gethostname():
                        extra = f"; if that process is gone, delete {path}"
                    raise RunLocked(f"{self.root}: the run folder is in use by {_describe_holder(holder)}; {hint}{extra}")
                if not told and notify is not None:
                    notify(f"{self.root}: in use by {_describe_holder(holder)}; waiting up to {wait:g} s")
                    told = True
                time.sleep(0.1)
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(_holder_record()).encode(), 0)
            try:
                yield
            finally:
                os.ftruncate(fd, 0)
                if use_flock:
                    fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


def _read_holder(path: Path) -> dict | None:
    for _ in range(3):  # a holder may be between truncating the file and writing its record
        try:
            text = path.read_text(encoding="utf-8")
        except OSError:
            return None
        if text.strip():
            try:
                doc = json.loads(text)
                return doc if isinstance(doc, dict) else None
            except json.JSONDecodeError:
                pass
        time.sleep(0.02)
    return None


def _record_is_stale(holder: dict | None) -> bool:
    """Without ``flock``: a missing record, or one of a dead process on this host, is free."""
    if not holder:
        return True
    if holder.get("host") != socket.gethostname():
        return False  # cannot check another machine's process
    try:
        return not _pid_alive(int(holder["pid"]))
    except (KeyError, TypeError, ValueError):
        return True


def live_lock_holder(run: "RunFolder") -> dict | None:
    """The lock record of ``<run>/.flexid.lock`` when its holder is a live process on this host, else None.

    A holder empties the record when it releases the lock, so a record left behind is one of a
    killed process, whose PID is gone (or, rarely, reused: then a killed run reads as running
    until the next command on the folder repairs it).
    """
    path = run.root / LOCK
    if not path.is_file():
        return None
    holder = _read_holder(path)
    if not holder or holder.get("host") != socket.gethostname():
        return None
    try:
        return holder if _pid_alive(int(holder["pid"])) else None
    except (KeyError, TypeError, ValueError):
        return None


@dataclass(frozen=True)
class StageStatus:
    """What :func:`stage_status` found: one of :data:`STATUSES`, and why (None when current)."""

    status: str
    reason: str | None = None


def stage_status(run: RunFolder, stage: str, config: Any | None = None) -> StageStatus:
    """The state of one stage folder of a run.

    * ``missing``: no stage folder, or a folder without a manifest and without artifacts.
    * ``running``: temporary files of a write are there and the run folder's lock is held by a
      live process (:func:`live_lock_holder`): the stage is being made now.
    * ``failed``: the last attempt did not finish cleanly: temporary files of an interrupted
      write are left (a killed run), the manifest is not valid JSON, or artifacts lie there
      without a manifest.
    * ``stale``: :meth:`RunFolder.staleness` gives a reason (a file changed or is missing, an
      upstream stage is not current, or, when ``config`` is given, its section changed).
    * ``current``: otherwise.
    """
    folder = run.stage_dir(stage)
    left = run.leftovers(stage)
    if left:
        holder = live_lock_holder(run)
        if holder is not None:
            command = f": {holder['command']}" if holder.get("command") else ""
            return StageStatus("running", f"PID {holder['pid']}{command}")
        return StageStatus("failed", f"an interrupted run left {len(left)} temporary file(s), e.g. {run.relative(left[0])}")
    if not folder.is_dir():
        return StageStatus("missing", f"no {run.relative(folder)}/")
    manifest, problem = run.load_manifest(stage)
    if problem is not None:
        return StageStatus("failed", problem)
    if manifest is None:
        mpath = run.manifest_path(stage)
        if any((folder / name).exists() for name in STAGE_FILES[stage].values()):
            return StageStatus("failed", f"artifacts without {run.relative(mpath)} (the stage did not finish)")
        return StageStatus("missing", f"no {run.relative(mpath)}")
    why = run.staleness(stage, config)
    return StageStatus("current") if why is None else StageStatus("stale", why)


def _ancestors(stage: str, config: Any | None = None, root: Path | None = None) -> list[str]:
    """Upstream stages of ``stage``, nearest first (:func:`upstream_of`)."""
    seen: list[str] = []
    todo = list(upstream_of(stage, config, root))
    while todo:
        s = todo.pop(0)
        if s not in seen:
            seen.append(s)
            todo.extend(upstream_of(s, config, root))
    return seen


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _carry(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)  # the old folder keeps its link until the swap succeeded
    except OSError:
        shutil.copy2(src, dst)


@dataclass
class StageOutput:
    """Builds a stage folder in ``.<stage>.tmp-*`` beside the real one; :meth:`commit` swaps it in.

    Paths handed out (:meth:`artifact`, :meth:`plot`, :meth:`temp_path`) are inside the
    temporary folder, under their final names. ``state`` is ``building``, then ``committed``;
    or ``restored`` / ``recoverable`` after a failed swap (see the module docstring).
    """

    run: RunFolder
    stage: str
    building: Path | None = None
    state: str = "building"
    last_file: Path | None = None
    _pending: list[Path] = field(default_factory=list)
    #: file format of the figures: ``plot("torque.png")`` becomes ``plots/torque.<plot_format>``
    plot_format: str = "png"

    def __post_init__(self) -> None:
        if self.building is None:
            self.building = self.run.root / f".{self.stage}.tmp-{secrets.token_hex(4)}"

    @property
    def folder(self) -> Path:
        return self.run.stage_dir(self.stage)

    def temp_path(self, final: Path) -> Path:
        """Where to write the file that becomes ``final`` (a path in the stage folder) on commit."""
        rel = Path(final).relative_to(self.folder)
        tmp = self.building / rel
        tmp.parent.mkdir(parents=True, exist_ok=True)
        self._pending.append(tmp)
        self.last_file = Path(final)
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

    def name_oserror(self, exc: OSError) -> OSError | None:
        """``exc`` naming the stage file it was writing by its final path (None: keep ``exc`` as it is).

        A file system error on a file of the temporary folder is said with the file's final name
        (the temporary folder is removed by the time anyone reads the message); one without a file
        name (a full disk during a write) with the file being written.
        """
        if exc.filename is None:
            return OSError(exc.errno, f"{exc.strerror} (writing {self.last_file})") if self.last_file is not None else None
        try:
            rel = Path(exc.filename).relative_to(self.building)
        except ValueError:
            return None
        return OSError(exc.errno, f"{exc.strerror} (writing {self.folder / rel})")

    def failed(self, exc: BaseException) -> OSError | None:
        """Clean up after ``exc`` ended the stage before its commit: the temporary folder is removed.

        A ``KeyboardInterrupt`` without a ``stage_note`` gets :meth:`describe`; for an ``OSError``
        the error to raise instead is returned (:meth:`name_oserror`); otherwise ``None``.
        """
        self.discard()
        if isinstance(exc, KeyboardInterrupt):
            if not hasattr(exc, "stage_note"):
                exc.stage_note = self.describe()  # type: ignore[attr-defined]
        elif isinstance(exc, OSError):
            return self.name_oserror(exc)
        return None

    def discard(self) -> None:
        """Remove the temporary folder (unless it became the stage folder)."""
        if self.state != "committed" and self.building is not None:
            shutil.rmtree(self.building, ignore_errors=True)
        self._pending.clear()

    def describe(self) -> str:
        """What an interruption left, true for the current ``state`` (printed by the CLI)."""
        if self.state == "committed":
            return f"{self.stage} had been committed just before the interruption"
        if self.state == "recoverable":
            return (f"{self.stage} was not committed; its previous artifacts are in {self.run.root}/.{self.stage}.old-* "
                    f"and the next flexid command on this run puts them back")
        return not_committed(self.stage)

    def _user_files(self) -> list[Path]:
        """Files of the current stage folder that flexid did not write (kept across the swap)."""
        if not self.folder.is_dir():
            return []
        manifest, _ = self.run.load_manifest(self.stage)
        written = {self.run.relative(self.run.manifest_path(self.stage))}
        if manifest is not None and isinstance(manifest.get("outputs"), dict):
            written |= set(manifest["outputs"])
        else:  # no record of what flexid wrote: keep everything but the named artifacts
            written |= {f"{self.stage}/{name}" for name in STAGE_FILES[self.stage].values()}
        return [p for p in self.folder.rglob("*")
                if p.is_file() and ".tmp-" not in p.name and self.run.relative(p) not in written]

    def commit(self, manifest: dict) -> None:
        for tmp in self._pending:
            if not tmp.is_file():
                raise RuntimeError(f"stage {self.stage} reserved {tmp.name} but never wrote it")
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        outputs = {f"{self.stage}/{tmp.relative_to(self.building).as_posix()}": sha256_file(tmp) for tmp in self._pending}
        self._pending.clear()
        for user in self._user_files():
            rel = user.relative_to(self.folder)
            if f"{self.stage}/{rel.as_posix()}" not in outputs:
                _carry(user, self.building / rel)
        manifest["outputs"] = dict(sorted(outputs.items()))
        with open(self.building / MANIFEST, "wb") as f:
            f.write(to_json_bytes(manifest))
            f.flush()
            os.fsync(f.fileno())
        for d in {self.building, *(p.parent for p in self.building.rglob("*") if p.is_file())}:
            _fsync_dir(d)
        self._swap()

    def _swap(self) -> None:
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
                        self.state = "restored"
                    except BaseException:
                        self.state = "recoverable"
                raise
            self.state = "committed"
            _fsync_dir(self.run.root)
        if had_old:
            shutil.rmtree(old, ignore_errors=True)


@contextmanager
def stage_output(
    run: RunFolder, stage: str, config: Any, inputs: list[Path], started: tuple[float, float] | None = None,
    plot_format: str = "png", defer: Callable[[StageOutput, Callable[[], None]], None] | None = None,
) -> Iterator[StageOutput]:
    """Write a stage's artifacts as one folder and record its manifest (all or nothing).

    Inputs are hashed before the stage body runs, so the manifest records what was read.
    On any exception the temporary folder is removed and the previous stage folder stays;
    a ``KeyboardInterrupt`` gets a ``stage_note`` attribute saying so (see
    :meth:`StageOutput.describe`), and an ``OSError`` without a file name (a full disk)
    gets the file being written. ``started`` = (epoch s, perf_counter s) when the stage began,
    if before this call (the manifest's start and wall time then cover the computation too).

    With ``defer``, a body that ends without an exception is not committed here:
    ``defer(out, commit)`` receives the output and a function that commits it (or raises), and the
    caller commits it (or calls :meth:`StageOutput.discard`) later, e.g. once figures drawn
    elsewhere are written. ``wall_time_s`` is then the body's time.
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
        "inputs": {run.relative(p): sha256_file(p) for p in sorted(inputs)},
        "started_at": datetime.fromtimestamp(started, timezone.utc).isoformat(timespec="seconds"),
    }
    run.root.mkdir(parents=True, exist_ok=True)
    out = StageOutput(run, stage, plot_format=plot_format)
    out.building.mkdir()
    try:
        yield out
        manifest["wall_time_s"] = round(time.perf_counter() - t0, 3)
        if defer is not None:
            defer(out, lambda: out.commit(manifest))
        else:
            out.commit(manifest)
    except BaseException as exc:
        named = out.failed(exc)
        if named is not None:
            raise named from exc
        raise
