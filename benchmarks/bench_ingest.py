"""``flexid ingest`` of a 1 000 000-sample, three-channel CSV against ``pandas.read_csv`` (C engine) of the same file.

The issue's budget: ``flexid ingest`` at most 2x the time pandas.read_csv takes to read the same
file, both measured in this run. **Both sides are whole processes** of the same interpreter:

* baseline: ``python -c "import pandas; pandas.read_csv(PATH, engine='c')"``;
* flexid: ``python -m flexid ingest bench.yaml --quiet`` (interpreter start, imports, parsing,
  checks, summary and spectra, the figures in the plot process, signals.mcap, the manifest and
  the commit), each time into an empty runs folder.

Whole processes, because that is what a user compares: a command against the script that reads
the file; in-process timing would charge pandas nothing for its import and flexid nothing for
its own (typer, pydantic, mcap, matplotlib in the plot process). The two alternate, best of
``REPEAT`` each. Printed for information, in-process and against an in-process read_csv: the
reader alone (flexid.ingest.read_recording + to_record) and the stage's steps.

The machine's load average is printed before and after, and beside each wall time the CPU time
(user + system) of the process and the processes it waited for (flexid's plot process): on an idle
machine flexid's figures are drawn on the second core while it writes signals.mcap, so its wall
time is below its CPU time; on a loaded one every process gets a share of a core and the wall
ratio tends to the CPU ratio.

Run: ``.venv/bin/python benchmarks/bench_ingest.py`` (writes a ~62 MB CSV under a temporary folder).
``--against PYTHON`` (e.g. another checkout's ``.venv/bin/python``) times that interpreter's
``flexid ingest`` too, alternating with this one's in the same rounds: an A/B of two versions
against the same pandas processes, medians beside the best (a loaded machine spreads the runs).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

N = 1_000_000
REPEAT = 3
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


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(cmd: list[str], cwd: Path) -> tuple[float, float]:
    """(wall s, CPU s of the process and its waited-for children)."""
    c0, t0 = _cpu(), time.perf_counter()
    subprocess.run(cmd, cwd=cwd, env=ENV, check=True)
    return time.perf_counter() - t0, _cpu() - c0


def _pandas_process(path: Path) -> tuple[float, float]:
    return _timed([sys.executable, "-c", f"import pandas; pandas.read_csv({str(path)!r}, engine='c')"], path.parent)


def _cli(folder: Path, python: str = sys.executable) -> tuple[float, float]:
    shutil.rmtree(folder / "runs", ignore_errors=True)
    return _timed([python, "-m", "flexid", "ingest", "bench.yaml", "--quiet"], folder)


def _pandas_in_process(path: Path) -> float:
    import pandas as pd

    t0 = time.perf_counter()
    pd.read_csv(path, engine="c")
    return time.perf_counter() - t0


def _steps(folder: Path) -> dict[str, float]:
    """The stage's steps in this process (no plot process): reader, checks, summary and spectra, MCAP, and
    the MCAP's record read back as identify reads it (``read_signals``)."""
    from flexid.ingest import analysis, read_recording
    from flexid.ingest.process import detrended, to_record
    from flexid.settings import load_config
    from flexid.store.mcap import McapArtifact, McapSource, read_signals, write_signals

    cfg, _ = load_config(folder / "bench.yaml")
    rec = cfg.ingest.estimation
    marks = [time.perf_counter()]
    raw = read_recording(folder / rec.path, rec, cfg.ingest.max_file_bytes)
    marks.append(time.perf_counter())
    record = detrended(to_record(raw, rec), cfg.ingest.detrend)
    marks.append(time.perf_counter())
    for name, x in record.channels.items():
        analysis.channel_stats(x, name == "u")
    spec = analysis.spectra(record.channels, "u", record.sample_time)
    analysis.excited_band(spec.f, spec.psd["u"])
    marks.append(time.perf_counter())
    with open(folder / "steps.mcap", "wb") as f:
        artifact = McapArtifact(f, stage="ingest", config_text=CONFIG, config_sha256="0" * 64)
        write_signals(artifact, "/signals", "Signals", {"t": record.t, **record.channels}, record.sample_time)
        artifact.finish()
    marks.append(time.perf_counter())
    read_signals(McapSource(folder / "steps.mcap"), "/signals")
    marks.append(time.perf_counter())
    names = ("read_recording (pyarrow)", "to_record + detrend", "stats + spectra", "signals.mcap (blocks + plot)",
             "read_signals (identify's read)")
    return {k: b - a for k, a, b in zip(names, marks, marks[1:])}


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _line(label: str, runs: list[tuple[float, float]], base: list[tuple[float, float]]) -> str:
    (w, c), (bw, bc) = min(runs), min(base)
    mw, mc = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
    mbw, mbc = statistics.median(r[0] for r in base), statistics.median(r[1] for r in base)
    return (f"  {label:46s} {w:.3f} s (CPU {c:.3f} s)  ratio {w / bw:.2f} (budget 2.00; CPU ratio {c / bc:.2f}); "
            f"medians: ratio {mw / mbw:.2f}, CPU ratio {mc / mbc:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", metavar="PYTHON", help="another interpreter whose flexid to time alternately")
    parser.add_argument("--repeat", type=int, default=REPEAT, help=f"rounds (default {REPEAT}; more on a loaded machine)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = _write(folder)
        print(f"{path.stat().st_size / 1e6:.1f} MB, {N} rows x 4 columns (t + 3 channels); {os.cpu_count()} cores; "
              f"load average {_load()} (1, 5, 15 min)")
        base, cli, other, inproc, steps = [], [], [], [], []
        for _ in range(args.repeat):
            base.append(_pandas_process(path))
            cli.append(_cli(folder))
            if args.against:
                other.append(_cli(folder, args.against))
            inproc.append(_pandas_in_process(path))
            steps.append(_steps(folder))
        b, bc = min(base)
        r = min(inproc)
        print(f"whole processes (the budget), best of {args.repeat} by wall time:")
        print(f"  python -c 'import pandas; pandas.read_csv(...)': {b:.3f} s (CPU {bc:.3f} s)")
        print(_line("flexid ingest (CLI, everything):", cli, base))
        if args.against:
            print(_line(f"flexid ingest of {args.against}:", other, base))
        print(f"in this process, against pandas.read_csv alone ({r:.3f} s):")
        for key in steps[0]:
            s = min(run[key] for run in steps)
            print(f"  {key:30s} {s:.3f} s  ratio {s / r:.2f}")
        print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
