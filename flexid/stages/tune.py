"""``flexid tune CONFIG``: a discrete PID (eq. 24) tuned on the identified ARX model by GA and PSO.

Reads ``identify/model.json``; writes ``tune/result.json``, ``tune/history.mcap`` and
``tune/plots/`` (DESIGN.md §3–4, paper Secs. 3–4).

* ``result.json``: per optimiser (``ga``, ``pso``) the gains, their cost, the number of cost
  evaluations, the best-so-far cost per generation (``history``), the seed and stream, the
  population mean/worst/best per generation, the closed-loop poles and stability; at the top
  the plant (``a``, ``b``, ``nk``, order, sample time), ``filter_coefficient``, ``horizon``,
  ``samples``, ``reference``, ``cost``, the bounds and the better optimiser. Nothing in it
  depends on the clock: the same config and seed give the same file, byte for byte.
* ``history.mcap``: topic ``/generation`` (one message per generation and optimiser: best
  so far, population best/mean/worst, unstable count, best gains) and topic ``/step`` (the
  step response of each generation's best, at most ``tune.step_points`` samples evenly
  picked, as arrays ``t``, ``y``, ``u``). ``log_time`` = generation × 1 s, so Foxglove's
  timeline replays the search; filter by optimiser with ``/generation{optimizer=="ga"}``.
"""

from __future__ import annotations

import sys
import time
from typing import Optional

import numpy as np
from pydantic import BaseModel

from flexid.control.loops import closed_loop_poles, step_response_at
from flexid.control.pid import check_filter_coefficient
from flexid.control.step_cost import StepCost
from flexid.errors import ConfigError, UpstreamError
from flexid.optim import OPTIMIZERS, OptimResult
from flexid.settings.tune import MAX_HORIZON_SAMPLES
from flexid.stages import StageContext
from flexid.store.artifacts import from_json_float

#: log_time step between generations in history.mcap
GENERATION_NS = 1_000_000_000
#: units recorded in the history.mcap schemas (costs of the normalised error, gains of the normalised loop)
_COST_UNIT = "cost of the normalised error (mse: 1; iae: s; itae: s²)"
GENERATION_UNITS = {"best_cost": _COST_UNIT, "population_best": _COST_UNIT, "population_mean": _COST_UNIT,
                    "population_worst": _COST_UNIT, "kp": "1", "ki": "1/s", "kd": "s"}
STEP_UNITS = {"kp": "1", "ki": "1/s", "kd": "s", "cost": _COST_UNIT, "t": "s", "y": "1 (normalised output)",
              "u": "1 (normalised control)"}


class Generation(BaseModel):
    """One generation (GA) or iteration (PSO) of the search; costs are null when infinite."""

    optimizer: str
    generation: int
    best_cost: Optional[float]
    population_best: Optional[float]
    population_mean: Optional[float]
    population_worst: Optional[float]
    unstable: int
    kp: float
    ki: float
    kd: float


class StepHistory(BaseModel):
    """Closed-loop step response of the best controller so far after one generation (resampled)."""

    optimizer: str
    generation: int
    kp: float
    ki: float
    kd: float
    cost: Optional[float]
    t: list[float]
    y: list[Optional[float]]
    u: list[Optional[float]]


def _floats(values, what: str, path, command) -> np.ndarray:
    try:
        arr = np.array([from_json_float(v) for v in values], dtype=float)
    except (TypeError, ValueError):
        raise UpstreamError(f"{path}: {what} is not a list of numbers", command) from None
    return arr


def select_plant(model: dict, order, path, command) -> dict:
    """The ARX coefficients to tune on: the selected model (``best``) or the sweep entry of ``order``."""
    try:
        if order == "best":
            entry = model
        else:
            sweep = model.get("sweep", [])
            matches = [e for e in sweep if int(e.get("order", -1)) == int(order)]
            if not matches:
                have = sorted(int(e["order"]) for e in sweep if "order" in e)
                raise ConfigError(
                    f"tune.model_order: order {order} is not in the identify sweep of {path} "
                    f"(available: {', '.join(map(str, have)) or 'none'}; or 'best')"
                )
            entry = matches[0]
        a = _floats(entry["a"], "a", path, command)
        b = _floats(entry["b"], "b", path, command)
        nk = int(entry.get("nk", model.get("nk", 1)))
        sel_order = int(entry.get("order", model.get("order")))
        Ts = float(model["sample_time"])
    except KeyError as exc:
        raise UpstreamError(f"{path}: missing key {exc}", command) from None
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ConfigError(
            f"tune.model_order: the order-{sel_order} model in {path} has non-finite coefficients "
            f"(its RLS diverged); choose another order"
        )
    if not (np.isfinite(Ts) and Ts > 0):
        raise UpstreamError(f"{path}: sample_time must be a positive number, got {Ts!r}", command)
    if nk < 1:
        raise UpstreamError(f"{path}: nk must be ≥ 1 for a PID loop, got {nk}", command)
    return {"a": a, "b": b, "nk": nk, "order": sel_order, "sample_time": Ts}


def _opt(v: float) -> Optional[float]:
    return float(v) if np.isfinite(v) else None


def _opt_list(a: np.ndarray) -> list:
    a = np.asarray(a, dtype=float)
    if np.isfinite(a).all():
        return a.tolist()
    return [x if np.isfinite(x) else None for x in a.tolist()]


def run(ctx: StageContext) -> None:
    ctx.run.require_current("identify", ctx.config)
    cfg = ctx.config.tune
    model_path = ctx.run.path("identify", "model")
    cmd = ctx.run.command("identify")
    model = ctx.read_json("identify", "model")
    with ctx.parsing("identify", "model"):
        plant = select_plant(model, cfg.model_order, model_path, cmd)
    a, b, nk, Ts = plant["a"], plant["b"], plant["nk"], plant["sample_time"]
    N = cfg.filter_coefficient
    check_filter_coefficient(N, Ts)
    K = int(round(cfg.horizon / Ts))
    if K < 2:
        raise ConfigError(f"tune.horizon: {cfg.horizon:g} s is shorter than two samples of the model ({Ts:g} s)")
    if K > MAX_HORIZON_SAMPLES:
        raise ConfigError(
            f"tune.horizon: {cfg.horizon:g} s is {K} samples of the model's Ts = {Ts:g} s; at most "
            f"{MAX_HORIZON_SAMPLES} are allowed (evaluate simulates every sample on the model and the FD beam)"
        )
    lo = np.array([cfg.bounds.kp[0], cfg.bounds.ki[0], cfg.bounds.kd[0]])
    hi = np.array([cfg.bounds.kp[1], cfg.bounds.ki[1], cfg.bounds.kd[1]])

    results: dict[str, OptimResult] = {}
    walls: dict[str, float] = {}
    counts: dict[str, int] = {}
    methods: dict[str, tuple] = {}
    for name in cfg.optimizers:
        cost = StepCost(a, b, N, Ts, K, cfg.reference, cfg.cost, nk)
        rng = np.random.default_rng(np.random.SeedSequence(ctx.config.seed, spawn_key=(OPTIMIZERS[name].stream,)))
        t0 = time.perf_counter()
        opt = OPTIMIZERS[name]
        settings = getattr(cfg, name)
        with ctx.progress(settings.generation_count, f"{opt.label} generations") as bar:
            res = opt.run(cost, lo, hi, settings, rng, lambda _i: bar.update(1))
        walls[name] = time.perf_counter() - t0
        counts[name] = cost.evaluations
        results[name] = res
        methods[name] = (cost.method, cost.check_error, cost.simulation_block if cost.method == "simulation" else None)
        if cost.check_error > StepCost.CHECK_TOLERANCE:
            print(f"warning: {name}: the cost evaluator's check against a long-double simulation is off by "
                  f"{cost.check_error:.2g} relative (> {StepCost.CHECK_TOLERANCE:g})", file=sys.stderr)
    if not any(np.isfinite(res.cost) for res in results.values()):
        raise ConfigError(
            f"tune.bounds: no gain triple the optimisers tried stabilises the order-{plant['order']} model's loop "
            f"(kp {list(cfg.bounds.kp)}, ki {list(cfg.bounds.ki)}, kd {list(cfg.bounds.kd)}); widen or move the "
            f"bounds, or change tune.filter_coefficient or tune.model_order"
        )

    # step responses of the best-so-far of every generation (distinct gains simulated once)
    stride = -(-K // cfg.step_points)  # ceil: at most step_points samples, evenly spaced
    count = -(-K // stride)
    t_pick = np.arange(count) * stride * Ts
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def response(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes()
        if key not in cache:
            out = step_response_at(a, b, x[0], x[1], x[2], N, Ts, stride, count, cfg.reference, nk)
            cache[key] = (out.y, out.u)
        return cache[key]

    with ctx.progress(sum(len(res.best) for res in results.values()), "step responses") as bar:
        steps = {}
        for name, res in results.items():
            steps[name] = []
            for x in res.best_x:
                steps[name].append(response(x))
                bar.update(1)

    result: dict = {
        "model_order": plant["order"],
        "model_order_setting": cfg.model_order,
        "na": int(a.size),
        "nb": int(b.size),
        "nk": nk,
        "a": a,
        "b": b,
        "sample_time": Ts,
        "normalization": model.get("normalization"),
        "filter_coefficient": N,
        "horizon": cfg.horizon,
        "samples": K,
        "reference": cfg.reference,
        "cost": cfg.cost,
        "bounds": {"kp": list(cfg.bounds.kp), "ki": list(cfg.bounds.ki), "kd": list(cfg.bounds.kd)},
        "cost_evaluator": (
            "doubling: exact finite-horizon sum of the delta-operator loop, O(log K); simulation: every sample, "
            "regressor coordinates; chosen per run by a check against a long-double simulation (docs/tuning.md)"
        ),
    }
    for name, res in results.items():
        kp, ki, kd = (float(v) for v in res.x)
        poles = closed_loop_poles(a, b, kp, ki, kd, N, Ts, nk)
        rho = float(np.abs(poles).max()) if poles.size else 0.0
        result[name] = {
            "kp": kp, "ki": ki, "kd": kd,
            "cost": res.cost,
            "evaluations": int(counts[name]),
            "history": res.best,
            "history_population_best": res.generation_best,
            "history_mean": res.mean,
            "history_worst": res.worst,
            "history_unstable": res.unstable,
            "seed": ctx.config.seed,
            "seed_stream": OPTIMIZERS[name].stream,
            "poles": [[float(z.real), float(z.imag)] for z in poles],
            "spectral_radius": rho,
            "stable": bool(np.isfinite(res.cost)),
            "cost_method": methods[name][0],
            "cost_check_error": methods[name][1],
            "cost_simulation_block": methods[name][2],
            # the MSE keeps falling as the loop gets faster, so the optimum often sits on the box
            "at_bounds": [g for g, v, l, h in zip(("kp", "ki", "kd"), res.x, lo, hi) if v <= l or v >= h],
        }
    finite = {n: results[n].cost for n in results if np.isfinite(results[n].cost)}
    result["best_optimizer"] = min(finite, key=finite.get) if finite else None

    inputs = [model_path]
    with ctx.output("tune", inputs) as out:
        with open(out.artifact("history"), "wb") as f:
            m = ctx.mcap(f, "tune")
            for name, res in results.items():
                m.write_messages("/generation", Generation, (
                    (g * GENERATION_NS, Generation(
                        optimizer=name, generation=g, best_cost=_opt(res.best[g]),
                        population_best=_opt(res.generation_best[g]), population_mean=_opt(res.mean[g]),
                        population_worst=_opt(res.worst[g]), unstable=int(res.unstable[g]),
                        kp=float(res.best_x[g, 0]), ki=float(res.best_x[g, 1]), kd=float(res.best_x[g, 2]),
                    ).model_dump())
                    for g in range(len(res.best))
                ), units=GENERATION_UNITS)
                m.write_messages("/step", StepHistory, (
                    (g * GENERATION_NS, {
                        "optimizer": name, "generation": g, "kp": float(res.best_x[g, 0]), "ki": float(res.best_x[g, 1]),
                        "kd": float(res.best_x[g, 2]), "cost": _opt(res.best[g]), "t": t_pick.tolist(),
                        "y": _opt_list(steps[name][g][0]), "u": _opt_list(steps[name][g][1]),
                    })
                    for g in range(len(res.best))
                ), units=STEP_UNITS)
            m.finish()
        out.write_json("result", result)
        plots = ctx.plots("tune")
        norm = model.get("normalization") or {}
        physical = (norm["y_scale"], (model.get("units") or {}).get("output", "")) if "y_scale" in norm else None
        plots.cost_history(out.plot("cost_ga_pso.png"),
                           {n: {"best": res.best, "mean": res.mean} for n, res in results.items()}, cfg.cost)
        for name in results:
            plots.step_generations(out.plot(f"step_generations_{name}.png"), t_pick, [s[0] for s in steps[name]],
                                   cfg.reference, f"Best of every {'generation' if name == 'ga' else 'iteration'}: "
                                   f"{name.upper()} (paper Fig. {13 if name == 'ga' else 15})", physical=physical)
        plots.step_final(out.plot("step_final.png"), t_pick, {n: steps[n][-1][0] for n in results}, cfg.reference,
                         {n: f"{n.upper()}: Kp={results[n].x[0]:.4g}, Ki={results[n].x[1]:.4g}, Kd={results[n].x[2]:.4g}"
                          for n in results}, physical=physical)

    ctx.echo(f"tune: order-{plant['order']} ARX model, Ts = {Ts:g} s, horizon {K} samples, cost {cfg.cost}")
    for name, res in results.items():
        ctx.echo(f"  {name.upper():3s} Kp={res.x[0]:.6g} Ki={res.x[1]:.6g} Kd={res.x[2]:.6g}  cost={res.cost:.6g}  "
                 f"({counts[name]} evaluations in {walls[name]:.2f} s, {methods[name][0]} evaluator)"
                 + (f"  at bounds: {', '.join(result[name]['at_bounds'])}" if result[name]["at_bounds"] else ""))
