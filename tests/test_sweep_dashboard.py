"""``flexid sweep`` on a terminal prints the address of dask's dashboard only when the dashboard
works: its pages need bokeh (the ``dashboard`` extra), which ``make install`` does not install."""

from __future__ import annotations

import importlib.util
import os
import pty
import select
import subprocess
import sys
from pathlib import Path

from tests.small_config import GA_PSO_REST, small_config


def _sweep_on_a_terminal(tmp_path: Path, *cluster: str) -> tuple[int, str]:
    """Exit code and what ``flexid sweep`` wrote to its terminal (a pseudo-terminal; a one-point sweep) on ``cluster``
    (its options; default: a local cluster of one worker)."""
    (tmp_path / "tiny.yaml").write_text(small_config("tiny", 5, GA_PSO_REST))
    (tmp_path / "one.yaml").write_text("name: one\nbase: tiny.yaml\ngrid:\n  seed: [1]\n")
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "flexid", "sweep", "one.yaml", *(cluster or ("--workers", "1")), "--runs-dir", "out"],
                            cwd=tmp_path, stdout=slave, stderr=slave,
                            env=dict(os.environ, MPLBACKEND="Agg"))
    os.close(slave)
    seen = b""
    while True:  # read as it comes: a full terminal buffer would block the command
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the command has closed its end
                chunk = b""
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
    os.close(master)
    return proc.wait(timeout=300), seen.decode(errors="replace")


def test_a_sweep_on_a_terminal_prints_the_dashboard_address_only_when_bokeh_serves_it(tmp_path):
    code, err = _sweep_on_a_terminal(tmp_path)
    assert code == 0, err
    assert "sweep one: on 1 worker" in err  # the terminal did get the sweep's lines
    assert ("dask dashboard http" in err) == (importlib.util.find_spec("bokeh") is not None), err


def test_a_sweep_on_a_remote_scheduler_prints_its_dashboard_address_only_when_bokeh_serves_it_there(tmp_path):
    """With --scheduler the address was printed whatever the scheduler had: without bokeh its page only says "Dask needs
    bokeh>=3.1.0". The sweep asks the scheduler (here one of this environment, its dashboard on)."""
    import logging

    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, silence_logs=logging.ERROR,
                      dashboard_address="127.0.0.1:0") as cluster:
        code, err = _sweep_on_a_terminal(tmp_path, "--scheduler", cluster.scheduler_address)
    assert code == 0, err
    assert "sweep one: on 1 worker" in err
    assert ("dask dashboard http" in err) == (importlib.util.find_spec("bokeh") is not None), err
