"""Config loading: numbers, unknown keys, ranges, messages naming file/key/value/allowed."""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from flexid.cli import app
from flexid.errors import ConfigError
from flexid.settings import load_config, parse_yaml, validate_config

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_configs_load():
    for path in sorted((ROOT / "configs").glob("*.yaml")):
        config, text = load_config(path)
        assert config.name
        assert text


def test_paper_config_reads_the_papers_numbers():
    config, _ = load_config(ROOT / "configs" / "paper.yaml")
    sim = config.simulate
    assert sim.samples == 137_686  # contract §5: 137 686 samples at 0.02 ms
    assert sim.time_step == 2e-5
    assert sim.sections == 20
    assert sim.beam.youngs_modulus == 71e9  # written as "71e9": must be a float, not a string
    assert sim.lambda_squared < 0.25


@pytest.mark.parametrize("text", ["1e6", "71e9", "2.0e-5", "1.0e+6", "-3e2", ".5"])
def test_yaml_numbers_without_signed_exponent_are_floats(text):
    value = parse_yaml(f"x: {text}")["x"]
    assert isinstance(value, float) and value == float(text)


def test_yaml_keeps_strings_and_ints():
    data = parse_yaml("a: best\nb: 3\nc: '1e6'\nd: 0o17\ne: 0x1F\nf: zero_phase")
    assert data == {"a": "best", "b": 3, "c": "1e6", "d": 15, "e": 31, "f": "zero_phase"}


def _errors(yaml_text: str) -> str:
    with pytest.raises(ConfigError) as info:
        validate_config(parse_yaml(yaml_text), "cfg.yaml")
    return str(info.value)


@pytest.mark.parametrize("text, hint", [("'0.5'", "(a quoted number is a string: remove the quotes)"),
                                        ("-inf", "(YAML writes infinity .inf or -.inf and not-a-number .nan)"),
                                        ("nan", "(YAML writes infinity .inf or -.inf and not-a-number .nan)")])
def test_a_string_where_a_number_goes_says_how_to_write_the_number(text, hint):
    """YAML reads '0.5' (quoted), -inf and nan as strings: the message says which spelling is a number."""
    msg = _errors(f"simulate:\n  damping_ratio: {text}\n")
    assert "simulate.damping_ratio: must be a number" in msg and hint in msg


def test_unknown_key_is_an_error_with_its_path():
    msg = _errors("simulate:\n  beam:\n    lenght: 1.0\n")
    assert "cfg.yaml" in msg
    assert "simulate.beam.lenght: unknown key" in msg


def test_unknown_key_lists_the_keys_allowed_there():
    """The standard: a bad key's message says what is allowed. The allowed names are the
    section's fields, written out here by hand from docs/contract.md §2, not read from the model."""
    msg = _errors("simulate:\n  sectionz: 20\n")
    assert "simulate.sectionz: unknown key (did you mean 'sections'?" in msg
    assert ("allowed: beam, damping_ratio, duration, hub_angle_noise_std, hub_inertia, output_noise_std, "
            "payload_mass, sections, time_step, torque, validation") in msg
    msg = _errors("tune:\n  ga: {popsize: 50}\n")
    assert "tune.ga.popsize: unknown key" in msg and "population" in msg and "generations" in msg
    # a union member (the torque kind) lists that kind's keys, not every excitation's
    msg = _errors("simulate:\n  torque: {kind: bang_bang, amplitde: 1.0}\n")
    assert "simulate.torque.amplitde: unknown key (did you mean 'amplitude'?" in msg
    assert "allowed: amplitude, kind, start, width" in msg  # bang_bang's keys; prbs's clock is not among them
    msg = _errors("bogus: 1\n")
    assert "bogus: unknown key" in msg and "allowed: adapt, evaluate, export, identify, ingest, name, seed, simulate, tune" in msg


def test_out_of_range_names_key_value_and_bound():
    msg = _errors("simulate: {sections: 2}")
    assert "simulate.sections: must be ≥ 4, got 2" in msg


def test_negative_length_and_wrong_type_both_reported():
    msg = _errors("simulate: {beam: {length: -0.5}, hub_inertia: heavy}")
    assert "simulate.beam.length: must be in [0.001, 100] m" in msg and "-0.5" in msg
    assert "simulate.hub_inertia" in msg and "'heavy'" in msg


def test_unstable_time_step_gives_largest_stable_step():
    msg = _errors("simulate: {time_step: 1.0e-3}")
    cfg = validate_config({}).simulate  # defaults: same beam and sections
    assert "λ²" in msg and "0.25" in msg
    assert f"{cfg.max_stable_time_step:.6g}" in msg
    # the quoted largest step really is the stability limit: λ² = 1/4 exactly there
    edge = validate_config({"simulate": {"time_step": cfg.max_stable_time_step * (1 - 1e-12)}}).simulate
    assert edge.lambda_squared == pytest.approx(0.25, rel=1e-9)


def test_cross_field_checks():
    assert "low < high" in _errors("tune: {bounds: {kp: [5, 1]}}")
    assert "elite must be smaller" in _errors("tune: {ga: {population: 4, elite: 4}}")
    assert "same length" in _errors("evaluate: {disturbance: {times: [0, 1, 2], values: [0, 1]}}")
    assert "identify.orders[0]" in _errors("identify: {orders: [two]}")


@pytest.mark.parametrize(
    "text, key",
    [
        ("simulate: {duration: .inf}", "simulate.duration"),
        ("simulate: {beam: {youngs_modulus: .inf}}", "simulate.beam.youngs_modulus"),
        ("simulate: {torque: {amplitude: .nan}}", "simulate.torque.amplitude"),
        ("tune: {bounds: {kp: [0, .inf]}}", "tune.bounds.kp[1]"),
        ("evaluate: {disturbance: {gain: .nan}}", "evaluate.disturbance.gain"),
    ],
)
def test_non_finite_numbers_are_refused(text, key):
    msg = _errors(text)
    assert f"{key}: " in msg and "finite" in msg


def test_sample_count_is_capped():
    assert "at most" in _errors("simulate: {duration: 1.0e+300}")


def test_run_name_cannot_leave_the_runs_folder():
    assert "name" in _errors("name: '..'")
    assert validate_config({"name": "run_1.v2"}).name == "run_1.v2"


def test_top_level_must_be_a_mapping():
    with pytest.raises(ConfigError, match="mapping"):
        validate_config([1, 2], "cfg.yaml")


def test_name_defaults_to_file_stem(tmp_path):
    path = tmp_path / "my-run.yaml"
    path.write_text("seed: 3\n")
    config, _ = load_config(path)
    assert config.name == "my-run" and config.seed == 3


runner = CliRunner()


@pytest.mark.parametrize(
    "body, expected",
    [
        ("simulate:\n  bogus_key: 1\n", "simulate.bogus_key: unknown key"),
        ("simulate:\n  sections: three\n", "simulate.sections"),
        ("simulate:\n  beam: {length: -1}\n", "simulate.beam.length: must be in [0.001, 100] m"),
        ("simulate:\n  time_step: 1e-3\n", "largest stable time_step"),
        ("simulate: [unclosed\n", "not valid YAML"),
    ],
)
def test_cli_config_errors_exit_2_without_traceback(tmp_path, body, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(body)
    result = runner.invoke(app, ["simulate", str(path), "--runs-dir", str(tmp_path / "runs")])
    assert result.exit_code == 2, result.output
    assert expected in result.output
    assert str(path) in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "runs" / "bad" / "simulate").exists()  # nothing written


def test_cli_missing_config_file(tmp_path):
    result = runner.invoke(app, ["simulate", str(tmp_path / "nope.yaml")])
    assert result.exit_code == 2
    assert "config file not found" in result.output


def test_a_yaml_syntax_error_points_into_the_file_by_its_name(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nseed: [1\n")
    result = runner.invoke(app, ["simulate", str(path), "--runs-dir", str(tmp_path / "runs")])
    assert result.exit_code == 2
    assert f'in "{path}", line 2, column 7' in result.output  # where the parser stopped, in the user's file
    assert "<unicode string>" not in result.output


def test_absent_sections_default_to_their_models_own_defaults():
    """An absent section (and sub-section) is ``{}`` validated by the root model's schema: the same value, of
    the same class, as the section model's own default instance."""
    from flexid.settings import (
        EvaluateConfig,
        IdentifyConfig,
        SimulateConfig,
        TuneConfig,
    )
    from flexid.settings.evaluate import OpenLoopConfig

    cfg = validate_config({"seed": 3})
    for section, model in (("simulate", SimulateConfig), ("identify", IdentifyConfig), ("tune", TuneConfig),
                           ("evaluate", EvaluateConfig)):
        value = getattr(cfg, section)
        # the class the root model uses now (config_model() rebuilds simulate's and tune's when a registry changed)
        assert type(value).__name__ == model.__name__ and value == type(value)()
        assert value.model_dump() == model().model_dump()
    assert type(cfg.simulate.torque).__name__ == "BangBangSettings" and cfg.simulate.torque.kind == "bang_bang"
    assert type(cfg.tune.ga).__name__ == "GASettings" and cfg.tune.ga == type(cfg.tune.ga)()
    loop = validate_config({"evaluate": {"open_loop": {"shaper": {"kinds": ["zv"], "modes": [1]}}}}).evaluate.open_loop
    assert type(loop) is OpenLoopConfig and loop.torque.kind == "bang_bang"
