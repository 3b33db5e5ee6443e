"""flexid.api.open_run: the model, controllers and signals of a run folder, against independent references.

References: the JSON artifacts read here with json (not through flexid), the ARX difference
equation written out below, python-control's own algebra for eq. 24, and the simulate stage's
summary.json for the signal grid.
"""

from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pytest

control = pytest.importorskip("control")

from flexid.api import MissingStageError, open_run  # noqa: E402


def _json(path):
    return json.loads(path.read_text())


def _sorted(z):
    z = np.asarray(z, dtype=complex)
    return z[np.lexsort((z.imag, z.real))]


def test_to_dlti_poles_equal_model_json(small_run):
    # the poles identify wrote into model.json and the roots of the dlti's denominator are two
    # root findings of the same polynomial; order 4 with distinct roots: 1e-9 absolute is rounding
    doc = _json(small_run.root / "identify" / "model.json")
    poles_json = np.array([complex(re, im) for re, im in doc["poles"]])
    G = open_run(small_run.root).model.to_dlti()
    assert G.dt == doc["sample_time"]
    np.testing.assert_allclose(_sorted(G.poles), _sorted(poles_json), atol=1e-9)


def test_to_dlti_is_the_arx_difference_equation(small_run):
    # y(t) = −Σ a_i y(t−i) + Σ_j b[j] u(t − nk − j) (docs/contract.md §2.1), written out sample by sample
    doc = _json(small_run.root / "identify" / "model.json")
    a, b, nk = np.array(doc["a"]), np.array(doc["b"]), int(doc["nk"])
    rng = np.random.default_rng(0)
    u = rng.standard_normal(300)
    y = np.zeros_like(u)
    for t in range(u.size):
        acc = 0.0
        for i, ai in enumerate(a, start=1):
            if t - i >= 0:
                acc -= ai * y[t - i]
        for j, bj in enumerate(b):
            if t - nk - j >= 0:
                acc += bj * u[t - nk - j]
        y[t] = acc
    from scipy.signal import dlsim

    _, y_dlti = dlsim(open_run(small_run.root).model.to_dlti(), u)
    # dlsim goes through a state-space realisation: rounding, amplified by poles near z = 1
    np.testing.assert_allclose(y_dlti[:, 0], y, atol=1e-9 * np.abs(y).max())


def test_physical_units_scale_by_y_over_u(small_run):
    # identify writes b_physical = b·y_scale/u_scale into model.json (its own computation)
    doc = _json(small_run.root / "identify" / "model.json")
    model = open_run(small_run.root).model
    num, den = model.polynomials(physical=True)
    np.testing.assert_allclose(num, np.concatenate([[0.0] * doc["nk"], doc["b_physical"]]), rtol=1e-12)
    np.testing.assert_allclose(den, [1.0, *doc["a"]], rtol=0)
    Gp, Gn = model.to_dlti(physical=True), model.to_dlti()
    w = np.array([0.01, 0.3, 1.0, 2.5])
    ratio = Gp.freqresp(w)[1] / Gn.freqresp(w)[1]
    norm = doc["normalization"]
    np.testing.assert_allclose(ratio, norm["y_scale"] / norm["u_scale"], rtol=1e-12)


def test_model_to_control_matches_scipy(small_run):
    model = open_run(small_run.root).model
    G = model.to_control()
    assert G.dt == model.Ts
    w = np.array([0.05, 0.5, 2.0])  # rad/sample for scipy, rad/s for python-control
    h_scipy = model.to_dlti().freqresp(w)[1]
    h_control = np.array([complex(G(np.exp(1j * wi))) for wi in w])
    np.testing.assert_allclose(h_control, h_scipy, rtol=1e-10)


def test_controllers_are_result_json_and_eq24(small_run):
    result = _json(small_run.root / "tune" / "result.json")
    ctl = open_run(small_run.root).controllers
    assert list(ctl) == ["ga", "pso", "de"]  # the config's order
    for name, c in ctl.items():
        raw = result[name]
        assert (c.kp, c.ki, c.kd, c.cost) == (raw["kp"], raw["ki"], raw["kd"], raw["cost"])
        assert (c.N, c.Ts, c.b) == (result["filter_coefficient"], result["sample_time"], None)
        # eq. 24 built with python-control's own algebra from the raw gains
        Ts, N = result["sample_time"], result["filter_coefficient"]
        z = control.tf([1, 0], [1], Ts)
        ref = raw["kp"] + raw["ki"] * Ts / (z - 1) + raw["kd"] * N / (1 + N * Ts / (z - 1))
        C = c.to_control()
        assert C.dt == Ts
        for zi in np.exp(1j * np.array([0.01, 0.2, 1.0, 3.0])):
            assert complex(C(zi)) == pytest.approx(complex(ref(zi)), rel=1e-10)


def test_to_control_without_python_control_names_the_extra(small_run, monkeypatch):
    run = open_run(small_run.root)
    monkeypatch.setitem(sys.modules, "control", None)  # import control -> ImportError
    with pytest.raises(ImportError, match=r"flexid\[control\]"):
        run.model.to_control()
    with pytest.raises(ImportError, match=r"flexid\[control\]"):
        run.controllers["ga"].to_control()


def test_signals_are_lazy_numpy_arrays_on_the_simulate_grid(small_run):
    summary = _json(small_run.root / "simulate" / "summary.json")
    run = open_run(small_run.root)
    sig = run.signals
    assert "not loaded" in repr(sig)
    assert set(sig.names) == {"t", "torque", "hub_angle", "tip_displacement", "tip_deflection"}
    n = summary["samples"]
    for name in sig.names:
        assert isinstance(sig[name], np.ndarray) and sig[name].shape == (n,)
    np.testing.assert_allclose(sig.t, np.arange(n) * summary["sample_time"], rtol=1e-12, atol=1e-15)
    assert sig.sample_time == summary["sample_time"]
    # the elastic deflection is the total tip displacement minus the rigid rotation L·θ
    L = summary["beam"]["length"]
    np.testing.assert_allclose(sig.tip_deflection, sig.tip_displacement - L * sig.hub_angle, atol=1e-12)
    with pytest.raises(AttributeError, match="no signal"):
        sig.torq


def test_partial_run_opens_and_names_the_missing_stage(small_run, tmp_path):
    root = tmp_path / "runs" / "partial"
    root.mkdir(parents=True)
    shutil.copytree(small_run.root / "simulate", root / "simulate")
    run = open_run(root)
    status = run.status()
    assert status["simulate"].status == "current"
    assert {s: status[s].status for s in ("identify", "tune", "evaluate", "export")} == dict.fromkeys(
        ("identify", "tune", "evaluate", "export"), "missing")
    assert run.signals.torque.size == _json(root / "simulate" / "summary.json")["samples"]
    assert run.summary["samples"] == run.signals.t.size
    with pytest.raises(MissingStageError, match=r"model\.json: missing.*\n  run first: flexid identify"):
        run.model
    with pytest.raises(MissingStageError, match="run first: flexid tune"):
        run.controllers
    with pytest.raises(MissingStageError, match="run first: flexid evaluate"):
        run.report


def test_open_run_from_config_checks_config_sections(small_run, tmp_path):
    r = small_run.copy(tmp_path)
    run = open_run(r.config, r.runs_dir)
    assert {s: st.status for s, st in run.status().items()} == {
        "simulate": "current", "identify": "current", "tune": "current", "evaluate": "current", "adapt": "missing",
        "export": "missing"}
    r.config.write_text(r.config.read_text().replace("generations: 4", "generations: 5"))
    status = open_run(r.config, r.runs_dir).status()
    assert [status[s].status for s in ("simulate", "identify", "tune", "evaluate")] == ["current", "current", "stale", "stale"]
    assert "different 'tune' config section" in status["tune"].reason
    # without the config the folder is still internally consistent
    assert open_run(r.root).status()["tune"].status == "current"


def test_open_run_refuses_a_folder_that_is_not_a_run(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        open_run(tmp_path)
    with pytest.raises(FileNotFoundError, match="no such run folder"):
        open_run(tmp_path / "nope")
    # a config file name that does not exist is a missing config file, not a missing run folder
    with pytest.raises(FileNotFoundError, match=r"nope\.yaml: config file not found"):
        open_run(tmp_path / "nope.yaml")


def test_readme_example_runs(small_run, capsys):
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("## Python API"):]
    code = section[section.index("```python\n") + len("```python\n"):]
    code = code[:code.index("```")]
    assert 'open_run("runs/recommended")' in code
    exec(compile(code.replace("runs/recommended", str(small_run.root)), "README.md", "exec"), {})
    assert "'simulate': 'current'" in capsys.readouterr().out


def test_malformed_json_is_an_upstream_error_naming_file_and_key(small_run, tmp_path):
    from flexid.errors import UpstreamError

    run = small_run.copy(tmp_path)
    path = run.root / "identify" / "model.json"
    doc = _json(path)
    doc["a"][1] = 1e308  # finite, but beyond any coefficient a stable-ish ARX fit can have
    path.write_text(json.dumps(doc))
    with pytest.raises(UpstreamError, match=r"model\.json: unexpected content\n  a\[1\]"):
        open_run(run.root).model


def test_typed_documents_hold_what_the_json_files_say(constrained_run):
    """run.*_document and Model.document read the same values as json.loads of each file."""
    root = constrained_run.root
    model, result = _json(root / "identify" / "model.json"), _json(root / "tune" / "result.json")
    summary, report = _json(root / "simulate" / "summary.json"), _json(root / "evaluate" / "report.json")
    run = open_run(root)
    doc = run.model.document
    assert doc.validation.fit_percent == model["validation"]["fit_percent"] and doc.units.output == model["units"]["output"]
    assert doc.structure.integrators == model["structure"]["integrators"] and doc.stable is model["stable"]
    assert run.result_document.controller == result["controller"] == "pid2dof"
    assert run.result_document.constraint_limits == result["constraint_limits"]
    for name, c in run.controllers.items():
        assert list(c.at_bounds) == result[name]["at_bounds"] and c.b == result[name]["b"]
    assert run.summary_document.samples == summary["samples"]
    assert run.report_document.cost == report["cost"]
    for name, entry in report["controllers"].items():
        assert run.report_document.controllers[name].model.stable is entry["model"]["stable"]


def test_a_wrong_type_in_a_typed_key_is_an_upstream_error_naming_it(small_run, tmp_path):
    from flexid.errors import UpstreamError

    run = small_run.copy(tmp_path)
    path = run.root / "identify" / "model.json"
    doc = _json(path)
    doc["structure"]["integrators"] = "two"
    path.write_text(json.dumps(doc))
    with pytest.raises(UpstreamError, match=r"model\.json: unexpected content\n  structure\.integrators: must be an integer"):
        open_run(run.root, warn_stale=False).model


def test_controllers_carry_feasibility_constraints_and_kind(constrained_run, small_run):
    result = _json(constrained_run.root / "tune" / "result.json")
    ctl = open_run(constrained_run.root).controllers
    for name, c in ctl.items():
        raw = result[name]
        assert c.controller == "pid2dof" and c.b == raw["b"]
        assert c.feasible is raw["feasible"] is False
        assert c.constraints == raw["constraints"] and c.constraint_limits == result["constraint_limits"]
        assert c.notch is None
        # violated: the limits some plant's value exceeds, read here from the JSON by hand (both are upper limits)
        want = [k for k, lim in result["constraint_limits"].items() if max(raw["constraints"][k].values()) > lim]
        assert want and c.violated == want
        labels = {"overshoot_percent": "overshoot", "sensitivity_peak": "Ms"}
        assert c.infeasibility == "infeasible: " + ", ".join(labels[k] for k in want)
    for c in open_run(small_run.root).controllers.values():  # no constraints: nothing violated, no note
        assert c.controller == "pid" and c.violated == [] and c.infeasibility is None


def test_violated_reads_margins_as_lower_limits_and_the_rest_as_upper():
    """A margin fails below its limit, overshoot above it; null (not finite) fails either (values written out by hand)."""
    from flexid.api import Controller

    limits = {"gain_margin_db": 6.0, "phase_margin_deg": 45.0, "overshoot_percent": 10.0, "peak_torque": 2.0}
    values = {"gain_margin_db": {"model": 8.0, "fd": 5.9},        # 5.9 < 6 dB: violated
              "phase_margin_deg": {"model": 60.0, "fd": 45.0},    # ≥ 45°: holds (at the limit)
              "overshoot_percent": {"model": 9.0, "fd": 10.0},    # ≤ 10 %: holds (at the limit)
              "peak_torque": {"model": 1.0, "fd": None}}          # null (not finite): violated
    c = Controller(name="ga", kp=1.0, ki=0.0, kd=0.0, b=None, N=10.0, Ts=0.01, cost=1.0, raw={}, feasible=False,
                   constraints=values, constraint_limits=limits)
    assert c.violated == ["gain_margin_db", "peak_torque"]
    assert c.infeasibility == "infeasible: GM, peak torque"


def test_to_control_2dof_reproduces_evaluate_step_overshoot(constrained_run):
    """y/r = G C_r/(1 + G C_y) from python-control reproduces the evaluate stage's step overshoot.

    State-space interconnection: the degree-8 closed-loop polynomial at Ts = 1 ms with poles near
    1 loses ~1e-3 in tf form; in state space the peak agrees to ~1e-9, so 1e-6 relative.
    """
    run = open_run(constrained_run.root)
    report = run.report
    G = control.ss(run.model.to_control())
    for name, c in run.controllers.items():
        C_r, C_y = c.to_control_2dof()
        Ts, N, b = c.Ts, c.N, c.b
        z = control.tf([1, 0], [1], Ts)
        ref_r = c.kp * b + c.ki * Ts / (z - 1)  # docs/contract.md §4: no derivative on r
        ref_y = c.kp + c.ki * Ts / (z - 1) + c.kd * N / (1 + N * Ts / (z - 1))
        for zi in np.exp(1j * np.array([0.01, 0.2, 1.0, 3.0])):
            assert complex(C_r(zi)) == pytest.approx(complex(ref_r(zi)), rel=1e-10)
            assert complex(C_y(zi)) == pytest.approx(complex(ref_y(zi)), rel=1e-10)
        T = control.ss(C_r) * control.feedback(G, control.ss(C_y))
        t = np.arange(report["samples"]) * Ts
        y = control.forced_response(T, t, np.full_like(t, report["reference"])).outputs
        want = report["controllers"][name]["model"]["overshoot_percent"]
        assert want > 1.0  # a real overshoot to compare (final value 1: integral action)
        assert (y.max() / report["reference"] - 1) * 100 == pytest.approx(want, rel=1e-6)
        # the unity-feedback loop of C_y alone (what the old README built) is a different loop
        y1 = control.forced_response(control.feedback(G * control.ss(C_y), 1), t, np.ones_like(t)).outputs
        assert abs((y1.max() - 1) * 100 - want) > 1.0


def test_to_control_2dof_puts_the_notch_on_the_measurement_only():
    """With a notch, C_y = C·F and C_r has no F: checked against the controller's state space (flexid.control.pid)."""
    from flexid.api import Controller
    from flexid.control.pid import Notch, PIDStructure

    Ts, N = 1e-3, 10.0
    notch = {"frequency_hz": 13.0, "zeta_zero": 0.05, "zeta_pole": 0.5}
    c = Controller(name="x", kp=2.0, ki=1.5, kd=0.3, b=0.6, N=N, Ts=Ts, cost=1.0, raw={}, notch=notch, controller="pid2dof")
    C_r, C_y = c.to_control_2dof()
    M = PIDStructure.named("pid2dof", N, Ts, Notch(13.0, 0.05, 0.5, Ts)).state_space([[2.0, 1.5, 0.3, 0.6]])
    A, B, C, D = M.A[0], M.B[0], M.C[0], M.D[0]
    for zi in np.exp(1j * np.array([0.01, 2 * np.pi * 13.0 * Ts, 1.0, 3.0])):
        H = C @ np.linalg.solve(zi * np.eye(A.shape[0]) - A, B) + D  # u = H[0] r + H[1] y
        # the notch's tf coefficients near z = 1 round at ~1e-9 relative: 1e-7
        assert complex(C_r(zi)) == pytest.approx(H[0], rel=1e-7)
        assert complex(C_y(zi)) == pytest.approx(-H[1], rel=1e-7)


def test_open_run_of_a_config_whose_run_is_not_there_raises_like_a_missing_run(small_run, tmp_path):
    empty = tmp_path / "elsewhere"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="no such run folder") as from_config:
        open_run(small_run.config, empty)
    assert str(empty / "small") in str(from_config.value)
    with pytest.raises(FileNotFoundError, match="no such run folder"):
        open_run(empty / "small")


def test_stale_artifacts_are_read_with_a_warning_or_refused_when_strict(small_run, tmp_path):
    import warnings

    from flexid.api import StaleArtifactWarning
    from flexid.errors import UpstreamError

    run = small_run.copy(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a current run reads without a warning
        assert open_run(run.root).model.order in (2, 4)
    path = run.root / "identify" / "model.json"
    path.write_text(path.read_text() + "\n")  # same content, another hash: identify is stale
    with pytest.warns(StaleArtifactWarning, match=r"identify is stale .*model\.json changed") as said:
        open_run(run.root).model
    with pytest.warns(StaleArtifactWarning, match="tune is stale") as said_too:  # downstream of a stale stage
        open_run(run.config, run.runs_dir).controllers
    # each warning names the line that read the artifact (here), not flexid's or functools' own
    assert [w.filename for w in [*said, *said_too]] == [__file__] * (len(said) + len(said_too))
    with pytest.raises(UpstreamError, match="identify is stale"):
        open_run(run.root, strict=True).model
    assert open_run(run.root, strict=True).summary["samples"] > 0  # simulate is still current


def test_a_recording_runs_summary_is_ingests(tmp_path):
    """On a recording's run (ingest, no simulate/) run.summary is ingest/summary.json, as run.signals is
    ingest's: it raised MissingStageError naming simulate/summary.json and 'flexid simulate'."""
    from ingest_fixtures import write_example_recording

    from flexid.documents import Recording
    from tests.small_config import flexid_cli

    write_example_recording(tmp_path)
    (tmp_path / "rec.yaml").write_text(
        "name: rec\ningest:\n  estimation:\n    path: recordings/rig-prbs.csv\n    time: time\n"
        "    channels: {torque: {column: torque, unit: N m}, tip: {column: tip, unit: m}}\n"
        "identify: {input: torque, output: tip}\n")
    proc = flexid_cli("ingest", "rec.yaml", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for run in (open_run(tmp_path / "runs" / "rec"), open_run(tmp_path / "rec.yaml", runs_dir=tmp_path / "runs")):
        assert run.summary == _json(tmp_path / "runs" / "rec" / "ingest" / "summary.json")
        assert isinstance(run.summary_document, Recording)
        assert run.summary_document.samples == run.signals.t.size


def test_a_removed_artifact_says_it_was_removed_not_that_its_stage_never_ran(small_run, tmp_path):
    root = tmp_path / "runs" / "removed"
    root.mkdir(parents=True)
    for stage in ("simulate", "identify"):
        shutil.copytree(small_run.root / stage, root / stage)
    (root / "identify" / "model.json").unlink()  # identify/manifest.json stays: identify ran
    run = open_run(root, warn_stale=False)
    with pytest.raises(MissingStageError, match=r"model\.json: missing \(removed since identify ran\)"):
        run.model
    with pytest.raises(MissingStageError, match=r"result\.json: missing \(tune has not run\)"):
        run.controllers
