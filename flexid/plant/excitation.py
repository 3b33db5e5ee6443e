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
from typing import Callable, Literal, Sequence

import numpy as np
from pydantic import Field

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
    """

    settings: type[Section]
    generate: Generator
    description: str = ""
    summarize: Callable[..., dict] | None = None


EXCITATIONS: Registry[Excitation] = Registry("excitation")


def register_excitation(name: str, settings: type[Section], generate: Generator, description: str = "",
                        *, summarize: Callable[..., dict] | None = None, replace: bool = False) -> Excitation:
    """Register an excitation under ``name`` (the value of ``simulate.torque.kind``)."""
    return EXCITATIONS.register(name, Excitation(settings, generate, description, summarize), replace=replace)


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
    with np.errstate(invalid="ignore", divide="ignore"):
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
    if n_samples < 0:
        raise ValueError(f"n_samples must be ≥ 0, got {n_samples}")
    if not time_step > 0 or not width > 0 or not start >= 0:
        raise ValueError(f"need time_step > 0, width > 0, start ≥ 0; got {time_step}, {width}, {start}")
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


def _bang_bang(s: BangBangSettings, n_samples: int, time_step: float, rng: np.random.Generator) -> np.ndarray:
    return bang_bang_torque(n_samples, time_step, s.amplitude, s.start, s.width)


def _bang_bang_summary(s: BangBangSettings, torque: np.ndarray, time_step: float, rigid_body_inertia: float) -> dict:
    # a symmetric pulse pair leaves the rigid body turned by τ0·T²/J and at rest (docs/beam_fd.md)
    width = np.sum(torque > 0) * time_step
    return {"impulse_each_half": float(np.sum(torque[torque > 0]) * time_step),
            "rigid_rotation_expected": float(s.amplitude * width**2 / rigid_body_inertia)}


register_excitation("bang_bang", BangBangSettings, _bang_bang, "±amplitude pulse pair (the paper's Fig. 4)",
                    summarize=_bang_bang_summary)
