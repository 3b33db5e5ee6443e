"""Atomic writes, manifests and staleness (docs/contract.md §3)."""

import hashlib
import json
import os
from pathlib import Path

import pytest

from flexid.documents import built
from flexid.errors import UpstreamError
from flexid.settings import validate_config
from flexid.store.commit import stage_output
from flexid.store.encoding import atomic_write_bytes, sha256_file, to_json_bytes
from flexid.store.folder import RunFolder


def _run(tmp_path) -> RunFolder:
    return RunFolder(tmp_path / "runs", "demo", Path("configs/demo.yaml"), default_runs_dir=False)


def _listing(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


def test_atomic_write_replaces_whole_file(tmp_path):
    target = tmp_path / "a" / "x.json"
    atomic_write_bytes(target, b"old")
    atomic_write_bytes(target, b"new contents")
    assert target.read_bytes() == b"new contents"
    assert _listing(tmp_path) == ["a/x.json"]  # no temporary left behind


def test_interrupted_stage_leaves_previous_artifacts_and_no_partial_file(tmp_path):
    run, config = _run(tmp_path), validate_config({})
    with stage_output(run, "simulate", config, []) as out:
        out.write_json("summary", {"samples": 1})
        with open(out.artifact("signals"), "wb") as f:
            f.write(b"first version")
    before = {p: (run.stage_dir("simulate") / p).read_bytes() for p in _listing(run.stage_dir("simulate"))}

    class Boom(Exception):
        pass

    with pytest.raises(Boom):
        with stage_output(run, "simulate", config, []) as out:
            out.write_json("summary", {"samples": 2})
            with open(out.artifact("signals"), "wb") as f:
                f.write(b"half")  # interrupted mid-write
                raise Boom
    after = {p: (run.stage_dir("simulate") / p).read_bytes() for p in _listing(run.stage_dir("simulate"))}
    assert after == before  # previous artifacts intact, no temporary file anywhere


def test_manifest_records_parameters_inputs_outputs(tmp_path):
    run, config = _run(tmp_path), validate_config({"seed": 7})
    with stage_output(run, "simulate", config, []) as out:
        out.write_json("summary", {"samples": 1})
        with open(out.artifact("signals"), "wb") as f:
            f.write(b"sig")
    manifest = json.loads(run.manifest_path("simulate").read_text())
    assert manifest["stage"] == "simulate" and manifest["seed"] == 7
    assert manifest["config"]["simulate"]["sections"] == config.simulate.sections
    assert set(manifest["outputs"]) == {"simulate/summary.json", "simulate/signals.mcap"}
    assert manifest["outputs"]["simulate/signals.mcap"] == sha256_file(run.path("simulate", "signals"))
    assert manifest["wall_time_s"] >= 0
    assert list(manifest) == sorted(manifest)  # sorted keys
    assert run.staleness("simulate", config) is None

    # downstream stage records its inputs' hashes
    inputs = [run.path("simulate", "signals")]
    with stage_output(run, "identify", config, inputs) as out:
        out.write_json("model", {"order": 2})
        with open(out.artifact("fit"), "wb") as f:
            f.write(b"fit")
    m2 = json.loads(run.manifest_path("identify").read_text())
    assert m2["inputs"] == {"simulate/signals.mcap": sha256_file(inputs[0])}
    assert "seed" not in m2["config"]  # identify draws no random numbers
    assert run.staleness("identify", config) is None


def _two_stages(tmp_path):
    run, config = _run(tmp_path), validate_config({})
    with stage_output(run, "simulate", config, []) as out:
        out.write_json("summary", {})
        with open(out.artifact("signals"), "wb") as f:
            f.write(b"sig")
    with stage_output(run, "identify", config, [run.path("simulate", "signals")]) as out:
        out.write_json("model", {})
        with open(out.artifact("fit"), "wb") as f:
            f.write(b"fit")
    return run, config


def test_changed_section_makes_stage_stale(tmp_path):
    run, config = _two_stages(tmp_path)
    changed = validate_config({"identify": {"orders": [2, 4]}})
    assert "different 'identify' config section" in run.staleness("identify", changed)
    assert run.staleness("simulate", changed) is None
    reseeded = validate_config({"seed": 99})
    assert run.staleness("simulate", reseeded) is not None  # simulate draws noise from the seed
    assert run.staleness("identify", reseeded) is not None  # its upstream is stale


def test_modified_input_makes_downstream_stale_and_names_first_command(tmp_path):
    run, config = _two_stages(tmp_path)
    os.utime(run.path("simulate", "signals"), ns=(1, 1))
    run.path("simulate", "signals").write_bytes(b"tampered")
    assert "changed" in run.staleness("identify", config)
    with pytest.raises(UpstreamError) as info:
        run.require_current("identify", config)
    assert "run first: flexid simulate configs/demo.yaml" in str(info.value)  # the most upstream stale stage


def test_an_edited_upstream_figure_does_not_change_which_command_is_named_first(tmp_path):
    """An upstream stage's figures do not make a downstream stage stale; nor do they make the hint name that
    upstream stage: identify is stale by its own section, so the command to run first is flexid identify."""
    run, config = _run(tmp_path), validate_config({})
    with stage_output(run, "simulate", config, []) as out:
        out.write_json("summary", {})
        out.artifact("signals").write_bytes(b"sig")
        out.plot("torque.png").write_bytes(b"png")
    with stage_output(run, "identify", config, [run.path("simulate", "signals")]) as out:
        out.write_json("model", {})
        out.artifact("fit").write_bytes(b"fit")
    (run.stage_dir("simulate") / "plots" / "torque.png").write_bytes(b"edited by hand")
    changed = validate_config({"identify": {"orders": [2, 4]}})
    with pytest.raises(UpstreamError) as info:
        run.require_current("identify", changed)
    assert "different 'identify' config section" in str(info.value)
    assert "run first: flexid identify configs/demo.yaml" in str(info.value)


def test_missing_stage_names_its_command(tmp_path):
    run, config = _run(tmp_path), validate_config({})
    with pytest.raises(UpstreamError, match="flexid simulate configs/demo.yaml --runs-dir"):
        run.require_current("simulate", config)


def test_json_writes_non_finite_numbers_as_null():
    import numpy as np

    data = json.loads(to_json_bytes({"a": float("inf"), "b": np.float64("nan"), "c": [np.int64(3), 1.5, -np.inf]}))
    assert data == {"a": None, "b": None, "c": [3, 1.5, None]}
    # a complex number's parts too (a pole of a diverging loop): Python's json would write Infinity, which no
    # JSON parser but Python's reads
    text = to_json_bytes({"p": complex(np.inf, 1.0), "q": np.complex128(complex(0.5, np.nan))}).decode()
    assert "Infinity" not in text and "NaN" not in text
    assert json.loads(text) == {"p": {"re": None, "im": 1.0}, "q": {"re": 0.5, "im": None}}


def test_leftover_temporaries_are_swept_and_stale_plots_pruned(tmp_path):
    run, config = _run(tmp_path), validate_config({})
    with stage_output(run, "simulate", config, []) as out:
        out.write_json("summary", {})
        with open(out.artifact("signals"), "wb") as f:
            f.write(b"sig")
        for name in ("a.png", "b.png"):
            out.temp_path(run.stage_dir("simulate") / "plots" / name).write_bytes(b"png")
    # a SIGKILLed run leaves a temporary behind; recovery (every command, under the lock) removes it
    (run.stage_dir("simulate") / ".signals.tmp-dead.mcap").write_bytes(b"half")
    (run.root / ".simulate.tmp-dead").mkdir()
    run.recover()
    assert not (run.root / ".simulate.tmp-dead").exists()
    with stage_output(run, "simulate", config, []) as out:
        out.write_json("summary", {})
        with open(out.artifact("signals"), "wb") as f:
            f.write(b"sig")
        out.temp_path(run.stage_dir("simulate") / "plots" / "a.png").write_bytes(b"png")
    assert _listing(run.stage_dir("simulate")) == ["manifest.json", "plots/a.png", "signals.mcap", "summary.json"]


def test_malformed_upstream_json_is_an_upstream_error(tmp_path):
    from flexid.stages import StageContext

    run, config = _run(tmp_path), validate_config({})
    ctx = StageContext(config=config, config_text="", run=run, quiet=True)
    path = run.path("identify", "model")
    path.parent.mkdir(parents=True)
    path.write_text("[1, 2]")
    with pytest.raises(UpstreamError, match="expected a JSON object.*\n.*flexid identify"):
        ctx.read_document("identify", "model")
    path.write_text('{"sample_time": "fast"}')
    with pytest.raises(UpstreamError, match="model.json: unexpected content\n(.*\n)*  sample_time: must be a number, got 'fast'"):
        ctx.read_document("identify", "model")
    # the stage gets the validated model, so a missing key is named before any field is used
    path.write_text('{"sample_time": 0.001}')
    with pytest.raises(UpstreamError, match=r"model.json: unexpected content\n(.*\n)*  a: required key is missing"):
        ctx.read_document("identify", "model")


def test_a_recordings_summary_is_read_as_its_document_and_a_bad_one_names_file_and_key(tmp_path):
    """identify and evaluate read ingest/summary.json as a Recording: the units identify uses are a mapping
    of strings, the sample time positive (a list of units was a TypeError deep in identify: exit 1)."""
    from flexid.documents import Recording
    from flexid.stages import StageContext

    run, config = _run(tmp_path), validate_config({})
    ctx = StageContext(config=config, config_text="", run=run, quiet=True)
    path = run.path("ingest", "summary")
    path.parent.mkdir(parents=True)
    path.write_text('{"source": "recording", "sample_time": 0.001, "samples": 10, "units": {"t": "s", "tau": "N m"}}')
    doc = ctx.read_document("ingest", "summary")
    assert isinstance(doc, Recording) and doc.units["tau"] == "N m" and doc.natural_frequencies_hz == []
    path.write_text('{"sample_time": 0.001, "samples": 10, "units": ["N m"]}')
    with pytest.raises(UpstreamError, match=r"ingest/summary.json: unexpected content\n  units: must be an object, got \['N m'\]"
                                            r"\n.*flexid ingest"):
        ctx.read_document("ingest", "summary")
    path.write_text('{"sample_time": -0.001, "samples": 10}')
    with pytest.raises(UpstreamError, match=r"sample_time: must be > 0, got -0.001"):
        ctx.read_document("ingest", "summary")


def test_inputs_given_with_their_hashes_are_recorded_as_given(tmp_path):
    """A stage that hashed its inputs while reading them passes path -> sha256; the manifest holds those."""
    run, config = _run(tmp_path), validate_config({})
    recording = tmp_path / "rec.csv"
    recording.write_bytes(b"t,u\n0,1\n")
    given = hashlib.sha256(b"t,u\n0,1\n").hexdigest()
    with stage_output(run, "ingest", config, {recording: given}) as out:
        out.write_json("summary", {})
    assert json.loads(run.manifest_path("ingest").read_text())["inputs"] == {str(recording): given}


def test_a_sealed_file_is_committed_with_the_hash_of_its_final_bytes(tmp_path):
    """seal() syncs and hashes a finished file before the commit; a file written again after it (another size)
    is committed with the hash of what it holds then (hashlib on the bytes, not flexid's hash)."""
    run, config = _run(tmp_path), validate_config({})
    with stage_output(run, "simulate", config, []) as out:
        out.write_json("summary", {})
        signals = out.artifact("signals")
        signals.write_bytes(b"first")
        out.seal(signals)
    manifest = json.loads(run.manifest_path("simulate").read_text())
    assert manifest["outputs"]["simulate/signals.mcap"] == hashlib.sha256(b"first").hexdigest()
    with stage_output(run, "simulate", config, []) as out:
        out.write_json("summary", {})
        signals = out.artifact("signals")
        signals.write_bytes(b"first")
        out.seal(signals)
        signals.write_bytes(b"second, longer")
    manifest = json.loads(run.manifest_path("simulate").read_text())
    assert manifest["outputs"]["simulate/signals.mcap"] == hashlib.sha256(b"second, longer").hexdigest()


def test_a_document_its_readers_would_refuse_is_never_written(tmp_path):
    """A stage writes the document it built (flexid.documents.built): fields its readers would refuse (a model.json
    without its coefficients, a flexid defect) raise naming the keys before anything is written; write_document
    refuses a dict or another artifact's document, naming the stage, the key and the type it got; the stage
    commits nothing. An artifact without a document is refused by name."""
    run, config = _run(tmp_path), validate_config({})
    with pytest.raises(RuntimeError, match=r"identify would write a model document its readers refuse: \d+ validation errors[\s\S]*\na\n  Field required"):
        with stage_output(run, "identify", config, []) as out:
            out.write_document("model", built("identify", "model", {"order": 2, "sample_time": 0.01, "b": [0.1, 0.2]}))
    beam = {"length": 0.9, "flexural_rigidity": 3.7, "mass_per_length": 0.16, "hub_inertia": 5.9e-4, "payload_mass": 0.0}
    summary = built("simulate", "summary", {"natural_frequencies_hz": [13.2], "sample_time": 2e-5, "samples": 10,
                                            "lambda_squared": 1.0, "rigid_body_inertia": 0.04, "sections": 20, "beam": beam})
    for wrong in ({"order": 2, "sample_time": 0.01, "b": [0.1, 0.2]}, summary):
        with pytest.raises(TypeError, match=f"identify model: write_document takes a Model document .*, got {type(wrong).__name__}$"):
            with stage_output(run, "identify", config, []) as out:
                out.write_document("model", wrong)
    assert not (tmp_path / "runs").exists() or _listing(tmp_path / "runs") == []
    for write in (lambda out: out.write_document("controller", summary), lambda out: built("export", "controller", {})):
        with pytest.raises(ValueError, match="export controller: no document describes it"):
            with stage_output(run, "export", config, []) as out:
                write(out)
    assert not (tmp_path / "runs").exists() or _listing(tmp_path / "runs") == []
