"""Shared test set-up: headless matplotlib, no colour codes in CLI output; one small finished run."""

import os

import pytest

from flexid.threads import single_threaded_blas

single_threaded_blas()  # as the CLI does, so in-process results match its subprocesses bit for bit
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("NO_COLOR", "1")
os.environ.setdefault("TERM", "dumb")


def _finished_run(tmp_path_factory, folder: str, config_name: str, seed: int, rest: str):
    """``flexid run`` of the shared small simulate/identify sections plus ``rest``, in a fresh folder."""
    from tests.small_config import SmallRun, flexid_cli, small_config

    tmp = tmp_path_factory.mktemp(folder)
    config = tmp / config_name
    config.write_text(small_config("small", seed, rest))
    proc = flexid_cli("run", config_name, "--runs-dir", "runs", "--quiet", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    return SmallRun(tmp, config, tmp / "runs")


@pytest.fixture(scope="session")
def small_run(tmp_path_factory):
    """One ``flexid run`` of the shared small config (a few seconds); read-only: ``.copy(dest)`` it to change it."""
    from tests.small_config import SMALL_REST

    return _finished_run(tmp_path_factory, "small_run", "small.yaml", 5, SMALL_REST)


@pytest.fixture(scope="session")
def constrained_run(tmp_path_factory):
    """A small constrained ``pid2dof`` run (GA and PSO infeasible); read-only: ``.copy(dest)`` it to change it."""
    from tests.small_config import CONSTRAINED_REST

    return _finished_run(tmp_path_factory, "constrained_run", "con.yaml", 3, CONSTRAINED_REST)
