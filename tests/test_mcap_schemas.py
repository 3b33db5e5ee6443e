"""Every MCAP a run writes: each topic's JSON Schema validates each of its messages (jsonschema),
one schema per message type, titles and units declared; the fast reader agrees with the mcap
library's own reader."""

from __future__ import annotations

import json
import subprocess
import sys

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from flexid.store.mcap import (
    McapArtifact,
    McapSource,
    read_samples,
    read_signals,
    sample_model,
    write_signals,
)
from tests.small_config import small_config

SMALL = small_config("schemas", 3, """
tune:
  filter_coefficient: 10.0
  horizon: 3.0
  bounds: {kp: [0, 5], ki: [0, 2], kd: [0, 1]}
  ga: {population: 6, generations: 3}
  pso: {particles: 6, iterations: 3}
evaluate:
  plants: [model, fd]
""")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("schemas")
    (tmp / "schemas.yaml").write_text(SMALL)
    proc = subprocess.run([sys.executable, "-m", "flexid", "run", "schemas.yaml", "--runs-dir", "out", "-q"], cwd=tmp,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return tmp / "out" / "schemas"


def _ros2_fields(text: str) -> dict:
    """field -> {"type", "title", "unit"} of a ros2msg definition whose lines read ``type name  # title [unit]``."""
    fields = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            decl, _, comment = line.partition("#")
            kind, name = decl.split()
            title, _, unit = comment.strip().rpartition(" [")
            fields[name] = {"type": kind, "title": title, "unit": unit.rstrip("]")}
    return fields


def _library_messages(path, json_only: bool = False):
    """topic -> (schema name, schema dict, [(log_time, message dict)]) through the mcap library (JSON topics)
    and mcap-ros2-support's decoder (the CDR blocks of a record; their schema as :func:`_ros2_fields`)."""
    from mcap_ros2.decoder import DecoderFactory

    out: dict = {}
    factory = DecoderFactory()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            ros2 = channel.message_encoding == "cdr"
            if ros2 and json_only:
                continue
            entry = out.setdefault(channel.topic, (schema.name, _ros2_fields(schema.data.decode()) if ros2 else
                                                   json.loads(schema.data), []))
            if ros2:
                decoded = factory.decoder_for(channel.message_encoding, schema)(message.data)
                entry[2].append((message.log_time, {k: getattr(decoded, k) for k in entry[1]}))
            else:
                entry[2].append((message.log_time, json.loads(message.data)))
    return out


FILES = ["simulate/signals.mcap", "identify/fit.mcap", "tune/history.mcap", "evaluate/responses.mcap"]


@pytest.mark.parametrize("rel", FILES)
def test_every_message_validates_against_its_topics_schema(run, rel):
    topics = _library_messages(run / rel, json_only=True)
    assert topics
    for topic, (name, schema, messages) in topics.items():
        assert not topic.endswith("/blocks")  # the block copies are no longer written
        jsonschema.Draft202012Validator.check_schema(schema)
        validator = jsonschema.Draft202012Validator(schema)
        assert schema.get("additionalProperties") is False, f"{rel} {topic}: undeclared fields would pass"
        for _t, msg in messages:
            validator.validate(msg)
        for field, prop in schema["properties"].items():
            assert prop.get("title"), f"{rel} {topic}.{field} has no title"


@pytest.mark.parametrize("rel, unitless", [
    ("simulate/signals.mcap", set()),
    ("identify/fit.mcap", set()),
    ("tune/history.mcap", {"optimizer"}),  # the optimiser's name: text
    ("evaluate/responses.mcap", set()),
])
def test_numeric_fields_carry_a_unit(run, rel, unitless):
    for topic, (_name, schema, _m) in _library_messages(run / rel).items():
        for field, prop in schema.get("properties", schema).items():
            if field not in unitless:
                assert prop.get("unit"), f"{rel} {topic}.{field}: no unit"
                assert prop.get("title"), f"{rel} {topic}.{field}: no title"


@pytest.mark.parametrize("rel", ["simulate/signals.mcap", "identify/fit.mcap", "evaluate/responses.mcap"])
def test_every_record_is_cdr_blocks_of_float64_arrays_and_the_same_samples_on_its_plot_topic(run, rel):
    """A record's full-rate topic, decoded by mcap-ros2-support: consecutive blocks of at most 1000 samples,
    ``first_index`` and ``sample_time`` then one float64[] per field; its plot topic holds the same fields."""
    topics = _library_messages(run / rel)
    records = {t: v for t, v in topics.items() if v[0].startswith("flexid/msg/")}
    assert records
    for topic, (name, fields, messages) in records.items():
        assert list(fields)[:2] == ["first_index", "sample_time"]
        assert {f["type"] for k, f in fields.items() if k not in ("first_index", "sample_time")} == {"float64[]"}
        assert set(topics[topic + "/plot"][1]["properties"]) == set(fields) - {"first_index", "sample_time"}
        messages = sorted(messages, key=lambda m: m[0])
        firsts = [m["first_index"] for _t, m in messages]
        lengths = [len(m["t"]) for _t, m in messages]
        assert firsts[1:] == [a + b for a, b in zip(firsts[:-1], lengths)] and max(lengths) <= 1000
        got = read_signals(McapSource(run / rel), topic)
        for key in set(fields) - {"first_index", "sample_time"}:
            ref = np.concatenate([np.asarray(m[key], dtype=float) for _t, m in messages])
            assert ref.tobytes() == got[key].tobytes(), (rel, topic, key)  # flexid's reader: bit for bit


def test_one_schema_per_message_type_in_responses(run):
    topics = _library_messages(run / "evaluate" / "responses.mcap")
    model = {t: v for t, v in topics.items() if "/model/" in t}
    fd = {t: v for t, v in topics.items() if "/fd/" in t}
    assert model and fd
    assert {v[0] for v in model.values()} == {"flexid/msg/Response", "ResponseSample"}
    assert {v[0] for v in fd.values()} == {"flexid/msg/FdResponse", "FdResponseSample"}
    fd_props = next(v for v in fd.values() if v[0] == "FdResponseSample")[1]["properties"]
    model_props = next(v for v in model.values() if v[0] == "ResponseSample")[1]["properties"]
    assert {"tip_displacement", "tip_deflection"} <= set(fd_props)
    assert not {"tip_displacement", "tip_deflection"} & set(model_props)
    for _t, (_n, _s, messages) in fd.items():
        assert {"tip_displacement", "tip_deflection"} <= set(messages[0][1])


@pytest.mark.parametrize("rel", FILES)
def test_fast_reader_agrees_with_the_mcap_library(run, rel):
    src = McapSource(run / rel)
    for topic, (_name, _schema, messages) in _library_messages(run / rel, json_only=True).items():
        got = read_samples(src, topic)
        messages = sorted(messages, key=lambda m: m[0])
        assert got["log_time"].tolist() == [t for t, _ in messages]
        for key in messages[0][1]:
            ref = [m[key] for _t, m in messages]
            if isinstance(ref[0], (int, float)) or ref[0] is None:
                np.testing.assert_array_equal(got[key], np.array(ref, dtype=float))  # bit for bit (null -> nan)
            elif isinstance(ref[0], list) and isinstance(got[key], np.ndarray):
                np.testing.assert_array_equal(got[key], np.array(ref, dtype=float))
            else:
                assert list(got[key]) == ref


def test_the_plot_topic_is_every_kth_sample_of_the_record(run):
    src = McapSource(run / "simulate" / "signals.mcap")
    signals = read_signals(src, "/signals")
    plot = read_samples(src, "/signals/plot")
    assert signals["sample_time"] == 2e-4  # the config's time step
    for key in ("t", "torque", "tip_displacement"):
        np.testing.assert_array_equal(plot[key], signals[key][::20])  # 4 ms / 0.2 ms


def test_a_schema_name_is_not_reused_for_other_fields(tmp_path):
    with open(tmp_path / "x.mcap", "wb") as f:
        art = McapArtifact(f, stage="x", config_text="", config_sha256="0")
        write_signals(art, "/a", "Response", {"t": np.arange(3.0), "y": np.zeros(3)}, 1e-3)
        with pytest.raises(ValueError, match="already registered with other fields"):
            write_signals(art, "/b", "Response", {"t": np.arange(3.0), "y": np.zeros(3), "w": np.ones(3)}, 1e-3)


def test_units_argument_and_unknown_fields(tmp_path):
    model = sample_model("S", ["t", "y"], units={"y": "N m"})
    props = model.model_json_schema()["properties"]
    assert props["t"]["unit"] == "s" and props["y"]["unit"] == "N m"
    with open(tmp_path / "u.mcap", "wb") as f:
        art = McapArtifact(f, stage="x", config_text="", config_sha256="0")
        with pytest.raises(ValueError, match="no field 'z'"):
            art.write_messages("/m", model, [(0, {"t": 0.0, "y": 1.0})], units={"z": "m"})


def test_a_damaged_chunk_is_reported_as_corrupt(tmp_path):
    from flexid.errors import UpstreamError

    path = tmp_path / "c.mcap"
    with open(path, "wb") as f:
        art = McapArtifact(f, stage="x", config_text="", config_sha256="0")
        write_signals(art, "/s", "S", {"t": np.arange(50_000) * 1e-3, "y": np.sin(np.arange(50_000.0))}, 1e-3)
        art.finish()
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        index = make_reader(f).get_summary().chunk_indexes[0]
    mid = index.chunk_start_offset + index.chunk_length // 2
    data[mid : mid + 8] = bytes(8)
    path.write_bytes(bytes(data))
    with pytest.raises(UpstreamError, match="corrupt"):
        read_signals(McapSource(path, "cmd"), "/s")


def test_non_finite_samples_satisfy_their_own_schema(tmp_path):
    """A diverging loop's overflowed samples (inf, nan): null on the plot topic, which its JSON Schema allows and
    describes; NaN in the CDR blocks, which their definition states; nan read back from both."""
    path = tmp_path / "d.mcap"
    y = np.geomspace(1.0, 1e300, 3000) ** 2  # overflows to inf from about the middle on
    y[-5:] = np.nan
    with open(path, "wb") as f:
        art = McapArtifact(f, stage="evaluate", config_text="", config_sha256="0")
        write_signals(art, "/ga/model/step", "Response", {"t": np.arange(3000) * 1e-3, "output": y}, 1e-3)
        art.finish()
    topics = _library_messages(path)
    assert set(topics) == {"/ga/model/step", "/ga/model/step/plot"}
    _name, schema, messages = topics["/ga/model/step/plot"]
    validator = jsonschema.Draft202012Validator(schema)
    for _t, msg in messages:
        validator.validate(msg)
    assert sum(msg["output"] is None for _t, msg in messages) > 100  # the precondition: null was written
    assert "not finite" in schema["properties"]["output"]["description"]
    with open(path, "rb") as f:
        definition = [s.data.decode() for s in make_reader(f).get_summary().schemas.values() if s.encoding == "ros2msg"]
    assert "NaN: not finite" in definition[0]
    blocks = np.concatenate([m["output"] for _t, m in topics["/ga/model/step"][2]])  # decoded by mcap-ros2-support
    assert np.isnan(blocks).sum() == (~np.isfinite(y)).sum() and not np.isinf(blocks).any()
    back = read_signals(McapSource(path), "/ga/model/step")["output"]
    assert np.isnan(back).sum() == (~np.isfinite(y)).sum()
