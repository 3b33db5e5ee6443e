"""A stop signal at any moment of ``flexid sweep``: one ``interrupted:`` line, exit 130, no traceback,
no process of the sweep left running, the finished points kept.

Each case starts the CLI in its own session (process group), waits for a file or line that shows
where the sweep is (the header printed before the cluster starts, a dask worker's scratch folder
while the local cluster starts its workers, a point's ``config.yaml`` written when it starts, its
``sweep.log`` written when it finishes), then sends the signal. Measured before the fix: a SIGTERM
while the cluster started its workers printed distributed's exit-hook traceback
(``AssertionError: Status.init``) after the ``interrupted:`` line.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.small_config import UPSTREAM

REPO = Path(__file__).resolve().parents[1]

#: a point of a few seconds: one ARX order, a GA of 4 x 2, the model plant only
POINT = f"""name: quick
seed: 1
{UPSTREAM.replace("orders: [2, 4]", "orders: [2]")}tune:
  filter_coefficient: 10.0
  horizon: 2.0
  bounds: {{kp: [0, 5], ki: [0, 2], kd: [0, 1]}}
  optimizers: [ga]
  ga: {{population: 4, generations: 2}}
evaluate:
  plants: [model]
"""
SWEEP = "name: sw\nbase: quick.yaml\ngrid:\n  seed: [1, 2]\n"
#: how long any marker or the end of the command is waited for, s (a cap against a hang, not a timing check)
CAP = 240.0


def _terminal_dispositions():
    """In the child: SIGINT and SIGHUP at their defaults, as under a terminal, also when pytest runs in the
    background (where SIGINT is ignored, and a command started so keeps ignoring it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def _wait_for(found, what: str):
    deadline = time.monotonic() + CAP
    while not (hit := found()):
        assert time.monotonic() < deadline, f"never saw {what}"
        time.sleep(0.01)  # polling a file: the file is the hand-off
    return hit


def _live_members(pgid: int) -> list[str]:
    """Processes of process group ``pgid`` that have not exited (zombies excluded: the container's init may not reap)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text.rsplit(")", 1)[1].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(text[:120])
    return out


def _scratch_worker(tmp: Path):
    return any((tmp / "dask" / "dask-scratch-space").glob("worker-*"))


def _point_file(name: str, index: int):
    def found(root: Path):
        return (root / "out" / "sw" / f"seed={index}" / name).is_file()
    return found


#: moment -> (what shows it, or "header" for the sweep's first stdout line)
MOMENTS = {
    "before_the_cluster": "header",
    "while_workers_start": lambda root: _scratch_worker(root),
    "while_a_point_runs": _point_file("config.yaml", 1),
    "after_a_point_finished": _point_file("sweep.log", 1),
}


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads process groups from /proc")
@pytest.mark.parametrize(("moment", "sig", "group"), [
    ("before_the_cluster", "SIGTERM", False),
    ("while_workers_start", "SIGTERM", False),
    ("while_workers_start", "SIGINT", True),  # Ctrl-C: the whole process group, workers included
    ("while_a_point_runs", "SIGHUP", True),  # a closed terminal
    ("after_a_point_finished", "SIGTERM", False),
])
def test_a_stop_at_any_moment_of_a_sweep_ends_with_one_line_and_no_process_left(tmp_path, moment, sig, group):
    (tmp_path / "quick.yaml").write_text(POINT)
    (tmp_path / "sw.yaml").write_text(SWEEP)
    env = {**os.environ, "PYTHONPATH": str(REPO), "DASK_TEMPORARY_DIRECTORY": str(tmp_path / "dask")}
    proc = subprocess.Popen([sys.executable, "-m", "flexid", "sweep", "sw.yaml", "--workers", "1", "--runs-dir", "out"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True, preexec_fn=_terminal_dispositions)
    try:
        if MOMENTS[moment] == "header":
            assert proc.stdout.readline().startswith("sweep sw: 2 points")
        else:
            _wait_for(lambda: MOMENTS[moment](tmp_path), moment)
        (os.killpg if group else os.kill)(proc.pid, getattr(signal, sig))
        out, err = proc.communicate(timeout=CAP)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    left = []
    deadline = time.monotonic() + CAP
    while (left := _live_members(proc.pid)) and time.monotonic() < deadline:
        time.sleep(0.05)  # dask's workers and multiprocessing's resource tracker end after the sweep
    assert not left, left
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert proc.returncode == 130, err
    assert len(lines) == 1 and lines[0].startswith("interrupted: sweep sw: "), err
    if moment == "after_a_point_finished":  # the finished point is committed and said so
        assert "1 of 2 points had finished (1 ok) and are committed" in lines[0] or "all 2 points had finished" in lines[0], err
        point = tmp_path / "out" / "sw" / "seed=1"
        assert (point / "evaluate" / "report.json").is_file()
        assert not [p for p in point.rglob("*") if ".tmp-" in p.name]


def test_a_stop_after_every_point_finished_says_so_without_an_other_0():
    from flexid.sweep.runner import Tally

    note = Tally(3, phase="points", finished=3, ok=2).interrupted("s")
    assert note.startswith("sweep s: all 3 points had finished (2 ok) and are committed; summary.csv is not updated")
    assert "the other 0" not in note
    assert "1 of 3 points had finished (1 ok)" in Tally(3, phase="points", finished=1, ok=1).interrupted("s")
