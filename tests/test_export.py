"""``flexid export``: model.mat read back with scipy.io.loadmat, checked against python-control and the run's JSON."""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest
from scipy.io import loadmat

from tests.small_config import flexid_cli

control = pytest.importorskip("control")


def _json(path):
    return json.loads(path.read_text())


def _export(run):
    return flexid_cli("export", run.config.name, "--runs-dir", run.runs_dir.name, cwd=run.cwd)


@pytest.fixture(scope="module")
def exported(small_run, tmp_path_factory):
    run = small_run.copy(tmp_path_factory.mktemp("export"))
    proc = _export(run)
    assert proc.returncode == 0, proc.stderr
    return run


def _mat(run):
    return loadmat(run.root / "export" / "model.mat", squeeze_me=True, struct_as_record=False)


def test_mat_round_trip_holds_the_polynomials_and_gains(exported):
    model = _json(exported.root / "identify" / "model.json")
    result = _json(exported.root / "tune" / "result.json")
    S = _mat(exported)
    nk = model["nk"]
    # docs/contract.md §2.1: b[j] multiplies u(t − nk − j), so B = [zeros(nk), b…] as MATLAB's idpoly takes it
    np.testing.assert_array_equal(S["A"], [1.0, *model["a"]])
    np.testing.assert_array_equal(S["B"], [0.0] * nk + model["b"])
    assert S["Ts"] == model["sample_time"] and S["nk"] == nk
    assert S["u_scale"] == model["normalization"]["u_scale"] and S["y_scale"] == model["normalization"]["y_scale"]
    for name in ("ga", "pso", "de"):
        c = S[name]
        assert (c.Kp, c.Ki, c.Kd) == (result[name]["kp"], result[name]["ki"], result[name]["kd"])
        assert (c.b, c.N, c.Ts) == (1.0, result["filter_coefficient"], result["sample_time"])
        assert c.Tf == pytest.approx(1.0 / c.N, rel=1e-15)


def test_mat_polynomials_reproduce_model_poles_and_closed_loop(exported):
    model = _json(exported.root / "identify" / "model.json")
    result = _json(exported.root / "tune" / "result.json")
    S = _mat(exported)
    G = control.tf(S["B"], S["A"], S["Ts"])  # ascending z⁻¹ with equal length is descending z (×zⁿ)
    poles_json = np.array([complex(re, im) for re, im in model["poles"]])
    np.testing.assert_allclose(np.sort_complex(G.poles()), np.sort_complex(poles_json), atol=1e-9)
    z = control.tf([1, 0], [1], S["Ts"])
    for name in ("ga", "pso", "de"):
        c = S[name]
        C = c.Kp + c.Ki * c.Ts / (z - 1) + c.Kd * c.N / (1 + c.N * c.Ts / (z - 1))  # eq. 24, python-control's algebra
        # tune computed the closed-loop poles its own way (delta-operator state space, flexid.control.pid)
        cl = control.feedback(C * G, 1)
        tuned = np.array([complex(re, im) for re, im in result[name]["poles"]])
        # a degree-6 polynomial formed in z at Ts = 1 ms with poles near 1: 1e-6 covers its rounding
        np.testing.assert_allclose(np.sort_complex(cl.poles()), np.sort_complex(tuned), atol=1e-6)


def test_npz_holds_the_same_content(exported):
    S = _mat(exported)
    with np.load(exported.root / "export" / "model.npz") as npz:
        for key in ("A", "B", "Ts", "nk", "u_scale", "y_scale"):
            np.testing.assert_array_equal(npz[key], S[key])
        for name in ("ga", "pso", "de"):
            for field in ("Kp", "Ki", "Kd", "b", "N", "Ts"):
                assert npz[f"{name}.{field}"] == getattr(S[name], field)
            assert str(npz[f"{name}.controller"]) == S[name].controller == "pid"  # small.yaml: eq. 24
    # reproducible bytes: no clock time in the MAT header or the zip members
    head = (exported.root / "export" / "model.mat").read_bytes()[:116].decode("ascii")
    assert head.startswith("MATLAB 5.0 MAT-file, written by flexid") and "Created on" not in head
    with zipfile.ZipFile(exported.root / "export" / "model.npz") as zf:
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}


def test_export_is_a_stage_with_a_manifest_and_staleness(exported, tmp_path):
    manifest = _json(exported.root / "export" / "manifest.json")
    assert manifest["stage"] == "export"
    assert set(manifest["outputs"]) == {"export/model.mat", "export/model.npz", "export/controller.json",
                                        "export/flexid_controller.h", "export/flexid_controller.c"}
    assert set(manifest["inputs"]) == {"identify/model.json", "tune/result.json"}
    run = exported.copy(tmp_path / "c")
    before = (run.root / "export" / "model.mat").read_bytes()
    assert _export(run).returncode == 0
    assert (run.root / "export" / "model.mat").read_bytes() == before  # same run, same bytes
    proc = flexid_cli("runs", "--runs-dir", run.runs_dir.name, cwd=run.cwd)
    assert proc.returncode == 0 and proc.stdout.splitlines()[2].split()[5] == "current"
    # a tune that reran since: export is stale, and export itself refuses until tune is current again
    result = run.root / "tune" / "result.json"
    result.write_text(result.read_text().replace('"horizon": 5.0', '"horizon": 5.5'))
    proc = flexid_cli("runs", "--runs-dir", run.runs_dir.name, cwd=run.cwd)
    assert proc.stdout.splitlines()[2].split()[3:6] == ["stale", "stale", "stale"]  # tune, evaluate, export
    proc = _export(run)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "tune/result.json changed" in proc.stderr and "run first: flexid tune small.yaml\n" in proc.stderr


def test_export_needs_identify_and_tune(small_run, tmp_path):
    run = small_run.copy(tmp_path)
    for stage in ("tune", "evaluate"):
        os.rename(run.root / stage, tmp_path / f"gone-{stage}")
    proc = _export(run)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "run first: flexid tune small.yaml\n" in proc.stderr
    assert not (run.root / "export").exists()
    run.config.write_text(run.config.read_text().replace("orders: [2, 4]", "orders: [2, 3]"))
    proc = _export(run)
    assert proc.returncode == 2 and "run first: flexid identify small.yaml\n" in proc.stderr



def test_export_writes_feasible_and_notes_an_infeasible_controller(constrained_run, small_run, tmp_path):
    run = constrained_run.copy(tmp_path / "con")
    proc = _export(run)
    assert proc.returncode == 0, proc.stderr
    result = _json(run.root / "tune" / "result.json")
    S = _mat(run)
    with np.load(run.root / "export" / "model.npz") as npz:
        for name in ("ga", "pso"):
            assert result[name]["feasible"] is False
            assert S[name].feasible == 0.0 and float(npz[f"{name}.feasible"]) == 0.0
            assert S[name].b == result[name]["b"]
            assert S[name].controller == str(npz[f"{name}.controller"]) == "pid2dof"  # b alone cannot tell eq. 24
            assert f"note: {name.upper()} is infeasible (violates " in proc.stderr
    # an unconstrained run: every controller feasible = 1, no note
    plain = small_run.copy(tmp_path / "plain")
    proc = _export(plain)
    assert proc.returncode == 0 and "infeasible" not in proc.stderr + proc.stdout
    S = _mat(plain)
    assert all(S[name].feasible == 1.0 for name in ("ga", "pso", "de"))


def test_export_refuses_a_file_where_its_folder_goes(small_run, tmp_path):
    run = small_run.copy(tmp_path)
    (run.root / "export").write_text("my notes\n")
    proc = _export(run)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"{run.runs_dir.name}/small/export: a file" in proc.stderr
    assert (run.root / "export").read_text() == "my notes\n"  # kept where it was, visibly
    assert not list(run.root.glob(".export.*"))


def test_a_deleted_tune_figure_does_not_block_exporting_current_numbers(small_run, tmp_path):
    run = small_run.copy(tmp_path)
    figure = sorted((run.root / "tune" / "plots").glob("*.png"))[0]
    figure.unlink()
    proc = _export(run)
    assert proc.returncode == 0, proc.stderr
    assert (run.root / "export" / "model.mat").is_file()
    # the tune stage itself is still stale (flexid run redraws the figure)
    proc = flexid_cli("runs", "--runs-dir", run.runs_dir.name, cwd=run.cwd)
    assert proc.stdout.splitlines()[2].split()[3] == "stale"


def test_export_line_names_every_file_it_writes(small_run, tmp_path):
    """The one line export prints names the controller files too, not only model.mat and model.npz."""
    run = small_run.copy(tmp_path)
    proc = _export(run)
    assert proc.returncode == 0, proc.stderr
    written = sorted(p.name for p in (run.root / "export").iterdir() if p.name != "manifest.json")
    assert written == ["controller.json", "flexid_controller.c", "flexid_controller.h", "model.mat", "model.npz"]
    line = proc.stdout.strip().splitlines()[-1]
    assert line.startswith("export: ")
    for name in written:
        assert name in line, (name, line)


def _rehash(run, stage: str, name: str) -> None:
    """Put ``<stage>/<name>``'s sha256 (edited by a test) into the stage's manifest, as the stage would have written
    it: the stage is current with the edited file."""
    import hashlib

    manifest_path = run.root / stage / "manifest.json"
    manifest = _json(manifest_path)
    manifest["outputs"][f"{stage}/{name}"] = hashlib.sha256((run.root / stage / name).read_bytes()).hexdigest()
    manifest_path.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")


def test_export_notes_a_controller_evaluate_found_unstable(small_run, tmp_path):
    """A loop evaluate found unstable is said at export (a controller for a rig), when evaluate is current: here
    report.json says GA's FD loop diverged, its manifest hash updated as evaluate would have written it; edited
    without the manifest (evaluate stale: it may be about other gains) nothing is said."""
    run = small_run.copy(tmp_path / "run")
    report_path = run.root / "evaluate" / "report.json"
    report = _json(report_path)
    plant = "fd" if report["controllers"]["ga"].get("fd") else "model"
    report["controllers"]["ga"][plant].update(stable=False, spectral_radius=1.0000936)
    report_path.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    stale = _export(run)
    assert stale.returncode == 0 and "unstable" not in stale.stderr, stale.stderr
    _rehash(run, "evaluate", "report.json")
    proc = _export(run)
    where = "the FD beam" if plant == "fd" else "the identified model"
    assert proc.returncode == 0 and (f"note: GA's loop is unstable on {where} (evaluate/report.json, spectral radius "
                                     "1.0000936): check it before it drives the rig") in proc.stderr, proc.stderr
    assert "PSO's loop" not in proc.stderr and "DE's loop" not in proc.stderr
    # a figure deleted (or edited) makes evaluate stale in `flexid runs`, but no number changed: the note stays
    # (it had gone silently, as if the loop were fine)
    next((run.root / "evaluate" / "plots").iterdir()).unlink()
    proc = _export(run)
    assert proc.returncode == 0 and f"note: GA's loop is unstable on {where}" in proc.stderr, proc.stderr


def test_export_notes_a_controller_unstable_on_some_fd_variants_or_uncertain_models(small_run, tmp_path):
    """Unstable rows of report.json's robustness (FD beam variants) and model_robustness (uncertain models) are said
    at export per controller, with how many of its rows (here two FD variant rows and one model row of GA marked
    unstable, the manifest hash updated as evaluate would have written it)."""
    run = small_run.copy(tmp_path / "run")
    report_path = run.root / "evaluate" / "report.json"
    report = _json(report_path)
    row = {"overshoot_percent": 1.0, "settling_time": 1.0, "settled": True, "peak_torque": 0.1, "spectral_radius": 0.99,
           "sensitivity_peak": 1.5, "stable": True}
    report["robustness"] = [dict(row, optimizer=opt, damping_ratio=0.01, payload_mass=m)
                            for opt in ("ga", "pso") for m in (0.0, 0.25, 0.5)]
    report["model_robustness"] = [dict(row, optimizer=opt, plant=f"model_sample:{i}") for opt in ("ga", "pso")
                                  for i in range(4)]
    for r in report["robustness"][1:3] + report["model_robustness"][2:3]:  # GA's
        r.update(stable=False, spectral_radius=1.001)
    report_path.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    _rehash(run, "evaluate", "report.json")
    proc = _export(run)
    assert proc.returncode == 0, proc.stderr
    assert ("note: GA's loop is unstable on 2 of its 3 FD beam variants (evaluate/report.json robustness: "
            "payload_mass 0.25 kg, damping_ratio 0.01; payload_mass 0.5 kg, damping_ratio 0.01): check it before it "
            "drives the rig") in proc.stderr, proc.stderr
    assert ("note: GA's loop is unstable on 1 of its 4 uncertain models (evaluate/report.json model_robustness: "
            "model_sample:2): check it before it drives the rig") in proc.stderr, proc.stderr
    assert "PSO's loop" not in proc.stderr


def test_export_notes_a_controller_tune_found_unstable(small_run, tmp_path):
    """tune/result.json says GA's search stabilised no tuning plant (``stable: false``, ``unstable_on``; here in an
    unconstrained run, where model.mat's feasible is 1 and nothing was said at export): the export says so, with the
    plants result.json names, whether or not evaluate has run; PSO (stable) gets no note."""
    run = small_run.copy(tmp_path / "run")
    result_path = run.root / "tune" / "result.json"
    result = _json(result_path)
    assert not result.get("constraint_limits")  # unconstrained: feasible = 1 in model.mat whatever the loop does
    result["ga"].update(stable=False, unstable_on=["model"])
    result_path.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    _rehash(run, "tune", "result.json")
    proc = _export(run)
    assert proc.returncode == 0, proc.stderr
    assert "note: GA is UNSTABLE on model (tune/result.json: no candidate stabilised every tuning plant" in proc.stderr
    assert "note: PSO" not in proc.stderr and "infeasible" not in proc.stderr, proc.stderr
