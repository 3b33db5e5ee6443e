"""``flexid sweep`` over an ingest config (configs/recording.yaml): recordings found from the sweep folder.

Each point's config is written into the sweep folder, so a recording path relative to the base
config would name a file that is not there; load_sweep makes it absolute (against the base's
folder; a grid or override value against the sweep file's). cross_evaluate needs FD beams and is
refused for a recording (exit 2 naming the sweep file and the key).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from ingest_fixtures import write_example_recording
from small_config import flexid_cli

from flexid.errors import ConfigError
from flexid.sweep import load_sweep, run_sweep

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "recording.yaml"

#: fewer model samples and evaluations than the shipped 10 and 30 x 80: the sweep's machinery is under
#: test here, not the tuning
OVERRIDES = """overrides:
  tune.uncertainty: {samples: 2, frequency_percent: 10.0, damping_factor: 2.0}
  tune.ga: {population: 8, generations: 5}
  tune.pso: {particles: 8, iterations: 5}
"""


def _layout(tmp_path: Path, sweep_text: str) -> Path:
    (tmp_path / "configs").mkdir()
    shutil.copy(CONFIG, tmp_path / "configs" / "recording.yaml")
    (tmp_path / "sweeps").mkdir()
    path = tmp_path / "sweeps" / "rec.yaml"
    path.write_text(sweep_text)
    return path


def test_recording_paths_become_absolute_against_the_base_and_the_sweep_file(tmp_path):
    path = _layout(tmp_path, "base: ../configs/recording.yaml\ngrid:\n  seed: [1]\n"
                             "  ingest.validation: [null, {path: other/val.csv, time: time, channels: "
                             "{torque: {column: torque}, hub: {column: encoder}, tip: {column: tip}}}]\n")
    sweep = load_sweep(path)
    first, second = (p.data["ingest"] for p in sweep.points)
    expected = str((tmp_path / "configs" / "recordings" / "rig-prbs.csv").resolve())
    assert first["estimation"]["path"] == expected and second["estimation"]["path"] == expected
    assert second["validation"]["path"] == str((tmp_path / "sweeps" / "other" / "val.csv").resolve())
    assert first["validation"] is None


def test_cross_evaluation_of_a_recording_exits_2_naming_the_key(tmp_path):
    path = _layout(tmp_path, "base: ../configs/recording.yaml\ngrid: {seed: [1]}\ncross_evaluate: true\n")
    with pytest.raises(ConfigError, match="cross_evaluate: true needs each point's FD beam"):
        load_sweep(path)
    r = flexid_cli("sweep", str(path), "--quiet", cwd=tmp_path)
    assert r.returncode == 2 and str(path) in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "runs").exists()


def test_a_sweep_of_the_recording_config_runs_every_point_from_the_csv(tmp_path):
    path = _layout(tmp_path, "name: rec\nbase: ../configs/recording.yaml\n" + OVERRIDES +
                   "grid:\n  tune.optimizers: [[ga], [pso]]\n")
    write_example_recording(tmp_path / "configs")
    out = run_sweep(load_sweep(path), tmp_path / "runs", workers=1, quiet=True)
    assert out.exit_code == 0, [o.error for o in out.points]
    for opt in ("ga", "pso"):
        root = tmp_path / "runs" / "rec" / f"tune.optimizers={opt}"
        summary = json.loads((root / "ingest" / "summary.json").read_text())
        assert summary["samples"] == 5950 and summary["source"] == "recording"
        assert summary["files"] == [str((tmp_path / "configs" / "recordings" / name).resolve())
                                    for name in ("rig-prbs.csv", "rig-manoeuvre.csv")]
        result = json.loads((root / "tune" / "result.json").read_text())
        assert opt in json.dumps(result) and (root / "evaluate" / "report.json").is_file()


def test_a_point_whose_recording_is_missing_fails_naming_the_key_and_the_file(tmp_path):
    path = _layout(tmp_path, "name: rec\nbase: ../configs/recording.yaml\ngrid:\n  ingest.estimation.path: [nothere.csv]\n")
    out = run_sweep(load_sweep(path), tmp_path / "runs", workers=1, quiet=True)
    assert out.exit_code != 0
    (point,) = out.points
    missing = str((tmp_path / "sweeps" / "nothere.csv").resolve())
    assert missing in point.error and "recording not found" in point.error and "ingest.estimation.path" in point.error, point.error
