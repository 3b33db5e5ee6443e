"""``flexid run`` end to end through the CLI on a small config: artifacts, manifests, skipping."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexid.settings import load_config, validate_config
from flexid.store import catalog
from flexid.store.encoding import sha256_file
from flexid.store.folder import RunFolder
from tests.references import literal_loop
from tests.small_config import GA_PSO_REST, small_config

SMALL = small_config("tiny", 5, GA_PSO_REST)
#: the stages `flexid run` runs for a simulated config (SMALL's)
STAGES = catalog.pipeline(validate_config({}))


def _flexid(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flexid", *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def _manifests(runs: Path) -> dict[str, dict]:
    return {s: json.loads((runs / "tiny" / s / "manifest.json").read_text()) for s in STAGES}


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pipeline")
    (tmp / "tiny.yaml").write_text(SMALL)
    proc = _flexid("run", "tiny.yaml", "--runs-dir", "out", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    return tmp, proc


def test_first_run_writes_every_artifact_with_consistent_manifests(first_run):
    tmp, proc = first_run
    for stage in STAGES:
        assert f"{stage}: running" in proc.stdout
    root = tmp / "out" / "tiny"
    config, _ = load_config(tmp / "tiny.yaml")
    for stage in STAGES:  # export is made by `flexid export`, not by `flexid run`
        for key, name in catalog.STAGES[stage].files.items():
            if (stage, key) == ("simulate", "validation") and config.simulate.validation is None:
                assert not (root / stage / name).exists()  # written only for a validation experiment
                continue
            assert (root / stage / name).is_file(), f"{stage}/{name} missing"
    run = RunFolder(tmp / "out", "tiny", tmp / "tiny.yaml", False)
    manifests = _manifests(tmp / "out")
    for stage in STAGES:
        assert run.staleness(stage, config) is None
        # every input a stage recorded is byte-identical to the upstream output it read
        for rel, digest in manifests[stage]["inputs"].items():
            up = rel.split("/")[0]
            assert manifests[up]["outputs"][rel] == digest == sha256_file(root / rel)


def test_second_run_skips_every_stage(first_run):
    tmp, _ = first_run
    before = _manifests(tmp / "out")
    proc = _flexid("run", "tiny.yaml", "--runs-dir", "out", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    for stage in STAGES:
        assert f"{stage}: up to date, skipped" in proc.stdout
    assert _manifests(tmp / "out") == before  # nothing rewritten


def test_changing_a_tune_key_reruns_tune_and_evaluate_only(first_run):
    tmp, _ = first_run
    before = _manifests(tmp / "out")
    (tmp / "tiny.yaml").write_text(SMALL.replace("generations: 4", "generations: 5"))
    proc = _flexid("run", "tiny.yaml", "--runs-dir", "out", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    after = _manifests(tmp / "out")
    for stage in ("simulate", "identify"):
        assert f"{stage}: up to date, skipped" in proc.stdout
        assert after[stage] == before[stage]
    for stage in ("tune", "evaluate"):
        assert f"{stage}: running" in proc.stdout
    assert after["tune"]["config_sha256"] != before["tune"]["config_sha256"]
    # evaluate's own section did not change: it reran because its input did (more GA evaluations)
    assert after["evaluate"]["config_sha256"] == before["evaluate"]["config_sha256"]
    assert after["evaluate"]["inputs"]["tune/result.json"] != before["evaluate"]["inputs"]["tune/result.json"]
    assert after["tune"]["config"]["tune"]["ga"]["generations"] == 5


def test_force_reruns_everything(first_run):
    tmp, _ = first_run
    proc = _flexid("run", "tiny.yaml", "--runs-dir", "out", "--force", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    for stage in STAGES:
        assert f"{stage}: running (--force)" in proc.stdout


def test_bad_config_exits_2_without_traceback(tmp_path):
    (tmp_path / "bad.yaml").write_text(SMALL.replace("plants: [model, fd]", "plants: [model, beam]"))
    proc = _flexid("run", "bad.yaml", "--runs-dir", "out", cwd=tmp_path)
    assert proc.returncode == 2
    assert "evaluate.plants" in proc.stderr and "Traceback" not in proc.stderr


def test_tuned_and_evaluated_costs_equal_a_literal_loop(first_run):
    # eq. 25 for the tuned gains, three ways: the tune stage's cost evaluator (result.json), the
    # evaluate stage's simulation (report.json) -- both built on flexid's regressor-form loop --
    # and the per-sample difference equations of tests/references.py, which share no code with
    # either. float64 rounding only: measured 4e-13 (tune) and 1.3e-10 (evaluate) relative to the
    # literal loop; 1e-8 leaves room, while a one-sample shift or a wrong gain moves it by >1e-3.
    tmp, _ = first_run
    root = tmp / "out" / "tiny"
    result = json.loads((root / "tune" / "result.json").read_text())
    report = json.loads((root / "evaluate" / "report.json").read_text())
    assert result["cost"] == "mse"
    Ts, N, r0 = result["sample_time"], result["filter_coefficient"], result["reference"]
    K = int(round(result["horizon"] / Ts))
    for opt in ("ga", "pso"):
        g = result[opt]
        _, _, e = literal_loop(result["a"], result["b"], g["kp"], g["ki"], g["kd"], N, Ts, np.full(K, r0))
        literal = float(np.mean(e * e))
        assert np.isfinite(literal)
        assert float(g["cost"]) == pytest.approx(literal, rel=1e-8)
        assert float(report["controllers"][opt]["model"]["cost"]) == pytest.approx(literal, rel=1e-8)


def test_a_stage_registered_in_the_catalog_is_known_to_cli_settings_store_and_run(tmp_path):
    """Adding a stage is one catalog entry (and its module): nothing else lists the stages."""
    import subprocess
    import sys

    code = """
from pathlib import Path
from flexid.store.catalog import Stage, register_stage
register_stage(Stage("toy", {"note": "note.json"}, ("tune",), seeded=True, summary="A toy stage."))
from typer.testing import CliRunner
from flexid.cli import app
from flexid.store.catalog import pipeline
from flexid.store.folder import RunFolder, stage_status
from flexid.settings import validate_config
run = RunFolder(Path("runs"), "x", Path("x.yaml"))
config = validate_config({})
print(pipeline(config)[-1], run.path("toy", "note").as_posix(), stage_status(run, "toy").status)
from flexid.store.folder import stage_parameters
print(sorted(stage_parameters(config, "toy")))
print("A toy stage." in CliRunner().invoke(app, ["--help"]).output)
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "toy runs/x/toy/note.json missing"
    assert lines[1] == "['seed', 'toy']"  # seeded: the run's seed is one of its parameters
    assert lines[2] == "True"  # `flexid toy CONFIG` exists
