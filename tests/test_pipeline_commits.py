"""``flexid run`` commits each stage when the next one opens its output, so the figures of one
stage are drawn while the next reads and computes. What must hold: the same files as the stage
commands one by one, and a failure in a stage still leaves the stage before it committed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flexid.plots.worker import PlotWorker, fork_available
from flexid.settings import load_config
from flexid.stages import StageContext, pipeline
from flexid.store.folder import RunFolder
from tests.small_config import SMALL_REST, flexid_cli, small_config

pytestmark = pytest.mark.skipif(not fork_available(), reason="commits are deferred only with plot processes")

STAGES = ("simulate", "identify", "tune", "evaluate")


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "manifest.json" and not p.name.startswith(".")}


#: the small run with a validation experiment (simulate writes validation.mcap, identify reads it)
EXPERIMENT = small_config("small", 1, SMALL_REST).replace(
    "  damping_ratio: 0.02\n",
    "  damping_ratio: 0.02\n  validation:\n    torque: {kind: bang_bang, amplitude: 0.3, start: 0.1, width: 0.275}\n"
    "    duration: 1.0\n",
).replace("  orders: [2, 4]\n", "  orders: [2, 4]\n  validation: experiment\n")


@pytest.mark.parametrize("text", [small_config("small", 1, SMALL_REST), EXPERIMENT], ids=["split", "experiment"])
def test_run_writes_what_the_stage_commands_write(tmp_path, text):
    (tmp_path / "small.yaml").write_text(text)
    r = flexid_cli("run", "small.yaml", "--runs-dir", "a", "-q", cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    for stage in STAGES:
        r = flexid_cli(stage, "small.yaml", "--runs-dir", "b", "-q", cwd=tmp_path, timeout=300)
        assert r.returncode == 0, r.stderr
    a, b = tmp_path / "a" / "small", tmp_path / "b" / "small"
    assert _files(a) == _files(b) and len(_files(a)) > 20  # data files and figures, byte for byte
    for stage in STAGES:
        ma, mb = (json.loads((root / stage / "manifest.json").read_text()) for root in (a, b))
        assert ma["outputs"] == mb["outputs"] and ma["inputs"] == mb["inputs"], stage
    assert not [p for p in a.iterdir() if ".tmp-" in p.name]  # no temporary folder left
    assert "every stage is up to date" in flexid_cli("run", "small.yaml", "--runs-dir", "a", cwd=tmp_path).stdout


def _context(tmp_path: Path, worker) -> StageContext:
    cfg = tmp_path / "small.yaml"
    cfg.write_text(small_config("small", 1, SMALL_REST))
    config, text = load_config(cfg)
    return StageContext(config=config, config_text=text, run=RunFolder(tmp_path / "runs", "small", cfg), quiet=True,
                        plot_worker=worker)


@pytest.mark.parametrize("failure", [KeyboardInterrupt, RuntimeError])
def test_a_stage_that_fails_before_writing_leaves_the_one_before_committed(tmp_path, monkeypatch, failure):
    import flexid.stages.tune as tune_stage

    def fail(ctx):
        # identify is not committed yet (its figures may still be drawn); tune reads its model from
        # the temporary folder, then fails before opening its own output
        assert "identify" in ctx.session.pending and ctx.read_document("identify", "model").order in (2, 4)
        # read from the temporary folder, but named by the final path (which is where it will be)
        src = ctx.source("identify", "fit")
        assert ".identify.tmp-" in str(src.path) and ".tmp-" not in str(src.fail("probe"))
        raise failure("tune failed")

    monkeypatch.setattr(tune_stage, "run", fail)
    worker = PlotWorker().start()
    try:
        ctx = _context(tmp_path, worker)
        with pytest.raises(failure):
            pipeline.run(ctx)
    finally:
        worker.abort()
    root = tmp_path / "runs" / "small"
    assert ctx.run.staleness("identify", ctx.config) is None  # committed, figures and all
    assert {p.name for p in (root / "identify" / "plots").iterdir()} >= {"output_fit.png", "poles.png"}
    assert not (root / "tune").exists()
    assert not [p for p in root.iterdir() if ".tmp-" in p.name]


def test_a_figure_that_fails_discards_its_stage_when_the_next_one_opens(tmp_path, monkeypatch):
    from flexid.plots.worker import PlotCalls, PlotError

    real = StageContext.plots

    def plots(self, module):  # identify's figures from tests/broken_figures.py: its pole map fails
        return PlotCalls("tests.broken_figures", self.plot_worker) if module == "identify" else real(self, module)

    monkeypatch.setattr(StageContext, "plots", plots)
    worker = PlotWorker().start()
    try:
        ctx = _context(tmp_path, worker)
        with pytest.raises(PlotError, match="a broken figure"):
            pipeline.run(ctx)
    finally:
        worker.abort()
    root = tmp_path / "runs" / "small"
    assert ctx.run.staleness("simulate", ctx.config) is None
    assert not (root / "identify").exists() and not (root / "tune").exists()
    assert not [p for p in root.iterdir() if ".tmp-" in p.name]


@pytest.mark.skipif(not fork_available(), reason="commits are deferred only with plot processes (fork)")
def test_the_stage_folder_arrow_is_printed_once_the_stage_is_committed(small_run, tmp_path):
    """``flexid run`` commits a stage when the next one opens its output: its "-> <folder>" line comes then."""
    run = small_run.copy(tmp_path)
    proc = flexid_cli("run", run.config.name, "--runs-dir", run.runs_dir.name, "--force", cwd=run.cwd)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()

    def where(predicate) -> list[int]:
        return [i for i, line in enumerate(lines) if predicate(line)]

    for stage, after in (("simulate", "identify"), ("identify", "tune"), ("evaluate", None)):
        arrow = where(lambda line: line.startswith(f"{stage}: ") and line.endswith(f"-> {run.runs_dir.name}/small/{stage}"))
        assert len(arrow) == 1, (stage, lines)
        if after is not None:
            nxt = where(lambda line: line.startswith(f"{after}: running"))
            assert nxt and arrow[0] > nxt[0], (stage, lines)  # still in its temporary folder before that
