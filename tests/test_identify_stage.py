"""``flexid identify`` end to end on a small FD run made by the real simulate stage."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from flexid.cli import app
from flexid.store.mcap import McapSource, read_samples, read_signals

# 10 FD sections at 0.1 ms (λ² ≈ 0.003) for 3 s: 30 000 samples in about a second. Decimated
# by 30 to 3 ms (Nyquist 167 Hz), the first three modes (≈ 13, 34, 60 Hz) are resolved.
# Output: the elastic tip deflection (the vibration itself, without the rigid rotation).
SMALL = """\
name: small
seed: 1
simulate:
  sections: 10
  time_step: 1.0e-4
  duration: 3.0
identify:
  output: tip_deflection
  decimate: 30
  orders: [2, 8, 10]
"""

runner = CliRunner()


def _cli(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("identify")
    config = root / "small.yaml"
    config.write_text(SMALL)
    runs = root / "runs"
    sim = _cli("simulate", config, "--runs-dir", runs)
    assert sim.exit_code == 0, sim.output
    res = _cli("identify", config, "--runs-dir", runs)
    assert res.exit_code == 0, res.output
    return {"config": config, "runs": runs, "dir": runs / "small" / "identify", "output": res.output}


def _model(run) -> dict:
    return json.loads((run["dir"] / "model.json").read_text())


def test_writes_the_contracted_artifacts(run):
    d = run["dir"]
    model = _model(run)
    for key in ("order", "na", "nb", "nk", "a", "b", "sample_time", "normalization", "sweep", "poles",
                "modal_frequencies_hz", "input", "output", "decimate", "select"):
        assert key in model, key
    assert model["sample_time"] == pytest.approx(3e-3, rel=1e-12)
    assert model["nk"] == 1 and model["na"] == model["nb"] == model["order"] == len(model["a"]) == len(model["b"])
    assert set(model["normalization"]) >= {"u_scale", "y_scale"}
    assert [e["order"] for e in model["sweep"]] == [2, 8, 10]
    for entry in model["sweep"]:
        for key in ("order", "mse_one_step", "mse_simulation", "fit_percent", "aic", "fpe", "a", "b", "poles",
                    "modal_frequencies_hz", "stable"):
            assert key in entry, key
        assert len(entry["poles"]) == entry["order"] and all(len(p) == 2 for p in entry["poles"])
    best = min(model["sweep"], key=lambda e: float(e["mse_one_step"]))
    assert best["order"] == model["order"] and best["a"] == model["a"]
    plots = {p.name for p in (d / "plots").iterdir()}
    assert {"output_fit.png", "absolute_error.png", "output_spectrum.png", "frequency_response.png", "poles.png",
            "mse_vs_order.png", "residuals.png"} <= plots
    manifest = json.loads((d / "manifest.json").read_text())
    assert set(manifest["inputs"]) == {"simulate/signals.mcap", "simulate/summary.json"}
    assert "identify/fit.mcap" in manifest["outputs"] and "identify/model.json" in manifest["outputs"]
    assert "MSE 1-step" in run["output"] and "*" in run["output"]


def test_fit_mcap_agrees_with_model_json_and_the_signals(run):
    """Recompute the one-step prediction from model.json and the raw signals, independently."""
    model = _model(run)
    src = McapSource(run["dir"] / "fit.mcap")
    plot = read_samples(src, "/fit/plot")  # per sample, at most one per 4 ms
    fit = read_signals(src, "/fit")  # every sample
    assert set(fit) >= {"t", "y", "y_one_step", "y_simulated", "error"}
    assert model["validation_samples"] == fit["t"].size
    dt_ns = round(model["sample_time"] * 1e9)
    step = max(1, int(4e-3 / model["sample_time"] + 1e-9))
    np.testing.assert_array_equal(plot["y"], fit["y"][::step])
    assert np.all(np.diff(plot["log_time"]) == step * dt_ns)
    # logged at its index in the whole record, so /fit lines up with /signals in Foxglove
    assert plot["log_time"][0] == model["estimation_samples"] * dt_ns
    np.testing.assert_allclose(plot["log_time"] * 1e-9, plot["t"], rtol=0, atol=1e-9)

    sig = read_signals(McapSource(run["runs"] / "small" / "simulate" / "signals.mcap"), "/signals")
    import scipy.signal

    q = model["decimate"]
    taps = scipy.signal.firwin(20 * q + 1, 1.0 / q, window="hamming")
    u = scipy.signal.resample_poly(sig["torque"], 1, q, window=taps, padtype="line") / model["normalization"]["u_scale"]
    y = scipy.signal.resample_poly(sig["tip_deflection"], 1, q, window=taps, padtype="line") / model["normalization"]["y_scale"]
    a, b, n = np.array(model["a"]), np.array(model["b"]), len(model["a"])
    start = model["estimation_samples"]
    pred = np.array([-a @ y[t - n : t][::-1] + b @ u[t - n : t][::-1] for t in range(start, y.size)])
    ys = model["normalization"]["y_scale"]
    # same arithmetic up to summation order: 1e-9 of the output scale
    np.testing.assert_allclose(fit["y_one_step"], pred * ys, rtol=0, atol=1e-9 * ys)
    np.testing.assert_allclose(fit["y"], y[start:] * ys, rtol=0, atol=1e-12 * ys)
    np.testing.assert_allclose(fit["error"], fit["y"] - fit["y_one_step"], rtol=0, atol=1e-15 * ys)

    from mcap.reader import make_reader

    with open(run["dir"] / "fit.mcap", "rb") as f:
        rows = [(m.log_time, json.loads(m.data)) for _s, _c, m in make_reader(f).iter_messages(topics=["/parameters"])]
    assert {r["order"] for _, r in rows} == {2, 8, 10}
    assert all(t1 <= t2 for (t1, _), (t2, _) in zip(rows, rows[1:]))
    last = [r for _, r in rows if r["order"] == model["order"]][-1]
    assert last["samples"] == model["estimation_samples"] - model["order"]  # every estimation row used
    np.testing.assert_array_equal(last["a"], model["a"])  # the trajectory ends at the estimate


def test_high_orders_find_the_first_two_fd_modes_within_3_percent(run):
    model = _model(run)
    summary = json.loads((run["runs"] / "small" / "simulate" / "summary.json").read_text())
    modes = summary["natural_frequencies_hz"][:2]
    for entry in model["sweep"]:
        if entry["order"] < 8:
            continue
        found = np.array(entry["modal_frequencies_hz"], dtype=float)
        for f in modes:
            nearest = found[np.argmin(np.abs(found - f))]
            # the acceptance bound; measured errors are ~0.3 % (see docs/identification.md)
            assert abs(nearest - f) / f < 0.03, (entry["order"], f, found)


@pytest.mark.cpu_variant
def test_identify_is_deterministic(run):
    names = ["model.json", "fit.mcap", "plots/poles.png"]
    before = {n: (run["dir"] / n).read_bytes() for n in names}
    res = _cli("identify", run["config"], "--runs-dir", run["runs"], "--quiet")
    assert res.exit_code == 0, res.output
    for n in names:
        assert (run["dir"] / n).read_bytes() == before[n], n


def test_missing_simulate_artifacts_name_the_command_to_run(tmp_path):
    config = tmp_path / "small.yaml"
    config.write_text(SMALL)
    res = _cli("identify", config, "--runs-dir", tmp_path / "runs")
    assert res.exit_code == 2
    assert f"run first: flexid simulate {config} --runs-dir {tmp_path / 'runs'}" in res.output
    assert "Traceback" not in res.output


def test_truncated_signals_are_refused_with_the_command(run, tmp_path):
    import shutil

    runs = tmp_path / "runs"
    shutil.copytree(run["runs"] / "small" / "simulate", runs / "small" / "simulate")
    path = runs / "small" / "simulate" / "signals.mcap"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    res = _cli("identify", run["config"], "--runs-dir", runs)
    assert res.exit_code == 2
    assert "signals.mcap" in res.output and "flexid simulate" in res.output
    assert "Traceback" not in res.output


@pytest.mark.parametrize("orders, needle", [("[0, 2]", "identify.orders"), ("[two]", "identify.orders"),
                                             ("[2, 2]", "must not repeat")])
def test_bad_order_values_are_config_errors(tmp_path, orders, needle):
    config = tmp_path / "bad.yaml"
    config.write_text(SMALL.replace("orders: [2, 8, 10]", f"orders: {orders}"))
    res = _cli("identify", config, "--runs-dir", tmp_path / "runs")
    assert res.exit_code == 2
    assert needle in res.output and "Traceback" not in res.output


def test_too_few_samples_and_constant_input_are_refused(run, tmp_path):
    runs = run["runs"]
    config = tmp_path / "small.yaml"
    config.write_text(SMALL.replace("decimate: 30", "decimate: 1000"))  # 30 samples left
    res = _cli("identify", config, "--runs-dir", runs)
    assert res.exit_code == 2 and "too few samples for order 10" in res.output

    flat = tmp_path / "flat.yaml"
    flat.write_text(SMALL.replace("duration: 3.0", "duration: 1.0\n  torque: {amplitude: 0.0}").replace("[2, 8, 10]", "[2]"))
    # a constant (zero) input is refused where it is set, before anything is simulated (issue 21: it
    # used to be found by identify, blamed on signals.mcap)
    res = _cli("simulate", flat, "--runs-dir", tmp_path / "runs")
    assert res.exit_code == 2 and "simulate.torque.amplitude: must be non-zero" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "runs" / "small" / "simulate").exists()

    # a zero amplitude is refused by the config (simulate.torque.amplitude); a pulse that starts after the
    # estimation half leaves the torque exactly 0 where the model is fitted (no decimation filter to ring)
    flat.write_text(SMALL.replace("duration: 3.0", "duration: 1.0\n  torque: {start: 0.9}").replace("[2, 8, 10]", "[2]")
                    .replace("decimate: 30", "decimate: 1"))
    assert _cli("simulate", flat, "--runs-dir", tmp_path / "runs").exit_code == 0
    res = _cli("identify", flat, "--runs-dir", tmp_path / "runs")
    assert res.exit_code == 2
    assert "constant" in res.output and "signals.mcap" in res.output and "Traceback" not in res.output


def test_a_diverging_model_is_reported_with_null_and_status_not_a_crash():
    import dataclasses

    from flexid.ident.arx import ArxModel, simulate
    from flexid.ident.workflow import Sweep, fit_order, prepare, select_best, validate
    from flexid.settings import IdentifyConfig
    from flexid.stages.identify import model_dict, sweep_table
    from flexid.store.encoding import to_json_bytes

    rng = np.random.default_rng(0)
    u = rng.standard_normal(3000)
    data = prepare(u, simulate(ArxModel([-1.5, 0.7], [1.0, 0.5], 0.01), u), 0.01)
    good = fit_order(data, 2)
    unstable = ArxModel([-2.2, 1.1], [1.0, 0.5], data.sample_time)  # poles 1.1 ± 0.3j
    bad = dataclasses.replace(good, order=3, model=unstable, **validate(data, unstable, label="order 3"))
    fits = [good, bad]
    result = Sweep(data, fits, select_best(fits, "mse_simulation"), "mse_simulation", bad.warnings)
    assert result.best_fit is good
    model = json.loads(to_json_bytes(model_dict(result, IdentifyConfig(orders=[2, 3]), [])))
    entry = model["sweep"][1]
    # non-finite metrics are null beside an explicit status
    assert entry["mse_simulation"] is None and entry["fit_percent"] is None
    assert entry["stable"] is False and entry["diverged"] is True
    assert any("diverges" in w for w in model["warnings"])
    assert " inf " in sweep_table(result)


def test_the_closing_line_lists_the_lightly_damped_modes_or_says_there_are_none(run):
    """The modes the closing line lists are model.json's lightly damped ones; none is said in words."""
    from flexid.ident.arx import lightly_damped_modes

    model = _model(run)
    listed = lightly_damped_modes(model["modal_frequencies_hz"], model["damping_ratios"])
    line = next(ln for ln in run["output"].splitlines() if ln.startswith("identify:"))
    if len(listed):
        assert "lightly damped modes at " + ", ".join(f"{x:.2f}" for x in listed) + " Hz" in line
    else:
        assert "no lightly damped modes" in line
    assert "none Hz" not in line


def test_a_recordings_mode_table_says_no_fd_modes_were_compared():
    """A recording has no FD beam: identify's table lists its modes and says nothing was compared, never
    "extra pole pair" (which claims a comparison that found no beam mode for it)."""
    from flexid.ident.workflow import mode_table
    from flexid.stages.identify import mode_lines

    text = mode_lines(mode_table([0.01, 13.25, 34.8, 90.0], [0.5, 0.01, 0.02, 0.3], []))
    assert "extra pole pair" not in text and "FD f" not in text and "matched" not in text
    assert "no FD or analytic modes to compare with" in text
    rows = [line.split() for line in text.splitlines()[1:-1]]
    assert rows == [["1", "13.250", "0.0100"], ["2", "34.800", "0.0200"]]


def test_a_simulated_runs_mode_table_still_compares_with_the_fd_modes(run):
    """With the FD beam's natural frequencies the table keeps its columns and its matched / extra wording."""
    from flexid.ident.workflow import mode_table
    from flexid.stages.identify import mode_lines

    assert "FD f (Hz)" in run["output"] and "no FD or analytic modes" not in run["output"]
    text = mode_lines(mode_table([13.3, 13.9, 34.8], [0.01, 0.02, 0.01], [13.25, 34.8, 63.5]))
    assert [line.split()[-1] for line in text.splitlines()[1:]] == ["yes", "pair)", "yes"]
    assert "no (extra pole pair)" in text.splitlines()[2]


def test_the_terminal_mode_table_spells_a_missing_figure_as_report_md_does():
    """A mode with no FD mode near it has no beam frequency and no error: printed as text.MISSING ("–"), the
    spelling of report.md's same table and of flexid show, not a hyphen."""
    from flexid.stages.identify import mode_lines
    from flexid.text import MISSING

    modes = [{"frequency_hz": 3.1, "damping_ratio": 0.01, "beam_frequency_hz": 3.0, "relative_error": 0.03, "matched": True},
             {"frequency_hz": 9.0, "damping_ratio": 0.02, "beam_frequency_hz": None, "relative_error": None, "matched": False}]
    extra = mode_lines(modes).splitlines()[2].split()
    assert extra[:3] == ["2", "9.000", "0.0200"] and extra[3:5] == [MISSING, MISSING]
