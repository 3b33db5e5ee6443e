"""Hostile input a new user may give, third round (issue 21): each test failed on 3c27dcf.

One YAML dialect (YAML 1.2's core schema; the scalars YAML 1.1 reads otherwise refused with
file, line and key), physical ranges on every beam and physics key, an identification that
would fit a signal from itself, the cost of tuning on FD beams and of many variants estimated
before anything runs, sweeps with a bad scheduler address, too many points or an interruption,
and the settings that are valid but probably not meant (warnings naming the key).

Subprocess timeouts are hang guards, far above the second or two each command takes.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flexid.cli import app
from flexid.errors import ConfigError
from flexid.settings import load_config, parse_yaml, validate_config
from tests.small_config import GA_PSO_REST, flexid_cli, small_config

REPO = Path(__file__).resolve().parents[1]


def _refusal(text: str, source: str = "x.yaml") -> str:
    with pytest.raises(ConfigError) as err:
        validate_config(parse_yaml(text, source), source)
    return str(err.value)


def _paper(**tune) -> dict:
    data = parse_yaml((REPO / "configs" / "paper.yaml").read_text(), "paper.yaml")
    data["tune"] = {**data["tune"], **tune}
    return data


# ---------------------------------------------------------------- the YAML dialect


@pytest.mark.parametrize("line, key, says", [
    ("simulate: {sections: 020}", "simulate.sections", "octal in YAML 1.1 (16)"),
    ("simulate: {duration: 1:30}", "simulate.duration", "base-60 number in YAML 1.1 (90)"),
    ("identify: {normalize: yes}", "identify.normalize", "a boolean in YAML 1.1"),
    ("tune: {notch: {enabled: on}}", "tune.notch.enabled", "a boolean in YAML 1.1"),
    ("identify: {orders: [2, 0b100]}", "identify.orders[1]", "a binary integer in YAML 1.1"),
    ("simulate: {sections: 1_000}", "simulate.sections", "a number in YAML 1.1"),
])
def test_scalars_yaml_1_1_reads_otherwise_are_refused_with_file_line_and_key(tmp_path, line, key, says):
    path = tmp_path / "dialect.yaml"
    path.write_text("name: dialect\nseed: 1\n" + line + "\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: line 3: {key}: ") and says in msg and "YAML 1.2" in msg, msg


def test_yaml_1_2_numbers_load_as_numbers_and_quoted_words_as_text():
    c = validate_config(parse_yaml("simulate:\n  beam: {youngs_modulus: 71e9, density: 2710}\n  sections: 0o24\n"
                                   "name: 'yes'\n"))
    assert c.simulate.beam.youngs_modulus == 71e9 and c.simulate.sections == 20 and c.name == "yes"


def test_a_key_that_is_not_a_name_is_refused_with_its_line():
    msg = _refusal("seed: 1\nsimulate:\n  1: 2\n")
    assert "x.yaml: line 3: the key 1 is a number, not a name" in msg and "Keys should be strings" not in msg


# ---------------------------------------------------------------- physical ranges


@pytest.mark.parametrize("text, key, unit", [
    ("simulate: {beam: {length: 1e308}}", "simulate.beam.length", "m"),
    ("simulate: {beam: {youngs_modulus: 1e308}}", "simulate.beam.youngs_modulus", "Pa"),
    ("simulate: {beam: {density: 1e308}}", "simulate.beam.density", "kg/m^3"),
    ("simulate: {beam: {width: 1e-300}}", "simulate.beam.width", "m"),
    ("simulate: {beam: {thickness: 1e3}}", "simulate.beam.thickness", "m"),
    ("simulate: {hub_inertia: 1e308}", "simulate.hub_inertia", "kg m^2"),
    ("simulate: {payload_mass: 1e308}", "simulate.payload_mass", "kg"),
    ("simulate: {output_noise_std: 1e308}", "simulate.output_noise_std", "m"),
    ("simulate: {hub_angle_noise_std: 1e308}", "simulate.hub_angle_noise_std", "rad"),
    ("simulate: {time_step: 1e300, duration: 1e301}", "simulate.time_step", "s"),
    ("simulate: {torque: {kind: bang_bang, amplitude: 1e308}}", "simulate.torque.amplitude", "N m"),
    ("simulate: {torque: {kind: multisine, rms: 1e300}}", "simulate.torque.rms", "N m"),
    ("tune: {variants: {payload_mass: [0.0, 1e308]}}", "tune.variants.payload_mass", "kg"),
])
def test_unphysical_values_are_refused_naming_the_key_and_the_range(text, key, unit):
    msg = _refusal(text)
    line = next(ln.strip() for ln in msg.splitlines() if ln.strip().startswith(key + ":"))
    assert "physical range flexid accepts" in line and f" {unit}" in line, msg
    assert "time_step" not in msg or key == "simulate.time_step", msg  # blamed on its own key


def test_a_huge_beam_length_exits_2_without_a_traceback(tmp_path):
    (tmp_path / "long.yaml").write_text("simulate:\n  beam: {length: 1e308}\n")
    proc = flexid_cli("simulate", "long.yaml", "--runs-dir", "out", cwd=tmp_path, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "long.yaml" in proc.stderr and "simulate.beam.length: must be in [0.001, 100] m" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_a_zero_torque_is_blamed_on_its_amplitude():
    msg = _refusal("simulate: {torque: {kind: bang_bang, amplitude: 0}}")
    assert "simulate.torque.amplitude: must be non-zero" in msg and "signals.mcap" not in msg


def test_identifying_a_signal_from_itself_is_refused():
    msg = _refusal("identify: {input: tip_displacement, output: tip_displacement}")
    assert "identify.output: must differ from identify.input" in msg


# ---------------------------------------------------------------- the cost of tuning, up front


def test_fd_tuning_on_the_paper_config_is_refused_up_front_with_an_estimate():
    with pytest.raises(ConfigError) as err:
        validate_config(_paper(plants=["fd"]), "paper.yaml")
    msg = str(err.value)
    # 500 000 samples × 1 plant × 42² FD states × 10 000 evaluations = 8.8e12 state updates
    assert re.search(r"tune\.plants: 500000 horizon samples .* 10000 cost evaluations .* = 8\.8e\+12 "
                     r"closed-loop state updates \(~\d+ min", msg), msg
    validate_config(_paper(plants=["model"]), "paper.yaml")  # the paper path itself is untouched


@pytest.mark.parametrize("section", ["tune", "evaluate"])
def test_a_variant_grid_of_10000_beams_is_refused_naming_the_key(section):
    values = [i / 1000 for i in range(100)]
    msg = _refusal(f"{section}: {{plants: [model, fd], variants: {{damping_ratio: {values}, payload_mass: {values}}}}}")
    assert f"{section}.variants: must describe at most 100 FD beams" in msg and "= 10000" in msg


def test_the_memory_of_a_generation_is_bounded_naming_the_variants():
    values = [i / 1000 for i in range(10)]
    with pytest.raises(ConfigError) as err:  # 500 000 samples × 101 plants × 50 candidates × 16 B = 37.6 GiB
        validate_config(_paper(plants=["model", "fd"], variants={"damping_ratio": values, "payload_mass": values}))
    assert re.search(r"tune\.variants: .* 101 plants .* 50 candidates per generation = 37\.6 GiB", str(err.value))


def test_a_paper_path_horizon_of_too_many_samples_is_refused_at_load():
    msg = _refusal("tune: {horizon: 1.0e+9}")
    assert "tune.horizon: 1e+09 s is 50000000000000 samples of the model's Ts = 2e-05 s" in msg


def test_the_recommended_config_fits_the_tuning_budget():
    load_config(REPO / "configs" / "recommended.yaml")


# ---------------------------------------------------------------- warnings naming the key


PRBS = small_config("prbs", 1, """
tune:
  plants: [model]
  variants: {payload_mass: [0.0, 0.02]}
""").replace("  damping_ratio: 0.02\n", "  damping_ratio: 0.02\n  torque: {kind: prbs, amplitude: 0.1, clock: 100.0, start: 0.1}\n")


def test_a_prbs_that_never_switches_warns_when_simulate_runs(tmp_path):
    (tmp_path / "prbs.yaml").write_text(PRBS)
    proc = flexid_cli("simulate", "prbs.yaml", "--runs-dir", "out", "-q", cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"^warning: simulate\.torque\.clock: 100 s .* the PRBS never switches", proc.stderr, re.M), proc.stderr


@pytest.mark.parametrize("text, stage, says", [
    ("simulate: {duration: 1.0, torque: {kind: bang_bang, width: 0.6}}", "simulate",
     "simulate.torque.width: two halves of 0.6 s from start 0.1 s end at 1.3 s, after the 1 s record"),
    ("simulate: {validation: {duration: 0.5, torque: {kind: bang_bang, width: 0.3}}}", "simulate",
     "simulate.validation.torque.width"),
    ("tune: {plants: [model], variants: {payload_mass: [0.0, 0.02]}}", "tune", "tune.variants: ignored"),
    ("evaluate: {plants: [model], variants: {damping_ratio: [0.01, 0.02]}}", "evaluate", "evaluate.variants: ignored"),
    ("tune: {plants: [model], variants: {payload_mass: [0.05]}}", "tune", "tune.variants: ignored"),
])
def test_valid_but_ineffective_settings_warn_naming_the_key(text, stage, says):
    warnings = validate_config(parse_yaml(text)).warnings(stage)
    assert any(says in w for w in warnings), warnings


def test_a_weak_p0_prior_on_every_order_is_one_warning_line(tmp_path):
    text = small_config("prior", 1, "identify:\n  decimate: 1\n  orders: [2, 4]\n  initial_covariance: 1.0e-2\n")
    text = text.replace("identify:\n  decimate: 5\n  orders: [2, 4]\n", "")
    (tmp_path / "prior.yaml").write_text(text)
    for stage in ("simulate", "identify"):
        proc = flexid_cli(stage, "prior.yaml", "--runs-dir", "out", "-q", cwd=tmp_path, timeout=120)
        assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "P(0) prior" in ln]
    assert len(lines) == 1 and lines[0].startswith("warning: orders 2, 4: the P(0) prior"), proc.stderr


def test_a_wait_of_nan_is_named_as_such(tmp_path):
    res = CliRunner().invoke(app, ["export", str(tmp_path / "x.yaml"), "--wait", "nan"])
    assert res.exit_code == 2 and "got nan" in res.output and "less than or equal" not in res.output, res.output


# ---------------------------------------------------------------- sweeps


SWEEP_BASE = small_config("tiny", 5, GA_PSO_REST)


def _sweep_file(tmp: Path, grid: str) -> Path:
    (tmp / "tiny.yaml").write_text(SWEEP_BASE)
    path = tmp / "grid.yaml"
    path.write_text(f"name: grid\nbase: tiny.yaml\ngrid:\n{grid}")
    return path


def test_a_scheduler_that_is_not_an_address_exits_2(tmp_path):
    path = _sweep_file(tmp_path, "  seed: [1]\n")
    proc = flexid_cli("sweep", str(path), "--scheduler", "not a url", "--runs-dir", "runs", cwd=tmp_path, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "--scheduler 'not a url': not a dask scheduler address" in proc.stderr


def test_a_10000_point_sweep_is_refused_before_anything_is_written(tmp_path):
    from flexid.sweep import load_sweep

    seeds = list(range(100))
    path = _sweep_file(tmp_path, f"  seed: {seeds}\n  simulate.payload_mass: {[i / 1000 for i in range(100)]}\n")
    with pytest.raises(ConfigError) as err:
        load_sweep(path)
    assert re.search(r"grid\.yaml: grid: 100 seed × 100 simulate\.payload_mass = 10000 points; at most 1000", str(err.value))


def test_an_interrupted_sweep_start_leaves_no_point_folders_and_says_nothing_ran(tmp_path, monkeypatch):
    import distributed

    from flexid.sweep import load_sweep, run_sweep

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(distributed, "LocalCluster", interrupted)  # Ctrl-C while the cluster starts
    sweep = load_sweep(_sweep_file(tmp_path, "  seed: [1, 2, 3]\n"))
    with pytest.raises(KeyboardInterrupt) as stop:
        run_sweep(sweep, tmp_path / "runs", quiet=True)
    assert stop.value.note == "sweep grid: no point had started (the dask cluster was starting); nothing was run"
    assert [p.name for p in (tmp_path / "runs" / "grid").iterdir() if p.is_dir()] == []


def test_the_interruption_message_counts_the_finished_points():
    from flexid.sweep.runner import Tally

    note = Tally(total=10, phase="points", finished=3, ok=2).interrupted("grid")
    assert note.startswith("sweep grid: 3 of 10 points had finished (2 ok) and are committed; the other 7 had not "
                           "started or not finished")
    assert "stage that was running" not in note


def test_points_whose_log_was_written_since_the_start_count_as_finished(tmp_path):
    import os
    import time

    from flexid.sweep.runner import Tally

    ids = ("seed=1", "seed=2", "seed=3", "seed=4")
    for pid, status in zip(ids, ("ok", "failed (input): x", "ok")):
        (tmp_path / pid).mkdir()
        (tmp_path / pid / "sweep.log").write_text(f"sweep point {pid}\nstatus: {status}\n")
    started = time.time() - 60
    old = started - 3600  # seed=3's log is a previous sweep's: not finished in this one
    os.utime(tmp_path / "seed=3" / "sweep.log", (old, old))
    # the results of seed=1 and seed=2 had not reached the sweep process (finished = 0 in memory)
    note = Tally(total=4, phase="points", root=tmp_path, started=started, ids=ids).interrupted("grid")
    assert note.startswith("sweep grid: 2 of 4 points had finished (1 ok) and are committed; the other 2"), note


def test_a_point_writes_its_own_config_when_it_starts(tmp_path):
    from flexid.sweep.runner import run_point

    path = tmp_path / "p" / "config.yaml"
    out = run_point(str(path), str(tmp_path), "name: p\nsimulate: {sections: 2}\n")  # invalid: fails at once
    assert path.read_text() == "name: p\nsimulate: {sections: 2}\n"
    assert out.status == "failed" and out.kind == "input" and "simulate.sections" in out.error
