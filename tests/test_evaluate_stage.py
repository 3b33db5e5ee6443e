"""The evaluate stage on a small run: artifacts, report.json contents against independent
recomputation, responses.mcap, degenerate (unstable) controllers, missing upstream.

The simulate and identify stages run for real; the tune stage's result.json is written here
through the foundation's atomic stage output (so its manifest is genuine), with gains chosen by
the test, which makes this test independent of the optimisers.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import control
import numpy as np
import pytest

from flexid.errors import UpstreamError
from flexid.settings import load_config
from flexid.stages import StageContext
from flexid.stages import evaluate as evaluate_stage
from flexid.stages import identify as identify_stage
from flexid.stages import simulate as simulate_stage
from flexid.store.folder import RunFolder
from flexid.store.mcap import McapSource, read_signals
from tests.references import literal_fd_loop, literal_loop, zoh_hold
from tests.small_config import small_config

SMALL = small_config("small", 3, """
tune:
  filter_coefficient: 10.0
  horizon: 8.0
evaluate:
  disturbance: {kind: repeating_sequence, times: [0.0, 2.0], values: [0.0, 0.5], start: 1.0, gain: 1.0}
  plants: [model, fd]
""")

GOOD = {"ga": (2.0, 1.0, 0.5), "pso": (1.0, 0.3, 0.4)}


def _ctx(tmp: Path, text: str) -> StageContext:
    cfg_path = tmp / "small.yaml"
    cfg_path.write_text(text)
    config, t = load_config(cfg_path)
    return StageContext(config=config, config_text=t, run=RunFolder(tmp / "runs", config.name, cfg_path, False), quiet=True)


def _fake_tune(ctx: StageContext, gains: dict, **keys) -> dict:
    """result.json with ``gains`` (and ``keys`` as they are) through the stage output: its manifest is genuine."""
    model = json.loads(ctx.run.path("identify", "model").read_text())
    t = ctx.config.tune
    res = {"model_order": model["order"], "sample_time": model["sample_time"], "filter_coefficient": t.filter_coefficient,
           "horizon": t.horizon, "reference": t.reference, "cost": t.cost, "a": model["a"], "b": model["b"], **keys}
    for opt, (kp, ki, kd) in gains.items():
        res[opt] = {"kp": kp, "ki": ki, "kd": kd, "cost": 0.1, "evaluations": 1, "history": [0.1], "seed": 1}
    with ctx.output("tune", [ctx.run.path("identify", "model")]) as out:
        out.write_json("result", res)
        out.temp_path(ctx.run.path("tune", "history")).write_bytes(b"placeholder")
    return res


@pytest.fixture(scope="module")
def upstream(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("evaluate")
    ctx = _ctx(tmp, SMALL)
    simulate_stage.run(ctx)
    identify_stage.run(ctx)
    return tmp


@pytest.fixture(scope="module")
def evaluated(upstream, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("evaluated")
    shutil.copytree(upstream / "runs", tmp / "runs")
    ctx = _ctx(tmp, SMALL)
    res = _fake_tune(ctx, GOOD)
    evaluate_stage.run(ctx)
    report = json.loads(ctx.run.path("evaluate", "report").read_text())
    return ctx, res, report


def test_artifacts_and_manifest(evaluated):
    ctx, _, _ = evaluated
    folder = ctx.run.stage_dir("evaluate")
    for name in ("report.json", "report.md", "responses.mcap", "manifest.json"):
        assert (folder / name).is_file()
    manifest = json.loads((folder / "manifest.json").read_text())
    assert set(manifest["inputs"]) == {"tune/result.json", "identify/model.json", "simulate/summary.json"}
    plots = {Path(p).name for p in manifest["outputs"] if p.startswith("evaluate/plots/")}
    assert {"step_responses.png", "disturbance.png", "disturbed.png", "fd_responses.png"} <= plots
    assert ctx.run.staleness("evaluate", ctx.config) is None
    md = (folder / "report.md").read_text()
    assert "Table 1" in md and "eq. 16" in md and "](plots/step_responses.png)" in md
    upstream_figures = sorted(ctx.run.root.glob("*/plots/*.png"))  # every upstream stage's figure, linked
    assert {p.parent.parent.name for p in upstream_figures} >= {"simulate", "identify"}
    for p in upstream_figures:
        if p.parent.parent.name != "evaluate":
            assert f"](../{p.parent.parent.name}/plots/{p.name})" in md, p


def test_report_keys(evaluated):
    _, _, report = evaluated
    keys = {"rise_time", "overshoot_percent", "settling_time", "peak", "peak_time", "steady_state_error", "cost"}
    for opt in ("ga", "pso"):
        for plant in ("model", "fd"):
            entry = report["controllers"][opt][plant]
            assert keys <= set(entry) and keys <= set(entry["disturbed"])
            assert {"peak", "rms"} <= set(entry["disturbed"]["deviation"])
            assert {"gain_margin", "phase_margin_deg"} <= set(entry["margins"])
            assert {"peak_torque", "rms_torque"} <= set(entry["effort"])
        assert "residual_vibration" in report["controllers"][opt]["fd"]


def test_model_metrics_match_independent_loop(evaluated):
    ctx, res, report = evaluated
    a, b, Ts = np.array(res["a"]), np.array(res["b"]), res["sample_time"]
    N, r0 = res["filter_coefficient"], res["reference"]
    K = int(round(res["horizon"] / Ts))
    for opt, (kp, ki, kd) in GOOD.items():
        # the loop written out sample by sample: ARX difference equation (nk = 1) and eq. 24 as
        # forward-Euler integrator + filtered derivative, e = r - y, u applied from the next sample
        p = 1 - N * Ts
        y = np.zeros(K)
        u = np.zeros(K)
        integ = ud = e_prev = 0.0
        for k in range(K):
            y[k] = -sum(a[i] * y[k - 1 - i] for i in range(a.size) if k - 1 - i >= 0) + sum(
                b[i] * u[k - 1 - i] for i in range(b.size) if k - 1 - i >= 0
            )
            e = r0 - y[k]
            ud = p * ud + kd * N * (e - e_prev)
            u[k] = kp * e + integ + ud
            integ += ki * Ts * e
            e_prev = e
        A = np.concatenate([[1.0], a])
        B = np.concatenate([[0.0], b])
        Nc = np.array([kp + kd * N, -kp * (1 + p) + ki * Ts - 2 * kd * N, kp * p - ki * Ts * p + kd * N])
        Dc = np.array([1.0, -(1 + p), p])
        NB, DA = np.convolve(Nc, B), np.convolve(Dc, A)
        Q = np.zeros(max(NB.size, DA.size))
        Q[: NB.size] += NB
        Q[: DA.size] += DA
        t = np.arange(K) * Ts
        entry = report["controllers"][opt]["model"]
        assert entry["stable"] == bool(np.max(np.abs(np.roots(Q))) < 1)
        ref = control.step_info(y, t, yfinal=r0)  # integral action: final value = reference
        # python-control reads times off the grid, the stage interpolates: one sample apart at most
        assert abs(float(entry["rise_time"]) - ref["RiseTime"]) <= Ts
        assert float(entry["overshoot_percent"]) == pytest.approx(ref["Overshoot"], rel=1e-6, abs=1e-6)
        # eq. 25 on the same samples; the stage's delta-operator simulation and this recursion
        # differ by rounding only (they agree to 1e-11 relative here; a wrong sample would be ~1e-3)
        assert float(entry["cost"]) == pytest.approx(np.mean((r0 - y) ** 2), rel=1e-8)


def test_fd_loop_reaches_reference_in_metres(evaluated):
    ctx, _, report = evaluated
    model = json.loads(ctx.run.path("identify", "model").read_text())
    y_scale = model["normalization"]["y_scale"]
    for opt in GOOD:
        fd = report["controllers"][opt]["fd"]
        assert fd["stable"] is True
        assert fd["reference_m"] == pytest.approx(y_scale * report["reference"], rel=1e-12)
        # settled (within the 2 % band) before the 8 s horizon ends, so within 2 % of the reference
        assert fd["settled"] is True
        assert fd["final_tip_displacement"] == pytest.approx(fd["reference_m"], rel=0.02)


def test_responses_mcap(evaluated):
    ctx, res, _ = evaluated
    K = int(round(res["horizon"] / res["sample_time"]))
    src = McapSource(ctx.run.path("evaluate", "responses"))
    for opt in GOOD:
        for plant in ("model", "fd"):
            for label in ("step", "disturbed"):
                data = read_signals(src, f"/{opt}/{plant}/{label}")
                assert len(data["t"]) == K  # 1 600 samples < response_samples: no thinning
                assert {"reference", "output", "control", "disturbance", "torque"} <= set(data)
                if label == "step":
                    assert np.all(data["disturbance"] == 0)
                else:
                    assert data["disturbance"].max() > 0


def test_unstable_controller_is_reported_not_a_crash(upstream, tmp_path):
    shutil.copytree(upstream / "runs", tmp_path / "runs")
    ctx = _ctx(tmp_path, SMALL)
    _fake_tune(ctx, {"ga": (0.5, 10.0, 0.0), "pso": GOOD["pso"]})  # ga: far too much integral action, no derivative
    evaluate_stage.run(ctx)
    text = ctx.run.path("evaluate", "report").read_text()
    report = json.loads(text)
    for plant in ("model", "fd"):
        entry = report["controllers"]["ga"][plant]
        assert entry["stable"] is False
        assert entry["spectral_radius"] >= 1
    assert "NaN" not in text and "Infinity" not in text  # non-finite values are null
    md = ctx.run.path("evaluate", "report_md").read_text()
    assert "**unstable**" in md and "diverges" in md


def _strings(doc, path=""):
    """Every string value in a JSON document, with its dotted path."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _strings(v, f"{path}.{k}" if path else k)
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _strings(v, f"{path}[{i}]")
    elif isinstance(doc, str):
        yield path, doc


def test_non_finite_values_are_null_beside_a_status(upstream, tmp_path):
    """Issue 10 item 14: no "inf"/"nan" strings (pandas and MATLAB's jsondecode type them as text)."""
    from flexid.documents import Report
    from flexid.store.documents import read_document

    shutil.copytree(upstream / "runs", tmp_path / "runs")
    ctx = _ctx(tmp_path, SMALL)
    _fake_tune(ctx, {"ga": (0.5, 10.0, 0.0), "pso": GOOD["pso"]})  # ga diverges: its metrics are not finite
    evaluate_stage.run(ctx)
    for stage, key in (("simulate", "summary"), ("identify", "model"), ("tune", "result"), ("evaluate", "report")):
        doc = json.loads(ctx.run.path(stage, key).read_text())
        bad = [(where, v) for where, v in _strings(doc) if v.lower().lstrip("+-") in ("inf", "nan", "infinity")]
        assert not bad, f"{stage}/{key}: {bad[:5]}"
        read_document(ctx.run.path(stage, key), stage, key, None)  # the docs/contract.md §3 keys: no UpstreamError
    report = json.loads(ctx.run.path("evaluate", "report").read_text())
    Report.model_validate(report)  # docs/contract.md §3 keys present (null allowed for a non-finite metric)
    ga = report["controllers"]["ga"]["model"]
    assert ga["stable"] is False and ga["settled"] is False
    assert ga["settling_time"] is None and ga["steady_state_error"] is None
    for key in ("rise_time", "overshoot_percent", "settling_time", "peak", "peak_time", "steady_state_error", "cost"):
        assert key in ga and key in ga["disturbed"]
    pso = report["controllers"]["pso"]["model"]
    assert pso["stable"] is True and isinstance(pso["settling_time"], float) and pso["settled"] is True
    assert set(pso["margins"]) >= {"gain_margin", "phase_margin_deg", "phase_crossover", "gain_crossover"}


def test_missing_tune_names_the_command(upstream, tmp_path):
    shutil.copytree(upstream / "runs", tmp_path / "runs")
    ctx = _ctx(tmp_path, SMALL)
    with pytest.raises(UpstreamError) as err:
        evaluate_stage.run(ctx)
    assert "flexid tune" in str(err.value)


def _listing(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` but the CLI's lock (empty; left for the next command) by path, with its bytes."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != ".flexid.lock"}


@pytest.mark.parametrize("bands, problem", [
    (None, r"shaper\.bands: must be a list, got None"),
    ([[0.9, 1.1]], r"shaper: bands has 1 entries, modes 2 and band_residuals 2: one of each per mode"),
])
def test_a_result_shaper_without_one_band_per_mode_exits_2_naming_the_file_and_key(upstream, tmp_path, bands, problem):
    """A result.json whose hash matches its manifest but whose shaper's ``bands`` is null (a TypeError deep in
    evaluate, exit 1) or misses a mode (silently dropped): evaluate refuses it by file and key, exit 2, and
    leaves the runs folder as it was."""
    import re

    from flexid.control.shaping import design_grid_shaper
    from tests.small_config import flexid_cli

    shutil.copytree(upstream / "runs", tmp_path / "runs")
    ctx = _ctx(tmp_path, SMALL)
    Ts = json.loads(ctx.run.path("identify", "model").read_text())["sample_time"]
    shaper = design_grid_shaper(["zvd", "zv"], [13.0, 40.0], [0.02, 0.02], 0.05, Ts, bands=[(0.9, 1.1), (1.0, 1.0)])
    _fake_tune(ctx, GOOD, shaper={**shaper.as_dict(), "bands": bands})
    before = _listing(tmp_path / "runs")
    proc = flexid_cli("evaluate", "small.yaml", "--runs-dir", "runs", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert re.search(r"tune/result\.json: unexpected content\n  " + problem, proc.stderr), proc.stderr
    assert _listing(tmp_path / "runs") == before


@pytest.mark.cpu_variant
def test_rerun_is_bit_identical(evaluated):
    ctx, _, _ = evaluated
    files = [ctx.run.path("evaluate", k) for k in ("report", "report_md", "responses")]
    before = [p.read_bytes() for p in files]
    evaluate_stage.run(ctx)
    assert [p.read_bytes() for p in files] == before


def test_disturbed_steady_state_error_is_the_last_period_mean(evaluated):
    # a periodic disturbance leaves no constant final value: the reported steady-state error is
    # the mean error over the last disturbance period, recomputed here from responses.mcap
    ctx, res, report = evaluated
    period = ctx.config.evaluate.disturbance.times[-1]
    src = McapSource(ctx.run.path("evaluate", "responses"))
    for opt in GOOD:
        data = read_signals(src, f"/{opt}/model/disturbed")
        last = data["t"] >= data["t"][-1] - period
        expected = np.mean(data["reference"][last] - data["output"][last]) / res["reference"]
        got = report["controllers"][opt]["model"]["disturbed"]["steady_state_error"]
        assert got == pytest.approx(expected, rel=1e-9, abs=1e-12)  # the MCAP holds the same samples
        assert got != report["controllers"][opt]["model"]["steady_state_error"]


# ----------------------------------------------------------------------------- the disturbed run and the margins
# References written here (tests/references.py): the loop of eq. 24 sample by sample with the
# disturbance added to the controller output (the plant input), on the ARX model and on the FD beam
# held at the controller rate; python-control's stability_margins on both open loops, the FD one in
# physical units (torque = u_scale·u, measured y = tip displacement / y_scale).


def _sawtooth(K: int, Ts: float) -> np.ndarray:
    """SMALL's disturbance by hand: times [0, 2] s, values [0, 0.5], switched on at 1 s, gain 1.

    d = 0.25·((t − 1) mod 2) for t ≥ 1 s, in whole samples (no rounding of t at the wraps).
    """
    k = np.arange(K)
    k0, period = int(round(1.0 / Ts)), int(round(2.0 / Ts))
    return np.where(k >= k0, 0.5 * ((k - k0) % period) / period, 0.0)


def _fd_plant_at_controller_rate(ctx, Ts):
    """The beam of simulate/summary.json (its own state space at Δt) held over Ts, built here."""
    from flexid.plant.beam import BeamProperties, build_fd_model

    summary = json.loads(ctx.run.path("simulate", "summary").read_text())
    beam = summary["beam"]
    props = BeamProperties(**{k: float(beam[k]) for k in ("length", "flexural_rigidity", "mass_per_length", "hub_inertia", "payload_mass")})
    ss = build_fd_model(props, int(summary["sections"]), float(summary["sample_time"]), float(summary["damping_ratio"])).state_space()
    k = int(round(Ts / ss.dt))
    assert abs(k * ss.dt - Ts) < 1e-12 * Ts
    Ad, Bd = zoh_hold(ss.A, ss.B, k)
    return Ad, Bd, np.asarray(ss.C)


def _scales(ctx):
    norm = json.loads(ctx.run.path("identify", "model").read_text())["normalization"]
    return float(norm["u_scale"]), float(norm["y_scale"])


def test_disturbance_signal_is_the_configured_sawtooth(evaluated):
    ctx, res, _ = evaluated
    K = int(round(res["horizon"] / res["sample_time"]))
    d = _sawtooth(K, res["sample_time"])
    src = McapSource(ctx.run.path("evaluate", "responses"))
    data = read_signals(src, "/ga/model/disturbed")
    # interpolation of exact breakpoints: only the rounding of t = k·Ts separates them
    np.testing.assert_allclose(data["disturbance"], d, rtol=0, atol=1e-12)


def test_model_disturbed_run_is_the_literal_loop_with_d_at_the_plant_input(evaluated):
    ctx, res, report = evaluated
    a, b, Ts = np.array(res["a"]), np.array(res["b"]), res["sample_time"]
    N, r0 = res["filter_coefficient"], res["reference"]
    K = int(round(res["horizon"] / Ts))
    r, d = np.full(K, r0), _sawtooth(K, Ts)
    src = McapSource(ctx.run.path("evaluate", "responses"))
    for opt, g in GOOD.items():
        y_step, _, _ = literal_loop(a, b, *g, N, Ts, r)
        y_dist, u_dist, e_dist = literal_loop(a, b, *g, N, Ts, r, d)
        data = read_signals(src, f"/{opt}/model/disturbed")
        # regressor-form LTI simulation vs the per-sample recursion: float64 rounding over 8 000
        # steps, measured ≤ 2.3e-11 of max|y|; 1e-9 leaves room. d added to the reference instead
        # moves y by tenths (the reported peak deviation goes 0.17 -> 0.53 for GA).
        np.testing.assert_allclose(data["output"], y_dist, rtol=0, atol=1e-9 * np.abs(y_dist).max())
        np.testing.assert_allclose(data["control"], u_dist, rtol=0, atol=1e-9 * np.abs(u_dist).max())
        np.testing.assert_allclose(data["torque"], _scales(ctx)[0] * (u_dist + d), rtol=0, atol=1e-9 * np.abs(u_dist + d).max())
        entry = report["controllers"][opt]["model"]["disturbed"]
        dev = y_dist - y_step
        # differences of the runs above: measured ≤ 2e-11 relative
        assert entry["deviation"]["peak"] == pytest.approx(np.max(np.abs(dev)), rel=1e-8)
        assert entry["deviation"]["rms"] == pytest.approx(np.sqrt(np.mean(dev**2)), rel=1e-8)
        last = np.arange(K) * Ts >= (K - 1) * Ts - 2.0  # the last full disturbance period
        assert entry["steady_state_error"] == pytest.approx(np.mean(e_dist[last]) / r0, rel=1e-7, abs=1e-12)
        assert entry["cost"] == pytest.approx(np.mean(e_dist**2), rel=1e-8)


def test_fd_disturbed_run_is_the_literal_loop_on_the_held_beam(evaluated):
    ctx, res, report = evaluated
    Ts, N, r0 = res["sample_time"], res["filter_coefficient"], res["reference"]
    K = int(round(res["horizon"] / Ts))
    us, ys = _scales(ctx)
    Ad, Bd, C = _fd_plant_at_controller_rate(ctx, Ts)
    r, d = np.full(K, r0), _sawtooth(K, Ts)
    src = McapSource(ctx.run.path("evaluate", "responses"))
    for opt, g in GOOD.items():
        step = literal_fd_loop(Ad, Bd, C, 1, *g, N, Ts, us, ys, r)
        dist = literal_fd_loop(Ad, Bd, C, 1, *g, N, Ts, us, ys, r, d)
        for label, ref in (("step", step), ("disturbed", dist)):
            data = read_signals(src, f"/{opt}/fd/{label}")
            np.testing.assert_allclose(data["t"], np.arange(K) * Ts, rtol=1e-12, atol=0)  # the metrics' time axis
            # the stage's augmented loop vs this recursion: same arithmetic in another order; the
            # beam's rigid mode integrates the rounding, measured ≤ 6e-13 of max|y|; 1e-8 leaves room
            np.testing.assert_allclose(data["output"], ref["y"], rtol=0, atol=1e-8 * np.abs(ref["y"]).max())
            np.testing.assert_allclose(data["tip_displacement"], ref["outputs"][:, 1], rtol=0,
                                       atol=1e-8 * np.abs(ref["outputs"][:, 1]).max())
            np.testing.assert_allclose(data["torque"], ref["torque"], rtol=0, atol=1e-8 * np.abs(ref["torque"]).max())
            np.testing.assert_allclose(data["control"], ref["u"], rtol=0, atol=1e-8 * np.abs(ref["u"]).max())  # before d
        entry = report["controllers"][opt]["fd"]
        assert entry["final_tip_displacement"] == pytest.approx(step["outputs"][-1, 1], rel=1e-8)
        dev, dev_m = dist["y"] - step["y"], dist["outputs"][:, 1] - step["outputs"][:, 1]
        got = entry["disturbed"]["deviation"]
        # measured ≤ 6e-13 relative
        assert got["peak"] == pytest.approx(np.max(np.abs(dev)), rel=1e-8)
        assert got["rms"] == pytest.approx(np.sqrt(np.mean(dev**2)), rel=1e-8)
        assert got["peak_m"] == pytest.approx(np.max(np.abs(dev_m)), rel=1e-8)
        assert got["rms_m"] == pytest.approx(np.sqrt(np.mean(dev_m**2)), rel=1e-8)
        last = np.arange(K) * Ts >= (K - 1) * Ts - 2.0
        assert entry["disturbed"]["steady_state_error"] == pytest.approx(np.mean(r0 - dist["y"][last]) / r0, rel=1e-6, abs=1e-12)


MARGIN_GRID = 4000  # log-spaced points over the five decades below Nyquist


def _grid(Ts):
    return np.geomspace(np.pi / Ts * 1e-5, np.pi / Ts, MARGIN_GRID)


def _margins_python_control(response, w, Ts):
    """python-control's stability_margins on a loop's frequency response sampled on ``w`` (rad/s).

    (Handed the loops as systems, python-control goes through z-polynomials: the ARX model's poles
    lie within ~1e-3 of z = 1, so its transfer function evaluated in float64 puts the model loop's
    0.07 Hz phase crossover 4e-5 off, and the FD loop's degree-16 polynomial with a double pole at
    z = 1 loses the crossovers altogether. The responses are therefore evaluated here, the model's
    in long double, the FD loop's from its state space; ten times the grid changes nothing above 1e-9.)
    """
    gm, pm, sm, wpc, wgc, _ = control.stability_margins(control.frd(response, w, dt=Ts))
    return {"gain_margin": gm, "phase_margin_deg": pm, "stability_margin": sm,
            "phase_crossover_hz": wpc / (2 * np.pi), "gain_crossover_hz": wgc / (2 * np.pi)}


def _check_margins(got: dict, ref: dict):
    # the crossovers are refined on both sides (the stage by root finding, python-control by
    # interpolating the dense grid): measured ≤ 7e-10 relative; 1e-7 leaves room, while dropping
    # u_scale/y_scale from the FD loop gain moves its gain margin by 30 %
    for key in ("gain_margin", "phase_margin_deg", "phase_crossover_hz", "gain_crossover_hz"):
        assert got[key] == pytest.approx(ref[key], rel=1e-7), key
    # the distance to −1 is a minimum over each side's own grid (no refinement): measured ≤ 4e-5
    assert got["stability_margin"] == pytest.approx(ref["stability_margin"], rel=2e-4)


def _model_loop_long_double(a, b, kp, ki, kd, N, Ts, w):
    """``L = C(z) B(z⁻¹)/A(z⁻¹)`` on ``z = e^{jωTs}``, eq. 24 literally, in long double."""
    ld = np.longdouble
    th = w.astype(ld) * ld(Ts)
    zi = (np.cos(th) - 1j * np.sin(th)).astype(np.clongdouble)  # z⁻¹
    z = 1 / zi
    G = np.polyval(np.r_[0.0, b].astype(ld)[::-1], zi) / np.polyval(np.r_[1.0, a].astype(ld)[::-1], zi)
    C = ld(kp) + ld(ki) * ld(Ts) / (z - 1) + ld(kd) * ld(N) / (1 + ld(N) * ld(Ts) / (z - 1))
    return (C * G).astype(complex)


def test_model_margins_match_python_control(evaluated):
    _, res, report = evaluated
    a, b, Ts, N = np.array(res["a"]), np.array(res["b"]), res["sample_time"], res["filter_coefficient"]
    w = _grid(Ts)
    for opt, g in GOOD.items():
        ref = _margins_python_control(_model_loop_long_double(a, b, *g, N, Ts, w), w, Ts)
        _check_margins(report["controllers"][opt]["model"]["margins"], ref)


def test_fd_margins_match_python_control_in_physical_units(evaluated):
    ctx, res, report = evaluated
    Ts, N = res["sample_time"], res["filter_coefficient"]
    us, ys = _scales(ctx)
    Ad, Bd, C = _fd_plant_at_controller_rate(ctx, Ts)
    beam = control.ss(Ad, Bd[:, None], C[1:2], 0.0, dt=Ts)  # hub torque (N m) -> tip displacement (m)
    z = control.tf([1, 0], [1], dt=Ts)
    for opt, (kp, ki, kd) in GOOD.items():
        pid = control.ss(kp + ki * Ts / (z - 1) + kd * N / (1 + N * Ts / (z - 1)))
        # the loop the controller sees: normalised error -> u -> τ = u_scale·u -> tip (m) -> / y_scale
        L = beam * pid * (us / ys)
        w = _grid(Ts)
        ref = _margins_python_control(L(np.exp(1j * w * Ts)), w, Ts)
        _check_margins(report["controllers"][opt]["fd"]["margins"], ref)
        assert ref["gain_margin"] > 1 and ref["phase_margin_deg"] > 0  # these gains are stable on the beam


def test_margins_of_a_double_integrator_model_raise_no_numpy_warning():
    """Review: A(z⁻¹) = 0 in floating point at the lowest grid frequencies of an identified double integrator
    (29 of the 20 000 margin-grid points for this A) leaked 'divide by zero' / 'invalid value' RuntimeWarnings.
    Those points are non-finite by nature and skipped by the margins (fails without the errstate)."""
    import warnings

    from flexid.control.evaluation import evaluate_controllers
    from flexid.settings.evaluate import EvaluateConfig

    Ts, K = 0.004, 500
    a = np.convolve([1.0, -2.0, 1.0], [1.0, -1.5, 0.7])[1:]
    b = np.array([1e-4, 2e-4, 1e-4])
    kp, ki, kd, N = 0.5, 0.1, 0.05, 10.0
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        ctl, _ = evaluate_controllers(a=a, b=b, nk=1, Ts=Ts, N=N, controller="pid", gains={"x": (kp, ki, kd)},
                                      r=np.ones(K), d=np.zeros(K), cfg=EvaluateConfig(plants=["model"]),
                                      cost_kind="mse", u_scale=1.0, y_scale=1.0)
    m = ctl["x"]["model"]["margins"]
    assert ctl["x"]["model"]["stable"]
    assert np.isfinite(m["gain_margin_db"]) and np.isfinite(m["phase_margin_deg"])


def test_evaluate_controllers_hands_each_plant_on_when_it_is_done_and_reports_by_optimiser():
    """``on_plant`` sees every optimiser's runs of one plant before the next plant is simulated (the
    stage queues that plant's figures from it); the results keep the optimiser-major order of report.json,
    and optimisers with the same gains share one simulation."""
    from flexid.control.evaluation import evaluate_controllers
    from flexid.plant.beam import BeamProperties, build_fd_model
    from flexid.settings.evaluate import EvaluateConfig

    # the paper's aluminium beam (EI = 71e9 · 0.019008 · 0.0032004³ / 12, ρA = 2710 · 0.019008 · 0.0032004), 4 sections
    props = BeamProperties(0.9, 71e9 * 0.019008 * 0.0032004**3 / 12, 2710 * 0.019008 * 0.0032004, 5.8598e-4)
    fd_dt, Ts, K = 1e-4, 0.004, 300
    ss = build_fd_model(props, 4, fd_dt, 0.02).state_space()
    a, b = np.array([-1.9, 0.905]), np.array([2e-3, 1.9e-3])
    gains = {"ga": (0.5, 0.1, 0.05), "pso": (0.4, 0.1, 0.05), "de": (0.5, 0.1, 0.05)}
    seen = []

    def on_plant(plant, summaries, runs):
        seen.append((plant, list(summaries), list(runs)))

    ctl, sig = evaluate_controllers(
        a=a, b=b, nk=1, Ts=Ts, N=10.0, controller="pid", gains=gains, r=np.ones(K), d=np.zeros(K),
        cfg=EvaluateConfig(plants=["model", "fd"]), cost_kind="mse", u_scale=0.2, y_scale=1.0,
        fd=(ss, round(Ts / fd_dt), fd_dt), on_plant=on_plant)
    assert seen == [("model", ["ga", "pso", "de"], [("ga", "model"), ("pso", "model"), ("de", "model")]),
                    ("fd", ["ga", "pso", "de"], [("ga", "fd"), ("pso", "fd"), ("de", "fd")])]
    assert list(ctl) == ["ga", "pso", "de"] and all(list(c) == ["gains", "model", "fd"] for c in ctl.values())
    assert list(sig) == [(o, p) for o in gains for p in ("model", "fd")]
    assert sig[("ga", "fd")] is sig[("de", "fd")] and sig[("ga", "fd")] is not sig[("pso", "fd")]



def test_the_terminal_lines_say_not_settled_and_does_not_rise_as_report_md_does():
    """A stable loop that never enters the settling band, or never reaches 90 %, has an infinite settling or rise
    time: the terminal lines printed "settling inf s" (and "rise inf s") where report.md and ``flexid show`` say
    "not settled" and "does not rise"."""
    from types import SimpleNamespace

    lines = []
    ctx = SimpleNamespace(echo=lines.append, echo_committed=lambda stage, msg: lines.append(msg),
                          run=SimpleNamespace(stage_dir=lambda stage: Path("runs") / stage))
    loop = {"stable": True, "rose": False, "rise_time": float("inf"), "overshoot_percent": 0.0, "settled": False,
            "settling_time": float("inf"), "cost": 0.5}
    row = {"optimizer": "ga", "damping_ratio": 0.01, "payload_mass": 0.0, "stable": True, "overshoot_percent": 1.0,
           "settled": False, "settling_time": float("inf"), "peak_torque": 0.3, "sensitivity_peak": 1.8}
    result = SimpleNamespace(controllers=lambda: {"ga": SimpleNamespace(feasible=True)})
    L = SimpleNamespace(optimizers=["ga"], cost_kind="mse", shaper=None)
    evaluate_stage._echo(ctx, SimpleNamespace(plants=["model"]), L, {"ga": {"model": loop}}, [row], result)
    assert "does not rise" in lines[0] and "not settled" in lines[0], lines[0]
    assert "not settled" in lines[1], lines[1]
    assert not any("inf" in line for line in lines), lines
