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

from flexid.store.artifacts import RunFolder
from flexid.errors import UpstreamError
from flexid.store.mcap import McapSource, read_blocks
from flexid.settings import load_config
from flexid.stages import StageContext
from flexid.stages import evaluate as evaluate_stage
from flexid.stages import identify as identify_stage
from flexid.stages import simulate as simulate_stage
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


def _fake_tune(ctx: StageContext, gains: dict) -> dict:
    model = json.loads(ctx.run.path("identify", "model").read_text())
    t = ctx.config.tune
    res = {"model_order": model["order"], "sample_time": model["sample_time"], "filter_coefficient": t.filter_coefficient,
           "horizon": t.horizon, "reference": t.reference, "cost": t.cost, "a": model["a"], "b": model["b"]}
    for opt, (kp, ki, kd) in gains.items():
        res[opt] = {"kp": kp, "ki": ki, "kd": kd, "cost": 0.1, "evaluations": 1, "history": [0.1], "seed": 1}
    with ctx.output("tune", [ctx.run.path("identify", "model")]) as out:
        out.write_json("result", res)
        out.write_bytes(ctx.run.path("tune", "history"), b"placeholder")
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
                data = read_blocks(src, f"/{opt}/{plant}/{label}/blocks")
                assert len(data["t"]) == K  # 1 600 samples < response_samples: no thinning
                assert {"reference", "output", "control", "disturbance", "torque"} <= set(data)
                if label == "step":
                    assert np.all(data["disturbance"] == 0)
                else:
                    assert data["disturbance"].max() > 0


def test_unstable_controller_is_reported_not_a_crash(upstream, tmp_path):
    shutil.copytree(upstream / "runs", tmp_path / "runs")
    ctx = _ctx(tmp_path, SMALL)
    _fake_tune(ctx, {"ga": (0.5, 10.0, 0.0)})  # far too much integral action, no derivative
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
    from flexid.store.documents import Report, validate_document

    shutil.copytree(upstream / "runs", tmp_path / "runs")
    ctx = _ctx(tmp_path, SMALL)
    _fake_tune(ctx, {"ga": (0.5, 10.0, 0.0), "pso": GOOD["pso"]})  # ga diverges: its metrics are not finite
    evaluate_stage.run(ctx)
    for stage, key in (("simulate", "summary"), ("identify", "model"), ("tune", "result"), ("evaluate", "report")):
        doc = json.loads(ctx.run.path(stage, key).read_text())
        bad = [(where, v) for where, v in _strings(doc) if v.lower().lstrip("+-") in ("inf", "nan", "infinity")]
        assert not bad, f"{stage}/{key}: {bad[:5]}"
        assert validate_document(stage, key, doc) == []  # the DESIGN.md §3 keys are all there
    report = json.loads(ctx.run.path("evaluate", "report").read_text())
    Report.model_validate(report)  # DESIGN.md §3 keys present (null allowed for a non-finite metric)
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
        data = read_blocks(src, f"/{opt}/model/disturbed/blocks")
        last = data["t"] >= data["t"][-1] - period
        expected = np.mean(data["reference"][last] - data["output"][last]) / res["reference"]
        got = report["controllers"][opt]["model"]["disturbed"]["steady_state_error"]
        assert got == pytest.approx(expected, rel=1e-9, abs=1e-12)  # the MCAP holds the same samples
        assert got != report["controllers"][opt]["model"]["steady_state_error"]
