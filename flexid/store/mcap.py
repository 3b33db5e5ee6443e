"""MCAP artifacts through the mcap library's public API: JSON messages with JSON Schemas (docs/artifacts.md).

Every file gets the run config attached as ``config.yaml`` and a ``flexid`` metadata record (version,
config sha256, stage); ``log_time = publish_time = sample_index * sample_time_ns`` (integers, never
``t * 1e9``); every schema property has a ``title``, a ``description`` and a ``unit``. A record of
samples (:func:`write_signals`) is written twice: on ``<topic>`` every sample, :data:`SAMPLES_PER_MESSAGE`
per message (``first_index``, ``sample_time``, an array per field: what :func:`read_signals` reads, bit for
bit, as orjson writes each float64's shortest round-trip repr), and on ``<topic>/plot`` one message per
sample for every :func:`plot_step`-th sample (at most one per :data:`PLOT_STEP`, at most :data:`PLOT_MESSAGES`
messages: what Foxglove's Plot panel draws). A non-finite sample is JSON ``null``,
read back as nan. A missing, truncated or corrupt file raises :class:`~flexid.errors.UpstreamError`
naming the file and the command that recreates it.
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
#: samples per message of a record's full-rate topic
SAMPLES_PER_MESSAGE = 1000
#: the sample spacing of a record's ``/plot`` topic (s): every k-th sample, k = floor(PLOT_STEP / Ts) ≥ 1
PLOT_STEP = 4e-3
#: the most messages on a record's ``/plot`` topic: a longer record is strided further, so that
#: a 10⁶-sample recording writes 10 000 plot messages (~0.1 s) rather than 250 000 (~3 s, 75 % of
#: ``flexid ingest``'s time) -- the Plot panel draws ~10⁴ points per series either way
PLOT_MESSAGES = 10_000
PLOT_SUFFIX = "/plot"
#: chunk compression: lz4 writes the paper run's signals 2.4 × faster than zstd (the library's level 3)
#: for a 1.7 × larger file (6.7 MB instead of 3.9 MB); Foxglove and every MCAP reader read both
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
_NULLABLE = " (null: not finite, e.g. a diverging loop)"


def sample_time_ns(sample_time: float) -> int:
    """Sample time in integer nanoseconds; refuses steps that are not whole nanoseconds."""
    ns = round(sample_time * 1e9)
    if ns <= 0 or abs(ns - sample_time * 1e9) > 1e-6 * max(1.0, ns):
        raise ValueError(f"sample time {sample_time!r} s is not a whole number of nanoseconds")
    return int(ns)


def _title_unit(field: str, units: Mapping[str, str] | None) -> tuple[str, str]:
    title, unit = SIGNAL_FIELDS.get(field, (field.replace("_", " "), ""))
    return title, (units or {}).get(field, unit)


def sample_model(name: str, fields: Sequence[str], doc: str = "", units: Mapping[str, str] | None = None) -> type[BaseModel]:
    """A pydantic model with one number-or-null field per signal (for :meth:`McapArtifact.write_messages`),
    each with a ``title`` and a ``unit`` (``units[field]``, else :data:`SIGNAL_FIELDS`, else none)."""
    spec = {}
    for f in fields:
        title, unit = _title_unit(f, units)
        spec[f] = (Optional[float], Field(..., title=title, description=f"{title}, {unit}" if unit else title,
                                          json_schema_extra={"unit": unit} if unit else None))
    model = create_model(name, **spec)
    model.__doc__ = doc or f"one sample of {', '.join(fields)}"
    return model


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


def _signal_schema(name: str, fields: Sequence[str], doc: str, units: Mapping[str, str] | None, block: bool) -> dict:
    """The JSON Schema of a record's messages: arrays of ``block`` samples, or one sample."""
    props: dict = {}
    if block:
        props["first_index"] = {"type": "integer", "minimum": 0, "unit": "1 (sample index)", "title": "first sample",
                                "description": "index of the message's first sample in the record"}
        props["sample_time"] = {"type": "number", "exclusiveMinimum": 0, "unit": "s", "title": "sample time",
                                "description": "time between two samples, s"}
    for f in fields:
        title, unit = _title_unit(f, units)
        value = {"type": ["number", "null"]}
        prop = {"type": "array", "items": value} if block else dict(value)
        prop.update(title=title, unit=unit or "1", description=(f"{title}, {unit}" if unit else title) + _NULLABLE)
        props[f] = prop
    # the plot schema's text is 0.3's: files of records under the PLOT_MESSAGES bound stay byte-identical
    what = f"{SAMPLES_PER_MESSAGE} consecutive samples" if block else "one sample, at most one per 4 ms"
    return {"title": name, "description": f"{doc or ', '.join(fields)} ({what})", "type": "object",
            "properties": props, "required": list(props), "additionalProperties": False}


def _finite_list(a) -> list:
    """``a`` as a list of floats, None (JSON null) where not finite."""
    a = np.asarray(a, dtype=float)
    if np.isfinite(a).all():
        return a.tolist()
    return [x if np.isfinite(x) else None for x in a.tolist()]


def plot_step(samples: int, sample_time: float) -> int:
    """k of a record's plot topic: every k-th sample, k = max(⌊PLOT_STEP / Ts⌋, ⌈samples / PLOT_MESSAGES⌉, 1)."""
    return max(1, int(PLOT_STEP / sample_time + 1e-9), -(-samples // PLOT_MESSAGES))


def _block_bytes(first_index: int, sample_time: float, fields: Sequence[str], arrays: Sequence[np.ndarray], s: int) -> bytes:
    """One block message: orjson writes the float64 slices directly (non-finite → null, as for floats)."""
    return orjson.dumps({"first_index": first_index + s, "sample_time": sample_time,
                         **{f: a[s : s + SAMPLES_PER_MESSAGE] for f, a in zip(fields, arrays)}},
                        option=orjson.OPT_SERIALIZE_NUMPY)


class McapArtifact:
    """An MCAP file written to ``stream`` through :class:`mcap.writer.Writer` (call :meth:`finish` on
    success), with the writing ``stage`` and ``config_sha256`` in its metadata and ``config_text`` attached."""

    def __init__(self, stream: IO[bytes], *, stage: str, config_text: str, config_sha256: str):
        self._writer = Writer(stream, compression=COMPRESSION, chunk_size=4 * 1024 * 1024)
        self._writer.start(profile="", library=f"flexid {__version__}")
        self._schemas: dict[str, tuple[int, bytes]] = {}
        self._channels: dict[str, int] = {}
        self._writer.add_metadata("flexid", {"version": __version__, "config_sha256": config_sha256, "stage": stage})
        self._writer.add_attachment(0, 0, "config.yaml", "application/yaml", config_text.encode("utf-8"))

    def channel(self, topic: str, name: str, schema: dict) -> int:
        """Register ``topic`` with the JSON Schema ``schema`` named ``name`` (idempotent); a second schema
        under a name already registered with other content is refused (one schema per message type)."""
        if topic not in self._channels:
            data = orjson.dumps(schema, option=orjson.OPT_SORT_KEYS)
            if name not in self._schemas:
                self._schemas[name] = (self._writer.register_schema(name, "jsonschema", data), data)
            elif self._schemas[name][1] != data:
                raise ValueError(f"schema {name!r} is already registered with other fields; "
                                 f"name the message type of {topic} differently")
            self._channels[topic] = self._writer.register_channel(topic, "json", self._schemas[name][0])
        return self._channels[topic]

    def _add(self, cid: int, times: Iterable[int], datas: Iterable[bytes]) -> None:
        for t, data in zip(times, datas):
            self._writer.add_message(cid, int(t), data, int(t))

    def write_messages(self, topic: str, model: type[BaseModel], messages: Iterable[tuple[int, dict]],
                       units: Mapping[str, str] | None = None) -> None:
        """Messages ``(log_time_ns, payload)`` whose payloads validate against ``model``; ``units`` (field ->
        unit) are recorded in the schema."""
        cid = self.channel(topic, model.__name__, _model_schema(model, units))
        for t, payload in messages:
            self._writer.add_message(cid, int(t), orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY), int(t))

    def finish(self) -> None:
        self._writer.finish()


def write_signals(artifact: McapArtifact, topic: str, name: str, columns: Mapping[str, np.ndarray], sample_time: float,
                  doc: str = "", first_index: int = 0, units: Mapping[str, str] | None = None) -> None:
    """Write the record ``columns`` on ``topic`` (blocks of samples, schema ``name``) and ``topic/plot`` (every
    :func:`plot_step`-th sample, schema ``name + "Sample"``).

    ``first_index`` is the index of the first sample in the whole record (e.g. the first validation
    sample), so that its log times line up with the record's other topics; ``units`` gives the unit of
    fields not in :data:`SIGNAL_FIELDS` (or overrides it).
    """
    fields = list(columns)
    arrays = [np.ascontiguousarray(columns[f], dtype=float) for f in fields]  # no copy of a float64 column
    n = len(arrays[0]) if arrays else 0
    if any(len(a) != n for a in arrays):
        raise ValueError("columns differ in length")
    dt_ns = sample_time_ns(sample_time)
    cid = artifact.channel(topic, name, _signal_schema(name, fields, doc, units, block=True))
    starts = range(0, n, SAMPLES_PER_MESSAGE)
    artifact._add(cid, ((first_index + s) * dt_ns for s in starts),
                  (_block_bytes(first_index, dt_ns / 1e9, fields, arrays, s) for s in starts))
    step = plot_step(n, sample_time)
    picked = [_finite_list(a[::step]) for a in arrays]
    cid = artifact.channel(topic + PLOT_SUFFIX, name + "Sample", _signal_schema(name, fields, doc, units, block=False))
    artifact._add(cid, ((first_index + k) * dt_ns for k in range(0, n, step)),
                  (orjson.dumps(dict(zip(fields, row))) for row in zip(*picked)))


def signals_as_read(columns: Mapping[str, np.ndarray], sample_time: float) -> dict | None:
    """What :func:`read_signals` returns from a file :func:`write_signals` wrote from ``columns`` (copies,
    non-finite values nan, ``sample_time`` from whole nanoseconds): ``flexid run`` hands them to the next
    stage without parsing the file again. ``None`` for fewer than two samples (the reader refuses those)."""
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
        if f.read(len(MAGIC)) != MAGIC:
            raise src.fail("not an MCAP file (bad magic bytes)")
        f.seek(max(0, size - len(MAGIC)))
        if size < 2 * len(MAGIC) or f.read(len(MAGIC)) != MAGIC:
            raise src.fail("truncated MCAP file (no end magic; the writer was interrupted or the file was cut)")


def _read(src: McapSource, read):
    """``read(reader)`` of the file of ``src``, once its magic bytes are checked; any error of mcap's is "corrupt"."""
    _check_file(src)
    try:
        with open(src.path, "rb") as f:
            return read(make_reader(f))
    except Exception as exc:  # McapError, lz4/zstd and struct errors come from deep inside mcap
        raise src.fail(f"corrupt MCAP file ({type(exc).__name__}: {exc})") from None


def _payloads(src: McapSource, topic: str) -> tuple[list[int], list[dict]]:
    """Log times and decoded JSON objects of the messages on ``topic``, in log-time order."""
    pairs = _read(src, lambda r: [(m.log_time, m.data) for _, _, m in r.iter_messages(topics=[topic], log_time_order=False)])
    if not pairs:
        raise src.fail(f"no messages on topic {topic}")
    try:
        rows = orjson.loads(b"[" + b",".join(d for _t, d in pairs) + b"]")
    except orjson.JSONDecodeError as exc:
        raise src.fail(f"corrupt message on {topic} ({exc})") from None
    if not all(isinstance(r, dict) for r in rows):
        raise src.fail(f"corrupt message on {topic} (not a JSON object)")
    order = sorted(range(len(rows)), key=lambda i: pairs[i][0])  # stable: file order among equal log times
    return [pairs[i][0] for i in order], [rows[i] for i in order]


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
    times, rows = _payloads(src, topic)
    out = {key: _as_array([r.get(key) for r in rows]) for key in rows[0]}
    out["log_time"] = np.array(times, dtype=np.int64)
    return out


def read_signals(src: McapSource, topic: str) -> dict:
    """The record :func:`write_signals` wrote on ``topic``: ``{field: 1-D array}`` plus ``sample_time`` (s).

    Every sample, bit for bit (null -> nan). Messages that skip or repeat samples are refused.
    """
    _times, rows = _payloads(src, topic)
    if "first_index" not in rows[0]:
        raise src.fail(f"topic {topic} does not hold blocks of samples (written by flexid < 0.3?)")
    try:
        fields = [k for k in rows[0] if k not in ("first_index", "sample_time")]
        out: dict = {f: np.array([x for r in rows for x in r[f]], dtype=float) for f in fields}
        firsts = np.array([r["first_index"] for r in rows], dtype=np.int64)
        lengths = np.array([len(r[fields[0]]) for r in rows], dtype=np.int64)
        sample_time = float(rows[0]["sample_time"])
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise src.fail(f"corrupt message on {topic} ({type(exc).__name__}: {exc})") from None
    if np.any(firsts[1:] != firsts[:-1] + lengths[:-1]) or any(a.size != out[fields[0]].size for a in out.values()):
        raise src.fail(f"topic {topic} has gaps (messages do not hold consecutive samples)")
    if out[fields[0]].size < 2:
        raise src.fail(f"topic {topic} has fewer than two samples: no sample time")
    out["sample_time"] = sample_time
    return out


def read_attachment(src: McapSource, name: str) -> bytes:
    found = _read(src, lambda r: [a.data for a in r.iter_attachments() if a.name == name])
    if not found:
        raise src.fail(f"no attachment named {name}")
    return found[0]


def read_metadata(src: McapSource, name: str = "flexid") -> dict[str, str]:
    found = _read(src, lambda r: [dict(m.metadata) for m in r.iter_metadata() if m.name == name])
    if not found:
        raise src.fail(f"no metadata record named {name}")
    return found[0]
