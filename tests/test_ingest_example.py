"""configs/recording.yaml as shipped, on the example recordings a fixture writes with flexid's simulator:
ingest -> identify -> tune (model samples, perturbed modes) -> evaluate -> export, with credible numbers.

The references are the simulation the recordings come from: the FD beam's natural frequencies
(its modal analysis, a computation the identification never sees) and the constraints the
config states. Tolerances: the identified first three modes within 0.5 % of the beam's (measured
0.02 %, 0.005 %, 0.003 %: the bound leaves room for another noise draw or BLAS, not for a missed
mode, which would be tens of % off or absent); the free-run fit on the separate manoeuvre at
least 85 % (measured 91.2 %; the old example's was −123 %).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
from ingest_fixtures import write_example_recording
from small_config import flexid_cli

from flexid.ident.workflow import mode_table

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "recording.yaml"


def test_recording_config_goes_from_the_csv_to_an_exported_controller(tmp_path):
    shutil.copy(CONFIG, tmp_path / "recording.yaml")
    simulated: dict = {}
    csv = write_example_recording(tmp_path, simulated)
    for path in csv.parent.iterdir():
        assert path.stat().st_size < 200_000, path
    r = flexid_cli("run", "recording.yaml", "--quiet", cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    r = flexid_cli("export", "recording.yaml", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    root = tmp_path / "runs/recording"
    summary = json.loads((root / "ingest/summary.json").read_text())
    assert summary["channels"]["hub"]["unit"] == "rad" and summary["samples"] == 5950  # 6 s at 1 kHz, from 0.05 s
    assert summary["validation"]["kind"] == "recording" and summary["validation"]["samples"] == 3000
    model = json.loads((root / "identify/model.json").read_text())
    assert model["validation"]["kind"] == "experiment" and model["validation"]["fit_percent"] >= 85.0
    found = [m["frequency_hz"] for m in model["modes"]]
    for beam in simulated["natural_frequencies_hz"][:3]:
        nearest = min(found, key=lambda f: abs(f - beam))
        assert abs(nearest - beam) <= 5e-3 * beam, (beam, found)
    result = json.loads((root / "tune/result.json").read_text())
    names = [m["name"] for m in result["uncertainty_models"]]
    assert len([n for n in names if n.startswith("model_sample:")]) == 10
    report = json.loads((root / "evaluate/report.json").read_text())
    assert sorted({e["plant"] for e in report["model_robustness"]}) == sorted(names)
    limits = {"overshoot_percent": 5.0, "settling_time": 3.0, "sensitivity_peak": 2.0}
    for e in report["model_robustness"]:  # every controller meets the config's constraints on every sample
        assert e["stable"] and e["settled"], e
        assert all(e[k] <= v for k, v in limits.items()), e
    for name, c in report["controllers"].items():
        assert c["model"]["stable"] and c["model"]["overshoot_percent"] <= 5.0 and c["model"]["settling_time"] <= 3.0, name
    assert "simulate" not in {p.name for p in root.iterdir()}
    for name in ("controller.json", "flexid_controller.h", "flexid_controller.c", "model.mat"):
        assert (root / "export" / name).is_file()
    status = flexid_cli("runs", "--runs-dir", "runs", cwd=tmp_path)
    assert status.returncode == 0, status.stderr


def test_a_recordings_modes_are_listed_unmatched_without_beam_modes():
    """A recording has no FD beam: the mode table lists its lightly damped modes (ζ < 0.1, f > 0.5 Hz),
    none matched (it raised a TypeError as soon as a recording's model had one mode)."""
    freqs, zetas = [0.01, 13.25, 34.8, 90.0], [0.5, 0.01, 0.02, 0.3]
    table = mode_table(freqs, zetas, [])
    assert [m["frequency_hz"] for m in table] == [13.25, 34.8]
    assert all(m["beam_frequency_hz"] is None and m["relative_error"] is None and not m["matched"] for m in table)
    np.testing.assert_equal([m["damping_ratio"] for m in table], [0.01, 0.02])
