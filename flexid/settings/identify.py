"""``identify:`` section: ARX by recursive least squares (docs/contract.md §4, paper Sec. 2.2)."""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Field, ValidationInfo, field_validator

from flexid.settings.base import Section, cap

#: the signals of simulate/signals.mcap identify may use (with ``ingest``: the configured channel names)
SIMULATED_INPUTS = ("torque", "hub_angle", "tip_displacement", "tip_deflection")
SIMULATED_OUTPUTS = ("tip_displacement", "tip_deflection", "hub_angle")
#: a signal name: one of the above, or a channel of ``ingest`` (checked by the root model)
Signal = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=64)]


class IdentifyConfig(Section):
    input: Signal = Field("torque", description="signal of signals.mcap used as the ARX input u (with ingest: a channel name)")
    output: Signal = Field("tip_displacement", description="signal of signals.mcap used as the ARX output y (with ingest: a channel name)")
    decimate: Annotated[int, cap(10_000, "a larger factor leaves too few samples of any record flexid can simulate")] = Field(
        1, ge=1, description="keep every k-th sample after an anti-aliasing filter, 1 = none")
    decimation_filter: Literal["zero_phase", "causal"] = Field(
        "zero_phase", description="anti-aliasing FIR before decimating: zero_phase (linear phase, delay removed; 0.1) "
        "or causal (the same FIR, delay kept: equation-error ARX with integrators needs it, docs/identification.md)"
    )
    normalize: bool = Field(True, description="divide u and y by their max |value| (no offset); scales go in model.json")
    split: float = Field(0.5, gt=0, lt=1, description="fraction of samples used for estimation, rest validates (validation: split)")
    orders: list[int] = Field([2, 4, 6, 8], min_length=1, max_length=50, description="ARX orders to sweep: na' = nb = order")
    delay: int = Field(1, ge=0, le=50, description="nk: b[j] multiplies u(t − nk − j); 0 adds the direct term b0")
    integrators: int = Field(0, ge=0, le=2, description="d: A(q) = (1 − q⁻¹)^d A'(q), A' and B of degree `order`")
    validation: Literal["split", "experiment"] = Field(
        "split", description="split: the rest of the record; experiment: simulate.validation, free run from rest"
    )
    initial_state: Literal["measured", "estimated"] = Field(
        "measured", description="split only: the free run starts from the measured samples, or from a state "
        "estimated by least squares over the validation window"
    )
    forgetting_factor: float = Field(1.0, gt=0, le=1, description="RLS forgetting factor γ, 0 < γ ≤ 1")
    initial_covariance: Union[Literal["exact"], float] = Field(
        1.0e6, description="P(0) = initial_covariance · I (> 0), or `exact`: RLS started from the batch "
        "least-squares solution of its first rows (then equal to least squares on all data)"
    )
    select: Literal["mse_one_step", "mse_simulation", "fit_percent", "aic", "fpe"] = Field(
        "mse_one_step", description="criterion that picks the best order (fit_percent: highest wins, others lowest)"
    )

    @field_validator("output")
    @classmethod
    def _output_is_not_the_input(cls, v: str, info: ValidationInfo) -> str:
        if info.data.get("input") == v:
            raise ValueError(f"must differ from identify.input: an ARX model of {v} driven by {v} fits the signal "
                             f"from itself (an exactly singular regression), which identifies nothing; use "
                             f"identify.input: torque (the actuator), or another output")
        return v

    @field_validator("orders")
    @classmethod
    def _orders(cls, v: list[int]) -> list[int]:
        bad = [o for o in v if not 1 <= o <= 50]
        if bad:
            raise ValueError(f"every order must be an integer in 1..50 (each order costs an RLS pass), got {bad}")
        if len(set(v)) != len(v):
            raise ValueError(f"orders must not repeat, got {v}")
        return sorted(v)

    @field_validator("initial_covariance")
    @classmethod
    def _covariance(cls, v):
        if v != "exact" and not v > 0:
            raise ValueError("must be > 0 or 'exact'")
        return v
