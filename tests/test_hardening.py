"""Reliability under concurrent, interrupted, killed and hostile use (issue 10, items 1-9; 14 is in
test_evaluate_stage.py). One test (or one small group) per item; each failed on 0.1.

Subprocess timeouts here are hang guards (a hostile input that runs until killed), not performance
assertions: they are far above the fraction of a second the checks take.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import typer

from flexid.errors import ConfigError
from flexid.settings import load_config, parse_yaml, validate_config
from flexid.store.commit import stage_output
from flexid.store.encoding import sha256_file
from flexid.store.folder import RunFolder
from tests.small_config import small_config

REPO = Path(__file__).resolve().parents[1]

SMALL = small_config("hard", 4, """
tune:
  filter_coefficient: 10.0
  horizon: 5.0
  bounds: {kp: [0, 5], ki: [0, 2], kd: [0, 1]}
  ga: {population: 8, generations: 4}
  pso: {particles: 8, iterations: 4}
evaluate:
  plants: [model]
""")


def _flexid(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "flexid", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def _listing(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """The small config run through every stage once; tests copy it before changing anything."""
    tmp = tmp_path_factory.mktemp("hardening")
    (tmp / "hard.yaml").write_text(SMALL)
    proc = _flexid("run", "hard.yaml", "--runs-dir", "out", "-q", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    return tmp


def _copy(full_run: Path, tmp_path: Path) -> Path:
    shutil.copytree(full_run / "out", tmp_path / "out")
    shutil.copy(full_run / "hard.yaml", tmp_path / "hard.yaml")
    return tmp_path


def _rewrite(tmp: Path, stage: str, file: str, change) -> None:
    """Change a JSON artifact and update its producer's manifest, so that its hash matches again."""
    path = tmp / "out" / "hard" / stage / file
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))
    manifest_path = path.parent / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["outputs"][f"{stage}/{file}"] = sha256_file(path)
    manifest_path.write_text(json.dumps(manifest))


# -- 1. lock ------------------------------------------------------------------------------------

HOLDER = """
import sys
from pathlib import Path
from flexid.store.folder import RunFolder
run = RunFolder(Path(sys.argv[1]), "hard", Path("hard.yaml"))
with run.lock():
    print("locked", flush=True)
    sys.stdin.read()
"""


def test_a_second_process_is_refused_or_waits_and_takes_over_a_dead_holder(full_run, tmp_path):
    tmp = _copy(full_run, tmp_path)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, "out"], cwd=tmp, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert holder.stdout.readline().strip() == "locked"
        refused = _flexid("run", "hard.yaml", "--runs-dir", "out", cwd=tmp)
        assert refused.returncode == 2, refused.stderr
        assert f"in use by PID {holder.pid}" in refused.stderr and "Traceback" not in refused.stderr
        # a waiting process names the holder, and takes the lock over once the holder is killed
        waiter = subprocess.Popen([sys.executable, "-m", "flexid", "run", "hard.yaml", "--runs-dir", "out",
                                   "--wait", "60"], cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True, env=env)
        first = waiter.stderr.readline()  # blocks until the waiter reports the holder
        assert f"in use by PID {holder.pid}" in first and "waiting up to 60 s" in first, first
        assert waiter.poll() is None  # still waiting
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
        out, err = waiter.communicate(timeout=120)
        assert waiter.returncode == 0, err
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()


def test_two_concurrent_runs_of_one_config_both_finish_without_a_traceback(tmp_path):
    (tmp_path / "hard.yaml").write_text(SMALL)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "flexid", "run", "hard.yaml", "--runs-dir", "out", "-q", "--wait", "300"]
    procs = [subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for _ in range(2)]
    results = [p.communicate(timeout=400) for p in procs]
    for p, (_, err) in zip(procs, results):
        assert p.returncode == 0 and "Traceback" not in err, err
    config, _ = load_config(tmp_path / "hard.yaml")
    run = RunFolder(tmp_path / "out", "hard", tmp_path / "hard.yaml", False)
    assert all(run.staleness(s, config) is None for s in ("simulate", "identify", "tune", "evaluate"))


def test_without_flock_the_holder_record_is_the_lock(tmp_path, monkeypatch):
    import socket

    from flexid.store import lock

    def no_flock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(lock.fcntl, "flock", no_flock)
    run = RunFolder(tmp_path, "x", Path("x.yaml"))
    run.root.mkdir()
    record = run.root / ".flexid.lock"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    record.write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname()}))
    with run.lock():  # its holder on this host is gone: taken over
        assert json.loads(record.read_text())["pid"] == os.getpid()
    assert record.read_text() == ""  # released
    record.write_text(json.dumps({"pid": os.getppid(), "host": socket.gethostname(), "command": "flexid run a.yaml"}))
    with pytest.raises(lock.RunLocked, match=f"in use by PID {os.getppid()} .*flexid run a.yaml"):
        with run.lock():
            pass
    record.write_text(json.dumps({"pid": 1, "host": "another-host"}))  # cannot be checked from here
    with pytest.raises(lock.RunLocked, match="another-host.*delete"):
        with run.lock():
            pass


# -- 2. all-or-nothing commit -------------------------------------------------------------------


def _failing_renames(monkeypatch, fail_on: set[int], exc: type[BaseException] = OSError):
    """Make the n-th call (1-based) of os.rename/os.replace, counted together, raise ``exc``."""
    calls = {"n": 0}
    real_rename, real_replace = os.rename, os.replace

    def wrap(real):
        def f(*args, **kwargs):
            calls["n"] += 1
            if calls["n"] in fail_on:
                raise exc(errno.EIO, "injected failure") if exc is OSError else exc()
            return real(*args, **kwargs)
        return f

    monkeypatch.setattr(os, "rename", wrap(real_rename))
    monkeypatch.setattr(os, "replace", wrap(real_replace))
    return calls


def _write_stage(run, config, version: bytes) -> None:
    with stage_output(run, "simulate", config, []) as out:
        with open(out.artifact("signals"), "wb") as f:
            f.write(b"signals " + version)
        out.write_json("summary", {"version": version.decode()})
        out.temp_path(run.stage_dir("simulate") / "plots" / "torque.png").write_bytes(b"png " + version)


def test_a_failing_second_rename_leaves_the_previous_stage_whole(tmp_path, monkeypatch):
    run = RunFolder(tmp_path / "runs", "demo", Path("demo.yaml"), default_runs_dir=False)
    old_cfg, new_cfg = validate_config({"seed": 1}), validate_config({"seed": 2})
    _write_stage(run, old_cfg, b"old")
    before = _listing(run.stage_dir("simulate"))

    _failing_renames(monkeypatch, {2})
    with pytest.raises(OSError, match="injected"):
        _write_stage(run, new_cfg, b"new")
    monkeypatch.undo()
    assert _listing(run.stage_dir("simulate")) == before  # every old file, byte for byte, and only those
    assert run.staleness("simulate", old_cfg) is None
    assert sorted(p.name for p in run.root.iterdir()) == ["simulate"]  # no temporary or old folder left

    # a signal at the same point: the message says what is true
    _failing_renames(monkeypatch, {2}, KeyboardInterrupt)
    with pytest.raises(KeyboardInterrupt) as err:
        _write_stage(run, new_cfg, b"new")
    monkeypatch.undo()
    assert "not committed" in err.value.note and "unchanged" in err.value.note
    assert _listing(run.stage_dir("simulate")) == before

    # the undo fails too (as if killed between the renames): the next command puts the old folder back
    _failing_renames(monkeypatch, {2, 3})
    with pytest.raises(OSError):
        _write_stage(run, new_cfg, b"new")
    monkeypatch.undo()
    assert not run.stage_dir("simulate").exists()
    assert any("restored" in line for line in run.recover())
    assert _listing(run.stage_dir("simulate")) == before
    assert sorted(p.name for p in run.root.iterdir()) == ["simulate"]

    _write_stage(run, new_cfg, b"new")  # and a commit that works replaces the whole folder
    assert run.staleness("simulate", new_cfg) is None
    assert run.path("simulate", "signals").read_bytes() == b"signals new"


# -- 3. folder escape through the stem ----------------------------------------------------------


@pytest.mark.parametrize("stem", ["..", ".", ".hidden"])
def test_a_config_stem_that_is_not_a_run_name_is_refused(tmp_path, stem):
    path = tmp_path / f"{stem}.yaml"
    path.write_text("seed: 1\n")
    with pytest.raises(ConfigError, match="not a valid run name"):
        load_config(path)


# -- 4. hostile YAML ----------------------------------------------------------------------------

BOMB = "".join(
    f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9 if i else ["1"] * 9) + "]\n" for i in range(10)
) + "identify:\n  orders: *l9\n"  # 9^10 ≈ 3.5e9 values once expanded, in 0.6 KB


@pytest.mark.parametrize("text, message", [
    (BOMB, "aliases"),
    ("identify:\n  orders: " + "[" * 900 + "]" * 900 + "\n", "nested more than"),
    ("identify:\n  orders: &a [2, *a]\n", "recursive structures are not allowed"),
])
def test_alias_bombs_and_deep_nesting_exit_2_at_once(tmp_path, text, message):
    path = tmp_path / "hostile.yaml"
    path.write_text(text)
    t0 = time.perf_counter()
    proc = _flexid("simulate", "hostile.yaml", "--runs-dir", "out", cwd=tmp_path, timeout=30)
    elapsed = time.perf_counter() - t0
    assert proc.returncode == 2, proc.stderr
    assert "hostile.yaml" in proc.stderr and "Traceback" not in proc.stderr
    import re
    assert re.search(message, proc.stderr)
    print(f"{message}: exit 2 after {elapsed:.2f} s (process start included)")


# -- 5. strict types ----------------------------------------------------------------------------


@pytest.mark.parametrize("text, key", [
    ("simulate: {sections: '20'}", "simulate.sections"),
    ("simulate: {beam: {youngs_modulus: '71e9'}}", "simulate.beam.youngs_modulus"),
    ("seed: true", "seed"),
    ("identify: {normalize: 'off'}", "identify.normalize"),
    ("identify: {normalize: 0}", "identify.normalize"),
    ("tune: {horizon: '2'}", "tune.horizon"),
    ("identify: {orders: ['2', 4.0]}", "identify.orders[0]"),
    ("identify: {orders: ['2', 4.0]}", "identify.orders[1]"),
    ("simulate: {sections: true}", "simulate.sections: must be an integer, got True"),
    ("tune: {bounds: {kp: [0, '5']}}", "tune.bounds.kp[1]"),
    ("", "no keys"),
    ("# only a comment\n", "no keys"),
    ("seed: 1\nname: a\nseed: 2\n", "duplicate key 'seed' on lines 1 and 3"),
])
def test_loose_types_empty_files_and_duplicate_keys_are_rejected(text, key):
    with pytest.raises(ConfigError) as err:
        validate_config(parse_yaml(text, "x.yaml"), "x.yaml")
    assert key in str(err.value)


def test_yaml_1_2_numbers_and_ints_for_floats_still_load():
    c = validate_config(parse_yaml("simulate:\n  beam: {youngs_modulus: 71e9, density: 2710}\n"
                                   "identify: {initial_covariance: 1e6}\n"))
    assert c.simulate.beam.youngs_modulus == 71e9 and isinstance(c.simulate.beam.density, float)
    assert c.identify.initial_covariance == 1e6
    for name in ("paper", "recommended"):
        load_config(REPO / "configs" / f"{name}.yaml")


# -- 6. caps --------------------------------------------------------------------------------------


@pytest.mark.parametrize("text, key, reason", [
    ("tune: {ga: {generations: 1000000000}}", "tune.ga.generations", "≤ 100000"),
    ("tune: {ga: {population: 20000}}", "tune.ga.population", "≤ 10000"),
    ("tune: {ga: {population: 5000, generations: 1000}}", "tune.ga", "cost evaluations"),
    ("tune: {pso: {particles: 5000, iterations: 1000}}", "tune.pso", "cost evaluations"),
    ("tune: {pso: {iterations: 1000000}}", "tune.pso.iterations", "≤ 100000"),
    ("simulate: {duration: 1000.0}", "simulate", "samples"),
    ("simulate: {sections: 200, time_step: 2.0e-7, duration: 1.5}", "simulate", "FD node updates"),
    ("identify: {decimate: 100000}", "identify.decimate", "≤ 10000"),
    ("identify: {orders: [" + ", ".join(map(str, range(1, 61))) + "]}", "identify.orders", "at most 50 items"),
    ("evaluate: {response_samples: 100000000}", "evaluate.response_samples", "≤ 1000000"),
    ("evaluate: {disturbance: {times: [" + ", ".join(["0.0"] * 20000) + "], values: [0.0, 1.0]}}",
     "evaluate.disturbance.times", "at most 10000 items"),
    ("name: " + "a" * 300, "name", "at most 100 characters"),
])
def test_every_cost_driver_is_capped_with_a_reason(text, key, reason):
    with pytest.raises(ConfigError) as err:
        validate_config(parse_yaml(text, "x.yaml"), "x.yaml")
    msg = str(err.value)
    assert key in msg and reason in msg, msg
    assert len(msg) < 600  # the offending value is not echoed in full


def test_a_horizon_of_too_many_samples_is_refused_before_tuning(full_run, tmp_path):
    tmp = _copy(full_run, tmp_path)
    (tmp / "hard.yaml").write_text(SMALL.replace("horizon: 5.0", "horizon: 1.0e+9"))
    proc = _flexid("tune", "hard.yaml", "--runs-dir", "out", cwd=tmp, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "tune.horizon" in proc.stderr and "at most 5000000" in proc.stderr


# -- 7. upstream JSON validated on read ---------------------------------------------------------


@pytest.mark.parametrize("stage, file, change, command, expect", [
    ("identify", "model.json", lambda d: d["a"].__setitem__(0, 1e308), "tune", "a[0]: must be ≤ 1e+15"),
    ("identify", "model.json", lambda d: d.__setitem__("order", 3), "tune", "order 3 is not one of the sweep's orders"),
    ("identify", "model.json", lambda d: d["sweep"][1]["b"].__setitem__(0, "nan"), "tune", "sweep[1].b[0]"),
    ("identify", "model.json", lambda d: d["normalization"].__setitem__("y_scale", 0), "tune", "normalization.y_scale"),
    ("tune", "result.json", lambda d: d["ga"].__setitem__("kp", "nan"), "evaluate", "ga.kp: must be a number, got 'nan'"),
    ("tune", "result.json", lambda d: d.__setitem__("a", [1e300] * len(d["a"])), "evaluate", "a[0]"),
    # an optimiser's entry that lost its gains, or the whole entry: named, not read as one optimiser fewer
    ("tune", "result.json", lambda d: d["ga"].pop("kp"), "evaluate", "ga.kp: required"),
    ("tune", "result.json", lambda d: d.pop("ga"), "evaluate", "no tuned controller 'ga', though tune.optimizers lists it"),
    ("tune", "result.json", lambda d: d.pop("ga"), "export", "no tuned controller 'ga', though tune.optimizers lists it"),
    ("simulate", "summary.json", lambda d: d.__setitem__("sample_time", -1.0), "identify", "sample_time: must be > 0"),
    ("simulate", "summary.json", lambda d: d["beam"].__setitem__("length", "0.9"), "identify", "beam.length"),
])
def test_a_corrupt_upstream_json_with_a_matching_hash_exits_2_naming_file_and_key(
        full_run, tmp_path, stage, file, change, command, expect):
    tmp = _copy(full_run, tmp_path)
    _rewrite(tmp, stage, file, change)
    proc = _flexid(command, "hard.yaml", "--runs-dir", "out", cwd=tmp, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert f"{stage}/{file}" in proc.stderr and expect in proc.stderr, proc.stderr
    assert f"run first: flexid {stage}" in proc.stderr and "Traceback" not in proc.stderr


# -- 8. leftovers, SIGHUP, user files -----------------------------------------------------------


def test_leftovers_are_swept_when_current_and_user_files_survive_reruns(full_run, tmp_path):
    tmp = _copy(full_run, tmp_path)
    root = tmp / "out" / "hard"
    (root / "simulate" / ".signals.tmp-dead.mcap").write_bytes(b"x" * 1000)  # a SIGKILLed run's temporaries
    (root / ".identify.tmp-dead").mkdir()
    (root / ".identify.tmp-dead" / "model.json").write_text("{}")
    (root / "tune" / "plots" / "my_notes.txt").write_text("mine")  # user files
    (root / "evaluate" / "my_table.csv").write_text("1,2")
    proc = _flexid("run", "hard.yaml", "--runs-dir", "out", cwd=tmp)
    assert proc.returncode == 0 and "every stage is up to date" in proc.stdout, proc.stderr
    assert not (root / "simulate" / ".signals.tmp-dead.mcap").exists()
    assert not (root / ".identify.tmp-dead").exists()
    proc = _flexid("run", "hard.yaml", "--runs-dir", "out", "--force", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    assert (root / "tune" / "plots" / "my_notes.txt").read_text() == "mine"
    assert (root / "evaluate" / "my_table.csv").read_text() == "1,2"
    manifest = json.loads((root / "tune" / "manifest.json").read_text())
    assert "tune/plots/my_notes.txt" not in manifest["outputs"]  # not flexid's, so not hashed either


def _hangups_default():
    """In the child: SIGHUP's and SIGINT's default dispositions, as in a terminal, even when the tests run under
    nohup or as a background job (which ignores SIGINT; a command started with a signal ignored keeps ignoring it,
    and the SIGINT case of the swallowed-stop test then ran to exit 0)."""
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sighup_unwinds_like_sigterm(tmp_path):
    (tmp_path / "hard.yaml").write_text(SMALL)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "flexid", "run", "hard.yaml", "--runs-dir", "out"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=_hangups_default)
    assert proc.stdout.readline().startswith("simulate: running")
    proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted:" in err and "Traceback" not in err
    root = tmp_path / "out" / "hard"
    assert not [p for p in root.rglob("*") if ".tmp-" in p.name or ".old-" in p.name]
    again = _flexid("run", "hard.yaml", "--runs-dir", "out", "-q", cwd=tmp_path)  # the lock was released
    assert again.returncode == 0, again.stderr


# -- 9. messages ----------------------------------------------------------------------------------


def test_disk_full_names_the_file(tmp_path, capsys):
    from flexid.cli import _guarded

    run, config = RunFolder(tmp_path / "runs", "demo", Path("demo.yaml"), False), validate_config({"seed": 1})

    def body():
        with stage_output(run, "simulate", config, []) as out:
            out.write_json("summary", {})
            with open(out.artifact("signals"), "wb"):
                raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(typer.Exit) as exit_:
        _guarded(body)
    assert exit_.value.exit_code == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and "simulate/signals.mcap" in err
    assert not run.root.exists() or not any(run.root.iterdir())


def test_corrupt_and_foreign_manifests_are_named_as_such(full_run, tmp_path):
    tmp = _copy(full_run, tmp_path)
    config, _ = load_config(tmp / "hard.yaml")
    run = RunFolder(tmp / "out", "hard", tmp / "hard.yaml", False)
    (tmp / "out" / "hard" / "identify" / "manifest.json").write_text("{not json")
    assert "identify/manifest.json is corrupt" in run.staleness("identify", config)
    path = tmp / "out" / "hard" / "simulate" / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["flexid_version"] = "0.0.1"
    path.write_text(json.dumps(manifest))
    assert "written by flexid 0.0.1" in run.staleness("simulate", config)


@pytest.mark.parametrize("text, good, bad", [
    ("identify: {orders: [0]}", "got [0]", "got [0], got [0]"),
    ("tune: {model_order: 'x'}", "must be an integer or 'best', got 'x'", ".int"),
    ("tune: {model_order: 'x'}", "'best'", "literal["),
    ("identify: {orders: [" + ", ".join(["0"] * 20000) + "]}", "got 20000 items", "0, " * 100),
    ("name: " + "b" * 100000, "(100000 characters)", "b" * 200),
])
def test_messages_say_it_once_without_pydantic_internals_and_short(text, good, bad):
    with pytest.raises(ConfigError) as err:
        validate_config(parse_yaml(text, "x.yaml"), "x.yaml")
    msg = str(err.value)
    assert good in msg and bad not in msg, msg[:500]


def test_runtime_key_errors_name_the_config_file_and_empty_runs_dir_is_refused(full_run, tmp_path):
    tmp = _copy(full_run, tmp_path)
    (tmp / "hard.yaml").write_text(SMALL.replace("tune:\n", "tune:\n  model_order: 3\n"))
    proc = _flexid("tune", "hard.yaml", "--runs-dir", "out", cwd=tmp, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "error: hard.yaml: tune.model_order: order 3 is not in the identify sweep" in proc.stderr
    proc = _flexid("simulate", "hard.yaml", "--runs-dir", "", cwd=tmp, timeout=60)
    assert proc.returncode == 2 and "--runs-dir" in proc.stderr
    assert not (tmp / "hard").exists()


SWALLOWING = """
import signal, sys
import flexid.cli
import flexid.stages.simulate as simulate

real_run = simulate.run


def run(ctx):  # simulate, then a library that catches everything while the signal arrives
    try:
        signal.raise_signal(signal.{sig})  # to this thread: its handler has run when this returns
    except BaseException:
        pass
    real_run(ctx)


simulate.run = run
if __name__ == "__main__":  # not in the plot processes, which import the main module
    sys.argv = ["flexid", *sys.argv[1:]]
    flexid.cli.main()
"""


@pytest.mark.parametrize("sig", ["SIGHUP", "SIGTERM", "SIGINT"])
def test_a_stop_that_a_library_swallows_still_stops_the_run(tmp_path, sig):
    """Measured: 1 in 40-60 SIGHUPs sent just after "simulate: running" was swallowed while numpy
    initialised an extension module, and the run finished with exit 0. The stop is now recorded
    and checked before each commit and each stage: simulate is not committed, nothing after it runs."""
    (tmp_path / "hard.yaml").write_text(SMALL)
    (tmp_path / "probe.py").write_text(SWALLOWING.replace("{sig}", sig))
    proc = subprocess.run([sys.executable, "probe.py", "run", "hard.yaml", "--runs-dir", "out"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)},
                          preexec_fn=_hangups_default)
    assert proc.returncode == 130, proc.stderr
    assert "interrupted:" in proc.stderr and "Traceback" not in proc.stderr
    root = tmp_path / "out" / "hard"
    assert not [p.name for p in root.iterdir() if p.is_dir()]  # no stage committed, no temporary left
    assert "identify: running" not in proc.stdout


STOP_AT = """
import os, signal, sys
import flexid.cli
import flexid.plots.worker as worker
import flexid.stages.identify as identify

mode = os.environ["STOP_AT"]


def ctrl_c():
    signal.raise_signal(signal.SIGINT)  # to this thread: the handler raises before this returns


if mode == "parsing":  # a Ctrl-C inside typer, before the command's body (typer exits 130 silently)
    @flexid.cli.app.callback()
    def stop_while_typer_dispatches():  # typer calls the app's callback before the command
        ctrl_c()
elif mode in ("before", "after"):  # a Ctrl-C while typer builds the command, or after the command returned
    real_app = flexid.cli.app

    def app():
        if mode == "before":
            ctrl_c()
        try:
            real_app()
        finally:
            if mode == "after":
                ctrl_c()

    flexid.cli.app = app
elif mode == "identify":  # while identify computes: simulate awaits its commit (its figures)
    real_identify = identify.run

    def run(ctx):
        ctrl_c()
        real_identify(ctx)

    identify.run = run
elif mode == "tune":  # while tune computes: simulate was committed earlier, identify awaits its commit
    import flexid.stages.tune as tune
    real_tune = tune.run

    def run(ctx):
        ctrl_c()
        real_tune(ctx)

    tune.run = run
elif mode == "figures":  # while identify waits for simulate's figures before committing simulate
    real_wait = worker.PlotWorker.wait
    calls = []

    def wait(self):
        calls.append(1)
        if len(calls) == 1:
            ctrl_c()
        real_wait(self)

    worker.PlotWorker.wait = wait
if __name__ == "__main__":  # not in the plot processes, which import the main module
    sys.argv = ["flexid", *sys.argv[1:]]
    flexid.cli.main()
"""


@pytest.mark.parametrize("mode, committed, says", [
    ("before", [], "before the command started; nothing was changed"),
    ("parsing", [], "before the command started; nothing was changed"),
    ("after", ["simulate"], "what ran is committed"),
    ("identify", ["simulate"], "simulate had been computed and is committed; identify was not committed"),
    # every stage this run committed is named, not only the one whose commit the stop still made
    ("tune", ["identify", "simulate"], "simulate, identify had been computed and are committed; tune was not committed"),
    ("figures", [], "simulate was not committed"),
])
def test_the_interrupted_message_says_what_was_committed(tmp_path, mode, committed, says):
    """A Ctrl-C at four instants of ``flexid run``/``simulate``: exit 130, one "interrupted:" line
    that says truthfully which stages the command committed, no traceback (a Ctrl-C in the CLI's own
    exit path gave one, and a stop in the middle of a run said nothing of the stage it still
    committed, or of the one it discarded while waiting for its figures)."""
    (tmp_path / "hard.yaml").write_text(SMALL)
    (tmp_path / "probe.py").write_text(STOP_AT)
    command = "simulate" if mode == "after" else "run"
    proc = subprocess.run([sys.executable, "probe.py", command, "hard.yaml", "--runs-dir", "out"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120, preexec_fn=_hangups_default,
                          env={**os.environ, "PYTHONPATH": str(REPO), "STOP_AT": mode, "FLEXID_PLOT_PROCESS": "1"})
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("interrupted")]
    assert len(lines) == 1 and says in lines[0], proc.stderr
    root = tmp_path / "out" / "hard"
    stages = sorted(p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    assert stages == committed  # and no temporary folder is left


def test_a_command_started_with_hangups_ignored_ignores_them(tmp_path):
    """``nohup flexid run …``: the shell's SIGHUP to the job when the terminal closes must not stop it
    (main() replaced the ignored disposition with its own handler: exit 130 at the first hangup, and
    the plot processes, reset to the default, would have died of it). SIGHUP goes to the whole process
    group every 20 ms for as long as the command runs."""
    (tmp_path / "hard.yaml").write_text(SMALL)

    def nohup():
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    proc = subprocess.Popen([sys.executable, "-m", "flexid", "simulate", "hard.yaml", "--runs-dir", "out"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=nohup,
                            start_new_session=True, env={**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"})
    hangups = 0
    while True:
        try:
            os.killpg(proc.pid, signal.SIGHUP)
            hangups += 1
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=0.02)  # the next hangup 20 ms later, unless the command has ended
            break
        except subprocess.TimeoutExpired:
            pass
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0 and hangups > 5, (hangups, err)
    assert (tmp_path / "out" / "hard" / "simulate" / "manifest.json").is_file()


def _guarded_exit(capsys, body) -> tuple[int, str, str | None]:
    """Exit code, stderr and interruption note of ``cli._guarded(body)``, with a stop state of its own.

    ``body`` receives the state; it calls ``stop.request(signum)`` where the handler would have.
    """
    import flexid.cli as cli
    from flexid import interrupts

    stop = interrupts.StopState()
    with pytest.raises(typer.Exit) as exit_:
        cli._guarded(lambda: body(stop), stop)
    return exit_.value.exit_code, capsys.readouterr().err, stop.note


def test_a_stop_that_a_library_wraps_in_another_error_is_an_interruption(capsys):
    """Measured: 2 of 40 Ctrl-Cs sent to ``flexid simulate`` 0.1-0.75 s after its start ended in exit 1,
    "internal error (a bug in flexid …)" and a traceback: the handler had fired in pydantic's
    ``__set_name__`` while a settings class was created, and Python 3.11 wraps what that raises in
    ``RuntimeError``. A failure caused by a requested stop is reported as the stop (exit 130)."""
    def body(stop):
        class Field:
            def __set_name__(self, owner, name):
                stop.request(signal.SIGINT)  # what the handler does before it raises
                raise KeyboardInterrupt

        try:
            type("Settings", (), {"field": Field()})
        except KeyboardInterrupt:  # Python 3.12+ lets it through: wrap it as 3.11 does
            raise RuntimeError("Error calling __set_name__") from KeyboardInterrupt()

    code, err, note = _guarded_exit(capsys, body)
    assert code == 130 and note == "no stage was running; the artifacts are as last committed"  # no stage noted it
    assert "internal error" not in err and "Traceback" not in err, err


def test_a_stop_the_import_system_turned_into_an_unrelated_error_is_an_interruption(capsys):
    """Seen once in CI (test_sighup_unwinds_like_sigterm): a SIGHUP while scipy imported its optional
    ``_distributor_init_local`` surfaced as ``TypeError: expected a message argument`` with no
    KeyboardInterrupt in the chain, and the command said "internal error" and exited 1."""
    def body(stop):
        stop.request(signal.SIGHUP)  # what the handler did before its exception was lost
        raise TypeError("expected a message argument")

    code, err, note = _guarded_exit(capsys, body)
    assert code == 130 and note == "no stage was running; the artifacts are as last committed"  # no stage noted it
    assert "internal error" not in err and "Traceback" not in err, err


def test_an_unexpected_error_without_a_stop_is_still_an_internal_error(capsys):
    def body(stop):
        raise RuntimeError("a bug") from KeyboardInterrupt()  # a KeyboardInterrupt no signal sent

    code, err, note = _guarded_exit(capsys, body)
    assert code == 1 and note is None
    assert "internal error" in err and "RuntimeError: a bug" in err


def test_held_holds_a_stop_that_another_thread_takes(monkeypatch):
    """A signal the main thread blocks goes to a thread that does not (a library's: pyarrow's CSV reader leaves
    some), and Python runs its handler in the main thread anyway; the handler sends it again to the main thread, where
    it waits until :func:`~flexid.interrupts.held` ends (it split the start of a drawing process: tests/test_plot_worker.py)."""
    import threading

    from flexid import interrupts

    stop = interrupts.StopState()
    monkeypatch.setattr(interrupts, "STOP", stop)
    calls = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: calls.append(signum) or stop.handler(signum, frame))
    release = threading.Event()
    other = threading.Thread(target=release.wait)  # started here: SIGINT is not blocked in it
    other.start()
    finished = []
    try:
        with pytest.raises(interrupts.Stopped):
            with interrupts.held():
                os.kill(os.getpid(), signal.SIGINT)
                deadline = time.monotonic() + 10  # until the handler has run (and sent it to this thread again)
                while not (calls and signal.SIGINT in signal.sigpending()) and time.monotonic() < deadline:
                    time.sleep(0.01)
                finished.append(calls == [signal.SIGINT])
    finally:
        release.set()
        other.join()
        signal.signal(signal.SIGINT, previous)
    assert finished == [True] and calls == [signal.SIGINT] * 2  # taken by the other thread, then by this one


def test_a_stop_raised_where_python_can_only_print_it_is_not_printed(monkeypatch, capsys):
    """The handler can fire in a weakref callback or a ``__del__`` (measured: 1 of 40 Ctrl-Cs to
    ``flexid simulate`` 0.20-0.27 s after its start printed "Exception ignored in: <function
    _get_module_lock.<locals>.cb …>" and a KeyboardInterrupt traceback above the "interrupted:" line);
    Python cannot raise it there, the stop is recorded anyway, so the CLI's hook drops the message."""
    import gc

    from flexid import interrupts

    stop = interrupts.StopState()
    monkeypatch.setattr(sys, "unraisablehook", stop.unraisable_hook(sys.__unraisablehook__))

    class Dies:
        def __init__(self, exc):
            self.exc = exc

        def __del__(self):
            raise self.exc

    Dies(ValueError("not a stop"))
    gc.collect()
    assert "ValueError: not a stop" in capsys.readouterr().err  # other errors are still printed
    stop.request(signal.SIGINT)
    Dies(KeyboardInterrupt())
    gc.collect()
    assert capsys.readouterr().err == ""


#: delivers ``STOP`` to this process while flexid.cli (typer, click) is being imported
STOP_WHILE_IMPORTING = """
import importlib.abc, os, signal, sys


class StopOnTyper(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name == "typer":
            sys.meta_path.remove(self)
            os.kill(os.getpid(), getattr(signal, os.environ["STOP"]))
        return None


sys.meta_path.insert(0, StopOnTyper())
sys.argv = ["flexid", *sys.argv[1:]]
from flexid.__main__ import main

if __name__ == "__main__":  # not in the plot processes, which import the main module
    main()
"""


@pytest.mark.parametrize("stop", ["SIGINT", "SIGTERM", "SIGHUP"])
def test_a_stop_while_the_cli_is_imported_exits_130_with_one_line(tmp_path, stop):
    """The first ~50-90 ms, before cli.main() has installed its handler: Ctrl-C gave Python's traceback
    out of `import typer`, SIGTERM and SIGHUP killed the process without a word."""
    (tmp_path / "hard.yaml").write_text(SMALL)
    (tmp_path / "probe.py").write_text(STOP_WHILE_IMPORTING)
    proc = subprocess.run([sys.executable, "probe.py", "simulate", "hard.yaml", "--runs-dir", "out"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60, preexec_fn=_hangups_default,
                          env={**os.environ, "PYTHONPATH": str(REPO), "STOP": stop})
    assert proc.returncode == 130, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == "interrupted: before the command started; nothing was changed"
    assert not (tmp_path / "out").exists()
