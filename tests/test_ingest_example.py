"""configs/recording.yaml as shipped, on the example recording a fixture writes with flexid's simulator:
ingest -> identify -> tune (model samples, perturbed modes) -> evaluate -> export."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from ingest_fixtures import write_example_recording
from small_config import flexid_cli

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "recording.yaml"


def test_recording_config_goes_from_the_csv_to_an_exported_controller(tmp_path):
    shutil.copy(CONFIG, tmp_path / "recording.yaml")
    csv = write_example_recording(tmp_path)
    assert csv.stat().st_size < 200_000
    r = flexid_cli("run", "recording.yaml", "--quiet", cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    r = flexid_cli("export", "recording.yaml", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    root = tmp_path / "runs/recording"
    summary = json.loads((root / "ingest/summary.json").read_text())
    assert summary["channels"]["hub"]["unit"] == "rad" and summary["samples"] == 5950  # 6 s at 1 kHz, from 0.05 s
    result = json.loads((root / "tune/result.json").read_text())
    names = [m["name"] for m in result["uncertainty_models"]]
    assert len([n for n in names if n.startswith("model_sample:")]) == 10
    report = json.loads((root / "evaluate/report.json").read_text())
    assert sorted({e["plant"] for e in report["model_robustness"]}) == sorted(names)
    assert "simulate" not in {p.name for p in root.iterdir()}
    for name in ("controller.json", "flexid_controller.h", "flexid_controller.c", "model.mat"):
        assert (root / "export" / name).is_file()
    status = flexid_cli("runs", "--runs-dir", "runs", cwd=tmp_path)
    assert status.returncode == 0, status.stderr
