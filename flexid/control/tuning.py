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
from typing import Callable, Mapping

import numpy as np

from flexid.control.loops import closed_loop_poles, step_responses_at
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
from flexid.documents import Beam, Normalization, Summary
from flexid.errors import ConfigError, DataError
from flexid.optim import OPTIMIZERS, OptimResult
from flexid.optim.base import at_bound

__all__ = ["BeamSource", "TuningPlant", "TuneOutcome", "tune_controller", "tuning_plants", "rank_to_cost"]


@dataclass(frozen=True)
class TuningPlant:
    """The ARX model tune works on (identify/model.json's selected order, or tune.model_order's), normalised.

    ``a``: a1 … an of A(q⁻¹) (built-in integrators included), ``b``: B's coefficients, ``nk``: input delay
    (samples), ``sample_time``: s; ``modes``: the model's identified modes (model.json ``modes``: dicts with
    ``frequency_hz``, ``damping_ratio``; the notch and the shaper design on them); for ``tune.plants:
    model_samples``, ``a_prime`` (A without its ``integrators``) and ``parameter_covariance`` σ̂²(ΦᵀΦ)⁻¹.
    """

    a: np.ndarray
    b: np.ndarray
    nk: int
    order: int
    sample_time: float
    modes: list | None = None
    a_prime: np.ndarray | None = None
    parameter_covariance: np.ndarray | None = None
    integrators: int = 0


@dataclass(frozen=True)
class BeamSource:
    """The simulated beam, to rebuild FD variants: properties, FD sections, Δt and the simulated ζ."""

    props: object  # flexid.plant.beam.BeamProperties
    sections: int
    time_step: float
    damping_ratio: float

    @classmethod
    def from_summary(cls, summary: Summary | Mapping) -> "BeamSource":
        """From ``simulate/summary.json``: its :class:`flexid.documents.Summary`, or the parsed JSON (validated as
        one: ``pydantic.ValidationError`` on a malformed one)."""
        from flexid.plant.beam import BeamProperties

        s = summary if isinstance(summary, Summary) else Summary.model_validate(summary)
        props = BeamProperties(**{k: getattr(s.beam, k) for k in Beam.model_fields})
        return cls(props, s.sections, s.sample_time, s.damping_ratio)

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


@dataclass(frozen=True)
class PlantSource:
    """What a plant kind is built from: the ARX model (normalised units), its normalisation and the beam."""

    a: np.ndarray
    b: np.ndarray
    nk: int
    Ts: float
    u_scale: float
    y_scale: float
    beam: BeamSource | None
    #: ``(name, a, b)`` of :func:`uncertainty_models` (the model_samples / model_modes kinds)
    uncertain: tuple = ()


def _model_plants(cfg, src: PlantSource) -> list[LoopPlant]:
    return [model_plant(src.a, src.b, src.nk, src.Ts, src.u_scale)]


def _fd_plants(cfg, src: PlantSource) -> list[LoopPlant]:
    if src.beam is None:
        raise ConfigError("tune.plants: 'fd' needs the simulated beam (simulate/summary.json)")
    hold = fd_hold(src.Ts, src.beam.time_step)
    return [fd_plant(src.beam.state_space(z, m), hold, src.u_scale, src.y_scale, damping_ratio=z, payload_mass=m)
            for z, m in fd_variants(src.beam, cfg.variants)]


def _uncertain_plants(prefix: str):
    def build(cfg, src: PlantSource) -> list[LoopPlant]:
        return [dataclasses.replace(model_plant(a_i, b_i, src.nk, src.Ts, src.u_scale), name=n)
                for n, a_i, b_i in src.uncertain if n.startswith(prefix)]
    return build


#: the values of ``tune.plants``, in the order their plants are listed: name → ``builder(tune_cfg, PlantSource) ->
#: [LoopPlant, …]`` (a new kind goes here and in the ``tune.plants`` setting); model_samples and model_modes are the
#: identified model's uncertainty, for a recording without an FD simulator (flexid.ident.uncertainty)
PLANT_KINDS: dict[str, Callable] = {"model": _model_plants, "fd": _fd_plants,
                                    "model_samples": _uncertain_plants("model_sample:"),
                                    "model_modes": _uncertain_plants("model_modes:")}

#: spawn key (under the run seed) of the model_samples draw, apart from every optimiser's stream
SAMPLES_STREAM = 1 << 17


def uncertainty_models(cfg, plant: TuningPlant, seed: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``(name, a, b)`` of the ``model_samples`` and ``model_modes`` plants (:mod:`flexid.ident.uncertainty`).

    ``plant`` is the tuned model with its ``a_prime``, ``integrators`` and ``parameter_covariance``
    (model.json); the samples are drawn from ``default_rng((seed, SAMPLES_STREAM))``.
    """
    from flexid.ident.uncertainty import model_samples, perturbed_modes

    u = cfg.uncertainty
    out = []
    if "model_samples" in cfg.plants:
        cov = plant.parameter_covariance
        if cov is None or plant.a_prime is None:
            raise DataError("tune.plants: 'model_samples' needs the parameter covariance of the tuned order in "
                            "identify/model.json (written by this flexid's identify: rerun it)")
        draws = model_samples(plant.a_prime, plant.b, np.asarray(cov, dtype=float), plant.integrators,
                              u.samples, np.random.default_rng((seed, SAMPLES_STREAM)))
        out += [(f"model_sample:{i}", a_i, b_i) for i, (a_i, b_i) in enumerate(draws)]
    if "model_modes" in cfg.plants:
        out += [(f"model_modes:{label}", a_i, b_i) for label, a_i, b_i in
                perturbed_modes(plant.a, plant.b, plant.sample_time, u.frequency_percent / 100, u.damping_factor)]
    return out


def _idle_mode_models(uncertain, a) -> list[str]:
    """A warning when every ``model_modes`` model is the model itself (nothing moved: a tuning plant that adds cost
    and no robustness)."""
    modes = [a_i for name, a_i, _ in uncertain if name.startswith("model_modes:")]
    a = np.asarray(a, dtype=float)
    # equal to the rounding of dividing out and multiplying back a pole pair (frequency_percent 0, damping_factor 1)
    if not modes or not all(a_i.shape == a.shape and np.allclose(a_i, a, rtol=1e-12, atol=1e-12) for a_i in modes):
        return []
    return [f"tune.plants: model_modes: its {len(modes)} models equal the tuned model (it has no lightly damped mode "
            f"to move, or tune.uncertainty moves none: frequency_percent 0 with damping_factor 1); they add no "
            f"robustness (use model_samples for the model's uncertainty)"]


def tuning_plants(cfg, a, b, nk: int, Ts: float, u_scale: float, y_scale: float, beam: BeamSource | None,
                  uncertain: tuple = ()) -> list[LoopPlant]:
    """The plants of ``tune.plants``, kind by kind in :data:`PLANT_KINDS` order (model, the FD variants,
    then the models of :func:`uncertainty_models`, ``uncertain``)."""
    src = PlantSource(a, b, nk, Ts, u_scale, y_scale, beam, tuple(uncertain))
    return [p for kind in PLANT_KINDS if kind in cfg.plants for p in PLANT_KINDS[kind](cfg, src)]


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


def tune_shaper(cfg, modes, Ts: float, K: int):
    """The shaper of ``tune.shaper`` on the controller grid (a :class:`~flexid.control.shaping.GridShaper`), or None.

    ``ConfigError`` naming the key for a mode the model lacks, a frequency at or above Nyquist, or
    impulses that do not fit the horizon.
    """
    if cfg.shaper is None:
        return None
    from flexid.control.shaping import build_shaper

    try:
        return build_shaper(cfg.shaper, modes, Ts, "tune.shaper", horizon_samples=K)
    except ValueError as exc:  # the horizon is the key to change as much as the shaper (as evaluate.open_loop.duration)
        raise ConfigError(f"{exc} (tune.horizon: {cfg.horizon:g} s)" if "horizon" in str(exc) else str(exc)) from None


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


@dataclass(frozen=True)
class TuneSetup:
    """The problem every optimiser solves: the ARX model, the controller structure, the box, K."""

    a: np.ndarray
    b: np.ndarray
    nk: int
    Ts: float
    K: int
    structure: PIDStructure
    notch: Notch | None
    lo: np.ndarray
    hi: np.ndarray
    u_scale: float
    y_scale: float
    #: ``(name, a, b)`` of the model_samples / model_modes plants (:func:`uncertainty_models`)
    uncertain: tuple = ()
    shaper: object = None  # tune.shaper on the controller grid (flexid.control.shaping.GridShaper), docs/shaping.md


def _setup(plant: TuningPlant, cfg, normalization: Normalization | None) -> TuneSetup:
    a, b, nk, Ts = plant.a, plant.b, plant.nk, plant.sample_time
    check_filter_coefficient(cfg.filter_coefficient, Ts)
    K = int(round(cfg.horizon / Ts))
    if K < 2:
        raise ConfigError(f"tune.horizon: {cfg.horizon:g} s is shorter than two samples of the model ({Ts:g} s)")
    notch = design_notch(cfg.notch, plant.modes, Ts) if cfg.notch.enabled else None
    structure = PIDStructure.named(cfg.controller, cfg.filter_coefficient, Ts, notch)
    lo, hi = np.array([getattr(cfg.bounds, g) for g in structure.gain_names], dtype=float).T
    u_scale, y_scale = (normalization.u_scale, normalization.y_scale) if normalization is not None else (1.0, 1.0)
    return TuneSetup(a, b, nk, Ts, K, structure, notch, lo, hi, u_scale, y_scale, shaper=tune_shaper(cfg, plant.modes, Ts, K))


class PaperEvaluator:
    """The paper path (eq. 24 on the model alone): one :class:`StepCost` shared by every optimiser,
    its accuracy checked once on candidates of its own random stream, so the verdict (and every cost
    after it) is the same whichever optimisers run. Unstable costs are ``inf``."""

    cutoff = np.inf  # every finite ranked value is a stable candidate
    description = ("doubling: exact finite-horizon sum of the delta-operator loop, O(log K); simulation: every sample, "
                   "regressor coordinates; chosen per run by a check against a long-double simulation (docs/tuning.md)")

    def __init__(self, cfg, setup: TuneSetup, seed: int, beam):
        self.cost = StepCost(setup.a, setup.b, cfg.filter_coefficient, setup.Ts, setup.K, cfg.reference, cfg.cost,
                             setup.nk)
        probes = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(CHECK_STREAM,)))
        self.cost(setup.lo + (setup.hi - setup.lo) * probes.random((CHECK_CANDIDATES, setup.lo.size)))
        self.methods: dict[str, tuple] = {}

    def cost_for(self, name: str):
        return self.cost

    def finish(self, name: str, cost, res: OptimResult, warnings: list[str]) -> None:
        block = cost.simulation_block if cost.method == "simulation" else None
        self.methods[name] = (cost.method, cost.check_error, block)
        if cost.check_error > StepCost.CHECK_TOLERANCE:
            warnings.append(f"{name}: the cost evaluator's check against a long-double simulation is off by "
                            f"{cost.check_error:.2g} relative (> {StepCost.CHECK_TOLERANCE:g})")

    def header(self) -> dict:
        return {}

    def entry(self, name: str, res: OptimResult, warnings: list[str]) -> dict:
        method, check, block = self.methods[name]
        if not np.isfinite(res.cost):
            warnings.append(f"{name}: the tuned controller is UNSTABLE on the model (no candidate "
                            f"{OPTIMIZERS[name].label} tried gave a stable loop)")
        return {"history": res.best, "cost_method": method, "cost_check_error": check, "cost_simulation_block": block}


class RobustEvaluator:
    """Every other configuration: a :class:`RobustCost` per optimiser on the plants of
    ``tune.plants`` (worst plant, constraints, the feasibility ranking of ``docs/tuning.md``); the
    tuned gains are evaluated once more with every spectral radius for the record."""

    cutoff = UNSTABLE_RANK  # ranked values from here on are unstable candidates
    description = ("per-sample batched simulation of every candidate on every tuning plant; worst plant's cost; "
                   "feasibility ranking J/(1+J) feasible, 1 + V/(1+V) infeasible, 2 + S/(1+S) unstable "
                   "(V: total relative violation, S: total excess of the spectral radius over 1; docs/tuning.md)")

    def __init__(self, cfg, setup: TuneSetup, seed: int, beam):
        self.cfg, self.setup = cfg, setup
        self.plants = tuning_plants(cfg, setup.a, setup.b, setup.nk, setup.Ts, setup.u_scale, setup.y_scale, beam,
                                    setup.uncertain)
        self.limits = cfg.constraints.limits()
        self.final: dict[str, object] = {}

    def cost_for(self, name: str):
        ld, s = self.cfg.load_disturbance, self.setup
        # the shaped reference step over the horizon (docs/shaping.md), None without a shaper; the error stays R − y
        seq = None if s.shaper is None else self.cfg.reference * s.shaper.step_levels(s.K)
        return RobustCost(self.plants, s.structure, s.K, self.cfg.reference, self.cfg.cost, load_amplitude=ld.amplitude,
                          load_weight=ld.weight, constraints=self.limits, settling_band=self.cfg.settling_band,
                          reference_sequence=seq)

    def finish(self, name: str, cost, res: OptimResult, warnings: list[str]) -> None:
        self.final[name] = cost.evaluate(res.x[None, :], radius=True)

    def header(self) -> dict:
        return {"plants": [{"name": p.name, "damping_ratio": p.damping_ratio, "payload_mass": p.payload_mass}
                           for p in self.plants],
                "load_disturbance": self.cfg.load_disturbance.model_dump(), "constraint_limits": self.limits,
                "settling_band": self.cfg.settling_band,
                # the models themselves, so evaluate's robustness table uses the same ones
                **({"uncertainty_models": [{"name": n, "a": a_i, "b": b_i} for n, a_i, b_i in self.setup.uncertain]}
                   if self.setup.uncertain else {})}

    def entry(self, name: str, res: OptimResult, warnings: list[str]) -> dict:
        ev, plants = self.final[name], self.plants
        out = {"history": rank_to_cost(res.best), "cost_method": "per-sample simulation", "cost_check_error": None,
               "cost_simulation_block": None, "rank_value": float(ev.value[0]), "cost": float(ev.cost[0]),
               "feasible": bool(ev.feasible[0]), "violation": float(ev.violation[0]),
               "stable": bool(ev.stable[:, 0].all()), "history_rank": res.best,
               "constraints": {c: {p.name: float(ev.constraints[c][i, 0]) for i, p in enumerate(plants)}
                               for c in self.limits},
               "per_plant": {p.name: {"cost": float(ev.plant_cost[i, 0]), "stable": bool(ev.stable[i, 0]),
                                      "spectral_radius": float(ev.spectral_radius[i, 0]),
                                      **{k: float(v[i, 0]) for k, v in ev.metrics.items()}}
                             for i, p in enumerate(plants)},
               "binding": binding_constraints(ev, self.limits, plants),
               "unstable_on": [p.name for i, p in enumerate(plants) if not ev.stable[i, 0]]}
        if out["unstable_on"]:
            warnings.append(f"{name}: the tuned controller is UNSTABLE on {', '.join(out['unstable_on'])} "
                            f"(no candidate {OPTIMIZERS[name].label} tried stabilised every tuning plant; this is the "
                            f"least unstable one, total spectral-radius excess {float(ev.instability[0]):.3g})")
        return out


def _run_optimizers(cfg, evaluator, setup: TuneSetup, seed: int, progress, warnings: list[str]):
    """Every optimiser of ``tune.optimizers`` on the evaluator's cost, each from its own random stream."""
    runs: dict[str, OptimResult] = {}
    walls: dict[str, float] = {}
    counts: dict[str, int] = {}
    for name in cfg.optimizers:
        cost = evaluator.cost_for(name)
        before = cost.evaluations
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(OPTIMIZERS[name].stream,)))
        opt, settings = OPTIMIZERS[name], getattr(cfg, name)
        t0 = time.perf_counter()
        with (progress(settings.generation_count, f"{opt.label} generations") if progress is not None
              else nullcontext()) as bar:
            res = opt.run(cost, setup.lo, setup.hi, settings, rng, None if bar is None else (lambda _i: bar.update(1)))
        walls[name] = time.perf_counter() - t0
        counts[name] = cost.evaluations - before
        runs[name] = res
        evaluator.finish(name, cost, res, warnings)
    return runs, walls, counts


def _require_a_stable_run(runs, cutoff: float, cfg, names) -> None:
    if not any(np.isfinite(res.cost) and res.cost < cutoff for res in runs.values()):
        bounds = ", ".join(f"{g} {list(getattr(cfg.bounds, g))}" for g in names)
        raise ConfigError(
            f"tune.bounds: no gain vector the optimisers tried stabilises the loop on every tuning plant "
            f"({bounds}); widen or move the bounds, or change tune.filter_coefficient or tune.model_order"
        )


def _step_responses(runs, cfg, setup: TuneSetup) -> tuple[dict, np.ndarray]:
    """Step responses (model) of the best-so-far of every generation (through the shaper, if any),
    distinct gains simulated once, all of them together by :func:`step_responses_at`."""
    K, Ts, s = setup.K, setup.Ts, setup.structure
    stride = -(-K // cfg.step_points)
    count = -(-K // stride)
    distinct = {x.tobytes(): x for res in runs.values() for x in res.best_x}  # one optimiser and generation at least
    G = np.array(list(distinct.values()))
    Y, U = step_responses_at(setup.a, setup.b, G, cfg.filter_coefficient, Ts, stride, count, cfg.reference,
                             setup.nk, structure=s, shaper=setup.shaper)
    cache = {key: (Y[i], U[i]) for i, key in enumerate(distinct)}
    steps = {name: [cache[x.tobytes()] for x in res.best_x] for name, res in runs.items()}
    return steps, np.arange(count) * stride * Ts


def _header(plant: TuningPlant, cfg, setup: TuneSetup, normalization: Normalization | None, evaluator) -> dict:
    return {
        "model_order": plant.order, "model_order_setting": cfg.model_order,
        "na": int(np.size(setup.a)), "nb": int(np.size(setup.b)), "nk": setup.nk, "a": setup.a, "b": setup.b,
        "sample_time": setup.Ts,
        "normalization": None if normalization is None else normalization.model_dump(exclude_unset=True),  # as model.json
        "filter_coefficient": cfg.filter_coefficient,
        "horizon": cfg.horizon, "samples": setup.K, "reference": cfg.reference, "cost": cfg.cost,
        "controller": cfg.controller, "notch": setup.notch.as_dict() if setup.notch is not None else None,
        "bounds": {g: list(getattr(cfg.bounds, g)) for g in setup.structure.gain_names},
        "cost_evaluator": evaluator.description,
        **evaluator.header(),
        **({"shaper": setup.shaper.as_dict()} if setup.shaper is not None else {}),
    }


def _entry(name: str, res: OptimResult, count: int, seed: int, setup: TuneSetup, cfg, evaluator,
           warnings: list[str]) -> dict:
    """One optimiser's ``result.json`` entry; the evaluator adds (and may override) its own fields."""
    x, s = res.x, setup.structure
    poles = closed_loop_poles(setup.a, setup.b, x[0], x[1], x[2], cfg.filter_coefficient, setup.Ts, setup.nk,
                              structure=s)
    entry = {g: float(v) for g, v in zip(s.gain_names, x)}
    entry.update({
        "cost": res.cost, "evaluations": int(count), "history": None, "history_population_best": res.generation_best,
        "history_mean": res.mean, "history_worst": res.worst, "history_unstable": res.unstable, "seed": seed,
        "seed_stream": OPTIMIZERS[name].stream, "poles": [[float(z.real), float(z.imag)] for z in poles],
        "spectral_radius": float(np.abs(poles).max()) if poles.size else 0.0, "stable": bool(np.isfinite(res.cost)),
        "cost_method": None, "cost_check_error": None, "cost_simulation_block": None,
        # the gains on a bound of the box (flexid.optim.base.at_bound; DE does not clip to the box)
        "at_bounds": [g for g, v, lo, hi in zip(s.gain_names, x, setup.lo, setup.hi) if at_bound(v, lo, hi)],
        "feasible": bool(np.isfinite(res.cost)),
        "constraints": {},
    })
    entry.update(evaluator.entry(name, res, warnings))  # existing keys keep their place in result.json
    return entry


def _check_bounds(name: str, entry: dict, cfg, warnings: list[str]) -> None:
    """``tune.on_bound``: a gain on the box's edge is an error (``error``) or a warning."""
    if not entry["at_bounds"]:
        return
    if cfg.on_bound == "error":
        bad = entry["at_bounds"][0]
        raise ConfigError(
            f"tune.on_bound: {name.upper()} ended with {bad} = {entry[bad]:g} on its bound "
            f"tune.bounds.{bad} = {list(getattr(cfg.bounds, bad))}; widen the box (or set tune.on_bound: warn)"
        )
    warnings.append(f"{name}: {', '.join(entry['at_bounds'])} ended on a bound of the search box")


def tune_controller(plant: TuningPlant, cfg, seed: int, *, normalization: Normalization | None = None,
                    beam: BeamSource | None = None, progress: Callable | None = None) -> TuneOutcome:
    """Tune the PID of ``tune.controller`` by every optimiser of ``tune.optimizers``.

    Parameters
    ----------
    plant : TuningPlant
        The ARX model to tune on.
    cfg : TuneConfig
        The ``tune:`` section.
    seed : int
        The run seed (each optimiser draws from its own stream under it).
    normalization : flexid.documents.Normalization, optional
        The model's ``u_scale``, ``y_scale`` (N m and m per normalised unit; none: 1).
    beam : BeamSource, optional
        Needed for ``tune.plants: [.., fd]``.
    progress : callable, optional
        ``progress(total, label)`` → a context manager with ``update(n)`` (the stage's progress bar).

    Returns
    -------
    TuneOutcome
    """
    setup = _setup(plant, cfg, normalization)
    warnings: list[str] = []
    if not cfg.paper_path:
        setup = dataclasses.replace(setup, uncertain=tuple(uncertainty_models(cfg, plant, seed)))
        warnings += _idle_mode_models(setup.uncertain, plant.a)
    # the cost evaluator: PaperEvaluator when tune is the paper's problem (TuneConfig.paper_path), else RobustEvaluator
    evaluator = (PaperEvaluator if cfg.paper_path else RobustEvaluator)(cfg, setup, seed, beam)
    runs, walls, counts = _run_optimizers(cfg, evaluator, setup, seed, progress, warnings)
    _require_a_stable_run(runs, evaluator.cutoff, cfg, setup.structure.gain_names)
    steps, t_pick = _step_responses(runs, cfg, setup)
    result = _header(plant, cfg, setup, normalization, evaluator)
    for name, res in runs.items():
        result[name] = _entry(name, res, counts[name], seed, setup, cfg, evaluator, warnings)
        _check_bounds(name, result[name], cfg, warnings)
    ranked = {n: result[n].get("rank_value", runs[n].cost) for n in runs}
    finite = {n: v for n, v in ranked.items() if np.isfinite(v) and v < evaluator.cutoff}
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
