"""Identification that predicts the beam (issue 14), end to end on small FD runs through the CLI.

The FD case: 10 sections at 0.1 ms (first modes ≈ 13.1, 34.0, 59.9 Hz of the discretised beam,
summary.json), PRBS estimation on the 4 ms grid, the bang-bang manoeuvre as a separate validation
experiment, 0.2 mm tip noise, decimated to 4 ms, A = (1 − q⁻¹)² A′. The references are the FD
model's own eigenfrequencies (summary.json, from its generalised eigenproblem, tested against the
Euler–Bernoulli equation in test_beam.py) and the validation experiment's measured samples.
Required: the first two eigenfrequencies within 2 % and a free-run fit ≥ 95 % from rest.
Measured here: errors below 0.1 % and fits of 98-99.7 % (causal and zero-phase FIR; plain
subsampling, which aliases the noise, is what docs/contract.md §4 warns about and is not required to pass).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from flexid.cli import app
from flexid.store.mcap import McapSource, read_signals

runner = CliRunner()

FD = """\
name: {name}
seed: {seed}
simulate:
  sections: 10
  time_step: 1.0e-4
  damping_ratio: 0.01
  duration: 4.0
  torque: {{kind: prbs, amplitude: 0.1, clock: 0.004, start: 0.1}}
  output_noise_std: 0.0002
  hub_angle_noise_std: {hub}
  validation:
    torque: {{kind: bang_bang, amplitude: 0.3, start: 0.1, width: 0.275}}
    duration: 2.0
identify:
  output: {output}
  decimate: 40
  decimation_filter: {filt}
  orders: [10, 14]
  delay: {delay}
  integrators: {integrators}
  validation: experiment
  initial_covariance: exact
  select: fit_percent
"""


def _cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def _config(tmp_path, name="fd", seed=1, hub=1e-4, output="tip_displacement", filt="causal", delay=1, integrators=2):
    path = tmp_path / f"{name}.yaml"
    path.write_text(FD.format(name=name, seed=seed, hub=hub, output=output, filt=filt, delay=delay,
                              integrators=integrators))
    return path


@pytest.fixture(scope="module")
def fd_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("fdexp")
    cfg = _config(root, hub=1e-4)
    runs = root / "runs"
    res = _cli("simulate", cfg, "--runs-dir", runs, "--quiet")
    assert res.exit_code == 0, res.output
    return root, cfg, runs


@pytest.mark.parametrize("filt", ["causal", "zero_phase"])
def test_a_prbs_fitted_double_integrator_model_predicts_the_validation_experiment_and_finds_two_fd_modes(fd_run, filt):
    root, _, runs = fd_run
    cfg = _config(root, filt=filt)
    res = _cli("identify", cfg, "--runs-dir", runs, "--quiet")
    assert res.exit_code == 0, res.output
    model = json.loads((runs / "fd" / "identify" / "model.json").read_text())
    summary = json.loads((runs / "fd" / "simulate" / "summary.json").read_text())
    assert model["structure"] == {"output": "tip_displacement", "delay": 1, "integrators": 2,
                                  "a_prime_degree": model["order"], "b_degree": model["order"]}
    assert model["validation"]["kind"] == "experiment" and model["validation"]["fit_percent"] >= 95.0
    assert model["validation"]["samples"] == 500  # 2 s at 4 ms
    assert model["na"] == model["order"] + 2 and model["nk"] == 1 and len(model["a"]) == model["na"]
    # no pole outside the unit circle but the two built-in integrators (exactly 1)
    poles = np.array([complex(*p) for p in model["poles"]])
    assert np.sum(poles == 1.0) == 2
    assert np.all(np.abs(poles[poles != 1.0]) < 1.0) and model["stable"]
    # the first two FD eigenfrequencies, each matched by an identified mode within 2 %
    nat = summary["natural_frequencies_hz"]
    for k in range(2):
        hit = [m for m in model["modes"] if m["matched"] and m["beam_frequency_hz"] == nat[k]]
        assert hit and abs(hit[0]["frequency_hz"] / nat[k] - 1) < 0.02, (k, model["modes"])
        assert model["beam_modes"][k]["beam_frequency_hz"] == nat[k]
        assert abs(model["beam_modes"][k]["relative_error"]) < 0.02
    assert model["condition_number"] > 1 and np.isfinite(model["condition_number"])
    # the residual tests ran on an excited record (the validation experiment), so both are defined
    best = [e for e in model["sweep"] if e["order"] == model["order"]][0]
    assert best["residual_record"] == "validation" and best["cross_correlation"]["passed"] is not None
    for png in ("validation_free_run.png", "residual_tests.png", "poles_modes.png", "frequency_response.png"):
        assert (runs / "fd" / "identify" / "plots" / png).is_file()
    # the free run in fit.mcap is the validation experiment, from t = 0
    fit = read_signals(McapSource(runs / "fd" / "identify" / "fit.mcap"), "/fit")
    assert fit["t"][0] == 0.0 and fit["t"].size == 500


def test_tip_deflection_with_direct_term(fd_run):
    # the elastic deflection has no integrator; b0 (nk = 0) carries the filtered input's direct path
    root, _, runs = fd_run
    cfg = _config(root, output="tip_deflection", delay=0, integrators=0)
    res = _cli("identify", cfg, "--runs-dir", runs, "--quiet")
    assert res.exit_code == 0, res.output
    model = json.loads((runs / "fd" / "identify" / "model.json").read_text())
    assert model["nk"] == 0 and model["stable"] and model["validation"]["fit_percent"] >= 95.0
    assert all(abs(m["relative_error"]) < 0.02 for m in model["beam_modes"][:2])


def test_validation_experiment_and_noise_streams(fd_run, tmp_path):
    root, _, runs = fd_run
    sim = runs / "fd" / "simulate"
    est = read_signals(McapSource(sim / "signals.mcap"), "/signals")
    val = read_signals(McapSource(sim / "validation.mcap"), "/signals")
    assert set(val) == set(est) and val["t"].size == 20_000
    summary = json.loads((sim / "summary.json").read_text())
    assert summary["validation"]["samples"] == 20_000
    assert summary["torque"]["band_hz"] == [0.0, 100.0] and summary["validation"]["torque"]["kind"] == "bang_bang"
    # the recorded deflection is tip − L·hub of the recorded (noisy) signals, exactly
    for rec in (est, val):
        np.testing.assert_allclose(rec["tip_deflection"], rec["tip_displacement"] - 0.9 * rec["hub_angle"], atol=1e-12)
    # the same run without encoder noise: the tip (its noise stream default_rng(seed)) is unchanged,
    # the hub angle differs by white noise of the configured std
    cfg = _config(tmp_path, hub=0.0)
    assert _cli("simulate", cfg, "--runs-dir", tmp_path / "runs", "--quiet").exit_code == 0
    est0 = read_signals(McapSource(tmp_path / "runs" / "fd" / "simulate" / "signals.mcap"), "/signals")
    val0 = read_signals(McapSource(tmp_path / "runs" / "fd" / "simulate" / "validation.mcap"), "/signals")
    np.testing.assert_array_equal(est0["tip_displacement"], est["tip_displacement"])
    np.testing.assert_array_equal(val0["tip_displacement"], val["tip_displacement"])
    enc = est["hub_angle"] - est0["hub_angle"]
    assert np.std(enc) == pytest.approx(1e-4, rel=0.02)  # 40 000 draws: 0.4 % standard error
    # validation and estimation noise draws are independent streams
    nv = val["tip_displacement"].size
    c = np.corrcoef((est["hub_angle"] - est0["hub_angle"])[:nv], val["hub_angle"] - val0["hub_angle"])[0, 1]
    assert abs(c) < 0.05


@pytest.mark.cpu_variant
def test_same_seed_same_bits_other_seed_other_record(fd_run, tmp_path):
    _, cfg, runs = fd_run
    assert _cli("simulate", cfg, "--runs-dir", tmp_path / "a", "--quiet").exit_code == 0
    other = _config(tmp_path, seed=2, hub=1e-4)
    assert _cli("simulate", other, "--runs-dir", tmp_path / "b", "--quiet").exit_code == 0
    for name in ("signals.mcap", "validation.mcap"):
        one = read_signals(McapSource(runs / "fd" / "simulate" / name), "/signals")
        two = read_signals(McapSource(tmp_path / "a" / "fd" / "simulate" / name), "/signals")
        three = read_signals(McapSource(tmp_path / "b" / "fd" / "simulate" / name), "/signals")
        for key in one:
            np.testing.assert_array_equal(one[key], two[key])
        assert np.any(one["tip_displacement"] != three["tip_displacement"])
    est = read_signals(McapSource(runs / "fd" / "simulate" / "signals.mcap"), "/signals")
    est2 = read_signals(McapSource(tmp_path / "b" / "fd" / "simulate" / "signals.mcap"), "/signals")
    assert np.any(est["torque"] != est2["torque"])  # the PRBS itself follows the seed


@pytest.mark.parametrize(
    "edit, keys",
    [
        (("clock: 0.004", "clock: 0.00005"), ["torque.clock", "time_step"]),
        (("torque: {kind: prbs, amplitude: 0.1, clock: 0.004, start: 0.1}",
          "torque: {kind: multisine, rms: 0.05, band: [1, 6000], start: 0.1}"), ["torque.band", "Nyquist"]),
        (("torque: {kind: bang_bang, amplitude: 0.3, start: 0.1, width: 0.275}",
          "torque: {kind: chirp, amplitude: 0.1, band: [1, 8000], start: 0.1, sweep_time: 1.0}"),
         ["validation.torque.band", "Nyquist"]),
        (("integrators: 2", "integrators: 3"), ["identify.integrators", "≤ 2"]),
        (("delay: 1", "delay: -1"), ["identify.delay", "≥ 0"]),
        (("initial_covariance: exact", "initial_covariance: exactly"), ["identify.initial_covariance"]),
        (("select: fit_percent", "select: best"), ["identify.select", "fit_percent"]),
    ],
)
def test_bad_input_exits_2_naming_the_key(tmp_path, edit, keys):
    path = _config(tmp_path)
    text = path.read_text()
    assert edit[0] in text
    path.write_text(text.replace(edit[0], edit[1]))
    res = _cli("simulate", path, "--runs-dir", tmp_path / "runs")
    assert res.exit_code == 2, res.output
    assert all(k in res.output for k in keys), res.output
    assert "Traceback" not in res.output and not (tmp_path / "runs").exists()


def test_validation_experiment_needs_simulate_validation(tmp_path):
    path = _config(tmp_path)
    text = path.read_text()
    start = text.index("  validation:\n    torque")
    path.write_text(text[:start] + text[text.index("identify:"):])
    res = _cli("identify", path, "--runs-dir", tmp_path / "runs")
    assert res.exit_code == 2, res.output
    assert "identify.validation" in res.output and "simulate.validation" in res.output
    assert "Traceback" not in res.output
