"""Every stage writes the document it built (``flexid.documents.built``, evaluate's ``Report``) and nothing else:
the file, read back as its readers read it (``read_document``), is that document, key for key, with no key lost
and none added (a default the stage did not set is not written)."""

from __future__ import annotations

import numpy as np
import pytest
from ingest_fixtures import write_text
from typer.testing import CliRunner

from flexid.cli import app
from flexid.documents import DOCUMENTS
from flexid.store import catalog
from flexid.store.commit import StageOutput
from flexid.store.documents import read_document
from flexid.store.encoding import json_safe
from tests.test_adapt_stage import ADAPT_CONFIG

#: a recording (1 ms, 2 s): a random torque (N m) through a lightly damped 2nd-order filter to a tip (m)
RECORDING_CONFIG = """name: rec
ingest:
  estimation:
    path: rec.csv
    time: t
    channels:
      torque: {column: torque, unit: N m}
      tip: {column: tip, unit: m}
identify:
  input: torque
  output: tip
  orders: [2]
"""


@pytest.fixture
def written(monkeypatch) -> dict:
    """(stage, key) -> the document each stage handed to ``StageOutput.write_document`` in this test."""
    docs, write = {}, StageOutput.write_document

    def recording(out, key, doc):
        docs[out.stage, key] = doc
        write(out, key, doc)

    monkeypatch.setattr(StageOutput, "write_document", recording)
    return docs


def _check(root, written: dict) -> None:
    for (stage, key), doc in written.items():
        raw, model = read_document(root / stage / catalog.STAGES[stage].files[key], stage, key, None)
        built = json_safe(doc.model_dump(exclude_unset=True))  # the keys the stage set (non-finite: null)
        assert raw == built, (stage, key)
        assert json_safe(model.model_dump(exclude_unset=True)) == built, (stage, key)  # read: the same keys, values
        assert json_safe(model.model_dump()) == json_safe(doc.model_dump()), (stage, key)  # defaults included


def test_each_stage_s_written_document_reads_back_as_built(tmp_path, written):
    (tmp_path / "a.yaml").write_text(ADAPT_CONFIG + "  update: schedule\n")
    result = CliRunner().invoke(app, ["run", str(tmp_path / "a.yaml"), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert result.exit_code == 0, result.output
    assert set(written) == set(DOCUMENTS) - {("ingest", "summary")}
    _check(tmp_path / "runs" / "small_adapt", written)

    rng = np.random.default_rng(4)
    t = np.arange(2000) * 1e-3
    u = np.repeat(rng.choice([-0.1, 0.1], 500), 4)
    y = np.zeros_like(u)
    for k in range(2, u.size):  # a 20 Hz mode, ζ 0.05, at 1 kHz
        y[k] = 1.97 * y[k - 1] - 0.9938 * y[k - 2] + 1e-4 * u[k - 1]
    write_text(tmp_path / "rec.csv", t, u, y)
    (tmp_path / "rec.yaml").write_text(RECORDING_CONFIG)
    written.clear()
    result = CliRunner().invoke(app, ["ingest", str(tmp_path / "rec.yaml"), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert result.exit_code == 0, result.output
    assert set(written) == {("ingest", "summary")}
    _check(tmp_path / "runs" / "rec", written)
