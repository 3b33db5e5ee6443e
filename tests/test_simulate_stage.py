"""``flexid simulate`` through the real CLI on a small config (5 000 samples)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from flexid.cli import app
from flexid.store.mcap import (
    McapSource,
    read_samples,
    read_signals,
)

SMALL = """\
name: small
seed: {seed}
simulate:
  beam: {{length: 0.9, width: 0.019008, thickness: 0.0032004, youngs_modulus: 71e9, density: 2710}}
  hub_inertia: 5.8598e-4
  payload_mass: {payload}
  damping_ratio: 0.0
  sections: 10
  time_step: 2.0e-4
  duration: 1.0
  torque: {{kind: bang_bang, amplitude: 0.3, start: 0.05, width: 0.1}}
  output_noise_std: {noise}
"""

SIGNALS = ("t", "torque", "hub_angle", "tip_displacement", "tip_deflection")


def _run(tmp_path: Path, text: str, name: str = "c.yaml", runs: str = "runs"):
    cfg = tmp_path / name
    cfg.write_text(text)
    result = CliRunner().invoke(app, ["simulate", str(cfg), "--runs-dir", str(tmp_path / runs), "--quiet"])
    return result, tmp_path / runs / "small" / "simulate"


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim")
    result, folder = _run(tmp, SMALL.format(seed=7, payload=0.05, noise=1e-4))
    assert result.exit_code == 0, result.output
    return folder


def test_artifacts_and_summary_keys(noisy):
    for rel in ("signals.mcap", "summary.json", "manifest.json", "plots/torque.png", "plots/tip_displacement.png",
                "plots/tip_deflection.png", "plots/spectrum.png"):
        assert (noisy / rel).is_file(), rel
    s = json.loads((noisy / "summary.json").read_text())
    assert s["samples"] == 5000 and s["sample_time"] == 2e-4
    ei = 71e9 * 0.019008 * 0.0032004**3 / 12
    rha = 2710 * 0.019008 * 0.0032004
    # independent arithmetic of the contract keys
    assert s["lambda_squared"] == pytest.approx(ei * 2e-4**2 / (rha * 0.09**4), rel=1e-12)
    assert s["rigid_body_inertia"] == pytest.approx(5.8598e-4 + rha * 0.9**3 / 3 + 0.05 * 0.9**2, rel=1e-12)
    f = np.array(s["natural_frequencies_hz"])
    assert len(f) == 10 and np.all(np.diff(f) > 0)
    # the accuracy of the frequencies is tests/test_beam.py's job; here: the first mode of this beam
    # with a 0.05 kg payload is ~10.9 Hz (frequency equation), so the key holds Hz, not rad/s
    assert 9 < f[0] < 12
    assert s["max_stable_time_step"] > 2e-4


def test_signals_mcap_contract(noisy):
    src = McapSource(noisy / "signals.mcap", "flexid simulate c.yaml")
    samples = read_signals(src, "/signals")  # every sample, in blocks
    plot = read_samples(src, "/signals/plot")  # one message per sample at most every 4 ms: every 20th at 0.2 ms
    assert set(SIGNALS) <= set(samples) and set(SIGNALS) <= set(plot)
    n = 5000
    assert len(samples["t"]) == n
    # log_time = sample_index * 200 000 ns, integers
    np.testing.assert_array_equal(plot["log_time"], np.arange(0, n, 20, dtype=np.int64) * 200_000)
    np.testing.assert_allclose(samples["t"], np.arange(n) * 2e-4, rtol=0, atol=1e-15)
    for k in SIGNALS:
        np.testing.assert_array_equal(plot[k], samples[k][::20])
    assert samples["sample_time"] == 2e-4
    # torque: +0.3 on samples 250..749, −0.3 on 750..1249
    tau = samples["torque"]
    assert tau[250] == 0.3 and tau[749] == 0.3 and tau[750] == -0.3 and tau[1249] == -0.3
    assert not tau[:250].any() and not tau[1250:].any()
    # the noise is on the tip measurement; deflection = displacement − Lθ holds on the record
    np.testing.assert_allclose(samples["tip_deflection"], samples["tip_displacement"] - 0.9 * samples["hub_angle"],
                               rtol=0, atol=1e-12)
    with open(src.path, "rb") as f:  # read by the mcap library itself
        reader = make_reader(f)
        config = [a.data for a in reader.iter_attachments() if a.name == "config.yaml"]
        meta = [dict(m.metadata) for m in reader.iter_metadata() if m.name == "flexid"]
    assert "simulate" in config[0].decode() and meta[0]["stage"] == "simulate"


def test_noise_statistics_and_seed(tmp_path, noisy):
    clean_result, clean = _run(tmp_path, SMALL.format(seed=7, payload=0.05, noise=0.0), runs="clean")
    assert clean_result.exit_code == 0, clean_result.output
    src = lambda folder: McapSource(folder / "signals.mcap")  # noqa: E731
    a = read_signals(src(noisy), "/signals")
    c = read_signals(src(clean), "/signals")
    e = a["tip_displacement"] - c["tip_displacement"]
    # 5000 draws of N(0, 1e-4²): the sample std is within 4 % (≈ 4 standard errors of 1/√(2·5000))
    assert e.std() == pytest.approx(1e-4, rel=0.04) and abs(e.mean()) < 4 * 1e-4 / math.sqrt(5000)
    np.testing.assert_array_equal(a["hub_angle"], c["hub_angle"])  # hub encoder: noise-free
    # the run's seed: numpy default_rng(7).standard_normal, nothing else consumed before it
    np.testing.assert_allclose(e, np.random.default_rng(7).standard_normal(5000) * 1e-4, rtol=0, atol=1e-15)


@pytest.mark.cpu_variant
def test_same_config_and_seed_is_bit_identical(tmp_path, noisy):
    result, again = _run(tmp_path, SMALL.format(seed=7, payload=0.05, noise=1e-4), runs="again")
    assert result.exit_code == 0, result.output
    assert (again / "summary.json").read_bytes() == (noisy / "summary.json").read_bytes()
    a = read_signals(McapSource(again / "signals.mcap"), "/signals")
    b = read_signals(McapSource(noisy / "signals.mcap"), "/signals")
    for k in SIGNALS:
        np.testing.assert_array_equal(a[k], b[k])
    result, other = _run(tmp_path, SMALL.format(seed=8, payload=0.05, noise=1e-4), runs="other")
    c = read_signals(McapSource(other / "signals.mcap"), "/signals")
    assert not np.array_equal(c["tip_displacement"], b["tip_displacement"])


def test_unstable_time_step_is_a_user_error(tmp_path):
    text = SMALL.format(seed=1, payload=0.0, noise=0.0).replace("time_step: 2.0e-4", "time_step: 2.0e-3")
    result, folder = _run(tmp_path, text)
    assert result.exit_code == 2
    assert "largest stable time_step" in result.output and "Traceback" not in result.output
    assert not folder.exists()


def test_tiny_hub_inertia_refused_by_the_spectral_condition(tmp_path):
    text = SMALL.format(seed=1, payload=0.0, noise=0.0).replace("hub_inertia: 5.8598e-4", "hub_inertia: 1e-10")
    result, _ = _run(tmp_path, text)
    assert result.exit_code == 2
    assert "ω_max" in result.output and "largest stable time_step" in result.output
    assert "Traceback" not in result.output


def test_rerun_replaces_artifacts_and_manifest_lists_them(tmp_path):
    text = SMALL.format(seed=1, payload=0.0, noise=0.0)
    first, folder = _run(tmp_path, text)
    assert first.exit_code == 0, first.output
    second, _ = _run(tmp_path, text.replace("amplitude: 0.3", "amplitude: 0.6").replace("damping_ratio: 0.0", "damping_ratio: 0.02"))
    assert second.exit_code == 0, second.output
    manifest = json.loads((folder / "manifest.json").read_text())
    assert set(manifest["outputs"]) >= {"simulate/signals.mcap", "simulate/summary.json", "simulate/plots/torque.png"}
    assert manifest["config"]["simulate"]["torque"]["amplitude"] == 0.6
    assert json.loads((folder / "summary.json").read_text())["damping_ratio"] == 0.02
    tau = read_signals(McapSource(folder / "signals.mcap"), "/signals")["torque"]
    assert tau.max() == 0.6
    assert not list(folder.glob(".*tmp*")) and not list((folder / "plots").glob(".*tmp*"))
