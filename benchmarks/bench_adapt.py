"""Speed of the adapt scenario (issue 25): the self-tuning loop against the same scenario with the fixed controller.

Prints, for configs/adaptive.yaml (≥ 10 manoeuvres at 4 ms, online RLS every sample, re-design on
acceptance), the wall time of :func:`flexid.control.adaptive.run_scenario` with the fixed controller
and with the adaptation (adapt.update schedule, as configured, then retune and both), best of 3 each, measured in
the same run, and their ratios (target ≤ 3×).
Both run the same per-sample loop (beam, shaper, PID, notch, noise, dither); the adaptive one adds the
RLS update every sample, the mode check every adapt.mode_every samples and the re-designs (retune and both:
DE on the running model, adapt.retune's budget, inside the loop).

Needs a finished ``flexid run configs/adaptive.yaml`` (runs/adaptive; made here if missing). The gain
schedule is tuned once per update mode (not timed).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "adaptive.yaml"
RUNS = ROOT / "runs"


def main() -> None:
    from flexid.control.adaptive import run_scenario
    from flexid.settings import load_config
    from flexid.stages import StageContext
    from flexid.stages.adapt import prepare
    from flexid.store.folder import RunFolder

    if not (RUNS / "adaptive" / "tune" / "result.json").exists():
        subprocess.run([str(Path(sys.executable).with_name("flexid")), "run", str(CONFIG), "--runs-dir", str(RUNS),
                        "--quiet"], check=True)
    config, text = load_config(CONFIG)
    loops = {}
    for update in ("schedule", "retune", "both"):  # adapt.update: the config's schedule, and the other two on the same run
        cfg = config.model_copy(update={"adapt": config.adapt.model_copy(update={"update": update})})
        ctx = StageContext(config=cfg, config_text=text, run=RunFolder(RUNS, config.name, CONFIG), quiet=True)
        setup, adaptation, _ = prepare(ctx)
        loops[update] = adaptation
    K = setup.scenario.samples
    walls = {"fixed": [], **{k: [] for k in loops}}
    updates = {}
    for _ in range(3):
        for name, ad in (("fixed", None), *loops.items()):
            t0 = time.perf_counter()
            rec = run_scenario(setup.scenario, setup.design0, ad)
            walls[name].append(time.perf_counter() - t0)
            updates[name] = (len(rec.updates), len(rec.rejected))
    best = {k: min(v) for k, v in walls.items()}
    print(f"adapt scenario: {len(setup.starts)} manoeuvres, {K} samples at {setup.Ts * 1e3:g} ms")
    for k, v in walls.items():
        print(f"  {k:8s} best {best[k]:.3f} s  ({', '.join(f'{x:.3f}' for x in v)}), {1e6 * best[k] / K:.0f} µs/sample, "
              f"{updates[k][0]} update(s), {updates[k][1]} rejected proposal(s)")
    for k in loops:
        print(f"  ratio {k} / fixed: {best[k] / best['fixed']:.2f}x (target <= 3x)")


if __name__ == "__main__":
    main()
