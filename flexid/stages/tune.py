"""``flexid tune CONFIG``: a discrete PID (eq. 24) tuned on the identified ARX model by GA and PSO.

Reads ``identify/model.json``; writes ``tune/result.json``, ``tune/history.mcap`` and
``tune/plots/`` (docs/contract.md §3–4, paper Secs. 3–4).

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

from typing import Optional

import numpy as np
from mcap.writer import CompressionType
from pydantic import BaseModel

from flexid.control.pid import CONTROLLERS
from flexid.control.tuning import BeamSource, TuningPlant, tune_controller
from flexid.documents import Model, built
from flexid.errors import ConfigError, UpstreamError
from flexid.optim import OPTIMIZERS
from flexid.plots.style import Palette
from flexid.stages import StageContext
from flexid.store.encoding import json_safe
from flexid.store.mcap import finite_list
from flexid.text import MISSING

#: log_time step between generations in history.mcap
GENERATION_NS = 1_000_000_000
#: units recorded in the history.mcap schemas (costs of the normalised error, gains of the normalised loop)
_COST_UNIT = "cost of the normalised error (mse: 1; iae: s; itae: s²)"
_GENERATION_GAIN_UNITS = {"generation": "1 (index)", "kp": "1", "ki": "1/s", "kd": "s", "b": "1 (set-point weight, pid2dof)"}
GENERATION_UNITS = {**_GENERATION_GAIN_UNITS, "unstable": "1 (candidates)", "best_cost": _COST_UNIT,
                    "population_best": _COST_UNIT, "population_mean": _COST_UNIT, "population_worst": _COST_UNIT}
STEP_UNITS = {**_GENERATION_GAIN_UNITS, "cost": _COST_UNIT, "t": "s", "y": "1 (normalised output)",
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
    b: Optional[float] = None


class StepHistory(BaseModel):
    """Closed-loop step response of the best controller so far after one generation (resampled)."""

    optimizer: str
    generation: int
    kp: float
    ki: float
    kd: float
    b: Optional[float] = None
    cost: Optional[float]
    t: list[float]
    y: list[Optional[float]]
    u: list[Optional[float]]


def select_plant(model: Model, order, path, command) -> TuningPlant:
    """The ARX coefficients to tune on: the selected model (``best``) or the sweep entry of ``order``."""
    if order == "best":
        entry = model
    else:
        matches = [e for e in model.sweep if e.order == int(order)]
        if not matches:
            raise ConfigError(
                f"tune.model_order: order {order} is not in the identify sweep of {path} "
                f"(available: {', '.join(map(str, sorted(e.order for e in model.sweep)))}; or 'best')"
            )
        entry = matches[0]
    a, b = np.asarray(entry.a, dtype=float), np.asarray(entry.b, dtype=float)  # null (a diverged RLS): nan
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ConfigError(
            f"tune.model_order: the order-{entry.order} model in {path} has non-finite coefficients "
            f"(its RLS diverged); choose another order"
        )
    if entry.nk < 1:
        raise UpstreamError(f"{path}: nk must be ≥ 1 for a PID loop, got {entry.nk}", command)
    return TuningPlant(a, b, entry.nk, entry.order, model.sample_time,
                       modes=None if model.modes is None else [m.model_dump(exclude_unset=True) for m in model.modes],
                       a_prime=entry.a_prime, parameter_covariance=entry.parameter_covariance,  # for model_samples
                       integrators=model.structure.integrators if model.structure is not None else 0)


def _check_budget(ctx: StageContext, plant: TuningPlant) -> None:
    """The tuning budget (:meth:`flexid.settings.tune.TuneBase.budget_problems`) on the model's own Ts.

    The config check used simulate.time_step or ingest's sample_time; a recording's time column gives
    its step only once read, so this is the one check of such a config.
    """
    problems = ctx.config.tune.budget_problems(
        sample_time=plant.sample_time, fd_states=ctx.config.simulate.fd_states,
        model_states=len(plant.a) + len(plant.b) + plant.nk, ts_source="identify/model.json sample_time")
    if problems:
        raise ConfigError("\n".join(f"tune.{key}: {msg}" for key, msg in problems))


def moving_gain(a, b) -> tuple[float, float | None]:
    """``(gain, pole)``: the sign of ``gain`` is the direction the model's output moves under a sustained positive
    input; ``pole`` the real pole ≥ 1 it diverges along (None: a stable model, ``gain`` its static gain B(1)/A(1)).

    With real poles at or outside the unit circle the step response grows as c·pⁿ along the largest, p, with
    c of the sign of B(1/p)/A₊(1/p) (its residue; A₊ = A without that pole): ``gain`` is that value. For a
    rigid-body integrator identified just outside (1.0000114 on the paper path) it is B(1)/A₊(1), where B(1)/A(1)
    has the other sign by the factor 1 − p < 0. ``a``: a1 … an of A(q⁻¹) (without built-in integrators),
    ``b``: B's coefficients.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    poles = np.roots(np.r_[1.0, a])
    outside = np.flatnonzero(np.isreal(poles) & (poles.real >= 1.0))
    if outside.size == 0:
        return float(b.sum() / (1.0 + a.sum())), None
    k = outside[np.argmax(poles.real[outside])]
    p = float(poles.real[k])
    rest = np.delete(poles, k)
    return float((b @ p ** -np.arange(b.size)) / np.prod(1.0 - rest / p).real), p


def _warn_negative_gain(ctx: StageContext, plant: TuningPlant) -> None:
    """Warn when the model's output moves against its input (:func:`moving_gain` < 0) and tune.bounds keep kp
    and ki ≥ 0: a PID with gains ≥ 0 then feeds back positively, so the tuning ends unstable or at zero gains.
    A recording's sensor mounted the other way round (or a negative ``scale``) gives such a model. The gain is
    that of the model without its integrators (``a_prime``). kd's bound does not count: the derivative term
    does not act at low frequency, where the sign decides.
    """
    gain, pole = moving_gain(plant.a if plant.a_prime is None else plant.a_prime, plant.b)
    bounds = ctx.config.tune.bounds
    if not gain < 0 or min(bounds.kp[0], bounds.ki[0]) < 0:
        return
    idn = ctx.config.identify
    fix = (f"ingest's channels.{idn.output}.scale with the other sign" if ctx.config.ingest is not None
           else "the other sign of the output")
    what = "static gain" if pole is None else f"gain along its pole at {pole:.8g}"
    ctx.warn(f"tune: the identified model's {what} is {gain:.3g} ({idn.output} falls when {idn.input} rises), "
             f"and tune.bounds keep kp, ki ≥ 0: the loop feeds back positively, so the tuned controller is unstable "
             f"or does nothing; use {fix}, or negative tune.bounds")


def run(ctx: StageContext) -> None:
    """Read model.json (and summary.json for FD tuning plants); tune; write result.json and history.mcap."""
    ctx.require_current("identify")
    cfg = ctx.config.tune
    model_path = ctx.run.path("identify", "model")
    model = ctx.read_document("identify", "model")
    plant = select_plant(model, cfg.model_order, model_path, ctx.run.command("identify"))
    _check_budget(ctx, plant)
    _warn_negative_gain(ctx, plant)
    if cfg.controller != "pid2dof" and "b" in cfg.bounds.model_fields_set:
        # a warning, not an error: a sweep over tune.controller shares one bounds section
        ctx.warn(f"tune.bounds.b is not used: it bounds the set-point weight of controller pid2dof, and "
                 f"tune.controller is {cfg.controller}")
    beam = BeamSource.from_summary(ctx.read_document("simulate", "summary")) if "fd" in cfg.plants else None
    outcome = tune_controller(plant, cfg, ctx.config.seed, normalization=model.normalization, beam=beam,
                              progress=ctx.progress)
    names = CONTROLLERS[cfg.controller]
    for w in outcome.warnings:  # every one, also under --quiet (docs/contract.md §1)
        ctx.warn(w)
    with ctx.output("tune", [model_path]) as out:
        _figures(ctx.plots("tune"), out, cfg, model, outcome, names)  # drawn while history.mcap is encoded
        with open(out.artifact("history"), "wb") as f:
            m = ctx.mcap(f, "tune", CompressionType.ZSTD)  # its /step messages repeat each other: 1 MB where lz4 wrote 14
            _write_history(m, outcome, names)
            m.finish()
        out.write_document("result", built("tune", "result", json_safe(outcome.result)))
    _echo(ctx, cfg, plant, outcome, names)


def _figures(plots, out, cfg, model: Model, outcome, names) -> None:
    results, steps, t_pick, result = outcome.runs, outcome.steps, outcome.t_pick, outcome.result
    physical = (model.normalization.y_scale, model.units.output if model.units is not None else "")
    cost_label = cfg.cost if cfg.paper_path else "rank value (J/(1+J) feasible, 1 + V/(1+V) infeasible, 2 + S/(1+S) unstable)"
    look = Palette.of_registry()
    plots.cost_history(out.plot("cost_ga_pso.png"),
                       {n: {"best": res.best, "mean": res.mean} for n, res in results.items()}, cost_label, look)
    paper_fig = {"ga": " (paper Fig. 13)", "pso": " (paper Fig. 15)"}
    for name in results:
        plots.step_generations(out.plot(f"step_generations_{name}.png"), t_pick, [s[0] for s in steps[name]],
                               cfg.reference, f"Best of every generation: {OPTIMIZERS[name].label}"
                               f"{paper_fig.get(name, '') if cfg.paper_path else ''}", physical=physical)
    plots.step_final(out.plot("step_final.png"), t_pick, {n: steps[n][-1][0] for n in results}, cfg.reference,
                     {n: f"{OPTIMIZERS[n].label}: " + ", ".join(f"{g}={result[n][g]:.4g}" for g in names)
                      for n in results}, physical=physical, palette=look)


def _write_history(m, outcome, names) -> None:
    """history.mcap: per optimiser and generation, ``/generation`` (costs, gains) and ``/step`` (its step response)."""
    steps, t_pick = outcome.steps, outcome.t_pick
    for name, res in outcome.runs.items():
        # each generation's best gains (b: the set-point weight of pid2dof)
        gains = [{"kp": float(x[0]), "ki": float(x[1]), "kd": float(x[2]), "b": float(x[3]) if len(names) > 3 else None}
                 for x in res.best_x]
        m.write_messages("/generation", Generation, (
            (g * GENERATION_NS, Generation(
                optimizer=name, generation=g, best_cost=json_safe(res.best[g]),
                population_best=json_safe(res.generation_best[g]), population_mean=json_safe(res.mean[g]),
                population_worst=json_safe(res.worst[g]), unstable=int(res.unstable[g]), **gains[g],
            ).model_dump())
            for g in range(len(res.best))
        ), units=GENERATION_UNITS)
        m.write_messages("/step", StepHistory, (
            (g * GENERATION_NS, {
                "optimizer": name, "generation": g, **gains[g], "cost": json_safe(res.best[g]), "t": t_pick.tolist(),
                "y": finite_list(steps[name][g][0]), "u": finite_list(steps[name][g][1]),
            })
            for g in range(len(res.best))
        ), units=STEP_UNITS)


def _echo(ctx: StageContext, cfg, plant: TuningPlant, outcome, names) -> None:
    result, Ts = outcome.result, plant.sample_time
    ctx.echo(f"tune: order-{plant.order} ARX model, Ts = {Ts:g} s, horizon {result['samples']} samples, cost {cfg.cost}, "
             f"controller {cfg.controller}" + ("" if cfg.paper_path else f", {len(result['plants'])} tuning plants")
             + (f", notch at {result['notch']['frequency_hz']:.4g} Hz" if result.get("notch") else "")
             + (f", shaper {'×'.join(m['kind'].upper() for m in result['shaper']['modes'])} "
                f"({len(result['shaper']['samples'])} impulses over {result['shaper']['duration']:.4g} s)"
                if result.get("shaper") else ""))
    for name in outcome.runs:
        e = result[name]
        gains = " ".join(f"{g}={e[g]:.6g}" for g in names)
        verdict = ""
        if not cfg.paper_path:
            verdict = "  feasible" if e["feasible"] else (
                f"  UNSTABLE on {', '.join(e['unstable_on'])}: no candidate stabilised every tuning plant; "
                f"this is the least unstable one") if e.get("unstable_on") else (
                f"  INFEASIBLE: no candidate met every constraint; this is the least-violating one "
                f"(violation {e['violation']:.3g}; binding: {', '.join(e['binding']) or MISSING})")
        ctx.echo(f"  {name.upper():3s} {gains}  cost={e['cost']:.6g}  "
                 f"({e['evaluations']} evaluations in {outcome.walls[name]:.2f} s, {e['cost_method']} evaluator)"
                 + (f"  at bounds: {', '.join(e['at_bounds'])}" if e["at_bounds"] else "") + verdict)
