"""What the JSON artifacts a stage reads contain: a pydantic model per document (docs/contract.md §3).

The models check the keys the readers use and allow any other key. Numbers are strict (a string
such as ``"nan"`` is not a number) and finite; ``null`` stands for a non-finite metric, beside its
status key (``stable``, ``diverged``, ``settled`` ...). Coefficients and gains are bounded by
:data:`MAX_COEFFICIENT`. :func:`flexid.store.documents.read_document` reads a file as its model.
"""

from __future__ import annotations

from typing import Annotated, Any, Optional

from pydantic import BaseModel, ConfigDict, Field, create_model, model_validator

#: largest |coefficient| or |gain| accepted: the largest coefficient of a degree-50 polynomial
#: with every root in the unit disk is C(50, 25) ≈ 1.3e14; beyond that the loop simulations overflow
MAX_COEFFICIENT = 1e15
#: most samples of the tuning horizon (horizon / Ts); the paper's is 500 000, and evaluate simulates
#: every one of them on the model and the FD beam (``tune.horizon`` is checked against it)
MAX_HORIZON_SAMPLES = 5_000_000

Coefficient = Annotated[float, Field(ge=-MAX_COEFFICIENT, le=MAX_COEFFICIENT)]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Metric = Optional[float]  # null: not finite (see the status key beside it)


class Document(BaseModel):
    model_config = ConfigDict(extra="allow", strict=True, allow_inf_nan=False, frozen=True)


class Beam(Document):
    length: Positive
    flexural_rigidity: Positive
    mass_per_length: Positive
    hub_inertia: Positive
    payload_mass: NonNegative


class Summary(Document):
    """``simulate/summary.json``."""

    natural_frequencies_hz: list[NonNegative]
    sample_time: Positive
    samples: int = Field(ge=2)
    lambda_squared: NonNegative
    rigid_body_inertia: Positive
    sections: int = Field(ge=1, le=2000)
    damping_ratio: float = Field(0.0, ge=0, lt=1)
    beam: Beam


class Normalization(Document):
    u_scale: Positive
    y_scale: Positive


class SweepEntry(Document):
    order: int = Field(ge=1)
    na: int = Field(ge=0)
    nb: int = Field(ge=1)
    nk: int = Field(ge=0)
    a: list[Optional[Coefficient]]  # null: the RLS of this order diverged
    b: list[Optional[Coefficient]]
    mse_one_step: Metric
    mse_simulation: Metric
    fit_percent: Metric
    aic: Metric
    fpe: Metric

    @model_validator(mode="after")
    def _lengths(self) -> "SweepEntry":
        _check_lengths(self)
        return self


class Structure(Document):  # model.json structure
    output: Optional[str] = None
    delay: Optional[int] = Field(None, ge=0)
    integrators: int = Field(0, ge=0)


class Validation(Document):  # model.json validation; kind: split (rest of the record) or experiment
    kind: Optional[str] = None
    samples: Optional[int] = Field(None, ge=0)
    initial_state: Optional[str] = None
    fit_percent: Metric = None
    mse_simulation: Metric = None


class Units(Document):
    input: str = ""
    output: str = ""


class Model(Document):
    """``identify/model.json``: the selected ARX model and the sweep."""

    order: int = Field(ge=1)
    na: int = Field(ge=0)
    nb: int = Field(ge=1)
    nk: int = Field(ge=0)
    a: list[Coefficient]
    b: list[Coefficient]
    sample_time: Positive
    normalization: Normalization
    sweep: list[SweepEntry] = Field(min_length=1)
    decimate: int = Field(1, ge=1)
    poles: list[Annotated[list[float], Field(min_length=2, max_length=2)]]  # [re, im] of each pole of the selected model
    modal_frequencies_hz: list[Optional[float]]
    damping_ratios: list[Optional[float]] = Field(default_factory=list)
    structure: Optional[Structure] = None
    validation: Optional[Validation] = None
    units: Optional[Units] = None
    mse_one_step: Metric = None
    mse_simulation: Metric = None
    fit_percent: Metric = None
    stable: Optional[bool] = None

    @model_validator(mode="after")
    def _consistent(self) -> "Model":
        _check_lengths(self)
        orders = [e.order for e in self.sweep]
        if self.order not in orders:
            raise ValueError(f"order {self.order} is not one of the sweep's orders {orders}")
        return self


def _check_lengths(doc) -> None:
    if doc.na is not None and len(doc.a) != doc.na:
        raise ValueError(f"a has {len(doc.a)} coefficients but na = {doc.na}")
    if doc.nb is not None and len(doc.b) != doc.nb:
        raise ValueError(f"b has {len(doc.b)} coefficients but nb = {doc.nb}")


class Controller(Document):
    kp: Coefficient
    ki: Coefficient
    kd: Coefficient
    b: Optional[Coefficient] = None  # set-point weight of pid2dof
    cost: Optional[NonNegative]  # null: no stable loop was found
    evaluations: int = Field(ge=0)
    history: list[Optional[NonNegative]]
    seed: int = Field(ge=0)
    at_bounds: list[str] = Field(default_factory=list)
    feasible: Optional[bool] = None
    #: constraint -> tuning plant -> value (null: not finite)
    constraints: Optional[dict[str, dict[str, Optional[float]]]] = None


class NotchDocument(Document):  # result.json notch (flexid.control.pid.Notch)
    frequency_hz: Positive
    zeta_zero: NonNegative
    zeta_pole: NonNegative


class Result(Document):
    """``tune/result.json``: the tuned controllers and the plant they were tuned on."""

    model_order: Optional[int] = Field(None, ge=1)
    na: Optional[int] = Field(None, ge=0)
    nb: Optional[int] = Field(None, ge=1)
    nk: Optional[int] = Field(None, ge=1)
    a: list[Coefficient]
    b: list[Coefficient]
    sample_time: Positive
    filter_coefficient: Positive
    horizon: Positive
    samples: Optional[int] = Field(None, ge=2)
    reference: float
    cost: str = "mse"
    controller: str = "pid"  # tune.controller: pid (eq. 24) or pid2dof
    notch: Optional[NotchDocument] = None
    constraint_limits: Optional[dict[str, float]] = None
    # one Optional[Controller] per optimiser entry is added by parse_document

    @model_validator(mode="after")
    def _consistent(self) -> "Result":
        _check_lengths(self)
        if self.samples is not None and self.samples > MAX_HORIZON_SAMPLES:
            raise ValueError(f"samples = {self.samples} exceeds the {MAX_HORIZON_SAMPLES} a horizon may have")
        if self.reference == 0:
            raise ValueError("reference must be non-zero")
        return self


class Loop(Document):
    rise_time: Metric
    overshoot_percent: Metric
    settling_time: Metric
    peak: Metric
    peak_time: Metric
    steady_state_error: Metric
    cost: Metric
    stable: bool
    settled: bool
    disturbed: dict


class ControllerReport(Document):
    gains: dict[str, float]
    model: Optional[Loop] = None
    fd: Optional[Loop] = None


class Report(Document):
    """``evaluate/report.json``."""

    controllers: dict[str, ControllerReport]
    plants: list[str]
    optimizers: list[str]
    sample_time: Positive
    cost: Optional[str] = None  # the cost evaluate reports per loop (tune's)


#: (stage, artifact key) -> its model
DOCUMENTS: dict[tuple[str, str], type[Document]] = {
    ("simulate", "summary"): Summary,
    ("identify", "model"): Model,
    ("tune", "result"): Result,
    ("evaluate", "report"): Report,
}


def _is_controller(value: Any) -> bool:
    """An optimiser's entry of result.json: an object with a scalar ``kp`` (``bounds`` holds intervals)."""
    return isinstance(value, dict) and "kp" in value and not isinstance(value["kp"], list)


def parse_document(stage: str, key: str, doc: Any) -> BaseModel | None:
    """``doc`` (a parsed JSON artifact) as its model; None for an artifact without one.

    Raises
    ------
    pydantic.ValidationError
        ``doc`` does not hold what its readers need.
    """
    model = DOCUMENTS.get((stage, key))
    if model is None:
        return None
    if model is Result and isinstance(doc, dict):  # one controller entry per optimiser that tuned, e.g. "de"
        model = create_model("Result", __base__=Result, __module__=__name__,
                             **{name: (Optional[Controller], None) for name, v in doc.items() if _is_controller(v)})
    return model.model_validate(doc)
