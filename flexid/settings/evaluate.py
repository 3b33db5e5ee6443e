"""``evaluate:`` section: step and disturbance tests on the model and on the FD beam (paper Sec. 4)."""

from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import Field, field_validator, model_validator

from flexid.control.shaping import ShaperSettings
from flexid.settings.base import Section, distinct
from flexid.settings.simulate import excitation_type
from flexid.settings.tune import Variants


class DisturbanceConfig(Section):
    """Simulink's Repeating Sequence: a periodic piecewise-linear signal through (times, values)."""

    kind: Literal["repeating_sequence"] = Field("repeating_sequence", description="disturbance generator")
    times: list[float] = Field([0.0, 2.0], min_length=2, max_length=10_000, description="breakpoint times of one period, s, non-decreasing, first 0")
    values: list[float] = Field([0.0, 2.0], min_length=2, max_length=10_000, description="values at the breakpoints, control units")
    start: float = Field(0.0, ge=0, description="time the disturbance is switched on, s")
    gain: float = Field(1.0, description="scale applied to the values, 1")

    @model_validator(mode="after")
    def _shape(self) -> "DisturbanceConfig":
        if len(self.times) != len(self.values):
            raise ValueError(f"times and values must have the same length, got {len(self.times)} and {len(self.values)}")
        if self.times[0] != 0.0:
            raise ValueError(f"times must start at 0, got {self.times[0]}")
        if any(b < a for a, b in zip(self.times, self.times[1:])):
            raise ValueError(f"times must be non-decreasing, got {self.times}")
        if self.times[-1] <= 0:
            raise ValueError(f"the period (last time) must be > 0, got {self.times[-1]}")
        return self


class OpenLoopConfig(Section):
    """``evaluate.open_loop``: a torque manoeuvre on the FD beam and every FD variant, unshaped and shaped."""

    torque: excitation_type() = Field(default_factory=dict,  # {}: no kind, so bang_bang
                                      description="the manoeuvre's hub torque (an excitation kind, N m)")
    duration: float = Field(3.0, gt=0, le=600, description="simulated time of the manoeuvre and the free vibration after it, s")
    shaper: ShaperSettings = Field(description="the shaper applied to the torque (docs/shaping.md)")


class EvaluateConfig(Section):
    disturbance: DisturbanceConfig = Field(default_factory=dict)
    plants: Annotated[list[Literal["model", "fd"]], distinct("plants")] = Field(["model", "fd"], min_length=1, description="plants the tuned loops are tested on")
    settling_band: float = Field(0.02, gt=0, lt=1, description="settling band as a fraction of the final value")
    rise_limits: tuple[float, float] = Field((0.1, 0.9), description="rise time from the first to the second fraction of the final value")
    variants: Variants = Field(default_factory=dict, description="FD beams of the robustness table (product), as tune.variants")
    open_loop: Optional[OpenLoopConfig] = Field(
        None, description="open-loop manoeuvre, unshaped and shaped, on the FD beam and variants (docs/shaping.md); unset: none")
    response_samples: int = Field(
        10000, ge=100, le=1_000_000, description="most samples per signal written to responses.mcap; longer responses are thinned by an integer stride (metrics always use every sample)"
    )

    @field_validator("rise_limits")
    @classmethod
    def _rise(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not 0 <= v[0] < v[1] <= 1:
            raise ValueError(f"rise_limits must satisfy 0 ≤ low < high ≤ 1, got {list(v)}")
        return v
