"""``tune:`` section: the discrete PID of eq. 24 tuned by the registered optimisers (paper Secs. 3–4).

The allowed ``cost`` names, the ``optimizers`` names and one ``tune.<optimizer>`` section per
registered optimiser come from the registries (:data:`flexid.control.cost.COSTS`,
:data:`flexid.optim.OPTIMIZERS`): :func:`tune_model` builds the section's model from them.
"""

from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import Field, create_model, field_validator, model_validator

from flexid.control.cost import COSTS
from flexid.control.shaping import ShaperSettings
from flexid.limits import (
    MAX_HORIZON_SAMPLES,  # the one cap of a tuning horizon (result.json too)
)
from flexid.optim import OPTIMIZERS
from flexid.settings.base import Section, distinct
from flexid.settings.simulate import MAX_PAYLOAD

#: most cost evaluations one optimiser may spend (its ``evaluation_count``: population × generations);
#: the paper's GA and PSO spend 5 000 each
MAX_EVALUATIONS = 1_000_000

#: most FD beams a ``variants`` section may describe (the product of its lists); each is simulated over the
#: whole horizon for every candidate (tune) or every controller (evaluate); the recommended config uses 4
MAX_VARIANTS = 100
#: most closed-loop state updates one tuning off the paper path may spend: horizon samples × plants ×
#: scenarios (step, and the load step if weighted) × states² × cost evaluations. The recommended config
#: spends 1.7e11; the paper config with ``plants: [fd]`` would spend 8.8e12 (about 1.5 h)
MAX_TUNE_WORK = 2e12
#: state updates a second of the per-sample closed-loop simulation (flexid.control.robust.RobustCost.simulate,
#: 42 states, 1 thread), measured on the 2-core development machine: for the estimate in the message only
REFERENCE_RATE = 1.5e9
#: most bytes the per-sample responses of one generation may take off the paper path: 16 × horizon samples ×
#: plants × scenarios × candidates (outputs and controls, float64); the recommended config takes 10 MB
MAX_TUNE_MEMORY = 2e9

Interval = tuple[float, float]


class GainBounds(Section):
    kp: Interval = Field((0.0, 10.0), description="search interval of the proportional gain Kp, 1")
    ki: Interval = Field((0.0, 10.0), description="search interval of the integral gain Ki, 1/s")
    kd: Interval = Field((0.0, 1.0), description="search interval of the derivative gain Kd, s")
    b: Interval = Field((0.0, 1.0), description="search interval of the set-point weight b (pid2dof only), 1")

    @model_validator(mode="after")
    def _ordered(self) -> "GainBounds":
        for name, (lo, hi) in self:  # a model iterates over its (field, value) pairs
            if not lo < hi:
                raise ValueError(f"{name} bounds must be [low, high] with low < high, got [{lo}, {hi}]")
        return self


class LoadDisturbance(Section):
    """A step load at the plant input (r = 0); ``weight`` × IAE of the output is added to the cost."""

    amplitude: float = Field(0.0, description="height of the load step, normalised control units")
    weight: float = Field(0.0, ge=0, description="weight of the load response's IAE (Ts Σ|y|) in the cost")


class NotchConfig(Section):
    """Optional notch on the measurement in the feedback path, at an identified mode of ``model.json``."""

    enabled: bool = Field(False, description="put a notch F(z) in front of the controller's measurement input")
    mode: int = Field(1, ge=1, description="which identified mode (1 = the lowest frequency in model.json's modes)")
    zeta_zero: float = Field(0.05, ge=0, lt=1, description="damping of the notch zeros (depth), 1")
    zeta_pole: float = Field(0.5, gt=0, lt=1, description="damping of the notch poles (width), 1")


class Constraints(Section):
    """Limits that must hold on every tuning plant (unset: not constrained)."""

    overshoot_percent: Optional[float] = Field(None, ge=0, description="largest step overshoot, % of the final value")
    settling_time: Optional[float] = Field(None, gt=0, description="longest 2 % settling time (tune.settling_band), s")
    peak_torque: Optional[float] = Field(None, gt=0, description="largest hub torque of the step response, N m (physical)")
    sensitivity_peak: Optional[float] = Field(None, gt=1, description="largest Ms = max |1/(1 + C_fb G)|, 1")
    gain_margin_db: Optional[float] = Field(None, description="smallest gain margin, dB")
    phase_margin_deg: Optional[float] = Field(None, description="smallest phase margin, degrees")

    def limits(self) -> dict[str, float]:
        """The set limits by key (the fields are plain numbers: no serializer needed to list them)."""
        return {k: float(v) for k, v in self if v is not None}


class Variants(Section):
    """FD beams as the product of the listed values (an empty list: the simulated beam's value)."""

    damping_ratio: list[float] = Field([], description="modal damping ratios of the FD variants, 1")
    payload_mass: list[float] = Field([], description="tip payloads of the FD variants, kg")

    @field_validator("damping_ratio")
    @classmethod
    def _zeta(cls, v: list[float]) -> list[float]:
        if any(not 0.0 <= z < 1.0 for z in v):
            raise ValueError(f"damping ratios must be in [0, 1), got {v}")
        return v

    @field_validator("payload_mass")
    @classmethod
    def _mass(cls, v: list[float]) -> list[float]:
        if any(m < 0 for m in v):
            raise ValueError(f"payload masses must be ≥ 0, got {v}")
        if any(m > MAX_PAYLOAD for m in v):
            raise ValueError(f"payload masses must be ≤ {MAX_PAYLOAD:g} kg (the physical range flexid accepts for a tip "
                             f"payload), got {[m for m in v if m > MAX_PAYLOAD][:5]}")
        return v

    @model_validator(mode="after")
    def _count(self) -> "Variants":
        count = self.count
        if count > MAX_VARIANTS:
            raise ValueError(
                f"must describe at most {MAX_VARIANTS} FD beams (each one is simulated over the whole horizon for every "
                f"candidate), got {len(self.damping_ratio)} damping ratios × {len(self.payload_mass)} payloads = {count}")
        return self

    @property
    def count(self) -> int:
        """FD beams of the product (1 when both lists are empty: the simulated beam)."""
        return max(len(self.damping_ratio), 1) * max(len(self.payload_mass), 1)

    def product(self, damping_ratio: float, payload_mass: float) -> list[tuple[float, float]]:
        """``(ζ, payload)`` pairs, defaulting each empty list to the given value."""
        zs = self.damping_ratio or [float(damping_ratio)]
        ms = self.payload_mass or [float(payload_mass)]
        return [(float(z), float(m)) for z in zs for m in ms]


#: models of ``tune.plants: model_modes`` (flexid.ident.uncertainty.perturbed_modes): f·(1 ± x) × ζ·y^±1
MODE_MODELS = 4


class Uncertainty(Section):
    """Model-uncertainty tuning plants (flexid.ident.uncertainty), for a recording without an FD simulator."""

    samples: int = Field(20, ge=1, le=1000, description="model_samples: models drawn from σ̂²(ΦᵀΦ)⁻¹ of the tuned order (seeded)")
    frequency_percent: float = Field(10.0, ge=0, lt=100, description="model_modes: every lightly damped mode at f·(1 ± x/100)")
    damping_factor: float = Field(2.0, ge=1, le=100, description="model_modes: and ζ·y, ζ/y")


class TuneBase(Section):
    """The fields of ``tune:`` that do not depend on the registries."""

    model_order: int | Literal["best"] = Field("best", description="ARX order to tune on: 'best' or an order of the sweep")
    filter_coefficient: float = Field(100.0, gt=0, description="derivative filter coefficient N, 1/s; needs 0 < N·Ts < 2")
    bounds: GainBounds = Field(default_factory=dict)
    horizon: float = Field(10.0, gt=0, description="length of the closed-loop step response the cost is computed on, s")
    reference: float = Field(1.0, description="step amplitude, normalised output units")
    controller: Literal["pid", "pid2dof"] = Field(
        "pid", description="pid: eq. 24; pid2dof: set-point weight b, derivative on the measurement (b tuned in bounds.b)")
    load_disturbance: LoadDisturbance = Field(default_factory=dict)
    constraints: Constraints = Field(default_factory=dict)
    notch: NotchConfig = Field(default_factory=dict)
    plants: Annotated[list[Literal["model", "fd", "model_samples", "model_modes"]], distinct("plants")] = Field(
        ["model"], min_length=1, description="tuning plants: the ARX model, the FD beam variants, models drawn from the "
        "parameter covariance (model_samples) and/or with the modes moved (model_modes); cost = worst plant")
    variants: Variants = Field(default_factory=dict)
    uncertainty: Uncertainty = Field(default_factory=dict, description="model_samples / model_modes settings")
    settling_band: float = Field(0.02, gt=0, lt=1, description="settling band of the settling_time constraint, fraction of the final value")
    on_bound: Literal["warn", "error"] = Field("warn", description="a tuned gain on a bound: warn, or error (exit 2)")
    shaper: Optional[ShaperSettings] = Field(
        None, description="input shaper on the reference of the loop (feedforward path), tuned in place (docs/shaping.md); unset: none")
    step_points: int = Field(
        2000, ge=10, le=100_000,
        description="largest number of samples of each stored step response in history.mcap (/step), evenly picked",
    )

    @property
    def paper_path(self) -> bool:
        """Eq. 24 tuned on the model alone by the step cost (the exact evaluator of 0.1)."""
        return (self.controller == "pid" and self.plants == ["model"] and not self.constraints.limits()
                and not self.notch.enabled and self.shaper is None
                and (self.load_disturbance.weight == 0.0 or self.load_disturbance.amplitude == 0.0))

    @model_validator(mode="after")
    def _budget(self) -> "TuneBase":
        for name in getattr(self, "optimizers", ()):
            count = getattr(getattr(self, name, None), "evaluation_count", None)
            if count is not None and count > MAX_EVALUATIONS:
                raise ValueError(
                    f"tune.{name} spends {count} cost evaluations (population × generations); at most "
                    f"{MAX_EVALUATIONS} are allowed (each is a closed-loop simulation over the horizon; the paper uses 5000)"
                )
        return self

    @property
    def model_plant_count(self) -> int:
        """Tuning plants that are ARX models: the model, its ``model_samples`` and its ``model_modes``."""
        return (("model" in self.plants) + (self.uncertainty.samples if "model_samples" in self.plants else 0)
                + (MODE_MODELS if "model_modes" in self.plants else 0))

    def budget_problems(self, sample_time: float, fd_states: int, model_states: int, ts_source: str) -> list[tuple[str, str]]:
        """Time and memory of the per-sample closed-loop search, estimated before anything runs.

        Off the paper path each cost evaluation simulates every tuning plant over the horizon
        (:class:`flexid.control.robust.RobustCost`): work = samples × plants × scenarios × n² ×
        evaluations, memory = 16 B × samples × plants × scenarios × candidates of a generation.

        Parameters
        ----------
        sample_time : float
            The model's Ts, s (simulate.time_step × identify.decimate, or a recording's sample time × decimate).
        fd_states, model_states : int
            State dimensions of an FD plant and of the ARX model (each model sample and mode-shifted model too).
        ts_source : str
            Where ``sample_time`` comes from, for the horizon's message.

        Returns
        -------
        list of (key, message)
            Empty when both fit under :data:`MAX_TUNE_WORK` and :data:`MAX_TUNE_MEMORY`.
        """
        K = int(round(self.horizon / sample_time))
        if K > MAX_HORIZON_SAMPLES:  # also checked by the tune stage on the model's own Ts
            return [("horizon", f"{self.horizon:g} s is {K} samples of the model's Ts = {sample_time:g} s ({ts_source}); "
                                f"at most {MAX_HORIZON_SAMPLES} are allowed (evaluate simulates every "
                                f"sample on the model and the FD beam)")]
        if self.paper_path:
            return []
        fd = "fd" in self.plants
        models = self.model_plant_count
        plants = models + (self.variants.count if fd else 0)
        scenarios = 2 if self.load_disturbance.amplitude != 0 and self.load_disturbance.weight != 0 else 1
        n = max(fd_states if fd else 0, model_states if models else 0)
        opts = [(name, getattr(self, name)) for name in getattr(self, "optimizers", ())]
        # an optimiser registered from outside may not say its budget: it is left out of the estimate
        evaluations = sum(getattr(o, "evaluation_count", 0) for _, o in opts)
        candidates = max((getattr(o, getattr(o, "SIZE", ""), 1) for _, o in opts), default=1)
        counted = ", tune.variants" * fd + ", tune.uncertainty.samples" * ("model_samples" in self.plants)
        sizes = (f"{K} horizon samples (tune.horizon {self.horizon:g} s at Ts = {sample_time:g} s) × {plants} "
                 f"plant{'s' * (plants != 1)} (tune.plants{counted}) × {scenarios} "
                 f"scenario{'s' * (scenarios != 1)}")
        out = []
        work = float(K) * plants * scenarios * n * n * evaluations
        if work > MAX_TUNE_WORK:
            out.append(("plants" if fd or models > 1 else "horizon", (
                f"{sizes} × {n}² states × {evaluations} cost evaluations ({', '.join(f'tune.{name}' for name, _ in opts)}) "
                f"= {work:.2g} closed-loop state updates (~{work / REFERENCE_RATE / 60:.0f} min at {REFERENCE_RATE:.2g}/s); at "
                f"most {MAX_TUNE_WORK:.0e}: shorten tune.horizon, raise identify.decimate, or use fewer plants or evaluations")))
        memory = 16.0 * K * plants * scenarios * candidates
        if memory > MAX_TUNE_MEMORY:
            out.append(("variants" if fd and self.variants.count > 1 else "uncertainty" if models > 1 else "horizon", (
                f"{sizes} × {candidates} candidates per generation = {memory / 2**30:.3g} GiB of responses; at most "
                f"{MAX_TUNE_MEMORY / 2**30:.3g} GiB: use fewer variants or model samples, a shorter tune.horizon or a larger identify.decimate")))
        return out

    @field_validator("reference")
    @classmethod
    def _nonzero(cls, v: float) -> float:
        if v == 0:
            raise ValueError("reference must be non-zero")
        return v


def tune_model() -> type[TuneBase]:
    """The ``tune:`` model for the optimisers and costs registered now."""
    costs = COSTS.names()
    names = OPTIMIZERS.names()
    fields = {
        "cost": (Literal[costs], Field("mse", description=f"cost of the error over the horizon (eq. 25: mse); one of {', '.join(costs)}")),
        "optimizers": (Annotated[list[Literal[names]], distinct("optimizers")], Field(["ga", "pso"], min_length=1, description=f"optimisers to run, any of {', '.join(names)}")),
    }
    for name, opt in OPTIMIZERS.items():
        fields[name] = (opt.settings, Field(default_factory=dict, description=f"settings of {opt.label}"))
    return create_model("TuneConfig", __base__=TuneBase, __module__=__name__, **fields)


TuneConfig = tune_model()
