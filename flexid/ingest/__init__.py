"""Recordings from a rig into flexid: one reader per file format behind :data:`FORMATS`.

A reader turns a file and its :class:`~flexid.settings.ingest.Recording` settings into a
:class:`RawRecording` (the recorded times, if any, and each channel's raw values, unscaled) and
knows how to name a sample's place in the file (line and column, or topic, field and message) for
error messages. :mod:`flexid.ingest.process` then checks, trims, grids and scales the record
(docs/recordings.md). Every reader goes through a well-kept library (pandas' C parser,
scipy.io / h5py, mcap with mcap-ros2-support), imported only when a file of its kind is read.

Add a format::

    register_format("parquet", Format(read=read_parquet, suffixes=(".parquet",)))
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from flexid.errors import DataError
from flexid.registry import Registry


@dataclass
class RawRecording:
    """What a reader found: raw (unscaled) values per channel and the recorded times in s (or None).

    ``times`` holds per-channel times where channels do not share one time base (MCAP topics
    logged at different instants); ``where(name, k)`` names sample ``k`` of channel ``name``
    (``"t"``: the time) in the file, e.g. ``"line 17, column 2 ('tip')"``.
    """

    path: Path
    channels: dict[str, np.ndarray]
    time: np.ndarray | None = None
    times: dict[str, np.ndarray] = field(default_factory=dict)
    where: Callable[[str, int], str] = lambda name, k: f"sample {k} of {name}"
    #: how the times were obtained (for summary.json), e.g. "column 't'", "log_time", "sample_time"
    time_source: str = "sample_time"
    #: extra facts for summary.json (format details: delimiter, header, topics, message counts)
    info: dict = field(default_factory=dict)

    def fail(self, message: str) -> DataError:
        return DataError(f"{self.path}: {message}")


@dataclass(frozen=True)
class Format:
    """A file format: ``read(path, recording_settings) -> RawRecording`` and the suffixes it takes."""

    read: Callable
    suffixes: tuple[str, ...]
    #: the channel key that locates a signal in this format (column, variable or topic)
    locator: str
    description: str = ""


FORMATS: Registry[Format] = Registry("recording format")


#: a name (a Unicode identifier: ``effort``, ``µ``), an index ``[k]``, or a quoted key ``["tip pos"]`` / ``['a-b']``
_PART = re.compile(r"""([^\W\d]\w*)|\[(\d+)\]|\["([^"]*)"\]|\['([^']*)'\]""")


def field_path(spec: str) -> list:
    """``"pose.position.x"`` → ``["pose", "position", "x"]``; ``"effort[0]"`` → ``["effort", 0]``.

    A JSON key that is not an identifier (a blank, a hyphen) is quoted in brackets:
    ``'pose["tip pos"].x'`` → ``["pose", "tip pos", "x"]``.
    """
    out, pos = [], 0
    for m in _PART.finditer(spec):
        if m.start() != pos and spec[pos:m.start()] != ".":
            break
        name, index, dq, sq = m.groups()
        out.append(int(index) if index is not None else next(g for g in (name, dq, sq) if g is not None))
        pos = m.end()
    if pos != len(spec) or not out:
        raise ValueError(f"{spec!r} is not a field path (names separated by '.', indices as [k], a key that is not "
                         f"a name quoted as [\"tip pos\"])")
    return out


def register_format(name: str, fmt: Format) -> None:
    FORMATS.register(name, fmt)


def format_of(path: Path, declared: str) -> str:
    """The format name of ``path``: ``declared`` unless "auto", else from the suffix."""
    if declared != "auto":
        return declared
    suffix = path.suffix.lower()
    for name, fmt in FORMATS.items():
        if suffix in fmt.suffixes:
            return name
    allowed = ", ".join(s for f in FORMATS.names() for s in FORMATS[f].suffixes)
    raise DataError(f"{path}: unknown recording suffix {path.suffix or '(none)'!r} (allowed: {allowed}; "
                    f"or set format: {' | '.join(FORMATS.names())})")


def read_recording(path: Path, settings, max_bytes: int, key: str = "path") -> RawRecording:
    """Read one recording after checking that it exists and is not larger than ``max_bytes``.

    ``key``: the config key that names the file (e.g. ``ingest.estimation.path``), for the messages.
    """
    if not path.is_file():
        if path.exists() and not path.is_dir():  # a pipe would block the read, a device never end
            raise DataError(f"{path}: not a regular file (a device, pipe or socket); {key}: give the path of a "
                            f"recording file")
        if path.is_dir():
            raise DataError(f"{path}: a folder, not a recording file{_files_in(path)}; {key}: the recording file, "
                            f"relative to the config file or absolute")
        if path.is_symlink():  # a link to nothing, or a loop of links
            raise DataError(f"{path}: a symbolic link that leads to no file (its target is missing, or the links form "
                            f"a loop); {key}: the recording file, or a link to it")
        raise DataError(f"{path}: recording not found; {key}: the recording file, relative to the config file or "
                        f"absolute")
    size = path.stat().st_size
    if size > max_bytes:
        raise DataError(f"{path}: {size} bytes, more than ingest.max_file_bytes = {max_bytes}; "
                        f"trim the file or raise the cap")
    if size == 0:
        raise DataError(f"{path}: the file is empty")
    fmt = FORMATS[format_of(path, settings.format)]
    for channel, ch in settings.channels.items():
        if getattr(ch, fmt.locator) is None:
            raise DataError(f"{path}: channel '{channel}' needs `{fmt.locator}:` in a {fmt.description} file")
    return fmt.read(path, settings)


def _files_in(folder: Path) -> str:
    """The recordings in ``folder`` for a message (a ROS 2 bag is a folder: metadata.yaml and its .mcap files)."""
    suffixes = {s for f in FORMATS.names() for s in FORMATS[f].suffixes}
    found = sorted(p.name for p in folder.iterdir() if p.is_file() and p.suffix.lower() in suffixes)
    if not found:
        return " (it holds no recording file)"
    bag = " (a ROS 2 bag: give one of its files)" if (folder / "metadata.yaml").is_file() else ""
    shown = ", ".join(found[:5]) + (f", ... ({len(found)} files)" if len(found) > 5 else "")
    return f"{bag}; it holds {shown}"


def _register_builtins() -> None:
    from flexid.ingest import mat, mcap_file, text

    register_format("text", Format(text.read_text, (".csv", ".tsv", ".txt", ".dat"), "column", "delimited text"))
    register_format("mat", Format(mat.read_mat, (".mat",), "variable", "MATLAB .mat"))
    register_format("mcap", Format(mcap_file.read_mcap, (".mcap",), "topic", "MCAP"))


_register_builtins()
