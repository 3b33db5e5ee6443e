"""What a stage costs beyond its work (issue 11): each CLI command against a reference process,
and ``flexid run --force`` against the code before the issue, all measured in one run.

Reference: ``benchmarks/reference_fd_loop.py`` in a fresh interpreter (Python importing numpy
and stepping the paper's FD scheme, 20 sections, 137 686 steps, one numpy product per step).

Commands, each a fresh process on ``configs/paper.yaml`` in a temporary runs folder, with
``--quiet`` and ``MPLBACKEND=Agg``: ``flexid simulate``, ``identify``, ``tune``, ``evaluate``
(in that order, each on the previous one's artifacts), ``flexid --help`` and
``flexid run configs/paper.yaml --force``.

Before/after: the commit before the issue (``BASELINE``, override with ``--baseline REV``) is
exported with ``git archive`` into a temporary folder and run with this checkout's virtualenv
(``PYTHONPATH`` puts its ``flexid`` first; the dependencies are the same), so both versions
see the same interpreter, libraries and machine load. A round runs the reference, then each command
of both versions side by side (baseline then HEAD, HEAD then baseline in the next round); each
figure of the tables is the best of ``--repeats`` rounds (default 3), the least disturbed by
other load, and the before/after comparison is the median over the rounds of each pair's ratio
(the two ran one after the other, so a slow spell of the machine slows both). Wall time is what the targets are about; CPU time (user + system of the command and
of every process it started, the plot processes and their fork server included) is printed beside it: the work done,
which the load of other processes changes much less than the wall time. Targets of the issue: simulate, identify, tune ≤ 1.5 × reference; evaluate ≤ 2 ×;
``--help`` ≤ 0.3 s; ``run --force`` ≥ 2 × faster than the baseline. Both trees are byte-compiled
(``compileall``) before the first round, as an installed package is, so neither pays for compiling
its modules in every process (which ``PYTHONDONTWRITEBYTECODE=1`` would otherwise cause).

Run: ``make bench`` (all benchmarks) or ``.venv/bin/python benchmarks/bench_overhead.py
[--repeats N] [--baseline REV]``; about 2 minutes per round on an idle 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import suppress
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE = "6f911f4"  # the layout refactor, the last commit before issue 11
STAGES = ("simulate", "identify", "tune", "evaluate")
TARGETS = {"simulate": 1.5, "identify": 1.5, "tune": 1.5, "evaluate": 2.0}
HELP_TARGET_S = 0.3
RUN_SPEEDUP_TARGET = 2.0
#: issue 20: each command's time at most 10 % above the baseline's in the same run
PAIRED_BOUND = 1.10


def _adopt_orphans() -> None:
    """Make this process the child subreaper (Linux ``prctl(PR_SET_CHILD_SUBREAPER)``): a process a command
    leaves behind (the plot processes' fork server ends just after the command) becomes this process's
    child, so that :func:`_wall` waits for it and counts its CPU; elsewhere a no-op (its CPU goes uncounted)."""
    import ctypes

    with suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # 36: PR_SET_CHILD_SUBREAPER


def _wall(cmd: list[str], cwd: Path, env: dict) -> tuple[float, float]:
    """Wall time of the command, and CPU time (user + system) of the command and of every process it started
    (the plot processes and their fork server: :func:`_adopt_orphans`), each waited for before the next command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    done = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wall = time.perf_counter() - t
    with suppress(ChildProcessError):
        while True:  # what the command left (adopted): its CPU is counted once it is reaped
            os.waitpid(-1, 0)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} (in {cwd}) exited {done.returncode}:\n{done.stderr.decode()[-2000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _export(rev: str, dest: Path) -> bool:
    archive = subprocess.run(["git", "archive", "--format=tar", rev], cwd=ROOT, capture_output=True)
    if archive.returncode != 0:
        print(f"baseline {rev}: not in this clone ({archive.stderr.decode().strip()}); before/after skipped")
        return False
    dest.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    return True


def _version(name: str, src: Path, tmp: Path) -> dict:
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(src))
    env.pop("FLEXID_PLOT_PROCESS", None)
    # bytecode for both trees, as an installed package has it: without it, under
    # PYTHONDONTWRITEBYTECODE=1 every command would compile flexid's modules again
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(src / "flexid")], check=True)
    where = subprocess.run([sys.executable, "-c", "import flexid, sys; print(flexid.__file__)"], cwd=src, env=env,
                           capture_output=True, text=True, check=True).stdout.strip()
    if not where.startswith(str(src)):
        raise SystemExit(f"{name}: imports flexid from {where}, not from {src}")
    return {"name": name, "src": src, "env": env, "runs": tmp / f"runs-{name}"}


def _commands(v: dict) -> dict[str, list[str]]:
    """The commands of a round, in their order (each stage on the previous one's artifacts)."""
    flexid = [sys.executable, "-m", "flexid"]
    runs = ["--runs-dir", str(v["runs"])]
    return {**{stage: flexid + [stage, "configs/paper.yaml", *runs, "--quiet"] for stage in STAGES},
            "--help": flexid + ["--help"],
            "run --force": flexid + ["run", "configs/paper.yaml", *runs, "--force", "--quiet"]}


def _round(versions: list[dict], r: int) -> dict[tuple[str, str], tuple[float, float]]:
    """One round: each command of every version, the versions side by side command by command (their order
    swapped every other round), so that a slow spell of the machine falls on both of a pair, not on one version's
    whole block of commands."""
    out = {}
    commands = [_commands(v) for v in versions]
    order = list(range(len(versions)))[::(-1) ** r]
    for key in commands[0]:
        for i in order:
            out[(versions[i]["name"], key)] = _wall(commands[i][key], versions[i]["src"], versions[i]["env"])
    return out


def _paired(rounds: list[dict], before: str, after: str, key: str) -> list[float]:
    """``after``'s wall time over ``before``'s for ``key``, round by round (the pairs ran one after the other)."""
    return sorted(r[(after, key)][0] / r[(before, key)][0] for r in rounds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline", default=BASELINE)
    args = ap.parse_args()
    _adopt_orphans()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (figures are noisy above ~1)")
    with tempfile.TemporaryDirectory(prefix="flexid-bench-") as tmp_:
        tmp = Path(tmp_)
        versions = []
        if _export(args.baseline, tmp / "baseline"):
            versions.append(_version(f"before ({args.baseline})", tmp / "baseline", tmp))
        versions.append(_version("HEAD", ROOT, tmp))
        ref_env = dict(os.environ)
        inf = (float("inf"), float("inf"))
        best: dict = {"reference": inf}
        rounds = []
        for r in range(args.repeats):
            ref_run = _wall([sys.executable, str(ROOT / "benchmarks" / "reference_fd_loop.py")], ROOT, ref_env)
            best["reference"] = tuple(map(min, best["reference"], ref_run))  # best wall and best CPU, each
            rounds.append(_round(versions, r))
            for key, wall in rounds[-1].items():
                best[key] = tuple(map(min, best.get(key, inf), wall))
            print(f"  round {r + 1}/{args.repeats} done (load {os.getloadavg()[0]:.2f})", flush=True)
    ref, ref_cpu = best["reference"]
    print(f"\nreference process (numpy + per-sample FD loop, 137 686 steps): {ref:.2f} s wall, {ref_cpu:.2f} s CPU, "
          f"best of {args.repeats}")
    print("wall: the figure the targets are about; CPU (user + system, plot processes included): the work done, which "
          "load changes less")
    names = [v["name"] for v in versions]
    head = "| command | " + " | ".join(f"{n}: wall s (× ref) | CPU s (× ref)" for n in names) + " | target |"
    print(head)
    print("|" + "---|" * (1 + 2 * len(names) + 1))
    for key in (*STAGES, "--help", "run --force"):
        cells = []
        for n in names:
            t, c = best[(n, key)]
            cells.append(f"{t:.2f} ({t / ref:.2f}) | {c:.2f} ({c / ref_cpu:.2f})")
        target = (f"≤ {TARGETS[key]} × ref" if key in TARGETS else f"≤ {HELP_TARGET_S} s" if key == "--help"
                  else f"≥ {RUN_SPEEDUP_TARGET}× faster than before")
        print(f"| flexid {key} | " + " | ".join(cells) + f" | {target} |")
    if len(names) == 2:
        before, after = best[(names[0], "run --force")][0], best[(names[1], "run --force")][0]
        print(f"\nrun --force: {before:.2f} s before, {after:.2f} s now = {before / after:.2f}x faster "
              f"(target ≥ {RUN_SPEEDUP_TARGET}x)")
        print(f"\nHEAD against {names[0]}, paired: each round's HEAD wall time over the one run just before or after it "
              f"(the machine's speed drifts by ±10 % within a minute, which a best-of-{args.repeats} ratio of two "
              f"blocks of commands takes for a difference); issue 20's bound: median ≤ {PAIRED_BOUND:.2f}")
        print("| command | paired ratio, median | range | within the bound |")
        print("|---|---|---|---|")
        for key in (*STAGES, "--help", "run --force"):
            ratios = _paired(rounds, names[0], names[1], key)
            median = statistics.median(ratios)
            print(f"| flexid {key} | {median:.3f} | {ratios[0]:.3f}–{ratios[-1]:.3f} | "
                  f"{'yes' if median <= PAIRED_BOUND else 'no'} |")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
