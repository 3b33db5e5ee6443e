"""``make reproduce`` speed (issue 5): both shipped configs end to end, per-stage breakdown.

1. ``flexid run --force`` on ``configs/paper.yaml`` and ``configs/recommended.yaml`` into a
   temporary runs folder, as subprocesses (interpreter start and imports included): wall time
   per config and per stage (from each stage's manifest ``wall_time_s``) against the 3-minute
   budget of the issue. The bare ``python -c "import flexid.cli"`` time is measured in the
   same run as the floor a CLI call cannot go below.
2. The FD closed loop of the evaluate stage (paper beam, 42 states + 2 controller states):
   :func:`flexid.fdloop.simulate_lti` (block-lifted, exact) against the per-sample loop it
   replaces (baseline, measured in the same run on 20 000 steps), and the paper's 500 000-step
   horizon with the fast method.

Run: ``.venv/bin/python benchmarks/bench_reproduce.py`` (about two to three minutes).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, MPLBACKEND="Agg")
BUDGET_S = 180.0
STAGES = ("simulate", "identify", "tune", "evaluate")


def _wall(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return time.perf_counter() - t


def reproduce() -> None:
    floor = min(_wall([sys.executable, "-c", "import flexid.cli"]) for _ in range(3))
    print(f"import flexid.cli (floor per CLI call): {floor:.2f} s")
    total = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for cfg in ("configs/paper.yaml", "configs/recommended.yaml"):
            wall = _wall([sys.executable, "-m", "flexid", "run", cfg, "--runs-dir", tmp, "--force", "--quiet"])
            total += wall
            name = Path(cfg).stem
            parts = []
            for stage in STAGES:
                m = json.loads((Path(tmp) / name / stage / "manifest.json").read_text())
                parts.append(f"{stage} {m['wall_time_s']:.1f} s")
            print(f"{cfg}: {wall:.1f} s wall ({', '.join(parts)})")
            rep = json.loads((Path(tmp) / name / "evaluate" / "report.json").read_text())
            stable = {f"{o}/{p}": rep["controllers"][o][p]["stable"] for o in rep["controllers"] for p in rep["plants"]}
            print(f"    stable: {stable}")
    print(f"make reproduce (both configs): {total:.1f} s = {total / BUDGET_S:.2f} x the {BUDGET_S:.0f} s budget")


def fd_loop() -> None:
    from flexid.control.loops import build_fd_loop, simulate_fd_loop
    from flexid.plant.beam import BeamProperties, build_fd_model

    E, W, TH, RHO, L = 71e9, 0.019008, 0.0032004, 2710.0, 0.9
    props = BeamProperties(L, E * W * TH**3 / 12, RHO * W * TH, 5.8598e-4)
    ss = build_fd_model(props, 20, 2e-5, 0.01).state_space()
    loop = build_fd_loop(ss.A, ss.B, ss.C, fd_time_step=2e-5, hold=1, kp=1.0, ki=0.2, kd=0.3, N=10.0, u_scale=0.3, y_scale=0.6)
    K = 20000
    r = np.ones(K)
    # baseline: the per-sample recursion of the same augmented system
    t = time.perf_counter()
    x = np.zeros(loop.A.shape[0])
    C = loop.outputs["y"][0]
    y_ref = np.empty(K)
    Bu = loop.B[:, 0]
    for j in range(K):
        y_ref[j] = C @ x
        x = loop.A @ x + Bu
    t_loop = time.perf_counter() - t
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        resp = simulate_fd_loop(loop, r)
        best = min(best, time.perf_counter() - t)
    err = float(np.max(np.abs(resp.y - y_ref)))
    print(f"FD loop, {K} steps: per-sample loop {t_loop:.3f} s, block-lifted {best:.4f} s "
          f"(all 6 outputs) = {t_loop / best:.0f}x faster; max |difference| {err:.1e}")
    K = 500000
    t = time.perf_counter()
    simulate_fd_loop(loop, np.ones(K), np.ones(K))
    print(f"FD loop, paper horizon {K} steps (10 s at 20 us): {time.perf_counter() - t:.3f} s "
          f"(per-sample loop extrapolated: {t_loop * K / 20000:.1f} s)")


if __name__ == "__main__":
    fd_loop()
    reproduce()
