"""Settings that are valid alone but do nothing, or fail only at the last stage, are told when the config is read
(found by a hostile pass: ``identify.split`` beside ``validation: experiment``, a ``tune.ga`` section with ga not in
``tune.optimizers``, an adapt section with eq. 24's PID, which ran four stages before adapt refused it)."""

from __future__ import annotations

import pytest

from flexid.errors import ConfigError
from flexid.settings import parse_yaml, validate_config

BASE = "name: x\nsimulate:\n  validation: {torque: {kind: prbs, amplitude: 0.1, clock: 0.002}, duration: 1.0}\n"


def _config(text: str):
    return validate_config(parse_yaml(BASE + text))


@pytest.mark.parametrize("keys", [["split"], ["initial_state"], ["split", "initial_state"]])
def test_split_settings_beside_a_validation_experiment_are_said_to_be_ignored(keys):
    values = {"split": "0.7", "initial_state": "estimated"}
    text = "identify:\n  validation: experiment\n" + "".join(f"  {k}: {values[k]}\n" for k in keys)
    said = _config(text).warnings("identify")
    assert said == [f"identify.{k}: ignored: identify.validation is experiment (it applies to a split)" for k in keys]
    # with a split they are what they say
    assert not _config(text.replace("experiment", "split")).warnings("identify")


def test_an_optimiser_section_not_in_the_optimizers_is_said_to_be_ignored():
    said = _config("tune:\n  optimizers: [ga]\n  pso: {particles: 8}\n  de: {population: 8}\n").warnings("tune")
    assert "tune.pso: ignored: pso is not in tune.optimizers (ga)" in said
    assert "tune.de: ignored: de is not in tune.optimizers (ga)" in said
    assert not [w for w in _config("tune:\n  optimizers: [ga, pso]\n  pso: {particles: 8}\n").warnings("tune")
                if "ignored" in w]


def test_adapt_with_eq_24_s_pid_is_refused_when_the_config_is_read():
    with pytest.raises(ConfigError, match=r"adapt: the adaptive loop re-designs a 2-DOF PID, and tune.controller is "
                                          r"'pid': set tune.controller: pid2dof"):
        _config("tune:\n  controller: pid\nadapt: {}\n")
    assert _config("tune:\n  controller: pid2dof\nadapt: {}\n").adapt is not None


@pytest.mark.parametrize("text, line", [
    # pydantic's own words ("String should have at least 1 character") said in the config's
    ("ingest:\n  estimation: {path: a.csv, sample_time: 0.01, comment: '', channels: {u: {column: 0}, y1: {column: 1}}}\n"
     "identify: {input: u, output: y1}\n", "ingest.estimation.comment: must be a string of at least 1 character(s), got ''"),
    # a check that quotes the value already: not ", got 'lp'" once more
    ("tune: {controller: pid2dof}\nadapt: {shaper_kind: lp}\n", "adapt.shaper_kind: unknown shaper 'lp'; allowed: zv, zvd, zvdd, ei"),
])
def test_a_bad_value_is_said_once_in_the_config_s_words(text, line):
    with pytest.raises(ConfigError) as err:
        validate_config(parse_yaml("name: x\n" + text))
    assert str(err.value).splitlines()[1:] == [f"  {line}"], str(err.value)
