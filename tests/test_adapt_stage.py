"""The adapt stage end to end on the small run: the names the issue lists, the trace's topic, optional-ness.

The numbers of the recommended scenario are in docs/adaptive.md (measured by the stage itself); here
the stage's plumbing: the artifacts and their keys, exit code 2 without an adapt section, and that a
config without one runs exactly the four stages it always did.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexid.store.mcap import McapSource, read_samples
from tests.small_config import flexid_cli

ADAPT_CONFIG = """name: small_adapt
seed: 2
simulate:
  sections: 6
  time_step: 2.0e-4
  duration: 4.0
  damping_ratio: 0.02
  torque: {kind: prbs, amplitude: 0.1, clock: 0.002, start: 0.05}
identify:
  decimate: 5
  orders: [6]
  integrators: 2
  initial_covariance: exact
tune:
  controller: pid2dof
  filter_coefficient: 10.0
  horizon: 5.0
  bounds: {kp: [0, 5], ki: [0, 2], kd: [0, 1], b: [0, 1]}
  optimizers: [de]
  de: {population: 8, generations: 4}
evaluate:
  plants: [model]
adapt:
  payload_change: {time: 3.9, mass: 0.04}
  manoeuvres: 4
  manoeuvre_duration: 2.0
  schedule_payloads: [0.0]
  mode_every: 20
  prefilter: {enabled: true, order: 2, cutoff_hz: 40.0, highpass_hz: 2.0}
  rest_duration: 2.0
"""

MOVE_KEYS = {"start", "end", "residual_tip_deflection", "overshoot_percent", "settling_time", "peak_torque"}


@pytest.mark.parametrize("update, update_at", [("schedule", "check"), ("retune", "check"), ("both", "manoeuvre_start")])
def test_adapt_stage_writes_the_named_artifacts(tmp_path, update, update_at):
    text = ADAPT_CONFIG + f"  update: {update}\n  update_at: {update_at}\n  retune: {{population: 5, generations: 2}}\n"
    (tmp_path / "a.yaml").write_text(text)
    proc = flexid_cli("run", "a.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    folder = tmp_path / "runs" / "small_adapt" / "adapt"
    report = json.loads((folder / "report.json").read_text())
    for loop in ("fixed", "adaptive"):
        assert isinstance(report[loop]["stable_on_true_plant"], bool)
        assert len(report[loop]["manoeuvres"]) == 4
        assert all(MOVE_KEYS <= set(m) for m in report[loop]["manoeuvres"])
    assert all({"t", "frequency_hz", "accepted"} <= set(m) for m in report["adaptive"]["tracked_modes"])
    assert report["adaptive"]["tracked_modes"]
    for u in report["adaptive"]["updates"]:
        assert {"t", "kp", "ki", "kd", "b", "notch_hz", "shaper_hz", "ms_true_plant"} <= set(u)
    assert set(report["true_first_mode_hz"]) == {"before", "after"}
    assert report["true_first_mode_hz"]["after"] < report["true_first_mode_hz"]["before"]
    assert "time_to_adapt_manoeuvres" in report
    src = McapSource(folder / "trace.mcap", "flexid adapt a.yaml")
    cols = read_samples(src, "/adapt")  # one message per controller sample
    assert {"t", "r", "u", "y", "tip_deflection", "payload_mass"} <= set(cols)
    assert cols["payload_mass"][0] == 0.0 and cols["payload_mass"][-1] == 0.04
    dt = np.diff(cols["t"])
    assert np.allclose(dt, dt[0], rtol=1e-9) and np.array_equal(cols["log_time"], np.round(cols["t"] * 1e9))
    assert (folder / "report.md").exists() and (folder / "plots" / "tracked_mode.png").exists()
    # flexid.api reads it as every other JSON artifact (docs/contract.md: each JSON artifact as a dict or document);
    # it had no property for adapt/report.json
    from flexid.api import open_run

    run = open_run(folder.parent)
    assert run.adapt_report == report
    assert run.adapt_report_document.time_to_adapt_manoeuvres == report["time_to_adapt_manoeuvres"]
    assert report["adaptive"]["update"] == update
    assert (report["gain_schedule"] == []) == (update == "retune")  # re-tuning alone tunes no schedule
    if update_at == "manoeuvre_start":  # proposals only at the check at a move's start (2 s moves, 20 ms checks)
        starts = {m["start"] for m in report["adaptive"]["manoeuvres"]}
        for e in report["adaptive"]["updates"] + report["adaptive"]["rejected"]:
            assert e.get("kind") == "fallback" or any(abs(e["t"] - s0) < 1e-9 for s0 in starts), e
    # time to adapt as the issue defines it, written out: the level is the median residual of the moves
    # before the change but the first; the first move after it within 1.2x that level, 1-based
    k0 = report["scenario"]["first_manoeuvre_after_change"]
    res = [m["residual_tip_deflection"] for m in report["adaptive"]["manoeuvres"]]
    level = float(np.median(res[1:k0] or res[:k0]))
    assert report["residual_before_change"] == pytest.approx(level, rel=1e-12)
    assert report["residual_over_before_change"] == pytest.approx([r / level for r in res[k0:]], rel=1e-12)
    within = [i + 1 for i, r in enumerate(res[k0:]) if r <= 1.2 * level]
    assert report["time_to_adapt_manoeuvres"] == (within[0] if within else None)
    # the terminal/report.md text names the moves its ratios cover (it said "moves 1-4" for any number)
    n = min(4, len(res) - k0)
    assert report["must_show"]["residual_ratio_text"].endswith(
        f"(adaptive/fixed, {'move 1' if n == 1 else f'moves 1-{n}'} after it)")


def test_adapt_without_its_section_is_a_clear_error(small_run, tmp_path):
    run = small_run.copy(tmp_path / "r")
    proc = flexid_cli("adapt", run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd)
    assert proc.returncode == 2
    assert "adapt" in proc.stderr and "Traceback" not in proc.stderr
    assert not (run.root / "adapt").exists()


def test_a_config_without_adapt_runs_the_four_stages(small_run):
    from flexid.settings import load_config
    from flexid.store import catalog

    config, _ = load_config(small_run.config)
    assert config.adapt is None
    assert catalog.pipeline(config) == ("simulate", "identify", "tune", "evaluate")
    assert not (small_run.root / "adapt").exists()


def test_an_unknown_adapt_key_names_the_section(tmp_path):
    (tmp_path / "b.yaml").write_text(ADAPT_CONFIG.replace("  manoeuvres: 4", "  manoeuvers: 4"))
    proc = flexid_cli("adapt", "b.yaml", "--runs-dir", "runs", cwd=tmp_path)
    assert proc.returncode == 2
    assert "adapt" in proc.stderr and "manoeuvers" in proc.stderr and "Traceback" not in proc.stderr


def test_a_prefilter_above_nyquist_is_a_config_error(tmp_path):
    # the small run's controller rate is 1 ms: Nyquist 500 Hz
    text = ADAPT_CONFIG.replace("cutoff_hz: 40.0", "cutoff_hz: 600.0")
    (tmp_path / "c.yaml").write_text(text)
    proc = flexid_cli("run", "c.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300)
    assert proc.returncode == 2
    assert "c.yaml" in proc.stderr and "adapt.prefilter" in proc.stderr and "Nyquist" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "runs" / "small_adapt" / "adapt").exists()  # nothing half-written


def test_an_unknown_shaper_kind_names_the_key_and_the_registry(tmp_path):
    (tmp_path / "k.yaml").write_text(ADAPT_CONFIG.replace("  rest_duration: 2.0", "  rest_duration: 2.0\n  shaper_kind: zvx"))
    proc = flexid_cli("adapt", "k.yaml", "--runs-dir", "runs", cwd=tmp_path)
    assert proc.returncode == 2
    assert "shaper_kind" in proc.stderr and "zvd" in proc.stderr and "Traceback" not in proc.stderr


def test_no_forgetting_runs_and_bounds_the_rest_check_by_the_initial_covariance(tmp_path):
    # λ = 1 is allowed (adapt.forgetting_factor ≤ 1): without forgetting the information only grows, so
    # tr P ≤ tr P(0) = initial_covariance · (number of parameters); the p_max/(1 − λ^t) bound divided by zero
    (tmp_path / "f.yaml").write_text(ADAPT_CONFIG + "  forgetting_factor: 1.0\n  initial_covariance: 1000.0\n")
    proc = flexid_cli("run", "f.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    root = tmp_path / "runs" / "small_adapt"
    model = json.loads((root / "identify" / "model.json").read_text())
    n = model["na"] - model["structure"]["integrators"] + model["nb"]  # RLS on A' and B
    rest = json.loads((root / "adapt" / "report.json").read_text())["adaptive"]["rest_check"]
    assert rest["trace_bound"] == pytest.approx(1000.0 * n, rel=1e-12)
    assert rest["max_trace_P"] <= rest["trace_bound"]


def test_a_residual_window_past_the_move_is_a_config_error(tmp_path):
    # 2 s moves at the 1 ms controller rate: the last sample of a move is 1.999 s after its start, so a
    # residual from 2.5 s after it would average no sample (every residual null, every ratio "–")
    (tmp_path / "w.yaml").write_text(ADAPT_CONFIG + "  residual_after: 2.5\n")
    proc = flexid_cli("run", "w.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "w.yaml" in proc.stderr and "adapt.residual_after" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "runs" / "small_adapt" / "adapt").exists()  # nothing half-written


@pytest.mark.parametrize("time", [0.0, 6.001, 7.5])
def test_a_payload_change_without_a_move_before_or_after_it_is_a_config_error(tmp_path, time):
    # 4 moves of 2 s at 1 ms start at 0, 2, 4 and 6 s: a change at 0 s left no move before it (residual_before_change
    # null, time to adapt "none"), one after 6 s (sample 6001, in the last move) no move after it (must_show "–");
    # both ran and reported "none within the run's moves" as if the loop had failed to adapt
    text = ADAPT_CONFIG.replace("payload_change: {time: 3.9, mass: 0.04}", f"payload_change: {{time: {time}, mass: 0.04}}")
    (tmp_path / "c.yaml").write_text(text)
    proc = flexid_cli("run", "c.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "c.yaml" in proc.stderr and "adapt.payload_change.time" in proc.stderr and "(6 s of the 8 s" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "runs" / "small_adapt" / "adapt").exists()  # nothing half-written


def test_adapt_settings_that_cannot_run_are_config_errors_naming_their_key(tmp_path):
    """Valid alone, wrong for this run's sample time (1 ms) or beam: each exits 2 naming the adapt key, no traceback,
    no adapt folder. A rest check shorter than one mode check (0.01 s: 10 samples < mode_every 20) recorded no
    covariance (a numpy error, exit 1); moves shorter than two samples; a schedule point whose FD beam no gain
    vector stabilises (1000 kg: tune's words, about tune.bounds, said of adapt.schedule_payloads); and a
    prefiltered block too large to lift (mode_every 100 000: a 74.5 GiB matrix), refused with the config."""
    (tmp_path / "r.yaml").write_text(ADAPT_CONFIG.replace("  rest_duration: 2.0", "  rest_duration: 0.01"))
    proc = flexid_cli("run", "r.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "r.yaml: adapt.rest_duration: 0.01 s is 10 samples" in proc.stderr and "mode_every: 20" in proc.stderr
    cases = {"  manoeuvre_duration: 2.0": ("  manoeuvre_duration: 0.0004", "adapt.manoeuvre_duration: manoeuvre duration 0.0004 s is shorter than two samples"),
             "  schedule_payloads: [0.0]": ("  schedule_payloads: [0.0, 1000.0]", "adapt.schedule_payloads: the point at 1000 kg"),
             "  mode_every: 20": ("  mode_every: 100000", "adapt.mode_every: at most 4096 samples with adapt.prefilter")}
    for old, (new, said) in cases.items():
        (tmp_path / "r.yaml").write_text(ADAPT_CONFIG.replace(old, new))
        proc = flexid_cli("adapt", "r.yaml", "--runs-dir", "runs", cwd=tmp_path, timeout=300)
        assert proc.returncode == 2 and said in proc.stderr and "Traceback" not in proc.stderr, (new, proc.stderr)
        assert not (tmp_path / "runs" / "small_adapt" / "adapt").exists()  # nothing half-written


def test_an_infeasible_tuned_controller_is_said_and_reported_so(tmp_path):
    """tune's controller, where both loops start, is the schedule's point at the tuned payload: its feasibility is
    tune's (an unmeetable settling time of 1 ms), said on stderr, not a hard-coded true."""
    text = ADAPT_CONFIG.replace("  de: {population: 8, generations: 4}\n",
                                "  de: {population: 8, generations: 4}\n  constraints: {settling_time: 0.001}\n")
    (tmp_path / "i.yaml").write_text(text)
    proc = flexid_cli("run", "i.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    root = tmp_path / "runs" / "small_adapt"
    assert json.loads((root / "tune" / "result.json").read_text())["de"]["feasible"] is False
    row = json.loads((root / "adapt" / "report.json").read_text())["gain_schedule"][0]
    assert row["source"] == "tune/result.json" and row["feasible"] is False
    assert "warning: adapt: tune's de controller, where the fixed and the adaptive loops start, does not meet" in proc.stderr


def test_a_tune_shaper_the_loops_do_not_use_is_said(tmp_path):
    """Both loops shape their reference with adapt's shaper at the first mode (docs/adaptive.md), so with a
    tune.shaper the fixed loop runs tune's gains on another step than they were tuned on: said on stderr."""
    text = ADAPT_CONFIG.replace("  de: {population: 8, generations: 4}\n",
                                "  de: {population: 8, generations: 4}\n  shaper: {kinds: [zv], modes: [1]}\n")
    (tmp_path / "s.yaml").write_text(text)
    proc = flexid_cli("run", "s.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    f = json.loads((tmp_path / "runs" / "small_adapt" / "tune" / "result.json").read_text())["shaper"]["modes"][0]
    assert (f"warning: adapt: the fixed and the adaptive loops shape the reference with adapt's shaper (ZVD at the "
            f"tracked first mode), not with tune.shaper (ZV at {f['frequency_hz']:.4g} Hz)") in proc.stderr, proc.stderr


def test_show_gives_adapt_s_headline_and_names_an_unreadable_report(tmp_path):
    """flexid show reads adapt/report.json as its document: the updates, both loops' stability and the must-show
    texts from the report; one that is not its document under a manifest matching it (the adaptive loop lost its
    stability) is named on the last line, exit 3 (it showed 'adapt current', exit 0)."""
    from flexid.store.encoding import sha256_file

    (tmp_path / "s.yaml").write_text(ADAPT_CONFIG)
    assert flexid_cli("run", "s.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300).returncode == 0
    path = tmp_path / "runs" / "small_adapt" / "adapt" / "report.json"
    report = json.loads(path.read_text())
    proc = flexid_cli("show", "s.yaml", "--runs-dir", "runs", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    ms = report["must_show"]
    assert (f"adapt: {len(report['adaptive']['updates'])} controller update(s); stable on the true plant: fixed "
            f"{'yes' if report['fixed']['stable_on_true_plant'] else 'no'}") in proc.stdout, proc.stdout
    assert f"  residual after the change {ms['residual_ratio_text']}" in proc.stdout
    assert f"  tracked first mode {ms['tracked_mode_text']}" in proc.stdout
    del report["adaptive"]["stable_on_true_plant"]
    path.write_text(json.dumps(report))
    manifest_path = path.parent / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["outputs"]["adapt/report.json"] = sha256_file(path)
    manifest_path.write_text(json.dumps(manifest))
    proc = flexid_cli("show", "s.yaml", "--runs-dir", "runs", cwd=tmp_path)
    last = proc.stdout.splitlines()[-1]
    assert proc.returncode == 3 and last.startswith("unreadable: ") and "adaptive.stable_on_true_plant" in last, proc.stdout
