"""Speed of the simulate stage (issue 2): end to end, and the numerical core against a plain loop.

Prints
  * ``flexid simulate configs/paper.yaml`` wall time (subprocess, fresh interpreter, MCAP and
    plots included), best and median of 3 runs, against the 3 s target;
  * the core (build_fd_model + FDModel.simulate, 137 686 steps, 20 sections) against a plain
    per-step numpy loop of the same scheme, q_{j+1} = 2q_j − q_{j−1} − Δt²M⁻¹K q_j + Δt²M⁻¹F τ_j,
    measured in the same run, the ratio (target ≥ 10×) and their agreement;
  * where the end-to-end time goes (in-process phases).
"""

from __future__ import annotations

import io
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "paper.yaml"


def end_to_end(repeats: int = 3) -> list[float]:
    exe = Path(sys.executable).with_name("flexid")
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            subprocess.run([str(exe), "simulate", str(CONFIG), "--runs-dir", tmp, "--quiet"], check=True,
                           env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})
            times.append(time.perf_counter() - t0)
    return times


def core_vs_loop() -> None:
    import numpy as np

    from flexid.plant.beam import build_fd_model
    from flexid.plant.excitation import bang_bang_torque
    from flexid.settings import load_config

    cfg = load_config(CONFIG)[0].simulate
    props = cfg.beam_properties()
    tq = cfg.torque
    tau = bang_bang_torque(cfg.samples, cfg.time_step, tq.amplitude, tq.start, tq.width)

    best_core = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        model = build_fd_model(props, cfg.sections, cfg.time_step, cfg.damping_ratio)
        r = model.simulate(tau)
        best_core = min(best_core, time.perf_counter() - t0)

    # the baseline: the same explicit scheme, one numpy matrix-vector product per step
    t0 = time.perf_counter()
    model = build_fd_model(props, cfg.sections, cfg.time_step, cfg.damping_ratio)
    dt = cfg.time_step
    P = dt**2 * model.stiffness / model.mass[:, None]
    b = dt**2 * model.force / model.mass
    q = np.zeros(len(b))
    qp = np.zeros(len(b))
    out = np.empty((len(tau), 2))
    for j, t in enumerate(tau):
        out[j] = q[0], q[-1]
        q, qp = 2.0 * q - qp - P @ q + b * t, q
    loop = time.perf_counter() - t0
    err = max(np.abs(r.hub_angle - out[:, 0]).max() / np.abs(out[:, 0]).max(),
              np.abs(r.tip_displacement - out[:, 1]).max() / np.abs(out[:, 1]).max())
    print(f"core: build_fd_model + simulate, {len(tau)} steps, {cfg.sections} sections: {best_core * 1e3:.1f} ms (best of 5)")
    print(f"baseline: plain per-step numpy loop of the same scheme:        {loop * 1e3:.1f} ms (1 run)")
    print(f"ratio baseline/core: {loop / best_core:.1f}x   (target >= 10x)")
    print(f"agreement core vs loop: {err:.2e} of the peak (rounding; the loop's own drift is ~1e-7, see docs/beam_fd.md §5)")


def phases() -> None:
    t0 = time.perf_counter()
    import numpy as np

    from flexid.plant.beam import build_fd_model
    from flexid.plant.excitation import bang_bang_torque
    from flexid.settings import load_config
    from flexid.store.mcap import McapArtifact, write_signals

    t1 = time.perf_counter()
    cfg = load_config(CONFIG)[0].simulate
    props = cfg.beam_properties()
    tq = cfg.torque
    n, dt = cfg.samples, cfg.time_step
    tau = bang_bang_torque(n, dt, tq.amplitude, tq.start, tq.width)
    model = build_fd_model(props, cfg.sections, dt)
    r = model.simulate(tau)
    t2 = time.perf_counter()
    cols = {"t": np.arange(n) * dt, "torque": tau, "hub_angle": r.hub_angle, "tip_displacement": r.tip_displacement,
            "tip_deflection": r.tip_deflection}
    buf = io.BytesIO()
    art = McapArtifact(buf, stage="simulate", config_text="x", config_sha256="0")
    write_signals(art, "/signals", "Signals", cols, dt)
    art.finish()
    t3 = time.perf_counter()
    from flexid.plots import simulate as plots

    t4 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        plots.torque(Path(tmp) / "a.png", cols["t"], tau)
        plots.tip_displacement(Path(tmp) / "b.png", cols["t"], r.tip_displacement)
        plots.tip_deflection(Path(tmp) / "c.png", cols["t"], r.tip_deflection)
        t5 = time.perf_counter()
    print("in-process phases (one run):")
    print(f"  imports numpy/scipy/flexid/mcap  {t1 - t0:6.3f} s")
    print(f"  config + model + simulate        {t2 - t1:6.3f} s")
    print(f"  MCAP write ({n} msgs)        {t3 - t2:6.3f} s  ({len(buf.getvalue()) / 1e6:.1f} MB)")
    print(f"  import matplotlib                {t4 - t3:6.3f} s")
    print(f"  three time plots                 {t5 - t4:6.3f} s")


if __name__ == "__main__":
    if "--phases" in sys.argv:
        phases()
        sys.exit(0)
    import os

    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (figures are noisy above ~1)")
    times = end_to_end()
    print(f"flexid simulate configs/paper.yaml end to end: best {min(times):.2f} s, median "
          f"{statistics.median(times):.2f} s of {len(times)} (target < 3 s; 2 shared cores, noisy)")
    core_vs_loop()
    sys.stdout.flush()
    subprocess.run([sys.executable, __file__, "--phases"], check=True)  # fresh interpreter: imports count
    print(f"load average after: {os.getloadavg()[0]:.2f}")
