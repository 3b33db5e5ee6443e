"""The plot processes: same figures as drawing in-process, errors surface, a failed or interrupted
stage commits nothing, and the processes are gone after abort, and when the command is killed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexid.plots.worker import (
    PlotCalls,
    PlotError,
    PlotProcessDied,
    PlotWorker,
    fork_available,
)
from flexid.settings import load_config
from flexid.stages import StageContext
from flexid.store.folder import RunFolder
from tests.small_config import small_config

pytestmark = pytest.mark.skipif(not fork_available(), reason="the plot process needs fork (Linux)")


@pytest.fixture
def worker():
    w = PlotWorker().start()
    yield w
    w.abort()


def test_worker_draws_the_same_bytes_as_in_process(worker, tmp_path):
    t = np.arange(20_000) * 2e-5
    y = np.sin(2 * np.pi * 13 * t) * np.exp(-t)
    PlotCalls("flexid.plots.simulate", worker).tip_deflection(tmp_path / "w.png", t, y)
    worker.wait()
    PlotCalls("flexid.plots.simulate", None).tip_deflection(tmp_path / "i.png", t, y)
    assert (tmp_path / "w.png").read_bytes() == (tmp_path / "i.png").read_bytes()


def test_a_failing_figure_raises_with_the_workers_traceback(worker, tmp_path):
    PlotCalls("flexid.plots.lines", worker).envelope(np.zeros(3), np.zeros(4))  # shapes differ: ValueError
    with pytest.raises(PlotError, match="ValueError: envelope: x and y must be 1-D of one length"):
        worker.wait()
    # the worker survives a failed job and draws the next one
    PlotCalls("flexid.plots.simulate", worker).torque(tmp_path / "t.png", np.arange(10.0), np.ones(10))
    worker.wait()
    assert (tmp_path / "t.png").stat().st_size > 0


def test_a_dead_worker_is_reported_not_waited_for(worker):
    with pytest.raises(AttributeError):
        PlotCalls("os", worker)._exit  # private names are not forwarded
    worker.submit("os", "_exit", (3,), {})
    with pytest.raises(PlotProcessDied, match=r"ended \(exit code 3\) before drawing os._exit"):
        worker.wait()
    assert worker.pids == []  # every plot process ended and collected: none is waited for


def test_a_plot_process_killed_from_outside_is_said_plainly_by_the_cli(tmp_path):
    """kill -9 of a plot process (the OOM killer): exit 1, a one-line error, no traceback, nothing committed."""
    (tmp_path / "k.yaml").write_text(small_config("k", 1, ""))
    script = (
        "import os, signal, sys\n"
        "sys.path.insert(0, sys.argv[1])\n"
        "import flexid.plots.worker as w\n"
        "real = w.PlotWorker.wait\n"
        "def wait(self):\n"
        "    os.kill(self.pids[0], signal.SIGKILL)  # one of the plot processes\n"
        "    return real(self)\n"
        "w.PlotWorker.wait = wait\n"
        "sys.argv = ['flexid', 'simulate', 'k.yaml', '--runs-dir', 'out', '-q']\n"
        "from flexid.cli import main\n"
        "main()\n"
    )
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", script, str(root)], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, MPLBACKEND="Agg"))
    assert proc.returncode == 1, proc.stderr
    assert "error: a plotting process ended (killed by signal 9)" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "out" / "k" / "simulate").exists()


def test_abort_kills_the_processes(worker):
    worker.submit("time", "sleep", (30,), {})
    pids = worker.pids  # forked at the first figure
    worker.abort()
    assert pids and all(_gone(pid) for pid in pids) and worker.pids == []


def _ctx(tmp_path: Path, worker) -> StageContext:
    cfg = tmp_path / "w.yaml"
    cfg.write_text(small_config("w", 1, ""))
    config, text = load_config(cfg)
    return StageContext(config=config, config_text=text, run=RunFolder(tmp_path / "runs", "w", cfg), quiet=True,
                        plot_worker=worker)


def test_a_stage_whose_figure_fails_commits_nothing(worker, tmp_path):
    ctx = _ctx(tmp_path, worker)
    with pytest.raises(PlotError):
        with ctx.output("simulate", []) as out:
            out.write_json("summary", {"x": 1})
            ctx.plots("simulate").torque(out.plot("torque.png"), np.arange(3.0), np.ones(4))  # shapes differ
    folder = tmp_path / "runs" / "w" / "simulate"
    assert not (folder / "manifest.json").exists() and not (folder / "summary.json").exists()
    assert not [p for p in (tmp_path / "runs").rglob("*") if p.is_file()]  # no temporaries either


def test_an_interrupted_stage_kills_the_worker_before_removing_its_files(worker, tmp_path):
    ctx = _ctx(tmp_path, worker)
    pids = []
    with pytest.raises(KeyboardInterrupt):
        with ctx.output("simulate", []) as out:
            worker.submit("time", "sleep", (30,), {})
            ctx.plots("simulate").torque(out.plot("torque.png"), np.arange(10.0), np.ones(10))
            pids = worker.pids
            raise KeyboardInterrupt
    assert pids and all(_gone(pid) for pid in pids)
    assert not [p for p in (tmp_path / "runs").rglob("*") if p.is_file()]


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_plot_format_option(tmp_path, fmt):
    (tmp_path / "f.yaml").write_text(small_config("f", 2, ""))
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", "flexid", "simulate", "f.yaml", "--runs-dir", "out", "-q",
                           "--plot-format", fmt], cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    plots = sorted(p.name for p in (tmp_path / "out" / "f" / "simulate" / "plots").iterdir())
    assert plots and all(p.endswith(f".{fmt}") for p in plots)
    assert {"torque", "tip_displacement", "tip_deflection", "spectrum"} <= {p.rsplit(".", 1)[0] for p in plots}
    manifest = json.loads((tmp_path / "out" / "f" / "simulate" / "manifest.json").read_text())
    assert {k for k in manifest["outputs"] if k.startswith("simulate/plots/")} == {f"simulate/plots/{p}" for p in plots}
    magic = {"svg": b"<?xml", "pdf": b"%PDF"}[fmt]
    assert all((tmp_path / "out" / "f" / "simulate" / "plots" / p).read_bytes().startswith(magic) for p in plots)


def test_plot_format_refuses_other_formats(tmp_path):
    (tmp_path / "f.yaml").write_text(small_config("f", 2, ""))
    proc = subprocess.run([sys.executable, "-m", "flexid", "simulate", "f.yaml", "--plot-format", "gif"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "gif" in proc.stderr and "Traceback" not in proc.stderr


def test_run_redraws_current_stages_in_a_new_plot_format(tmp_path):
    (tmp_path / "f.yaml").write_text(small_config("f", 2, "tune:\n  ga: {population: 6, generations: 2}\n"
                                                  "  pso: {particles: 6, iterations: 2}\n"
                                                  "evaluate:\n  plants: [model]\n"))
    env = dict(os.environ, MPLBACKEND="Agg")

    def flexid(*args):
        return subprocess.run([sys.executable, "-m", "flexid", "run", "f.yaml", "--runs-dir", "out", *args],
                              cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)

    assert flexid("-q").returncode == 0
    signals = (tmp_path / "out" / "f" / "simulate" / "signals.mcap").read_bytes()
    again = flexid("--plot-format", "svg")
    assert again.returncode == 0, again.stderr
    assert "simulate: running (its figures are not in the requested format (svg))" in again.stdout
    assert {p.suffix for p in (tmp_path / "out" / "f" / "simulate" / "plots").iterdir()} == {".svg"}
    assert (tmp_path / "out" / "f" / "simulate" / "signals.mcap").read_bytes() == signals  # data unchanged
    assert "up to date" in flexid("--plot-format", "svg").stdout


def test_a_worker_given_no_figure_forks_no_drawing_process():
    """``flexid run`` with every stage current: nothing to draw, so nothing to fork or to wait for."""
    w = PlotWorker(processes=2).start()
    w.close()
    assert w.exitcodes == [] and w.pids == []


def test_close_after_jobs_lets_the_processes_exit_by_themselves(tmp_path):
    w = PlotWorker(processes=2).start()
    PlotCalls("flexid.plots.simulate", w).torque(tmp_path / "t.png", np.arange(10.0), np.ones(10))
    PlotCalls("flexid.plots.simulate", w).torque(tmp_path / "u.png", np.arange(10.0), np.ones(10))
    w.wait()
    w.close()
    assert w.exitcodes and all(code == 0 for code in w.exitcodes) and (tmp_path / "t.png").exists()


def test_result_objects_travel_as_plain_namespaces():
    from flexid.ident.validation import CorrelationTest
    from flexid.plots.worker import plain

    test = CorrelationTest(lags=np.arange(3), values=np.zeros(3), bound=0.1, fraction_outside=0.0, statistic=1.0,
                           p_value=0.5, passed=True)
    sent = plain(({"w": test}, [test]))
    assert type(sent[0]["w"]).__module__ == "types" and sent[1][0].p_value == 0.5
    assert np.array_equal(sent[0]["w"].lags, test.lags)


def _record_pid(path: str, until: str | None = None) -> None:
    """A job: write the drawing process's pid to ``path``, then wait (at most 60 s) until file ``until`` exists."""
    import time

    Path(path + ".part").write_text(str(os.getpid()))
    os.replace(path + ".part", path)
    deadline = time.monotonic() + 60
    while until is not None and not Path(until).exists() and time.monotonic() < deadline:
        time.sleep(0.02)


def _gone(pid: int) -> bool:
    """Whether process ``pid`` has ended (absent, or a zombie nobody has reaped yet)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError):
        return True


def _terminal_dispositions() -> None:
    """In the child: SIGINT at its default, as under a terminal, also when the tests run as a background job
    (which ignores SIGINT; a command started with a signal ignored keeps ignoring it)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _marked(mark: str) -> list[int]:
    """Running processes whose environment holds ``FLEXID_TEST_MARK=<mark>`` (a command and all it started)."""
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and f"FLEXID_TEST_MARK={mark}".encode() in (entry / "environ").read_bytes() \
                    and not _gone(int(entry.name)):
                pids.append(int(entry.name))
        except OSError:
            pass
    return pids


def _wait_until(predicate, timeout: float = 20.0) -> bool:
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def test_two_processes_draw_two_figures_at_once(tmp_path):
    w = PlotWorker(processes=2).start()
    try:
        # the first job holds its process until the second has been drawn: only a second process can draw it
        w.submit("tests.test_plot_worker", "_record_pid", (str(tmp_path / "a"), str(tmp_path / "b")), {})
        w.submit("tests.test_plot_worker", "_record_pid", (str(tmp_path / "b"),), {})
        w.wait()
        pids = {int((tmp_path / n).read_text()) for n in "ab"}
        assert pids == set(w.pids) and len(pids) == 2 and os.getpid() not in pids
    finally:
        w.abort()
    assert all(_wait_until(lambda p=p: _gone(p)) for p in pids)


def test_abort_ends_every_process(tmp_path):
    w = PlotWorker(processes=2).start()
    # both processes busy for a minute: only a kill ends them within the 20 s allowed below
    never = str(tmp_path / "never")
    w.submit("tests.test_plot_worker", "_record_pid", (str(tmp_path / "a"), never), {})
    w.submit("tests.test_plot_worker", "_record_pid", (str(tmp_path / "b"), never), {})
    assert _wait_until(lambda: (tmp_path / "a").exists() and (tmp_path / "b").exists())
    pids = {int((tmp_path / n).read_text()) for n in "ab"}
    assert len(pids) == 2
    w.abort()
    assert all(_wait_until(lambda p=p: _gone(p)) for p in pids)


def test_plot_processes_end_when_the_command_is_killed(tmp_path):
    script = (
        "import os, signal, sys\n"
        "sys.path.insert(0, sys.argv[1])\n"
        "from flexid.plots.worker import PlotWorker\n"
        "w = PlotWorker(processes=2).start()\n"
        "w.submit('tests.test_plot_worker', '_record_pid', (sys.argv[2] + '/a', sys.argv[2] + '/b'), {})\n"
        "w.submit('tests.test_plot_worker', '_record_pid', (sys.argv[2] + '/b',), {})\n"
        "w.wait()\n"
        "print(open(sys.argv[2] + '/a').read(), open(sys.argv[2] + '/b').read(), flush=True)\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", script, str(root), str(tmp_path)], capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, MPLBACKEND="Agg"))
    assert proc.returncode == -9, proc.stderr
    pids = [int(p) for p in proc.stdout.split()]
    assert len(set(pids)) == 2
    # each finds its parent gone and exits
    assert all(_wait_until(lambda p=p: _gone(p)) for p in pids)


def _full_disk(path: str) -> None:
    """A job that meets a full disk while writing ``path``."""
    import errno

    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), path)


def test_a_full_disk_in_a_plot_process_is_a_file_system_error_naming_the_final_file(worker, tmp_path):
    ctx = _ctx(tmp_path, worker)
    with pytest.raises(OSError) as caught:
        with ctx.output("simulate", []) as out:
            out.write_json("summary", {"x": 1})
            target = out.plot("torque.png")
            worker.submit("tests.test_plot_worker", "_full_disk", (str(target),), {})
    err = caught.value
    final = tmp_path / "runs" / "w" / "simulate" / "plots" / "torque.png"
    assert err.errno == 28 and str(final) in str(err) and ".tmp-" not in str(err)  # not a PlotError: exit 2
    assert not isinstance(err, PlotError)
    assert not [p for p in (tmp_path / "runs").rglob("*") if p.is_file()]


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_vector_figures_are_the_same_bytes_every_time(tmp_path, fmt):
    t = np.linspace(0, 1, 500)
    for name in ("a", "b"):
        PlotCalls("flexid.plots.simulate", None).torque(tmp_path / f"{name}.{fmt}", t, np.sin(7 * t))
    assert (tmp_path / f"a.{fmt}").read_bytes() == (tmp_path / f"b.{fmt}").read_bytes()
    # two renders within one second share matplotlib's default date: its absence is what makes them equal
    assert {"svg": b"<dc:date>", "pdf": b"/CreationDate"}[fmt] not in (tmp_path / f"a.{fmt}").read_bytes()


@pytest.mark.parametrize("value, expected", [("2", 2), (" 3 ", 3), ("32", 32), ("0", None), ("", None)])
def test_the_number_of_plot_processes_from_the_environment(monkeypatch, value, expected):
    from flexid.plots.worker import drawing_processes

    monkeypatch.setenv("FLEXID_PLOT_PROCESS", value)
    one_per_core = min(4, len(os.sched_getaffinity(0)))  # the default: a process per core, at most 4
    assert drawing_processes() == (one_per_core if expected is None else expected)


@pytest.mark.parametrize("value", ["abc", "-1", "600"])
def test_a_bad_number_of_plot_processes_is_said_and_the_default_used(monkeypatch, capsys, value):
    from flexid.plots.worker import drawing_processes

    monkeypatch.setenv("FLEXID_PLOT_PROCESS", value)
    assert drawing_processes() == min(4, len(os.sched_getaffinity(0)))
    assert f"FLEXID_PLOT_PROCESS={value!r}" in capsys.readouterr().err


def test_zero_plot_processes_with_spaces_still_draws_in_process(monkeypatch):
    monkeypatch.setenv("FLEXID_PLOT_PROCESS", " 0 ")
    assert not fork_available()


def test_a_stdout_that_refuses_lines_does_not_stop_the_stage(tmp_path):
    (tmp_path / "s.yaml").write_text(small_config("s", 1, ""))
    r, w = os.pipe()
    os.close(r)  # the reader is gone (a pager that quit): every write to stdout fails
    try:
        proc = subprocess.run([sys.executable, "-m", "flexid", "simulate", "s.yaml", "--runs-dir", "out"], cwd=tmp_path,
                              stdout=w, stderr=subprocess.PIPE, text=True, timeout=120,
                              env=dict(os.environ, MPLBACKEND="Agg"))
    finally:
        os.close(w)
    assert proc.returncode == 0, proc.stderr
    assert "stdout cannot be written" in proc.stderr and "Traceback" not in proc.stderr
    assert (tmp_path / "out" / "s" / "simulate" / "manifest.json").is_file()


@pytest.mark.parametrize("fd", [1, 2])
def test_a_command_started_with_stdout_or_stderr_closed_succeeds(tmp_path, fd):
    (tmp_path / "s.yaml").write_text(small_config("s", 1, ""))
    keep = subprocess.PIPE
    proc = subprocess.run([sys.executable, "-m", "flexid", "simulate", "s.yaml", "--runs-dir", "out"], cwd=tmp_path,
                          stdout=keep if fd == 2 else None, stderr=keep if fd == 1 else None, text=True, timeout=120,
                          env=dict(os.environ, MPLBACKEND="Agg"), preexec_fn=lambda: os.close(fd))
    assert proc.returncode == 0, (proc.stdout, proc.stderr)
    assert (tmp_path / "out" / "s" / "simulate" / "manifest.json").is_file()


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads the threads' signal masks from Linux's /proc")
def test_the_executors_threads_leave_ctrl_c_and_sigterm_to_the_main_thread(tmp_path):
    """A signal sent to the process goes to a thread that does not block it; the executor's threads
    block SIGINT, SIGTERM and SIGHUP, so they reach the main thread (which blocks them while it commits)."""
    import signal
    import threading

    def tids() -> set[int]:
        return {int(t.name) for t in Path("/proc/self/task").iterdir()}

    def blocked_mask(tid: int) -> int:
        status = Path(f"/proc/self/task/{tid}/status").read_text()
        return int(next(ln for ln in status.splitlines() if ln.startswith("SigBlk:")).split()[1], 16)

    before = tids()
    w = PlotWorker(processes=1).start()
    try:
        PlotCalls("flexid.plots.simulate", w).torque(tmp_path / "t.png", np.arange(10.0), np.ones(10))
        w.wait()  # the executor's manager thread and its queue's feeder thread both exist by now
        threads = tids() - before
        want = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]
        assert len(threads) >= 2
        assert all(blocked_mask(tid) >> (s - 1) & 1 for tid in threads for s in want)
        assert not blocked_mask(threading.main_thread().native_id) >> (signal.SIGINT - 1) & 1  # the main thread takes Ctrl-C
    finally:
        w.abort()


def test_plot_processes_started_for_a_refused_command_line_are_killed(tmp_path):
    """A stage command typer refuses (an unknown option): exit 2, and no plot process outlives it."""
    import uuid

    mark = uuid.uuid4().hex
    proc = subprocess.run([sys.executable, "-m", "flexid", "simulate", "c.yaml", "--no-such-option"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, MPLBACKEND="Agg", FLEXID_TEST_MARK=mark))
    assert proc.returncode == 2 and "--no-such-option" in proc.stderr
    assert _wait_until(lambda: not _marked(mark), timeout=10.0), _marked(mark)


_FORK_WINDOW = (
    "import os, sys\n"
    "sys.path.insert(0, sys.argv[1])\n"
    "from flexid import interrupts\n"
    "from flexid.plots.worker import PlotWorker\n"
    "interrupts.STOP.install()  # as the command has them when it starts the plot processes\n"
    "w = PlotWorker(processes=1, modules=('tests.plot_fork_probe',)).start()\n"
    "w.submit('os', 'getpid', (), {})\n"
    "w.wait()\n"
    "state = lambda p: open(f'/proc/{p}/stat').read().rsplit(')', 1)[1].split()[0]\n"
    "print(bool(w.pids) and all(state(p) not in ('Z', 'X') for p in w.pids))  # running, not a zombie\n"
    "w.close()\n"
)


def test_a_ctrl_c_that_reaches_the_plot_processes_as_they_start_is_left_to_the_command(tmp_path):
    """Measured before: 3 of 34 Ctrl-Cs sent to the process group 60-110 ms after the start of
    ``flexid simulate`` reached the first plot process before it had set its own handlers; it unwound
    with the command's handler and printed "Process flexid-plots:" and a traceback. The fork server
    starts with the stop signals blocked (it ignores SIGINT from then on), and so does every process
    forked from it until it ignores SIGINT and takes SIGTERM and SIGHUP as fatal
    (tests/plot_fork_probe.py sends both Ctrl-Cs)."""
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", _FORK_WINDOW, str(root)], capture_output=True, text=True,
                          timeout=120, preexec_fn=_terminal_dispositions, env=dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(root),
                                                FLEXID_PROBE_DIR=str(tmp_path)))
    assert proc.returncode == 0 and proc.stdout.strip() == "True", proc.stderr
    assert "Traceback" not in proc.stderr and "Process" not in proc.stderr, proc.stderr
    assert (tmp_path / "imported").is_file()  # the server did import the probe


_STOPPED_IN_ANOTHER_THREAD = (
    "import os, signal, sys, threading\n"
    "import multiprocessing.forkserver as fs\n"
    "sys.path.insert(0, sys.argv[1])\n"
    "from flexid import interrupts\n"
    "from flexid.plots.worker import PlotWorker\n"
    "interrupts.STOP.install()\n"
    "asked, connect = threading.Event(), fs.connect_to_new_process\n"
    "def connect_and_tell(fds):  # the fork is asked for; the server forks once it has imported matplotlib\n"
    "    fds = connect(fds)\n"
    "    asked.set()\n"
    "    return fds\n"
    "fs.connect_to_new_process = connect_and_tell\n"
    "# started outside held(), so SIGINT is not blocked in it (as in pyarrow's threads); daemon: a Python whose\n"
    "# forkserver renames connect_to_new_process fails the assertion below instead of hanging\n"
    "threading.Thread(target=lambda: asked.wait() and os.kill(os.getpid(), signal.SIGINT), daemon=True).start()\n"
    "w = PlotWorker(processes=1).start()\n"
    "try:\n"
    "    w.submit('os', 'getpid', (), {})\n"
    "except KeyboardInterrupt:\n"
    "    print(len(w.pids))  # the drawing process being forked, known to abort()\n"
    "w.abort()\n"
)


def test_a_ctrl_c_another_thread_takes_while_a_drawing_process_is_forked_leaves_it_to_abort(tmp_path):
    """Measured before: 2 of 180 Ctrl-Cs sent to the process group of ``flexid ingest`` (10^6 rows) 0.05-1.5 s
    after its start printed a ``FileNotFoundError`` traceback from ``SemLock._rebuild`` after the
    ``interrupted:`` line. pyarrow's CSV reader leaves threads that do not block SIGINT, the kernel gives them a
    signal the main thread holds, and Python runs the handler in the main thread anyway: inside :func:`held`,
    while ``submit`` waited for the fork server's pid. The drawing process was forked but known to no one, the
    command unlinked the executor's semaphores on its way out, and the orphan failed to open them."""
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", _STOPPED_IN_ANOTHER_THREAD, str(root)], capture_output=True,
                          text=True, timeout=120, preexec_fn=_terminal_dispositions,
                          env=dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(root)))
    assert proc.returncode == 0 and proc.stdout.strip() == "1", (proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr


_STARTED_THEN_STOPPED = (
    "import os, signal, sys\n"
    "sys.path.insert(0, sys.argv[1])\n"
    "from flexid import interrupts\n"
    "import flexid.plots.worker as pw\n"
    "interrupts.STOP.install()\n"
    "started = []\n"
    "real = pw.PlotWorker.start\n"
    "def start(self):  # a Ctrl-C the instant a drawing process exists, before the caller holds the worker\n"
    "    if started:  # submit() starts the worker too\n"
    "        return real(self)\n"
    "    started.append('probe')\n"
    "    real(self).submit('time', 'sleep', (60,), {})\n"
    "    started[:] = self.pids\n"
    "    os.kill(os.getpid(), signal.SIGINT)\n"
    "    return self\n"
    "pw.PlotWorker.start = start\n"
    "try:\n"
    "    with pw.plot_worker(('flexid.plots.simulate',)) as w:  # as the CLI holds its plot processes\n"
    "        w.start()  # as the command's body does once the config is read\n"
    "        print('body ran')\n"
    "except KeyboardInterrupt:\n"
    "    print('stopped')\n"
    "print(' '.join(map(str, started)))\n"
)


def test_plot_processes_started_just_before_a_stop_are_killed():
    """A stop that lands between the start and the moment the command holds the worker used to leave
    its processes running (the command then exits at once, without the interpreter's teardown that
    would otherwise end them); the fork server ends with the command."""
    import uuid

    mark = uuid.uuid4().hex
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", _STARTED_THEN_STOPPED, str(root)], capture_output=True,
                          text=True, timeout=120, preexec_fn=_terminal_dispositions, env=dict(os.environ, MPLBACKEND="Agg", FLEXID_PLOT_PROCESS="1",
                                                           FLEXID_TEST_MARK=mark))
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "stopped" and len(lines[1].split()) == 1, (proc.stdout, proc.stderr)
    assert _gone(int(lines[1]))
    assert _wait_until(lambda: not _marked(mark), timeout=10.0), _marked(mark)


def test_a_package_in_the_current_folder_does_not_draw_the_figures(tmp_path):
    """The fork server and the resource tracker start with ``python -c``, which would put the current folder first
    on their import path: a ``matplotlib/`` there (an old checkout, a user's own module) must not be imported."""
    shadow = tmp_path / "work" / "matplotlib"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("open(__file__ + '.imported', 'w').close()\nraise ImportError('shadowed')\n")
    (tmp_path / "work" / "s.yaml").write_text(small_config("s", 1, ""))
    runner = tmp_path / "bin" / "flexid_cli.py"  # a script outside the folder: as the console script, no -m
    runner.parent.mkdir()
    runner.write_text("import sys\nfrom flexid.cli import main\nif __name__ == '__main__':\n    sys.argv[0] = 'flexid'\n    main()\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONSAFEPATH"}
    proc = subprocess.run([sys.executable, str(runner), "simulate", "s.yaml", "--runs-dir", "out", "-q"],
                          cwd=tmp_path / "work", capture_output=True, text=True, timeout=120, env=env | {"MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    assert not (shadow / "__init__.py.imported").exists()
    assert (tmp_path / "work" / "out" / "s" / "simulate" / "plots" / "torque.png").is_file()


@pytest.mark.parametrize("value", [None, "", "0", "1"])
def test_starting_the_plot_processes_leaves_the_environment_as_it_was(monkeypatch, value):
    """The fork server and the tracker start with PYTHONSAFEPATH=1; the command's own environment (what its other
    children get) is as it was: unset, or the user's value."""
    if value is None:
        monkeypatch.delenv("PYTHONSAFEPATH", raising=False)
    else:
        monkeypatch.setenv("PYTHONSAFEPATH", value)
    before = dict(os.environ)
    w = PlotWorker(processes=1).start()
    try:
        assert dict(os.environ) == before
    finally:
        w.abort()


_TRACKER = (
    "import sys\n"
    "sys.path.insert(0, sys.argv[1])\n"
    "from flexid import interrupts\n"
    "from flexid.plots.worker import PlotWorker\n"
    "interrupts.STOP.install()\n"
    "w = PlotWorker(processes=1).start()\n"
    "print('started', flush=True)\n"
    "sys.stdin.readline()\n"
    "w.close()\n"
)


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="reads the signal masks from Linux's /proc")
def test_the_resource_tracker_holds_a_hang_up_sent_to_the_process_group():
    """A hang-up reaches the whole process group (a closed terminal, ``timeout -s HUP``): the command stops (130),
    and the resource tracker it started must not die of it (the command would restart it, warning that resources
    might leak). Measured before: ``timeout -s HUP 2.5 flexid run`` printed that warning; the tracker had only
    SIGINT and SIGTERM blocked."""
    import re
    import signal
    import uuid

    mark = uuid.uuid4().hex
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([sys.executable, "-c", _TRACKER, str(root)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, MPLBACKEND="Agg", FLEXID_TEST_MARK=mark))
    try:
        assert proc.stdout.readline().strip() == "started"
        trackers = [pid for pid in _marked(mark) if b"resource_tracker" in Path(f"/proc/{pid}/cmdline").read_bytes()]
        masks = [int(re.search(r"SigBlk:\s*([0-9a-f]+)", Path(f"/proc/{pid}/status").read_text()).group(1), 16)
                 for pid in trackers]
    finally:
        _, err = proc.communicate("\n", timeout=60)
    assert proc.returncode == 0, err
    assert len(masks) == 1 and masks[0] & (1 << (signal.SIGHUP - 1)), (trackers, masks)


@pytest.mark.parametrize("server", [True, False])
def test_only_the_fork_server_ends_without_teardown(server):
    """The fork server (started with SERVER_VARIABLE set) ends at os._exit once the command has ended, so it does not
    hold the command's stderr open while matplotlib is torn down; any other process importing the module ends as
    usual: its exit handlers run and its output is flushed."""
    from flexid.plots.worker import SERVER_VARIABLE

    env = {**os.environ, "MPLBACKEND": "Agg"}
    env[SERVER_VARIABLE] = str(os.getpid()) if server else "1"  # the parent's pid; a value inherited from elsewhere
    code = ("import atexit, os, sys\n"
            "atexit.register(lambda: print('torn down', flush=True))\n"  # registered first: runs last
            "import flexid.plots.fork_server\n"
            f"print(os.environ.get({SERVER_VARIABLE!r}), flush=True)\n"
            "sys.exit(3)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert done.stdout.splitlines()[0] == "None"  # taken out of the environment: the drawing processes never see it
    assert (done.returncode, "torn down" in done.stdout) == ((0, False) if server else (3, True)), done.stderr


def test_the_fork_server_is_started_with_the_commands_pid_in_its_environment(worker):
    """What lets the server (and only it) end at once: PlotWorker.start sets SERVER_VARIABLE to this process's pid
    for the server's start (its environment at exec, /proc/PID/environ), and not in this process afterwards."""
    from flexid.plots.worker import SERVER_VARIABLE

    servers = []
    for child in Path("/proc").iterdir():
        try:
            stat = (child / "stat").read_text().rsplit(")", 1)[1].split()
            cmd = (child / "cmdline").read_bytes()
        except OSError:
            continue
        if child.name.isdigit() and stat[1] == str(os.getpid()) and b"multiprocessing.forkserver" in cmd:
            servers.append((child / "environ").read_bytes().split(b"\0"))
    assert len(servers) == 1
    assert f"{SERVER_VARIABLE}={os.getpid()}".encode() in servers[0]
    assert SERVER_VARIABLE not in os.environ
