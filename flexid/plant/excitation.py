"""Input signals: the estimation torque (bang-bang, eq. of Fig. 4) and the evaluate stage's
repeating-sequence disturbance (Fig. 14), and their amplitude spectrum.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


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

