"""What the JSON artifacts a stage reads contain: a pydantic model per document (docs/contract.md §3).

The models check the keys the readers use and allow any other key. Numbers are strict (a string
such as ``"nan"`` is not a number) and finite; ``null`` stands for a non-finite metric, beside its
status key (``stable``, ``diverged``, ``settled`` ...). Coefficients and gains are bounded by
:data:`MAX_COEFFICIENT`. :func:`flexid.store.documents.read_document` reads a file as its model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Optional

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    create_model,
    model_validator,
)

from flexid.limits import MAX_HORIZON_SAMPLES

#: largest |coefficient| or |gain| accepted: the largest coefficient of a degree-50 polynomial
#: with every root in the unit disk is C(50, 25) ≈ 1.3e14; beyond that the loop simulations overflow
MAX_COEFFICIENT = 1e15

Coefficient = Annotated[float, Field(ge=-MAX_COEFFICIENT, le=MAX_COEFFICIENT)]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Metric = Optional[float]  # null: not finite (see the status key beside it)
#: a metric evaluate computed: may be non-finite in memory (report.md shows inf, nan), null in the file
Computed = Optional[Annotated[float, Field(allow_inf_nan=True)]]


class Document(BaseModel):
    model_config = ConfigDict(extra="allow", strict=True, allow_inf_nan=False, frozen=True, defer_build=True)


class Beam(Document):  # flexid.plant.beam.BeamProperties
    length: Positive  # m
    flexural_rigidity: Positive  # N m²
    mass_per_length: Positive  # kg/m
    hub_inertia: Positive  # kg m²
    payload_mass: NonNegative  # kg


class Summary(Document):
    """``simulate/summary.json``."""

    natural_frequencies_hz: list[NonNegative]
    sample_time: Positive  # s: the FD time step
    samples: int = Field(ge=2)
    lambda_squared: NonNegative
    rigid_body_inertia: Positive
    sections: int = Field(ge=1, le=2000)  # FD sections
    damping_ratio: float = Field(0.0, ge=0, lt=1)  # 1: the simulated modal ζ
    beam: Beam


class Recording(Document):
    """``ingest/summary.json``: the keys identify and evaluate read (a recording has no FD beam)."""

    sample_time: Positive
    samples: int = Field(ge=2)
    units: dict[str, str] = Field(default_factory=dict)  # channel -> unit
    natural_frequencies_hz: list[NonNegative] = Field(default_factory=list)  # none known for a rig
    damping_ratio: float = Field(0.0, ge=0, lt=1)


class Normalization(Document):
    u_scale: Positive
    y_scale: Positive


class Arx(Document):
    """A document with ARX coefficients: ``a`` holds ``na`` of them and ``b`` holds ``nb`` (where given)."""

    @model_validator(mode="after")
    def _lengths(self) -> "Arx":
        if self.na is not None and len(self.a) != self.na:
            raise ValueError(f"a has {len(self.a)} coefficients but na = {self.na}")
        if self.nb is not None and len(self.b) != self.nb:
            raise ValueError(f"b has {len(self.b)} coefficients but nb = {self.nb}")
        return self


class Fit(Arx):
    """An identified ARX order (a sweep entry or the selected model), with what ``tune.plants: model_samples``
    draws from; both are absent in a model.json of a flexid before them."""

    a_prime: Optional[list[Optional[Coefficient]]] = None  # a'1 … of A = Δ^integrators A'(z⁻¹) (null: diverged RLS)
    #: σ̂²(ΦᵀΦ)⁻¹ of β = [a', b] on the estimation part (normalised units; null: not finite)
    parameter_covariance: Optional[list[list[Optional[float]]]] = None

    @model_validator(mode="after")
    def _covariance(self) -> "Fit":
        cov, p = self.parameter_covariance, len(self.a_prime or ()) + len(self.b)
        if cov is not None and (self.a_prime is None or len(cov) != p or any(len(row) != p for row in cov)):
            raise ValueError(f"parameter_covariance must be {p} × {p}: a row and a column per coefficient of a_prime "
                             f"and b (both given)")
        return self


class SweepEntry(Fit):
    order: int = Field(ge=1)
    stable: Optional[bool] = None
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


class Structure(Document):  # model.json structure
    output: Optional[str] = None
    delay: Optional[int] = Field(None, ge=0)
    integrators: int = Field(0, ge=0)
    a_prime_degree: Optional[int] = Field(None, ge=0)  # A = Δ^integrators A'(z⁻¹) (adapt rebuilds the regressor)
    b_degree: Optional[int] = Field(None, ge=0)


class Validation(Document):  # model.json validation; kind: split (rest of the record) or experiment
    kind: Optional[str] = None
    samples: Optional[int] = Field(None, ge=0)
    initial_state: Optional[str] = None
    fit_percent: Metric = None
    mse_simulation: Metric = None


class Mode(Document):  # model.json modes: an identified lightly damped mode against the FD beam's nearest
    frequency_hz: Metric  # Hz
    damping_ratio: Metric
    beam_frequency_hz: Metric = None  # Hz
    relative_error: Metric = None
    matched: bool = False


class Units(Document):
    input: str = ""
    output: str = ""


class Model(Fit):
    """``identify/model.json``: the selected ARX model and the sweep."""

    order: int = Field(ge=1)
    na: int = Field(ge=0)
    nb: int = Field(ge=1)
    nk: int = Field(ge=0)
    a: list[Coefficient]
    b: list[Coefficient]
    a_prime: Optional[list[Coefficient]] = None  # finite, as a and b: the selected order's RLS converged
    parameter_covariance: Optional[list[list[float]]] = None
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
    input: Optional[str] = None  # the signal names identify was given (a recording's channel names)
    output: Optional[str] = None
    mse_one_step: Metric = None
    mse_simulation: Metric = None
    fit_percent: Metric = None
    stable: Optional[bool] = None
    modes: Optional[list[Mode]] = None
    condition_number: Metric = None  # cond(Φ) of the selected fit

    def plant_signals(self, recorded: bool) -> "PlantSignals":
        """The plant's input and output as evaluate's figures, responses.mcap and report.md name them: the simulated
        beam's hub torque (N m) and tip displacement, or a recording's channels by their configured names and units."""
        units = self.units or Units()
        if not recorded:
            return PlantSignals(output_unit=units.output or "m")
        return PlantSignals(input=self.input or "input", input_unit=units.input, output=self.output or "output",
                            output_unit=units.output, recorded=True)

    @model_validator(mode="after")
    def _consistent(self) -> "Model":
        orders = [e.order for e in self.sweep]
        if self.order not in orders:
            raise ValueError(f"order {self.order} is not one of the sweep's orders {orders}")
        return self


@dataclass(frozen=True)
class PlantSignals:
    """Title and unit of the plant's input (the control signal in physical units) and output."""

    input: str = "hub torque"
    input_unit: str = "N m"
    output: str = "tip displacement"
    output_unit: str = "m"
    recorded: bool = False  # a recording's channels (not the simulated beam's signals)

    def input_label(self) -> str:
        """``"hub torque (N m)"``; the name alone for a unitless channel."""
        return f"{self.input} ({self.input_unit})" if self.input_unit else self.input

    def peak_header(self) -> str:
        """A table's header of the largest |input| (report.json's ``peak_torque``)."""
        return f"peak {self.input_label()}" if self.recorded else "peak torque (N m)"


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
    stable: Optional[bool] = None  # stable on every tuning plant
    unstable_on: list[str] = Field(default_factory=list)
    violation: Metric = None  # total relative violation of tune.constraints
    binding: list[str] = Field(default_factory=list)


class NotchDocument(Document):  # result.json / report.json notch (flexid.control.pid.Notch)
    frequency_hz: Positive
    zeta_zero: NonNegative
    zeta_pole: NonNegative


class ShaperMode(Document):
    kind: str
    frequency_hz: Positive
    damping_ratio: NonNegative


class ShaperDocument(Document):
    """tune.shaper or evaluate.open_loop.shaper on the controller grid (:meth:`flexid.control.shaping.GridShaper.as_dict`)."""

    times: list[float]  # s
    samples: list[int] = Field(min_length=1)  # delays on the controller grid
    amplitudes: list[float] = Field(min_length=1)
    duration: NonNegative  # s
    time_step: Positive  # s
    modes: list[ShaperMode]
    design_times: list[float]  # s
    design_amplitudes: list[float]
    grid_residuals: list[Computed]  # residual vibration (S1) at each design mode
    #: per design mode the ratios [low, high] of the true to the design frequency it tolerates (tune.shaper.bands)
    bands: list[Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(default_factory=list)
    band_residuals: Optional[list[Computed]] = None

    @model_validator(mode="after")
    def _lengths(self) -> "ShaperDocument":
        if len(self.samples) != len(self.amplitudes) or min(self.samples) < 0:
            raise ValueError("samples and amplitudes must be equal-length lists, samples ≥ 0")
        if self.bands and not len(self.bands) == len(self.modes) == len(self.band_residuals or ()):
            raise ValueError(f"bands has {len(self.bands)} entries, modes {len(self.modes)} and band_residuals "
                             f"{len(self.band_residuals or ())}: one of each per mode")
        return self


class UncertainModel(Document):  # result.json uncertainty_models (tune.plants model_samples)
    name: str
    a: list[Coefficient]
    b: list[Coefficient]


class Result(Arx):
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
    bounds: dict[str, Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(default_factory=dict)
    load_disturbance: Optional[dict] = None  # tune.load_disturbance
    shaper: Optional[ShaperDocument] = None  # tune.shaper on the reference
    uncertainty_models: list[UncertainModel] = Field(default_factory=list)
    best_optimizer: Optional[str] = None  # null: no optimiser found a stable loop
    # one Optional[Controller] per optimiser entry is added by parse_document

    @model_validator(mode="after")
    def _consistent(self) -> "Result":
        if self.samples is not None and self.samples > MAX_HORIZON_SAMPLES:
            raise ValueError(f"samples = {self.samples} exceeds the {MAX_HORIZON_SAMPLES} a horizon may have")
        if self.reference == 0:
            raise ValueError("reference must be non-zero")
        return self

    def controllers(self) -> dict[str, Controller]:
        """Optimiser -> its tuned controller, in the document's order."""
        return {name: value for name, value in self if isinstance(value, Controller)}

    def missing(self, optimizers) -> str | None:
        """What is wrong when an optimiser of ``optimizers`` (the config's ``tune.optimizers``, which wrote this
        document) has no entry here, else None."""
        tuned = self.controllers()
        absent = [name for name in optimizers if name not in tuned]
        return f"no tuned controller '{absent[0]}', though tune.optimizers lists it" if absent else None


# report.json (evaluate): a null metric is not finite (its status key says why: stable, settled, rose); the
# stage builds the document with the numbers it computed (Computed: inf and nan too) and writes them null

class Effort(Document):
    peak_torque: Computed  # N m
    rms_torque: Computed  # N m


class Deviation(Document):  # disturbed minus undisturbed output
    peak: Computed  # normalised output
    rms: Computed
    peak_m: Computed = None  # m (FD beam)
    rms_m: Computed = None


class Margins(Document):
    gain_margin: Computed = None  # 1
    gain_margin_db: Computed = None  # dB
    phase_margin_deg: Computed = None  # degrees
    gain_crossover_hz: Computed = None  # Hz
    phase_crossover_hz: Computed = None  # Hz
    stability_margin: Computed = None
    gain_crossover: Optional[bool] = None
    phase_crossover: Optional[bool] = None


class StepMetrics(Document):
    """One simulated response's metrics (docs/contract.md §4); the FD beam's carry the tip's too (m)."""

    rise_time: Computed  # s
    overshoot_percent: Computed  # %
    settling_time: Computed  # s
    peak: Computed  # normalised output
    peak_time: Computed  # s
    steady_state_error: Computed  # fraction of the reference
    cost: Computed
    settled: bool
    rose: Optional[bool] = None
    effort: Optional[Effort] = None
    residual_vibration: Computed = None  # m RMS after settling (FD beam)
    final_tip_displacement: Computed = None  # m
    peak_tip_deflection: Computed = None  # m
    residual_tip_deflection: Computed = None  # m (with a shaper)


class Disturbed(StepMetrics):
    deviation: Deviation


class Loop(StepMetrics):
    """A controller on one plant of evaluate.plants: the step and the disturbed step."""

    stable: bool
    disturbed: Disturbed
    spectral_radius: Computed = None
    unstable_modes_hz: list[float] = Field(default_factory=list)  # fastest-growing first
    margins: Optional[Margins] = None
    reference_m: Computed = None  # m (FD beam)
    unshaped: Optional["Loop"] = None  # the same gains without the shaper (tune.shaper)


class ControllerReport(Document):
    gains: dict[str, float]
    tuned_cost: Computed = None
    model: Optional[Loop] = None
    fd: Optional[Loop] = None


class VariantLoop(Document):  # a controller's step on an FD beam variant (without the shaper: unshaped)
    overshoot_percent: Computed  # %
    settling_time: Computed  # s
    settled: bool
    peak_torque: Computed  # N m
    peak_tip_deflection: Computed = None  # m
    residual_tip_deflection: Computed = None  # m


class Robustness(VariantLoop):  # report.json robustness: one row per controller and FD beam variant
    optimizer: str
    damping_ratio: NonNegative
    payload_mass: NonNegative  # kg
    stable: bool
    spectral_radius: Computed
    sensitivity_peak: Computed  # Ms
    residual_from: Computed = None  # s
    unshaped: Optional[VariantLoop] = None


class ModelRobustness(VariantLoop):  # report.json model_robustness: one row per controller and uncertain model
    optimizer: str
    plant: str
    stable: bool
    spectral_radius: Computed
    sensitivity_peak: Computed


class FdReport(Document):
    time_step: Positive  # s
    hold: int = Field(ge=1)  # FD steps per controller step
    sections: Optional[int] = None
    damping_ratio: Optional[float] = None
    natural_frequencies_hz: list[float] = Field(default_factory=list)


class DisturbanceReport(Document):  # evaluate.disturbance with its peak
    times: list[float]  # s
    values: list[float]
    start: float  # s
    gain: float
    peak: float  # normalised control
    peak_torque: float  # N m


class ReportModel(Document):
    order: int
    a: list[float]
    b: list[float]


class Residuals(Document):  # the open-loop manoeuvre's tip after it ends
    residual_tip_deflection: Computed  # m
    peak_tip_deflection: Computed = None  # m


class OpenLoop(Document):  # report.json open_loop: one entry per FD beam
    unshaped: Residuals
    shaped: Residuals
    ratio: Computed  # shaped / unshaped residual
    first_mode_hz: float
    frequency_ratio: float  # true / design


class Band(Document):
    band: list[Computed]  # true/design frequency, low and high (null: no edge within the ratios searched)
    duration: float  # s


class Measured(Document):
    ratios: list[float]
    residual_ratio: list[Computed]  # null: no unshaped residual to divide by (a manoeuvre of zero torque)


class ShaperRobustness(Document):
    level: float
    band: list[Computed]
    kinds: dict[str, Band]
    measured: Measured
    definition: str


class Report(Document):
    """``evaluate/report.json``."""

    controllers: dict[str, ControllerReport]
    plants: list[str]
    optimizers: list[str]
    sample_time: Positive
    cost: Optional[str] = None  # the cost evaluate reports per loop (tune's)
    controller: str = "pid"
    notch: Optional[NotchDocument] = None
    nk: Optional[int] = None
    samples: Optional[int] = None
    horizon: Optional[float] = None  # s
    reference: Optional[float] = None
    filter_coefficient: Optional[float] = None
    normalization: Optional[Normalization] = None
    model: Optional[ReportModel] = None
    fd: Optional[FdReport] = None
    disturbance: Optional[DisturbanceReport] = None
    robustness: list[Robustness] = Field(default_factory=list)
    model_robustness: list[ModelRobustness] = Field(default_factory=list)
    settling_band: Optional[float] = None
    rise_limits: list[float] = Field(default_factory=list)
    units: dict[str, str] = Field(default_factory=dict)
    shaper: Optional[ShaperDocument] = None
    open_loop: Optional[dict[str, OpenLoop]] = None
    open_loop_shaper: Optional[ShaperDocument] = None
    shaper_robustness: Optional[ShaperRobustness] = None


class AdaptMustShow(Document):  # adapt/report.json must_show
    residual_ratio_text: str  # the first moves' residual, adaptive over fixed
    tracked_mode_text: str  # the tracked first mode at the end of the 2nd move after the change


class AdaptLoop(Document):  # the fixed or the adaptive loop of the scenario
    stable_on_true_plant: bool
    updates: list[dict] = Field(default_factory=list)  # the adaptive loop's controller updates


class AdaptReport(Document):
    """``adapt/report.json``: the keys ``flexid show`` reads."""

    must_show: AdaptMustShow
    time_to_adapt_manoeuvres: Optional[int] = Field(None, ge=1)  # null: no move after the change was back in band
    fixed: AdaptLoop
    adaptive: AdaptLoop


#: (stage, artifact key) -> its model
DOCUMENTS: dict[tuple[str, str], type[Document]] = {
    ("simulate", "summary"): Summary,
    ("ingest", "summary"): Recording,
    ("identify", "model"): Model,
    ("tune", "result"): Result,
    ("evaluate", "report"): Report,
    ("adapt", "report"): AdaptReport,
}


def _is_controller(value: Any) -> bool:
    """An optimiser's entry of result.json: an object with a scalar ``kp`` (``bounds`` holds intervals) or an
    ``evaluations`` count (an entry that lost its gains is then refused by name, not taken for an extra key)."""
    return isinstance(value, dict) and ("kp" in value and not isinstance(value["kp"], list) or "evaluations" in value)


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


def built(stage: str, key: str, fields: dict) -> Document:
    """The document of the JSON artifact ``key`` of ``stage``, built from the values the stage computed, for
    ``StageOutput.write_document``; tune's :class:`Result` gets a controller entry per optimiser (as read).

    Parameters
    ----------
    fields
        The document's keys as JSON values (:func:`flexid.store.encoding.json_safe`: lists, Python numbers, a
        non-finite number as None), in the units :mod:`flexid.documents` states per key (s, Hz, N m, m ...).

    Raises
    ------
    RuntimeError
        ``fields`` make a document its readers would refuse (a defect of flexid's, exit 1), in pydantic's words.
    ValueError
        No document describes ``key`` (it is written with ``StageOutput.write_json``).
    """
    try:
        doc = parse_document(stage, key, fields)
    except ValidationError as exc:
        raise RuntimeError(f"{stage} would write a {key} document its readers refuse: {exc}") from None
    return check_written(stage, key, doc)  # the ValueError when no document describes key


def check_written(stage: str, key: str, doc: Any) -> Document:
    """``doc``, about to be written as the JSON artifact ``key`` of ``stage`` (``StageOutput.write_document``), once
    it is the document :data:`DOCUMENTS` names for it (:func:`built`, or evaluate's :class:`Report`): a dict or
    another model is a defect of flexid's (``TypeError``, exit 1); an artifact without a document a ``ValueError``."""
    model = DOCUMENTS.get((stage, key))
    if model is None:
        raise ValueError(f"{stage} {key}: no document describes it (DOCUMENTS); write it with write_json")
    if not isinstance(doc, model):
        raise TypeError(f"{stage} {key}: write_document takes a {model.__name__} document (flexid.documents.built), "
                        f"got {type(doc).__name__}")
    return doc
