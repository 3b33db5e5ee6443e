"""``flexid ingest`` of a 1 000 000-sample, three-channel CSV against ``pandas.read_csv`` (C engine) of the same file.

The issue's budget: the whole ``flexid ingest`` command (a subprocess: interpreter start, imports,
parsing, checks, summary, figures and writing signals.mcap -- 1 000 000 JSON messages) at most 2x
the time pandas.read_csv takes to read the same file, both measured in this run, alternating,
best of ``REPEAT``. Also printed: the reader alone (flexid.ingest.read_recording, in-process) and
the stage body in-process, against the same baseline.

Run: ``.venv/bin/python benchmarks/bench_ingest.py`` (writes a ~70 MB CSV under a temporary folder).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

N = 1_000_000
REPEAT = 3
FLEXID = [sys.executable, "-m", "flexid"]
ENV = dict(os.environ, MPLBACKEND="Agg")

CONFIG = """name: bench
ingest:
  estimation:
    path: big.csv
    time: t
    channels:
      u: {column: u, unit: N m}
      y1: {column: y1, unit: m}
      y2: {column: y2, unit: rad}
identify: {input: u, output: y1, orders: [2]}
"""


def _write(folder: Path) -> Path:
    rng = np.random.default_rng(0)
    t = np.arange(N) * 1e-3
    u = np.repeat(rng.choice([-1.0, 1.0], size=N // 4), 4)
    y1 = np.convolve(u, [0.0, 0.2, 0.1], mode="full")[:N] + 1e-3 * rng.standard_normal(N)
    y2 = np.cumsum(u) * 1e-4 + 1e-4 * rng.standard_normal(N)
    path = folder / "big.csv"
    np.savetxt(path, np.column_stack([t, u, y1, y2]), delimiter=",", fmt="%.17g", header="t,u,y1,y2", comments="")
    (folder / "bench.yaml").write_text(CONFIG)
    return path


def _pandas(path: Path) -> float:
    import pandas as pd

    t0 = time.perf_counter()
    pd.read_csv(path, engine="c")
    return time.perf_counter() - t0


def _cli(folder: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([*FLEXID, "ingest", "bench.yaml", "--quiet"], cwd=folder, env=ENV, check=True)
    return time.perf_counter() - t0


def _reader(folder: Path) -> float:
    from flexid.ingest import read_recording
    from flexid.ingest.process import to_record
    from flexid.settings import load_config

    cfg, _ = load_config(folder / "bench.yaml")
    rec = cfg.ingest.estimation
    t0 = time.perf_counter()
    to_record(read_recording(folder / rec.path, rec, cfg.ingest.max_file_bytes), rec)
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = _write(folder)
        print(f"{path.stat().st_size / 1e6:.1f} MB, {N} rows x 4 columns (t + 3 channels)")
        base, cli, reader = [], [], []
        for _ in range(REPEAT):
            base.append(_pandas(path))
            cli.append(_cli(folder))
            reader.append(_reader(folder))
        b = min(base)
        print(f"pandas.read_csv (C engine):      {b:.3f} s (best of {REPEAT})")
        print(f"flexid ingest (CLI, everything): {min(cli):.3f} s  ratio {min(cli) / b:.2f} (budget 2.00)")
        print(f"reader + checks (in-process):    {min(reader):.3f} s  ratio {min(reader) / b:.2f}")


if __name__ == "__main__":
    main()
