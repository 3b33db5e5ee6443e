"""MCAP artifacts: JSON messages with JSON Schemas generated from pydantic models.

Writing
    :class:`McapArtifact` wraps ``mcap.writer.Writer``: the run config is attached as
    ``config.yaml``, a ``flexid`` metadata record holds version, config sha256 and stage,
    and ``log_time = publish_time = sample_index * sample_time_ns`` (integers, never
    ``t * 1e9``). :meth:`McapArtifact.write_samples` writes one message per sample (what
    Foxglove plots as time series); :meth:`McapArtifact.write_blocks` writes the same
    arrays as block messages of up to 1 000 samples, which later stages read 10–25× faster.

Reading
    :func:`read_samples` and :func:`read_blocks` return ``{field: ndarray}``; a missing,
    truncated or corrupt file raises :class:`~flexid.errors.UpstreamError` naming the file
    and the command that recreates it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Iterable, Sequence

import numpy as np
import orjson
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel, create_model

from flexid import __version__
from flexid.errors import UpstreamError

MAGIC = b"\x89MCAP0\r\n"
BLOCK_SAMPLES = 1000
BLOCK_SUFFIX = "/blocks"


def sample_time_ns(sample_time: float) -> int:
    """Sample time in integer nanoseconds; refuses steps that are not whole nanoseconds."""
    ns = round(sample_time * 1e9)
    if ns <= 0 or abs(ns - sample_time * 1e9) > 1e-6 * max(1.0, ns):
        raise ValueError(f"sample time {sample_time!r} s is not a whole number of nanoseconds")
    return int(ns)


def sample_model(name: str, fields: Sequence[str], doc: str = "") -> type[BaseModel]:
    """A pydantic model with one float field per signal (its JSON Schema goes into the MCAP)."""
    model = create_model(name, **{f: (float, ...) for f in fields})
    model.__doc__ = doc or f"one sample of {', '.join(fields)}"
    return model


def block_model(name: str, fields: Sequence[str]) -> type[BaseModel]:
    """Block message: ``first_index``, ``sample_time`` and one float array per signal."""
    model = create_model(
        name + "Block",
        first_index=(int, ...),
        sample_time=(float, ...),
        **{f: (list[float], ...) for f in fields},
    )
    model.__doc__ = f"up to {BLOCK_SAMPLES} consecutive samples of {', '.join(fields)}"
    return model


def _schema_bytes(model: type[BaseModel]) -> bytes:
    return orjson.dumps(model.model_json_schema(), option=orjson.OPT_SORT_KEYS)


#: MCAP message record header: opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")


class _PackedMessageIndex(MessageIndex):
    """MessageIndex whose records are packed in one call (same bytes as the library's loop)."""

    def write(self, stream) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        stream.write(np.asarray(self.records, dtype="<u8").reshape(-1).tobytes())
        stream.finish_record()


def encode_rows(keys: Sequence[str], columns: Sequence[np.ndarray]) -> list[bytes]:
    """One JSON object per row, byte-identical to ``orjson.dumps(dict(zip(keys, row)))``.

    orjson formats each column once (shortest round-trip float repr, null for non-finite);
    the rows are then spliced together with one bytes template, ~5x faster than a dict
    and a ``dumps`` per row.
    """
    n = len(columns[0]) if columns else 0
    if any(len(c) != n for c in columns):
        raise ValueError("columns differ in length")
    if n == 0:
        return []
    parts = [orjson.dumps(_finite_list(c))[1:-1].split(b",") for c in columns]
    template = b"{" + b",".join(orjson.dumps(k) + b":%b" for k in keys) + b"}"
    return [template % row for row in zip(*parts)]


def _finite_list(a: np.ndarray) -> list:
    # JSON has no inf/nan: write null there (consumers read null back as nan)
    a = np.asarray(a, dtype=float)
    if np.isfinite(a).all():
        return a.tolist()
    return [x if np.isfinite(x) else None for x in a.tolist()]


class McapArtifact:
    """An MCAP file being written (use as a context manager; ``finish`` on success).

    Parameters
    ----------
    stream : binary file
        Where to write (normally the temporary path of :class:`~flexid.artifacts.StageOutput`).
    stage : str
        Name of the stage writing the file, for the metadata record.
    config_text : str
        The run's config file, attached verbatim as ``config.yaml``.
    config_sha256 : str
        sha256 of ``config_text``.
    """

    def __init__(self, stream: IO[bytes], *, stage: str, config_text: str, config_sha256: str):
        self._writer = Writer(stream, compression=CompressionType.ZSTD, chunk_size=4 * 1024 * 1024)
        self._writer.start(profile="", library=f"flexid {__version__}")
        self._slow = False  # True forces the plain add_message loop (tests compare both)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._writer.add_metadata("flexid", {"version": __version__, "config_sha256": config_sha256, "stage": stage})
        self._writer.add_attachment(0, 0, "config.yaml", "application/yaml", config_text.encode("utf-8"))

    def channel(self, topic: str, model: type[BaseModel]) -> int:
        """Register ``topic`` with ``model``'s JSON Schema (idempotent)."""
        if topic not in self._channels:
            name = model.__name__
            if name not in self._schemas:
                self._schemas[name] = self._writer.register_schema(name, "jsonschema", _schema_bytes(model))
            self._channels[topic] = self._writer.register_channel(topic, "json", self._schemas[name])
        return self._channels[topic]

    def write_samples(
        self, topic: str, model: type[BaseModel], columns: dict[str, np.ndarray], dt_ns: int, first_index: int = 0
    ) -> None:
        """One message per sample; sample k is logged at ``(first_index + k) * dt_ns``."""
        cid = self.channel(topic, model)
        keys = list(model.model_fields)
        datas = encode_rows(keys, [columns[k] for k in keys])
        times = [i * dt_ns for i in range(first_index, first_index + len(datas))]
        self._add_batch(cid, times, datas)

    def write_blocks(
        self,
        topic: str,
        model: type[BaseModel],
        columns: dict[str, np.ndarray],
        sample_time: float,
        block: int = BLOCK_SAMPLES,
        first_index: int = 0,
    ) -> None:
        """The same arrays in messages of ``block`` samples (``model`` from :func:`block_model`)."""
        cid = self.channel(topic, model)
        keys = [k for k in model.model_fields if k not in ("first_index", "sample_time")]
        dt_ns = sample_time_ns(sample_time)
        arrays = [np.asarray(columns[k], dtype=float) for k in keys]
        n = len(arrays[0])
        times, datas = [], []
        for start in range(0, n, block):
            msg = {"first_index": first_index + start, "sample_time": sample_time}
            for k, a in zip(keys, arrays):
                msg[k] = _finite_list(a[start : start + block])
            times.append((first_index + start) * dt_ns)
            datas.append(orjson.dumps(msg))
        self._add_batch(cid, times, datas)

    def write_messages(self, topic: str, model: type[BaseModel], messages: Iterable[tuple[int, dict]]) -> None:
        """Arbitrary messages ``(log_time_ns, payload)``; payloads should validate against ``model``."""
        cid = self.channel(topic, model)
        times, datas = [], []
        for log_time, payload in messages:
            times.append(int(log_time))
            datas.append(orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY))
        self._add_batch(cid, times, datas)

    def finish(self) -> None:
        self._writer.finish()

    def _add_batch(self, cid: int, times: list[int], datas: list[bytes]) -> None:
        """``Writer.add_message`` for many messages at once, byte-identical output.

        ``add_message`` costs ~5 µs of Python per message, most of a 137 686-sample
        file's write time. This packs each chunk's message records in one join and
        updates the chunk builder, its message index and the statistics exactly as
        ``add_message`` would (tests/test_mcapio.py compares the bytes of both paths).
        It uses the writer's private attributes, so if a future mcap release renames
        them the plain loop runs instead.
        """
        w = self._writer
        cb = getattr(w, "_Writer__chunk_builder", None)
        stats = getattr(w, "_Writer__statistics", None)
        finalize = getattr(w, "_Writer__finalize_chunk", None)
        limit = getattr(w, "_Writer__chunk_size", None)
        if self._slow or None in (cb, stats, finalize, limit) or not hasattr(cb, "record_writer"):
            for t, d in zip(times, datas):
                w.add_message(cid, t, d, t)
            return
        pack = _MESSAGE_HEADER.pack
        n, i = len(datas), 0
        while i < n:
            start = cb.record_writer.count
            # add_message closes the chunk right after the message that takes it past `limit`
            ends = start + np.cumsum([_MESSAGE_HEADER.size + len(d) for d in datas[i:]])
            j = i + min(int(np.searchsorted(ends, limit, side="right")) + 1, n - i)
            offsets = [start] + ends[: j - i - 1].tolist()
            cb.record_writer.write(
                b"".join(b for t, d in zip(times[i:j], datas[i:j]) for b in (pack(5, 22 + len(d), cid, 0, t, t), d))
            )
            index = cb.message_indices.get(cid)
            if not index:
                index = cb.message_indices[cid] = _PackedMessageIndex(channel_id=cid, records=[])
            index.records.extend(zip(times[i:j], offsets))
            lo, hi = min(times[i:j]), max(times[i:j])
            cb.message_start_time = lo if cb.num_messages == 0 else min(cb.message_start_time, lo)
            cb.message_end_time = max(cb.message_end_time, hi)
            cb.num_messages += j - i
            stats.message_start_time = lo if stats.message_count == 0 else min(stats.message_start_time, lo)
            stats.message_end_time = max(stats.message_end_time, hi)
            stats.channel_message_counts[cid] += j - i
            stats.message_count += j - i
            if cb.record_writer.count > limit:
                finalize()
            i = j


def write_signals(
    artifact: McapArtifact,
    topic: str,
    name: str,
    columns: dict[str, np.ndarray],
    sample_time: float,
    doc: str = "",
    first_index: int = 0,
) -> None:
    """Write ``columns`` per sample on ``topic`` and block-wise on ``topic + '/blocks'``.

    Both copies come from the same arrays, so they cannot disagree. ``first_index`` is the
    index of the first sample in the whole record (e.g. the first validation sample), so
    that its log time lines up with the record's other topics in Foxglove.
    """
    fields = list(columns)
    dt_ns = sample_time_ns(sample_time)
    artifact.write_samples(topic, sample_model(name, fields, doc), columns, dt_ns, first_index)
    artifact.write_blocks(topic + BLOCK_SUFFIX, block_model(name, fields), columns, sample_time, first_index=first_index)


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class McapSource:
    """An MCAP file to read and the command that recreates it (for error messages)."""

    path: Path
    command: str | None = None

    def fail(self, what: str) -> UpstreamError:
        return UpstreamError(f"{self.path}: {what}", self.command)


def _check_file(src: McapSource) -> None:
    path = src.path
    if not path.is_file():
        raise src.fail("missing")
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise src.fail("not an MCAP file (bad magic bytes)")
        f.seek(max(0, size - len(MAGIC)))
        if size < 2 * len(MAGIC) or f.read(len(MAGIC)) != MAGIC:
            raise src.fail("truncated MCAP file (no end magic; the writer was interrupted or the file was cut)")


def _iter(src: McapSource, topics: list[str]):
    _check_file(src)
    try:
        with open(src.path, "rb") as f:
            reader = make_reader(f)
            for _schema, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
                yield channel.topic, message
    except (McapError, orjson.JSONDecodeError, ValueError, KeyError, EOFError, OSError) as exc:
        raise src.fail(f"corrupt MCAP file ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # zstd errors and struct errors come from deep inside mcap
        raise src.fail(f"corrupt MCAP file ({type(exc).__name__}: {exc})") from None


def read_blocks(src: McapSource, topic: str) -> dict[str, np.ndarray]:
    """Concatenate the block messages of ``topic`` (e.g. ``/signals/blocks``) into arrays.

    Also returns ``sample_time`` (a float) under that key.
    """
    parts: list[dict] = []
    for _topic, message in _iter(src, [topic]):
        try:
            parts.append(orjson.loads(message.data))
        except orjson.JSONDecodeError as exc:
            raise src.fail(f"corrupt message on {topic} ({exc})") from None
    if not parts:
        raise src.fail(f"no messages on topic {topic}")
    parts.sort(key=lambda m: m["first_index"])
    out: dict = {"sample_time": float(parts[0]["sample_time"])}
    for key in parts[0]:
        if key in ("first_index", "sample_time"):
            continue
        out[key] = np.array([x for m in parts for x in m[key]], dtype=float)  # None -> nan
    last_length = len(next(v for v in parts[-1].values() if isinstance(v, list)))
    expected = parts[-1]["first_index"] + last_length - parts[0]["first_index"]
    n = len(next(v for k, v in out.items() if k != "sample_time"))
    if n != expected:
        raise src.fail(f"topic {topic} has gaps ({n} samples, expected {expected})")
    return out


def read_samples(src: McapSource, topic: str) -> dict[str, np.ndarray]:
    """Per-sample messages of ``topic`` as arrays, in log-time order, plus ``log_time`` (ns).

    Scalar fields become 1-D float arrays (null -> nan); array fields of equal length become
    2-D arrays (one row per message), ragged ones lists.
    """
    rows = []
    for _t, m in _iter(src, [topic]):
        try:
            rows.append((m.log_time, orjson.loads(m.data)))
        except orjson.JSONDecodeError as exc:
            raise src.fail(f"corrupt message on {topic} ({exc})") from None
    if not rows:
        raise src.fail(f"no messages on topic {topic}")
    rows.sort(key=lambda r: r[0])
    out: dict = {}
    for key in rows[0][1]:
        values = [r[1].get(key) for r in rows]
        try:
            out[key] = np.array(values, dtype=float)
        except (TypeError, ValueError):
            out[key] = values
    out["log_time"] = np.array([r[0] for r in rows], dtype=np.int64)
    return out


def read_attachment(src: McapSource, name: str) -> bytes:
    _check_file(src)
    try:
        with open(src.path, "rb") as f:
            for att in make_reader(f).iter_attachments():
                if att.name == name:
                    return att.data
    except Exception as exc:
        raise src.fail(f"corrupt MCAP file ({type(exc).__name__}: {exc})") from None
    raise src.fail(f"no attachment named {name}")


def read_metadata(src: McapSource, name: str = "flexid") -> dict[str, str]:
    _check_file(src)
    try:
        with open(src.path, "rb") as f:
            for md in make_reader(f).iter_metadata():
                if md.name == name:
                    return dict(md.metadata)
    except Exception as exc:
        raise src.fail(f"corrupt MCAP file ({type(exc).__name__}: {exc})") from None
    raise src.fail(f"no metadata record named {name}")
