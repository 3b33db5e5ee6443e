"""What input shaping costs (issue 24: a shaped tune or evaluate costs at most 10 % more than the unshaped one).

On ``configs/recommended.yaml``'s identified model and FD beams (simulate + identify run once into a
temporary folder), with ``configs/shaped.yaml``'s shaper (``lp`` on the identified modes 1–3, 16 impulses
on the 4 ms grid) and, for comparison, the closed-form ZVD × ZV × ZV on the same modes (22 impulses),
measured in one run, rounds alternating unshaped and shaped:

* tune: one population of 30 candidates through the tuning evaluator on all five tuning plants
  (the model and the four FD variants, pid2dof with the notch, 2000 samples): ``RobustCost`` vs
  ``RobustCost`` with the shaped step as its ``reference_sequence`` (the optimisers' whole cost is this call, 40-80 times per optimiser);
* evaluate: the evaluate stage's numerics, ``evaluate_controllers`` (three controllers on the model
  and the FD beam) and ``robustness_table`` (four FD variants), without and with ``shaper=``.

Each figure is the best of ``--repeats`` rounds (default 5); the ratio is of CPU time (the work done,
which the load of other processes changes much less than the wall time; wall printed beside). The open-loop manoeuvre
(``evaluate.open_loop``: 5 beams × 2 runs of 150 000 FD steps, plus the 11-point measured curve) is
extra work a config asks for by that key; its time is printed beside, not in the ratio.

Run: ``.venv/bin/python benchmarks/bench_shaping.py [--repeats N]`` (one BLAS thread unless
``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS`` say otherwise, see below).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# One BLAS thread unless the caller says otherwise: with more, idle BLAS threads spin and bill CPU time
# that depends on the machine's load (measured on the shared 2-core machine at load ~25: evaluate
# unshaped 3.0-4.1 s CPU with the default threads, 0.93 s with one; the paired ratios' range 0.82-1.38
# against 0.91-1.26). Set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TARGET = 1.10


def _identified(tmp: Path) -> tuple[dict, dict]:
    (tmp / "recommended.yaml").write_text((ROOT / "configs" / "recommended.yaml").read_text())
    for stage in ("simulate", "identify"):
        subprocess.run([sys.executable, "-m", "flexid", stage, "recommended.yaml", "--runs-dir", "runs", "--quiet"],
                       cwd=tmp, check=True)
    root = tmp / "runs" / "recommended"
    return (json.loads((root / "simulate" / "summary.json").read_text()),
            json.loads((root / "identify" / "model.json").read_text()))


def _timed(f) -> tuple[float, float]:
    """CPU time of this process (all its threads) and wall time of one call, s."""
    c, t = time.process_time(), time.perf_counter()
    f()
    return time.process_time() - c, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    from flexid.control.evaluation import evaluate_controllers, robustness_table
    from flexid.control.pid import PIDStructure
    from flexid.control.robust import RobustCost
    from flexid.control.shaping import ShaperSettings, build_shaper
    from flexid.control.tuning import (
        BeamSource,
        design_notch,
        fd_hold,
        fd_variants,
        tuning_plants,
    )
    from flexid.plant.excitation import repeating_sequence
    from flexid.settings import load_config

    cfg, _ = load_config(ROOT / "configs" / "shaped.yaml")
    with tempfile.TemporaryDirectory() as d:
        summary, model = _identified(Path(d))
    beam = BeamSource.from_summary(summary)
    a, b, nk, Ts = np.array(model["a"]), np.array(model["b"]), int(model["nk"]), float(model["sample_time"])
    us, ys = model["normalization"]["u_scale"], model["normalization"]["y_scale"]
    tune = cfg.tune
    K = int(round(tune.horizon / Ts))
    from flexid.control.tuning import tune_shaper

    shaper = tune_shaper(tune, model["modes"], Ts, K)
    closed = build_shaper(ShaperSettings(kinds=["zvd", "zv", "zv"], modes=[1, 2, 3]), model["modes"], Ts, "bench", K)
    notch = design_notch(tune.notch, model["modes"], Ts)
    structure = PIDStructure.named(tune.controller, tune.filter_coefficient, Ts, notch)
    plants = tuning_plants(tune, a, b, nk, Ts, us, ys, beam)
    ld = tune.load_disturbance
    kw = dict(load_amplitude=ld.amplitude, load_weight=ld.weight, constraints=tune.constraints.limits(),
              settling_band=tune.settling_band)
    plain = RobustCost(plants, structure, K, tune.reference, tune.cost, **kw)
    shaped = RobustCost(plants, structure, K, tune.reference, tune.cost,
                        reference_sequence=tune.reference * shaper.step_levels(K), **kw)
    rng = np.random.default_rng(1)
    lo = np.array([tune.bounds.kp[0], tune.bounds.ki[0], tune.bounds.kd[0], tune.bounds.b[0]])
    hi = np.array([tune.bounds.kp[1], tune.bounds.ki[1], tune.bounds.kd[1], tune.bounds.b[1]])
    pop = lo + (hi - lo) * rng.random((30, 4))

    ev = cfg.evaluate
    hold = fd_hold(Ts, beam.time_step)
    fd_ss = beam.state_space(beam.damping_ratio, beam.props.payload_mass)
    t = np.arange(K) * Ts
    dist = repeating_sequence(t, ev.disturbance.times, ev.disturbance.values, start=ev.disturbance.start,
                              gain=ev.disturbance.gain)
    gains = {"ga": (3.31, 3.18, 1.18, 0.449), "pso": (3.38, 3.34, 1.17, 0.436), "de": (3.31, 2.93, 1.17, 0.510)}
    variants = fd_variants(beam, ev.variants)

    def evaluate(sh):
        evaluate_controllers(a=a, b=b, nk=nk, Ts=Ts, N=tune.filter_coefficient, controller=tune.controller, gains=gains,
                             r=np.full(K, tune.reference), d=dist, cfg=ev, cost_kind=tune.cost, u_scale=us, y_scale=ys,
                             fd=(fd_ss, hold, beam.time_step), notch=notch, shaper=sh)
        robustness_table(beam=beam, variants=variants, hold=hold, Ts=Ts, N=tune.filter_coefficient,
                         controller=tune.controller, gains=gains, r=np.full(K, tune.reference), u_scale=us, y_scale=ys,
                         settling_band=ev.settling_band, rise_limits=ev.rise_limits, notch=notch, shaper=sh)

    runs = {"tune unshaped": lambda: plain.evaluate(pop), "tune shaped": lambda: shaped.evaluate(pop),
            "evaluate unshaped": lambda: evaluate(None), "evaluate shaped": lambda: evaluate(shaper),
            "evaluate zvd×zv×zv": lambda: evaluate(closed)}
    times = {k: [] for k in runs}
    for _ in range(args.repeats):  # alternate, so both see the same load
        for k, f in runs.items():
            times[k].append(_timed(f))
    cpu = {k: min(c for c, _ in v) for k, v in times.items()}
    wall = {k: min(w for _, w in v) for k, v in times.items()}
    for k in runs:
        print(f"{k:18s} CPU {cpu[k]:8.3f} s, wall {wall[k]:8.3f} s (best of {args.repeats})")
    # the ratio of CPU times: the work done, which other processes on a shared machine change much
    # less than the wall time (the wall-time ratio is printed beside)
    for what, shaped_key in (("tune", "tune shaped"), ("evaluate", "evaluate shaped"),
                             ("evaluate (zvd×zv×zv)", "evaluate zvd×zv×zv")):
        base = what.split()[0] + " unshaped"
        ratio = cpu[shaped_key] / cpu[base]
        wr = wall[shaped_key] / wall[base]
        # per round, shaped right after unshaped: the paired ratios, whose median a load spike moves least
        paired = sorted(s[0] / u[0] for s, u in zip(times[shaped_key], times[base]))
        med = paired[len(paired) // 2]
        print(f"{what}: shaped / unshaped = {ratio:.3f} CPU (best of each), {med:.3f} CPU (median of the "
              f"{len(paired)} paired rounds, range {paired[0]:.3f}-{paired[-1]:.3f}), {wr:.3f} wall  "
              f"(target ≤ {TARGET:.2f}: {'met' if med <= TARGET else 'NOT met'})")

    from flexid.control import open_loop as ol
    from flexid.stages.evaluate import _open_loop

    t0 = time.perf_counter()
    _open_loop(ev, model.get("modes"), beam, Ts, hold)
    print(f"evaluate.open_loop (extra, asked for by its key): {time.perf_counter() - t0:.2f} s "
          f"({len(variants) + 1} FD beams, {ol.RATIOS.size}-point analytic curves, 11-point measured curve)")


if __name__ == "__main__":
    main()
