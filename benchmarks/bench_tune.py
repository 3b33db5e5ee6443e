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

4. Issue 22, against the baseline commit 3c27dcf measured in the same run (``--against``; its tree
   is exported with ``git archive`` into a temporary folder and run with this checkout's virtualenv,
   as benchmarks/bench_overhead.py does): RobustCost candidates/s on the recommended plants (the
   identified order-14 model of tests/data/recommended_model.json and the four FD variants, notch,
   K = 2 000, population 30, step + load), ``flexid tune configs/recommended.yaml`` end to end
   (alternating old/new, best of ``--repeat``; simulate and identify run once, untimed), its first
   run with an empty numba cache (a fresh machine's compile), and with ``--sweep N`` an N-point
   seed sweep of configs/sweeps/seeds.yaml on 2 workers. Each figure is printed as wall time and as
   CPU time (user + system of the process and its children, the plot processes included), with
   the machine's load averages: on a shared machine the CPU ratio is the steadier one. Every
   process runs with one BLAS thread, as the CLI runs flexid (flexid/threads.py; an idle OpenBLAS
   thread spinning beside the measurement took CPU from it), and this tree is measured three
   times: as it chooses its plant threads (``FLEXID_PLANT_THREADS`` unset: the idle CPUs), on one
   and on every CPU, so the threads' own gain is a ratio in the same run, whatever the load.

Usage: python benchmarks/bench_tune.py [CONFIG ...]
       python benchmarks/bench_tune.py --against [3c27dcf] [--repeat 2] [--sweep N]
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

from flexid.control.step_cost import StepCost  # noqa: E402
from flexid.optim.ga import minimize_ga  # noqa: E402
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

        from flexid.control.loops import plant_polynomials
        from flexid.control.pid import pid_transfer_function

        r = np.ones(K)
        A, B = plant_polynomials(a, b)
        for kp, ki, kd in G:  # e = Dc A r / Q with Q = Dc A + Nc B (in z⁻¹; loses digits near z = 1)
            Nc, Dc = pid_transfer_function(kp, ki, kd, N, Ts)
            DA, NB = np.convolve(Dc, A), np.convolve(Nc, B)
            L = max(DA.size, NB.size)
            Q = np.pad(DA, (0, L - DA.size)) + np.pad(NB, (0, L - NB.size))
            e = lfilter(DA, Q, r)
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
    """The tuned costs against a per-sample simulation of the same loops (the δ-loop of loops.step_responses_at
    stepped on every sample: another realisation than StepCost's regressor coordinates)."""
    from flexid.control.loops import step_responses_at

    a, b, Ts, K = np.array(res["a"]), np.array(res["b"]), res["sample_time"], res["samples"]
    for alg in ("ga", "pso"):
        g = res[alg]
        gains = [g["kp"], g["ki"], g["kd"]] if "kp" in g else list(g["gains"])
        y, _ = step_responses_at(a, b, [gains], res["filter_coefficient"], Ts, 1, int(K), float(res["reference"]),
                                 nk=res.get("nk", 1))
        e = float(res["reference"]) - y[0]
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


BASELINE = "3c27dcf"
#: the tuned costs of configs/recommended.yaml at 3c27dcf on 3c27dcf's own config, seed 1 (issue 22: "within 3 %")
ISSUE_COSTS = {"ga": 0.342183, "pso": 0.347057, "de": 0.341603}

#: the RobustCost measurement, run by each tree's interpreter (same code, that tree's flexid)
_ROBUST = r"""
import json, sys, time
import numpy as np
from pathlib import Path
t0 = time.perf_counter()
from flexid.control.pid import Notch, PIDStructure
from flexid.control.robust import RobustCost, fd_plant, model_plant
from flexid.control.tuning import BeamSource
data = json.loads(Path(sys.argv[1]).read_text())
Ts, norm = data["sample_time"], data["normalization"]
beam = BeamSource.from_summary(data["summary"])
hold = int(round(Ts / beam.time_step))
plants = [model_plant(data["a"], data["b"], data["nk"], Ts, norm["u_scale"])]
plants += [fd_plant(beam.state_space(z, m), hold, norm["u_scale"], norm["y_scale"], damping_ratio=z, payload_mass=m)
           for z in (0.002, 0.01) for m in (0.0, 0.02)]
notch = Notch(sorted(m["frequency_hz"] for m in data["modes"])[0], 0.05, 0.5, Ts)
rc = RobustCost(plants, PIDStructure(10.0, Ts, True, notch), 2000, 1.0, "itae", load_amplitude=0.2, load_weight=1.0,
                constraints={"overshoot_percent": 5.0, "settling_time": 3.0, "peak_torque": 1.0, "sensitivity_peak": 2.0})
rng = np.random.default_rng(1)
pops = [np.array([0, 0, 0, 0.]) + np.array([8, 8, 3, 2.]) * rng.random((30, 4)) for _ in range(6)]
t1 = time.perf_counter()
rc(pops[0])
first = time.perf_counter() - t1
times, cpus = [], []
for G in pops[1:]:
    t, c = time.perf_counter(), time.process_time()
    rc(G)
    times.append(time.perf_counter() - t)
    cpus.append(time.process_time() - c)
print(json.dumps({"setup": t1 - t0, "first": first, "best": min(times), "median": sorted(times)[len(times) // 2],
                  "cpu": min(cpus)}))
"""


def _export(commit: str, dest: Path) -> Path:
    tree = dest / commit
    tree.mkdir()
    archive = subprocess.run(["git", "archive", commit], cwd=ROOT, check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    return tree




def _in_tree(tree: Path, args: list[str], env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    from flexid.threads import BLAS_THREAD_VARIABLES, PLANT_THREADS_VARIABLE

    e = {k: v for k, v in os.environ.items() if k != PLANT_THREADS_VARIABLE}
    e.update({name: "1" for name in BLAS_THREAD_VARIABLES}, MPLBACKEND="Agg", PYTHONPATH=str(tree), **(env or {}))
    return subprocess.run([sys.executable, *args], cwd=tree, env=e, check=True, **kw)


def against(commit: str, repeat: int, sweep_points: int) -> None:
    """Issue 22's figures: this checkout against ``commit``, measured in this run (ratios old/new)."""
    data = ROOT / "tests" / "data" / "recommended_model.json"
    config = ROOT / "configs" / "recommended.yaml"
    with tempfile.TemporaryDirectory(prefix="bench_tune_") as tmp:
        tmp = Path(tmp)
        from flexid.threads import available_cpus

        ncpu = available_cpus()
        # this tree as it chooses (threads on idle cores only), on one thread and on every CPU
        trees = {"old": _export(commit, tmp), "new": ROOT, "new, 1 thread": ROOT, f"new, {ncpu} threads": ROOT}
        envs = {"new, 1 thread": {"FLEXID_PLANT_THREADS": "1"}, f"new, {ncpu} threads": {"FLEXID_PLANT_THREADS": str(ncpu)}}
        cold = tmp / "numba-cold"
        print(f"-- RobustCost on the recommended plants (5 plants, K = 2000, population 30, step + load), {commit} vs this tree")
        rob = {}
        for label in list(trees) * 2:
            out = json.loads(_in_tree(trees[label], ["-c", _ROBUST, str(data)], env=envs.get(label), capture_output=True,
                                      text=True).stdout)
            rob.setdefault(label, []).append(out)
        for label in trees:
            b = min(r["best"] for r in rob[label])
            print(f"   {label:14s}: {b * 1e3:8.1f} ms/population = {30 / b:7.0f} candidates/s, CPU "
                  f"{min(r['cpu'] for r in rob[label]) * 1e3:.1f} ms/population "
                  f"(first population {min(r['first'] for r in rob[label]):.2f} s, incl. compile or cache load)")
        ratio = min(r["best"] for r in rob["old"]) / min(r["best"] for r in rob["new"])
        cpu = min(r["cpu"] for r in rob["old"]) / min(r["cpu"] for r in rob["new"])
        print(f"   candidates/s new / old: {ratio:.1f}x wall, {cpu:.1f}x CPU (target >= 15x); load {_load()}")
        serial = min(r["best"] for r in rob["new, 1 thread"])
        forced = min(r["best"] for r in rob[f"new, {ncpu} threads"])
        print(f"   new, 1 thread / old: {min(r['best'] for r in rob['old']) / serial:.1f}x wall; new, {ncpu} threads / old: "
              f"{min(r['best'] for r in rob['old']) / forced:.1f}x wall; the {ncpu} threads' own gain: {serial / forced:.2f}x")
        # each tree's own simulate and identify (same numbers; the artifact format may differ)
        runs_of = {label: tmp / f"runs-{label}" for label in ("old", "new")}
        runs_of["new, 1 thread"] = runs_of[f"new, {ncpu} threads"] = runs_of["new"]
        for label, tree in (("old", trees["old"]), ("new", ROOT)):
            for stage in ("simulate", "identify"):
                _in_tree(tree, ["-m", "flexid", stage, str(config), "--runs-dir", str(runs_of[label]), "-q"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        print(f"-- flexid tune {config.name} end to end (CLI subprocess), alternating, best of {repeat}")
        walls: dict[str, list[float]] = {label: [] for label in trees}
        cpus: dict[str, list[float]] = {label: [] for label in trees}
        results = {}
        for _ in range(repeat):
            for label in trees:
                t0, c0 = time.perf_counter(), _children_cpu()
                _in_tree(trees[label], ["-m", "flexid", "tune", str(config), "--runs-dir", str(runs_of[label]), "-q"],
                         env=envs.get(label), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                walls[label].append(time.perf_counter() - t0)
                cpus[label].append(_children_cpu() - c0)
                results.setdefault(label, []).append((runs_of[label] / "recommended" / "tune" / "result.json").read_bytes())
        t0 = time.perf_counter()
        _in_tree(ROOT, ["-m", "flexid", "tune", str(config), "--runs-dir", str(runs_of["new"]), "-q"],
                 env={"NUMBA_CACHE_DIR": str(cold)}, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        fresh = time.perf_counter() - t0
        for label in trees:
            print(f"   {label:14s}: best {min(walls[label]):6.2f} s, all {', '.join(f'{w:.2f}' for w in walls[label])}; "
                  f"CPU (user + sys, with the plot processes) best {min(cpus[label]):.2f} s")
        print(f"   new with an empty numba cache (a fresh machine's first run, compile included): {fresh:.2f} s")
        print(f"   speed-up old / new: {min(walls['old']) / min(walls['new']):.1f}x wall, "
              f"{min(cpus['old']) / min(cpus['new']):.1f}x CPU (target >= 8x); load {_load()}")
        print(f"   the {ncpu} threads' own gain (new, 1 thread / new, {ncpu} threads): "
              f"{min(walls['new, 1 thread']) / min(walls[f'new, {ncpu} threads']):.2f}x wall; this tree's result.json "
              f"the same bytes on 1 and {ncpu} threads, every run: "
              f"{len(set(results['new'] + results['new, 1 thread'] + results[f'new, {ncpu} threads'])) == 1}")
        results = {label: json.loads(results[label][-1]) for label in ("old", "new")}
        print("   costs: the old tree on this tree's config (its grid Ms), then issue 22's figures of 3c27dcf on its own config:")
        for alg in ("ga", "pso", "de"):
            o, n = results["old"].get(alg), results["new"].get(alg)
            if o and n:
                print(f"   {alg.upper()}: cost {o['cost']:.6f} -> {n['cost']:.6f} ({(n['cost'] / o['cost'] - 1) * 100:+.2f} %), "
                      f"feasible {o['feasible']} -> {n['feasible']}, max Ms {_max_ms(o):.4f} -> {_max_ms(n):.4f}; "
                      f"vs {ISSUE_COSTS[alg]:.6f}: {(n['cost'] / ISSUE_COSTS[alg] - 1) * 100:+.2f} % (limit +3 %)")
        if sweep_points:
            _sweep(trees, tmp, sweep_points)


def _max_ms(entry: dict) -> float:
    return max(v.get("sensitivity_peak", float("nan")) for v in entry.get("per_plant", {}).values())


def _sweep(trees: dict, tmp: Path, points: int) -> None:
    print(f"-- flexid sweep: configs/sweeps/seeds.yaml's first {points} seeds, 2 workers")
    sweep = tmp / "seeds.yaml"
    sweep.write_text(f"name: seeds\nbase: {ROOT / 'configs' / 'recommended.yaml'}\n"
                     f"overrides:\n  tune.optimizers: [ga, pso, de]\n  tune.on_bound: warn\n"  # as seeds.yaml (seed 17)
                     f"grid:\n  seed: {list(range(1, points + 1))}\n")
    walls, cpus = {}, {}
    for label in ("old", "new"):
        t0, c0 = time.perf_counter(), _children_cpu()
        _in_tree(trees[label], ["-m", "flexid", "sweep", str(sweep), "--runs-dir", str(tmp / f"sweep-{label}"),
                                "--workers", "2", "-q"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        walls[label] = time.perf_counter() - t0
        cpus[label] = _children_cpu() - c0
        print(f"   {label}: {walls[label]:.1f} s, CPU {cpus[label]:.1f} s; load {_load()}")
    print(f"   speed-up old / new: {walls['old'] / walls['new']:.1f}x wall, {cpus['old'] / cpus['new']:.1f}x CPU "
          "(target >= 4x)")


def _children_cpu() -> float:
    """User + system CPU seconds of this process's finished children (and theirs)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _load() -> str:
    """The 1, 5 and 15 minute load averages (a loaded machine stretches every wall time)."""
    return ", ".join(f"{v:.1f}" for v in os.getloadavg())


def main() -> None:
    if sys.argv[1:2] == ["--against"]:
        args = sys.argv[2:]
        commit = args.pop(0) if args and not args[0].startswith("--") else BASELINE
        opts = dict(zip(args[::2], args[1::2]))
        against(commit, int(opts.get("--repeat", 2)), int(opts.get("--sweep", 0)))
        return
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
