"""Every bad recording exits 2 naming the file and the place (line/column, variable, topic/field) and what
is allowed, without a traceback, and leaves the runs folder as it was (a previous ingest stays; a
first run creates nothing)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from ingest_fixtures import write_json_messages
from typer.testing import CliRunner

from flexid.cli import app

runner = CliRunner()
N = 800


def _signals(n: int = N):
    rng = np.random.default_rng(5)
    u = np.repeat(rng.choice([-1.0, 1.0], size=n // 4 + 1), 4)[:n]
    y = np.convolve(u, [0.0, 0.5, 0.3, 0.1])[:n] + 1e-3 * rng.standard_normal(n)
    return (np.arange(n) * 0.01).tolist(), u.tolist(), y.tolist()


def _csv(path: Path, rows: list[str], header: str = "t,u,y") -> None:
    path.write_text("\n".join([header, *rows]) + "\n")


def _rows(n: int = N) -> list[str]:
    t, u, y = _signals(n)
    return [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t, u, y)]


CONFIG = """name: rec
ingest:
  estimation:
    path: {path}
    {extra}
    channels:
      u: {{{u}}}
      out: {{{y}}}
identify:
  input: u
  output: out
  orders: [2]
"""


def _config(tmp: Path, path: str = "rec.csv", extra: str = "time: t", u: str = "column: u", y: str = 'column: "y"') -> Path:
    cfg = tmp / "rec.yaml"
    cfg.write_text(CONFIG.format(path=path, extra=extra, u=u, y=y))
    return cfg


def _snapshot(root: Path) -> dict:
    if not root.exists():
        return {}
    return {p.relative_to(root).as_posix(): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*"))}


def _ingest(tmp: Path):
    return runner.invoke(app, ["ingest", str(tmp / "rec.yaml"), "--runs-dir", str(tmp / "runs"), "--quiet"])


@pytest.fixture(params=["first run", "after a good ingest"])
def workdir(request, tmp_path):
    if request.param == "after a good ingest":
        _csv(tmp_path / "rec.csv", _rows())
        _config(tmp_path)
        r = _ingest(tmp_path)
        assert r.exit_code == 0, r.output
    return tmp_path


def _bad(tmp: Path, *expected: str) -> str:
    before = _snapshot(tmp / "runs")
    r = _ingest(tmp)
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    for part in expected:
        assert part in r.output, r.output
    assert _snapshot(tmp / "runs") == before
    return r.output


def test_missing_file(workdir):
    _config(workdir, path="nothere.csv")
    _bad(workdir, "nothere.csv", "recording not found", "ingest.estimation.path")


def test_a_symlink_loop_or_dangling_link_is_named_as_such(workdir):
    """A loop of links (or one to a missing file) said "recording not found", naming a file that is there."""
    (workdir / "loop.csv").symlink_to(workdir / "loop2.csv")
    (workdir / "loop2.csv").symlink_to(workdir / "loop.csv")
    _config(workdir, path="loop.csv")
    _bad(workdir, "loop.csv", "a symbolic link that leads to no file", "ingest.estimation.path")


def test_unknown_column_name(workdir):
    _csv(workdir / "bad.csv", _rows())
    _config(workdir, path="bad.csv", y="column: tip")
    _bad(workdir, "bad.csv", "no column 'tip' in the header", "it has: t, u, y")


def test_a_header_name_that_appears_twice_is_ambiguous(workdir):
    # "t,u,u": which 'u' is the input? Not the first one silently; the time column 't' (unique) is fine
    _csv(workdir / "bad.csv", _rows(), header="t,u,u")
    _config(workdir, path="bad.csv", y="column: 2")
    _bad(workdir, "bad.csv", "channel 'u'", "column 'u' is ambiguous", "columns 1 and 2", "0-based column index")


@pytest.mark.parametrize("rows", [[], ["0.0,1.0,0.5"]], ids=["header only", "one row"])
def test_a_file_with_fewer_than_two_data_rows_says_so(workdir, rows):
    _csv(workdir / "bad.csv", rows)
    _config(workdir, path="bad.csv")
    out = _bad(workdir, "bad.csv", f"holds {len(rows)} sample", "at least 2 are needed")
    assert "nowhere" not in out and "fewer than 2 of them" not in out


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-be"])
def test_a_utf16_file_is_named_as_such(workdir, encoding):
    text = "\n".join(["t,u,y", *_rows()]) + "\n"
    data = text.encode(encoding) if encoding == "utf-16" else b"\xfe\xff" + text.encode(encoding)
    (workdir / "bad.csv").write_bytes(data)
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "line 1 is UTF-16 text", "save the recording as UTF-8 or ASCII")


def test_column_index_beyond_the_file(workdir):
    _csv(workdir / "bad.csv", _rows())
    _config(workdir, path="bad.csv", y="column: 7")
    _bad(workdir, "bad.csv", "column 7 does not exist", "0..2")
    # without a header line too (it was a KeyError, exit 1)
    _csv(workdir / "bad.csv", _rows(), header="")
    (workdir / "bad.csv").write_text((workdir / "bad.csv").read_text().lstrip("\n"))
    _config(workdir, path="bad.csv", extra="time: 0", u="column: 1", y="column: 7")
    _bad(workdir, "bad.csv", "channel 'out': column 7 does not exist", "0..2")


def test_non_numeric_cell(workdir):
    rows = _rows()
    rows[99] = rows[99].rsplit(",", 1)[0] + ",abc"
    _csv(workdir / "bad.csv", rows)
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "line 101", "column 2 ('y')", "'abc' is not a number")


def test_a_decimal_comma_is_named_as_such(workdir):
    """A semicolon-delimited file from a spreadsheet or DAQ in a European locale ('0,01;1,0;0,5'): the first cell is
    named, and the message says it is a decimal comma (not which of pandas' options to set: flexid reads points)."""
    t, u, y = _signals()
    rows = [";".join(f"{v!r}".replace(".", ",") for v in r) for r in zip(t, u, y)]
    (workdir / "eu.csv").write_text("\n".join(["t;u;y", *rows]) + "\n")
    _config(workdir, path="eu.csv")
    _bad(workdir, "eu.csv", "line 2", "column 0 ('t')", "'0,0' is not a number",
         "a decimal comma (a spreadsheet or DAQ set to a European locale): export the file with decimal points")


def test_ragged_row_with_too_many_fields(workdir):
    rows = _rows()
    rows[9] += ",1.0"
    _csv(workdir / "bad.csv", rows)
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "ragged rows", "line 11")


def test_ragged_row_with_too_few_fields(workdir):
    rows = _rows()
    rows[19] = rows[19].rsplit(",", 1)[0]
    _csv(workdir / "bad.csv", rows)
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "ragged rows", "line 21 has 2 fields")


@pytest.mark.parametrize("value", ["nan", "inf", ""])
def test_non_finite_value_in_a_channel(workdir, value):
    rows = _rows()
    rows[49] = rows[49].rsplit(",", 1)[0] + "," + value
    _csv(workdir / "bad.csv", rows)
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "line 51", "column 2 ('y')", "gaps: interpolate")


def test_gaps_interpolate_fills_a_nan_linearly(tmp_path):
    rows = _rows()
    rows[49] = rows[49].rsplit(",", 1)[0] + ",nan"
    _csv(tmp_path / "rec.csv", rows)
    _config(tmp_path, extra="time: t\n    gaps: interpolate")
    r = _ingest(tmp_path)
    assert r.exit_code == 0, r.output
    import json
    s = json.loads((tmp_path / "runs/rec/ingest/summary.json").read_text())
    assert s["channels"]["out"]["gaps"]["count"] == 1 and s["channels"]["out"]["gaps"]["runs"][0]["start"] == 49


@pytest.mark.parametrize("where, warned", [([49], False), (list(range(100, 112)), True), (list(range(1, N, 2)), True)])
def test_gaps_interpolate_warns_of_a_long_or_large_fill(tmp_path, where, warned):
    """One NaN filled: said in summary.json only; a 12-sample gap (≥ 10) or every other sample (50 % ≥ 5 %): also a
    warning naming the channel, the count, the share of the record and the longest gap."""
    rows = _rows()
    for k in where:
        rows[k] = rows[k].rsplit(",", 1)[0] + ",nan"
    _csv(tmp_path / "rec.csv", rows)
    _config(tmp_path, extra="time: t\n    gaps: interpolate")
    r = _ingest(tmp_path)
    assert r.exit_code == 0, r.output
    said = (f"warning: ingest.estimation: channel 'out': {len(where)} of its {N} recorded samples "
            f"({100 * len(where) / N:.3g} %, in {1 if len(where) in (1, 12) else len(where)} gap(s), "
            f"the longest {12 if len(where) == 12 else 1} samples) not finite, filled by linear interpolation")
    assert (said in r.output) == warned, r.output


def test_the_gap_warning_counts_recorded_samples_when_resampled(tmp_path):
    """Resampled onto a 4× coarser grid (200 samples), a gap of 100 of the 800 recorded rows is 12.5 % of the
    channel and 100 samples long, as recorded: not a share of the grid (it said 50 %)."""
    rows = _rows()
    for k in range(300, 400):
        rows[k] = rows[k].rsplit(",", 1)[0] + ",nan"
    _csv(tmp_path / "rec.csv", rows)
    _config(tmp_path, extra="time: t\n    gaps: interpolate\n    resample: linear\n    sample_time: 0.04")
    r = _ingest(tmp_path)
    assert r.exit_code == 0, r.output
    import re

    said = re.search(r"channel 'out': 100 of its (\d+) recorded samples \(([\d.]+) %, in 1 gap\(s\), the longest 100 "
                     r"samples\) not finite", r.output)
    assert said, r.output  # the recorded rows the grid spans (797 of 800: the last grid point is at 7.96 s)
    of = int(said.group(1))
    assert N - 4 <= of <= N and said.group(2) == f"{100 * 100 / of:.3g}", r.output


@pytest.mark.parametrize("kind", ["duplicate", "back"])
def test_timestamps_that_do_not_increase(workdir, kind):
    t, u, y = _signals()
    t[300] = t[299] if kind == "duplicate" else t[299] - 0.005
    _csv(workdir / "bad.csv", [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t, u, y)])
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "line 302", "duplicate timestamp" if kind == "duplicate" else "timestamp goes back")


def test_a_gap_in_the_time_grid_names_the_largest(workdir):
    t, u, y = _signals()
    t = t[:400] + [v + 0.5 for v in t[400:]]
    _csv(workdir / "bad.csv", [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t, u, y)])
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "largest gap is 0.51 s", "line 401", "resample: linear")


def test_constant_output(workdir):
    # a disconnected sensor: identify refused it only after ingest had written signals.mcap, naming that file
    t, u, y = _signals()
    _csv(workdir / "bad.csv", [f"{a!r},{b!r},0.25" for a, b in zip(t, u)])
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "output channel 'out' is constant (0.25)", "nothing to identify")


@pytest.mark.parametrize("detrend", ["none", "linear"])
def test_a_constant_third_channel_is_warned_about_by_its_key(tmp_path, detrend):
    """A channel that is neither identify's input nor its output and holds one value throughout (a disconnected hub
    encoder) is legal: ingest exits 0 and warns naming the channel's key and its recorded value (also when the
    record is detrended: a linear fit's rounding would vary); a varying one is not named."""
    t, u, y = _signals()
    _csv(tmp_path / "rec.csv", [f"{a!r},{b!r},{c!r},0.5,{a!r}" for a, b, c in zip(t, u, y)], header="t,u,y,hub,ramp")
    cfg = _config(tmp_path)
    cfg.write_text(cfg.read_text().replace("      out:", "      hub: {column: hub}\n      ramp: {column: ramp}\n      out:")
                   .replace("identify:\n", f"  detrend: {detrend}\nidentify:\n"))
    r = _ingest(tmp_path)
    assert r.exit_code == 0, r.output
    assert "warning: ingest.estimation.channels.hub: constant (0.5) over the whole record" in r.output
    assert "channels.ramp" not in r.output and "channels.out" not in r.output


@pytest.mark.parametrize("detrend", ["mean", "linear"])
def test_a_constant_channel_is_refused_whatever_the_detrend_naming_its_recorded_value(workdir, detrend):
    # the check ran on the detrended record: 'constant (0)' under mean, and under linear the fit's rounding
    # (ptp 4e-15) passed a constant sensor on to identify, which fitted an ARX model to that rounding (exit 0)
    t, u, y = _signals()
    _csv(workdir / "bad.csv", [f"{a!r},{b!r},2.5" for a, b in zip(t, u)])
    cfg = _config(workdir, path="bad.csv")
    cfg.write_text(cfg.read_text().replace("identify:\n", f"  detrend: {detrend}\nidentify:\n"))
    _bad(workdir, "bad.csv", "output channel 'out' is constant (2.5)", "nothing to identify")


def test_constant_input(workdir):
    t, u, y = _signals()
    _csv(workdir / "bad.csv", [f"{a!r},0.5,{c!r}" for a, c in zip(t, y)])
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "input channel 'u' is constant", "nothing is excited")


def test_fewer_samples_than_the_model_order_needs(workdir):
    _csv(workdir / "bad.csv", _rows(40))
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "40 samples", "identify.orders")


def test_file_over_the_size_cap(workdir):
    _csv(workdir / "bad.csv", _rows())
    cfg = _config(workdir, path="bad.csv")
    cfg.write_text(cfg.read_text().replace("ingest:\n", "ingest:\n  max_file_bytes: 1000\n"))
    _bad(workdir, "bad.csv", "more than ingest.max_file_bytes = 1000")


def test_no_time_column_and_no_sample_time(workdir):
    _csv(workdir / "bad.csv", [r.split(",", 1)[1] for r in _rows()], header="u,y")
    _config(workdir, path="bad.csv", extra="format: text")
    _bad(workdir, "bad.csv", "no time column", "sample_time")


def test_unknown_mat_variable(workdir):
    import scipy.io

    t, u, y = _signals()
    scipy.io.savemat(workdir / "bad.mat", {"t": t, "u": u, "y": y})
    _config(workdir, path="bad.mat", u="variable: u", y="variable: tip")
    _bad(workdir, "bad.mat", "no variable 'tip'", "there is: t, u, y")


def test_a_complex_mat_variable_is_refused_not_cut_to_its_real_part(workdir):
    import scipy.io

    t, u, y = _signals()
    scipy.io.savemat(workdir / "bad.mat", {"t": t, "u": u, "y": np.asarray(y) * (1 + 1j)})
    _config(workdir, path="bad.mat", u="variable: u", y='variable: "y"')
    out = _bad(workdir, "bad.mat", "variable 'y' is complex", "real(y)")
    assert "ComplexWarning" not in out


def _mcap(path: Path, broken: int | None = None) -> None:
    """A JSON MCAP of the signals on /js (message ``broken``, if given, cut in the middle of its JSON)."""
    t, u, y = _signals()
    messages = [json.dumps({"effort": [a], "position": [b]}).encode() for a, b in zip(u, y)]
    if broken is not None:
        messages[broken] = messages[broken][:len(messages[broken]) // 2]
    write_json_messages(path, "/js", messages)


def test_a_message_that_is_not_json_is_named_by_topic_and_index(workdir):
    _mcap(workdir / "bad.mcap", broken=77)
    _config(workdir, path="bad.mcap", extra="", u='topic: /js, field: "effort[0]"', y='topic: /js, field: "position[0]"')
    out = _bad(workdir, "bad.mcap", "topic '/js', message 77: not JSON")
    assert "not a readable MCAP file" not in out


def test_a_json_nan_literal_is_named_with_what_to_write_instead(workdir):
    """Python's json.dumps writes nan as NaN, which is not JSON: the message said only "not JSON (unexpected
    character ...)"; it names NaN and says to write null, a gap."""
    t, u, y = _signals()
    messages = [json.dumps({"effort": [a], "position": [b]}).encode() for a, b in zip(u, y)]
    messages[300] = json.dumps({"effort": [u[300]], "position": [float("nan")]}).encode()
    write_json_messages(workdir / "bad.mcap", "/js", messages)
    _config(workdir, path="bad.mcap", extra="", u='topic: /js, field: "effort[0]"', y='topic: /js, field: "position[0]"')
    _bad(workdir, "bad.mcap", "topic '/js', message 300: not JSON", "NaN is how Python's json.dumps writes a non-finite "
         "float", "write null")


def test_an_mcap_file_cut_short_is_named_so(workdir):
    """A bag whose recorder was killed (no footer, no end magic) was "not a readable MCAP file
    (RecordLengthLimitExceeded: unknown (opcode 0) record has length 1833...)": the reader takes the last bytes
    for a footer. It is named as cut short, with the mcap CLI's recover as the way out; a file that is no MCAP at
    all is still named so."""
    _mcap(workdir / "whole.mcap")
    data = (workdir / "whole.mcap").read_bytes()
    assert data[:8] == data[-8:] == b"\x89MCAP0\r\n"  # the MCAP specification's magic, at both ends
    _config(workdir, path="bad.mcap", extra="", u='topic: /js, field: "effort[0]"', y='topic: /js, field: "position[0]"')
    for cut in (len(data) // 2, len(data) - 30, 200):
        (workdir / "bad.mcap").write_bytes(data[:cut])
        _bad(workdir, "bad.mcap: the MCAP file is cut short", "mcap recover bad.mcap -o recovered.mcap")
    (workdir / "bad.mcap").write_bytes(b"t,u,y\n0,1,2\n")
    out = _bad(workdir, "bad.mcap: not a readable MCAP file")
    assert "cut short" not in out


def test_an_mcap_topic_in_an_encoding_flexid_does_not_decode_is_named_with_it(workdir):
    """A protobuf recording (Foxglove's usual MCAP) is a readable MCAP file: it was refused as "not a readable MCAP
    file (DecoderNotFoundError ...)". The topic, its encoding and schema are named, with what flexid reads."""
    from mcap.writer import Writer

    with open(workdir / "bad.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        cid = w.register_channel("/js", "protobuf", w.register_schema("foxglove.JointState", "protobuf", b"\n\x00"))
        for k in range(5):
            w.add_message(cid, log_time=k * 1_000_000, publish_time=k * 1_000_000, data=b"\x08\x01")
        w.finish()
    _config(workdir, path="bad.mcap", extra="", u='topic: /js, field: "effort[0]"', y='topic: /js, field: "position[0]"')
    out = _bad(workdir, "bad.mcap: topic '/js' holds messages in protobuf encoding, schema 'foxglove.JointState'",
               "flexid reads JSON messages and ROS 2 messages in CDR")
    assert "not a readable MCAP file" not in out


def test_a_ros2_bag_folder_given_as_the_recording_names_its_mcap_files(workdir):
    """`ros2 bag record -o rig` writes a folder (metadata.yaml, rig_0.mcap); given as the path it was "recording not
    found (it is a folder)". It is named a folder, a ROS 2 bag, with the files in it to choose from."""
    bag = workdir / "rig"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    _mcap(bag / "rig_0.mcap")
    _config(workdir, path="rig", extra="", u='topic: /js, field: "effort[0]"', y='topic: /js, field: "position[0]"')
    out = _bad(workdir, "rig: a folder, not a recording file (a ROS 2 bag: give one of its files); it holds rig_0.mcap",
               "ingest.estimation.path")
    assert "not found" not in out


def test_a_file_that_is_not_a_mat_file_is_refused_as_such(workdir):
    """scipy.io's own errors for garbage (MatReadError, an IndexError on random bytes) are the file's fault."""
    (workdir / "bad.mat").write_bytes(b"garbage\n")
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u="variable: u", y='variable: "y"')
    _bad(workdir, "bad.mat", "not a readable MATLAB .mat file")
    (workdir / "bad.mat").write_bytes(np.random.default_rng(3).bytes(120))
    _bad(workdir, "bad.mat", "not a readable MATLAB .mat file")
    pytest.importorskip("h5py")  # a v7.3 header (MATLAB's, as ingest_fixtures.write_mat73 writes it) on a file not HDF5
    (workdir / "bad.mat").write_bytes(b"MATLAB 7.3 MAT-file".ljust(116, b" ") + b"\0" * 8 + b"\x00\x02IM" + b"x" * 64)
    _bad(workdir, "bad.mat", "not a readable MATLAB .mat file (v7.3 is HDF5")


def test_a_bad_cell_is_named_when_a_later_line_is_not_utf8(workdir):
    """The bad cell's second read met the Latin-1 byte further down: an internal error; now the first fault found."""
    (workdir / "bad.csv").write_bytes(b"t,u,y\nabc,1,2\n0.01,2,3\n0.02,1,\xb5\n" + "\n".join(_rows()[3:]).encode() + b"\n")
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "line")


def test_unknown_mcap_topic(workdir):
    _mcap(workdir / "bad.mcap")
    _config(workdir, path="bad.mcap", extra="", u='topic: /js, field: "effort[0]"', y='topic: /nope, field: "position[0]"')
    _bad(workdir, "bad.mcap", "no topic '/nope'", "the file has: /js")


def test_unknown_mcap_field(workdir):
    _mcap(workdir / "bad.mcap")
    _config(workdir, path="bad.mcap", extra="", u='topic: /js, field: "effort[0]"', y='topic: /js, field: "velocity[0]"')
    _bad(workdir, "bad.mcap", "topic '/js', field 'velocity[0]'", "the message has: effort, position")


def test_run_with_a_bad_recording_leaves_the_runs_folder(workdir):
    _config(workdir, path="nothere.csv")
    before = _snapshot(workdir / "runs")
    r = runner.invoke(app, ["run", str(workdir / "rec.yaml"), "--runs-dir", str(workdir / "runs"), "--quiet"])
    assert r.exit_code == 2 and "recording not found" in r.output
    assert _snapshot(workdir / "runs") == before
    assert os.path.basename(str(workdir / "nothere.csv")) in r.output


def test_a_cell_that_is_not_utf8_names_the_line(workdir):
    """A Latin-1 byte in a cell (a DAQ's locale): exit 2 naming the line, not an internal error."""
    rows = _rows()
    rows[40] = rows[40] + "\xe9"
    (workdir / "bad.csv").write_bytes(("\n".join(["t,u,y", *rows]) + "\n").encode("latin-1"))
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "line 42 is not UTF-8 text", "0xe9")


@pytest.mark.parametrize("name", ["Out", "out_", "o__t", "first_index"])
def test_a_channel_name_that_is_not_a_ros2_field_name(workdir, name):
    """The channel names are the fields of signals.mcap's ROS 2 messages: a strict ROS 2 parser refuses others."""
    _csv(workdir / "rec.csv", _rows())
    cfg = _config(workdir)
    cfg.write_text(cfg.read_text().replace("  out: {", f"  {name}: {{").replace("output: out", f"output: {name}"))
    _bad(workdir, "rec.yaml", "ingest.estimation.channels", "channel names must be lowercase identifiers", repr(name))


@pytest.mark.parametrize("unit", ["m\\nfloat64[] evil", "m\\r", "N\\tm"])
def test_a_unit_that_is_not_one_printable_line_is_refused(workdir, unit):
    """A unit goes into signals.mcap's ROS 2 schema as a comment: a newline would write schema lines of its own."""
    _csv(workdir / "rec.csv", _rows())
    _config(workdir, y=f'column: "y", unit: "{unit}"')
    _bad(workdir, "rec.yaml", "ingest.estimation.channels.out.unit", "one line of printable text")


def test_a_unit_that_matplotlib_cannot_draw_is_refused_by_key(workdir):
    """The figures label axes with the unit, and matplotlib reads $...$ pairs as mathtext: a malformed one made the
    plot process fail, and ingest ended with an internal error (exit 1) after reading the recording."""
    _csv(workdir / "rec.csv", _rows())
    _config(workdir, y="column: \"y\", unit: '$\\frac{a$'")
    _bad(workdir, "rec.yaml", "ingest.estimation.channels.out.unit", "valid matplotlib mathtext", "\\$")


@pytest.mark.parametrize("unit", ["m$^2$", "USD$ per $h", "$", "100 % FS", "°/s"])
def test_units_that_matplotlib_draws_are_accepted(unit):
    from flexid.settings.ingest import Channel

    assert Channel(column=0, unit=unit).unit == unit


def test_a_sample_time_below_a_microsecond_is_refused_by_key(workdir):
    """The log times are whole nanoseconds: 1e-10 s would round every generated time to the same one."""
    _csv(workdir / "rec.csv", _rows())
    _config(workdir, extra="sample_time: 1.0e-10")
    _bad(workdir, "rec.yaml", "ingest.estimation.sample_time", "1e-06")


@pytest.mark.parametrize("value", ["1e308", "-3e60", "1.0e51"])
def test_a_value_beyond_the_magnitude_bound_names_the_cell(workdir, value):
    """A finite cell whose square (or the spectra's fourth powers) would overflow: exit 2 naming the line, the
    column and the bound, not numpy's RuntimeWarnings and a failed figure (it exited 1 with a traceback)."""
    rows = _rows()
    rows[99] = rows[99].rsplit(",", 1)[0] + "," + value
    _csv(workdir / "bad.csv", rows)
    _config(workdir, path="bad.csv")
    _bad(workdir, "bad.csv", "line 101", "column 2 ('y')", f"channel 'out' is {float(value)!r}", "within ±1e+50")


def test_a_value_beyond_the_magnitude_bound_is_refused_before_resampling(workdir):
    """resample: linear interpolates the recorded values: they are checked where they are in the file."""
    rows = _rows()
    rows[99] = rows[99].rsplit(",", 1)[0] + ",1e308"
    _csv(workdir / "bad.csv", rows)
    _config(workdir, path="bad.csv", extra="time: t\n    resample: linear\n    sample_time: 0.005")
    _bad(workdir, "bad.csv", "line 101", "column 2 ('y')", "channel 'out' is 1e+308", "within ±1e+50")


def test_a_scale_that_overflows_names_the_channel_and_its_scale(workdir):
    _csv(workdir / "bad.csv", _rows())
    _config(workdir, path="bad.csv", y='column: "y", scale: 1.0e300')
    _bad(workdir, "bad.csv", "line 2, column 2 ('y')", "× scale 1e+300 =", "within ±1e+50", "channels.out")


@pytest.mark.parametrize("case", ["a time cell", "time_scale"])
def test_a_time_beyond_317_years_names_the_cell(workdir, case):
    """1e308 s in the time column (or a time_scale that takes the times there): exit 2 naming the cell, not
    overflowing least-squares sums and an internal error from the sample time's rounding."""
    t, u, y = _signals()
    if case == "a time cell":
        t[-1] = 1e308
    _csv(workdir / "bad.csv", [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t, u, y)])
    _config(workdir, path="bad.csv", extra="time: t" if case == "a time cell" else "time: t\n    time_scale: 1.0e300")
    line = "line 801" if case == "a time cell" else "line 3"  # line 2 holds t = 0, which any scale keeps
    _bad(workdir, "bad.csv", line, "column 0 ('t')", "beyond ±1e+10 s", "time_scale")


def test_a_sample_time_over_a_million_seconds_is_refused_by_key(workdir):
    _csv(workdir / "rec.csv", _rows())
    _config(workdir, extra="sample_time: 1.0e300\n    resample: linear")
    _bad(workdir, "rec.yaml", "ingest.estimation.sample_time", "1e+06")


def test_sample_times_spanning_more_than_317_years_are_refused(workdir):
    _csv(workdir / "bad.csv", [r.split(",", 1)[1] for r in _rows(20_001)], header="u,y")
    _config(workdir, path="bad.csv", extra="format: text\n    sample_time: 1.0e6")
    _bad(workdir, "bad.csv", "20001 samples at sample_time 1e+06 s", "check sample_time")


def test_values_up_to_the_bound_give_finite_results_and_no_warning(tmp_path):
    """Values (× scale) up to 1e50 with a linear detrend: exit 0, nothing on stderr (no RuntimeWarning from
    numpy or the plot process), every number of summary.json finite, and the record scaled exactly:
    signals.mcap's output is scale · raw − the least-squares line of it (numpy.polyfit here, tolerance
    1e-12 relative to the bound: the line's rounding, ~1e-16 of |x|, times the 800 samples' condition)."""
    import json
    import math

    from ingest_fixtures import read_mcap_record
    from small_config import flexid_cli

    t, u, y = _signals()
    y[99] = 0.9e50 / 1e49  # with scale 1e49: 9e49, within the bound
    _csv(tmp_path / "rec.csv", [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t, u, y)])
    _config(tmp_path, y='column: "y", scale: 1.0e49')
    cfg = tmp_path / "rec.yaml"
    cfg.write_text(cfg.read_text().replace("identify:", "  detrend: linear\nidentify:"))
    r = flexid_cli("ingest", "rec.yaml", "--quiet", cwd=tmp_path)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    summary = json.loads((tmp_path / "runs/rec/ingest/summary.json").read_text())

    def numbers(v):
        if isinstance(v, dict):
            return [x for w in v.values() for x in numbers(w)]
        if isinstance(v, list):
            return [x for w in v for x in numbers(w)]
        return [v] if isinstance(v, float) else []

    out = summary["channels"]["out"]
    assert all(math.isfinite(x) for x in numbers(out)) and out["std"] > 0 and 0 <= out["coherence_in_band"] <= 1
    scaled = np.asarray(y) * 1e49
    k = np.arange(scaled.size, dtype=float)
    want = scaled - np.polyval(np.polyfit(k, scaled, 1), k)
    got = read_mcap_record(tmp_path / "runs/rec/ingest/signals.mcap")["out"]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * 1e50)


def test_a_missing_nested_field_lists_the_fields_where_the_path_stops(workdir):
    t, u, y = _signals()
    write_json_messages(workdir / "bad.mcap", "/rig", [{"u": a, "tip pos": {"x": b, "z": 0.0}} for a, b in zip(u, y)])
    _config(workdir, path="bad.mcap", extra="", u='topic: /rig, field: "u"', y="topic: /rig, field: '[\"tip pos\"].y'")
    _bad(workdir, "bad.mcap", "no such field in message 0", "'tip pos' has: x, z")


def test_a_json_boolean_is_named_as_json_writes_it(workdir):
    t, u, y = _signals()
    write_json_messages(workdir / "bad.mcap", "/rig", [{"u": a, "y": True} for a in u])
    _config(workdir, path="bad.mcap", extra="", u='topic: /rig, field: "u"', y='topic: /rig, field: "y"')
    _bad(workdir, "bad.mcap", "'true' is not a number")


def test_a_json_boolean_is_no_time_either(workdir):
    """float(True) is 1.0: a time field of true was read as 1 s in every message (then "timestamps that do not
    increase"); it is named as a time field that is not a number, as a channel's true is."""
    t, u, y = _signals()
    write_json_messages(workdir / "bad.mcap", "/rig", [{"t": True, "u": a, "y": b} for a, b in zip(u, y)])
    _config(workdir, path="bad.mcap", extra="time: t", u='topic: /rig, field: "u"', y='topic: /rig, field: "y"')
    _bad(workdir, "bad.mcap", "topic '/rig', message 0: no numeric time field 't'")


def test_an_index_into_a_mat_struct_says_it_is_a_struct(workdir):
    import scipy.io

    t, u, y = _signals()
    scipy.io.savemat(workdir / "bad.mat", {"u": u, "logsout": {"tip": y, "hub": y}})
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u="variable: u", y='variable: "logsout[1]"')
    _bad(workdir, "bad.mat", "'logsout[1]': a struct, not a matrix", "tip, hub")


def test_a_struct_array_is_named_as_one_and_its_elements_can_be_picked(workdir):
    """A MATLAB struct array (run(1).tip, run(2).tip) asked for run.tip names it and how to pick an element
    (it said "there is: none (not a struct)"); run[1].tip reads the second element's field."""
    import scipy.io

    t, u, y = _signals()
    runs = np.zeros((2,), dtype=[("u", object), ("tip", object)])
    runs[0]["u"], runs[0]["tip"] = np.asarray(u), np.asarray(y)
    runs[1]["u"], runs[1]["tip"] = np.asarray(u), 2 * np.asarray(y)
    scipy.io.savemat(workdir / "bad.mat", {"run": runs})
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "run[0].u"', y='variable: "run.tip"')
    _bad(workdir, "bad.mat", "'run.tip': 'run' is a struct array of 2 elements", "run[k].tip")
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "run[0].u"', y='variable: "run[2].tip"')
    _bad(workdir, "bad.mat", "'run[2]': element 2 does not exist (the struct array has 2)")
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "run[0].u"', y='variable: "run"')
    _bad(workdir, "bad.mat", "variable 'run' is a struct array of 2 elements; name one: run[k].field")
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "run[0].u"', y='variable: "run[1]"')
    _bad(workdir, "bad.mat", "variable 'run[1]' is a struct (its fields: u, tip); name a field: run[1].field")
    from flexid.ingest.mat import read_mat
    from flexid.settings import load_config

    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "run[0].u"', y='variable: "run[1].tip"')
    cfg, _ = load_config(workdir / "rec.yaml")
    raw = read_mat(workdir / "bad.mat", cfg.ingest.estimation)
    np.testing.assert_array_equal(raw.channels["out"], 2 * np.asarray(y))


def _struct_array(shape, **fields):
    """A MATLAB struct array of ``shape`` for savemat: ``fields`` name -> a function of the element's index."""
    out = np.zeros(shape, dtype=[(name, object) for name in fields])
    for idx in np.ndindex(*shape):
        for name, value in fields.items():
            out[idx][name] = np.asarray(value(idx))
    return out


def test_a_quoted_field_on_a_struct_array_names_the_array_and_the_spelling(workdir):
    """run['tip'] (a field quoted as flexid.ingest.field_path allows) on a struct array said "'run['tip']' is a
    struct array of 2 elements; name one: run['tip'][k].tip": the array is run, the spelling run[k].tip."""
    import scipy.io

    t, u, y = _signals()
    scipy.io.savemat(workdir / "bad.mat", {"run": _struct_array((2,), u=lambda i: u, tip=lambda i: y)})
    for spec in ("\"run['tip']\"", "'run[\"tip\"]'"):
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "run[0].u"', y=f"variable: {spec}")
        _bad(workdir, "bad.mat", ": 'run' is a struct array of 2 elements; name one: run[k].tip (k from 0)")


def test_element_0_of_a_one_element_struct_array_is_read(workdir):
    """loadmat(simplify_cells=True) squeezes a 1 × 1 struct array to a plain struct, and run[0].tip said "a struct,
    not a matrix": in MATLAB a struct is a 1 × 1 struct array (run(1).tip is run.tip), so run[0] reads the struct
    (a plain struct's too); run[1] says that element 0 is the only one."""
    import scipy.io

    from flexid.ingest.mat import read_mat
    from flexid.settings import load_config

    t, u, y = _signals()
    scipy.io.savemat(workdir / "bad.mat", {"run": _struct_array((1,), u=lambda i: u, tip=lambda i: y),
                                           "logsout": {"tip": 3 * np.asarray(y)}})
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "run[0].u"', y='variable: "run[0].tip"')
    raw = read_mat(workdir / "bad.mat", load_config(workdir / "rec.yaml")[0].ingest.estimation)
    np.testing.assert_array_equal(raw.channels["out"], np.asarray(y))
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "run.u"', y='variable: "logsout[0].tip"')
    raw = read_mat(workdir / "bad.mat", load_config(workdir / "rec.yaml")[0].ingest.estimation)
    np.testing.assert_array_equal(raw.channels["out"], 3 * np.asarray(y))
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "run[0].u"', y='variable: "run[1].tip"')
    _bad(workdir, "bad.mat", "'run[1]': a struct, not a matrix (its fields: u, tip); name a field: run.field (a struct "
         "is a 1 × 1 struct array: run[0] is the struct itself, MATLAB's run(1))")


def test_a_cell_array_is_named_as_one_and_its_cells_can_be_picked(workdir):
    """A cell array whose first cell is a struct (loadmat(simplify_cells=True) makes it a list, as a struct array)
    was called "a struct array of 2 elements; name one: c[k].tip": it is a cell array, its cells c[k] (MATLAB's
    c{k+1}), a struct cell's field c[k].tip; a cell array of structs of the same fields is one too."""
    import scipy.io

    from flexid.ingest.mat import read_mat
    from flexid.settings import load_config

    t, u, y = _signals()
    c, same = np.empty((2,), dtype=object), np.empty((2,), dtype=object)
    c[0], c[1] = {"tip": np.asarray(y)}, np.asarray(u)
    same[0], same[1] = {"tip": np.asarray(y)}, {"tip": 2 * np.asarray(y)}
    scipy.io.savemat(workdir / "bad.mat", {"c": c, "same": same})
    hint = "name a cell: {0}[k] (k from 0: MATLAB's {0}{{k+1}})"
    for name in ("c", "same"):
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "c[1]"', y=f'variable: "{name}.tip"')
        _bad(workdir, "bad.mat", f"'{name}.tip': '{name}' is a cell array of 2 cells, not a struct array; "
             f"{hint.format(name)}, a field of a struct cell: {name}[k].tip")
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "c[1]"', y=f'variable: "{name}"')
        _bad(workdir, "bad.mat", f"variable '{name}' is a cell array of 2 cells; {hint.format(name)}")
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "c[1]"', y='variable: "c[2]"')
    _bad(workdir, "bad.mat", "'c[2]': cell 2 does not exist (the cell array has 2)")
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "c[1]"', y='variable: "same[1].tip"')
    raw = read_mat(workdir / "bad.mat", load_config(workdir / "rec.yaml")[0].ingest.estimation)
    np.testing.assert_array_equal(raw.channels["u"], np.asarray(u))
    np.testing.assert_array_equal(raw.channels["out"], 2 * np.asarray(y))


def test_a_2d_struct_array_is_named_by_its_shape_and_its_elements_can_be_picked(workdir):
    """A 2 × 3 struct array said "no variable 'grid.tip' (there is: none (not a struct))": it is named a 2 × 3
    struct array, and grid[i][j].tip reads MATLAB's grid(i+1, j+1).tip."""
    import scipy.io

    from flexid.ingest.mat import read_mat
    from flexid.settings import load_config

    t, u, y = _signals()
    grid = _struct_array((2, 3), u=lambda ij: u, tip=lambda ij: (10 * ij[0] + ij[1]) * np.asarray(y))
    scipy.io.savemat(workdir / "bad.mat", {"grid": grid})
    shape = "i from 0 to 1, j from 0 to 2: MATLAB's grid(i+1, j+1)"
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "grid[0][0].u"', y='variable: "grid.tip"')
    _bad(workdir, "bad.mat", f"'grid.tip': 'grid' is a 2 × 3 struct array; name one element: grid[i][j].tip ({shape})")
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "grid[0][0].u"', y='variable: "grid"')
    _bad(workdir, "bad.mat", f"variable 'grid' is a 2 × 3 struct array; name one element: grid[i][j].field ({shape})")
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "grid[0][0].u"', y='variable: "grid[2]"')
    _bad(workdir, "bad.mat", "'grid[2]': row 2 does not exist (the struct array is 2 × 3)")
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "grid[0][0].u"', y='variable: "grid[1][2].tip"')
    raw = read_mat(workdir / "bad.mat", load_config(workdir / "rec.yaml")[0].ingest.estimation)
    np.testing.assert_array_equal(raw.channels["out"], 12 * np.asarray(y))


def test_a_matrix_index_past_its_end_says_how_the_matrix_was_read(workdir):
    """name[k] of a matrix wider than tall reads row k (a row per channel): past the end, the message says so,
    with the matrix's shape, instead of counting the columns of the transposed matrix."""
    import scipy.io

    t, u, y = _signals()
    scipy.io.savemat(workdir / "bad.mat", {"wide": np.vstack([u, y]), "tall": np.column_stack([u, y])})
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "wide[0]"', y='variable: "wide[2]"')
    _bad(workdir, "bad.mat", f"'wide[2]': row 2 does not exist (the matrix is 2 × {len(u)}, wider than tall: "
         f"taken as 2 channel rows of {len(u)} samples)")
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "tall[0]"', y='variable: "tall[2]"')
    _bad(workdir, "bad.mat", f"'tall[2]': column 2 does not exist (the matrix is {len(u)} × 2: 2 columns)")


def test_times_in_ms_read_as_seconds_are_warned_about(tmp_path):
    """A time column in ms with time_scale left at 1: Ts = 10 s is legal but implausible for a rig; it is said,
    naming time_scale (and not said for the same record in seconds)."""
    t, u, y = _signals()
    for scale, warned in ((1000.0, True), (1.0, False)):
        _csv(tmp_path / "rec.csv", [f"{a * scale!r},{b!r},{c!r}" for a, b, c in zip(t, u, y)])
        _config(tmp_path)
        r = runner.invoke(app, ["ingest", str(tmp_path / "rec.yaml"), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
        assert r.exit_code == 0, r.output
        assert ("time_scale: 0.001" in r.output) == warned, r.output


@pytest.mark.parametrize("comment, delimiter", [("-", "comma"), ("1", "comma"), (".", "auto"), (",", "comma"),
                                                (";", "semicolon"), ("e", "comma"), ("N", "auto")])
def test_a_comment_character_that_can_be_part_of_a_data_line_is_refused(tmp_path, comment, delimiter):
    """A line is cut at its comment character: '-' or '.' inside a number, 'e' cut -5.91e-03 to -5.91 (exit 0, values
    ×1000 off), 'N' a NaN or a name; the delimiter cut every line at its first field ("no column 'u' in the header
    (it has: t)")."""
    _csv(tmp_path / "rec.csv", _rows())
    _config(tmp_path, extra=f"time: t\n    comment: '{comment}'\n    delimiter: {delimiter}")
    r = _ingest(tmp_path)
    assert r.exit_code == 2, r.output
    assert f"ingest.estimation.comment: {comment!r} can be part of a data line" in r.output, r.output
    assert not (tmp_path / "runs").exists()


def _scipy_test_file(name: str) -> Path:
    """One of the MATLAB-written .mat files scipy installs with its tests (scipy/io/matlab/tests/data)."""
    import scipy.io.matlab

    path = Path(scipy.io.matlab.__file__).parent / "tests" / "data" / name
    if not path.is_file():
        pytest.skip(f"scipy's MATLAB-written test file {name} is not installed ({path})")
    return path


def test_a_function_handle_is_named_a_matlab_object_not_a_struct(workdir):
    """A function handle (scipy's MatlabFunction, a structured array) was taken for a struct: "variable 'sqr' is
    a struct (its fields: matlabroot, separator, sentinel, function_handle)"; it is named a MATLAB object of class
    function_handle, which only MATLAB reads. The file is MATLAB's own (scipy's test data sqr.mat)."""
    import shutil

    shutil.copy(_scipy_test_file("sqr.mat"), workdir / "bad.mat")
    for spec in ("sqr", "sqr.function_handle", "sqr[0]"):
        # y another place of the object (two channels on one place are refused before the file is read)
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u=f'variable: "{spec}"', y='variable: "sqr.separator"')
        out = _bad(workdir, "bad.mat", f"variable {spec!r}: 'sqr' is a MATLAB object of class function_handle, "
                   "which cannot be read outside MATLAB")
        assert "fields" not in out and "matlabroot" not in out, out


def test_a_matlab_object_such_as_simulinks_output_is_named_by_its_class(tmp_path):
    """Simulink's save('run.mat', 'out') writes a Simulink.SimulationOutput, a MATLAB (MCOS) object scipy loads as
    a MatlabOpaque (a structured array of fields s0, s1, s2, arr): 'out.logsout' said "(there is: s0, s1, s2,
    arr)". scipy cannot write one, so the loaded value is built here as loadmat builds it (the class name in s2)."""
    from scipy.io.matlab import MatlabOpaque

    from flexid.errors import DataError
    from flexid.ingest.mat import _pick, _simplify

    raw = np.empty((), dtype=[("s0", object), ("s1", object), ("s2", object), ("arr", object)])
    raw[()] = (b"out", b"MCOS", b"Simulink.SimulationOutput", np.arange(6, dtype=np.uint32))
    data = {"out": _simplify(MatlabOpaque(raw)), "s": {"out": _simplify(MatlabOpaque(raw))}}
    for spec, base in (("out", "out"), ("out.logsout", "out"), ("out[0].tip", "out"), ("s.out.tip", "s.out")):
        with pytest.raises(DataError) as e:
            _pick(tmp_path / "rec.mat", data, spec)
        msg = str(e.value)
        assert f"variable {spec!r}: {base!r} is a MATLAB object of class Simulink.SimulationOutput, which cannot be " \
               "read outside MATLAB" in msg and "s0, s1" not in msg, msg
        assert "logsout{1}.Values.Data" in msg and "-v7" in msg, msg


def test_a_struct_with_no_fields_is_named_as_one(workdir):
    """A struct with no fields (MATLAB's struct(), savemat's {}) was loaded as None (simplify_cells gave {}): 'a.tip'
    said "there is: none (not a struct)", 'a' "has shape ()". It is named a struct with no fields."""
    import scipy.io

    t, u, y = _signals()
    scipy.io.savemat(workdir / "bad.mat", {"u": u, "a": {}, "b": {"x": {}}})
    for spec, said in (("a.tip", "no variable 'a.tip' ('a' is a struct with no fields)"),
                       ("a", "variable 'a' is a struct with no fields"),
                       ("b.x", "variable 'b.x' is a struct with no fields"),
                       ("b.x.tip", "no variable 'b.x.tip' ('b.x' is a struct with no fields)")):
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u="variable: u", y=f'variable: "{spec}"')
        _bad(workdir, "bad.mat", said)


def test_an_empty_struct_array_is_said_to_be_empty(workdir):
    """A 0 × 0 struct array said "'es' is a struct array of 0 elements; name one: es[k].tip (k from 0)": there is
    none to name; it is said to be empty."""
    import scipy.io

    t, u, y = _signals()
    scipy.io.savemat(workdir / "bad.mat", {"u": u, "es": np.zeros((0,), dtype=[("tip", object)])})
    for spec, said in (("es.tip", "'es.tip': 'es' is an empty struct array (0 elements): it holds no samples"),
                       ("es", "variable 'es' is an empty struct array (0 elements): it holds no samples"),
                       ("es[0].tip", "'es[0]': element 0 does not exist (the struct array is empty)")):
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u="variable: u", y=f'variable: "{spec}"')
        out = _bad(workdir, "bad.mat", said)
        assert "k from 0" not in out, out


def test_a_row_of_a_2d_cell_array_is_cells_whatever_it_holds(workdir):
    """A 2 × 2 cell array {1, 2; u, y}: its row 0 holds numbers only, yet it is a row of cells, not a matrix row:
    c[0] was read as a 2-sample channel [1, 2] and c[0][1] (MATLAB's c{1, 2}) refused as an index into a vector."""
    import scipy.io

    from flexid.ingest.mat import read_mat
    from flexid.settings import load_config

    _, u, y = (np.asarray(a) for a in _signals())
    c = np.empty((2, 2), dtype=object)
    c[0, 0], c[0, 1], c[1, 0], c[1, 1] = 1.0, 2.0, u, y
    scipy.io.savemat(workdir / "bad.mat", {"c": c})
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "c[1][0]"', y='variable: "c[1][1]"')
    raw = read_mat(workdir / "bad.mat", load_config(workdir / "rec.yaml")[0].ingest.estimation)
    np.testing.assert_array_equal(raw.channels["u"], u)
    np.testing.assert_array_equal(raw.channels["out"], y)
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "c[1][0]"', y='variable: "c[0]"')
    _bad(workdir, "bad.mat", "variable 'c[0]' is a cell array of 2 cells; name a cell: c[0][k] (k from 0)")


def test_an_empty_cell_array_is_said_to_be_empty(workdir):
    """e = {} was read as an empty matrix: "the variables differ in length: u 800, out 0"."""
    import scipy.io

    _, u, _ = (np.asarray(a) for a in _signals())
    scipy.io.savemat(workdir / "bad.mat", {"u": u, "e": np.empty((0,), dtype=object)})
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "u"', y='variable: "e"')
    _bad(workdir, "bad.mat", "variable 'e' is an empty cell array: it holds no samples")


def test_a_cell_array_of_signals_is_read_cell_by_cell(workdir):
    """A cell array of vectors ({u(:), y(:)}, {t, u, y}, a struct's {u, y}, {u, struct('tip', y)}, a 2 × 2 one)
    could not be read: sig[0] said "is not numeric (ndarray)", data[1] "row 1 does not exist (the matrix is 1 × 3",
    c[1].tip and s.sig[1] failed. c[k] is cell k (MATLAB's c{k+1}), a struct cell takes .field; a cell array of
    numbers is still read as a matrix."""
    import scipy.io

    from flexid.ingest.mat import read_mat
    from flexid.settings import load_config

    t, u, y = (np.asarray(a) for a in _signals())
    col = lambda v: v[:, None]  # noqa: E731 (MATLAB's u(:))
    sig, data, c, grid = (np.empty(shape, dtype=object) for shape in ((2,), (1, 3), (2,), (2, 2)))
    sig[0], sig[1] = col(u), col(y)
    data[0, 0], data[0, 1], data[0, 2] = t, u, y
    c[0], c[1] = col(u), {"tip": col(y)}
    for i, j in np.ndindex(2, 2):
        grid[i, j] = (10 * i + j) * y
    nums = np.empty((3,), dtype=object)
    nums[:] = [1.0, 2.0, 3.0]
    scipy.io.savemat(workdir / "bad.mat", {"sig": sig, "data": data, "c": c, "s": {"sig": sig.copy()}, "grid": grid,
                                           "nums": nums, "u3": u[:3]})
    for spec_u, spec_y, want_u, want_y in (("sig[0]", "sig[1]", u, y), ("data[1]", "data[2]", u, y),
                                           ("c[0]", "c[1].tip", u, y), ("s.sig[0]", "s.sig[1]", u, y),
                                           ("grid[0][0]", "grid[1][0]", 0 * y, 10 * y)):
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u=f'variable: "{spec_u}"', y=f'variable: "{spec_y}"')
        raw = read_mat(workdir / "bad.mat", load_config(workdir / "rec.yaml")[0].ingest.estimation)
        np.testing.assert_array_equal(raw.channels["u"], want_u)
        np.testing.assert_array_equal(raw.channels["out"], want_y)
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "nums"', y='variable: "u3"')
    raw = read_mat(workdir / "bad.mat", load_config(workdir / "rec.yaml")[0].ingest.estimation)
    np.testing.assert_array_equal(raw.channels["u"], [1.0, 2.0, 3.0])
    hint = "name a cell: sig[k] (k from 0: MATLAB's sig{k+1})"
    for spec, said in (("sig[2]", "'sig[2]': cell 2 does not exist (the cell array has 2)"),
                       ("sig", f"variable 'sig' is a cell array of 2 cells; {hint}"),
                       ("sig.tip", f"'sig.tip': 'sig' is a cell array of 2 cells, not a struct array; {hint}"),
                       ("grid", "variable 'grid' is a 2 × 2 cell array; name a cell: grid[i][j] (i from 0 to 1, j "
                                "from 0 to 1: MATLAB's grid{i+1, j+1})"),
                       ("grid[2]", "'grid[2]': row 2 does not exist (the cell array is 2 × 2)")):
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u='variable: "sig[0]"', y=f'variable: "{spec}"')
        _bad(workdir, "bad.mat", said)


def test_a_matlab_style_index_is_translated_to_flexids(workdir):
    """logsout.signals(1).values and signals{1}.values (MATLAB's 1-based indices) said only "is not a name, name[k]
    or struct.field": flexid's indices are 0-based in square brackets, and the message gives the translation."""
    import scipy.io

    t, u, y = _signals()
    scipy.io.savemat(workdir / "bad.mat", {"u": u})
    for spec, said in (("logsout.signals(1).values", "logsout.signals[0].values"),
                       ("logsout.signals{2}.values", "logsout.signals[1].values"),
                       ("grid(2, 3).tip", "grid[1][2].tip"), ("data(:, 2)", None)):
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u="variable: u", y=f'variable: "{spec}"')
        out = _bad(workdir, "bad.mat", f"variable {spec!r} is not a name, name[k] or struct.field")
        if said:
            assert f"flexid's indices are 0-based, in square brackets: {said} (MATLAB's {spec})" in out, out


def test_an_index_into_a_vector_says_it_is_a_vector(workdir):
    """An N × 1 column (squeezed to a vector on loading) indexed as a matrix, out.tip.Values.Data[1], said "the
    matrix is 1 × 800, wider than tall": it is a vector of N samples, named without an index (x[0] still reads it)."""
    import scipy.io

    t, u, y = _signals()
    scipy.io.savemat(workdir / "bad.mat", {"u": u, "out": {"tip": {"Values": {"Data": np.asarray(y)[:, None]}}}})
    spec = "out.tip.Values.Data[1]"
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u="variable: u", y=f'variable: "{spec}"')
    out = _bad(workdir, "bad.mat", f"{spec!r}: 'out.tip.Values.Data' is a vector of {N} samples, not a matrix; "
               "name it without an index: out.tip.Values.Data")
    assert "wider than tall" not in out, out


def _write_mat73_refs(path: Path, u, y) -> None:
    """A v7.3 file as MATLAB writes struct arrays and cell arrays: datasets of HDF5 references into #refs#
    (run(1..2).tip, sig = {u, y}), beside a plain vector u."""
    import h5py

    with h5py.File(path, "w", userblock_size=512) as f:
        f.create_dataset("u", data=np.asarray(u)[None, :]).attrs["MATLAB_class"] = np.bytes_("double")
        refs = f.create_group("#refs#")
        a, b = (refs.create_dataset(n, data=np.asarray(v)[None, :]) for n, v in (("a", y), ("b", u)))
        run = f.create_group("run")
        run.attrs["MATLAB_class"] = np.bytes_("struct")
        run.create_dataset("tip", data=np.array([[a.ref], [a.ref]]), dtype=h5py.ref_dtype)
        sig = f.create_dataset("sig", data=np.array([[b.ref], [a.ref]]), dtype=h5py.ref_dtype)
        sig.attrs["MATLAB_class"] = np.bytes_("cell")
    head = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Wed Dec 23 12:00:00 2026 HDF5 schema 1.00 ."
    with open(path, "r+b") as f:
        f.write(head.ljust(116, b" ") + b"\0" * 8 + b"\x00\x02" + b"IM")


def test_a_v73_struct_array_and_cell_array_are_read_as_matlab_writes_them(workdir):
    """v7.3's struct arrays and cell arrays (HDF5 references into #refs#, laid out here by hand as MATLAB does) were
    named unread, with save(..., '-v7') as the way out: run[1].tip and sig[0] are read, through the CLI."""
    pytest.importorskip("h5py")
    t, u, y = _signals()
    _write_mat73_refs(workdir / "rec.mat", u, y)
    for u_spec, y_spec in (("u", "run[1].tip"), ("sig[0]", "sig[1]"), ("sig[0]", "run[0].tip")):
        _config(workdir, path="rec.mat", extra="sample_time: 0.01", u=f'variable: "{u_spec}"', y=f'variable: "{y_spec}"')
        result = _ingest(workdir)
        assert result.exit_code == 0, (u_spec, y_spec, result.output)
        channels = json.loads((workdir / "runs" / "rec" / "ingest" / "summary.json").read_text())["channels"]
        assert (channels["u"]["min"], channels["out"]["max"], channels["out"]["mean"]) == (min(u), max(y), np.mean(y))


def test_a_v73_matlab_object_is_named_by_its_class(workdir):
    """An MCOS object in a v7.3 file (Simulink's ``out``: a uint32 dataset MATLAB marks MATLAB_object_decode) was read
    as its numbers, or named "not a struct" below it; it is named a MATLAB object of its class, with how to save its
    signals, as in a v5 file."""
    h5py = pytest.importorskip("h5py")
    t, u, y = _signals()
    with h5py.File(workdir / "bad.mat", "w", userblock_size=512) as f:
        f.create_dataset("u", data=np.asarray(u)[None, :]).attrs["MATLAB_class"] = np.bytes_("double")
        out = f.create_dataset("out", data=np.array([[3707764736, 2, 1, 1, 1, 1]], dtype=np.uint32))
        out.attrs["MATLAB_class"] = np.bytes_("Simulink.SimulationOutput")
        out.attrs["MATLAB_object_decode"] = np.int32(3)
    for spec in ("out", "out.logsout"):
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u="variable: u", y=f'variable: "{spec}"')
        _bad(workdir, "bad.mat", f"variable {spec!r}: 'out' is a MATLAB object of class Simulink.SimulationOutput, "
             "which cannot be read outside MATLAB; save its signals as arrays", "out.logsout{1}.Values.Data")


def test_a_v73_function_handle_or_enumeration_is_named_a_matlab_object_as_in_v5(workdir):
    """MATLAB saves a function handle in v7.3 as a group (MATLAB_class function_handle) of a struct of its text, an
    enumeration array as a group (MATLAB_object_decode 3) of its value indices; both were read as structs ("'f' is
    a struct (its fields: function_handle)", ``gear.ValueIndices`` indices taken for samples). They are named MATLAB
    objects of their class, as scipy's MatlabFunction and MatlabOpaque are in a v5 file."""
    h5py = pytest.importorskip("h5py")
    t, u, y = _signals()
    with h5py.File(workdir / "bad.mat", "w", userblock_size=512) as f:
        f.create_dataset("u", data=np.asarray(u)[None, :]).attrs["MATLAB_class"] = np.bytes_("double")
        fh = f.create_group("f")
        fh.attrs["MATLAB_class"], fh.attrs["MATLAB_object_decode"] = np.bytes_("function_handle"), np.int32(1)
        inner = fh.create_group("function_handle")
        inner.attrs["MATLAB_class"] = np.bytes_("struct")
        name = inner.create_dataset("function", data=np.array([[ord(c)] for c in "sin"], dtype=np.uint16))
        name.attrs["MATLAB_class"] = np.bytes_("char")
        gear = f.create_group("gear")
        gear.attrs["MATLAB_class"], gear.attrs["MATLAB_object_decode"] = np.bytes_("Gear"), np.int32(3)
        gear.create_dataset("ValueIndices", data=np.arange(len(u), dtype=np.uint32)[:, None] % 3)
    for spec, said in (("f", "class function_handle, which cannot be read outside MATLAB (a function handle holds "
                              "no samples)"),
                       ("f.function_handle.function", "class function_handle"),
                       ("gear.ValueIndices", "class Gear, which cannot be read outside MATLAB; save its signals as "
                                             "arrays")):
        _config(workdir, path="bad.mat", extra="sample_time: 0.01", u="variable: u", y=f'variable: "{spec}"')
        _bad(workdir, "bad.mat", f"variable {spec!r}: '{spec.split('.')[0]}' is a MATLAB object of {said}")


def test_a_v73_cell_that_holds_itself_is_named_not_a_traceback(workdir):
    """A v7.3 file written by hand whose cell references the cell array that holds it: following the references
    never ended (RecursionError, a traceback). The file is named unreadable, and why."""
    h5py = pytest.importorskip("h5py")
    t, u, y = _signals()
    with h5py.File(workdir / "bad.mat", "w", userblock_size=512) as f:
        f.create_dataset("u", data=np.asarray(u)[None, :]).attrs["MATLAB_class"] = np.bytes_("double")
        c = f.create_dataset("c", shape=(2, 1), dtype=h5py.ref_dtype)
        c.attrs["MATLAB_class"] = np.bytes_("cell")
        c[0, 0] = c[1, 0] = f["u"].ref
        c[1, 0] = c.ref
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u="variable: u", y='variable: "c[0]"')
    _bad(workdir, "bad.mat: not a readable MATLAB v7.3 file (its references nest without end")


def test_a_variable_no_channel_names_is_not_read(workdir):
    """Only the variables the config names are read from a .mat file (a Simulink log holds many): one that cannot be
    read (a cell that holds itself, beside u and y) no longer stops the recording's read."""
    h5py = pytest.importorskip("h5py")
    t, u, y = _signals()
    with h5py.File(workdir / "rec.mat", "w", userblock_size=512) as f:
        for name, v in (("u", u), ("y", y)):
            f.create_dataset(name, data=np.asarray(v)[None, :]).attrs["MATLAB_class"] = np.bytes_("double")
        junk = f.create_dataset("junk", shape=(1, 1), dtype=h5py.ref_dtype)
        junk.attrs["MATLAB_class"] = np.bytes_("cell")
        junk[0, 0] = junk.ref
    _config(workdir, path="rec.mat", extra="sample_time: 0.01", u="variable: u", y='variable: "y"')
    result = _ingest(workdir)
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("y_refs, said", [(3, "tip: 2, y: 3"), (0, "tip: 2, y: {n} numbers")])
def test_a_v73_struct_array_whose_fields_differ_in_shape_is_named(workdir, y_refs, said):
    """A v7.3 struct array written by hand whose fields are not references of one shape: a longer field's last
    elements were dropped unsaid (run[2].y "does not exist"), a field of numbers was "TypeError: Accessing a group
    is done with bytes or str". The file is named unreadable, with each field's shape."""
    h5py = pytest.importorskip("h5py")
    t, u, y = _signals()
    with h5py.File(workdir / "bad.mat", "w", userblock_size=512) as f:
        f.create_dataset("u", data=np.asarray(u)[None, :]).attrs["MATLAB_class"] = np.bytes_("double")
        a = f.create_group("#refs#").create_dataset("a", data=np.asarray(y)[None, :])
        run = f.create_group("run")
        run.attrs["MATLAB_class"] = np.bytes_("struct")
        run.create_dataset("tip", data=np.array([[a.ref], [a.ref]]), dtype=h5py.ref_dtype)
        if y_refs:
            run.create_dataset("y", data=np.array([[a.ref]] * y_refs), dtype=h5py.ref_dtype)
        else:
            run.create_dataset("y", data=np.asarray(y)[None, :])
    _config(workdir, path="bad.mat", extra="sample_time: 0.01", u="variable: u", y='variable: "run[1].tip"')
    _bad(workdir, f"bad.mat: not a readable MATLAB v7.3 file (ValueError: the fields of struct array /run are not "
         f"references of one shape ({said.format(n=len(y))}))")


def test_a_bad_cell_of_nul_bytes_is_cut_short_and_named_as_such(workdir):
    """A logger's power loss leaves its file's last cluster NUL bytes (32 kB here): the bad-cell message printed the
    cell whole, 131 kB of '\\x00' escapes. It is cut as a header name is, its length said, and NUL bytes named."""
    rows = ["t,u,y", *_rows()]
    (workdir / "rec.csv").write_bytes(("\n".join(rows) + "\n").encode() + b"\x00" * 32768)
    _config(workdir)
    out = _bad(workdir, f"line {len(rows) + 1}, column 0 ('t'): '\\x00\\x00", "(32768 characters)' is not a number",
               "NUL bytes are a part of the file never written")
    assert len(out) < 600, len(out)


def test_excels_delimiter_line_is_named_as_such(workdir):
    """A 'sep=;' first line (Excel's delimiter hint, which some exporters write) was taken for the header: "no column
    'u' in the header (it has: sep=, )" or "column 2 does not exist (the file has 2 columns)". It is named, with the
    way out."""
    rows = [r.replace(",", ";") for r in _rows()]
    (workdir / "rec.csv").write_text("\n".join(["sep=;", "t;u;y", *rows]) + "\n")
    _config(workdir)
    out = _bad(workdir, "rec.csv: line 1 is Excel's delimiter line 'sep=;'", "make it a comment ('# sep=;')")
    assert "in the header" not in out


def test_header_stamps_a_publisher_never_set_are_named_so(workdir):
    """A ROS node that publishes JointState without stamping it leaves every header.stamp at 0: with timestamps:
    header that was only "duplicate timestamp: 0.0 s after 0.0 s ... (799 such step(s))"; it now says that every
    time is the same, which the file does not set, and to use the log time."""
    from ingest_fixtures import ROS2_JOINT_STATE
    from mcap_ros2.writer import Writer

    t, u, y = _signals()
    with open(workdir / "bag.mcap", "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("sensor_msgs/msg/JointState", ROS2_JOINT_STATE)
        for k, (a, b) in enumerate(zip(u, y)):
            msg = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}, "name": ["tip"], "position": [b],
                   "velocity": [], "effort": [a]}
            w.write_message("/js", schema, msg, log_time=10**18 + k * 10**6, publish_time=10**18 + k * 10**6)
        w.finish()
    _config(workdir, path="bag.mcap", extra="timestamps: header", u='topic: /js, field: "effort[0]"',
            y='topic: /js, field: "position[0]"')
    _bad(workdir, "duplicate timestamp", f"{len(t) - 1} such step(s); every time is 0.0 s: the file does not set its "
         "header times", "use timestamps: log_time")


@pytest.mark.parametrize("cell", ["1.#QNAN", "-1.#INF", "0.25#glitch", "7#"])
def test_a_comment_character_inside_a_cell_is_named_not_cut(workdir, cell):
    """pandas' parser cuts a cell at its comment character: MSVC's NaN, 1.#QNAN, was read as 1 and 0.25#glitch as
    0.25, silently (helper-68's hostile pass). A comment starts a line or follows a blank or the delimiter."""
    rows = _rows()
    rows[699] = rows[699].rsplit(",", 1)[0] + "," + cell
    _csv(workdir / "rec.csv", rows)
    _config(workdir)
    _bad(workdir, "rec.csv", "line 701", f"'{cell}' holds the comment character '#' inside a cell")


def test_comment_lines_and_comments_after_a_blank_still_read(tmp_path):
    rows = _rows()
    rows[10] += "  # the rig paused"
    _csv(tmp_path / "rec.csv", ["# logged by the DAQ", *rows])
    _config(tmp_path)
    r = _ingest(tmp_path)
    assert r.exit_code == 0, r.output


@pytest.mark.parametrize("header", ["t,u", "t,u,y,extra"])
def test_a_header_that_names_another_number_of_columns_is_refused(workdir, header):
    """A header of two names over rows of three fields was read as the first two columns, the third dropped with
    a pandas warning only; a header of four names was taken silently."""
    _csv(workdir / "rec.csv", _rows(), header=header)
    _config(workdir, extra="sample_time: 0.01", u="column: 0", y="column: 1")
    _bad(workdir, "rec.csv", f"line 1 (the header) names {len(header.split(','))} columns, but line 2, the first data "
                             f"line, has 3 fields")
