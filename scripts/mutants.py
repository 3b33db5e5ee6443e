"""Mutation check of the core packages (``make mutants``; not part of ``make test`` or CI).

For each package, in a scratch copy of the project (the working tree is never touched), mutmut
mutates ``flexid/<package>/*.py`` and runs, for each mutant, the tests of that package's fast
subset that cover the mutated function. Each package gets a wall-clock budget; when it runs out
mutmut is interrupted and the mutants it reached are counted (mutmut tries the cheapest mutants
first, so a partial run covers the functions with the fastest tests). Prints a table per package
and writes ``<work>/summary.json`` and the surviving mutants' names to ``<work>/<package>/survivors.txt``
(``mutmut show NAME`` in ``<work>/<package>`` prints the diff of one).

Usage: python scripts/mutants.py [--minutes M] [--children C] [--work DIR] [PACKAGE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: the fast subset of tests run against each package's mutants (seconds, not minutes, per run)
TESTS = {
    "plant": ["tests/test_beam.py", "tests/test_disturbance.py"],
    "ident": ["tests/test_arx.py", "tests/test_sysid.py"],
    "control": ["tests/test_pid.py", "tests/test_pid_highorder.py", "tests/test_fdloop.py", "tests/test_metrics.py"],
    "optim": ["tests/test_ga.py", "tests/test_pso.py", "tests/test_de.py"],
}

STATUSES = ("killed", "survived", "timeout", "suspicious", "no tests", "skipped", "segfault", "not checked",
            "caught by type check")


def _config(package: str) -> str:
    tests = ", ".join(f'"{t}"' for t in TESTS[package])
    return (
        "\n[tool.mutmut]\n"
        'source_paths = ["flexid"]\n'
        f'only_mutate = ["flexid/{package}/*"]\n'
        f"pytest_add_cli_args_test_selection = [{tests}]\n"
        'pytest_add_cli_args = ["-p", "no:cacheprovider", "-m", "not slow", "-x", "-q"]\n'
    )


def _scratch(package: str, work: Path) -> Path:
    dest = work / package
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    shutil.copytree(ROOT / "flexid", dest / "flexid", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "tests", dest / "tests", ignore=shutil.ignore_patterns("__pycache__"))
    (dest / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text() + _config(package))
    return dest


def _results(cwd: Path) -> dict[str, str]:
    out = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=cwd,
                         capture_output=True, text=True).stdout
    found = {}
    for line in out.splitlines():
        m = re.match(r"\s*([\w.]+__mutmut_\d+): (.+)$", line)
        if m:
            found[m.group(1)] = m.group(2).strip()
    return found


def run_package(package: str, work: Path, minutes: float, children: int) -> dict:
    cwd = _scratch(package, work)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    t0 = time.monotonic()
    log = open(cwd / "mutmut.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "mutmut", "run", "--max-children", str(children)], cwd=cwd,
                            stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    try:
        proc.wait(timeout=minutes * 60)
        complete = True
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)  # mutmut stops its workers and keeps what it has
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        complete = False
    log.close()
    results = _results(cwd)
    counts = {s: sum(1 for v in results.values() if v == s) for s in STATUSES}
    checked = counts["killed"] + counts["survived"] + counts["timeout"] + counts["suspicious"] + counts["segfault"]
    survivors = sorted(k for k, v in results.items() if v == "survived")
    (cwd / "survivors.txt").write_text("".join(f"{s}\n" for s in survivors))
    return {
        "package": package, "tests": TESTS[package], "minutes": round((time.monotonic() - t0) / 60, 1),
        "complete": complete, "mutants": len(results), "checked": checked, **counts,
        # killed (timeouts count as killed: the mutant made the tests hang) over checked
        "score": round((counts["killed"] + counts["timeout"]) / checked, 3) if checked else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("packages", nargs="*", help=f"any of {', '.join(TESTS)} (default: all)")
    ap.add_argument("--minutes", type=float, default=float(os.environ.get("MUTANTS_MINUTES", 8)),
                    help="wall-clock budget per package (default 8, or $MUTANTS_MINUTES)")
    ap.add_argument("--children", type=int, default=2, help="parallel mutant runs (default 2)")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "flexid-mutants")
    args = ap.parse_args()
    unknown = sorted(set(args.packages) - set(TESTS))
    if unknown:
        ap.error(f"unknown package(s) {', '.join(unknown)}; allowed: {', '.join(TESTS)}")
    args.packages = args.packages or list(TESTS)
    args.work.mkdir(parents=True, exist_ok=True)
    rows = []
    for pkg in args.packages:
        print(f"mutants: {pkg} ({', '.join(TESTS[pkg])}), budget {args.minutes:g} min", flush=True)
        rows.append(run_package(pkg, args.work, args.minutes, args.children))
        r = rows[-1]
        print(f"  {r['checked']}/{r['mutants']} checked in {r['minutes']} min: killed {r['killed']}, "
              f"survived {r['survived']}, timeout {r['timeout']}, no tests {r['no tests']}, score {r['score']}"
              f"{'' if r['complete'] else ' (budget reached: partial)'}", flush=True)
    (args.work / "summary.json").write_text(json.dumps(rows, indent=2))
    print(f"mutants: -> {args.work}/summary.json; survivors in {args.work}/<package>/survivors.txt")


if __name__ == "__main__":
    main()
