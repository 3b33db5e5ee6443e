"""The tuning budget of a recording config: counted on the recording's sample time (not simulate's unused
default) and over every model plant (model_samples, model_modes), found by the hostile pass (s33)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexid.errors import ConfigError
from flexid.settings import parse_yaml, validate_config
from flexid.settings.tune import MAX_TUNE_WORK
from tests.small_config import flexid_cli

CONFIG = """name: rec
ingest:
  estimation:
    path: rec.csv
    {timing}
    channels:
      u: {{column: 1}}
      out: {{column: 2}}
identify:
  input: u
  output: out
  orders: [2]
tune:
  horizon: {horizon}
  optimizers: [pso]
  pso: {{particles: {particles}, iterations: {iterations}}}
  plants: {plants}
  uncertainty: {{samples: {samples}}}
"""


def _config(timing="sample_time: 0.002", horizon=5.0, particles=10, iterations=10, plants="[model]", samples=20):
    return CONFIG.format(timing=timing, horizon=horizon, particles=particles, iterations=iterations, plants=plants,
                         samples=samples)


def _refusal(text: str) -> str:
    try:
        validate_config(parse_yaml(text))
    except (ValueError, ConfigError) as exc:
        return str(exc)
    return ""


def test_a_recording_horizon_is_counted_at_the_recordings_sample_time():
    # 120 s at 2 ms is 60 000 samples; at simulate's unused default time step (2e-5 s) it would be 6e6 (> 5e6)
    assert _refusal(_config(horizon=120.0)) == ""
    # 2e4 s at 2 ms is 1e7 samples: refused, naming where the Ts came from
    msg = _refusal(_config(horizon=2.0e4))
    assert "tune.horizon: 20000 s is 10000000 samples of the model's Ts = 0.002 s" in msg, msg
    assert "ingest.estimation.sample_time" in msg and "simulate.time_step" not in msg, msg


def test_model_samples_are_counted_as_tuning_plants():
    # 2500 samples (5 s at 2 ms) x 1000 model samples x n^2 (n = 2·2 + 0 + 1 = 5) x 200·1000 evaluations
    K, plants, n, evaluations = 2500, 1000, 5, 200 * 1000
    work = K * plants * n * n * evaluations
    assert work > MAX_TUNE_WORK > work / plants  # refused only if the samples are counted
    msg = _refusal(_config(particles=200, iterations=1000, plants="[model_samples]", samples=1000))
    assert "tune.plants:" in msg and "1000 plants" in msg and f"{work:.2g} closed-loop" in msg, msg
    # the four mode-shifted models count too: 1 + 4 plants instead of 1 (40 s at 2 ms: 20 000 samples)
    work = 20_000 * 5 * n * n * 5000 * 200
    assert work > MAX_TUNE_WORK > work / 5
    msg = _refusal(_config(horizon=40.0, particles=200, iterations=5000, plants="[model, model_modes]"))
    assert "5 plants" in msg, msg


def test_a_time_column_recording_is_checked_by_tune_on_the_models_sample_time(tmp_path: Path):
    # no sample_time in the config: the step (2 ms) is known once the file is read, so tune checks it
    rng = np.random.default_rng(3)
    u = np.repeat(rng.choice([-1.0, 1.0], size=150), 4)
    y = np.convolve(u, [0.0, 0.5, 0.3, 0.1])[:u.size] + 1e-3 * rng.standard_normal(u.size)
    rows = [f"{0.002 * k!r},{float(a)!r},{float(b)!r}" for k, (a, b) in enumerate(zip(u, y))]
    (tmp_path / "rec.csv").write_text("t,u,y\n" + "\n".join(rows) + "\n")
    cfg = tmp_path / "rec.yaml"
    cfg.write_text(_config(timing="time: 0", particles=200, iterations=1000, plants="[model_samples]", samples=1000))
    # in a subprocess: without the check the tuning would run for hours (the timeout ends the test as a failure)
    proc = flexid_cli("run", "rec.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "tune.plants:" in proc.stderr and "1000 plants" in proc.stderr and "Ts = 0.002 s" in proc.stderr, proc.stderr
    assert (tmp_path / "runs" / "rec" / "identify" / "model.json").is_file()
    assert not (tmp_path / "runs" / "rec" / "tune").exists()


def test_model_modes_are_the_four_models_the_budget_counts():
    from flexid.ident.uncertainty import perturbed_modes
    from flexid.settings.tune import MODE_MODELS

    # one mode at 5 Hz, ζ = 0.02, Ts = 10 ms: f·(1 ± x) × ζ·y^±1 is 2 × 2 models
    s = 2 * np.pi * 5 * (-0.02 + 1j * np.sqrt(1 - 0.02 ** 2))
    a = np.poly([np.exp(s * 0.01), np.exp(np.conj(s) * 0.01)]).real[1:]
    assert len(perturbed_modes(a, np.array([0.1]), 0.01, 0.1, 2.0)) == MODE_MODELS == 4


def _sign_run(tmp_path: Path, sign: float, tune_extra: str = ""):
    """ingest, identify and tune of y = sign · (0.5 u[k-1] + 0.3 u[k-2] + 0.1 u[k-3]); tune's process and the
    identified model's static gain B(1)/A(1) (model.json's a, b)."""
    import json

    rng = np.random.default_rng(4)
    u = np.repeat(rng.choice([-1.0, 1.0], size=200), 4)
    y = sign * np.convolve(u, [0.0, 0.5, 0.3, 0.1])[:u.size] + 1e-3 * rng.standard_normal(u.size)
    rows = [f"{0.002 * k!r},{float(a)!r},{float(b)!r}" for k, (a, b) in enumerate(zip(u, y))]
    (tmp_path / "rec.csv").write_text("t,u,y\n" + "\n".join(rows) + "\n")
    (tmp_path / "rec.yaml").write_text(_config(timing="time: 0", particles=6, iterations=3) + tune_extra)
    for stage in ("ingest", "identify"):
        proc = flexid_cli(stage, "rec.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
    model = json.loads((tmp_path / "runs/rec/identify/model.json").read_text())
    gain = sum(model["b"]) / (1.0 + sum(model["a"]))
    return flexid_cli("tune", "rec.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path), gain


def test_a_model_whose_output_falls_when_its_input_rises_is_warned_about(tmp_path):
    # gains >= 0 cannot close a loop of negative static gain: tune ends without a stable candidate (exit 2),
    # and the warning before says why
    proc, gain = _sign_run(tmp_path, -1.0)
    assert -1.1 < gain < -0.8, gain
    assert f"warning: tune: the identified model's static gain is {gain:.3g} (out falls when u rises)" in proc.stderr
    assert "channels.out.scale" in proc.stderr and "negative tune.bounds" in proc.stderr, proc.stderr


def test_a_negative_kd_bound_does_not_silence_the_warning(tmp_path):
    # the derivative term does not act at low frequency: with kp, ki >= 0 the loop still feeds back positively
    proc, gain = _sign_run(tmp_path, -1.0, tune_extra="  bounds: {kd: [-0.1, 0.1]}\n")
    assert gain < 0 and "tune.bounds keep kp, ki ≥ 0" in proc.stderr, proc.stderr


def test_a_model_with_a_positive_static_gain_gets_no_such_warning(tmp_path):
    proc, gain = _sign_run(tmp_path, 1.0)
    assert 0.8 < gain < 1.1 and "static gain" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_warning_s_gain_has_the_sign_of_the_step_response(sign):
    """moving_gain's sign against the model's step response (scipy.signal.lfilter, 20 000 samples): a rigid-body
    pole identified just outside the unit circle (1.0000114, beside 0.9977 and a 0.7: the paper path's model)
    makes B(1)/A(1) negative while the response rises; a pole exactly at 1 (a ramp); a fast unstable pole
    (1.5) whose divergence has the sign of B(1/p)/A₊(1/p), not of B(1)/A₊(1) (b = [1, −1.2]: B(1) < 0 while the
    step diverges upward); a stable model's moving gain is its static gain."""
    from scipy.signal import lfilter

    from flexid.stages.tune import moving_gain

    cases = [([1.0000114, 0.9977, 0.7], [2e-8, 1.5e-8]), ([1.0, 0.5], [0.3, 0.1]), ([1.5, 0.5], [1.0, -1.2]),
             ([0.95, 0.5 + 0.3j, 0.5 - 0.3j], [2e-8, 1.5e-8])]
    for poles, b in cases:
        a, b = np.poly(poles).real[1:], sign * np.array(b)
        step = lfilter(np.r_[0.0, b], np.r_[1.0, a], np.ones(20_000))
        step = step[np.isfinite(step)]  # 1.5ⁿ overflows after ~1 750 samples
        gain, pole = moving_gain(a, b)
        assert np.sign(gain) == np.sign(step[-1]) == sign, (poles, gain, step[-1])
        if max(abs(np.array(poles))) < 1:
            assert pole is None and gain == pytest.approx(b.sum() / (1 + a.sum()), rel=1e-12)
        else:
            assert pole == pytest.approx(max(p.real for p in np.atleast_1d(poles)), rel=1e-9)
    a = np.poly([1.0000114, 0.9977, 0.7]).real[1:]
    assert np.sign(np.sum([2e-8, 1.5e-8]) / (1 + a.sum())) == -1  # the static gain has the other sign there
