"""report.md (flexid/stages/report.py) against the report.json it renders: each cell says what the JSON says."""

from __future__ import annotations

import json
import re

import pytest


def _json(path):
    return json.loads(path.read_text())


def _render(run_root, report: dict) -> str:
    from flexid.documents import parse_document
    from flexid.stages.report import render

    return render(*(parse_document(stage, key, doc) for stage, key, doc in (
        ("evaluate", "report", report), ("identify", "model", _json(run_root / "identify" / "model.json")),
        ("tune", "result", _json(run_root / "tune" / "result.json")),
        ("simulate", "summary", _json(run_root / "simulate" / "summary.json")))), [])


def _section_rows(md: str, heading: str) -> dict[tuple[str, str], list[str]]:
    """The table under ``heading``: (optimiser, plant) -> the row's cells."""
    section = md.split(heading, 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and len(cells) > 2 and cells[1] in ("model", "fd"):
            rows[(cells[0], cells[1])] = cells
    return rows


@pytest.mark.parametrize("settling", [None, float("inf")])
def test_a_disturbed_loop_that_never_settles_reads_not_settled(small_run, settling):
    """A repeating disturbance keeps the loop out of the 2 % band: report.json has ``settled: false`` and
    ``settling_time`` null (inf in the evaluate stage's own Report, which it renders). The disturbance table
    printed "inf" (the stage's render) or "–" (the same report rendered from report.json); the step table spells
    the same status "not settled", and so does the disturbance table now, either way."""
    report = _json(small_run.root / "evaluate" / "report.json")
    loops = [(opt, plant) for opt, per in report["controllers"].items() for plant in report["plants"]
             if per.get(plant) is not None and per[plant]["stable"]]
    assert loops
    for opt, plant in loops:
        d = report["controllers"][opt][plant]["disturbed"]
        d["settled"], d["settling_time"] = False, settling
    rows = _section_rows(_render(small_run.root, report), "## Disturbance test")
    header = ["optimiser", "plant", "peak deviation", "RMS deviation", "overshoot (%)", "settling (s)"]
    for opt, plant in loops:
        cells = dict(zip(header, rows[(opt.upper(), plant)]))
        assert cells["settling (s)"] == "not settled", cells
        d = report["controllers"][opt][plant]["disturbed"]
        assert float(cells["peak deviation"]) == pytest.approx(d["deviation"]["peak"], rel=1e-3)
        assert float(cells["overshoot (%)"]) == pytest.approx(d["overshoot_percent"], rel=1e-3, abs=1e-12)


def test_a_settled_disturbed_loop_shows_its_settling_time(small_run):
    """The other case: ``settled: true`` with a settling time of 1.25 s shows 1.25."""
    report = _json(small_run.root / "evaluate" / "report.json")
    opt = next(iter(report["controllers"]))
    plant = next(p for p in report["plants"] if report["controllers"][opt].get(p) and report["controllers"][opt][p]["stable"])
    d = report["controllers"][opt][plant]["disturbed"]
    d["settled"], d["settling_time"] = True, 1.25
    cells = _section_rows(_render(small_run.root, report), "## Disturbance test")[(opt.upper(), plant)]
    assert re.fullmatch(r"1\.25", cells[5]), cells


def test_a_loop_that_does_not_rise_says_so_in_every_sentence(small_run):
    """A stable loop too slow to reach 90 % within the horizon: report.json has ``rose: false`` and ``rise_time``
    null (inf in evaluate's own Report). The step table said "does not rise"; the summary, the comparison with
    the paper and the FD paragraph said "rise inf s" (or "rise – s" from report.json). Now they say it too."""
    report = _json(small_run.root / "evaluate" / "report.json")
    for rise in (None, float("inf")):
        for per in report["controllers"].values():
            for plant in report["plants"]:
                if per.get(plant) is not None and per[plant]["stable"]:
                    per[plant]["rose"], per[plant]["rise_time"] = False, rise
        md = _render(small_run.root, report)
        assert "does not rise" in md.split("## Summary", 1)[1].split("\n## ", 1)[0], md
        assert not re.search(r"rise (inf|–|nan) s", md), re.findall(r".{60}rise (?:inf|–|nan) s.{20}", md)
        for opt, per in report["controllers"].items():
            if per.get("model") and per["model"]["stable"] and opt in ("ga", "pso"):
                assert f"**{opt.upper()}** on the model: does not rise and overshoot" in md


def test_an_unstable_fd_variant_reads_diverges_in_every_response_column(small_run):
    """An FD variant whose loop is unstable: its overshoot and settling read "diverges", and so do its peak torque and
    peak tip deflection now (they printed the horizon's finite peak of a growing response, as 1.238), like the model
    uncertainty table's peak and the FD table's peak deflection and RMS torque of a diverging loop."""
    report = _json(small_run.root / "evaluate" / "report.json")
    row = {"damping_ratio": 0.002, "optimizer": "ga", "overshoot_percent": None, "payload_mass": 0.5,
           "peak_tip_deflection": 0.09517788892088634, "peak_torque": 1.2380815900400504,
           "sensitivity_peak": 3.110948629985278, "settled": False, "settling_time": None,
           "spectral_radius": 1.000669909310842, "stable": False}  # runs/recommended with a 0.5 kg payload variant
    report["robustness"] = [row]
    md = _render(small_run.root, report)
    line = next(ln for ln in md.splitlines() if ln.startswith("| GA | 0.002 | 0.5 |"))
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    assert cells[3:8] == ["**no**", "diverges", "diverges", "diverges", "diverges"], cells
    assert cells[8] == "3.111", cells  # Ms: the sensitivity on the unit circle, as the model uncertainty table gives it


def test_the_gains_said_to_sit_on_the_search_box_are_those_result_json_lists(small_run):
    """report.md names a gain on the search box exactly where tune's result.json lists it in ``at_bounds`` (the
    one rule, ``optim.base.at_bound``), on the side the gain is: it recomputed the rule for kp, ki and kd only,
    so a pid2dof set-point weight b on its bound was in result.json and not in report.md."""
    from flexid.documents import parse_document
    from flexid.stages.report import render

    root = small_run.root
    report, result = _json(root / "evaluate" / "report.json"), _json(root / "tune" / "result.json")
    opt = next(o for o in ("ga", "pso") if report["controllers"].get(o, {}).get("model", {}).get("stable"))
    gains = report["controllers"][opt]["gains"]
    lo_kd, hi_ki = result["bounds"]["kd"][0], result["bounds"]["ki"][1]
    gains["ki"], gains["kd"] = hi_ki, lo_kd  # both on a bound of the box ...
    result[opt]["at_bounds"] = ["ki"]  # ... but result.json lists only ki
    docs = [("evaluate", "report", report), ("identify", "model", _json(root / "identify" / "model.json")),
            ("tune", "result", result), ("simulate", "summary", _json(root / "simulate" / "summary.json"))]
    md = render(*(parse_document(stage, key, doc) for stage, key, doc in docs), [])
    sentence = next(line for line in md.splitlines() if line.startswith(f"- **{opt.upper()}** on the model"))
    assert "Ki sits on the search box" in sentence and "Kd" not in sentence, sentence
    result[opt]["at_bounds"] = []
    md = render(*(parse_document(stage, key, doc) for stage, key, doc in docs), [])
    sentence = next(line for line in md.splitlines() if line.startswith(f"- **{opt.upper()}** on the model"))
    assert "search box" not in sentence, sentence
