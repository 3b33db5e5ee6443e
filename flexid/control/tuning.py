"""The tune workflow: the PID tuned by the registered optimisers on the identified ARX model (and,
for robust tuning, on FD beam variants), with the records ``result.json`` and ``history.mcap``
are written from. The tune stage reads the artifacts, calls :func:`tune_controller` and writes.

Two evaluators: the paper path (eq. 24, the model alone, no constraints and no load term) uses
the exact step-cost evaluator :class:`~flexid.control.step_cost.StepCost` of 0.1; every other
configuration uses :class:`~flexid.control.robust.RobustCost` (worst plant, constraints, the
feasibility ranking of ``docs/tuning.md``).
"""

from __future__ import annotations

import dataclasses
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flexid.control.loops import closed_loop_poles, step_response_at
from flexid.control.pid import Notch, PIDStructure, check_filter_coefficient
from flexid.control.robust import (
    CONSTRAINTS,
    UNSTABLE_RANK,
    LoopPlant,
    RobustCost,
    fd_plant,
    model_plant,
)
from flexid.control.step_cost import StepCost
from flexid.errors import ConfigError, DataError
from flexid.optim import OPTIMIZERS, OptimResult
from flexid.optim.base import at_bound

__all__ = ["BeamSource", "TuneOutcome", "tune_controller", "tuning_plants", "rank_to_cost"]


@dataclass(frozen=True)
class BeamSource:
    """The simulated beam, to rebuild FD variants: properties, FD sections, Δt and the simulated ζ."""

    props: object  # flexid.plant.beam.BeamProperties
    sections: int
    time_step: float
    damping_ratio: float

    @classmethod
    def from_summary(cls, summary: dict) -> "BeamSource":
        """From ``simulate/summary.json`` (``KeyError``/``TypeError`` on a malformed document)."""
        from flexid.plant.beam import BeamProperties

        beam = summary["beam"]
        props = BeamProperties(**{k: float(beam[k]) for k in ("length", "flexural_rigidity", "mass_per_length",
                                                               "hub_inertia", "payload_mass")})
        return cls(props, int(summary["sections"]), float(summary["sample_time"]), float(summary.get("damping_ratio", 0.0)))

    def state_space(self, damping_ratio: float, payload_mass: float):
        """The FD beam with this damping and payload (:func:`flexid.plant.beam.build_fd_model`), at Δt."""
        from flexid.plant.beam import build_fd_model

        props = dataclasses.replace(self.props, payload_mass=float(payload_mass))
        return build_fd_model(props, self.sections, self.time_step, float(damping_ratio)).state_space()


def fd_hold(Ts: float, fd_dt: float) -> int:
    """FD steps per controller sample; ``DataError`` unless Ts is a whole number of FD steps."""
    hold = int(round(Ts / fd_dt))
    if hold < 1 or abs(hold * fd_dt - Ts) > 1e-9 * Ts:
        raise DataError(
            f"the model's sample time {Ts:g} s is not a whole number of FD steps of {fd_dt:g} s; "
            f"the FD closed loop needs identify.decimate to be an integer"
        )
    return hold


def fd_variants(beam: BeamSource, variants) -> list[tuple[float, float]]:
    """``(ζ, payload)`` of every FD variant (the simulated beam's values where a list is empty)."""
    return variants.product(beam.damping_ratio, beam.props.payload_mass)


#: spawn key (under the run seed) of the model_samples draw, apart from every optimiser's stream
SAMPLES_STREAM = 1 << 17


def uncertainty_models(cfg, plant: dict, seed: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``(name, a, b)`` of the ``model_samples`` and ``model_modes`` plants (:mod:`flexid.ident.uncertainty`).

    ``plant`` is the tuned model with its ``a_prime``, ``integrators`` and ``parameter_covariance``
    (model.json); the samples are drawn from ``default_rng((seed, SAMPLES_STREAM))``.
    """
    from flexid.ident.uncertainty import model_samples, perturbed_modes

    u = cfg.uncertainty
    out = []
    if "model_samples" in cfg.plants:
        cov = plant.get("parameter_covariance")
        if cov is None or plant.get("a_prime") is None:
            raise DataError("tune.plants: 'model_samples' needs the parameter covariance of the tuned order in "
                            "identify/model.json (written by this flexid's identify: rerun it)")
        draws = model_samples(plant["a_prime"], plant["b"], np.asarray(cov, dtype=float), int(plant.get("integrators", 0)),
                              u.samples, np.random.default_rng((seed, SAMPLES_STREAM)))
        out += [(f"model_sample:{i}", a_i, b_i) for i, (a_i, b_i) in enumerate(draws)]
    if "model_modes" in cfg.plants:
        out += [(f"model_modes:{label}", a_i, b_i) for label, a_i, b_i in
                perturbed_modes(plant["a"], plant["b"], plant["sample_time"], u.frequency_percent / 100, u.damping_factor)]
    return out


def tuning_plants(cfg, a, b, nk: int, Ts: float, u_scale: float, y_scale: float, beam: BeamSource | None,
                  uncertain: list | None = None) -> list[LoopPlant]:
    """The plants of ``tune.plants``: the model, the FD variants (ZOH at the controller rate), and the
    models of :func:`uncertainty_models` (``uncertain``)."""
    plants = []
    if "model" in cfg.plants:
        plants.append(model_plant(a, b, nk, Ts, u_scale))
    for name, a_i, b_i in uncertain or ():
        plants.append(dataclasses.replace(model_plant(a_i, b_i, nk, Ts, u_scale), name=name))
    if "fd" in cfg.plants:
        if beam is None:
            raise ConfigError("tune.plants: 'fd' needs the simulated beam (simulate/summary.json)")
        hold = fd_hold(Ts, beam.time_step)
        for z, m in fd_variants(beam, cfg.variants):
            plants.append(fd_plant(beam.state_space(z, m), hold, u_scale, y_scale, damping_ratio=z, payload_mass=m))
    return plants


def design_notch(cfg, modes, Ts: float) -> Notch:
    """The notch of ``tune.notch`` at the ``cfg.mode``-th lowest identified mode (``model.json`` ``modes``)."""
    freqs = sorted(float(m["frequency_hz"]) for m in (modes or []) if np.isfinite(float(m["frequency_hz"])))
    if len(freqs) < cfg.mode:
        raise ConfigError(f"tune.notch.mode: {cfg.mode} needs that many identified modes in model.json "
                        f"(it lists {len(freqs)}); choose a lower mode or disable tune.notch")
    f = freqs[cfg.mode - 1]
    if not 0 < f < 0.5 / Ts:
        raise ConfigError(f"tune.notch: mode {cfg.mode} at {f:g} Hz is not below Nyquist ({0.5 / Ts:g} Hz)")
    return Notch(f, float(cfg.zeta_zero), float(cfg.zeta_pole), float(Ts))


def rank_to_cost(v: np.ndarray) -> np.ndarray:
    """The cost ``J`` of a ranked value ``J/(1 + J)`` (feasible); ``nan`` for an infeasible one (≥ 1)."""
    v = np.asarray(v, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(v < 1.0, v / (1.0 - v), np.nan)


@dataclass
class TuneOutcome:
    """What the tune stage writes: ``result`` (the ``result.json`` dict), the optimisers' runs,
    the step responses of each generation's best (``steps[name] = [(y, u), …]``) at ``t_pick``."""

    result: dict
    runs: dict[str, OptimResult]
    steps: dict[str, list]
    t_pick: np.ndarray
    walls: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


#: spawn key (under the run seed) of the candidates on which the paper path's evaluator checks
#: its accuracy (:class:`~flexid.control.step_cost.StepCost`), apart from every optimiser's stream
CHECK_STREAM = 1 << 16
#: candidates drawn uniformly in the box for that check; its first stable ones are checked. If none
#: is stable the first population of the first optimiser decides, as StepCost does on its own
CHECK_CANDIDATES = 64

#: a gain within this fraction of the box width from a bound counts as on it (DE does not clip to the box)
BOUND_TOLERANCE = 1e-4


def _at_bounds(names, x, lo, hi) -> list[str]:
    return [g for g, v, l, h in zip(names, x, lo, hi) if at_bound(v, l, h, BOUND_TOLERANCE)]  # flexid.optim.base


def tune_controller(plant: dict, cfg, seed: int, *, normalization: dict | None = None, beam: BeamSource | None = None,
                    progress: Callable | None = None) -> TuneOutcome:
    """Tune the PID of ``tune.controller`` by every optimiser of ``tune.optimizers``.

    Parameters
    ----------
    plant : dict
        ``a``, ``b``, ``nk``, ``order``, ``sample_time`` of the ARX model to tune on.
    cfg : TuneConfig
        The ``tune:`` section.
    seed : int
        The run seed (each optimiser draws from its own stream under it).
    normalization : dict
        ``u_scale``, ``y_scale`` of the model (N m and m per normalised unit).
    beam : BeamSource, optional
        Needed for ``tune.plants: [.., fd]``.
    progress : callable, optional
        ``progress(total, label)`` → a context manager with ``update(n)`` (the stage's progress bar).

    Returns
    -------
    TuneOutcome
    """
    a, b, nk, Ts = plant["a"], plant["b"], plant["nk"], plant["sample_time"]
    N = cfg.filter_coefficient
    check_filter_coefficient(N, Ts)
    K = int(round(cfg.horizon / Ts))
    if K < 2:
        raise ConfigError(f"tune.horizon: {cfg.horizon:g} s is shorter than two samples of the model ({Ts:g} s)")
    notch = design_notch(cfg.notch, plant.get("modes"), Ts) if cfg.notch.enabled else None
    structure = PIDStructure.named(cfg.controller, N, Ts, notch)
    names = structure.gain_names
    lo = np.array([getattr(cfg.bounds, g)[0] for g in names], dtype=float)
    hi = np.array([getattr(cfg.bounds, g)[1] for g in names], dtype=float)
    norm = normalization or {}
    u_scale, y_scale = float(norm.get("u_scale", 1.0)), float(norm.get("y_scale", 1.0))
    paper = cfg.paper_path
    uncertain = [] if paper else uncertainty_models(cfg, plant, seed)
    plants: list[LoopPlant] = [] if paper else tuning_plants(cfg, a, b, nk, Ts, u_scale, y_scale, beam, uncertain)
    limits = cfg.constraints.limits()

    def make_cost():
        if paper:
            return StepCost(a, b, N, Ts, K, cfg.reference, cfg.cost, nk)
        ld = cfg.load_disturbance
        return RobustCost(plants, structure, K, cfg.reference, cfg.cost, load_amplitude=ld.amplitude,
                          load_weight=ld.weight, constraints=limits, settling_band=cfg.settling_band)

    runs: dict[str, OptimResult] = {}
    walls: dict[str, float] = {}
    counts: dict[str, int] = {}
    methods: dict[str, tuple] = {}
    warnings: list[str] = []
    final: dict[str, object] = {}
    # the paper path's evaluator checks its accuracy on this plant once, on candidates of its own
    # random stream, so the verdict (and every cost after it) is the same whichever optimisers run
    shared = None
    if paper:
        shared = make_cost()
        probes = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(CHECK_STREAM,)))
        shared(lo + (hi - lo) * probes.random((CHECK_CANDIDATES, lo.size)))
    for name in cfg.optimizers:
        cost = shared if paper else make_cost()
        evaluations_before = cost.evaluations
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(OPTIMIZERS[name].stream,)))
        opt = OPTIMIZERS[name]
        settings = getattr(cfg, name)
        t0 = time.perf_counter()
        with (progress(settings.generation_count, f"{opt.label} generations") if progress is not None
              else nullcontext()) as bar:
            res = opt.run(cost, lo, hi, settings, rng, None if bar is None else (lambda _i: bar.update(1)))
        walls[name] = time.perf_counter() - t0
        counts[name] = cost.evaluations - evaluations_before
        runs[name] = res
        if paper:
            methods[name] = (cost.method, cost.check_error, cost.simulation_block if cost.method == "simulation" else None)
            if cost.check_error > StepCost.CHECK_TOLERANCE:
                warnings.append(f"{name}: the cost evaluator's check against a long-double simulation is off by "
                                f"{cost.check_error:.2g} relative (> {StepCost.CHECK_TOLERANCE:g})")
        else:
            methods[name] = ("per-sample simulation", None, None)
            final[name] = cost.evaluate(res.x[None, :])
    cutoff = np.inf if paper else UNSTABLE_RANK  # ranked values from here on are unstable candidates

    def stable_value(v) -> bool:
        return bool(np.isfinite(v) and v < cutoff)

    if not any(stable_value(res.cost) for res in runs.values()):
        bounds = ", ".join(f"{g} {list(getattr(cfg.bounds, g))}" for g in names)
        raise ConfigError(
            f"tune.bounds: no gain vector the optimisers tried stabilises the loop on every tuning plant "
            f"({bounds}); widen or move the bounds, or change tune.filter_coefficient or tune.model_order"
        )

    # step responses (model) of the best-so-far of every generation (distinct gains simulated once)
    stride = -(-K // cfg.step_points)
    count = -(-K // stride)
    t_pick = np.arange(count) * stride * Ts
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def response(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes()
        if key not in cache:
            w = x[3] if structure.two_dof else 1.0
            out = step_response_at(a, b, x[0], x[1], x[2], N, Ts, stride, count, cfg.reference, nk,
                                   structure=structure, setpoint_weight=w)
            cache[key] = (out.y, out.u)
        return cache[key]

    steps: dict[str, list] = {}
    total = sum(len(res.best) for res in runs.values())
    with (progress(total, "step responses") if progress is not None else nullcontext()) as bar:
        for name, res in runs.items():
            steps[name] = []
            for x in res.best_x:
                steps[name].append(response(x))
                if bar is not None:
                    bar.update(1)

    result: dict = {
        "model_order": plant["order"],
        "model_order_setting": cfg.model_order,
        "na": int(np.size(a)),
        "nb": int(np.size(b)),
        "nk": nk,
        "a": a,
        "b": b,
        "sample_time": Ts,
        "normalization": normalization,
        "filter_coefficient": N,
        "horizon": cfg.horizon,
        "samples": K,
        "reference": cfg.reference,
        "cost": cfg.cost,
        "controller": cfg.controller,
        "notch": notch.as_dict() if notch is not None else None,
        "bounds": {g: list(getattr(cfg.bounds, g)) for g in names},
        "cost_evaluator": (
            "doubling: exact finite-horizon sum of the delta-operator loop, O(log K); simulation: every sample, "
            "regressor coordinates; chosen per run by a check against a long-double simulation (docs/tuning.md)"
            if paper else
            "per-sample batched simulation of every candidate on every tuning plant; worst plant's cost; "
            "feasibility ranking J/(1+J) feasible, 1 + V/(1+V) infeasible, 2 + S/(1+S) unstable "
            "(V: total relative violation, S: total excess of the spectral radius over 1; docs/tuning.md)"
        ),
    }
    if not paper:
        result["plants"] = [{"name": p.name, "damping_ratio": p.damping_ratio, "payload_mass": p.payload_mass}
                            for p in plants]
        if uncertain:  # the models themselves, so evaluate's robustness table uses the same ones
            result["uncertainty_models"] = [{"name": n, "a": a_i, "b": b_i} for n, a_i, b_i in uncertain]
        result["load_disturbance"] = cfg.load_disturbance.model_dump()
        result["constraint_limits"] = limits
        result["settling_band"] = cfg.settling_band
    for name, res in runs.items():
        x = res.x
        poles = closed_loop_poles(a, b, x[0], x[1], x[2], N, Ts, nk, structure=structure)
        rho = float(np.abs(poles).max()) if poles.size else 0.0
        entry = {g: float(v) for g, v in zip(names, x)}
        hist = res.best
        entry.update({
            "cost": res.cost,
            "evaluations": int(counts[name]),
            "history": hist if paper else rank_to_cost(hist),
            "history_population_best": res.generation_best,
            "history_mean": res.mean,
            "history_worst": res.worst,
            "history_unstable": res.unstable,
            "seed": seed,
            "seed_stream": OPTIMIZERS[name].stream,
            "poles": [[float(z.real), float(z.imag)] for z in poles],
            "spectral_radius": rho,
            "stable": bool(np.isfinite(res.cost)),
            "cost_method": methods[name][0],
            "cost_check_error": methods[name][1],
            "cost_simulation_block": methods[name][2],
            "at_bounds": _at_bounds(names, x, lo, hi),
            "feasible": bool(np.isfinite(res.cost)),
            "constraints": {},
        })
        if not paper:
            ev = final[name]
            entry["rank_value"] = float(ev.value[0])
            entry["cost"] = float(ev.cost[0])
            entry["feasible"] = bool(ev.feasible[0])
            entry["violation"] = float(ev.violation[0])
            entry["stable"] = bool(ev.stable[:, 0].all())
            entry["history_rank"] = res.best
            entry["constraints"] = {c: {p.name: float(ev.constraints[c][i, 0]) for i, p in enumerate(plants)} for c in limits}
            entry["per_plant"] = {
                p.name: {"cost": float(ev.plant_cost[i, 0]), "stable": bool(ev.stable[i, 0]),
                         "spectral_radius": float(ev.spectral_radius[i, 0]),
                         **{k: float(v[i, 0]) for k, v in ev.metrics.items()}}
                for i, p in enumerate(plants)
            }
            entry["binding"] = binding_constraints(ev, limits, plants)
            entry["unstable_on"] = [p.name for i, p in enumerate(plants) if not ev.stable[i, 0]]
            if entry["unstable_on"]:
                warnings.append(f"{name}: the tuned controller is UNSTABLE on {', '.join(entry['unstable_on'])} "
                                f"(no candidate {OPTIMIZERS[name].label} tried stabilised every tuning plant; this is the "
                                f"least unstable one, total spectral-radius excess {float(ev.instability[0]):.3g})")
        elif not entry["stable"]:
            warnings.append(f"{name}: the tuned controller is UNSTABLE on the model (no candidate "
                            f"{OPTIMIZERS[name].label} tried gave a stable loop)")
        result[name] = entry
        if entry["at_bounds"]:
            msg = f"{name}: {', '.join(entry['at_bounds'])} ended on a bound of the search box"
            if cfg.on_bound == "error":
                bad = entry["at_bounds"][0]
                raise ConfigError(
                    f"tune.on_bound: {name.upper()} ended with {bad} = {entry[bad]:g} on its bound "
                    f"tune.bounds.{bad} = {list(getattr(cfg.bounds, bad))}; widen the box (or set tune.on_bound: warn)"
                )
            warnings.append(msg)
    ranked = {n: (result[n].get("rank_value", runs[n].cost)) for n in runs}
    finite = {n: v for n, v in ranked.items() if stable_value(v)}
    result["best_optimizer"] = min(finite, key=finite.get) if finite else None
    return TuneOutcome(result=result, runs=runs, steps=steps, t_pick=t_pick, walls=walls, warnings=warnings)


def binding_constraints(ev, limits: dict, plants, tolerance: float = 0.01) -> list[str]:
    """``constraint@plant`` pairs violated or within ``tolerance`` (relative) of their limit, for candidate 0."""
    out = []
    for c, limit in limits.items():
        sense = CONSTRAINTS[c][0]
        for i, p in enumerate(plants):
            v = float(ev.constraints[c][i, 0])
            if not np.isfinite(v):
                if sense == "max":
                    out.append(f"{c}@{p.name}")
                continue
            if (sense == "max" and v >= limit * (1 - tolerance)) or (sense == "min" and v <= limit + tolerance * abs(limit)):
                out.append(f"{c}@{p.name}")
    return out
