"""MCAP artifacts: JSON messages with JSON Schemas generated from pydantic models.

Writing
    :class:`McapArtifact` wraps ``mcap.writer.Writer``: the run config is attached as
    ``config.yaml``, a ``flexid`` metadata record holds version, config sha256 and stage,
    and ``log_time = publish_time = sample_index * sample_time_ns`` (integers, never
    ``t * 1e9``). :func:`write_signals` writes one message per sample (what Foxglove plots
    as time series), encoded column-wise in bulk (:func:`encode_rows`) and packed into chunks
    in one join per chunk. Chunks are zstd level 1 (about 3x faster than the library's
    level 3 on these files, and no larger). Every message type has its own schema, whose
    properties carry a ``title``, a ``description`` and a ``unit``.

Reading
    :func:`read_samples` returns ``{field: ndarray}`` from the per-sample messages; it
    decompresses each chunk once and parses all of a topic's messages in one ``orjson``
    call, as fast as the block copies earlier versions wrote beside them. :func:`read_blocks`
    reads such a block topic (``<topic>/blocks``) and falls back to the per-sample topic
    when a file has none. A missing, truncated or corrupt file raises
    :class:`~flexid.errors.UpstreamError` naming the file and the command that recreates it.
"""

from __future__ import annotations

import struct
import zlib
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import chain, repeat
from pathlib import Path
from typing import IO, Iterable, Iterator, Mapping, Sequence

import numpy as np
import orjson
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel, Field, create_model

from flexid import __version__
from flexid.errors import UpstreamError

MAGIC = b"\x89MCAP0\r\n"
BLOCK_SAMPLES = 1000
BLOCK_SUFFIX = "/blocks"
#: zstd level of the chunks (the library's default is 3)
ZSTD_LEVEL = 1

#: title and unit of the signal fields the stages write, by field name; a stage passes
#: ``units`` to :func:`write_signals` for fields whose unit depends on the run (e.g. ``/fit``)
SIGNAL_FIELDS: dict[str, tuple[str, str]] = {
    "t": ("time", "s"),
    "torque": ("hub torque", "N m"),
    "hub_angle": ("hub angle", "rad"),
    "tip_displacement": ("tip displacement y(L, t)", "m"),
    "tip_deflection": ("elastic tip deflection w(L, t)", "m"),
}


def sample_time_ns(sample_time: float) -> int:
    """Sample time in integer nanoseconds; refuses steps that are not whole nanoseconds."""
    ns = round(sample_time * 1e9)
    if ns <= 0 or abs(ns - sample_time * 1e9) > 1e-6 * max(1.0, ns):
        raise ValueError(f"sample time {sample_time!r} s is not a whole number of nanoseconds")
    return int(ns)


def _title(field: str) -> str:
    return SIGNAL_FIELDS.get(field, (field.replace("_", " "), ""))[0]


def sample_model(name: str, fields: Sequence[str], doc: str = "", units: Mapping[str, str] | None = None) -> type[BaseModel]:
    """A pydantic model with one float field per signal (its JSON Schema goes into the MCAP).

    Each property gets a ``title`` (from :data:`SIGNAL_FIELDS` or the field name), a
    ``description`` and a ``unit`` (``units[field]``, else :data:`SIGNAL_FIELDS`, else none).
    """
    units = dict(units or {})
    spec = {}
    for f in fields:
        unit = units.get(f, SIGNAL_FIELDS.get(f, ("", ""))[1])
        title = _title(f)
        extra = {"unit": unit} if unit else {}
        spec[f] = (float, Field(..., title=title, description=f"{title}, {unit}" if unit else title,
                                json_schema_extra=extra or None))
    model = create_model(name, **spec)
    model.__doc__ = doc or f"one sample of {', '.join(fields)}"
    return model


def _schema_bytes(model: type[BaseModel], units: Mapping[str, str] | None = None) -> bytes:
    """``model``'s JSON Schema; ``units[field]`` is added to that property as ``unit`` (and its description)."""
    schema = model.model_json_schema()
    # a message carries exactly the declared fields (a validator then catches an undeclared one)
    schema.setdefault("additionalProperties", False)
    for field, unit in (units or {}).items():
        prop = schema.get("properties", {}).get(field)
        if prop is None:
            raise ValueError(f"units: {model.__name__} has no field {field!r}")
        prop["unit"] = unit
        prop.setdefault("description", f"{prop.get('title', field)}, {unit}")
    return orjson.dumps(schema, option=orjson.OPT_SORT_KEYS)


class _Zstd:
    """Stands in for the ``zstandard`` module inside ``mcap.writer`` while a chunk is closed."""

    def __init__(self, level: int):
        import zstandard

        self._compressor = zstandard.ZstdCompressor(level=level)

    def compress(self, data: bytes) -> bytes:
        return self._compressor.compress(data)


@contextmanager
def _zstd_level(level: int) -> Iterator[None]:
    import mcap.writer as mw

    saved = getattr(mw, "zstandard", None)
    if saved is None:  # no zstandard: the writer refuses ZSTD itself
        yield
        return
    mw.zstandard = _Zstd(level)
    try:
        yield
    finally:
        mw.zstandard = saved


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
        self._schema_data: dict[str, bytes] = {}
        self._writer.start(profile="", library=f"flexid {__version__}")
        self._slow = False  # True forces the plain add_message loop (tests compare both)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._writer.add_metadata("flexid", {"version": __version__, "config_sha256": config_sha256, "stage": stage})
        self._writer.add_attachment(0, 0, "config.yaml", "application/yaml", config_text.encode("utf-8"))

    def channel(self, topic: str, model: type[BaseModel], units: Mapping[str, str] | None = None) -> int:
        """Register ``topic`` with ``model``'s JSON Schema (idempotent); ``units`` as in :func:`_schema_bytes`.

        One schema per message type: a second model under a schema name already registered
        with other properties is refused (give it its own name).
        """
        if topic not in self._channels:
            name = model.__name__
            data = _schema_bytes(model, units)
            if name not in self._schemas:
                self._schemas[name] = self._writer.register_schema(name, "jsonschema", data)
                self._schema_data[name] = data
            elif self._schema_data[name] != data:
                raise ValueError(f"schema {name!r} is already registered with other fields; "
                                 f"name the message type of {topic} differently")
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

    def write_messages(self, topic: str, model: type[BaseModel], messages: Iterable[tuple[int, dict]],
                       units: Mapping[str, str] | None = None) -> None:
        """Arbitrary messages ``(log_time_ns, payload)``; payloads should validate against ``model``.

        ``units`` maps field names to their unit, recorded in the schema.
        """
        cid = self.channel(topic, model, units)
        times, datas = [], []
        for log_time, payload in messages:
            times.append(int(log_time))
            datas.append(orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY))
        self._add_batch(cid, times, datas)

    def finish(self) -> None:
        with _zstd_level(ZSTD_LEVEL):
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
            with _zstd_level(ZSTD_LEVEL):
                for t, d in zip(times, datas):
                    w.add_message(cid, t, d, t)
            return
        pack = _MESSAGE_HEADER.pack
        n, i = len(datas), 0
        lengths = np.fromiter(map(len, datas), dtype=np.int64, count=n)
        record_lengths = (lengths + (_MESSAGE_HEADER.size - 9)).tolist()  # record length excludes opcode and length
        sizes = lengths + _MESSAGE_HEADER.size
        while i < n:
            start = cb.record_writer.count
            # add_message closes the chunk right after the message that takes it past `limit`
            ends = start + np.cumsum(sizes[i:])
            j = i + min(int(np.searchsorted(ends, limit, side="right")) + 1, n - i)
            offsets = [start] + ends[: j - i - 1].tolist()
            # headers packed by map() and interleaved by zip/chain: no Python-level loop per message
            headers = map(pack, repeat(Opcode.MESSAGE, j - i), record_lengths[i:j], repeat(cid), repeat(0),
                          times[i:j], times[i:j])
            cb.record_writer.write(b"".join(chain.from_iterable(zip(headers, datas[i:j]))))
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
                with _zstd_level(ZSTD_LEVEL):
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
    units: Mapping[str, str] | None = None,
) -> None:
    """Write ``columns`` on ``topic``, one message per sample, schema ``name``.

    ``first_index`` is the index of the first sample in the whole record (e.g. the first
    validation sample), so that its log time lines up with the record's other topics in
    Foxglove. ``units`` gives the unit of fields not in :data:`SIGNAL_FIELDS` (or overrides
    it). Earlier versions also wrote ``topic + '/blocks'``; :func:`read_samples` reads the
    per-sample messages as fast, so the copy is no longer written (:meth:`McapArtifact.write_blocks`
    still exists for callers that want one).
    """
    fields = list(columns)
    dt_ns = sample_time_ns(sample_time)
    artifact.write_samples(topic, sample_model(name, fields, doc, units), columns, dt_ns, first_index)


def signals_as_read(columns: Mapping[str, np.ndarray], sample_time: float) -> dict | None:
    """What :func:`read_blocks` returns from a file :func:`write_signals` wrote from ``columns``.

    Float arrays (copies) with every non-finite value nan (the file's JSON null), and
    ``sample_time`` from the whole nanoseconds of the log times, so that ``flexid run`` can hand
    a stage's signals to the next stage without parsing the file again (the same bits:
    :func:`encode_rows` writes each float64's shortest round-trip repr). ``None`` for fewer
    than two samples, whose file the reader refuses (no sample time).
    """
    out = {}
    for key, value in columns.items():
        a = np.array(value, dtype=float)
        a[~np.isfinite(a)] = np.nan
        out[key] = a
    if not out or min(a.size for a in out.values()) < 2:
        return None
    out["sample_time"] = sample_time_ns(sample_time) / 1e9
    return out


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class McapSource:
    """An MCAP file to read and the command that recreates it (for error messages)."""

    path: Path
    command: str | None = None
    #: the name messages give the file (default ``path``; the final name of a file read from a
    #: stage's temporary folder while that stage awaits its commit)
    shown: Path | None = None

    def fail(self, what: str) -> UpstreamError:
        return UpstreamError(f"{self.shown or self.path}: {what}", self.command)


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


_RECORD = struct.Struct("<BQH")  # opcode, record length, (for a message) channel id
_U64 = struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start time, end time, uncompressed size, crc


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise McapError(f"unsupported chunk compression {compression!r}")


def _messages_of(buf: bytes, cid: int, times: list, datas: list) -> None:
    """Append log time and payload of every message of channel ``cid`` in the records ``buf``."""
    unpack, u64 = _RECORD.unpack_from, _U64.unpack_from
    pos, end = 0, len(buf)
    while pos < end:
        if end - pos < 11:
            op, length = buf[pos], _U64.unpack_from(buf, pos + 1)[0]
            ch = -1
        else:
            op, length, ch = unpack(buf, pos)
        if op == Opcode.MESSAGE and ch == cid:
            times.append(u64(buf, pos + 15)[0])
            datas.append(buf[pos + 31 : pos + 9 + length])
        pos += 9 + length
    if pos != end:
        raise McapError("a record runs past the end of its chunk")


def _indexed_messages(f, index, cid: int, records: bytes, times: list, datas: list) -> bool:
    """Messages of ``cid`` located through the chunk's message index (offsets, log times); False without one."""
    at = index.message_index_offsets.get(cid)
    if at is None:
        return False
    f.seek(at)
    head = f.read(15)
    if len(head) < 15 or head[0] != Opcode.MESSAGE_INDEX:
        return False
    channel, count = struct.unpack_from("<HI", head, 9)
    if channel != cid or count % 16:
        return False
    pairs = np.frombuffer(f.read(count), dtype="<u8").reshape(-1, 2)
    if pairs.shape[0] * 16 != count:
        return False
    offsets = pairs[:, 1].astype(np.int64)
    buf = np.frombuffer(records, dtype=np.uint8)
    if offsets.size and (offsets.min() < 0 or offsets.max() + _MESSAGE_HEADER.size > buf.size):
        raise McapError("message index points outside its chunk")
    if offsets.size and np.any(buf[offsets] != Opcode.MESSAGE):
        raise McapError("message index points at a record that is not a message")
    lengths = buf[(offsets + 1)[:, None] + np.arange(8)].copy().view("<u8").ravel().astype(np.int64)
    starts = offsets + _MESSAGE_HEADER.size
    ends = offsets + 9 + lengths
    if offsets.size and ends.max() > buf.size:
        raise McapError("a message runs past the end of its chunk")
    times.extend(pairs[:, 0].tolist())
    datas.extend([records[a:b] for a, b in zip(starts.tolist(), ends.tolist())])
    return True


def _topic_payloads(src: McapSource, topic: str) -> tuple[list[int], list[bytes]]:
    """Log times and JSON payloads of every message on ``topic``, in file order.

    Reads only the chunks that hold the topic (from the summary's chunk index), checks their
    CRC and parses their records in one pass; files without a summary go through the library.
    """
    _check_file(src)
    times: list[int] = []
    datas: list[bytes] = []
    try:
        with open(src.path, "rb") as f:
            summary = make_reader(f).get_summary()
            if summary is None or not summary.chunk_indexes:
                for _t, message in _iter(src, [topic]):
                    times.append(message.log_time)
                    datas.append(message.data)
                return times, datas
            ids = [cid for cid, ch in summary.channels.items() if ch.topic == topic]
            if not ids:
                return times, datas
            cid = ids[0]
            for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                if cid not in index.message_index_offsets:
                    continue
                f.seek(index.chunk_start_offset)
                raw = f.read(index.chunk_length)
                op, _length, _t0, _t1, size, crc = _CHUNK_HEAD.unpack_from(raw, 0)
                if op != Opcode.CHUNK:
                    raise McapError(f"no chunk at offset {index.chunk_start_offset}")
                pos = _CHUNK_HEAD.size
                (nc,) = struct.unpack_from("<I", raw, pos)
                compression = raw[pos + 4 : pos + 4 + nc].decode()
                pos += 4 + nc
                (nr,) = _U64.unpack_from(raw, pos)
                records = _decompress(compression, raw[pos + 8 : pos + 8 + nr], size)
                if len(records) != size or (crc and zlib.crc32(records) != crc):
                    raise McapError(f"chunk at offset {index.chunk_start_offset} fails its size or CRC check")
                if not _indexed_messages(f, index, cid, records, times, datas):
                    _messages_of(records, cid, times, datas)
    except UpstreamError:
        raise
    except Exception as exc:  # zstd, struct and decoding errors come from deep inside
        raise src.fail(f"corrupt MCAP file ({type(exc).__name__}: {exc})") from None
    return times, datas


def _columns(src: McapSource, topic: str, payloads: list[bytes]) -> list[dict]:
    try:
        rows = orjson.loads(b"[" + b",".join(payloads) + b"]")
    except orjson.JSONDecodeError as exc:
        raise src.fail(f"corrupt message on {topic} ({exc})") from None
    if not all(isinstance(r, dict) for r in rows):
        raise src.fail(f"corrupt message on {topic} (not a JSON object)")
    return rows


def read_samples(src: McapSource, topic: str) -> dict[str, np.ndarray]:
    """Per-sample messages of ``topic`` as arrays, in log-time order, plus ``log_time`` (ns).

    Scalar fields become 1-D float arrays (null -> nan); array fields of equal length become
    2-D arrays (one row per message), ragged ones lists.
    """
    times, payloads = _topic_payloads(src, topic)
    if not payloads:
        raise src.fail(f"no messages on topic {topic}")
    log_time = np.array(times, dtype=np.int64)
    rows = _columns(src, topic, payloads)
    if np.any(np.diff(log_time) < 0):
        order = np.argsort(log_time, kind="stable")
        rows = [rows[i] for i in order]
        log_time = log_time[order]
    out: dict = {}
    keys = list(rows[0])
    table = None
    if all(map(keys.__eq__, map(list, rows))):  # the same fields in the same order: one conversion
        try:
            # C-level iteration over every value; null (None) or an array refuses, then the slow path
            table = np.fromiter(chain.from_iterable(map(dict.values, rows)), dtype=float,
                                count=len(rows) * len(keys)).reshape(len(rows), len(keys))
        except (TypeError, ValueError):
            try:
                table = np.array(list(map(list, map(dict.values, rows))), dtype=float)
            except (TypeError, ValueError):
                table = None
    if table is not None and table.shape == (len(rows), len(keys)):
        out = {k: table[:, i].copy() for i, k in enumerate(keys)}
    else:
        for key in keys:
            values = [r.get(key) for r in rows]
            try:
                out[key] = np.array(values, dtype=float)
            except (TypeError, ValueError):
                out[key] = values
    out["log_time"] = log_time
    return out


def read_blocks(src: McapSource, topic: str) -> dict[str, np.ndarray]:
    """Concatenate the block messages of ``topic`` (e.g. ``/signals/blocks``) into arrays.

    Also returns ``sample_time`` (a float) under that key. A file without the block topic
    (flexid ≥ 0.2 writes none) is read from the per-sample topic it copied (``topic``
    without ``/blocks``); ``sample_time`` then comes from the log times.
    """
    times, payloads = _topic_payloads(src, topic)
    if not payloads and topic.endswith(BLOCK_SUFFIX):
        base = topic[: -len(BLOCK_SUFFIX)]
        samples = read_samples(src, base)
        log_time = samples.pop("log_time")
        if log_time.size < 2:
            raise src.fail(f"topic {base} has fewer than two samples: no sample time")
        steps = np.diff(log_time)
        if np.any(steps != steps[0]):
            raise src.fail(f"topic {base} has gaps (log times not evenly spaced)")
        samples["sample_time"] = int(steps[0]) / 1e9  # correctly rounded: the nearest double to the step
        return samples
    if not payloads:
        raise src.fail(f"no messages on topic {topic}")
    parts = _columns(src, topic, payloads)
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
