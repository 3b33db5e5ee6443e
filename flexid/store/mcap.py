"""MCAP artifacts through the mcap library's public API (docs/artifacts.md).

Every file gets the run config attached as ``config.yaml`` and a ``flexid`` metadata record (version,
config sha256, stage); ``log_time = publish_time = sample_index * sample_time_ns`` (integers, never
``t * 1e9``); every field has a title and a unit. A record of samples (:func:`write_signals`) is written
twice: on ``<topic>`` every sample, :data:`SAMPLES_PER_MESSAGE` per ROS 2 message (``ros2msg`` schema, CDR:
``first_index``, ``sample_time``, a ``float64[]`` per field; what :func:`read_signals` reads, bit for bit), and
on ``<topic>/plot`` one JSON message per :func:`plot_step`-th sample (what Foxglove's Plot panel draws). A
non-finite sample is NaN on ``<topic>``, JSON ``null`` on the plot topic; both read back as nan. A missing,
truncated or corrupt file raises :class:`~flexid.errors.UpstreamError` naming the file and the command that recreates it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import IO, Iterable, Mapping, Optional, Sequence

import numpy as np
import orjson
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel, Field, create_model

from flexid import __version__
from flexid.errors import UpstreamError

MAGIC = b"\x89MCAP0\r\n"
#: the 4-byte header of a CDR message: the RTPS encapsulation kind CDR_LE (0x0001: plain CDR, little-endian), no options
CDR_LE = b"\x00\x01\x00\x00"
#: samples per message of a record's full-rate topic
SAMPLES_PER_MESSAGE = 1000
#: the sample spacing of a record's ``/plot`` topic (s): every k-th sample, k = floor(PLOT_STEP / Ts) ≥ 1
PLOT_STEP = 4e-3
#: the most messages on a record's ``/plot`` topic: a longer record is strided further (a 10⁶-sample recording:
#: 10 000 messages, ~0.1 s, not 250 000, ~3 s); the Plot panel draws ~10⁴ points per series either way
PLOT_MESSAGES = 10_000
#: chunk compression by default: lz4 wrote the paper run's JSON signals 2.4 × faster than zstd (level 3), a 10⁶-sample
#: record's CDR blocks (33 → 22 MB) in 0.13 s, zstd in 0.23 s (17 MB); Foxglove and every MCAP reader read both
COMPRESSION = CompressionType.LZ4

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


def _title_unit(field: str, units: Mapping[str, str] | None,
                known: Mapping[str, tuple[str, str]] = SIGNAL_FIELDS) -> tuple[str, str]:
    title, unit = known.get(field, (field.replace("_", " "), ""))
    return title, (units or {}).get(field, unit)


def sample_model(name: str, fields: Sequence[str], doc: str = "", units: Mapping[str, str] | None = None) -> type[BaseModel]:
    """A pydantic model with one number-or-null field per signal (for :meth:`McapArtifact.write_messages`),
    each with a ``title`` and a ``unit`` (``units[field]``, else :data:`SIGNAL_FIELDS`, else none)."""
    titles = {f: _title_unit(f, units) for f in fields}
    spec = {f: (Optional[float], Field(..., title=title, description=f"{title}, {unit}" if unit else title,
                                       json_schema_extra={"unit": unit} if unit else None))
            for f, (title, unit) in titles.items()}
    return create_model(name, __doc__=doc or f"one sample of {', '.join(fields)}", **spec)


def _model_schema(model: type[BaseModel], units: Mapping[str, str] | None = None) -> dict:
    """``model``'s JSON Schema; ``units[field]`` is added to that property as ``unit`` (and its description)."""
    schema = model.model_json_schema()
    schema.setdefault("additionalProperties", False)  # a validator then catches an undeclared field
    for field, unit in (units or {}).items():
        prop = schema.get("properties", {}).get(field)
        if prop is None:
            raise ValueError(f"units: {model.__name__} has no field {field!r}")
        prop["unit"] = unit
        prop.setdefault("description", f"{prop.get('title', field)}, {unit}")
    return schema


def _signal_schema(name: str, titles: Mapping[str, tuple[str, str]], doc: str) -> dict:
    """The JSON Schema of a record's plot messages: one sample, each field of ``titles`` (title, unit) a number or null."""
    props = {f: {"type": ["number", "null"], "title": title, "unit": unit or "1",
                 "description": (f"{title}, {unit}" if unit else title) + " (null: not finite, e.g. a diverging loop)"}
             for f, (title, unit) in titles.items()}
    # the plot schema's text is 0.3's: files of records under the PLOT_MESSAGES bound keep their plot topic
    return {"title": name, "description": f"{doc or ', '.join(titles)} (one sample, at most one per 4 ms)",
            "type": "object", "properties": props, "required": list(props), "additionalProperties": False}


def _block_schema(titles: Mapping[str, tuple[str, str]], doc: str) -> bytes:
    """The ``ros2msg`` definition of a record's messages: a ``float64[]`` per field, ``# title [unit]`` beside it."""
    lines = [f"# {doc or ', '.join(titles)} ({SAMPLES_PER_MESSAGE} consecutive samples; NaN: not finite)",
             "uint64 first_index  # index of the message's first sample in the record [1 (sample index)]",
             "float64 sample_time  # time between two samples [s]"]
    lines += [f"float64[] {f}  # {title} [{unit or '1'}]" for f, (title, unit) in titles.items()]
    return "\n".join(lines).encode() + b"\n"


def finite_list(a: np.ndarray) -> list:
    """The float array ``a`` as a list of floats, None (JSON null) where not finite."""
    return a.tolist() if np.isfinite(a).all() else [x if np.isfinite(x) else None for x in a.tolist()]


def plot_step(samples: int, sample_time: float) -> int:
    """k of a record's plot topic: every k-th sample, k = max(⌊PLOT_STEP / Ts⌋, ⌈samples / PLOT_MESSAGES⌉, 1)."""
    return max(1, int(PLOT_STEP / sample_time + 1e-9), -(-samples // PLOT_MESSAGES))


def _block_bytes(first_index: int, sample_time: float, arrays: Sequence[np.ndarray], s: int) -> bytes:
    """One CDR message (little-endian, offsets aligned from after the 4-byte header): ``first_index`` uint64,
    ``sample_time`` float64, then per field a uint32 length, 4 bytes of padding and the float64 values."""
    words = np.zeros((len(arrays), 1 + len(arrays[0][s : s + SAMPLES_PER_MESSAGE])), dtype="<f8")
    words[:, 1:] = [a[s : s + SAMPLES_PER_MESSAGE] for a in arrays]
    words.view("<u8")[:, 0] = words.shape[1] - 1  # the length in the low 4 bytes, zero padding in the high 4
    return CDR_LE + np.array([first_index + s], "<u8").tobytes() + np.array([sample_time], "<f8").tobytes() + words.tobytes()


class McapArtifact:
    """An MCAP file written to ``stream`` through :class:`mcap.writer.Writer` (call :meth:`finish` on success) in chunks
    of ``compression``, with the writing ``stage`` and ``config_sha256`` in its metadata and ``config_text`` attached."""

    def __init__(self, stream: IO[bytes], *, stage: str, config_text: str, config_sha256: str, compression=COMPRESSION):
        self._writer = Writer(stream, compression=compression, chunk_size=4 * 1024 * 1024)
        self._writer.start(profile="", library=f"flexid {__version__}")
        self._schemas: dict[str, tuple[int, bytes]] = {}  # name -> (id, data)
        self._channels: dict[str, int] = {}
        self._writer.add_metadata("flexid", {"version": __version__, "config_sha256": config_sha256, "stage": stage})
        self._writer.add_attachment(0, 0, "config.yaml", "application/yaml", config_text.encode("utf-8"))

    def channel(self, topic: str, name: str, schema: dict | bytes) -> int:
        """Register ``topic`` with the JSON Schema (dict: JSON messages) or ``ros2msg`` definition (bytes: CDR) ``schema``
        named ``name`` (idempotent); another schema under a name already registered is refused (one per message type)."""
        if topic not in self._channels:
            ros2 = isinstance(schema, bytes)
            data = schema if ros2 else orjson.dumps(schema, option=orjson.OPT_SORT_KEYS)
            if name not in self._schemas:
                self._schemas[name] = (self._writer.register_schema(name, "ros2msg" if ros2 else "jsonschema", data), data)
            elif self._schemas[name][1] != data:
                raise ValueError(f"schema {name!r} is already registered with other fields; "
                                 f"name the message type of {topic} differently")
            self._channels[topic] = self._writer.register_channel(topic, "cdr" if ros2 else "json", self._schemas[name][0])
        return self._channels[topic]

    def _add(self, cid: int, messages: Iterable[tuple[int, bytes]]) -> None:
        for t, data in messages:
            self._writer.add_message(cid, int(t), data, int(t))

    def write_messages(self, topic: str, model: type[BaseModel], messages: Iterable[tuple[int, dict]],
                       units: Mapping[str, str] | None = None) -> None:
        """Messages ``(log_time_ns, payload)`` that validate against ``model``; ``units`` (field -> unit) go in its schema."""
        cid = self.channel(topic, model.__name__, _model_schema(model, units))
        self._add(cid, ((t, orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)) for t, payload in messages))

    def finish(self) -> None:
        self._writer.finish()


def write_signals(artifact: McapArtifact, topic: str, name: str, columns: Mapping[str, np.ndarray], sample_time: float,
                  doc: str = "", first_index: int = 0, units: Mapping[str, str] | None = None,
                  known: Mapping[str, tuple[str, str]] = SIGNAL_FIELDS) -> None:
    """Write the record ``columns`` on ``topic`` (blocks of samples, schema ``flexid/msg/<name>``) and ``topic/plot``
    (every :func:`plot_step`-th sample, schema ``name + "Sample"``). ``first_index``: the index of the first sample in
    the whole record (e.g. the first validation sample: its log times line up with the record's other topics);
    ``units``: the unit of fields not in :data:`SIGNAL_FIELDS` (or overriding it); ``known``: the title and unit by
    field name in place of :data:`SIGNAL_FIELDS` (a recording's channels: their configured name and unit only)."""
    fields = list(columns)
    arrays = [np.ascontiguousarray(columns[f], dtype=float) for f in fields]  # no copy of a float64 column
    n = len(arrays[0]) if arrays else 0
    if any(len(a) != n for a in arrays):
        raise ValueError("columns differ in length")
    dt_ns = sample_time_ns(sample_time)
    titles = {f: _title_unit(f, units, known) for f in fields}
    cid = artifact.channel(topic, f"flexid/msg/{name}", _block_schema(titles, doc))
    starts = range(0, n, SAMPLES_PER_MESSAGE)
    finite = [a if np.isfinite(a).all() else np.where(np.isfinite(a), a, np.nan) for a in arrays]  # inf -> NaN
    artifact._add(cid, (((first_index + s) * dt_ns, _block_bytes(first_index, dt_ns / 1e9, finite, s)) for s in starts))
    step = plot_step(n, sample_time)
    picked = [finite_list(a[::step]) for a in arrays]
    cid = artifact.channel(topic + "/plot", name + "Sample", _signal_schema(name, titles, doc))
    artifact._add(cid, (((first_index + k) * dt_ns, orjson.dumps(dict(zip(fields, row))))
                        for k, row in zip(range(0, n, step), zip(*picked))))


@dataclass(frozen=True)
class McapSource:
    """An artifact file to read (MCAP or JSON) and the command that recreates it (for error messages)."""

    path: Path
    command: str | None = None
    #: the name messages give the file (default ``path``; a stage's final name while it reads its temporary folder)
    shown: Path | None = None

    def fail(self, what: str) -> UpstreamError:
        return UpstreamError(f"{self.shown or self.path}: {what}", self.command)


def _read(src: McapSource, read):
    """``read(reader)`` of the file of ``src``, once its magic bytes are checked; any error of mcap's is "corrupt"."""
    if not src.path.is_file():
        raise src.fail("missing")
    size = src.path.stat().st_size
    with open(src.path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise src.fail("not an MCAP file (bad magic bytes)")
        f.seek(max(0, size - len(MAGIC)))
        if size < 2 * len(MAGIC) or f.read(len(MAGIC)) != MAGIC:
            raise src.fail("truncated MCAP file (no end magic; the writer was interrupted or the file was cut)")
        f.seek(0)
        try:
            return read(make_reader(f, validate_crcs=True))  # binary blocks: a damaged chunk fails its CRC
        except Exception as exc:  # McapError, lz4/zstd and struct errors come from deep inside mcap
            raise src.fail(f"corrupt MCAP file ({type(exc).__name__}: {exc})") from None


def _messages(src: McapSource, topic: str) -> list[tuple]:
    """``(schema, channel, log_time, data)`` of the messages on ``topic``, in log-time order (stable: file order)."""
    found = _read(src, lambda r: [(s, c, m.log_time, m.data) for s, c, m in r.iter_messages(topics=[topic], log_time_order=False)])
    if not found:
        raise src.fail(f"no messages on topic {topic}")
    return sorted(found, key=lambda m: m[2])


def _as_array(values: list):
    try:
        return np.array(values, dtype=float)  # null -> nan; equal-length lists -> 2-D
    except (TypeError, ValueError):
        return values


def read_samples(src: McapSource, topic: str) -> dict:
    """The messages of ``topic`` as columns, in log-time order, plus ``log_time`` (ns).

    Scalar fields become 1-D float arrays (null -> nan); array fields of equal length become
    2-D arrays (one row per message), ragged ones lists.
    """
    found = _messages(src, topic)
    try:
        rows = orjson.loads(b"[" + b",".join(m[3] for m in found) + b"]")
    except orjson.JSONDecodeError as exc:
        raise src.fail(f"corrupt message on {topic} ({exc})") from None
    if not all(isinstance(r, dict) for r in rows):
        raise src.fail(f"corrupt message on {topic} (not a JSON object)")
    out = {key: _as_array([r.get(key) for r in rows]) for key in rows[0]}
    out["log_time"] = np.array([m[2] for m in found], dtype=np.int64)
    return out


def _cdr_block(data: bytes, fields: Sequence[str]) -> tuple[int, float, list[np.ndarray]]:
    """``first_index``, ``sample_time`` and the arrays of one message :func:`_block_bytes` wrote."""
    if data[:4] != CDR_LE:
        raise ValueError(f"CDR header {data[:4].hex()}, not {CDR_LE.hex()} (plain CDR, little-endian)")
    pos, arrays = 20, []  # after the header, first_index and sample_time
    for _f in fields:  # each length at a multiple of 8 from the header's end: its values 8 bytes further
        arrays.append(np.frombuffer(data, "<f8", int(np.frombuffer(data, "<u4", 1, pos)[0]), pos + 8))
        pos += 8 + arrays[-1].nbytes
    if pos != len(data):
        raise ValueError(f"{len(data) - pos} bytes after the last field")
    return int(np.frombuffer(data, "<u8", 1, 4)[0]), float(np.frombuffer(data, "<f8", 1, 12)[0]), arrays


def read_signals(src: McapSource, topic: str) -> dict:
    """The record :func:`write_signals` wrote on ``topic``: ``{field: 1-D array}`` plus ``sample_time`` (s); every
    sample, bit for bit (not finite -> nan). Messages that skip or repeat samples are refused."""
    found = _messages(src, topic)
    if found[0][0] is None or found[0][0].encoding != "ros2msg" or found[0][1].message_encoding != "cdr":
        raise src.fail(f"topic {topic} does not hold CDR blocks of samples (an artifact format before 4)")
    fields = [line.split()[1] for line in found[0][0].data.decode().splitlines() if line.startswith("float64[] ")]
    try:
        blocks = [_cdr_block(m[3], fields) for m in found]
    except ValueError as exc:
        raise src.fail(f"corrupt message on {topic} ({exc})") from None
    firsts, lengths = (np.array([b[0] for b in blocks]), np.array([len(b[2][0]) if fields else 0 for b in blocks]))
    out: dict = {f: np.concatenate([b[2][k] for b in blocks], dtype=float) for k, f in enumerate(fields)}
    if not fields or np.any(firsts[1:] != firsts[:-1] + lengths[:-1]) or any(a.size != out[fields[0]].size for a in out.values()):
        raise src.fail(f"topic {topic} has gaps (messages do not hold consecutive samples)")
    if out[fields[0]].size < 2:
        raise src.fail(f"topic {topic} has fewer than two samples: no sample time")
    out["sample_time"] = blocks[0][1]
    return out

