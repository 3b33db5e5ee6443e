"""MCAP artifacts: schema, timestamps, attachments, round trip, truncated/corrupt files."""

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from flexid.errors import UpstreamError
from flexid.store.mcap import (
    McapArtifact,
    McapSource,
    read_samples,
    read_signals,
    sample_time_ns,
    write_signals,
)

CONFIG = "name: demo\nseed: 1\n"


def _write(path: Path, n: int = 2500, dt: float = 2e-5) -> dict:
    rng = np.random.default_rng(0)
    cols = {"t": np.arange(n) * dt, "torque": rng.standard_normal(n), "tip": rng.standard_normal(n) * 1e-3}
    with open(path, "wb") as f:
        art = McapArtifact(f, stage="simulate", config_text=CONFIG, config_sha256="abc")
        write_signals(art, "/signals", "Signals", cols, dt)
        art.finish()
    return cols


def test_round_trip_of_every_sample_bit_exact_and_a_plot_topic_every_4_ms(tmp_path):
    path = tmp_path / "s.mcap"
    cols = _write(path)
    src = McapSource(path, "flexid simulate demo.yaml")
    signals, plot = read_signals(src, "/signals"), read_samples(src, "/signals/plot")
    for key, value in cols.items():
        assert np.array_equal(signals[key], value)  # shortest round-trip float repr: exact
        assert np.array_equal(plot[key], value[::200])  # 4 ms / 20 µs
    assert signals["sample_time"] == 2e-5
    np.testing.assert_array_equal(plot["log_time"], np.arange(0, 2500, 200) * 20_000)


@pytest.mark.parametrize("dt, first", [(2e-5, 0), (1e-3, 17), (0.004, 0)])
def test_every_float_class_reads_back_bit_for_bit(tmp_path, dt, first):
    """What a later stage reads is what the writer had, as float64 (a non-finite sample as nan), bit for bit."""
    rng = np.random.default_rng(3)
    n = 3000
    cols = {
        "t": (first + np.arange(n)) * dt,
        "wide": rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n),  # every exponent, subnormals near 1e-300
        "awkward": np.array([0.1, -0.0, 1 / 3, 5e-324, np.nan, np.inf, -np.inf, 1.7976931348623157e308] * (n // 8)),
        "ints": np.arange(n, dtype=np.int64) - n // 2,
        "f32": rng.standard_normal(n).astype(np.float32),
    }
    path = tmp_path / "s.mcap"
    with open(path, "wb") as f:
        art = McapArtifact(f, stage="simulate", config_text=CONFIG, config_sha256="abc")
        write_signals(art, "/signals", "Signals", cols, dt, first_index=first)
        art.finish()
    read = read_signals(McapSource(path), "/signals")
    assert list(read) == [*cols, "sample_time"]
    for key, value in cols.items():
        expected = np.asarray(value, dtype=np.float64)
        expected = np.where(np.isfinite(expected), expected, np.nan)
        assert read[key].dtype == np.float64
        assert np.array_equal(read[key], expected, equal_nan=True), key
        assert np.array_equal(np.signbit(read[key]), np.signbit(expected)), key  # -0.0 stays -0.0
    assert read["sample_time"] == round(dt * 1e9) / 1e9


def test_log_time_is_integer_index_times_sample_time(tmp_path):
    path = tmp_path / "s.mcap"
    _write(path, n=1234, dt=2e-5)
    with open(path, "rb") as f:
        reader = make_reader(f)
        blocks = [(m.log_time, m.publish_time) for _s, c, m in reader.iter_messages(topics=["/signals"])]
        msgs = [(m.log_time, m.publish_time) for _s, c, m in reader.iter_messages(topics=["/signals/plot"])]
        summary = reader.get_summary()
    assert [lt for lt, _p in msgs] == [k * 20_000 for k in range(0, 1234, 200)]  # never t*1e9 rounding
    assert [lt for lt, _p in blocks] == [0, 1000 * 20_000]  # a block at its first sample
    assert all(lt == pt for lt, pt in msgs + blocks)
    schemas = {s.name: s for s in summary.schemas.values()}
    assert {(s.name, s.encoding) for s in summary.schemas.values()} == {("SignalsSample", "jsonschema"),
                                                                      ("flexid/msg/Signals", "ros2msg")}
    assert set(json.loads(schemas["SignalsSample"].data)["properties"]) == {"t", "torque", "tip"}
    assert schemas["flexid/msg/Signals"].data.decode().splitlines()[1:] == [
        "uint64 first_index  # index of the message's first sample in the record [1 (sample index)]",
        "float64 sample_time  # time between two samples [s]",
        "float64[] t  # time [s]", "float64[] torque  # hub torque [N m]", "float64[] tip  # tip [1]"]
    assert {c.topic: c.message_encoding for c in summary.channels.values()} == {"/signals": "cdr", "/signals/plot": "json"}


def test_the_full_rate_topic_decodes_with_the_ros2_library_to_every_sample(tmp_path):
    """mcap-ros2-support's decoder (a strict ROS 2 .msg parser and CDR reader, not flexid's) reads the blocks:
    the same doubles bit for bit, non-finite as NaN, first_index and sample_time per block."""
    from mcap_ros2.decoder import DecoderFactory

    rng = np.random.default_rng(4)
    n = 2345  # not a multiple of the block size
    cols = {"t": (17 + np.arange(n)) * 1e-3, "torque": rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n),
            "tip": np.r_[np.nan, np.inf, -np.inf, -0.0, 5e-324, rng.standard_normal(n - 5)]}
    path = tmp_path / "r.mcap"
    with open(path, "wb") as f:
        art = McapArtifact(f, stage="x", config_text=CONFIG, config_sha256="abc")
        write_signals(art, "/signals", "Signals", cols, 1e-3, first_index=17, units={"tip": "m"})
        art.finish()
    with open(path, "rb") as f:
        decoded = [m for _s, _c, _m, m in make_reader(f, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages(topics=["/signals"])]
    assert [m.first_index for m in decoded] == [17, 1017, 2017] and {m.sample_time for m in decoded} == {1e-3}
    ours = read_signals(McapSource(path), "/signals")
    for key, value in cols.items():
        ref = np.concatenate([np.array(getattr(m, key), dtype=float) for m in decoded])
        assert ref.tobytes() == ours[key].tobytes(), key  # bit for bit, -0.0 and the subnormal included
        np.testing.assert_array_equal(ref, np.where(np.isfinite(value), value, np.nan))  # inf -> NaN


def test_config_attachment_and_metadata(tmp_path):
    path = tmp_path / "s.mcap"
    _write(path)
    with open(path, "rb") as f:  # read by the mcap library itself
        reader = make_reader(f)
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}["flexid"]
    assert attachments["config.yaml"].decode() == CONFIG
    assert meta["stage"] == "simulate" and meta["config_sha256"] == "abc" and "version" in meta


def test_sample_time_ns_refuses_fractional_nanoseconds():
    assert sample_time_ns(2e-5) == 20_000
    assert sample_time_ns(1e-3) == 1_000_000
    with pytest.raises(ValueError):
        sample_time_ns(1.5e-9 + 1e-10)


@pytest.mark.parametrize("cut", [0.5, 0.99])
def test_truncated_file_is_reported_with_the_command(tmp_path, cut):
    path = tmp_path / "s.mcap"
    _write(path)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * cut)])
    with pytest.raises(UpstreamError) as info:
        read_signals(McapSource(path, "flexid simulate demo.yaml"), "/signals/blocks")
    msg = str(info.value)
    assert str(path) in msg and "truncated" in msg and "flexid simulate demo.yaml" in msg


def test_corrupt_and_missing_files(tmp_path):
    path = tmp_path / "s.mcap"
    _write(path)
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = b"\x00" * 64  # damage inside a compressed chunk, magic intact
    path.write_bytes(bytes(data))
    with pytest.raises(UpstreamError, match="corrupt|truncated|gaps"):
        read_signals(McapSource(path, "cmd"), "/signals/blocks")
    (tmp_path / "text.mcap").write_text("hello, not mcap at all")
    with pytest.raises(UpstreamError, match="not an MCAP file"):
        read_signals(McapSource(tmp_path / "text.mcap", "cmd"), "/x")
    with pytest.raises(UpstreamError, match="missing"):
        read_signals(McapSource(tmp_path / "absent.mcap", "cmd"), "/x")


def test_non_finite_samples_are_read_back_as_nan(tmp_path):
    rng = np.random.default_rng(1)
    n = 2_345  # not a multiple of the block size
    cols = {"t": np.arange(n) * 1e-3, "u": rng.standard_normal(n), "y": np.where(rng.random(n) < 0.01, np.nan, 1.0)}
    cols["y"][5] = np.inf
    path = tmp_path / "n.mcap"
    with open(path, "wb") as f:
        art = McapArtifact(f, stage="x", config_text=CONFIG, config_sha256="abc")
        write_signals(art, "/s", "S", cols, 1e-3, first_index=7)
        art.finish()
    back = read_signals(McapSource(path), "/s")
    plot = read_samples(McapSource(path), "/s/plot")
    assert plot["log_time"][0] == 7 * 1_000_000  # first_index shifts the log time
    assert np.isnan(back["y"]).sum() == (~np.isfinite(cols["y"])).sum()  # non-finite -> NaN (plot: null)
    np.testing.assert_array_equal(back["u"], cols["u"])


def test_the_writer_uses_only_the_mcap_librarys_public_api():
    import inspect

    import flexid.store.mcap as m

    text = inspect.getsource(m)
    assert "_Writer__" not in text and "zstandard" not in text and "import struct" not in text


def test_read_samples_with_array_fields(tmp_path):
    from pydantic import create_model

    path = tmp_path / "a.mcap"
    model = create_model("Arr", gains=(list[float], ...), cost=(float, ...))
    with open(path, "wb") as f:
        art = McapArtifact(f, stage="x", config_text=CONFIG, config_sha256="abc")
        art.write_messages("/g", model, [(k, {"gains": [k, 2 * k, 3.0], "cost": 1.0 / (k + 1)}) for k in range(4)])
        art.finish()
    back = read_samples(McapSource(path), "/g")
    assert back["gains"].shape == (4, 3) and back["gains"][2].tolist() == [2.0, 4.0, 3.0]


def test_blocks_with_an_offset_first_index_read_back_whole(tmp_path):
    path = tmp_path / "o.mcap"
    cols = {"t": np.arange(2500) * 1e-3, "y": np.arange(2500.0)}
    with open(path, "wb") as f:
        art = McapArtifact(f, stage="x", config_text=CONFIG, config_sha256="abc")
        write_signals(art, "/fit", "Fit", cols, 1e-3, first_index=1234)
        art.finish()
    back = read_signals(McapSource(path), "/fit")
    assert np.array_equal(back["y"], cols["y"])


def test_messages_that_skip_samples_are_refused(tmp_path):
    path = tmp_path / "g.mcap"
    with open(path, "wb") as f:
        art = McapArtifact(f, stage="x", config_text=CONFIG, config_sha256="abc")
        for first in (0, 3000):  # samples 0..1999, then 3000..4999: 2000..2999 are missing
            write_signals(art, "/a", "A", {"y": np.arange(2000.0)}, 1e-3, first_index=first)
        art.finish()
    with pytest.raises(UpstreamError, match="gaps"):
        read_signals(McapSource(path, "cmd"), "/a")


def test_blocks_in_another_encoding_are_refused_by_name(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "j.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        cid = w.register_channel("/a", "json", w.register_schema("A", "jsonschema", b"{}"))
        msg = {"first_index": 0, "sample_time": 0.001, "y": [0.0] * 1000}  # the JSON blocks of flexid 0.3
        w.add_message(cid, 0, json.dumps(msg).encode(), 0)
        w.finish()
    with pytest.raises(UpstreamError, match="does not hold CDR blocks of samples"):
        read_signals(McapSource(path, "cmd"), "/a")


def test_a_cut_cdr_block_is_reported_as_corrupt(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "c.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        cid = w.register_channel("/a", "cdr", w.register_schema("flexid/msg/A", "ros2msg", b"float64[] y\n"))
        block = b"\x00\x01\x00\x00" + np.array([0], "<u8").tobytes() + np.array([1e-3], "<f8").tobytes()
        w.add_message(cid, 0, block + np.array([1000], "<u8").tobytes() + np.zeros(999).tobytes(), 0)  # one value short
        w.finish()
    with pytest.raises(UpstreamError, match="corrupt message on /a"):
        read_signals(McapSource(path, "cmd"), "/a")


def test_a_long_record_s_plot_topic_is_strided_to_at_most_ten_thousand_messages(tmp_path):
    # 100 000 samples at 1 ms: the 4 ms rule alone gives 25 000 messages; the bound strides by
    # ceil(100 000 / 10 000) = 10 instead. /signals still holds every sample.
    path = tmp_path / "long.mcap"
    cols = _write(path, n=100_000, dt=1e-3)
    src = McapSource(path)
    signals, plot = read_signals(src, "/signals"), read_samples(src, "/signals/plot")
    np.testing.assert_array_equal(plot["log_time"], np.arange(0, 100_000, 10, dtype=np.int64) * 1_000_000)
    for key, value in cols.items():
        np.testing.assert_array_equal(signals[key], value)
        np.testing.assert_array_equal(plot[key], value[::10])


def test_a_record_of_exactly_the_bound_keeps_the_4_ms_rule(tmp_path):
    path = tmp_path / "edge.mcap"
    cols = _write(path, n=40_000, dt=1e-3)  # every 4th sample: 10 000 messages, the bound itself
    plot = read_samples(McapSource(path), "/signals/plot")
    np.testing.assert_array_equal(plot["torque"], cols["torque"][::4])
