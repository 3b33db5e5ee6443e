"""scripts/readme_results.py (``make results``): the README's results section from finished runs."""

import importlib.util
import json
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("readme_results", ROOT / "scripts" / "readme_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_results_section_lists_each_controllers_gains_and_infeasibility_as_report_json_says(constrained_run, tmp_path):
    """A run under the name ``recommended`` (``paper`` not run): one row per optimiser and plant with the
    gains of report.json (read here as plain JSON, not through flexid's document), and a NOT FEASIBLE note
    for each optimiser result.json calls infeasible; the section is built without editing any README."""
    runs = tmp_path / "runs"
    shutil.copytree(constrained_run.root, runs / "recommended")
    report = json.loads((runs / "recommended" / "evaluate" / "report.json").read_text())
    result = json.loads((runs / "recommended" / "tune" / "result.json").read_text())
    script = _script()
    text = script.section(runs, tmp_path / "figures", tmp_path, copy=False)

    fmt = script.fmt
    assert "| paper | not run |" in text
    for opt, entry in report["controllers"].items():
        g = entry["gains"]
        gains = f"{fmt(g['kp'])} / {fmt(g['ki'])} / {fmt(g['kd'])} / b {fmt(g['b'])}"
        for plant in report["plants"]:
            assert f"| recommended | {opt.upper()} | {gains} | {plant} |" in text
    infeasible = [opt for opt in report["controllers"] if result[opt]["feasible"] is False]
    assert infeasible, "the constrained run's fixture has infeasible optimisers"
    for opt in infeasible:
        assert f"recommended {opt.upper()}: NOT FEASIBLE" in text
    assert not (tmp_path / "figures").exists()
