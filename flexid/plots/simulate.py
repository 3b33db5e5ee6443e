"""Figures of the simulate stage: input torque (paper Fig. 4), tip displacement (Fig. 5),
elastic tip deflection, and the deflection spectrum against the FD model's natural frequencies.

Only draws: every array comes from the stage. Long signals are drawn through their min/max
envelope (:func:`flexid.plots.lines.envelope`): the same pixels from a few thousand points.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexid.plots.lines import envelope, figure, finish, plain_log_labels

#: the fixed margins of every figure here
MARGINS = {"left": 0.14, "right": 0.97, "bottom": 0.14, "top": 0.91}


def _time_plot(path: Path, t: np.ndarray, y: np.ndarray, ylabel: str, title: str, steps: bool = False) -> None:
    fig, ax = figure()
    ax.plot(*envelope(t, y), lw=1.0, drawstyle="steps-post" if steps else "default")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    finish(fig, path, ax, **MARGINS)


def torque(path: Path, t: np.ndarray, tau: np.ndarray, title: str = "Input: hub torque") -> None:
    """Hub torque, N m, against time, s (the paper's Fig. 4 for the bang-bang input)."""
    _time_plot(path, t, tau, "hub torque (N m)", title, steps=True)


def torque_spectrum(path: Path, freq_hz: np.ndarray, amplitude: np.ndarray, band_hz, natural_hz: np.ndarray,
                    fmax: float) -> None:
    """Amplitude spectrum of the torque (N m) with the band the excitation states and the beam's modes.

    Parameters
    ----------
    freq_hz, amplitude : ndarray
        One-sided spectrum (Hz, N m) computed by the stage.
    band_hz : sequence of two floats or None
        The excited band of ``summary.json``, shaded.
    natural_hz : ndarray
        Flexible-mode frequencies of the FD model, Hz.
    fmax : float
        Upper end of the frequency axis, Hz.
    """
    _spectrum(path, freq_hz, amplitude, natural_hz, fmax, label="torque", unit="N m",
              title="Spectrum of the input torque", lw=0.8, band_hz=band_hz, reduce=True)


def tip_displacement(path: Path, t: np.ndarray, y: np.ndarray) -> None:
    """Total tip displacement y(L) = Lθ + w(L), m (the paper's Fig. 5)."""
    _time_plot(path, t, y, "tip displacement (m)", "Output: tip displacement y(L, t)")


def tip_deflection(path: Path, t: np.ndarray, w: np.ndarray) -> None:
    """Elastic tip deflection w(L) = y(L) − Lθ, m."""
    _time_plot(path, t, w, "tip deflection (m)", "Elastic tip deflection w(L, t)")


def spectrum(path: Path, freq_hz: np.ndarray, amplitude: np.ndarray, natural_hz: np.ndarray, fmax: float) -> None:
    """Amplitude spectrum of the tip deflection with the model's natural frequencies as dashed lines.

    Parameters
    ----------
    freq_hz, amplitude : ndarray
        One-sided spectrum (Hz, m) computed by the stage.
    natural_hz : ndarray
        Flexible-mode frequencies of the FD model, Hz.
    fmax : float
        Upper end of the frequency axis, Hz.
    """
    _spectrum(path, freq_hz, amplitude, natural_hz, fmax, label="tip deflection", unit="m",
              title="Spectrum of the tip deflection", lw=1.0)


def _spectrum(path: Path, freq_hz: np.ndarray, amplitude: np.ndarray, natural_hz: np.ndarray, fmax: float, *,
              label: str, unit: str, title: str, lw: float, band_hz=None, reduce: bool = False) -> None:
    """One amplitude spectrum up to ``fmax`` Hz on a log axis, the FD modes dashed, an optional shaded band."""
    keep = (freq_hz > 0) & (freq_hz <= fmax)
    fig, ax = figure()
    amp = amplitude[keep]
    if np.any(amp > 0):
        ax.semilogy(*(envelope(freq_hz[keep], amp) if reduce else (freq_hz[keep], amp)), lw=lw, label=label)
    else:  # nothing moved (zero torque): a log axis has nothing to show
        ax.plot(freq_hz[keep], amp, lw=lw, label=f"{label} (zero)")
    if band_hz and len(band_hz) == 2:
        ax.axvspan(band_hz[0], min(band_hz[1], fmax), color="C2", alpha=0.12, label="stated band")
    for i, f in enumerate(natural_hz[natural_hz <= fmax]):
        ax.axvline(f, color="C3", ls="--", lw=0.8, label="FD natural frequencies" if i == 0 else None)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(f"amplitude ({unit})")
    ax.set_title(title)
    plain_log_labels(ax)
    ax.legend(loc="upper right")
    finish(fig, path, ax, **MARGINS)
