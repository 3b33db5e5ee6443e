"""The configs of flexid 0.1 keep their numbers (architecture issue: new keys default to the paper path).

``tests/data/v0_1/{paper,recommended}.yaml`` are the shipped configs of 0.1.0 (commit 7fb74b4)
and ``expected.json`` their headline numbers from ``make reproduce`` at that commit, extracted
by ``tests/regression_numbers.py``. This is a regression pin, not a correctness reference (the
correctness of each number is tested against independent references elsewhere): it fails when
a refactoring or a new key changes what an 0.1 config computes. Tolerance 1e-9 relative: the
refactorings keep the arithmetic; a reordering of floating-point sums may move the last bits
(~1e-15), and the unstable FD loops of the paper config amplify them by at most ~1e3.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from regression_numbers import headline
from typer.testing import CliRunner

from flexid.cli import app

DATA = Path(__file__).parent / "data" / "v0_1"
EXPECTED = json.loads((DATA / "expected.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "recommended"])
def test_v01_config_keeps_its_numbers(name, tmp_path):
    config = tmp_path / f"{name}.yaml"
    shutil.copy(DATA / f"{name}.yaml", config)
    result = CliRunner().invoke(app, ["run", str(config), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert result.exit_code == 0, result.output
    got = headline(tmp_path / "runs" / name)
    expected = EXPECTED[name]
    assert set(got) == set(expected)
    bad = []
    for key, want in expected.items():
        have = got[key]
        if isinstance(want, bool) or want is None or have is None:
            ok = have == want
        else:
            ok = math.isclose(have, want, rel_tol=1e-9, abs_tol=1e-300)
        if not ok:
            bad.append(f"{key}: {have!r} != {want!r}")
    assert not bad, "\n".join(bad)
