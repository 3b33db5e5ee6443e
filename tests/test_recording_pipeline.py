"""``flexid run`` on a recording's config: ingest in simulate's place, and the recording read once.

The CLI reads a config's recordings before it takes the run folder's lock (a bad one leaves the runs
folder as it was) and leaves them in the command's :class:`~flexid.stages.Session`; the pipeline's
context must hand that same Session to ingest, or the recording is read a second time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import flexid.stages.ingest as ingest_stage
from flexid.settings import load_config
from flexid.stages import StageContext, pipeline, run_stage
from flexid.store import catalog
from flexid.store.folder import RunFolder

CONFIG = """name: rec
ingest:
  estimation:
    path: rec.csv
    time: t
    channels:
      u: {column: u}
      out: {column: "y"}
identify:
  input: u
  output: out
  orders: [2]
"""


def _recording(tmp: Path) -> StageContext:
    """A recorded 2nd-order response to a random ±1 input (800 samples at 10 ms) and its run's context."""
    rng = np.random.default_rng(5)
    u = np.repeat(rng.choice([-1.0, 1.0], size=201), 4)[:800]
    y = np.convolve(u, [0.0, 0.5, 0.3, 0.1])[:800] + 1e-3 * rng.standard_normal(800)
    rows = [f"{k * 0.01!r},{a!r},{b!r}" for k, (a, b) in enumerate(zip(u.tolist(), y.tolist()))]
    (tmp / "rec.csv").write_text("\n".join(["t,u,y", *rows]) + "\n")
    (tmp / "rec.yaml").write_text(CONFIG)
    config, text = load_config(tmp / "rec.yaml")
    return StageContext(config=config, config_text=text, run=RunFolder(tmp / "runs", "rec", tmp / "rec.yaml"), quiet=True)


def test_a_recordings_run_starts_with_ingest_and_never_simulates(tmp_path):
    ctx = _recording(tmp_path)
    assert catalog.pipeline(ctx.config) == ("ingest", "identify", "tune", "evaluate")


class _AfterIngest(Exception):
    """Raised by the stage after ingest: the test needs ingest only."""


def test_the_pipeline_hands_ingest_the_recording_read_before_the_lock(tmp_path, monkeypatch):
    ctx = _recording(tmp_path)
    ctx.session.prepared["ingest"] = ingest_stage.prepare(ctx)  # as the CLI does before it takes the lock
    reads = []
    monkeypatch.setattr(ingest_stage, "prepare", lambda c: reads.append(c) or pytest.fail("read a second time"))

    def only_ingest(ctx, stage):
        if stage != "ingest":
            raise _AfterIngest(stage)
        run_stage(ctx, stage)

    monkeypatch.setattr(pipeline, "run_stage", only_ingest)
    with pytest.raises(_AfterIngest, match="identify"):
        pipeline.run(ctx)
    assert reads == [] and ctx.session.prepared == {}  # used, then let go (not held through the run)
    assert ctx.run.staleness("ingest", ctx.config) is None  # committed from the prepared recording
