"""``flexid runs`` and ``flexid show``; one list of lightly damped modes everywhere; CLI housekeeping."""

from __future__ import annotations

import json
import re
import shutil
import sys
import tomllib
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import pytest

from tests.small_config import flexid_cli

ROOT = Path(__file__).resolve().parents[1]
STAGE_COLUMNS = ("simulate", "identify", "tune", "evaluate", "export")


def _json(path):
    return json.loads(path.read_text())


@contextmanager
def _lock_held(runs_dir: Path, name: str):
    """Another process holding run ``name``'s lock (flexid's own RunFolder.lock) for the ``with`` body."""
    import subprocess

    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys; from pathlib import Path; from flexid.store.folder import RunFolder\n"
         f"f = RunFolder(Path({str(runs_dir)!r}), {name!r}, Path({name + '.yaml'!r}))\n"
         "with f.lock():\n    print('locked', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "locked"
        yield holder
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)


def _rows(stdout: str) -> dict[str, dict[str, str]]:
    """The table of ``flexid runs`` as {run: {column: cell}} (it ends at the first blank line)."""
    lines = stdout.splitlines()
    header = re.split(r"\s{2,}", lines[0].strip())
    out = {}
    for line in lines[2:]:
        if not line:
            break
        cells = re.split(r"\s{2,}", line.strip())
        out[cells[0]] = dict(zip(header, cells))
    return out


@pytest.fixture(scope="module")
def runs_folder(small_run, tmp_path_factory):
    """One runs folder with a run in every state: whole, partial, stale, failed (temporaries), corrupt manifest."""
    tmp = tmp_path_factory.mktemp("runs_cli")
    base = small_run.copy(tmp / "base")
    runs = tmp / "runs"
    runs.mkdir()
    for name in ("whole", "stale", "leftover", "swap", "corrupt"):
        shutil.copytree(base.root, runs / name)
    (runs / "partial").mkdir()
    shutil.copytree(base.root / "simulate", runs / "partial" / "simulate")
    model = runs / "stale" / "identify" / "model.json"
    model.write_text(model.read_text().replace('"order": 4', '"order": 2', 1))
    (runs / "leftover" / "tune" / ".result.tmp-0a1b2c3d.json").write_text("{")
    (runs / "swap" / ".identify.tmp-0a1b2c3d").mkdir()  # a stage folder being built beside the real one
    (runs / "corrupt" / "evaluate" / "manifest.json").write_text("{not json")
    (runs / "sweep" / "seed=1").mkdir(parents=True)  # a sweep's point folders are one level deeper
    shutil.copytree(base.root / "simulate", runs / "sweep" / "seed=1" / "simulate")
    (runs / "notes").mkdir()  # no stage folder: not a run
    return tmp, base


def test_runs_lists_every_run_with_stage_status(runs_folder):
    tmp, _ = runs_folder
    proc = flexid_cli("runs", "--runs-dir", "runs", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    rows = _rows(proc.stdout)
    assert set(rows) == {"whole", "partial", "stale", "leftover", "swap", "corrupt", "sweep/seed=1"}
    status = {run: [row[s] for s in STAGE_COLUMNS] for run, row in rows.items()}
    assert status["whole"] == ["current", "current", "current", "current", "missing"]
    assert status["partial"] == ["current", "missing", "missing", "missing", "missing"]
    assert status["sweep/seed=1"] == status["partial"]
    assert status["stale"] == ["current", "stale", "stale", "stale", "missing"]
    assert status["leftover"] == ["current", "current", "failed", "current", "missing"]
    assert status["swap"] == ["current", "failed", "current", "current", "missing"]
    assert status["corrupt"] == ["current", "current", "current", "failed", "missing"]
    # each stale / failed stage says why under the table
    assert "stale/identify: stale: identify: output identify/model.json changed since identify ran" in proc.stdout
    assert "leftover/tune: failed: an interrupted run left 1 temporary file(s), e.g. tune/.result.tmp-0a1b2c3d.json" in proc.stdout
    assert "corrupt/evaluate: failed: evaluate/manifest.json is corrupt (JSONDecodeError" in proc.stdout


def test_runs_shows_an_optional_stage_only_where_some_run_has_it(runs_folder, tmp_path):
    """adapt runs for a config with an adapt section only, ingest for a recording only: a column of "missing" for
    every run said nothing; the column comes once one run has the stage's folder."""
    tmp, base = runs_folder
    proc = flexid_cli("runs", "--runs-dir", "runs", cwd=tmp)
    header = re.split(r"\s{2,}", proc.stdout.splitlines()[0].strip())
    assert "adapt" not in header and "ingest" not in header and "simulate" in header
    shutil.copytree(base.root, tmp_path / "runs" / "with-adapt")
    (tmp_path / "runs" / "with-adapt" / "adapt").mkdir()
    shutil.copytree(base.root, tmp_path / "runs" / "without")
    rows = _rows(flexid_cli("runs", "--runs-dir", "runs", cwd=tmp_path).stdout)
    assert "adapt" in rows["with-adapt"] and rows["without"]["adapt"] == "missing"


def test_runs_headline_numbers_are_the_artifacts(runs_folder):
    tmp, base = runs_folder
    rows = _rows(flexid_cli("runs", "--runs-dir", "runs", cwd=tmp).stdout)
    model = _json(base.root / "identify" / "model.json")
    result = _json(base.root / "tune" / "result.json")
    report = _json(base.root / "evaluate" / "report.json")
    row = rows["whole"]
    assert row["order"] == str(model["order"])
    assert float(row["fit %"]) == pytest.approx(model["fit_percent"], rel=1e-3)  # printed to 4 digits
    for opt in ("ga", "pso", "de"):
        assert float(row[f"tuned cost {opt}"]) == pytest.approx(result[opt]["cost"], rel=1e-3)
    stable = ["yes" if report["controllers"][o]["fd"]["stable"] else "no" for o in ("ga", "pso", "de")]
    assert row["FD stable (ga/pso/de)"] == "/".join(stable)
    assert rows["partial"]["order"] == "–" and rows["partial"]["tuned cost ga"] == "–"


def test_runs_and_show_do_not_import_matplotlib(runs_folder):
    tmp, base = runs_folder
    for args, cwd, banned in ((["runs", "--runs-dir", "runs"], tmp, ("matplotlib", "scipy")),
                              (["show", base.config.name], base.cwd, ("matplotlib",))):
        proc = _importtime(args, cwd)
        assert proc.returncode == 0, proc.stderr
        imported = {line.split("|")[-1].strip().split(".")[0] for line in proc.stderr.splitlines() if line.startswith("import time:")}
        assert "flexid" in imported and not imported & set(banned), args


def _importtime(args, cwd):
    import subprocess

    return subprocess.run([sys.executable, "-X", "importtime", "-m", "flexid", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=60)


def test_show_prints_the_run_summary(small_run):
    proc = flexid_cli("show", small_run.config.name, cwd=small_run.cwd)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    model = _json(small_run.root / "identify" / "model.json")
    result = _json(small_run.root / "tune" / "result.json")
    report = _json(small_run.root / "evaluate" / "report.json")
    for stage in ("simulate", "identify", "tune", "evaluate"):
        assert re.search(rf"^  {stage}\s+current$", out, re.M)
    assert re.search(r"^  export\s+missing .*run: flexid export small.yaml\)$", out, re.M)
    # an optional stage the config does not ask for is not "missing" with a command that would not make it
    assert re.search(r"^  adapt\s+not configured \(the config has no adapt: section\)$", out, re.M)
    assert f"ARX order {model['order']} (na {model['na']}, nb {model['nb']}, nk {model['nk']})" in out
    for opt in ("ga", "pso", "de"):
        assert re.search(rf"^{opt}\s+{result[opt]['kp']:.4g}\s+{result[opt]['ki']:.4g}\s+{result[opt]['kd']:.4g}\s", out, re.M)
        for plant in ("model", "fd"):
            m = report["controllers"][opt][plant]
            assert re.search(rf"^{opt}\s+{plant}\s+{'yes' if m['stable'] else 'no'}\s+{m['rise_time']:.4g}\s+"
                             rf"{m['overshoot_percent']:.4g}\s", out, re.M)


def test_show_prints_diverges_for_an_unstable_loop(small_run, tmp_path):
    """An unstable loop's step metrics are those of a growing response (the paper run's FD loop: rise
    0.015 s, overshoot 5e60 %): show says "diverges", as report.md and the README's table do."""
    run = small_run.copy(tmp_path)
    path = run.root / "evaluate" / "report.json"
    report = _json(path)
    fd = report["controllers"]["ga"]["fd"]
    fd.update(stable=False, rise_time=0.01497, overshoot_percent=5.25e60, settling_time=None, settled=False,
              cost=1.1e115)
    path.write_text(json.dumps(report))
    out = flexid_cli("show", run.config.name, cwd=run.cwd).stdout
    # the edited report.json makes evaluate stale: its lines say so
    assert re.search(r"^ga\s+fd\s+no\s+diverges\s+diverges\s+diverges\s+diverges  \[stale\]$", out, re.M), out
    assert "5.25e+60" not in out and "0.01497" not in out
    m = report["controllers"]["ga"]["model"]  # the stable loop beside it keeps its numbers
    assert re.search(rf"^ga\s+model\s+yes\s+{m['rise_time']:.4g}\s", out, re.M)


def test_show_sees_a_changed_config_section_and_a_missing_run(small_run, tmp_path):
    run = small_run.copy(tmp_path)
    run.config.write_text(run.config.read_text().replace("horizon: 5.0", "horizon: 4.0"))
    out = flexid_cli("show", run.config.name, cwd=run.cwd).stdout
    assert re.search(r"^  tune\s+stale  \(tune was run with a different 'tune' config section; run: flexid run small.yaml\)$", out, re.M)
    assert re.search(r"^  identify\s+current$", out, re.M)
    # export needs a current tune: the fix is the pipeline first, not `flexid export` (which would refuse)
    assert re.search(r"^  export\s+missing .*run: flexid run small.yaml, then flexid export small.yaml\)$", out, re.M), out
    (tmp_path / "other.yaml").write_text("name: other\n")
    proc = flexid_cli("show", "other.yaml", cwd=tmp_path)
    assert proc.returncode == 2 and "runs/other: no run folder" in proc.stderr and "flexid run other.yaml" in proc.stderr
    proc = flexid_cli("runs", "--runs-dir", "nowhere", cwd=tmp_path)
    assert proc.returncode == 2 and "nowhere: no such runs folder" in proc.stderr and "Traceback" not in proc.stderr


# ---------------------------------------------------------------------- one list of modes

SIX_MODES = [0.009, 13.25, 34.82, 59.3, 63.52, 85.52, 101.5, 115.69]
SIX_ZETAS = [0.058, 0.0101, 0.0100, 0.113, 0.0142, 0.0378, 0.0450, 0.0290]
LIGHTLY_DAMPED = ["13.25", "34.82", "63.52", "85.52", "101.5", "115.7"]  # ζ < 0.1 and f > 0.5 Hz, 4 digits


def test_report_show_and_identify_table_list_every_lightly_damped_mode(small_run, tmp_path):
    # a model like the recommended config's order 16: six lightly damped pairs, a ζ = 0.11 pair, the rigid pair
    run = small_run.copy(tmp_path)
    model_path = run.root / "identify" / "model.json"
    model = _json(model_path)
    model.update(modal_frequencies_hz=SIX_MODES, damping_ratios=SIX_ZETAS)
    model_path.write_text(json.dumps(model))

    from flexid.documents import parse_document
    from flexid.stages.report import render

    md = render(*(parse_document(stage, key, doc) for stage, key, doc in (
        ("evaluate", "report", _json(run.root / "evaluate" / "report.json")), ("identify", "model", model),
        ("tune", "result", _json(run.root / "tune" / "result.json")),
        ("simulate", "summary", _json(run.root / "simulate" / "summary.json")))), [])
    sentence = re.search(r"lightly damped poles \(ζ < 0.1\) map to ([^H]*) Hz", md).group(1)
    assert sentence.split(", ") == LIGHTLY_DAMPED

    out = flexid_cli("show", run.config.name, cwd=run.cwd).stdout
    listed = re.search(r"lightly damped modes \(ζ < 0.1\): (.*) Hz  \[stale\]$", out, re.M).group(1)  # edited: stale
    assert listed.split(", ") == LIGHTLY_DAMPED

    from flexid.ident.arx import lightly_damped_modes
    from flexid.ident.workflow import mode_table

    # model.json's mode table (identified vs beam) lists the same modes
    listed = lightly_damped_modes(SIX_MODES, SIX_ZETAS)
    assert [m["frequency_hz"] for m in mode_table(SIX_MODES, SIX_ZETAS, [13.2, 34.8, 63.5, 111.5])] == listed
    assert [f"{f:.4g}" for f in listed] == LIGHTLY_DAMPED

    from flexid.stages.identify import sweep_table

    fit = SimpleNamespace(order=16, modal_frequencies_hz=SIX_MODES, damping_ratios=SIX_ZETAS, mse_one_step=1.0,
                          mse_simulation=1.0, fit_percent=1.0, aic=1.0, fpe=1.0, stable=True)
    table = sweep_table(SimpleNamespace(fits=[fit], best=0, select="mse_simulation", data=SimpleNamespace(validation="split")))
    assert table.splitlines()[2].endswith("13.25, 34.82, 63.52, 85.52, 101.50, 115.69")


# ---------------------------------------------------------------------- housekeeping


def test_version_short_and_long_and_shell_completion(tmp_path):
    from flexid import __version__

    for flag in ("-V", "--version"):
        proc = flexid_cli(flag, cwd=tmp_path)
        assert proc.returncode == 0 and proc.stdout.strip() == f"flexid {__version__}"
    help_text = flexid_cli("--help", cwd=tmp_path).stdout
    assert "--install-completion" in help_text and "--show-completion" in help_text


def test_pyproject_declares_rich_and_the_control_extra():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = {re.split(r"[<>=\[ ;]", d, maxsplit=1)[0] for d in project["dependencies"]}
    assert "rich" in names  # flexid.progress imports it
    assert project["optional-dependencies"]["control"] == ["control>=0.10"]


def test_runs_and_show_mark_an_infeasible_controller(constrained_run):
    result = _json(constrained_run.root / "tune" / "result.json")
    labels = {"overshoot_percent": "overshoot", "sensitivity_peak": "Ms"}
    notes = {}
    for opt in ("ga", "pso"):
        raw = result[opt]
        assert raw["feasible"] is False
        bad = [labels[k] for k, lim in result["constraint_limits"].items() if max(raw["constraints"][k].values()) > lim]
        notes[opt] = f"{raw['cost']:.4g} (infeasible: {', '.join(bad)})"
    proc = flexid_cli("runs", "--runs-dir", "runs", cwd=constrained_run.cwd)
    assert proc.returncode == 0, proc.stderr
    row = _rows(proc.stdout)["small"]
    assert row["tuned cost ga"] == notes["ga"] and row["tuned cost pso"] == notes["pso"]
    assert row["feasible (ga/pso)"] == "no/no"
    out = flexid_cli("show", "con.yaml", cwd=constrained_run.cwd).stdout
    for opt in ("ga", "pso"):
        assert re.search(rf"^{opt}\s.*\s{re.escape(notes[opt])}\s+no\s", out, re.M), out
    # the two cost columns say which cost they are: the tuning cost, and evaluate's step cost (tune.cost: mse)
    assert re.search(r"^controller\s+Kp\s+Ki\s+Kd\s+b\s+N\s+tuned cost\s+feasible\s+at bounds$", out, re.M)
    assert re.search(r"^controller\s+plant\s+stable.*settling \(s\)\s+step MSE$", out, re.M)


def test_runs_has_no_feasible_column_without_constraints(small_run):
    proc = flexid_cli("runs", "--runs-dir", "runs", cwd=small_run.cwd)
    header = proc.stdout.splitlines()[0]
    assert "feasible" not in header and "infeasible" not in proc.stdout


def test_a_new_run_folder_during_its_first_stage_is_listed_as_running(tmp_path):
    """The first stage of a new run: only the lock and ``.simulate.tmp-*`` exist, no stage folder yet;
    ``flexid runs`` lists the run (simulate running), as ``flexid show`` does, not "no run folders"."""
    root = tmp_path / "runs" / "fresh"
    (root / ".simulate.tmp-0a1b2c3d").mkdir(parents=True)
    with _lock_held(tmp_path / "runs", "fresh"):
        proc = flexid_cli("runs", "--runs-dir", "runs", cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        row = _rows(proc.stdout).get("fresh")
        assert row is not None, proc.stdout
        assert [row[s] for s in STAGE_COLUMNS] == ["running", "missing", "missing", "missing", "missing"]
    # the holder is gone: the same leftover is an interrupted first stage
    assert _rows(flexid_cli("runs", "--runs-dir", "runs", cwd=tmp_path).stdout)["fresh"]["simulate"] == "failed"


def test_a_stage_being_written_under_a_live_lock_is_running_not_failed(small_run, tmp_path):
    """A child process holds the run lock (flexid's own RunFolder.lock) while tune's temporary folder exists."""

    run = small_run.copy(tmp_path)
    (run.root / ".tune.tmp-0a1b2c3d").mkdir()  # the folder a running tune builds beside tune/
    with _lock_held(run.runs_dir, "small") as holder:
        proc = flexid_cli("runs", "--runs-dir", run.runs_dir.name, cwd=run.cwd)
        assert proc.returncode == 0, proc.stderr
        assert _rows(proc.stdout)["small"]["tune"] == "running"
        assert f"small/tune: running: PID {holder.pid}" in proc.stdout and "small/tune: failed" not in proc.stdout
        show = flexid_cli("show", run.config.name, cwd=run.cwd).stdout
        assert re.search(rf"^  tune\s+running \(PID {holder.pid}\b", show, re.M), show
    # the holder is gone: the same leftovers are an interrupted run again
    proc = flexid_cli("runs", "--runs-dir", run.runs_dir.name, cwd=run.cwd)
    assert _rows(proc.stdout)["small"]["tune"] == "failed"


def test_show_exits_3_and_marks_every_line_of_a_stale_stage(small_run, tmp_path):
    proc = flexid_cli("show", small_run.config.name, cwd=small_run.cwd)
    assert proc.returncode == 0 and "[stale]" not in proc.stdout
    run = small_run.copy(tmp_path)
    path = run.root / "tune" / "result.json"
    path.write_text(path.read_text() + "\n")  # same numbers, another hash: tune (and evaluate after it) stale
    proc = flexid_cli("show", run.config.name, cwd=run.cwd)
    assert proc.returncode == 3, proc.stderr
    lines = proc.stdout.splitlines()
    table = lines[next(i for i, line in enumerate(lines) if line.startswith("controller  ")):]
    table = table[:next(i for i, line in enumerate(table) if not line)]
    assert len(table) >= 4 and all(line.endswith("  [stale]") for line in table), table  # header, rule, ga, pso
    assert any(line.startswith("FD beam:") and not line.endswith("]") for line in lines)  # simulate is current
    assert any(line.startswith("model: ARX") and not line.endswith("]") for line in lines)  # so is identify


def test_show_names_a_present_but_unreadable_document_and_exits_3(small_run, tmp_path):
    """report.json that is not its document (a controller entry lost its loops' stability) under a manifest
    that matches it: the step table is left out, a last line names the file and key, and the exit status is
    3, not 0 as for a run whose every stage is current and readable."""
    from flexid.store.encoding import sha256_file

    run = small_run.copy(tmp_path)
    path = run.root / "evaluate" / "report.json"
    report = json.loads(path.read_text())
    del report["controllers"]["ga"]["model"]["stable"]
    path.write_text(json.dumps(report))
    manifest_path = path.parent / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["outputs"]["evaluate/report.json"] = sha256_file(path)
    manifest_path.write_text(json.dumps(manifest))
    proc = flexid_cli("show", run.config.name, cwd=run.cwd)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    last = proc.stdout.splitlines()[-1]
    assert last.startswith("unreadable: ") and "report.json" in last and "controllers.ga.model.stable" in last, last
    assert "overshoot (%)" not in proc.stdout  # the step table's header: its section is left out


def test_runs_says_why_a_present_document_shows_no_numbers(small_run, tmp_path):
    """result.json that is not its document under a manifest that matches it (tune current): the cost cells are
    '–' as for a stage not run, and a note under the table names the file and the key."""
    from flexid.store.encoding import sha256_file

    run = small_run.copy(tmp_path)
    path = run.root / "tune" / "result.json"
    result = json.loads(path.read_text())
    result["ga"]["kp"] = "nan"
    path.write_text(json.dumps(result))
    manifest_path = path.parent / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["outputs"]["tune/result.json"] = sha256_file(path)
    manifest_path.write_text(json.dumps(manifest))
    proc = flexid_cli("runs", "--runs-dir", run.runs_dir.name, cwd=run.cwd)
    assert proc.returncode == 0, proc.stderr
    (row,) = _rows(proc.stdout).values()
    assert row["tune"] == "current" and row.get("tuned cost ga", "–") == "–", row  # no cost (nor column) to show
    notes = [line for line in proc.stdout.splitlines() if ": unreadable: " in line]
    assert len(notes) == 1 and "result.json" in notes[0] and "ga.kp: must be a number, got 'nan'" in notes[0], notes


def test_the_reports_mode_table_of_a_recording_says_no_fd_modes_were_compared(small_run):
    """report.md: a recording's modes (no beam frequency: nothing compared) are listed without the FD columns and
    without "extra pole pair"; a simulated run's table keeps them."""
    from flexid.documents import parse_document
    from flexid.ident.workflow import mode_table
    from flexid.stages.report import render

    def rendered(beam_hz) -> str:
        model = _json(small_run.root / "identify" / "model.json")
        model["modes"] = mode_table(SIX_MODES, SIX_ZETAS, beam_hz)
        return render(*(parse_document(stage, key, doc) for stage, key, doc in (
            ("evaluate", "report", _json(small_run.root / "evaluate" / "report.json")), ("identify", "model", model),
            ("tune", "result", _json(small_run.root / "tune" / "result.json")),
            ("simulate", "summary", _json(small_run.root / "simulate" / "summary.json")))), [])

    recorded = rendered([])
    assert "extra pole pair" not in recorded and "nearest FD f" not in recorded
    assert "there are no FD or analytic beam modes to compare these with" in recorded
    assert "| mode | identified f (Hz) | ζ |" in recorded and "| 1 | 13.25 | 0.0101 |" in recorded
    simulated = rendered([13.2, 34.8, 63.5, 111.5])
    assert "nearest FD f (Hz)" in simulated and "no (extra pole pair)" in simulated
    assert "no FD or analytic beam modes" not in simulated


def test_show_of_an_adapt_folder_the_config_no_longer_asks_for(tmp_path):
    """A run whose config dropped its adapt: section: `flexid run` neither reruns nor reads adapt/, so show
    says it is not configured (not 'stale; run: flexid run', which would leave it stale forever) and exits 0."""
    from tests.test_adapt_stage import ADAPT_CONFIG

    (tmp_path / "a.yaml").write_text(ADAPT_CONFIG)
    proc = flexid_cli("run", "a.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (tmp_path / "a.yaml").write_text(ADAPT_CONFIG[:ADAPT_CONFIG.index("adapt:\n")])
    proc = flexid_cli("run", "a.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr  # every configured stage is current: nothing reruns
    proc = flexid_cli("show", "a.yaml", "--runs-dir", "runs", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert re.search(r"^  adapt\s+not configured \(the config has no adapt: section; adapt/ is left from an earlier config\)$",
                     proc.stdout, re.M), proc.stdout
    for stage in ("simulate", "identify", "tune", "evaluate"):
        assert re.search(rf"^  {stage}\s+current$", proc.stdout, re.M)


def test_show_of_a_run_folder_says_it_wants_the_config(small_run):
    """`flexid show runs/<name>` (the folder, not its config): exit 2 naming both, not '[Errno 21] Is a directory'."""
    rel = small_run.root.relative_to(small_run.cwd)
    proc = flexid_cli("show", str(rel), cwd=small_run.cwd)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert f"{rel}: is a folder, not a config file (a run folder: flexid runs --runs-dir {rel.parent}" in proc.stderr
    assert "Errno" not in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("command", [["runs"], ["run", "x.yaml"], ["show", "x.yaml"]])
def test_a_runs_dir_that_is_a_file_is_refused_naming_the_option(tmp_path, command):
    (tmp_path / "notes.txt").write_text("not a folder\n")
    (tmp_path / "x.yaml").write_text("name: x\n")
    proc = flexid_cli(*command, "--runs-dir", "notes.txt", cwd=tmp_path)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "--runs-dir" in proc.stderr and "notes.txt is a file, not a folder of runs" in proc.stderr
    assert "Traceback" not in proc.stderr and (tmp_path / "notes.txt").read_text() == "not a folder\n"


def test_show_names_a_joint_shaper_once_with_its_modes():
    """kinds [lp, lp, lp] is one LP shaper for three modes (docs/shaping.md S6); `flexid show` printed
    'LP x LP x LP', three shapers in series, and no frequency. Closed-form kinds are one per mode."""
    from types import SimpleNamespace

    from flexid.control.shaping import shaper_text

    def modes(*pairs):
        return [SimpleNamespace(kind=k, frequency_hz=f) for k, f in pairs]

    assert shaper_text(modes(("lp", 13.25), ("lp", 34.83), ("lp", 63.5))) == "LP on 13.25, 34.83, 63.5 Hz"
    assert shaper_text(modes(("zvd", 13.25), ("zv", 34.83), ("zv", 63.5))) == \
        "ZVD at 13.25 Hz × ZV at 34.83 Hz × ZV at 63.5 Hz"
    assert shaper_text(modes(("lp", 13.25), ("zv", 34.83), ("lp", 63.5))) == "LP on 13.25, 63.5 Hz × ZV at 34.83 Hz"
