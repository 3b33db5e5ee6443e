"""A recording config used the wrong way is told so, naming the key: found by the hostile pass on the
ingest surface (a simulated beam nothing reads, a simulate section silently ignored, a trim message
that said "stop None s", the documented command that writes configs/recording.yaml's CSV)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from flexid.cli import app
from flexid.settings import parse_yaml, validate_config

REPO = Path(__file__).resolve().parents[1]
runner = CliRunner()

CONFIG = """name: rec
ingest:
  estimation:
    path: rec.csv
    time: t
    {extra}
    channels:
      u: {{column: u}}
      out: {{column: "y"}}
identify:
  input: u
  output: out
  orders: [2]
"""


def _recording(tmp: Path, extra: str = "") -> Path:
    rng = np.random.default_rng(5)
    u = np.repeat(rng.choice([-1.0, 1.0], size=201), 4)[:800]
    y = np.convolve(u, [0.0, 0.5, 0.3, 0.1])[:800] + 1e-3 * rng.standard_normal(800)
    rows = [f"{0.01 * k!r},{float(a)!r},{float(b)!r}" for k, (a, b) in enumerate(zip(u, y))]
    (tmp / "rec.csv").write_text("\n".join(["t,u,y", *rows]) + "\n")
    cfg = tmp / "rec.yaml"
    cfg.write_text(CONFIG.format(extra=extra))
    return cfg


def test_simulate_on_a_recording_config_is_refused_and_writes_nothing(tmp_path):
    cfg = _recording(tmp_path)
    r = runner.invoke(app, ["simulate", str(cfg), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert r.exit_code == 2, r.output
    assert "rec.yaml" in r.output and "ingest" in r.output and "flexid ingest" in r.output
    assert not (tmp_path / "runs" / "rec" / "simulate").exists()


def test_a_simulate_section_beside_ingest_warns_that_it_is_ignored():
    text = CONFIG.format(extra="").replace("path: rec.csv", "path: rec.csv") + "simulate: {sections: 6}\n"
    config = validate_config(parse_yaml(text))
    assert any(w.startswith("simulate: ignored") for w in config.warnings("ingest")), config.warnings("ingest")
    # without a simulate section, nothing to say
    assert not validate_config(parse_yaml(CONFIG.format(extra=""))).warnings("ingest")


def test_a_trim_that_keeps_no_sample_names_start_and_time_scale_and_the_times(tmp_path):
    # times in s read as ms (time_scale 0.001): the record spans 0-0.00799 s, start 0.5 s keeps nothing
    _recording(tmp_path, extra="time_scale: 0.001\n    start: 0.5")
    r = runner.invoke(app, ["ingest", str(tmp_path / "rec.yaml"), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert r.exit_code == 2, r.output
    assert "rec.csv" in r.output and "start: 0.5 s" in r.output and "time_scale: 0.001" in r.output, r.output
    assert "0 to 0.00799 s" in r.output and "None" not in r.output, r.output


def test_the_command_that_writes_the_example_recording_runs_as_documented(tmp_path):
    """configs/recording.yaml says: python tests/ingest_fixtures.py configs/ writes its CSV."""
    proc = subprocess.run([sys.executable, str(REPO / "tests" / "ingest_fixtures.py"), str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    csv = tmp_path / "recordings" / "rig-prbs.csv"
    assert proc.stdout.strip() == str(csv)
    assert csv.read_bytes().split(b"\r\n")[2] == b"time,torque,encoder,tip"


def test_a_binary_file_read_as_text_gets_a_short_message(tmp_path):
    _recording(tmp_path)
    (tmp_path / "rec.csv").write_bytes(bytes(1_000_000))  # one 1 MB "header line" of NUL bytes
    r = runner.invoke(app, ["ingest", str(tmp_path / "rec.yaml"), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert r.exit_code == 2, r.output[:500]
    assert "rec.csv" in r.output and "no column 'u' in the header" in r.output
    assert len(r.output) < 400, f"{len(r.output)} characters"  # was the whole line: 4 MB of \x00 escapes
    assert "characters)" in r.output  # the name cut, its length said


def test_a_pipe_given_as_the_recording_is_refused_without_blocking(tmp_path):
    import os

    _recording(tmp_path)
    (tmp_path / "rec.csv").unlink()
    os.mkfifo(tmp_path / "rec.csv")  # opening it for reading would wait for a writer
    r = runner.invoke(app, ["ingest", str(tmp_path / "rec.yaml"), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert r.exit_code == 2 and "rec.csv: not a regular file" in r.output, r.output


STOP_WHILE_READING = """
import os, signal, sys
import flexid.cli
import flexid.stages.ingest as ingest

real_prepare = ingest.prepare


def prepare(ctx):  # the signal arrives while the recordings are read, before the run folder is locked
    os.kill(os.getpid(), signal.SIGTERM)
    return real_prepare(ctx)


ingest.prepare = prepare
if __name__ == "__main__":  # not in the plot processes, which import the main module
    sys.argv = ["flexid", *sys.argv[1:]]
    flexid.cli.main()
"""


def test_a_stop_while_the_recordings_are_read_says_no_stage_ran(tmp_path):
    _recording(tmp_path)
    (tmp_path / "probe.py").write_text(STOP_WHILE_READING)
    proc = subprocess.run([sys.executable, "probe.py", "ingest", "rec.yaml", "--runs-dir", "runs"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120, env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 130, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines == ["interrupted: no stage was running; the artifacts are as last committed"], proc.stderr
    assert not (tmp_path / "runs").exists()


def test_an_adapt_section_on_a_recording_config_is_refused_naming_adapt(tmp_path):
    """It sent the user to `flexid simulate`, which a recording config refuses: a loop with no way out."""
    cfg = _recording(tmp_path)
    cfg.write_text(cfg.read_text() + "adapt: {manoeuvres: 2}\n")
    r = runner.invoke(app, ["adapt", str(cfg), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert r.exit_code == 2, r.output
    assert "rec.yaml" in r.output and "adapt: the payload pickup is simulated on the FD beam" in r.output, r.output
    assert "flexid simulate" not in r.output


def test_the_stage_helps_tell_a_recording_user_what_they_do():
    """--help of identify, tune and evaluate speaks of a recording's channels and its model uncertainty, not only
    of the simulated torque/tip and the FD beam; CONFIG points to the recording example too."""
    def helped(name: str) -> str:
        r = runner.invoke(app, [name, "--help"], env={"COLUMNS": "400"})
        assert r.exit_code == 0, r.output
        return " ".join(r.output.split())

    identify = helped("identify")
    assert "identify.input" in identify and "identify.output" in identify and "ingest" in identify, identify
    assert "model_samples" in helped("tune") and "model_modes" in helped("tune")
    assert "model_robustness" in helped("evaluate")
    for name in ("ingest", "identify", "run", "export"):
        assert "configs/recording.yaml" in helped(name), name


def _split_recording(tmp: Path, identify_validation: str) -> Path:
    """800 samples; ingest.validation {split: 0.95} leaves 40 for validation (ARX(2): 2·2 parameters × 10 rows
    + 2 initial samples = 42 needed to validate on them)."""
    cfg = _recording(tmp)
    text = cfg.read_text().replace("identify:\n", "  validation: {split: 0.95}\nidentify:\n")
    cfg.write_text(text + f"  validation: {identify_validation}\n")
    return cfg


def test_a_validation_split_identify_does_not_read_is_said_and_not_checked(tmp_path):
    cfg = _split_recording(tmp_path, "split")
    r = runner.invoke(app, ["ingest", str(cfg), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert "warning: ingest.validation: not used by identify" in r.output, r.output
    assert "identify.validation: experiment" in r.output
    assert (tmp_path / "runs/rec/ingest/validation.mcap").is_file()


def test_a_validation_record_too_short_to_validate_on_names_what_it_needs(tmp_path):
    cfg = _split_recording(tmp_path, "experiment")
    r = runner.invoke(app, ["ingest", str(cfg), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert r.exit_code == 2, r.output
    assert "the validation record has 40 samples" in r.output and "need at least 42" in r.output, r.output
    assert "split" not in r.output.split("need at least")[0].split("the validation record")[1], r.output
    assert "warning" not in r.output


def _config_error(validation: str) -> str:
    from flexid.errors import ConfigError

    text = CONFIG.format(extra="").replace("identify:\n", f"  validation: {validation}\nidentify:\n")
    try:
        validate_config(parse_yaml(text))
    except ConfigError as exc:
        return str(exc)
    raise AssertionError("accepted")


def test_an_ingest_validation_error_names_the_key_the_user_wrote():
    """pydantic's branch tag of ingest.validation ('split' / 'recording') stays out of the key path: it said
    ingest.validation.split.split, and for a path beside split 'did you mean path? allowed: ... path ...'."""
    assert "  ingest.validation.split: must be < 1, got 1.0" in _config_error("{split: 1.0}").splitlines()
    msg = _config_error("{split: 0.5, path: rec.csv}")
    assert "ingest.validation.path: unknown key beside split" in msg and "did you mean" not in msg, msg
    assert "ingest.validation.spilt: unknown key (did you mean 'split'? allowed: split)" in _config_error(
        "{split: 0.5, spilt: 3}")
    msg = _config_error("{path: rec.csv, tme: t, channels: {u: {column: u}, out: {column: 'y'}}}")
    assert "ingest.validation.tme: unknown key (did you mean 'time'?" in msg and "split" not in msg, msg


def test_a_misspelt_key_inside_a_validation_channel_is_not_given_the_recordings_keys():
    """A key nested below ingest.validation (a channel's) is not said to be one of the recording's keys: it listed
    "allowed: channels, comment, ... path, ... time" for a channel's key; now it says what ingest.estimation says."""
    msg = _config_error("{path: rec.csv, time: t, channels: {u: {colum: u}, out: {column: 'y'}}}")
    line = next(s for s in msg.splitlines() if "ingest.validation.channels.u.colum" in s)
    assert "path" not in line and "jitter_tolerance" not in line, msg
    est = CONFIG.format(extra="").replace("u: {column: u}", "u: {colum: u}")
    try:
        validate_config(parse_yaml(est))
    except Exception as exc:  # the same key under estimation: the same allowed keys
        want = next(s for s in str(exc).splitlines() if "colum" in s).split(": ", 1)[1]
    assert line.split(": ", 1)[1] == want, (line, want)


def test_two_channels_on_one_column_are_refused_naming_both(tmp_path):
    """Two channels read from one column are one series: identify's ARX fit of it on itself came out a = -b, with a
    validation fit of 21 % and no warning, and tune then said no gains stabilise the loop (helper-68's hostile pass)."""
    cfg = _recording(tmp_path)
    cfg.write_text(cfg.read_text().replace('out: {column: "y"}', "out: {column: u}"))
    r = runner.invoke(app, ["ingest", str(cfg), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert r.exit_code == 2, r.output
    assert "rec.yaml" in r.output and "channels u and out read the same column" in r.output, r.output
    assert not (tmp_path / "runs").exists()


def test_a_validation_recording_in_another_unit_is_refused_naming_the_channel(tmp_path):
    """validation.mcap, the model and the fit take estimation's units: a validation recording whose channel was in
    mm where estimation's is in m was read as metres (schema "out [m]", a validation fit of 0.1 %), silently."""
    cfg = _recording(tmp_path)
    text = cfg.read_text().replace('out: {column: "y"}', 'out: {column: "y", unit: m}')
    validation = ('  validation:\n    path: rec.csv\n    time: t\n    channels:\n      u: {column: u}\n'
                  '      out: {column: "y", unit: mm, scale: 1000.0}\n')
    cfg.write_text(text.replace("identify:", validation + "identify:"))
    r = runner.invoke(app, ["ingest", str(cfg), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert r.exit_code == 2, r.output
    assert "validation.channels" in r.output and "out ('mm', estimation 'm')" in r.output, r.output
    cfg.write_text(cfg.read_text().replace("unit: mm, scale: 1000.0", "unit: m, scale: 1.0"))
    assert runner.invoke(app, ["ingest", str(cfg), "--runs-dir", str(tmp_path / "runs"), "--quiet"]).exit_code == 0
