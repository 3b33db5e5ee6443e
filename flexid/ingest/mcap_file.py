"""MCAP recordings: JSON messages (any schema) and ROS 2 messages in CDR (``mcap-ros2-support``).

A channel is a ``topic`` and a ``field`` path into each message (``effort[0]``,
``pose.position.x``, ``data``); every message on the topic gives one sample. The time of a
sample is the message's log time (default), its publish time or its ``header.stamp`` (``timestamps:
header``), each in s after the first message of the topics read (``time_origin`` in summary.json, ns); or a
field named by ``time``, in s as recorded (× ``time_scale``), as a text file's time column.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from flexid.errors import DataError
from flexid.ingest import RawRecording, field_path
from flexid.store.mcap import MAGIC


def _get(message: Any, parts: list) -> Any:
    node = message
    for p in parts:
        if isinstance(p, int) or isinstance(node, dict):
            node = node[p]
        else:
            node = getattr(node, p)
    return node


def _fields_of(message: Any) -> list[str]:
    if isinstance(message, dict):
        return list(message)
    slots = getattr(message, "__slots__", None) or list(getattr(message, "__dict__", {}))
    return [s for s in slots if not s.startswith("_")]


def _where_missing(message: Any, parts: list) -> str:
    """What a field path that is not in ``message`` finds: the fields of the deepest node it reaches ("the message
    has: ..." or "'tip pos' has: x, z")."""
    node, reached = message, []
    for p in parts:
        try:
            node = _get(node, [p])
        except (KeyError, IndexError, AttributeError, TypeError):
            break
        reached.append(p)
    if not reached:
        return f"the message has: {', '.join(_fields_of(message))}"
    name = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in reached).lstrip(".")
    fields = _fields_of(node)
    return f"{name!r} has: {', '.join(fields)}" if fields else f"{name!r} is {type(node).__name__}, not a message"


def _decoders() -> list:
    from mcap.decoder import DecoderFactory

    class Json(DecoderFactory):
        """The decoder factory for JSON channels (with ``mcap_ros2``'s for CDR)."""

        def decoder_for(self, message_encoding, schema):
            if message_encoding == "json":
                import orjson

                def decode(data: bytes):
                    try:
                        return orjson.loads(data)
                    except orjson.JSONDecodeError as exc:  # named with its topic and message by the reader
                        return NotJson(str(exc))

                return decode
            return None

    factories = [Json()]
    try:
        from mcap_ros2.decoder import DecoderFactory as Ros2
    except ImportError:  # JSON recordings still read
        return factories
    return factories + [Ros2()]


class NotJson(str):
    """What the JSON decoder gives for a message that is not JSON: the parser's message."""


def _stamp(message: Any) -> int:
    stamp = _get(message, ["header", "stamp"])
    sec = _get(stamp, ["sec"])
    for name in ("nanosec", "nsec"):
        try:
            return int(sec) * 1_000_000_000 + int(_get(stamp, [name]))
        except (KeyError, AttributeError):
            continue
    raise KeyError("nanosec")


def _read_topics(path: Path, rec, topics: dict[str, list[tuple[str, list]]]):
    """Per topic: (times in ns or s, {channel: values}); values are floats, NaN where not numeric."""
    from mcap.exceptions import DecoderNotFoundError, McapError
    from mcap.reader import make_reader

    values: dict[str, dict[str, list]] = {t: {n: [] for n, _ in chans} for t, chans in topics.items()}
    stamps: dict[str, list] = {t: [] for t in topics}
    time_parts = field_path(str(rec.time)) if rec.time is not None else None
    seen_topics: dict[str, str] = {}
    try:
        with open(path, "rb") as f:
            factories = _decoders()
            reader = make_reader(f, decoder_factories=factories)
            summary = reader.get_summary()
            if summary is not None:
                seen_topics = {c.topic: c.message_encoding for c in summary.channels.values()}
                missing = [t for t in topics if t not in seen_topics]
                if missing:
                    raise DataError(f"{path}: no topic {missing[0]!r} (the file has: {', '.join(sorted(seen_topics)) or 'none'})")
                _check_decodable(path, summary, topics, factories)
            for _schema, channel, message, decoded in reader.iter_decoded_messages(topics=list(topics), log_time_order=True):
                t = channel.topic
                k = len(stamps[t])
                if isinstance(decoded, NotJson):
                    nan = re.search(rb"(?<![\w\"])-?(NaN|Infinity)\b", message.data)  # Python's json.dumps of nan, inf
                    hint = (f"; {nan.group(1).decode()} is how Python's json.dumps writes a non-finite float, which JSON "
                            f"does not have: write null, which ingest reads as a gap (gaps)") if nan else ""
                    raise DataError(f"{path}: topic {t!r}, message {k}: not JSON ({decoded}){hint}")
                stamps[t].append(_time_of(path, rec, t, k, message, decoded, time_parts))
                for name, parts in topics[t]:
                    values[t][name].append(_value(path, t, rec.channels[name].field, k, decoded, parts))
    except DataError:
        raise
    except DecoderNotFoundError as exc:  # a file without a summary: found at its first such message
        raise DataError(f"{path}: cannot decode the messages ({exc}); {READABLE}") from None
    except (McapError, ValueError, OSError, EOFError) as exc:
        raise _unreadable(path, exc) from None
    except Exception as exc:  # a decoder's own error class (mcap_ros2's McapROS2DecodeError, a missing decoder)
        if type(exc).__module__.startswith(("mcap", "mcap_ros2")):
            raise DataError(f"{path}: cannot decode the messages ({type(exc).__name__}: {exc})") from None
        raise
    return stamps, values, seen_topics


#: what the decoders read, for the message naming a topic they cannot
READABLE = ("flexid reads JSON messages and ROS 2 messages in CDR (ros2msg schemas, with mcap-ros2-support "
            "installed: pip install mcap-ros2-support); convert the topic to one of them, e.g. JSON")


def _check_decodable(path: Path, summary, topics, factories) -> None:
    """Every channel of the ``topics`` read must be in an encoding one of the decoder ``factories`` takes (as the
    reader asks them); else an error naming the topic, its encoding and its schema (a protobuf or CBOR recording
    was "not a readable MCAP file")."""
    for c in summary.channels.values():
        schema = summary.schemas.get(c.schema_id)
        if c.topic in topics and not any(fac.decoder_for(c.message_encoding, schema) for fac in factories):
            kind = f", schema {schema.name!r} ({schema.encoding})" if schema is not None else ""
            raise DataError(f"{path}: topic {c.topic!r} holds messages in {c.message_encoding or 'no'} encoding{kind}, "
                            f"which flexid cannot decode; {READABLE}")


def _unreadable(path: Path, exc: Exception) -> DataError:
    """The reader's error ``exc`` as the file's fault: an MCAP file that starts with the magic but does not end with
    it is cut short (the reader then reports a nonsense record length from the bytes it takes for the footer)."""
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        f.seek(max(0, path.stat().st_size - len(MAGIC)))
        tail = f.read()
    if head == MAGIC and tail != MAGIC:
        return DataError(f"{path}: the MCAP file is cut short: it does not end with MCAP's footer (its recorder was "
                         f"killed, or is still writing it); `mcap recover {path.name} -o recovered.mcap` (the mcap CLI) "
                         f"writes the messages it holds to a file that reads")
    return DataError(f"{path}: not a readable MCAP file ({type(exc).__name__}: {exc})")


def _time_of(path, rec, topic, k, message, decoded, time_parts):
    if time_parts is not None:
        try:
            v = _get(decoded, time_parts)
            if isinstance(v, bool):  # float(True) is 1.0: a JSON true is no time, as it is no channel value
                raise TypeError
            return float(v)
        except (KeyError, IndexError, AttributeError, TypeError, ValueError):
            raise DataError(f"{path}: topic {topic!r}, message {k}: no numeric time field {rec.time!r} "
                            f"(the message has: {', '.join(_fields_of(decoded))})") from None
    if rec.timestamps == "header":
        try:
            return _stamp(decoded)
        except (KeyError, IndexError, AttributeError, TypeError, ValueError):
            raise DataError(f"{path}: topic {topic!r}, message {k}: no header.stamp (sec, nanosec) "
                            f"(the message has: {', '.join(_fields_of(decoded))}); use timestamps: log_time") from None
    return message.log_time if rec.timestamps == "log_time" else message.publish_time


def _value(path, topic, spec, k, decoded, parts) -> float:
    try:
        v = _get(decoded, parts)
    except (KeyError, AttributeError, TypeError):
        raise DataError(f"{path}: topic {topic!r}, field {spec!r}: no such field in message {k} "
                        f"({_where_missing(decoded, parts)})") from None
    except IndexError:
        raise DataError(f"{path}: topic {topic!r}, field {spec!r}: index out of range in message {k}") from None
    if v is None:  # JSON null: a gap
        return float("nan")
    if isinstance(v, bool) or not isinstance(v, (int, float, np.number)):
        shown = ("true" if v else "false") if isinstance(v, bool) else str(v)[:40]  # a JSON true, not Python's True
        raise DataError(f"{path}: topic {topic!r}, field {spec!r}, message {k}: {shown!r} is not a number")
    return float(v)


def read_mcap(path: Path, rec) -> RawRecording:
    topics: dict[str, list[tuple[str, list]]] = {}
    for name, ch in rec.channels.items():
        try:
            parts = field_path(ch.field)
        except ValueError as exc:
            raise DataError(f"{path}: channel '{name}': field {exc}") from None
        topics.setdefault(ch.topic, []).append((name, parts))
    stamps, values, encodings = _read_topics(path, rec, topics)
    for t in topics:
        if not stamps[t]:
            raise DataError(f"{path}: topic {t!r} has no messages")
    seconds = rec.time is not None  # a time field: as recorded; the ns of a log, publish or header time: from the first
    origin = 0 if seconds else min(s[0] for s in stamps.values())
    times = {t: np.asarray(s, dtype=np.float64) * rec.time_scale if seconds
             else (np.asarray(s, dtype=np.int64) - int(origin)) / 1e9 for t, s in stamps.items()}
    channels = {name: np.asarray(values[t][name], dtype=np.float64) for t, chans in topics.items() for name, _ in chans}
    topic_of = {name: ch.topic for name, ch in rec.channels.items()}
    common = next(iter(times.values()))
    shared = all(np.array_equal(a, common) for a in times.values())  # False where the lengths differ

    def where(name: str, k: int) -> str:
        if name == "t":
            return f"message {k} (of the first topic)"
        return f"topic {topic_of[name]!r}, field {rec.channels[name].field!r}, message {k}"

    source = f"field {rec.time!r}" if seconds else rec.timestamps
    return RawRecording(path, channels, time=common if shared else None,
                        times={} if shared else {n: times[topic_of[n]] for n in channels}, where=where,
                        time_source=source, info={"format": "mcap", "topics": {t: {"messages": len(stamps[t]),
                        "encoding": encodings.get(t, "")} for t in topics},
                        **({} if seconds else {"time_origin": int(origin)})})  # ns subtracted from every stamp
