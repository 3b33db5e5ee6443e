"""`flexid tune` end to end on a small run (real simulate and identify through the CLI):
artifacts, result.json against an independent recomputation, history.mcap, determinism, errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from flexid.cli import app
from tests.small_config import small_config

SMALL = small_config("small", 3, """
tune:
  filter_coefficient: 10.0
  horizon: 6.0
  bounds: {kp: [0, 5], ki: [0, 5], kd: [0, 1]}
  ga: {population: 16, generations: 12, crossover_rate: 0.8, mutation_rate: 0.2, elite: 1}
  pso: {particles: 14, iterations: 10, c1: 2.0, c2: 2.0, inertia: [0.9, 0.4]}
  step_points: 150
""")

runner = CliRunner()


def cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def literal_mse(a, b, kp, ki, kd, N, Ts, K, R):
    """Per-sample difference equations of the ARX plant and eq. 24 (independent of flexid.pid)."""
    ys, us = [0.0] * len(a), [0.0] * len(b)
    p = 1.0 - N * Ts
    I = D = e_prev = 0.0
    acc = 0.0
    for _ in range(K):
        y = -sum(ai * yi for ai, yi in zip(a, ys)) + sum(bi * ui for bi, ui in zip(b, us))
        e = R - y
        D = p * D + kd * N * (e - e_prev)
        u = kp * e + I + D
        I += ki * Ts * e
        e_prev = e
        ys = [y] + ys[:-1]
        us = [u] + us[:-1]
        acc += e * e
    return acc / K


def write_config(folder: Path, text: str, name: str = "small.yaml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def upstream(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tune")
    cfg = write_config(tmp, SMALL)
    runs = tmp / "runs"
    for stage in ("simulate", "identify"):
        r = cli(stage, cfg, "--runs-dir", runs, "--quiet")
        assert r.exit_code == 0, r.output
    return tmp, cfg, runs


@pytest.fixture(scope="module")
def tuned(upstream):
    tmp, cfg, runs = upstream
    r = cli("tune", cfg, "--runs-dir", runs, "--quiet")
    assert r.exit_code == 0, r.output
    return tmp, cfg, runs, json.loads((runs / "small" / "tune" / "result.json").read_text())


def test_result_json_has_the_contract_keys_and_consistent_numbers(tuned):
    _tmp, _cfg, runs, res = tuned
    model = json.loads((runs / "small" / "identify" / "model.json").read_text())
    for key in ("model_order", "sample_time", "filter_coefficient", "horizon", "reference", "cost", "a", "b", "samples"):
        assert key in res
    assert res["a"] == model["a"] and res["b"] == model["b"] and res["sample_time"] == model["sample_time"]
    assert res["samples"] == round(6.0 / model["sample_time"])
    for name, pop, gens in (("ga", 16, 12), ("pso", 14, 10)):
        r = res[name]
        for key in ("kp", "ki", "kd", "cost", "evaluations", "history", "seed"):
            assert key in r
        assert r["evaluations"] == pop * gens and len(r["history"]) == gens and r["seed"] == 3
        h = np.array([float(v) for v in r["history"]])
        assert np.all(np.diff(h) <= 0) and h[-1] == r["cost"]
        assert 0 <= r["kp"] <= 5 and 0 <= r["ki"] <= 5 and 0 <= r["kd"] <= 1
        assert r["stable"] and r["spectral_radius"] < 1
        # the reported cost is the literal per-sample loop's MSE for the reported gains (1e-9: the bar)
        ref = literal_mse(res["a"], res["b"], r["kp"], r["ki"], r["kd"], 10.0, res["sample_time"], res["samples"], 1.0)
        assert r["cost"] == pytest.approx(ref, rel=1e-9)


def test_history_mcap_and_plots(tuned):
    _tmp, _cfg, runs, res = tuned
    folder = runs / "small" / "tune"
    with open(folder / "history.mcap", "rb") as f:
        reader = make_reader(f)
        gens = {"ga": [], "pso": []}
        steps = {"ga": [], "pso": []}
        for _s, ch, msg in reader.iter_messages(topics=["/generation", "/step"]):
            d = json.loads(msg.data)
            assert msg.log_time == msg.publish_time == d["generation"] * 1_000_000_000
            (gens if ch.topic == "/generation" else steps)[d["optimizer"]].append(d)
        f.seek(0)
        attachments = [a.name for a in make_reader(f).iter_attachments()]
        f.seek(0)
        compressions = {c.compression for c in make_reader(f).get_summary().chunk_indexes}
    assert "config.yaml" in attachments
    assert compressions == {"zstd"}  # zstd: lz4 left the /step arrays, which repeat each other, 14x larger
    for name, n in (("ga", 12), ("pso", 10)):
        g = sorted(gens[name], key=lambda d: d["generation"])
        assert [d["generation"] for d in g] == list(range(n))
        np.testing.assert_array_equal([d["best_cost"] for d in g], res[name]["history"])
        assert (g[-1]["kp"], g[-1]["ki"], g[-1]["kd"]) == (res[name]["kp"], res[name]["ki"], res[name]["kd"])
        s = sorted(steps[name], key=lambda d: d["generation"])
        assert len(s) == n and all(len(d["y"]) == len(d["t"]) == len(d["u"]) <= 150 for d in s)
        stride = -(-res["samples"] // 150)
        assert s[-1]["t"][0] == 0.0 and 6.0 - stride * res["sample_time"] - 1e-12 <= s[-1]["t"][-1] < 6.0
        np.testing.assert_allclose(np.diff(s[-1]["t"]), stride * res["sample_time"], rtol=1e-9)  # evenly spaced
        assert s[-1]["y"][0] == 0.0  # the plant has one sample of delay
    for png in ("cost_ga_pso.png", "step_generations_ga.png", "step_generations_pso.png", "step_final.png"):
        assert (folder / "plots" / png).stat().st_size > 5000
    manifest = json.loads((folder / "manifest.json").read_text())
    assert set(manifest["inputs"]) == {"identify/model.json"} and manifest["seed"] == 3


@pytest.mark.cpu_variant
def test_same_seed_identical_result_other_seed_differs(upstream, tuned):
    tmp, cfg, runs, res = tuned
    first = (runs / "small" / "tune" / "result.json").read_bytes()
    r = cli("tune", cfg, "--runs-dir", runs, "--quiet")
    assert r.exit_code == 0, r.output
    assert (runs / "small" / "tune" / "result.json").read_bytes() == first  # byte for byte
    other = tmp / "seed4"
    shutil.copytree(runs, other / "runs")
    cfg4 = write_config(other, SMALL.replace("seed: 3", "seed: 4"))
    for stage in ("simulate", "identify", "tune"):  # the seed is part of simulate's parameters too
        assert cli(stage, cfg4, "--runs-dir", other / "runs", "--quiet").exit_code == 0
    res4 = json.loads((other / "runs" / "small" / "tune" / "result.json").read_text())
    assert res4["ga"]["kp"] != res["ga"]["kp"] and res4["pso"]["history"] != res["pso"]["history"]


def test_model_order_from_the_sweep(upstream):
    tmp, _cfg, runs = upstream
    folder = tmp / "order2"
    shutil.copytree(runs, folder / "runs")
    cfg = write_config(folder, SMALL.replace("  filter_coefficient: 10.0", "  model_order: 2\n  filter_coefficient: 10.0"))
    # the tune section changed but identify did not: identify stays current
    r = cli("tune", cfg, "--runs-dir", folder / "runs", "--quiet")
    assert r.exit_code == 0, r.output
    res = json.loads((folder / "runs" / "small" / "tune" / "result.json").read_text())
    model = json.loads((folder / "runs" / "small" / "identify" / "model.json").read_text())
    entry = next(e for e in model["sweep"] if e["order"] == 2)
    assert res["model_order"] == 2 and res["a"] == entry["a"] and res["b"] == entry["b"]


@pytest.mark.parametrize(
    "change, needle",
    [
        (("  filter_coefficient: 10.0", "  filter_coefficient: 2000.0"), "tune.filter_coefficient"),
        (("  filter_coefficient: 10.0", "  model_order: 6\n  filter_coefficient: 10.0"), "tune.model_order"),
    ],
)
def test_bad_tune_settings_exit_2_with_the_key(upstream, change, needle):
    tmp, _cfg, runs = upstream
    folder = tmp / f"bad{abs(hash(needle))}"
    shutil.copytree(runs, folder / "runs", dirs_exist_ok=True)
    cfg = write_config(folder, SMALL.replace(*change))
    r = cli("tune", cfg, "--runs-dir", folder / "runs", "--quiet")
    assert r.exit_code == 2 and needle in r.output and "Traceback" not in r.output


def test_missing_identify_names_the_command(tmp_path):
    cfg = write_config(tmp_path, SMALL)
    r = cli("tune", cfg, "--runs-dir", tmp_path / "runs", "--quiet")
    assert r.exit_code == 2 and "flexid simulate" in r.output and "Traceback" not in r.output


def _edit_model(runs: Path, change) -> None:
    """Change identify/model.json as a hand would, and its manifest's hash with it (so it reads as current)."""
    from flexid.store.encoding import sha256_file

    path = runs / "small" / "identify" / "model.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))
    manifest = json.loads((path.parent / "manifest.json").read_text())
    manifest["outputs"]["identify/model.json"] = sha256_file(path)
    (path.parent / "manifest.json").write_text(json.dumps(manifest))


def _files(folder: Path) -> dict[Path, bytes]:
    """Every file under ``folder`` but the CLI's lock (empty; left for the next command), with its bytes."""
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file() and p.name != ".flexid.lock"}


@pytest.mark.parametrize("key, change, problem", [
    ("a_prime", lambda m: m.update(a_prime="x"), "a_prime: must be a list, got 'x'"),
    ("parameter_covariance", lambda m: m["parameter_covariance"].pop(), "parameter_covariance must be"),
])
def test_a_model_json_with_a_malformed_a_prime_or_covariance_exits_2_naming_the_key(upstream, key, change, problem):
    """tune reads the selected order's a_prime (the model's gain sign) and parameter_covariance (tune.plants:
    model_samples) as model.json's typed keys: a hand-edited wrong value is refused by file and key (exit 2),
    where numpy raised deep in tune (exit 1)."""
    tmp, _cfg, runs = upstream
    folder = tmp / f"malformed_{key}"
    shutil.copytree(runs, folder / "runs")
    _edit_model(folder / "runs", change)
    cfg = write_config(folder, SMALL.replace("  step_points: 150", "  step_points: 150\n  plants: [model, model_samples]\n"
                                             "  uncertainty: {samples: 2}"))
    before = _files(folder / "runs")
    r = cli("tune", cfg, "--runs-dir", folder / "runs", "--quiet")
    assert r.exit_code == 2 and "identify/model.json: unexpected content" in r.output and problem in r.output, r.output
    assert _files(folder / "runs") == before


def test_select_plant_refuses_a_diverged_sweep_entry_written_as_null():
    from flexid.documents import Model
    from flexid.errors import ConfigError
    from flexid.stages.tune import select_plant

    metrics = dict.fromkeys(("mse_one_step", "mse_simulation", "fit_percent", "aic", "fpe"))
    model = Model.model_validate({
        "order": 2, "na": 2, "nb": 2, "nk": 1, "a": [-1.5, 0.6], "b": [0.1, 0.05], "sample_time": 0.01,
        "normalization": {"u_scale": 1.0, "y_scale": 1.0}, "poles": [], "modal_frequencies_hz": [],
        "sweep": [{"order": 2, "na": 2, "nb": 2, "nk": 1, "a": [-1.5, 0.6], "b": [0.1, 0.05], **metrics},
                  {"order": 4, "na": 4, "nb": 4, "nk": 1, "a": [None, 0.0, 0.0, 0.0], "b": [1.0, 1.0, 1.0, 1.0], **metrics}]})
    p = select_plant(model, 2, "model.json", "flexid identify x")
    assert p.order == 2 and p.a.tolist() == [-1.5, 0.6] and p.sample_time == 0.01
    with pytest.raises(ConfigError, match="tune.model_order"):
        select_plant(model, 4, "model.json", "flexid identify x")


def test_a_set_point_bound_with_the_one_dof_pid_is_reported_unused_and_changes_nothing(upstream, tuned):
    tmp, _cfg, runs, res = tuned
    folder = tmp / "unused_b"
    shutil.copytree(runs, folder / "runs")
    cfg = write_config(folder, SMALL.replace("kd: [0, 1]}", "kd: [0, 1], b: [0, 2]}"))
    r = cli("tune", cfg, "--runs-dir", folder / "runs", "--quiet")
    assert r.exit_code == 0, r.output
    assert "warning: tune.bounds.b is not used" in r.output and "pid2dof" in r.output
    again = json.loads((folder / "runs" / "small" / "tune" / "result.json").read_text())
    assert (again["ga"]["kp"], again["pso"]["kd"]) == (res["ga"]["kp"], res["pso"]["kd"])
