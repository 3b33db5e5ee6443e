"""Speed of the tune stage (issue 4).

1. Candidate evaluations per second on a 2nd-order ARX plant (ZOH of a lightly damped 1 Hz
   mode at Ts = 1 ms), 5 000-sample horizon, population 100: flexid.pid.StepCost against two
   per-candidate scipy.signal.lfilter evaluators measured in the same run,
   (a) the complete one (np.roots stability test + lfilter, same semantics: inf if unstable),
   (b) lfilter alone (no stability test, so it cannot return inf for a slow instability).
2. ``flexid tune CONFIG`` end to end (a subprocess, imports included) for each config given
   (default: configs/recommended.yaml and configs/paper.yaml); simulate and identify are run
   first into a temporary runs folder and are not timed.
3. scipy.optimize.differential_evolution (vectorized, same cost function, same budget as one of
   our optimisers, no polishing) beside GA and PSO: wall time and final cost.

Usage: python benchmarks/bench_tune.py [CONFIG ...]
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
from scipy.optimize import differential_evolution
from scipy.signal import cont2discrete

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from flexid.optim.ga import minimize_ga  # noqa: E402
from flexid.control.step_cost import StepCost  # noqa: E402
from flexid.optim.pso import minimize_pso  # noqa: E402
from tests.references import step_cost_lfilter  # noqa: E402


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def evaluations_per_second() -> None:
    Ts, K, P = 1e-3, 5000, 100
    w = 2 * np.pi
    num, den, _ = cont2discrete(([w * w], [1.0, 2 * 0.3 * w, w * w]), Ts, "zoh")
    a, b = den[1:], np.ravel(num)[1:]
    G = np.random.default_rng(1).uniform([0, 0, 0], [10, 10, 1], size=(P, 3))
    N = 100.0
    ours = StepCost(a, b, N, Ts, K)
    ours(G)  # warm-up

    def lfilter_only():
        from scipy.signal import lfilter
        from flexid.control.loops import closed_loop_polynomials

        r = np.ones(K)
        for kp, ki, kd in G:
            pol = closed_loop_polynomials(a, b, kp, ki, kd, N, Ts)
            e = lfilter(np.convolve(pol["Dc"], pol["A"]), pol["Q"], r)
            float(np.mean(e * e))

    t_ours = best_of(lambda: ours(G), 20)
    t_full = best_of(lambda: step_cost_lfilter(a, b, G, N, Ts, K), 5)
    t_lf = best_of(lfilter_only, 5)
    c_ours, c_ref = ours(G), step_cost_lfilter(a, b, G, N, Ts, K)
    fin = np.isfinite(c_ours)
    same_inf = bool(np.array_equal(np.isinf(c_ours), np.isinf(c_ref)))
    rel = float(np.max(np.abs(c_ours[fin] - c_ref[fin]) / c_ref[fin])) if fin.any() else float("nan")
    print(f"2nd-order ARX, Ts = 1 ms, K = {K}, population {P} ({fin.sum()} stable):")
    print(f"  flexid StepCost (exact doubling):     {t_ours * 1e3:8.3f} ms/population = {P / t_ours:10.0f} evaluations/s")
    print(f"  per-candidate np.roots + lfilter:     {t_full * 1e3:8.3f} ms/population = {P / t_full:10.0f} evaluations/s"
          f"  -> ratio {t_full / t_ours:5.1f}x")
    print(f"  per-candidate lfilter only (no test): {t_lf * 1e3:8.3f} ms/population = {P / t_lf:10.0f} evaluations/s"
          f"  -> ratio {t_lf / t_ours:5.1f}x")
    print(f"  agreement with the lfilter evaluator: same inf pattern {same_inf}, max relative difference {rel:.2e}"
          " (the z-domain lfilter's own error at 1 ms; tests/test_pid.py checks ours against literal loops)")


def robust_evaluations_per_second() -> None:
    """RobustCost (batched over candidates and plants) against a per-candidate, per-plant loop of
    the evaluate stage's simulator (build_arx_loop + simulate_fd_loop), same cost, same run."""
    from flexid.control.cost import loop_cost
    from flexid.control.loops import build_arx_loop, simulate_fd_loop
    from flexid.control.pid import PIDStructure
    from flexid.control.robust import RobustCost, model_plant

    Ts, K, P = 4e-3, 1500, 50
    plants = []
    for zeta in (0.002, 0.01, 0.05, 0.2, 0.3):
        w = 2 * np.pi * 2.0
        num, den, _ = cont2discrete(([w * w], [1.0, 2 * zeta * w, w * w]), Ts, "zoh")
        plants.append((den[1:], np.ravel(num)[1:]))
    s = PIDStructure(5.0, Ts, two_dof=True)
    rc = RobustCost([model_plant(a, b, 1, Ts, 1.0) for a, b in plants], s, K, 1.0, "itae",
                    load_amplitude=0.1, load_weight=1.0, constraints={"overshoot_percent": 5.0})
    G = np.random.default_rng(1).uniform([0, 0.01, 0, 0], [2, 2, 0.3, 1], size=(P, 4))
    rc(G)

    def loop():
        for g in G:
            for a, b in plants:
                lp = build_arx_loop(a, b, kp=g[0], ki=g[1], kd=g[2], N=5.0, Ts=Ts, structure=s, setpoint_weight=g[3])
                st = simulate_fd_loop(lp, np.ones(K))
                ld = simulate_fd_loop(lp, np.zeros(K), np.full(K, 0.1))
                loop_cost(1 - st.y, Ts, "itae") + loop_cost(-ld.y, Ts, "iae")

    t_ours = best_of(lambda: rc(G), 3)
    t_loop = best_of(loop, 1)
    print(f"RobustCost, 5 plants (2nd order), K = {K}, population {P}, step + load:")
    print(f"  batched:                 {t_ours * 1e3:8.1f} ms/population = {P / t_ours:8.0f} candidates/s")
    print(f"  per-candidate loop:      {t_loop * 1e3:8.1f} ms/population = {P / t_loop:8.0f} candidates/s"
          f"  -> ratio {t_loop / t_ours:5.1f}x")


def tune_end_to_end(config: Path) -> None:
    env = dict(os.environ, MPLBACKEND="Agg")
    exe = [sys.executable, "-m", "flexid"]
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp) / "runs"
        for stage in ("simulate", "identify"):
            subprocess.run([*exe, stage, str(config), "--runs-dir", str(runs), "--quiet"], check=True, env=env, cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        t0 = time.perf_counter()
        subprocess.run([*exe, "tune", str(config), "--runs-dir", str(runs), "--quiet"], check=True, env=env, cwd=ROOT)
        wall = time.perf_counter() - t0
        name = next(p.name for p in runs.iterdir())
        res = json.loads((runs / name / "tune" / "result.json").read_text())
        print(f"flexid tune {config}: {wall:.2f} s end to end (order-{res['model_order']} model, Ts = {res['sample_time']:g} s, "
              f"{res['samples']} samples per response)")
        if res.get("controller", "pid") == "pid" and "plants" not in res:  # the paper path's exact evaluator
            check_against_simulation(res)
            compare_with_de(res, config)
        else:
            for alg in ("ga", "pso", "de"):
                if alg in res:
                    print(f"  {alg.upper()}: cost {res[alg]['cost']:.6g}, feasible {res[alg].get('feasible')}, "
                          f"{res[alg]['evaluations']} evaluations")


def check_against_simulation(res: dict) -> None:
    """The tuned costs against a per-sample simulation of the same loops (flexid.pid.step_response, Schur form)."""
    from flexid.control.loops import step_response

    a, b, Ts, K = np.array(res["a"]), np.array(res["b"]), res["sample_time"], res["samples"]
    for alg in ("ga", "pso"):
        g = res[alg]
        gains = [g["kp"], g["ki"], g["kd"]] if "kp" in g else list(g["gains"])
        e = step_response(a, b, *gains, res["filter_coefficient"], Ts, K, res["reference"], res.get("nk", 1)).e
        sim = float(np.mean(e * e)) if res["cost"] == "mse" else float("nan")
        print(f"  {alg.upper()} tuned cost {g['cost']:.12g} vs per-sample simulation {sim:.12g}: "
              f"relative difference {(g['cost'] - sim) / sim:+.2e}")


def compare_with_de(res: dict, config: Path) -> None:
    from flexid.settings import load_config

    cfg = load_config(config)[0].tune
    a, b, Ts, K = np.array(res["a"]), np.array(res["b"]), res["sample_time"], res["samples"]
    cost = StepCost(a, b, res["filter_coefficient"], Ts, K, res["reference"], res["cost"], res.get("nk", 1))
    lo = np.array([cfg.bounds.kp[0], cfg.bounds.ki[0], cfg.bounds.kd[0]])
    hi = np.array([cfg.bounds.kp[1], cfg.bounds.ki[1], cfg.bounds.kd[1]])
    budget = cfg.ga.population * cfg.ga.generations
    popsize = max(1, cfg.ga.population // 3)  # scipy: popsize × dimensions members
    members = popsize * 3
    maxiter = budget // members - 1  # (maxiter + 1) generations incl. the initial one
    rows = []
    t0 = time.perf_counter()
    g = minimize_ga(cost, lo, hi, population=cfg.ga.population, generations=cfg.ga.generations,
                    crossover_rate=cfg.ga.crossover_rate, mutation_rate=cfg.ga.mutation_rate, elite=cfg.ga.elite,
                    rng=np.random.default_rng(1))
    rows.append(("GA (flexid)", time.perf_counter() - t0, g.cost, g.evaluations, g.x))
    t0 = time.perf_counter()
    p = minimize_pso(cost, lo, hi, particles=cfg.pso.particles, iterations=cfg.pso.iterations, c1=cfg.pso.c1, c2=cfg.pso.c2,
                     inertia=tuple(cfg.pso.inertia), velocity_clamp=cfg.pso.velocity_clamp, rng=np.random.default_rng(2))
    rows.append(("PSO (flexid)", time.perf_counter() - t0, p.cost, p.evaluations, p.x))
    used = cost.evaluations
    big = 1e6  # DE's convergence test takes the std of the costs: a large finite stand-in for inf (costs are O(1))
    t0 = time.perf_counter()
    de = differential_evolution(lambda X: np.minimum(cost(X.T), big), list(zip(lo, hi)), vectorized=True,
                                updating="deferred", popsize=popsize, maxiter=maxiter, tol=0, atol=0, polish=False, seed=1)
    # (DE stops early once every member has the same cost, e.g. all on the same corner of the box)
    # (with vectorized=True scipy's nfev counts calls, not points: count points with our evaluator)
    rows.append(("scipy differential_evolution", time.perf_counter() - t0, float(de.fun), cost.evaluations - used, de.x))
    for label, wall, c, nfev, x in rows:
        print(f"  {label:30s} {wall:6.3f} s  {nfev:5d} evaluations  cost {c:.10g}  gains {np.array2string(np.asarray(x), precision=5)}")


def main() -> None:
    configs = [Path(c) for c in sys.argv[1:]] or [ROOT / "configs" / "recommended.yaml", ROOT / "configs" / "paper.yaml"]
    evaluations_per_second()
    robust_evaluations_per_second()
    for c in configs:
        if c.is_file():
            tune_end_to_end(c)
        else:
            print(f"{c}: not found, skipped")


if __name__ == "__main__":
    main()
