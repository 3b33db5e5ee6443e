"""Imports follow use: ``flexid --help`` loads none of the numerical or plotting libraries, and a
stage command leaves matplotlib to the plot process (no timing here; the benchmark times them)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from flexid.plots.worker import fork_available
from tests.small_config import small_config

#: runs ``python -m flexid ARGS`` and notes, from an audit hook, which heavy libraries this process
#: (not its plot processes, which inherit the hook) imported, and the BLAS thread count numpy saw; the
#: CLI may end with ``os._exit``, so the notes are written to a file as they happen
PROBE = """
import os, runpy, sys
me, notes = os.getpid(), open("probe.txt", "w", buffering=1)
heavy = {"numpy", "scipy", "matplotlib", "pydantic", "mcap", "yaml"}

def note(event, args):
    if event == "import" and os.getpid() == me and args[0] in heavy:
        notes.write(f"{args[0]} {os.environ.get('OPENBLAS_NUM_THREADS')}\\n")

sys.addaudithook(note)
sys.argv = ["flexid", *ARGS]
runpy.run_module("flexid", run_name="__main__", alter_sys=True)
"""


def _probe(args, cwd, **env) -> tuple[int, dict[str, str]]:
    """Exit code of ``flexid ARGS`` and {heavy module it imported: OPENBLAS_NUM_THREADS when it did}."""
    out = subprocess.run([sys.executable, "-c", PROBE.replace("ARGS", repr(list(args)))], cwd=cwd, capture_output=True, text=True,
                         timeout=300, env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin", **env})
    lines = (cwd / "probe.txt").read_text().splitlines()
    return out.returncode, dict(line.split(" ", 1) for line in lines)


def test_the_cli_sets_one_blas_thread_before_numpy_is_loaded(tmp_path):
    """Import of the CLI loads no numpy, and ``main`` sets OPENBLAS_NUM_THREADS=1 unless the user set a thread count."""
    (tmp_path / "s.yaml").write_text(small_config("s", 1, ""))
    args = ["simulate", "s.yaml", "--runs-dir", "out", "-q"]
    out = subprocess.run([sys.executable, "-c", "import sys, flexid.cli; print(sorted(m for m in ('numpy', 'scipy') "
                          "if m in sys.modules))"], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.stdout.strip() == "[]", out.stderr
    assert _probe(args, tmp_path)[1]["numpy"] == "1"
    assert _probe(args, tmp_path, OPENBLAS_NUM_THREADS="3")[1]["numpy"] == "3"
    assert _probe(args, tmp_path, OMP_NUM_THREADS="2")[1]["numpy"] == "None"  # a choice of the user's, left to OpenBLAS


@pytest.mark.parametrize("users, seen", [(None, "__all__"), ("", ""), ("logfire", "logfire")])
def test_the_cli_turns_pydantic_plugins_off_unless_the_user_set_the_switch(tmp_path, users, seen):
    code = ("import os, sys\nfrom flexid.cli import main\nsys.argv = ['flexid', '--version']\ntry:\n    main()\n"
            "except SystemExit:\n    pass\nprint(repr(os.environ.get('PYDANTIC_DISABLE_PLUGINS')))")
    env = {"PATH": "/usr/bin:/bin", **({} if users is None else {"PYDANTIC_DISABLE_PLUGINS": users})}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=tmp_path, env=env)
    from flexid import __version__

    assert out.stdout.splitlines() == [f"flexid {__version__}", repr(seen)], out.stderr


def test_single_threaded_blas_leaves_a_users_choice_alone():
    from flexid.threads import BLAS_THREAD_VARIABLES, single_threaded_blas

    env = {"HOME": "/x"}
    assert single_threaded_blas(env) is True
    assert env == {"HOME": "/x", **{name: "1" for name in BLAS_THREAD_VARIABLES}}
    for name in BLAS_THREAD_VARIABLES:
        env = {name: "4"}
        assert single_threaded_blas(env) is False and env == {name: "4"}


def test_help_imports_no_heavy_library(tmp_path):
    code, mods = _probe(["--help"], tmp_path)
    assert code == 0 and mods == {}


@pytest.mark.skipif(not fork_available(), reason="without fork the figures are drawn in-process")
def test_a_stage_leaves_matplotlib_to_the_plot_process(tmp_path):
    (tmp_path / "s.yaml").write_text(small_config("s", 1, ""))
    code, mods = _probe(["simulate", "s.yaml", "--runs-dir", "out", "-q"], tmp_path)
    assert code == 0
    assert "numpy" in mods and "matplotlib" not in mods
    assert sorted(p.name for p in (tmp_path / "out" / "s" / "simulate" / "plots").iterdir())  # figures were drawn


def test_the_sweep_help_shows_the_grid_syntax_whole():
    """rich reads [values] as markup and drops it unless escaped."""
    import os
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "flexid", "sweep", "--help"], capture_output=True, text=True,
                         env={**os.environ, "COLUMNS": "200"}, timeout=60).stdout
    assert "{dotted.key: [values]}" in out
    out = subprocess.run([sys.executable, "-m", "flexid", "show", "--help"], capture_output=True, text=True,
                         env={**os.environ, "COLUMNS": "200"}, timeout=60).stdout
    assert "lines end in [stale] or [failed])" in out


@pytest.mark.parametrize("argv", [["-h"], ["simulate", "-h"], ["run", "-h"]])
def test_dash_h_prints_the_help_like_dash_dash_help(argv):
    import os
    import subprocess
    import sys

    def out(args):
        p = subprocess.run([sys.executable, "-m", "flexid", *args], capture_output=True, text=True, timeout=60,
                           env={**os.environ, "COLUMNS": "120"})
        return p.returncode, p.stdout

    assert out(argv) == out([a if a != "-h" else "--help" for a in argv])
    assert out(argv)[0] == 0 and "Usage:" in out(argv)[1]


def _usage_line(text: str) -> str:
    return next(line.strip() for line in text.splitlines() if "Usage:" in line)


def test_every_usage_line_names_the_argument_as_the_docs_do():
    """``flexid ingest [OPTIONS] CONFIG`` as README.md writes it, in the help and when the argument is missing
    (not typer's ``{config}``, which reads like a set of allowed values)."""
    import typer
    from typer.testing import CliRunner

    from flexid.cli import app

    runner = CliRunner()
    commands = typer.main.get_command(app).commands
    arguments = {"sweep": "SWEEP_FILE", "runs": None}
    assert {"ingest", "simulate", "identify", "run", "export", "show", "sweep"} <= set(commands)
    for name in commands:
        arg = arguments.get(name, "CONFIG")
        expected = f"Usage: flexid {name} [OPTIONS]" + (f" {arg}" if arg else "")
        helped = runner.invoke(app, [name, "--help"], env={"COLUMNS": "120"})
        assert helped.exit_code == 0 and _usage_line(helped.output) == expected, helped.output
        if arg:
            missing = runner.invoke(app, [name], env={"COLUMNS": "120"})
            assert missing.exit_code == 2 and _usage_line(missing.output) == expected, missing.output
            assert f"Missing argument '{arg}'" in missing.output


def test_the_figure_modules_leave_the_optimiser_registry_to_the_stage():
    """The plot processes' fork server imports every figure module; none imports pydantic (the optimiser registry,
    ~40 ms of the server's start): a stage passes its optimisers' look (:class:`flexid.plots.style.Palette`)."""
    import pkgutil

    import flexid.plots

    modules = [f"flexid.plots.{m.name}" for m in pkgutil.iter_modules(flexid.plots.__path__)]
    assert {"flexid.plots.tune", "flexid.plots.evaluate", "flexid.plots.shaping"} <= set(modules)
    out = subprocess.run([sys.executable, "-c", f"import importlib, sys\nfor m in {modules!r}: importlib.import_module(m)\n"
                          "print(sorted(m for m in ('pydantic', 'flexid.optim', 'scipy') if m in sys.modules))"],
                         capture_output=True, text=True, timeout=120, env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
