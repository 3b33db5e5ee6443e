"""``flexid sweep``: grid expansion and point ids (unit), aggregation (unit, hand-computed
references), and a 2×2 sweep on the shared small config on a dask LocalCluster of worker
processes (integration: artifacts read back independently with json, skipping, partial reruns,
a failing point, 1 worker vs 2, one point against ``flexid run`` alone, cross-evaluation).

The integration tests share one sweep folder and run in file order (each states what it needs).
"""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flexid.cli import app
from flexid.errors import ConfigError
from flexid.settings import NAME_PATTERN, validate_config
from flexid.store.catalog import pipeline
from flexid.sweep import grid as sweep_grid
from flexid.sweep import load_sweep, run_sweep
from flexid.sweep import summary as agg
from tests.small_config import GA_PSO_REST, small_config

TINY = small_config("tiny", 5, GA_PSO_REST)
#: the stages `flexid run` runs for a simulated config (each point's)
STAGES = pipeline(validate_config({}))

SWEEP = """name: tiny2x2
base: ../base/tiny.yaml
grid:
  seed: [1, 2]
  simulate.payload_mass: [0.0, 0.02]
cross_evaluate: true
"""

IDS = ["seed=1,simulate.payload_mass=0.0", "seed=1,simulate.payload_mass=0.02",
       "seed=2,simulate.payload_mass=0.0", "seed=2,simulate.payload_mass=0.02"]


def _write(folder: Path, sweep_text: str = SWEEP, name: str = "sweep.yaml") -> Path:
    (folder / "base").mkdir(parents=True, exist_ok=True)
    (folder / "base" / "tiny.yaml").write_text(TINY)
    (folder / "sweeps").mkdir(exist_ok=True)
    path = folder / "sweeps" / name
    path.write_text(sweep_text)
    return path


def _cli(*args: str):
    return CliRunner().invoke(app, list(args), catch_exceptions=False)


# ---------------------------------------------------------------- grid and point ids (no dask)

def test_point_ids_are_readable_file_safe_and_valid_run_names():
    pts = [{"seed": 3, "simulate.payload_mass": 0.02}, {"identify.orders": [2, 4], "tune.model_order": "best"},
           {"tune.cost": "a/b c", "evaluate.plants": ["model"]}, {"simulate.damping_ratio": 1e-05, "x": True}]
    ids = sweep_grid.point_ids(pts)
    assert ids[0] == "seed=3,simulate.payload_mass=0.02"  # docs/contract.md §2.1's example
    assert ids[1] == "identify.orders=2+4,tune.model_order=best"
    assert ids[2] == "tune.cost=a_b_c,evaluate.plants=model"
    assert ids[3] == "simulate.damping_ratio=1e-05,x=true"
    for pid in ids:
        assert re.fullmatch(NAME_PATTERN, pid) and "/" not in pid


def test_colliding_and_long_ids_get_a_stable_hash_suffix():
    ids = sweep_grid.point_ids([{"k": "a/b"}, {"k": "a b"}, {"k": "c"}])
    assert ids[2] == "k=c"
    assert ids[0] != ids[1] and ids[0].startswith("k=a_b+") and ids[1].startswith("k=a_b+")
    assert sweep_grid.point_ids([{"k": "a/b"}, {"k": "a b"}]) == ids[:2]  # same values, same ids
    long = sweep_grid.point_ids([{"k": "x" * 400}])[0]
    assert len(long) <= sweep_grid.MAX_ID and re.fullmatch(NAME_PATTERN, long)


def test_expansion_is_the_product_with_the_last_key_fastest():
    pts = sweep_grid.expand({"a": [1, 2], "b": ["x", "y", "z"]})
    assert len(pts) == 6
    assert pts[:4] == [{"a": 1, "b": "x"}, {"a": 1, "b": "y"}, {"a": 1, "b": "z"}, {"a": 2, "b": "x"}]


def test_load_resolves_base_against_the_sweep_folder_and_builds_point_configs(tmp_path, monkeypatch):
    path = _write(tmp_path)
    monkeypatch.chdir(tmp_path / "base")  # cwd must not matter
    sw = load_sweep(path)
    assert sw.name == "tiny2x2" and sw.base == path.parent / "../base/tiny.yaml" and sw.cross_evaluate
    assert [p.id for p in sw.points] == IDS
    p = sw.points[1]
    assert p.error is None and p.data["name"] == p.id and p.data["seed"] == 1
    assert p.data["simulate"]["payload_mass"] == 0.02 and p.data["simulate"]["sections"] == 6  # base kept
    from flexid.settings import parse_yaml, validate_config

    assert validate_config(parse_yaml(p.config_text)).simulate.payload_mass == 0.02


@pytest.mark.parametrize("grid, key", [
    ("simulate.payload_mas: [0.0]", "simulate.payload_mas"),
    ("simulat.payload_mass: [0.0]", "simulat.payload_mass"),
    ("seed.value: [1]", "seed.value"),
    ("tune.ga.populaton: [4]", "tune.ga.populaton"),
])
def test_unknown_dotted_key_exits_2_naming_the_sweep_file_and_key(tmp_path, grid, key):
    path = _write(tmp_path, f"base: ../base/tiny.yaml\ngrid:\n  {grid}\n", "bad.yaml")
    res = _cli("sweep", str(path), "--runs-dir", str(tmp_path / "out"))
    assert res.exit_code == 2
    assert str(path) in res.output and f"grid.{key}" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "out").exists()  # nothing written


def test_workers_with_a_scheduler_is_a_usage_error(tmp_path):
    res = _cli("sweep", str(_write(tmp_path)), "--scheduler", "tcp://127.0.0.1:1", "--workers", "2",
               "--runs-dir", str(tmp_path / "out"))
    assert res.exit_code == 2 and "--workers sizes the local cluster" in res.output


def test_more_workers_than_the_machine_can_hold_exit_2_before_anything_starts(tmp_path, monkeypatch):
    """--workers 1000000 started a LocalCluster of a million processes (minutes of CPU before the first
    point, deaf to SIGTERM while the cluster starts); it is refused, and nothing is written."""
    import flexid.threads

    monkeypatch.setattr(flexid.threads, "available_cpus", lambda: 2)
    res = _cli("sweep", str(_write(tmp_path)), "--workers", "9", "--runs-dir", str(tmp_path / "out"))
    assert res.exit_code == 2 and "--workers 9: at most 8 (4 per CPU" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "out").exists()


def test_cross_plant_labels_name_only_what_the_points_on_a_beam_share():
    """A cross table row is the beam a controller was tuned on. Labelled by the first point's simulate.* values
    (or its id), a grid of seed × identify.decimate (one beam) said "tuned on seed=1,identify.decimate=5" for the
    controllers of all four points; a noise grid named one noise value for a beam every noise value shares."""
    from flexid.sweep.grid import Point
    from flexid.sweep.runner import plant_labels

    def pt(pid, **values):
        return Point(values={k.replace("__", "."): v for k, v in values.items()}, id=pid, data={}, error=None)

    one_beam = [[pt("seed=1,identify.decimate=5", seed=1, identify__decimate=5),
                 pt("seed=2,identify.decimate=4", seed=2, identify__decimate=4)]]
    assert plant_labels(one_beam) == ["beam"]
    payload = [[pt("a", seed=1, simulate__payload_mass=0.0), pt("b", seed=2, simulate__payload_mass=0.0)],
               [pt("c", seed=1, simulate__payload_mass=0.01), pt("d", seed=2, simulate__payload_mass=0.01)]]
    assert plant_labels(payload) == ["simulate.payload_mass=0.0", "simulate.payload_mass=0.01"]  # as before
    noise = [[pt("n1", simulate__output_noise_std=0.001, simulate__payload_mass=0.0),
              pt("n2", simulate__output_noise_std=0.002, simulate__payload_mass=0.0)]]
    assert plant_labels(noise) == ["simulate.payload_mass=0.0"]
    assert plant_labels([[pt("x", seed=1)], [pt("y", seed=2)]]) == ["x", "y"]  # a beam of one point: its id
    assert plant_labels([[pt("p", seed=1), pt("q", seed=2)], [pt("r", seed=1), pt("s", seed=2)]]) == ["beam 1", "beam 2"]


def test_a_sweep_file_whose_stem_is_no_run_name_says_the_name_came_from_the_stem(tmp_path):
    # "my sweep.yaml" without a name key: the message named a `name` key the file does not have
    path = _write(tmp_path, "base: ../base/tiny.yaml\ngrid: {seed: [1]}\n", "my sweep.yaml")
    with pytest.raises(ConfigError, match=r"name: .*got 'my sweep' \(without a name key, the sweep file's stem"):
        sweep_grid.load_sweep(path)
    named = _write(tmp_path, "name: 'a b'\nbase: ../base/tiny.yaml\ngrid: {seed: [1]}\n", "named.yaml")
    with pytest.raises(ConfigError, match=r"got 'a b'$"):
        sweep_grid.load_sweep(named)


def test_a_sweep_named_like_a_run_in_the_runs_folder_exits_2_before_anything_is_written(tmp_path):
    # runs/tiny2x2 is a run (stage folders): the sweep wrote its point folders, summary and plots among them, and
    # `flexid runs` then listed the run and hid the points
    run = tmp_path / "out" / "tiny2x2"
    (run / "simulate").mkdir(parents=True)
    res = _cli("sweep", str(_write(tmp_path)), "--runs-dir", str(tmp_path / "out"))
    assert res.exit_code == 2 and "a run's folder" in res.output and "Traceback" not in res.output
    assert sorted(p.name for p in run.iterdir()) == ["simulate"]


def test_a_run_named_like_a_sweep_in_the_runs_folder_exits_2_before_anything_is_written(tmp_path):
    """The other way round: runs/tiny2x2 is a sweep (a point folder with its sweep.log) and a config named tiny2x2
    wrote simulate/ among the sweep's points (helper-62's reproduction)."""
    sweep = tmp_path / "out" / "tiny2x2"
    (sweep / "p000").mkdir(parents=True)
    (sweep / "p000" / "sweep.log").write_text("simulate: ran\n")
    config = tmp_path / "tiny2x2.yaml"
    config.write_text("name: tiny2x2\nsimulate: {sections: 4, duration: 0.05}\n")
    res = _cli("simulate", str(config), "--runs-dir", str(tmp_path / "out"), "--quiet")
    assert res.exit_code == 2 and "is a sweep's folder (flexid sweep), not a run's" in res.output, res.output
    assert "Traceback" not in res.output and sorted(p.name for p in sweep.iterdir()) == ["p000"]


def test_the_local_cluster_has_no_more_workers_than_points_to_run():
    from flexid.sweep.runner import local_workers

    assert local_workers(None, 10, 2) == 2  # one per CPU
    assert local_workers(None, 1, 2) == 1  # a worker without a point only costs its start-up
    assert local_workers(8, 3, 2) == 3 and local_workers(8, 20, 2) == 8 and local_workers(1, 20, 2) == 1


def test_a_sweep_folder_in_use_exits_2_before_anything_runs(tmp_path):
    from flexid.store.folder import RunFolder

    path = _write(tmp_path)
    with RunFolder(tmp_path / "out", "tiny2x2", path, default_runs_dir=False).lock(0.0):  # another sweep
        res = _cli("sweep", str(path), "--runs-dir", str(tmp_path / "out"))
    assert res.exit_code == 2 and "in use" in res.output and "Traceback" not in res.output
    assert not any(p.is_dir() for p in (tmp_path / "out" / "tiny2x2").iterdir())  # no point folder


def test_known_keys_inside_sections_and_free_mappings_pass():
    for key in ("seed", "simulate.torque.amplitude", "tune.bounds.kp", "tune.ga.population", "evaluate.disturbance.gain"):
        sweep_grid.check_key(key, "s.yaml")


@pytest.mark.parametrize("text, needle", [
    ("base: ../base/tiny.yaml\ngrid: {seed: [1, 1]}\n", "grid.seed: the value 1 is listed twice"),
    # in the file's words (YAML/JSON null), not Python's None
    ("base: ../base/tiny.yaml\ngrid: {tune.shaper: [null, {kinds: [zv], frequencies_hz: [10.0]}, null]}\n",
     "grid.tune.shaper: the value null is listed twice"),
    ("base: ../base/tiny.yaml\ngrid: {seed: []}\n", "grid.seed: must be a non-empty list"),
    ("base: ../base/tiny.yaml\ngrid: {name: [a]}\n", "grid.name"),
    ("base: ../base/missing.yaml\ngrid: {seed: [1]}\n", "not found"),
    ("base: ../base/tiny.yaml\ngrid: {seed: [1]}\nworkers: 3\n", "workers: unknown key"),
])
def test_bad_sweep_files_are_config_errors(tmp_path, text, needle):
    path = _write(tmp_path, text, "bad.yaml")
    with pytest.raises(ConfigError, match=re.escape(needle)):
        load_sweep(path)


def test_overrides_apply_to_every_point_and_stay_out_of_the_ids(tmp_path):
    path = _write(tmp_path, "base: ../base/tiny.yaml\noverrides: {tune.optimizers: [ga, pso, de], tune.ga.generations: 3}\n"
                            "grid: {seed: [1, 2]}\n", "ov.yaml")
    sw = load_sweep(path)
    assert [p.id for p in sw.points] == ["seed=1", "seed=2"]
    for p in sw.points:
        assert p.error is None and p.data["tune"]["optimizers"] == ["ga", "pso", "de"]
        assert p.data["tune"]["ga"] == {"population": 8, "generations": 3}  # merged into the base's section
    bad = _write(tmp_path, "base: ../base/tiny.yaml\noverrides: {tune.ga.generatons: 3}\ngrid: {seed: [1]}\n", "ov2.yaml")
    with pytest.raises(ConfigError, match=re.escape("overrides.tune.ga.generatons: unknown config key 'generatons'")):
        load_sweep(bad)


def test_an_invalid_grid_value_fails_only_its_point(tmp_path):
    path = _write(tmp_path, "base: ../base/tiny.yaml\ngrid: {tune.ga.population: [8, 1]}\n", "pop.yaml")
    ok, bad = load_sweep(path).points
    assert ok.error is None
    assert "tune.ga.population: must be ≥ 2, got 1" in bad.error and "\n" not in bad.error


# ---------------------------------------------------------------- aggregation (no dask)

def test_spread_matches_hand_computed_quartiles():
    # linear interpolation on the sorted finite values 1, 2, 3, 4: positions 0.75, 1.5, 2.25
    # null is how the artifacts write a non-finite value: it counts as one, not as a sample
    s = agg.spread([4.0, 1.0, float("inf"), 3.0, 2.0, None])
    assert (s["median"], s["q1"], s["q3"], s["iqr"], s["min"], s["max"]) == (2.5, 1.75, 3.25, 1.5, 1.0, 4.0)
    assert (s["n"], s["non_finite"]) == (6, 2)
    assert agg.rate([True, False, None, True]) == {"n": 3, "true": 2, "rate": 2 / 3}


def test_an_unstable_loops_step_metrics_are_not_samples_of_the_fd_spread():
    """The paper config's FD loops diverge with finite numbers (overshoot ~1e36 %, cost ~1e37): the
    FD spreads take only the stable points' metrics, counting the others as non-finite, and the
    report prints "–" where no point has a value, not "– (–––)". Medians by hand."""
    rows = [{"point": f"seed={i}", "seed": i, "status": "ok", "ga.cost": 0.1 * i, "ga.fd.stable": stable,
             "ga.fd.overshoot_percent": ov, "ga.fd.settling_time": st, "ga.fd.cost": c}
            for i, (stable, ov, st, c) in enumerate(
                [(True, 1.0, 2.0, 0.3), (False, 6.3e36, None, 1e37), (True, 3.0, 4.0, 0.5)], start=1)]
    (s,) = agg.statistics(rows, ["seed"])
    assert (s["fd.overshoot_percent"]["median"], s["fd.overshoot_percent"]["non_finite"]) == (2.0, 1)
    assert (s["fd.cost"]["median"], s["fd.cost"]["max"], s["fd.cost"]["non_finite"]) == (0.4, 0.5, 1)
    assert s["fd.stable"] == {"n": 3, "true": 2, "rate": 2 / 3}
    assert s["cost"]["median"] == pytest.approx(0.2)  # the tuned cost (on the model) is not filtered
    for r in rows:
        r.update({"ga.fd.stable": False})
    md = agg.render_report("t", {"seed": [1, 2, 3]}, rows, agg.statistics(rows, ["seed"]), [])
    assert "| 0/3 | – | – |" in md and "e+36" not in md


def test_an_unstable_loops_step_metrics_are_not_drawn_against_the_payload(tmp_path, monkeypatch):
    """metrics_vs_payload.png drew every ok point's FD overshoot, settling time and cost, so a diverging loop's
    finite numbers (6.3e36 %) became the median at its payload, which report.md leaves out. The rows the
    figures get are the statistics' samples: an unstable loop's step metrics null, its stable flag kept."""
    from types import SimpleNamespace

    from flexid.plots import sweep as sweep_plots
    from flexid.sweep.runner import _plots

    rows = [{"point": f"p{i}", "simulate.payload_mass": m, "status": "ok", "ga.cost": 0.1, "ga.feasible": True,
             "ga.fd.stable": stable, "ga.fd.overshoot_percent": ov, "ga.fd.settling_time": 2.0, "ga.fd.cost": 0.3}
            for i, (m, stable, ov) in enumerate([(0.0, True, 1.0), (0.0, False, 6.3e36), (0.02, True, 3.0)])]
    drawn = {}

    def spy(rows_, optimizers, key, xlabel):
        drawn["rows"] = rows_
        return None

    monkeypatch.setattr(sweep_plots, "metrics_against", spy)
    _plots(tmp_path, SimpleNamespace(keys=["simulate.payload_mass"], grid={"simulate.payload_mass": [0.0, 0.02]}),
           rows, None)
    assert [r["ga.fd.overshoot_percent"] for r in drawn["rows"]] == [1.0, None, 3.0]
    assert [r["ga.fd.cost"] for r in drawn["rows"]] == [0.3, None, 0.3]
    assert [r["ga.fd.stable"] for r in drawn["rows"]] == [True, False, True] and drawn["rows"][1]["ga.cost"] == 0.1
    assert rows[1]["ga.fd.overshoot_percent"] == 6.3e36  # summary.csv keeps what report.json says


def _loop(**metrics) -> dict:
    """A report.json loop entry (flexid.documents.Loop) with ``metrics``, every other step metric null."""
    step = {**dict.fromkeys(agg.METRICS), "settled": False, **metrics}
    return {**step, "stable": bool(step["stable"]), "disturbed": {**step, "deviation": {"peak": None, "rms": None}}}


def test_rows_read_whatever_optimisers_result_json_holds():
    from flexid.documents import Model, parse_document

    tuned = {"evaluations": 10, "history": [], "seed": 1}
    result = parse_document("tune", "result", {
        "bounds": {"kp": [0, 1], "ki": [0, 1], "kd": [0, 1]}, "a": [0.1], "b": [0.2], "sample_time": 0.01,
        "filter_coefficient": 100.0, "horizon": 1.0, "reference": 1.0,
        "de": {**tuned, "kp": 1.0, "ki": 2.0, "kd": 3.0, "b": 0.5, "cost": None, "feasible": False},
        "ga": {**tuned, "kp": 0.1, "ki": 0.2, "kd": 0.3, "cost": 0.01}})
    report = parse_document("evaluate", "report", {
        "controllers": {"ga": {"gains": {}, "fd": _loop(stable=True, rise_time=0.5, cost=0.02)}},
        "plants": ["fd"], "optimizers": ["ga"], "sample_time": 0.01})
    model = Model.model_construct(order=4, fit_percent=90.0)  # the two keys a row reads
    row = agg.point_row({"seed": 1}, "seed=1", "ok", None, model, result, report)
    cols = agg.columns([row], ["seed"])
    assert cols[:6] == ["point", "seed", "status", "error", "order", "fit_percent"]
    assert cols[6:10] == ["ga.kp", "ga.ki", "ga.kd", "ga.cost"]  # registry order: GA, PSO, DE
    i = cols.index("de.kp")
    assert cols[i:i + 6] == ["de.kp", "de.ki", "de.kd", "de.b", "de.cost", "de.feasible"] and i > cols.index("ga.fd.cost")
    assert "bounds.kp" not in cols and "ga.b" not in cols and "ga.fd.rise_time" in cols and "ga.model.cost" not in cols
    full = agg.complete([row], cols)[0]
    assert full["de.cost"] is None and full["de.feasible"] is False and full["ga.feasible"] is None
    assert full["ga.fd.rise_time"] == 0.5 and full["ga.fd.peak"] is None
    text = agg.to_csv([full], cols)
    back = list(csv.DictReader(text.splitlines()))[0]
    assert back["de.cost"] == "" and back["de.feasible"] == "false" and back["ga.feasible"] == ""
    assert float(back["ga.kp"]) == 0.1


def test_an_internal_failure_is_recorded_with_its_traceback_in_the_point_log(tmp_path, monkeypatch):
    from flexid.stages import pipeline
    from flexid.sweep.runner import run_point

    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "config.yaml").write_text(TINY.replace("name: tiny", "name: p"))

    def boom(ctx, force=False):
        raise RuntimeError("boom")

    monkeypatch.setattr(pipeline, "run", boom)
    out = run_point(str(tmp_path / "p" / "config.yaml"), str(tmp_path))
    assert (out.status, out.kind, out.error) == ("failed", "internal", "RuntimeError: boom")
    log = (tmp_path / "p" / "sweep.log").read_text()
    assert "Traceback" in log and "status: failed (internal): RuntimeError: boom" in log


# ---------------------------------------------------------------- on a dask cluster

@pytest.fixture(scope="module")
def cluster():
    """Two worker processes, one thread each (as the default local cluster of a 2-core machine)."""
    import logging

    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, silence_logs=logging.ERROR,
                      scheduler_kwargs={"dashboard": False, "dashboard_address": ":0"}) as c:
        yield c.scheduler_address


@pytest.fixture(scope="module")
def swept(tmp_path_factory, cluster):
    tmp = tmp_path_factory.mktemp("sweep")
    path = _write(tmp)
    res = _cli("sweep", str(path), "--scheduler", cluster, "--runs-dir", str(tmp / "runs"))
    assert res.exit_code == 0, res.output
    return tmp, path, tmp / "runs" / "tiny2x2"


def _manifests(point: Path) -> dict:
    return {s: (point / s / "manifest.json").read_bytes() for s in STAGES}


def _stages_ran(root: Path) -> dict:
    log = json.loads((root / "run_log.json").read_text())
    return {pid: sorted(s for s, t in p["stages"].items() if t is not None) for pid, p in log["points"].items()}


def _num(v):
    return float(v) if isinstance(v, str) else v


def test_every_point_is_a_full_run_and_the_rows_match_its_artifacts(swept):
    tmp, _, root = swept
    assert sorted(p.name for p in root.iterdir() if p.is_dir() and p.name != "plots") == IDS
    assert _stages_ran(root) == {pid: sorted(STAGES) for pid in IDS}
    summary = json.loads((root / "summary.json").read_text())
    with open(root / "summary.csv", newline="") as f:
        csv_rows = list(csv.DictReader(f))
    assert [r["point"] for r in summary["rows"]] == [r["point"] for r in csv_rows] == IDS
    for row, crow in zip(summary["rows"], csv_rows):
        point = root / row["point"]
        cfg = (point / "config.yaml").read_text()
        assert f"name: {row['point']}" in cfg or f"name: '{row['point']}'" in cfg
        model = json.loads((point / "identify" / "model.json").read_text())
        result = json.loads((point / "tune" / "result.json").read_text())
        report = json.loads((point / "evaluate" / "report.json").read_text())
        assert row["status"] == "ok" and row["error"] is None
        assert row["seed"] == result["ga"]["seed"] and row["simulate.payload_mass"] == json.loads(
            (point / "simulate" / "summary.json").read_text())["beam"]["payload_mass"]
        assert row["order"] == model["order"] and row["fit_percent"] == model["fit_percent"]
        for opt in ("ga", "pso"):
            for key in ("kp", "ki", "kd", "cost"):
                assert _num(row[f"{opt}.{key}"]) == _num(result[opt][key])
                assert float(crow[f"{opt}.{key}"]) == _num(result[opt][key])  # csv holds the exact float
            assert row[f"{opt}.feasible"] == result[opt].get("feasible")  # null where result.json has none
            for plant in ("model", "fd"):
                for m in ("stable", "rise_time", "overshoot_percent", "settling_time", "peak", "steady_state_error", "cost"):
                    # summary.json writes non-finite numbers as the artifacts do (null)
                    assert _num(row[f"{opt}.{plant}.{m}"]) == _num(report["controllers"][opt][plant][m]), (opt, plant, m)
    stats = {(s["optimizer"], s["group"]["simulate.payload_mass"]): s for s in summary["statistics"]}
    assert set(stats) == {(o, p) for o in ("ga", "pso") for p in (0.0, 0.02)}
    costs = sorted(_num(r["ga.cost"]) for r in summary["rows"] if r["simulate.payload_mass"] == 0.02)
    assert stats[("ga", 0.02)]["cost"]["median"] == pytest.approx((costs[0] + costs[1]) / 2, rel=1e-15)
    assert {p.name for p in (root / "plots").iterdir()} >= {"cost_boxplot.png", "feasible_rate.png",
                                                           "metrics_vs_payload.png", "cross_ga.png", "cross_pso.png"}
    assert "| GA | 0.02 | 2 |" in (root / "report.md").read_text()


def test_cross_evaluation_on_its_own_beam_reproduces_the_evaluate_stage(swept):
    # the evaluate stage's own numerics on the same beam and gains: equal to the last bit
    _, _, root = swept
    cross = json.loads((root / "cross.json").read_text())["entries"]
    assert len(cross) == 4 * 2 * 2  # 4 controllers points x 2 optimisers x 2 distinct beams
    for e in cross:
        own = e["plant"] == "simulate.payload_mass=" + e["controller"].split("=")[-1]
        if own:
            rep = json.loads((root / e["controller"] / "evaluate" / "report.json").read_text())
            fd = rep["controllers"][e["optimizer"]]["fd"]
            for m in ("rise_time", "overshoot_percent", "settling_time", "peak", "cost", "spectral_radius", "stable"):
                assert e[m] == fd[m], m
    other = [e for e in cross if e["plant"] != "simulate.payload_mass=" + e["controller"].split("=")[-1]]
    assert len(other) == 8 and all(e["error"] is None and e["cost"] is not None for e in other)
    assert len(list(csv.DictReader((root / "cross.csv").read_text().splitlines()))) == 16


def test_a_point_equals_flexid_run_alone(swept):
    tmp, _, root = swept
    pid = IDS[3]
    res = _cli("run", str(root / pid / "config.yaml"), "--runs-dir", str(tmp / "alone"), "-q")
    assert res.exit_code == 0, res.output
    for stage, name in (("simulate", "summary.json"), ("simulate", "signals.mcap"), ("identify", "model.json"),
                        ("tune", "result.json"), ("tune", "history.mcap"), ("evaluate", "report.json")):
        assert (tmp / "alone" / pid / stage / name).read_bytes() == (root / pid / stage / name).read_bytes(), name


def test_rerun_skips_every_point(swept, cluster):
    tmp, path, root = swept
    before = {pid: _manifests(root / pid) for pid in IDS}
    summary = (root / "summary.json").read_bytes()
    res = _cli("sweep", str(path), "--scheduler", cluster, "--runs-dir", str(tmp / "runs"))
    assert res.exit_code == 0, res.output
    assert "4 ok (0 ran, 4 up to date)" in res.output
    assert _stages_ran(root) == {pid: [] for pid in IDS}
    assert {pid: _manifests(root / pid) for pid in IDS} == before
    assert (root / "summary.json").read_bytes() == summary


def test_deleting_one_tune_folder_reruns_only_its_tune_and_evaluate(swept, cluster):
    tmp, path, root = swept
    before = {pid: _manifests(root / pid) for pid in IDS}
    rows = json.loads((root / "summary.json").read_text())["rows"]
    shutil.rmtree(root / IDS[1] / "tune")
    res = _cli("sweep", str(path), "--scheduler", cluster, "--runs-dir", str(tmp / "runs"))
    assert res.exit_code == 0, res.output
    assert _stages_ran(root) == {pid: (["evaluate", "tune"] if pid == IDS[1] else []) for pid in IDS}
    after = {pid: _manifests(root / pid) for pid in IDS}
    for pid in IDS:
        same = STAGES if pid != IDS[1] else ("simulate", "identify")
        assert all(after[pid][s] == before[pid][s] for s in same)
    assert json.loads((root / "summary.json").read_text())["rows"] == rows  # same seed, same numbers


def test_one_worker_gives_the_same_rows(swept):
    # one point of the grid (to keep the test short; in the two-worker sweep each worker already
    # ran two points in turn) on run_sweep's own one-worker local cluster: its row equals the one
    # the two-worker sweep computed for the same point, bit for bit
    tmp, _, root = swept
    path = _write(tmp, SWEEP.replace("seed: [1, 2]", "seed: [2]").replace("[0.0, 0.02]", "[0.02]"), "one.yaml")
    out = run_sweep(load_sweep(path), tmp / "one", workers=1, quiet=True)
    assert out.exit_code == 0 and out.timings["workers"] == 1
    rows = json.loads((out.root / "summary.json").read_text())["rows"]
    assert [r["point"] for r in rows] == IDS[3:]
    assert rows == json.loads((root / "summary.json").read_text())["rows"][3:]


def test_a_point_with_an_invalid_value_fails_alone_with_its_message(swept, cluster):
    # same sweep name: the valid point is the first sweep's, current, so it is skipped
    tmp, _, root = swept
    path = _write(tmp, "name: tiny2x2\nbase: ../base/tiny.yaml\ngrid:\n  seed: [1]\n"
                       "  simulate.payload_mass: [0.0, -0.5]\n", "bad_point.yaml")
    res = CliRunner().invoke(app, ["sweep", str(path), "--scheduler", cluster, "--runs-dir", str(tmp / "runs")],
                             catch_exceptions=False)
    assert res.exit_code == 2
    assert "Traceback" not in res.output
    assert re.search(r"failed seed=1,simulate\.payload_mass=-0\.5: .*simulate\.payload_mass: must be in \[0, ", res.output)
    rows = {r["point"]: r for r in json.loads((root / "summary.json").read_text())["rows"]}
    assert rows["seed=1,simulate.payload_mass=0.0"]["status"] == "ok"
    bad = rows["seed=1,simulate.payload_mass=-0.5"]
    assert bad["status"] == "failed" and re.search(r"simulate\.payload_mass: must be in \[0, .*, got -0\.5$", bad["error"])
    assert bad["ga.cost"] is None and not (root / bad["point"] / "simulate").exists()
    assert "## Failed points" in (root / "report.md").read_text()


def _doctored(swept, dest: Path, pid: str, rel: str, edit) -> tuple[Path, Path]:
    """A copy of the sweep folder (under ``dest/runs``) whose point ``pid`` has its file ``rel`` rewritten by ``edit``
    (text -> text), every manifest of the point holding the new hash: the stages stay current (a file edited by hand
    with its manifests, or written by another tool). The runs folder and the doctored file."""
    import hashlib

    root = swept[2]
    runs = dest / "runs"
    shutil.copytree(root, runs / root.name)
    point = (runs / root.name / pid).resolve()
    (point / rel).write_text(edit((point / rel).read_text()))
    digest = hashlib.sha256((point / rel).read_bytes()).hexdigest()
    for manifest in point.glob("*/manifest.json"):
        doc = json.loads(manifest.read_text())
        for kind in ("outputs", "inputs"):
            if rel in doc.get(kind, {}):
                doc[kind][rel] = digest
        manifest.write_text(json.dumps(doc))
    return runs, point / rel


def test_a_point_whose_result_json_is_corrupt_fails_naming_the_file(swept, cluster, tmp_path):
    """A point's tune/result.json that does not parse, with its hash in the manifests: the stages are current, the
    point ran ok, and the summary dropped its numbers without a word (the row said ok, its cells empty). Its row is
    failed (input, exit 2), the message naming the file and the command that rewrites it."""
    runs, doctored = _doctored(swept, tmp_path, IDS[1], "tune/result.json", lambda text: text[:len(text) // 2])
    res = _cli("sweep", str(swept[1]), "--scheduler", cluster, "--runs-dir", str(runs))
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert "3 ok (0 ran, 3 up to date), 1 failed" in res.output
    assert f"failed {IDS[1]}: {doctored}: corrupt JSON" in res.output
    rows = {r["point"]: r for r in json.loads((runs / "tiny2x2" / "summary.json").read_text())["rows"]}
    bad = rows[IDS[1]]
    assert bad["status"] == "failed" and bad["error"].startswith(f"{doctored}: corrupt JSON") and bad["ga.cost"] is None
    assert f"run first: flexid tune {doctored.parent.parent / 'config.yaml'}" in bad["error"]
    assert all(rows[pid]["status"] == "ok" and rows[pid]["ga.cost"] is not None for pid in IDS if pid != IDS[1])
    assert json.loads((runs / "tiny2x2" / "run_log.json").read_text())["points"][IDS[1]]["kind"] == "input"


def test_the_cross_evaluation_warning_goes_where_the_sweeps_warnings_go_also_under_quiet(swept, cluster, tmp_path,
                                                                                        capsys):
    """A point whose simulate/summary.json is invalid (its hash in the manifests) keeps its row (the rows do not read
    the beam) but is left out of the cross table: the warning naming the file reaches run_sweep's ``warn``, as the
    failed-point lines do, under quiet too; it had been a print on stderr of its own, a corrupt file not even that."""
    runs, doctored = _doctored(swept, tmp_path, IDS[2], "simulate/summary.json",
                               lambda text: json.dumps({**json.loads(text), "sections": 0}))
    seen: list[str] = []
    out = run_sweep(load_sweep(swept[1]), runs, scheduler=cluster, quiet=True, warn=seen.append)
    assert out.exit_code == 0 and [r["status"] for r in out.rows] == ["ok"] * 4
    assert len(seen) == 1 and seen[0].startswith(f"warning: cross-evaluation of {IDS[2]} skipped: {doctored}: "
                                                 f"unexpected content; sections: "), seen
    assert "cross-evaluation" not in capsys.readouterr().err
    entries = json.loads((runs / "tiny2x2" / "cross.json").read_text())["entries"]
    assert len(entries) == 3 * 2 * 2 and IDS[2] not in {e["controller"] for e in entries}


def test_a_report_without_nk_is_not_cross_evaluated_on_an_invented_delay(swept):
    """report.json's nk (the model's delay, samples) is optional in its document: the cross table took 1 for a report
    without it. Now each of that controller's entries says what is missing, and has no numbers."""
    from flexid.documents import parse_document
    from flexid.sweep.cross import cross_point

    point = swept[2] / IDS[0]
    report = json.loads((point / "evaluate" / "report.json").read_text())
    del report["nk"]
    summary = parse_document("simulate", "summary", json.loads((point / "simulate" / "summary.json").read_text()))
    rows = cross_point(IDS[0], "own", parse_document("evaluate", "report", report), str(point / "config.yaml"),
                       [("own", summary)])
    assert len(rows) == 2 and all("nk" in r["error"] and r["cost"] is None and r["stable"] is None for r in rows), rows


def test_the_workers_compute_with_the_blas_thread_count_of_flexid_run(monkeypatch):
    """dask sets OPENBLAS/OMP/MKL_NUM_THREADS=1 in its workers; a user's choice (here 3) must reach
    them too, or a sweep point's last digits differ from `flexid run` of its config."""
    import os

    from flexid.sweep.runner import _client, worker_environ
    from flexid.threads import BLAS_THREAD_VARIABLES

    base = {"MALLOC_TRIM_THRESHOLD_": 65536, "OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}
    assert worker_environ({"OMP_NUM_THREADS": "2"}, base) == {"MALLOC_TRIM_THRESHOLD_": 65536, "OMP_NUM_THREADS": "2"}
    assert worker_environ({name: "1" for name in BLAS_THREAD_VARIABLES}, base) == {
        "MALLOC_TRIM_THRESHOLD_": 65536, **{name: "1" for name in BLAS_THREAD_VARIABLES}}
    for name in BLAS_THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")
    client, cluster = _client(None, 1, False)
    try:
        seen = list(client.run(lambda: {n: os.environ.get(n) for n in BLAS_THREAD_VARIABLES}).values())
    finally:
        client.close()
        cluster.close()
    assert seen == [{"OPENBLAS_NUM_THREADS": "3", "OMP_NUM_THREADS": None, "MKL_NUM_THREADS": None,
                     "BLIS_NUM_THREADS": None}]
