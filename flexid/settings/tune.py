"""``tune:`` section: the discrete PID of eq. 24 tuned by the registered optimisers (paper Secs. 3–4).

The allowed ``cost`` names, the ``optimizers`` names and one ``tune.<optimizer>`` section per
registered optimiser come from the registries (:data:`flexid.control.cost.COSTS`,
:data:`flexid.optim.OPTIMIZERS`): :func:`tune_model` builds the section's model from them.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, create_model, field_validator, model_validator

from flexid.control.cost import COSTS
from flexid.optim import OPTIMIZERS
from flexid.settings.base import Section

#: most cost evaluations one optimiser may spend (its ``evaluation_count``: population × generations);
#: the paper's GA and PSO spend 5 000 each
MAX_EVALUATIONS = 1_000_000
#: most samples of the tuning horizon (horizon / Ts), checked when the model's Ts is known; the
#: paper's is 500 000, and evaluate simulates every one of them on the model and the FD beam
MAX_HORIZON_SAMPLES = 5_000_000

Interval = tuple[float, float]


def _check_interval(name: str, v: Interval) -> Interval:
    lo, hi = v
    if not lo < hi:
        raise ValueError(f"{name} bounds must be [low, high] with low < high, got [{lo}, {hi}]")
    return v


class GainBounds(Section):
    kp: Interval = Field((0.0, 10.0), description="search interval of the proportional gain Kp, 1")
    ki: Interval = Field((0.0, 10.0), description="search interval of the integral gain Ki, 1/s")
    kd: Interval = Field((0.0, 1.0), description="search interval of the derivative gain Kd, s")

    @model_validator(mode="after")
    def _ordered(self) -> "GainBounds":
        for name in ("kp", "ki", "kd"):
            _check_interval(name, getattr(self, name))
        return self


class TuneBase(Section):
    """The fields of ``tune:`` that do not depend on the registries."""

    model_order: int | Literal["best"] = Field("best", description="ARX order to tune on: 'best' or an order of the sweep")
    filter_coefficient: float = Field(100.0, gt=0, description="derivative filter coefficient N, 1/s; needs 0 < N·Ts < 2")
    bounds: GainBounds = Field(default_factory=GainBounds)
    horizon: float = Field(10.0, gt=0, description="length of the closed-loop step response the cost is computed on, s")
    reference: float = Field(1.0, description="step amplitude, normalised output units")
    step_points: int = Field(
        2000, ge=10, le=100_000,
        description="largest number of samples of each stored step response in history.mcap (/step), evenly picked",
    )

    @field_validator("optimizers", check_fields=False)
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError(f"optimizers must not repeat, got {v}")
        return v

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

    @field_validator("reference")
    @classmethod
    def _nonzero(cls, v: float) -> float:
        if v == 0:
            raise ValueError("reference must be non-zero")
        return v


def tune_model() -> type[TuneBase]:
    """The ``tune:`` model for the optimisers and costs registered now."""
    costs = tuple(COSTS.names())
    names = tuple(OPTIMIZERS.names())
    fields = {
        "cost": (Literal[costs], Field("mse", description=f"cost of the error over the horizon (eq. 25: mse); one of {', '.join(costs)}")),
        "optimizers": (list[Literal[names]], Field(["ga", "pso"], min_length=1, description=f"optimisers to run, any of {', '.join(names)}")),
    }
    for name, opt in OPTIMIZERS.items():
        fields[name] = (opt.settings, Field(default_factory=opt.settings, description=f"settings of {opt.label}"))
    return create_model("TuneConfig", __base__=TuneBase, __module__=__name__, **fields)


TuneConfig = tune_model()
