"""``simulate:`` section: the finite-difference flexible link (docs/contract.md §4, paper Sec. 2.1)."""

from __future__ import annotations

from typing import Annotated, Optional, Union

from pydantic import (
    Discriminator,
    Field,
    Tag,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)

from flexid.plant.beam import (
    LAMBDA_SQUARED_LIMIT,
    BeamProperties,
    lambda_squared,
    max_omega,
    max_stable_time_step,
)
from flexid.plant.excitation import EXCITATIONS, excitation_problems
from flexid.settings.base import Section, physical

#: samples a run may record: 1e7 one-message-per-sample MCAP records are ~1 GB and ~1 min to write
MAX_SAMPLES = 10_000_000
#: most FD node updates (samples × sections) of one simulation; the paper's run is 2.8e6
MAX_NODE_UPDATES = 1_000_000_000
#: heaviest tip payload, kg (simulate.payload_mass and the tune/evaluate variants)
MAX_PAYLOAD = 1e6


class BeamConfig(Section):
    """Uniform Euler–Bernoulli beam."""

    length: Annotated[float, physical(1e-3, 100.0, "m", "a beam length")] = Field(0.9, description="beam length L, m")
    width: Annotated[float, physical(1e-5, 10.0, "m", "a cross-section width")] = Field(
        0.019008, description="cross-section width, m")
    thickness: Annotated[float, physical(1e-6, 10.0, "m", "a cross-section thickness")] = Field(
        0.0032004, description="cross-section thickness (bending direction), m")
    youngs_modulus: Annotated[float, physical(1e3, 1e13, "Pa", "a Young's modulus: gels to diamond")] = Field(
        71.0e9, description="Young's modulus E, Pa")
    density: Annotated[float, physical(1.0, 1e5, "kg/m^3", "a density: aerogels to osmium")] = Field(
        2710.0, description="material density, kg/m^3")

    @property
    def flexural_rigidity(self) -> float:
        """EI, N m^2 (rectangular section, I = w t^3 / 12)."""
        return self.youngs_modulus * self.width * self.thickness**3 / 12.0

    @property
    def mass_per_length(self) -> float:
        """ρA, kg/m."""
        return self.density * self.width * self.thickness


class SimulateBase(Section):
    """The FD model of the hub–beam–payload system and the excitation."""

    beam: BeamConfig = Field(default_factory=dict)
    hub_inertia: Annotated[float, physical(1e-12, 1e6, "kg m^2", "a hub inertia")] = Field(
        5.8598e-4, description="hub inertia I_h, kg m^2")
    payload_mass: Annotated[float, physical(0.0, MAX_PAYLOAD, "kg", "a tip payload")] = Field(
        0.0, description="point mass at the tip M_p, kg")
    damping_ratio: float = Field(0.0, ge=0, lt=1, description="modal damping ratio of every flexible mode, 1")
    sections: int = Field(20, ge=4, le=2000, description="number of FD segments along the beam")
    time_step: Annotated[float, physical(1e-9, 1.0, "s", "an FD time step")] = Field(
        2.0e-5, description="FD time step = output sample time Δt, s")
    duration: float = Field(2.75372, gt=0, description="simulated time, s (samples = round(duration/Δt))")
    output_noise_std: Annotated[float, physical(0.0, 100.0, "m", "a sensor noise")] = Field(
        0.0, description="std of white noise added to the recorded tip displacement and deflection, m"
    )
    hub_angle_noise_std: Annotated[float, physical(0.0, 100.0, "rad", "an encoder noise")] = Field(
        0.0, description="std of white noise on the recorded hub angle (encoder), rad; the recorded "
        "tip deflection is tip displacement − L·hub angle of the recorded signals"
    )

    @property
    def samples(self) -> int:
        """Number of output samples, t = 0, Δt, ..., (samples-1)Δt."""
        return int(round(self.duration / self.time_step))

    @property
    def fd_states(self) -> int:
        """State dimension of the FD beam, 2 (sections + 1): the n of the tuning budget's n² per update."""
        return 2 * self.sections + 2

    @property
    def lambda_squared(self) -> float:
        """λ² = EIΔt²/(ρAΔx⁴) of the explicit scheme."""
        return _lambda_squared(self.beam, self.sections, self.time_step)

    def beam_properties(self) -> BeamProperties:
        """The section as the numerical core's :class:`flexid.plant.beam.BeamProperties` (SI units)."""
        return _beam_properties(self.beam, self.hub_inertia, self.payload_mass)

    @property
    def max_stable_time_step(self) -> float:
        """Largest stable Δt, s: λ² ≤ 1/4 and Δt·ω_max < 2 (see :func:`flexid.beam.max_stable_time_step`).

        For ordinary beams this is the λ² bound; the spectral bound is smaller only when the hub
        row is stiffer than the interior (I_h below about ρAΔx³/8).
        """
        return _max_stable(self.beam, self.sections, self.hub_inertia, self.payload_mass)

    @field_validator("time_step")
    @classmethod
    def _stable_time_step(cls, dt: float, info: ValidationInfo) -> float:
        d = info.data
        if not all(k in d for k in ("beam", "sections", "hub_inertia", "payload_mass")):
            return dt  # an earlier field is invalid and already reported
        beam, sections, hub, payload = d["beam"], d["sections"], d["hub_inertia"], d["payload_mass"]
        lam = _lambda_squared(beam, sections, dt)
        if lam > LAMBDA_SQUARED_LIMIT:
            raise ValueError(
                f"λ² = {lam:.4g} > {LAMBDA_SQUARED_LIMIT} makes the explicit FD scheme unstable; the largest "
                f"stable time_step for {sections} sections is {_max_stable(beam, sections, hub, payload):.6g} s"
            )
        dx = beam.length / sections
        # the hub row can out-stiffen the interior only for a light hub (docs/beam_fd.md); skip the
        # eigensolver (and its scipy import, paid by every command) when the hub is far heavier
        if hub < beam.mass_per_length * dx**3:
            w_max = max_omega(_beam_properties(beam, hub, payload), sections)
            if dt * w_max >= 2.0:
                raise ValueError(
                    f"Δt·ω_max = {dt * w_max:.4g} ≥ 2 makes the explicit FD scheme unstable although "
                    f"λ² = {lam:.4g} ≤ {LAMBDA_SQUARED_LIMIT} (the hub row, with hub_inertia {hub:g} "
                    f"kg m^2, is stiffer than the interior); the largest stable time_step for {sections} sections "
                    f"is {_max_stable(beam, sections, hub, payload):.6g} s"
                )
        return dt

    @model_validator(mode="after")
    def _check_duration(self) -> "SimulateConfig":
        if self.duration / self.time_step > MAX_SAMPLES:
            raise ValueError(
                f"duration {self.duration:g} s at time_step {self.time_step:g} s is {self.duration / self.time_step:.3g} "
                f"samples; at most {MAX_SAMPLES:.0e} are allowed (one MCAP message per sample)"
            )
        if self.samples * self.sections > MAX_NODE_UPDATES:
            raise ValueError(
                f"{self.samples} samples × {self.sections} sections = {self.samples * self.sections:.3g} FD node updates; "
                f"at most {MAX_NODE_UPDATES:.0e} are allowed (run time grows with both; shorten duration or use fewer sections)"
            )
        if self.samples < 2:
            raise ValueError(f"duration {self.duration:g} s is shorter than two time steps of {self.time_step:g} s")
        val = getattr(self, "validation", None)
        if val is not None:
            if val.duration / self.time_step > MAX_SAMPLES or int(round(val.duration / self.time_step)) < 2:
                raise ValueError(f"validation.duration {val.duration:g} s must hold 2 to {MAX_SAMPLES:.0e} samples of "
                                 f"time_step {self.time_step:g} s")
        problems = [f"{where}.{key}: {msg}" for where, tq, dur in self._experiments("")
                    for key, msg in [*_torque_level_problems(tq), *excitation_problems(tq, self.time_step, dur)]]
        if problems:
            raise ValueError("\n".join(problems))  # one key per line (flexid.settings.format_errors)
        return self

    def _experiments(self, prefix: str) -> list[tuple]:
        """``(key, torque, duration)`` of the estimation experiment and the validation one, keys after ``prefix``."""
        out = [(f"{prefix}torque", getattr(self, "torque", None), self.duration)]
        val = getattr(self, "validation", None)
        if val is not None:
            out.append((f"{prefix}validation.torque", val.torque, val.duration))
        return [e for e in out if e[1] is not None]

    def warnings(self) -> list[str]:
        """Settings that are valid but probably not what was meant, each naming its key (the stage prints them)."""
        return [f"{where}.{key}: {msg}" for where, tq, dur in self._experiments("simulate.")
                if getattr(tq, "kind", "") in _EXCITATION_WARNINGS for key, msg in _EXCITATION_WARNINGS[tq.kind](tq, dur)]


#: the fields that set an excitation's level (bang_bang, prbs, chirp: amplitude; multisine: rms), N m
TORQUE_LEVELS = ("amplitude", "rms")
#: largest torque level, N m: an industrial robot joint's peak torque is a few kN m
MAX_TORQUE = 1e5


def _torque_level_problems(torque) -> list[tuple[str, str]]:
    """A zero or unphysical torque level, named by its key (a zero torque excites nothing to identify)."""
    out = []
    for key in TORQUE_LEVELS:
        v = getattr(torque, key, None)
        if v is None:
            continue
        if v == 0:
            out.append((key, "must be non-zero: a zero torque does not move the beam, so there is nothing to identify"))
        elif abs(v) > MAX_TORQUE:
            out.append((key, f"must be within ±{MAX_TORQUE:g} N m (the physical range flexid accepts for a hub "
                             f"torque), got {v:g}"))
    return out


def _prbs_warnings(torque, duration: float) -> list[tuple[str, str]]:
    active = duration - torque.start
    if torque.clock >= active:
        return [("clock", f"{torque.clock:g} s is not shorter than the {active:g} s the sequence runs (duration "
                          f"{duration:g} s from start {torque.start:g} s): the PRBS never switches, a single step")]
    return []


def _bang_bang_warnings(torque, duration: float) -> list[tuple[str, str]]:
    if torque.start + 2 * torque.width > duration:
        return [("width", f"two halves of {torque.width:g} s from start {torque.start:g} s end at "
                          f"{torque.start + 2 * torque.width:g} s, after the {duration:g} s record: the pulse pair is cut "
                          f"short (the negative half is incomplete or missing)")]
    return []


#: excitation kind -> the valid-but-suspicious settings it warns about, as (key, message)
_EXCITATION_WARNINGS = {"prbs": _prbs_warnings, "bang_bang": _bang_bang_warnings}


def _lambda_squared(beam: BeamConfig, sections: int, dt: float) -> float:
    return lambda_squared(_beam_properties(beam, 1.0, 0.0), sections, dt)  # λ² involves neither hub nor payload


def _beam_properties(beam: BeamConfig, hub_inertia: float, payload_mass: float) -> BeamProperties:
    return BeamProperties(
        length=beam.length,
        flexural_rigidity=beam.flexural_rigidity,
        mass_per_length=beam.mass_per_length,
        hub_inertia=hub_inertia,
        payload_mass=payload_mass,
    )


def _max_stable(beam: BeamConfig, sections: int, hub_inertia: float, payload_mass: float) -> float:
    return max_stable_time_step(_beam_properties(beam, hub_inertia, payload_mass), sections)  # the λ² and spectral bounds


def excitation_type():
    """The type of ``simulate.torque``: the registered excitations' settings, told apart by ``kind``.

    A mapping without ``kind`` is the first registered excitation (bang_bang), as in 0.1's configs.
    """
    entries = list(EXCITATIONS.items())
    if len(entries) == 1:
        return entries[0][1].settings
    first = entries[0][0]

    def kind(value):
        if isinstance(value, dict):
            return value.get("kind", first)
        return getattr(value, "kind", first)

    models = tuple(Annotated[e.settings, Tag(name)] for name, e in entries)
    names = ", ".join(name for name, _ in entries)
    return Annotated[Union[models], Discriminator(
        kind, custom_error_type="excitation_kind",
        custom_error_message=f"one of the registered excitation kinds ({names})")]


class ValidationBase(Section):
    """A second experiment on the same beam (``simulate.validation``): its own torque, duration and noise draw."""

    duration: float = Field(4.0, gt=0, description="simulated time of the validation experiment, s")


def simulate_model() -> type[SimulateBase]:
    """The ``simulate:`` model for the excitations registered now (default ``{}``: a mapping without ``kind``
    is the first, bang_bang)."""
    torque = (excitation_type(), Field(default_factory=dict, description="estimation torque; kind picks the excitation"))
    val_torque = (excitation_type(), Field(default_factory=dict, description="validation torque; kind picks the excitation"))
    validation = create_model("ValidationConfig", __base__=ValidationBase, __module__=__name__, torque=val_torque)
    return create_model(
        "SimulateConfig", __base__=SimulateBase, __module__=__name__, torque=torque,
        validation=(Optional[validation], Field(None, description="optional validation experiment → validation.mcap")),
    )


SimulateConfig = simulate_model()
