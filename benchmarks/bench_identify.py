"""Identify-stage speed and RLS speed/accuracy against sysidentpy (issue 3).

1. ``flexid identify configs/paper.yaml`` end to end (68 843 estimation samples, orders 2, 4,
   6, 8): wall time of the CLI as a subprocess (interpreter start and imports included) and
   of the stage body in-process, against the 3 s budget; the bare import time is measured
   in the same run as the baseline it cannot go below.
2. The RLS estimate (flexid.arx.rls, with its 1 000-point trajectory, as in the stage) against sysidentpy's
   RecursiveLeastSquares (a sequential covariance-form loop) on the same ARX(2,2) problem of
   70 000 rows, same γ and P(0); speed ratio and agreement of the two estimates. Also the
   agreement on the paper's 20 µs FD data (nearly collinear regressors) and with γ < 1.

3. ``flexid identify configs/recommended.yaml`` (the engineering path of issue 14: a 6 s PRBS record
   and a 3 s validation experiment, A = Δ²A′, exact RLS) against the 0.1 recommended config
   (tests/data/v0_1/recommended.yaml: 3 s bang-bang, plain ARX) as the baseline, both measured in
   this run, alternating, as CLI subprocesses; the issue's budget is a ratio of at most 1.5.

Run: ``.venv/bin/python benchmarks/bench_identify.py`` (a few seconds of simulate set-up first).
"""

from __future__ import annotations

import contextlib
import io
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FLEXID = [sys.executable, "-m", "flexid"]
ENV = dict(os.environ, MPLBACKEND="Agg")


def _wall(cmd: list[str], repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        out.append(time.perf_counter() - t)
    return out


def bench_stage(runs: Path) -> None:
    print("-- identify stage, configs/paper.yaml (137 686 samples, orders 2 4 6 8)")
    subprocess.run(FLEXID + ["simulate", "configs/paper.yaml", "--runs-dir", str(runs), "-q"], check=True, cwd=ROOT, env=ENV)
    imports = _wall([sys.executable, "-c", "import flexid.cli, flexid.stages.identify, flexid.plots.identify"], 3)
    cli = _wall(FLEXID + ["identify", "configs/paper.yaml", "--runs-dir", str(runs), "-q"], 3)

    from flexid.cli import _context
    from flexid.stages import identify

    ctx = _context(Path("configs/paper.yaml"), runs, True)
    inproc = []
    for i in range(3):
        t = time.perf_counter()
        with contextlib.redirect_stderr(sys.stderr if i == 0 else io.StringIO()):  # the stage's warnings once
            identify.run(ctx)
        inproc.append(time.perf_counter() - t)
    print(f"   CLI wall (subprocess, incl. start-up): min {min(cli):.3f} s, median {statistics.median(cli):.3f} s")
    print(f"   stage body in-process:                min {min(inproc):.3f} s, median {statistics.median(inproc):.3f} s")
    print(f"   baseline: interpreter + imports alone: min {min(imports):.3f} s")
    heavy = subprocess.run(
        [sys.executable, "-c", "import sys, flexid.cli, flexid.stages.identify, flexid.plots.identify; "
         "print(' '.join(m for m in ('scipy.signal', 'scipy.stats') if m in sys.modules) or 'none')"],
        check=True, cwd=ROOT, env=ENV, capture_output=True, text=True).stdout.strip()
    print(f"   heavy modules imported by the identify path (scipy.signal/scipy.stats, ~0.55 s): {heavy}")
    print(f"   budget 3 s: CLI min / budget = {min(cli) / 3.0:.2f}  ({'PASS' if min(cli) < 3.0 else 'FAIL'})")


def _arx22(n: int, seed: int = 0):
    from flexid.ident.arx import ArxModel, regressors, simulate

    rng = np.random.default_rng(seed)
    true = ArxModel([-1.5, 0.7], [1.0, 0.5], 1.0)
    u = rng.standard_normal(n + 2)
    e = 0.1 * rng.standard_normal(n + 2)
    y = simulate(true, u) + simulate(ArxModel(true.a, [1.0], 1.0, nk=0), e)
    return regressors(u, y, 2, 2)[:2]


def _compare(phi, target, lam: float, delta: float, label: str, repeat_ours: int = 5, repeat_ref: int = 2) -> None:
    from sysidentpy.parameter_estimation.estimators import RecursiveLeastSquares

    from flexid.ident.arx import rls

    # sysidentpy's loop starts at row 2 (it reserves the first rows for lags): feed both the same rows
    ours_t, ref_t = [], []
    for _ in range(repeat_ours):
        t = time.perf_counter()
        ours = rls(phi[2:], target[2:], lam, 1.0 / delta, snapshots=1000)
        ours_t.append(time.perf_counter() - t)
    for _ in range(repeat_ref):
        est = RecursiveLeastSquares(lam=lam, delta=delta)
        t = time.perf_counter()
        ref = est.optimize(phi, target.reshape(-1, 1)).ravel()
        ref_t.append(time.perf_counter() - t)
    ls = np.linalg.lstsq(phi[2:], target[2:], rcond=None)[0]
    rel = np.linalg.norm(ours.theta - ref) / np.linalg.norm(ref)
    rel_ls_ours = np.linalg.norm(ours.theta - ls) / np.linalg.norm(ls)
    rel_ls_ref = np.linalg.norm(ref - ls) / np.linalg.norm(ls)
    print(f"-- {label}: {phi.shape[0]} rows, γ = {lam}, P(0) = {1 / delta:g}·I")
    print(f"   flexid.arx.rls (with 1000-point trajectory): min {min(ours_t) * 1e3:.1f} ms")
    print(f"   sysidentpy RecursiveLeastSquares:            min {min(ref_t) * 1e3:.1f} ms")
    print(f"   speed-up {min(ref_t) / min(ours_t):.1f}x   |flexid − sysidentpy| / |sysidentpy| = {rel:.2e}"
          + (f"  ({'PASS' if rel < 1e-6 else 'FAIL'} 1e-6)" if lam == 1.0 else ""))
    if lam == 1.0:
        print(f"   vs numpy lstsq: flexid {rel_ls_ours:.2e}, sysidentpy {rel_ls_ref:.2e}")


def bench_rls(runs: Path) -> None:
    phi, target = _arx22(70_000)
    _compare(phi, target, 1.0, 1e-6, "RLS, synthetic ARX(2,2) with white equation noise")
    _compare(phi, target, 0.999, 1e-6, "RLS with forgetting, same data", repeat_ref=1)

    # the paper's data: 20 µs FD samples, normalised, first half (what the stage estimates on)
    from flexid.ident.arx import regressors
    from flexid.store.mcap import McapSource, read_signals

    sig = read_signals(McapSource(runs / "paper" / "simulate" / "signals.mcap"), "/signals")
    u = sig["torque"] / np.max(np.abs(sig["torque"]))
    y = sig["tip_displacement"] / np.max(np.abs(sig["tip_displacement"]))
    n = y.size // 2
    phi, target, _ = regressors(u[:n], y[:n], 2, 2)
    print(f"   (paper data ARX(2,2): cond(Φ) = {np.linalg.cond(phi):.2e})")
    _compare(phi, target, 1.0, 1e-6, "RLS, paper FD data at 20 µs (ill-conditioned)", repeat_ref=1)


#: the code before issue 14 (0.1.0, the commit tests/test_regression_v01.py pins); override with FLEXID_BASELINE_REV
BASELINE_REV = os.environ.get("FLEXID_BASELINE_REV", "7fb74b4")


def bench_recommended(runs: Path, repeat: int = 3) -> None:
    print(f"-- identify configs/recommended.yaml vs the 0.1 recommended config on the code at {BASELINE_REV} (same run)")
    old_tree = runs.parent / "baseline_code"
    old_tree.mkdir()
    archive = subprocess.run(["git", "archive", BASELINE_REV, "flexid"], cwd=ROOT, check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(old_tree)], input=archive, check=True)
    old_env = dict(ENV, PYTHONPATH=str(old_tree))  # the old package shadows the installed one
    base = runs.parent / "baseline.yaml"
    base.write_text((ROOT / "tests" / "data" / "v0_1" / "recommended.yaml").read_text()
                    .replace("name: recommended", "name: baseline_v01"))
    old_runs = runs.parent / "old_runs"
    subprocess.run(FLEXID + ["simulate", str(base), "--runs-dir", str(old_runs), "-q"], check=True, cwd=ROOT, env=old_env)
    for cfg in (base, ROOT / "configs" / "recommended.yaml"):
        subprocess.run(FLEXID + ["simulate", str(cfg), "--runs-dir", str(runs), "-q"], check=True, cwd=ROOT, env=ENV)

    def once(cfg, where, env):
        t = time.perf_counter()
        subprocess.run(FLEXID + ["identify", str(cfg), "--runs-dir", str(where), "-q"], check=True, cwd=ROOT, env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - t

    old, same, new = [], [], []
    for _ in range(repeat):  # alternate, so a change in the machine's load hits all three
        old.append(once(base, old_runs, old_env))
        same.append(once(base, runs, ENV))
        new.append(once(ROOT / "configs" / "recommended.yaml", runs, ENV))
    ratio = min(new) / min(old)
    print(f"   baseline: 0.1 recommended on the old code: min {min(old):.3f} s, median {statistics.median(old):.3f} s")
    print(f"   0.1 recommended on this code:              min {min(same):.3f} s, median {statistics.median(same):.3f} s")
    print(f"   recommended on this code:                  min {min(new):.3f} s, median {statistics.median(new):.3f} s")
    print(f"   ratio recommended / baseline: min/min {ratio:.2f}, median/median "
          f"{statistics.median(new) / statistics.median(old):.2f}  (budget 1.5: {'PASS' if ratio <= 1.5 else 'FAIL'})")


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp) / "runs"
        bench_recommended(runs)
        bench_stage(runs)
        bench_rls(runs)
