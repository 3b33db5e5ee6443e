"""Input signals: the ``EXCITATIONS`` registry of estimation torques (bang-bang of the paper's
Fig. 4, ...), the evaluate stage's repeating-sequence disturbance (Fig. 14), and the amplitude
spectrum.

Adding an excitation: write its settings model (a :class:`~flexid.schema.Section` with a
``kind: Literal["name"]`` field) and its generator ``(settings, n_samples, time_step, rng) →
torque (N m)``, and register both with :func:`register_excitation`; ``simulate.torque.kind``
then accepts the name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Callable, Literal, Sequence

import numpy as np
from pydantic import AfterValidator, Field

from flexid.registry import Registry
from flexid.schema import Section

#: ``(settings, n_samples, time_step s, rng) → torque`` N m, shape (n_samples,)
Generator = Callable[..., np.ndarray]


@dataclass(frozen=True)
class Excitation:
    """One registered excitation: its settings model and its generator.

    Attributes
    ----------
    settings : type[Section]
        Model of ``simulate.torque`` for this kind; its ``kind`` field is ``Literal[name]``.
    generate : Generator
        ``generate(settings, n_samples, time_step, rng)`` → torque, N m.
    description : str
        One line for ``--help`` and the docs.
    summarize : callable, optional
        ``summarize(settings, torque, time_step, rigid_body_inertia)`` → extra entries of
        ``summary.json``'s ``torque`` (e.g. the band it excites, checks of its impulse).
    check : callable, optional
        ``check(settings, time_step, duration)`` → list of problems, each ``(field, message)``,
        for what the settings alone cannot validate (a clock below the time step, a band above
        Nyquist); the ``simulate`` section reports them under ``<section>.torque.<field>``.
    """

    settings: type[Section]
    generate: Generator
    description: str = ""
    summarize: Callable[..., dict] | None = None
    check: Callable[..., list] | None = None


EXCITATIONS: Registry[Excitation] = Registry("excitation")


def register_excitation(name: str, settings: type[Section], generate: Generator, description: str = "",
                        *, summarize: Callable[..., dict] | None = None, check: Callable[..., list] | None = None,
                        replace: bool = False) -> Excitation:
    """Register an excitation under ``name`` (the value of ``simulate.torque.kind``)."""
    return EXCITATIONS.register(name, Excitation(settings, generate, description, summarize, check), replace=replace)


def excitation_problems(settings: Section, time_step: float, duration: float) -> list[tuple[str, str]]:
    """``(field, message)`` for each problem the excitation's ``check`` finds with this time step and duration."""
    check = EXCITATIONS[settings.kind].check
    return list(check(settings, time_step, duration)) if check is not None else []


def excitation_summary(settings: Section, torque: np.ndarray, time_step: float, rigid_body_inertia: float) -> dict:
    """``summary.json``'s ``torque`` entry: the settings, then what the excitation adds about its record."""
    out = settings.model_dump(mode="json")
    extra = EXCITATIONS[settings.kind].summarize
    if extra is not None:
        out.update(extra(settings, torque, time_step, rigid_body_inertia))
    return out


def active_end(torque: np.ndarray) -> int:
    """Index after the last non-zero torque sample (0 for an all-zero record): where the free response starts."""
    nz = np.flatnonzero(np.asarray(torque) != 0)
    return int(nz[-1]) + 1 if nz.size else 0


def generate_excitation(settings: Section, n_samples: int, time_step: float, rng: np.random.Generator) -> np.ndarray:
    """The torque record, N m, of the excitation that ``settings.kind`` names."""
    return EXCITATIONS[settings.kind].generate(settings, n_samples, time_step, rng)


def repeating_sequence(
    t: np.ndarray, times: Sequence[float], values: Sequence[float], *, start: float = 0.0, gain: float = 1.0
) -> np.ndarray:
    """Simulink's *Repeating Sequence*: a periodic piecewise-linear signal.

    One period is the polyline through ``(times[i], values[i])``; the period is
    ``times[-1]``. The signal is 0 before ``start`` and, from ``start`` on,
    ``gain * f((t - start) mod period)``.

    Parameters
    ----------
    t : array_like
        Times, s.
    times : sequence of float
        Breakpoint times of one period, s, non-decreasing, ``times[0] == 0``,
        ``times[-1] > 0``. A repeated time is a jump; at the jump the later value applies.
    values : sequence of float
        Values at the breakpoints (control units).
    start : float
        Switch-on time, s.
    gain : float
        Scale applied to the values.

    Returns
    -------
    ndarray
        The signal at ``t`` (same shape).

    Examples
    --------
    Simulink's default, a sawtooth from 0 to 2 every 2 s: ``repeating_sequence(t, [0, 2], [0, 2])``.
    """
    t = np.asarray(t, dtype=float)
    tp = np.asarray(times, dtype=float)
    vp = np.asarray(values, dtype=float)
    if tp.ndim != 1 or tp.shape != vp.shape or tp.size < 2:
        raise ValueError("times and values must be 1-D sequences of the same length >= 2")
    if tp[0] != 0 or np.any(np.diff(tp) < 0) or tp[-1] <= 0:
        raise ValueError(f"times must start at 0, be non-decreasing and end > 0, got {list(tp)}")
    period = tp[-1]
    tau = np.mod(t - start, period)
    # segment k spans [tp[k], tp[k+1]); side='right' makes a jump take its later value
    k = np.clip(np.searchsorted(tp, tau, side="right") - 1, 0, tp.size - 2)
    t0, t1 = tp[k], tp[k + 1]
    v0, v1 = vp[k], vp[k + 1]
    width = t1 - t0
    frac = np.where(width > 0, (tau - t0) / np.where(width > 0, width, 1.0), 1.0)
    out = gain * (v0 + frac * (v1 - v0))
    return np.where(t >= start, out, 0.0)


def bang_bang_torque(n_samples: int, time_step: float, amplitude: float, start: float, width: float) -> np.ndarray:
    """Symmetric bang-bang hub torque, N m: +amplitude for ``width`` from ``start``, then −amplitude for ``width``.

    Edges are placed on whole samples, ``s = round(start/Δt)`` and ``m = round(width/Δt)``:
    ``τ[s:s+m] = +A``, ``τ[s+m:s+2m] = −A``, zero elsewhere (cut at ``n_samples``), so both halves
    carry exactly the same impulse ``A·mΔt``.

    Parameters
    ----------
    n_samples : int
        Length N of the sequence.
    time_step : float
        Δt, s.
    amplitude : float
        τ₀, N m.
    start : float
        Start of the positive pulse, s (≥ 0).
    width : float
        Duration of each half, s (> 0).
    """
    s = int(round(start / time_step))
    m = max(1, int(round(width / time_step)))
    tau = np.zeros(int(n_samples))
    tau[s : s + m] = amplitude
    tau[s + m : s + 2 * m] = -amplitude
    return tau


def amplitude_spectrum(signal: np.ndarray, time_step: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum of a real signal with a Hann window (mean removed).

    Parameters
    ----------
    signal : ndarray, shape (N,)
        Samples at spacing ``time_step`` (any unit u).
    time_step : float
        Δt, s.

    Returns
    -------
    freq : ndarray
        Frequencies, Hz (resolution 1/(NΔt)).
    amplitude : ndarray
        Amplitude of a sinusoid at each bin, u (the window's coherent gain is divided out).
    """
    x = np.asarray(signal, dtype=float)
    x = x - x.mean()
    win = np.hanning(len(x))
    amp = np.abs(np.fft.rfft(x * win)) * 2.0 / win.sum()
    return np.fft.rfftfreq(len(x), time_step), amp


class BangBangSettings(Section):
    """Bang-bang hub torque: +amplitude for ``width`` seconds from ``start``, then -amplitude for ``width``."""

    kind: Literal["bang_bang"] = Field("bang_bang", description="torque profile")
    amplitude: float = Field(0.3, description="torque amplitude τ0, N m")
    start: float = Field(0.1, ge=0, description="time the positive pulse begins, s")
    width: float = Field(
        0.275, gt=0, description="duration of each half of the pulse, s (0.3 s would put a spectral zero on mode 1)"
    )


def _bang_bang_summary(s: BangBangSettings, torque: np.ndarray, time_step: float, rigid_body_inertia: float) -> dict:
    # a symmetric pulse pair leaves the rigid body turned by τ0·T²/J and at rest (docs/beam_fd.md)
    width = np.sum(torque > 0) * time_step
    return {"impulse_each_half": float(np.sum(torque[torque > 0]) * time_step),
            "rigid_rotation_expected": float(s.amplitude * width**2 / rigid_body_inertia),
            # |U(f)| ∝ sin²(π f T)/f: the main lobe ends at the first spectral zero f = 1/T
            "band_hz": [0.0, 1.0 / s.width], "band_note": "main lobe; spectral zeros at k/width"}


register_excitation("bang_bang", BangBangSettings,
                    lambda s, n_samples, time_step, rng: bang_bang_torque(n_samples, time_step, s.amplitude, s.start,
                                                                          s.width),
                    "±amplitude pulse pair (the paper's Fig. 4)", summarize=_bang_bang_summary)


# --------------------------------------------------------------------------- PRBS, multisine, chirp


def _band_field(default: tuple[float, float], what: str):
    return Field(default, description=f"{what} [f_lo, f_hi], Hz, 0 ≤ f_lo < f_hi ≤ Nyquist")


def _check_band(band: tuple[float, float]) -> tuple[float, float]:
    lo, hi = band
    if not 0.0 <= lo < hi:
        raise ValueError(f"band must be [f_lo, f_hi] with 0 ≤ f_lo < f_hi (Hz), got [{lo:g}, {hi:g}]")
    return band


#: [f_lo, f_hi], Hz, checked 0 ≤ f_lo < f_hi (the Nyquist limit by the excitation's ``check``)
Band = Annotated[tuple[float, float], AfterValidator(_check_band)]


def _nyquist_problem(band: tuple[float, float], time_step: float) -> list[tuple[str, str]]:
    nyq = 0.5 / time_step
    if band[1] > nyq:
        return [("band", f"f_hi = {band[1]:g} Hz is above the Nyquist frequency {nyq:g} Hz of time_step {time_step:g} s")]
    return []


def _start_problem(start: float, time_step: float, duration: float) -> list[tuple[str, str]]:
    if int(round(start / time_step)) >= int(round(duration / time_step)) - 1:
        return [("start", f"start = {start:g} s leaves no samples of the {duration:g} s record to excite")]
    return []


class PrbsSettings(Section):
    """Pseudo-random binary torque: ±amplitude, switching only at multiples of ``clock`` after ``start``."""

    kind: Literal["prbs"] = Field("prbs", description="torque profile")
    amplitude: float = Field(0.1, gt=0, description="torque level ±amplitude, N m")
    clock: float = Field(0.004, gt=0, description="clock period: the sign may change only every clock seconds, s")
    start: float = Field(0.1, ge=0, description="time the sequence begins (zero before), s")


def prbs_torque(n_samples: int, time_step: float, amplitude: float, clock: float, start: float,
                rng: np.random.Generator) -> np.ndarray:
    """Random binary sequence, N m: ±amplitude with independent equiprobable signs per clock period.

    Clock period j spans samples ``s + ⌊j·clock/Δt + ½⌋`` up to the next edge, ``s = round(start/Δt)``;
    zero before ``s``. Independent signs give the power spectrum A²·clock·sinc²(f·clock) of a
    maximum-length PRBS without its period constraint: flat within 3 dB (−2.4 dB) up to 0.4/clock.
    """
    s = int(round(start / time_step))
    tau = np.zeros(int(n_samples))
    m = tau.size - s
    if m <= 0:
        return tau
    slots = int(np.ceil(m * time_step / clock)) + 1
    edges = np.floor(np.arange(slots + 1) * clock / time_step + 0.5).astype(np.int64)  # round half up
    signs = 2.0 * rng.integers(0, 2, size=slots) - 1.0
    tau[s:] = amplitude * signs[np.searchsorted(edges, np.arange(m), side="right") - 1]
    return tau


def _prbs_check(s: PrbsSettings, time_step: float, duration: float) -> list[tuple[str, str]]:
    out = _start_problem(s.start, time_step, duration)
    if s.clock < time_step * (1 - 1e-9):
        out.append(("clock", f"clock = {s.clock:g} s is shorter than time_step {time_step:g} s (allowed: ≥ time_step)"))
    return out


def _prbs_summary(s: PrbsSettings, torque: np.ndarray, time_step: float, rigid_body_inertia: float) -> dict:
    return {"band_hz": [0.0, 0.4 / s.clock], "band_note": "spectrum ∝ sinc²(f·clock): within 3 dB of DC up to 0.4/clock",
            "switches": int(np.count_nonzero(np.diff(torque[int(round(s.start / time_step)):])))}


class MultisineSettings(Section):
    """Schroeder-phased multisine: equal-amplitude sines on the record's frequency grid in ``band``."""

    kind: Literal["multisine"] = Field("multisine", description="torque profile")
    rms: float = Field(0.05, gt=0, description="RMS torque, N m")
    band: Band = _band_field((1.0, 100.0), "excited band")
    start: float = Field(0.1, ge=0, description="time the signal begins (zero before), s")


def multisine_lines(n_active: int, time_step: float, band: tuple[float, float]) -> np.ndarray:
    """FFT bins k ≥ 1 of an ``n_active``-sample period whose frequency k/(n_active·Δt) lies in ``band``."""
    df = 1.0 / (n_active * time_step)
    k = np.arange(max(1, int(np.ceil(band[0] / df - 1e-9))), int(np.floor(band[1] / df + 1e-9)) + 1)
    return k[k < (n_active + 1) // 2 + (n_active % 2 == 0)]


def multisine_torque(n_samples: int, time_step: float, rms: float, band: tuple[float, float], start: float,
                     rng: np.random.Generator) -> np.ndarray:
    """Multisine torque, N m: K equal sines of amplitude rms·√(2/K) with Schroeder phases.

    One period spans the record after ``start`` (n samples), so the lines are the record's own
    frequency grid k/(nΔt) inside ``band`` (no leakage in a spectrum of that span). Phases
    φ_k = −π k(k−1)/K (Schroeder 1970: a low crest factor); the period is then shifted
    circularly by a lag drawn from ``rng``, so seeds give different records with the same lines,
    amplitudes and crest factor.
    """
    s = int(round(start / time_step))
    tau = np.zeros(int(n_samples))
    m = tau.size - s
    if m <= 1:
        return tau
    lines = multisine_lines(m, time_step, band)
    if lines.size == 0:
        return tau
    K = lines.size
    idx = np.arange(1, K + 1)
    phase = -np.pi * idx * (idx - 1) / K
    spec = np.zeros(m // 2 + 1, dtype=complex)
    spec[lines] = 0.5 * m * rms * np.sqrt(2.0 / K) * np.exp(1j * phase)
    period = np.fft.irfft(spec, m)
    tau[s:] = np.roll(period, int(rng.integers(0, m)))
    return tau


def _multisine_check(s: MultisineSettings, time_step: float, duration: float) -> list[tuple[str, str]]:
    out = _start_problem(s.start, time_step, duration) + _nyquist_problem(s.band, time_step)
    if not out:
        m = int(round(duration / time_step)) - int(round(s.start / time_step))
        if multisine_lines(m, time_step, s.band).size == 0:
            out.append(("band", f"[{s.band[0]:g}, {s.band[1]:g}] Hz holds no line of the record's frequency grid "
                                f"(spacing {1 / (m * time_step):.4g} Hz); widen the band or simulate longer"))
    return out


def _multisine_summary(s: MultisineSettings, torque: np.ndarray, time_step: float, rigid_body_inertia: float) -> dict:
    st = int(round(s.start / time_step))
    x = torque[st:]
    lines = multisine_lines(x.size, time_step, s.band) / (x.size * time_step)
    return {"band_hz": [float(lines[0]), float(lines[-1])] if lines.size else [], "lines": int(lines.size),
            "line_spacing_hz": 1.0 / (x.size * time_step),
            "crest_factor": float(np.max(np.abs(x)) / np.sqrt(np.mean(x**2))) if x.size else 0.0}


class ChirpSettings(Section):
    """Linear frequency sweep from band[0] to band[1] in ``sweep_time``, repeated until the record ends."""

    kind: Literal["chirp"] = Field("chirp", description="torque profile")
    amplitude: float = Field(0.1, gt=0, description="torque amplitude, N m")
    band: Band = _band_field((1.0, 100.0), "swept band")
    start: float = Field(0.1, ge=0, description="time the first sweep begins (zero before), s")
    sweep_time: float = Field(2.0, gt=0, description="duration of one sweep from f0 to f1, s")


def chirp_torque(n_samples: int, time_step: float, amplitude: float, band: tuple[float, float], start: float,
                 sweep_time: float, rng: np.random.Generator) -> np.ndarray:
    """Linear chirp, N m: A·sin(φ0 + 2π(f0 τ + (f1 − f0) τ²/(2T))), τ = (t − start) mod T.

    Instantaneous frequency f0 + (f1 − f0)·τ/T, Hz; the initial phase φ0 is drawn from ``rng``.
    Zero before ``start``.
    """
    s = int(round(start / time_step))
    tau = np.zeros(int(n_samples))
    m = tau.size - s
    if m <= 0:
        return tau
    f0, f1 = band
    phi0 = float(rng.uniform(0.0, 2.0 * np.pi))
    t = np.mod(np.arange(m) * time_step, sweep_time)
    tau[s:] = amplitude * np.sin(phi0 + 2.0 * np.pi * (f0 * t + 0.5 * (f1 - f0) / sweep_time * t**2))
    return tau


def _chirp_check(s: ChirpSettings, time_step: float, duration: float) -> list[tuple[str, str]]:
    out = _start_problem(s.start, time_step, duration) + _nyquist_problem(s.band, time_step)
    if s.start + s.sweep_time > duration * (1 + 1e-12):
        out.append(("sweep_time", f"start + sweep_time = {s.start + s.sweep_time:g} s exceeds the record's "
                                  f"duration {duration:g} s: the band would not be swept"))
    return out


def _chirp_summary(s: ChirpSettings, torque: np.ndarray, time_step: float, rigid_body_inertia: float) -> dict:
    active = (torque.size - int(round(s.start / time_step))) * time_step
    return {"band_hz": [float(s.band[0]), float(s.band[1])], "sweeps": float(active / s.sweep_time)}


register_excitation("prbs", PrbsSettings,
                    lambda s, n_samples, time_step, rng: prbs_torque(n_samples, time_step, s.amplitude, s.clock,
                                                                     s.start, rng),
                    "random binary ±amplitude on a clock grid", summarize=_prbs_summary, check=_prbs_check)
register_excitation("multisine", MultisineSettings,
                    lambda s, n_samples, time_step, rng: multisine_torque(n_samples, time_step, s.rms, s.band,
                                                                          s.start, rng),
                    "Schroeder-phased multisine on the record's grid", summarize=_multisine_summary,
                    check=_multisine_check)
register_excitation("chirp", ChirpSettings,
                    lambda s, n_samples, time_step, rng: chirp_torque(n_samples, time_step, s.amplitude, s.band, s.start,
                                                                       s.sweep_time, rng),
                    "linear frequency sweep, repeated", summarize=_chirp_summary, check=_chirp_check)
