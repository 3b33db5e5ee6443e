"""Figures of the tune stage: cost vs generation for GA and PSO (paper Figs. 12 and 16), the
step response of every generation's best (Figs. 13 and 15) and the final responses side by side.

Only draws: every array comes from the stage (responses already resampled by it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib import colormaps
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize

from flexid.plots import style
from flexid.plots.lines import figure, finish, physical_axis, plain_log_labels


def _physical(ax, physical) -> float:
    """Secondary axis for ``physical = (y_scale, unit)``; the right margin the figure needs."""
    if physical is None or physical_axis(ax, physical[0], f"output ({physical[1] or 'physical units'})") is None:
        return 0.97
    return 0.85


def cost_history(path: Path, histories: Mapping[str, Mapping[str, np.ndarray]], cost_name: str = "mse",
                 palette: style.Palette | None = None) -> None:
    """Best-so-far (solid) and population mean (dashed) cost per generation, log scale.

    ``histories[name]`` holds ``best`` and ``mean`` arrays (one value per generation; inf allowed).
    """
    look = style.palette(palette)
    fig, ax = figure()
    for name, h in histories.items():
        g = np.arange(1, len(h["best"]) + 1)
        best = np.where(np.isfinite(h["best"]), h["best"], np.nan)
        mean = np.where(np.isfinite(h["mean"]), h["mean"], np.nan)
        c = look.color(name)
        ax.plot(g, best, color=c, lw=1.6, label=f"{look.label(name)} best")
        ax.plot(g, mean, color=c, lw=0.9, ls="--", alpha=0.7, label=f"{look.label(name)} population mean")
    if np.any(np.isfinite([np.nanmax(np.r_[h["best"], np.nan]) for h in histories.values()])):
        ax.set_yscale("log")
        plain_log_labels(ax, minor=True)  # a range within one decade still gets minor-tick labels
    ax.set_xlabel("generation / iteration")
    ax.set_ylabel(f"cost ({cost_name}, eq. 25)")
    ax.set_title("Cost vs iteration (paper Figs. 12 and 16)", y=1.0)
    ax.legend(fontsize=8)
    finish(fig, path, ax, left=0.15, right=0.97, bottom=0.13, top=0.91)


#: step_generations draws a response until it leaves ±this × |reference| (it diverges: the rest says nothing)
DIVERGED_REACH = 10.0


def _cut_diverged(y: np.ndarray, reference: float) -> np.ndarray:
    """``y`` as float, NaN where not finite and from its first sample beyond ±DIVERGED_REACH·|reference| on."""
    y = np.array(y, dtype=float)
    with np.errstate(invalid="ignore"):
        out = ~(np.abs(y) <= DIVERGED_REACH * max(abs(float(reference)), np.finfo(float).tiny))
    if out.any():
        y[int(np.argmax(out)):] = np.nan
    return y


def step_generations(path: Path, t: np.ndarray, responses: Sequence[np.ndarray], reference: float, title: str,
                     physical: tuple[float, str] | None = None) -> None:
    """Step response of the best controller of every generation, coloured from first to last.

    ``physical = (y_scale, unit)`` adds a right-hand axis in physical units (output × y_scale).
    """
    fig, ax = figure()
    cmap = colormaps["viridis"]
    n = max(len(responses) - 1, 1)
    # one LineCollection for all generations: one artist to draw instead of one per generation; a response is
    # cut where it leaves ±DIVERGED_REACH·|reference| (a diverged loop near 1e308 overflowed matplotlib's ticker)
    segments = [np.column_stack([t, _cut_diverged(y, reference)]) for y in responses]
    ax.add_collection(LineCollection(segments, colors=[cmap(i / n) for i in range(len(responses))], linewidths=0.7,
                                     alpha=0.8))
    ax.autoscale_view()
    ax.axhline(reference, color="k", lw=0.8, ls=":")
    sm = ScalarMappable(cmap=cmap, norm=Normalize(1, len(responses)))
    _physical(ax, physical)
    fig.colorbar(sm, ax=ax, label="generation", pad=0.16 if physical is not None else 0.05)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("output (normalised)")
    ax.set_title(title, y=1.0)
    finish(fig, path, ax, left=0.12, right=0.98, bottom=0.13, top=0.91)


def step_final(path: Path, t: np.ndarray, responses: Mapping[str, np.ndarray], reference: float, labels: Mapping[str, str],
               physical: tuple[float, str] | None = None, palette: style.Palette | None = None) -> None:
    """The final step responses of every optimiser with the reference (GA wide and pale under PSO).

    ``physical = (y_scale, unit)`` adds a right-hand axis in physical units (output × y_scale).
    """
    look = style.palette(palette)
    fig, ax = figure()
    for name, y in responses.items():
        ax.plot(t, np.where(np.isfinite(y), y, np.nan), label=labels.get(name, name),
                **look.style(name, points=len(t)))
    ax.axhline(reference, color="k", lw=0.8, ls=":", label="reference")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("output (normalised)")
    ax.set_title("Tuned PIDs on the identified model", y=1.0)
    ax.legend(fontsize=8)
    finish(fig, path, ax, left=0.15, right=_physical(ax, physical), bottom=0.13, top=0.91)
