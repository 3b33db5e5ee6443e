"""Shared test set-up: headless matplotlib, no colour codes in CLI output; one small finished run."""

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("NO_COLOR", "1")
os.environ.setdefault("TERM", "dumb")


@pytest.fixture(scope="session")
def small_run(tmp_path_factory):
    """One ``flexid run`` of the shared small config (a few seconds); read-only: ``.copy(dest)`` it to change it."""
    from tests.small_config import SMALL_REST, SmallRun, flexid_cli, small_config

    tmp = tmp_path_factory.mktemp("small_run")
    config = tmp / "small.yaml"
    config.write_text(small_config("small", 5, SMALL_REST))
    proc = flexid_cli("run", "small.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    return SmallRun(tmp, config, tmp / "runs")


@pytest.fixture(scope="session")
def constrained_run(tmp_path_factory):
    """A small constrained ``pid2dof`` run (GA and PSO infeasible); read-only: ``.copy(dest)`` it to change it."""
    from tests.small_config import CONSTRAINED_REST, SmallRun, flexid_cli, small_config

    tmp = tmp_path_factory.mktemp("constrained_run")
    config = tmp / "con.yaml"
    config.write_text(small_config("small", 3, CONSTRAINED_REST))
    proc = flexid_cli("run", "con.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    return SmallRun(tmp, config, tmp / "runs")
