"""Figures of the ingest stage: each channel against time, the channels' spectra, input→output coherence.

Only draws: the stage computes every array (Welch PSDs and coherence in
:mod:`flexid.ingest.analysis`). Long records arrive as their min/max envelope
(:func:`flexid.plots.lines.envelope_curves`, called by the stage so that 1282 points per channel are sent to the plot
process instead of the whole record: the minimum and maximum of each of
:data:`~flexid.plots.lines.FIGURE_PIXELS` groups of samples, at least one group per pixel column
of the axes, so every peak stays visible; 0.13 s less drawing per figure than from 4002 points,
and 32 MB less to pickle for a 10⁶-sample, three-channel record).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from flexid.decades import decade_unit, squared_unit
from flexid.plots.lines import figure, plain_log_labels, save_figure

#: width (in) of the figures, at :func:`~flexid.plots.lines.figure`'s 100 dpi: FIGURE_PIXELS columns
WIDTH = 6.4
#: fixed margins (in) instead of tight_layout, whose layout pass drew every label once more: 0.25 s
#: of the plot process's 0.6 s for the three figures of a recording (docs/performance.md)
LEFT, RIGHT, BOTTOM, TOP = 0.9, 0.2, 0.5, 0.35
#: y intervals at most of a time-series panel (1.3 in tall), at matplotlib's automatic steps: its own choice
#: is 5-7 ticks there, each a Tick of four artists to build and draw (~0.01 s of a three-panel figure)
PANEL_Y_BINS = 4


def _margins(fig: Figure, height: float) -> None:
    fig.subplots_adjust(left=LEFT / WIDTH, right=1 - RIGHT / WIDTH, bottom=BOTTOM / height, top=1 - TOP / height,
                        hspace=0.2)


def time_series(path: Path, curves: dict, units: dict, title: str = "Recording") -> None:
    """Every channel against time (s), one panel each, in its unit.

    ``curves``: channel name → (t, x), e.g. from :func:`flexid.plots.lines.envelope_curves`.
    """
    n = len(curves)
    height = 1.2 + 1.5 * n
    fig, axes = figure((WIDTH, height), n, 1, sharex=True, squeeze=False)
    axes = axes[:, 0]
    for ax, (name, (t, x)) in zip(axes, curves.items()):
        ax.plot(t, x, lw=0.8)
        unit = units.get(name, "")
        ax.set_ylabel(f"{name} ({unit})" if unit else name, fontsize=8)
        ax.yaxis.set_major_locator(MaxNLocator(PANEL_Y_BINS, steps=[1, 2, 2.5, 5, 10]))
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(title, y=1.0)  # an explicit y skips the automatic title placement (its own layout pass)
    _margins(fig, height)
    save_figure(fig, path)


def _shade_band(ax, band: dict | None, label: str) -> None:
    """The input's excited band shaded grey, the stretches inside it that are not excited (a PRBS's nulls) left white."""
    if band and band.get("low_hz") is not None:
        ax.axvspan(band["low_hz"], band["high_hz"], color="0.85", zorder=0, label=label)
        for a, b in band.get("unexcited_hz", []):
            ax.axvspan(a, b, color="white", zorder=0.5, lw=0)


def spectra(path: Path, f: np.ndarray, psd: dict, units: dict, band: dict | None, decades: dict | None = None) -> None:
    """Welch PSD of every channel (unit²/Hz, log scale), the input's excited band shaded; ``decades``: channel → e of
    a tiny channel, whose PSD is in (10^e unit)²/Hz (:mod:`flexid.decades`)."""
    fig, ax = figure((WIDTH, 4.0))
    for name, p in psd.items():
        unit = decade_unit(units.get(name, ""), (decades or {}).get(name, 0))
        ax.semilogy(f[1:], np.maximum(p[1:], 1e-300), lw=0.8, label=f"{name} ({squared_unit(unit)}/Hz)" if unit else name)
    _shade_band(ax, band, f"excited band (−{band['threshold_db']:g} dB)" if band else "")
    plain_log_labels(ax)  # "1e-06" decade labels: mathtext's would cost ~0.3 s in the plot process
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("power spectral density")
    ax.set_title("Spectra (Welch)", y=1.0)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right", framealpha=0.8)  # a fixed place: "best" searched every curve's points
    _margins(fig, 4.0)
    save_figure(fig, path)


def coherence(path: Path, f: np.ndarray, curves: dict, input_name: str, band: dict | None) -> None:
    """Magnitude-squared coherence between the input and each output, 0..1."""
    fig, ax = figure((WIDTH, 3.6))
    for name, c in curves.items():
        ax.plot(f, c, lw=0.8, label=f"{input_name} → {name}")
    _shade_band(ax, band, "excited band")
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("coherence γ²")
    ax.set_title("Coherence input → outputs", y=1.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="center right", framealpha=0.8)  # a fixed place: "best" searched every curve's points
    _margins(fig, 3.6)
    save_figure(fig, path)
