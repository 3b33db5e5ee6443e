"""``adapt:`` section (optional): the beam picks up a payload while it runs; online RLS and a self-tuning
controller follow it (docs/adaptive.md). Absent, nothing of the pipeline changes.
"""

from __future__ import annotations

from typing import Literal, Optional, Union

from pydantic import Field, field_validator, model_validator

from flexid.control.shaping import SHAPERS
from flexid.settings.base import Section

#: most samples per mode check with the prefilter: its lifted form over a block is a matrix of that many squared
#: doubles (128 MiB at 4096)
MAX_PREFILTERED_BLOCK = 4096


class PayloadChangeConfig(Section):
    """The tip payload becomes ``mass`` at ``time`` (a pickup from rest, or a set-down)."""

    time: float = Field(14.0, ge=0, description="time of the change, s (rounded to the controller's sample)")
    mass: float = Field(0.04, ge=0, le=10.0, description="tip payload from then on, kg")


class PrefilterConfig(Section):
    """Butterworth low-pass applied to Δ^d y and u alike before the RLS (same parameters, fit weighted to its band)."""

    enabled: bool = Field(True, description="prefilter the regression data")
    order: int = Field(4, ge=2, le=8, description="filter order (even)")
    cutoff_hz: float = Field(15.0, gt=0, description="cut-off frequency, Hz (below the controller's Nyquist)")
    highpass_hz: Optional[float] = Field(
        2.0, gt=0, description="corner of a 2nd-order Butterworth high-pass in series, Hz: removes what a constant "
                               "unmeasured load puts into the equation error (null: none)")

    @field_validator("order")
    @classmethod
    def _even(cls, v: int) -> int:
        if v % 2:
            raise ValueError(f"order must be even, got {v}")
        return v


class LoadConfig(Section):
    """A step load at the plant input (normalised control units, as tune.load_disturbance)."""

    amplitude: float = Field(0.0, description="height of the load step, normalised control units")
    start: float = Field(0.0, ge=0, description="time the load is switched on, s")


class RetuneConfig(Section):
    """Re-tuning on the running model (``update: retune | both``): DE with a small budget."""

    population: int = Field(12, ge=5, le=200, description="DE population (scipy needs ≥ 5)")
    generations: int = Field(10, ge=1, le=200, description="DE generations")


class AdaptConfig(Section):
    payload_change: PayloadChangeConfig = Field(default_factory=dict)
    manoeuvres: Union[int, list[float]] = Field(
        12, description="number of point-to-point moves (alternating 0 ↔ tune.reference), or the list of their "
                        "targets in normalised output units")
    manoeuvre_duration: float = Field(5.0, gt=0, le=600, description="time given to each move, s")
    forgetting_factor: float = Field(0.995, gt=0, le=1, description="RLS forgetting factor λ (memory 1/(1 − λ) samples)")
    initial_covariance: float = Field(1e6, gt=0, description="P(0) = initial_covariance · I around model.json's parameters")
    max_covariance: Optional[float] = Field(
        1e9, gt=0, description="p_max of the regularised forgetting (P ≤ p_max/(1 − λ^t)); null: plain forgetting")
    update: Literal["schedule", "retune", "both"] = Field(
        "schedule", description="new gains from the offline gain schedule, by re-tuning on the running model, or both")
    update_at: Literal["check", "manoeuvre_start"] = Field(
        "check", description="when a new controller may be proposed: at any accepted mode check, or only at the check at "
                             "(or just after) a manoeuvre's start, so that each move runs with one controller")
    schedule_payloads: list[float] = Field(
        [0.0, 0.02, 0.04, 0.08], min_length=1, max_length=20,
        description="payloads (kg) of the offline gain schedule, tuned on FD beams (tune's constraints, DE budget)")
    mode_every: int = Field(50, ge=1, le=100_000, description="samples between mode checks of the running model (at most "
                            f"{MAX_PREFILTERED_BLOCK} with the prefilter: it is lifted over a block)")
    confidence: float = Field(0.02, gt=0, description="a tracked first mode is accepted when its std / frequency ≤ this")
    shift_threshold: float = Field(0.03, ge=0, description="relative first-mode shift that proposes a new controller")
    min_interval: float = Field(1.0, ge=0, description="least time between two controller updates, s")
    ms_limit: Optional[float] = Field(None, gt=1, description="Ms an update must meet on the running model (null: tune.constraints.sensitivity_peak, else 2)")
    prefilter: PrefilterConfig = Field(default_factory=dict)
    dither: float = Field(0.02, ge=0, description="amplitude of a ±dither PRBS (4 ms clock) added to the controller output, normalised control units")
    sensor_noise_std: Optional[float] = Field(
        None, ge=0, description="tip sensor noise at the controller rate, m (null: simulate.output_noise_std / √identify.decimate, "
                                "the FD-rate noise averaged over one controller period)")
    load: LoadConfig = Field(default_factory=dict)
    shaper: bool = Field(True, description="shape the reference at the first mode (fixed: the model's; adaptive: the tracked), "
                                           "designed by flexid.control.shaping (docs/shaping.md)")
    shaper_kind: str = Field("zvd", description="the shaper, one of the SHAPERS registry (zv, zvd, zvdd, ei), impulses split between samples")
    shaper_tolerance: float = Field(0.05, gt=0, lt=1, description="EI's vibration limit V at the design frequency (shaper_kind: ei)")
    residual_after: float = Field(1.0, ge=0, description="the residual vibration of a move is the RMS tip deflection from this long after its start, s")
    rest_duration: float = Field(60.0, ge=0, le=3600, description="length of the no-excitation check (arm at rest, noise only), s; "
                                 "0: none, else at least one mode check (mode_every samples)")
    retune: RetuneConfig = Field(default_factory=dict)

    @field_validator("manoeuvres")
    @classmethod
    def _moves(cls, v):
        if isinstance(v, int):
            if not 1 <= v <= 10_000:
                raise ValueError(f"manoeuvres must be between 1 and 10000 moves, got {v}")
        elif not 1 <= len(v) <= 10_000:
            raise ValueError(f"manoeuvres must list 1 to 10000 targets, got {len(v)}")
        return v

    @model_validator(mode="after")
    def _block(self):
        # the prefilter's lifted form over a block of mode_every samples is a mode_every² matrix (flexid/ident/online.py)
        if self.prefilter.enabled and self.mode_every > MAX_PREFILTERED_BLOCK:
            raise ValueError(f"mode_every: at most {MAX_PREFILTERED_BLOCK} samples with adapt.prefilter enabled (the "
                             f"prefilter over a block is a mode_every² matrix: {8 * self.mode_every ** 2 / 2 ** 30:.3g} GiB "
                             f"at {self.mode_every}), got {self.mode_every}")
        return self

    @field_validator("shaper_kind")
    @classmethod
    def _shaper_kind(cls, v: str) -> str:
        if v not in SHAPERS:
            raise ValueError(f"unknown shaper {v!r}; allowed: {', '.join(SHAPERS.names())}")
        return v

    @field_validator("schedule_payloads")
    @classmethod
    def _payloads(cls, v: list[float]) -> list[float]:
        if any(m < 0 for m in v) or len(set(v)) != len(v):
            raise ValueError(f"schedule_payloads must be distinct and ≥ 0 kg, got {v}")
        return sorted(v)
