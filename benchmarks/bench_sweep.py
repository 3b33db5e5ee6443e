"""Speed of ``flexid sweep`` (issue 9): one 16-point sweep on a local dask cluster of 1 worker
process and of 2, in the same run.

The points are the shared small test beam (6 FD sections, 2 s at 0.2 ms, ARX orders 2 and 4 at
1 ms) with a GA and a PSO of 20 × 20 and the FD evaluation, over 16 seeds: each point is a full
four-stage run of a few seconds, so the figures show the cost of the scheduling around it.
Printed per cluster size: wall time of the whole sweep and of its phases (cluster start, points,
aggregation), the sum of the points' own wall times (measured inside the workers), and the
scheduler overhead per point = (points phase × workers − Σ point wall) / points, i.e. the
worker-seconds per point not spent running a point. Then the speed-up of 2 workers over 1
(target ≥ 1.6× on 2 cores), on the points phase and on the whole sweep, and a check that both
sweeps wrote the same rows. The share of a core each worker got (Σ point CPU time / (points
phase × workers)) tells a scheduling loss from a machine shared with other work.

Usage: python benchmarks/bench_sweep.py [POINTS]
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from flexid.sweep import load_sweep, run_sweep  # noqa: E402
from tests.small_config import small_config  # noqa: E402

BASE = small_config("bench", 1, """
tune:
  filter_coefficient: 10.0
  horizon: 5.0
  bounds: {kp: [0, 5], ki: [0, 2], kd: [0, 1]}
  ga: {population: 20, generations: 20}
  pso: {particles: 20, iterations: 20}
evaluate:
  plants: [model, fd]
""")


def one(tmp: Path, sweep_file: Path, workers: int) -> tuple[dict, list]:
    t0 = time.perf_counter()
    out = run_sweep(load_sweep(sweep_file), tmp / f"w{workers}", workers=workers, quiet=True)
    wall = time.perf_counter() - t0
    if out.exit_code != 0:
        raise SystemExit(f"sweep on {workers} worker(s) failed: {[p.error for p in out.points if p.error]}")
    compute = sum(p.wall_time for p in out.points)
    cpu = sum(p.cpu_time for p in out.points)
    n = len(out.points)
    t = out.timings
    overhead = (t["points"] * t["workers"] - compute) / n
    print(f"{workers} worker(s): wall {wall:6.1f} s (cluster start {t['cluster']:.1f} s, points {t['points']:.1f} s, "
          f"aggregate {t['aggregate']:.1f} s); Σ point wall {compute:.1f} s ({compute / n:.2f} s per point); "
          f"scheduler overhead {overhead:.3f} s per point; workers got {cpu / (t['points'] * t['workers']):.0%} "
          f"of a core each (Σ point CPU {cpu:.1f} s)", flush=True)
    rows = json.loads((out.root / "summary.json").read_text())["rows"]
    return {"wall": wall, **t, "compute": compute}, rows


def main() -> None:
    points = int(sys.argv[1]) if len(sys.argv) > 1 else 16
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as d:
        tmp = Path(d)
        (tmp / "bench.yaml").write_text(BASE)
        sweep_file = tmp / "bench_sweep.yaml"
        sweep_file.write_text(f"name: bench\nbase: bench.yaml\ngrid:\n  seed: {list(range(1, points + 1))}\n")
        print(f"{points}-point sweep of the small test beam (GA and PSO 20 x 20, model + FD evaluation)")
        r1, rows1 = one(tmp, sweep_file, 1)
        r2, rows2 = one(tmp, sweep_file, 2)
        print(f"speed-up 2 workers / 1: points phase {r1['points'] / r2['points']:.2f}x, "
              f"whole sweep {r1['wall'] / r2['wall']:.2f}x (target >= 1.6x)")
        print(f"rows identical on 1 and 2 workers: {rows1 == rows2}")


if __name__ == "__main__":
    main()
