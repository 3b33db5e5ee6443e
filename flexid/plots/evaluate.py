"""Figures of the evaluate stage: step responses GA vs PSO (paper Figs. 13 and 15), the
repeating-sequence disturbance (Fig. 14), the disturbed responses, and the FD-plant responses
with the elastic tip deflection.

Only draws: every array comes from the stage. Long signals are thinned to at most
``MAX_POINTS`` points by striding.
"""

from __future__ import annotations

from pathlib import Path
from typing import Collection, Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flexid.plots.style import optimizer_color

MAX_POINTS = 4000

#: one colour per optimiser, one line style per plant
STYLES = {"model": "-", "fd": "--"}

Curve = tuple[np.ndarray, np.ndarray]


def _thin(n: int) -> slice:
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def _finite(y: np.ndarray) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    return np.where(np.isfinite(y), y, np.nan)


def _cut(y: np.ndarray, limit: float | None) -> tuple[np.ndarray, bool]:
    """``y`` up to its first excursion beyond ``±limit`` (nan after it), and whether it was cut.

    A diverging loop would otherwise paint the whole axis; the cut curve ends where it leaves
    the plotted range and is labelled as diverging.
    """
    y = _finite(y)
    if limit is None:
        return y, False
    out = np.flatnonzero(~(np.abs(y) <= limit))
    if out.size == 0:
        return y, False
    y = y.copy()
    y[out[0] + 1 :] = np.nan
    return y, True


def _lines(ax, curves: Mapping[tuple[str, str], Curve], label_fmt: str = "{opt} on {plant}",
           limit: float | None = None, diverging: Collection = ()) -> None:
    """Draw the curves; if every curve diverges, zoom the time axis onto the divergence."""
    ends = []
    for (opt, plant), (t, y) in curves.items():
        y, cut = _cut(y, limit if (opt, plant) in diverging else None)
        n = len(t)
        if cut:
            n = int(np.flatnonzero(np.isfinite(y))[-1]) + 1 if np.isfinite(y).any() else 1
            ends.append(float(t[min(n, len(t) - 1)]))
        k = _thin(n)
        label = label_fmt.format(opt=opt.upper(), plant=plant) + (" (diverges)" if cut else "")
        ax.plot(t[:n][k], y[:n][k], STYLES.get(plant, "-"), color=optimizer_color(opt), lw=1.2, label=label)
    if ends and len(ends) == len(curves):
        ax.set_xlim(0, 1.5 * max(ends) if max(ends) > 0 else 1.0)


def _finish(fig, ax, path: Path, xlabel: str, ylabel: str, title: str, legend: bool = True) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def step_responses(path: Path, curves: Mapping[tuple[str, str], Curve], reference: float, title: str,
                   diverging: Collection = ()) -> None:
    """Closed-loop step responses, normalised output, per (optimiser, plant) (Figs. 13 and 15).

    Curves whose key is in ``diverging`` (unstable loops) are cut where they leave ±3 × reference.
    """
    fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=100)
    t_end = max(float(t[-1]) for t, _ in curves.values())
    ax.plot([0, t_end], [reference, reference], ":", color="k", lw=1.0, label="reference")
    _lines(ax, curves, limit=3 * abs(reference), diverging=diverging)
    _finish(fig, ax, path, "time (s)", "tip displacement (normalised)", title)


def disturbance(path: Path, t: np.ndarray, d: np.ndarray, title: str) -> None:
    """The repeating-sequence disturbance added to the control signal (Fig. 14)."""
    fig, ax = plt.subplots(figsize=(7.0, 3.2), dpi=100)
    k = _thin(len(t))
    ax.plot(t[k], d[k], color="tab:red", lw=1.2)
    _finish(fig, ax, path, "time (s)", "disturbance (normalised control)", title, legend=False)


def fd_responses(
    path: Path,
    tip: Mapping[tuple[str, str], Curve],
    deflection: Mapping[tuple[str, str], Curve],
    reference_m: float,
    title: str,
    diverging: Collection = (),
) -> None:
    """FD-plant responses: tip displacement (m) and elastic tip deflection (mm), two panels.

    Unstable loops (keys in ``diverging``) are cut where they leave ±3 × reference (both panels).
    """
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.0, 5.6), dpi=100)
    t_end = max(float(t[-1]) for t, _ in tip.values())
    a1.plot([0, t_end], [reference_m, reference_m], ":", color="k", lw=1.0, label="reference")
    _lines(a1, tip, "{opt} on the FD beam", limit=3 * abs(reference_m), diverging=diverging)
    a1.set_ylabel("tip displacement (m)")
    a1.set_xlabel("time (s)")
    a1.set_title(title)
    a1.grid(True, alpha=0.3)
    a1.legend(loc="best", fontsize=8)
    mm = {key: (t, 1e3 * np.asarray(y)) for key, (t, y) in deflection.items()}
    _lines(a2, mm, "{opt}", limit=3e3 * abs(reference_m), diverging=diverging)
    _finish(fig, a2, path, "time (s)", "tip deflection (mm)", "elastic tip deflection w(L, t)")


def control_signals(path: Path, curves: Mapping[tuple[str, str], Curve], title: str, limit: float | None = None,
                    diverging: Collection = ()) -> None:
    """Hub torque commanded by each loop, N m (unstable loops cut where they leave ``±limit``)."""
    fig, ax = plt.subplots(figsize=(7.0, 3.6), dpi=100)
    _lines(ax, curves, limit=limit, diverging=diverging)
    _finish(fig, ax, path, "time (s)", "hub torque (N m)", title)


def variant_responses(path: Path, curves: Mapping[tuple, Curve], reference_m: float, title: str) -> None:
    """FD tip displacement (m) of each optimiser's loop on each beam variant ``(opt, ζ, payload)``."""
    from flexid.plots.style import optimizer_color, optimizer_label

    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=100)
    t_end = max(float(t[-1]) for t, _ in curves.values())
    ax.plot([0, t_end], [reference_m, reference_m], ":", color="k", lw=1.0, label="reference")
    styles = {}
    for (opt, z, m), (t, y) in curves.items():
        ls = styles.setdefault((z, m), ["-", "--", "-.", ":"][len(styles) % 4])
        y = np.asarray(y, dtype=float)
        y = np.where(np.abs(y) <= 3 * abs(reference_m), y, np.nan)
        k = _thin(len(t))
        ax.plot(np.asarray(t)[k], y[k], ls, color=optimizer_color(opt), lw=1.1,
                label=f"{optimizer_label(opt)}, ζ={z:g}, {1e3 * m:g} g")
    _finish(fig, ax, path, "time (s)", "tip displacement (m)", title)
