"""Figures of a sweep: tuned cost per optimiser across the points (box plots), feasible (or
FD-stable) rate per optimiser, FD step metrics against the payload, and the cross-evaluation heatmap.

Only draws: the rows come from :mod:`flexid.sweep.summary`. Each function returns a bare
:class:`~matplotlib.figure.Figure` (no pyplot), or ``None`` when there is nothing to draw.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from flexid.plots.lines import FIGSIZE, figure, plain_log_labels
from flexid.plots.style import Palette
from flexid.text import format_value


def _short(labels: Sequence[str]) -> tuple[list[str], str]:
    """Labels ``k1=v1,k2=v2`` with the same keys throughout -> the values alone, and the keys."""
    parts = [[kv.split("=", 1) for kv in lab.split(",")] if lab else [] for lab in labels]
    keys = {tuple(k for k, *_ in p) for p in parts}
    if len(keys) == 1 and all(len(kv) == 2 for p in parts for kv in p):
        return [", ".join(v for _, v in p) for p in parts], ", ".join(next(iter(keys)))
    return list(labels), ""


def _finite(values) -> list[float]:
    return [float(v) for v in values if v is not None and not isinstance(v, bool) and np.isfinite(v)]


def cost_boxplot(rows: Sequence[Mapping], optimizers: Sequence[str], group_keys: Sequence[str]) -> Figure | None:
    """Box plot of each optimiser's tuned cost over the points (one box per optimiser and group)."""
    look = Palette.of_registry()
    groups: dict[str, list[Mapping]] = {}
    for r in rows:
        groups.setdefault(",".join(f"{k}={format_value(r.get(k))}" for k in group_keys), []).append(r)
    data, labels, colors = [], [], []
    short, keys = _short(list(groups))
    for g, members in zip(short, groups.values()):
        for opt in optimizers:
            data.append(_finite(m.get(f"{opt}.cost") for m in members))
            labels.append(look.label(opt) + (f"\n{g}" if g else ""))
            colors.append(look.color(opt))
    if not any(data):
        return None
    fig, ax = figure((max(FIGSIZE[0], 0.9 * len(data)), FIGSIZE[1]))
    parts = ax.boxplot([d if d else [np.nan] for d in data], showfliers=True)
    for box, median, c in zip(parts["boxes"], parts["medians"], colors):
        box.set_color(c)
        median.set_color(c)
    ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
    flat = [v for d in data for v in d]
    if flat and min(flat) > 0 and max(flat) / min(flat) > 100:
        ax.set_yscale("log")
        plain_log_labels(ax, minor=True)
    ax.set_ylabel("tuned cost (finite points)")
    if keys:
        ax.set_xlabel(keys)
    ax.set_title(f"Tuned cost per optimiser over {len(rows)} points", y=1.0)
    ax.grid(True, axis="y", alpha=0.3)
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.22 if group_keys else 0.12, top=0.9)
    return fig


def feasible_rate(rows: Sequence[Mapping], optimizers: Sequence[str]) -> Figure | None:
    """Share of points with a feasible controller per optimiser (``feasible`` of result.json);
    where no point records feasibility, the share stable on the FD beam instead (the bar says which)."""
    look = Palette.of_registry()
    rates, labels, colors = [], [], []
    for opt in optimizers:
        feas = [r.get(f"{opt}.feasible") for r in rows if isinstance(r.get(f"{opt}.feasible"), bool)]
        what = "feasible"
        if not feas:
            feas = [r.get(f"{opt}.fd.stable") for r in rows if isinstance(r.get(f"{opt}.fd.stable"), bool)]
            what = "stable on FD"
        if feas:
            rates.append(sum(feas) / len(feas))
            labels.append(f"{look.label(opt)}\n{what} ({sum(feas)}/{len(feas)})")
            colors.append(look.color(opt))
    if not rates:
        return None
    fig, ax = figure()
    ax.bar(range(len(rates)), rates, color=colors)
    ax.set_xticks(range(len(rates)), labels, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("share of points")
    ax.set_title("Feasible (or FD-stable) controllers per optimiser", y=1.0)
    ax.grid(True, axis="y", alpha=0.3)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.18, top=0.9)
    return fig


#: FD step metrics drawn against a grid key: column suffix -> axis label
AGAINST = {"fd.overshoot_percent": "FD overshoot, %", "fd.settling_time": "FD settling time, s", "cost": "tuned cost"}


def metrics_against(rows: Sequence[Mapping], optimizers: Sequence[str], key: str, xlabel: str) -> Figure | None:
    """Median (markers) and min–max (bars) of FD metrics over the points at each value of ``key``."""
    look = Palette.of_registry()
    xs = sorted({r[key] for r in rows if isinstance(r.get(key), (int, float))})
    if not xs:
        return None
    fig, axes = figure((FIGSIZE[0], 2.4 * len(AGAINST)), len(AGAINST), 1, sharex=True)
    for ax, (suffix, label) in zip(axes, AGAINST.items()):
        for opt in optimizers:
            med, lo, hi, xv = [], [], [], []
            for x in xs:
                v = _finite(r.get(f"{opt}.{suffix}") for r in rows if r.get(key) == x)
                if v:
                    xv.append(x)
                    med.append(np.median(v))
                    lo.append(np.median(v) - min(v))
                    hi.append(max(v) - np.median(v))
            if xv:
                ax.errorbar(xv, med, yerr=[lo, hi], marker="o", capsize=3, label=look.label(opt),
                            color=look.color(opt))
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"Step metrics against {key} (median, min–max)", y=1.0)
    axes[-1].set_xlabel(xlabel)
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.08, top=0.95, hspace=0.15)
    return fig


def cross_heatmap(tuned: Sequence[str], run: Sequence[str], median: np.ndarray, stable: np.ndarray, optimizer: str) -> Figure | None:
    """Median cost of the controllers tuned on each plant (rows) run on each plant (columns);
    each cell is annotated with the share of stable loops."""
    look = Palette.of_registry()
    if not tuned or not run:
        return None
    fig, ax = figure((max(5.5, 1.2 * len(run) + 3.0), max(3.4, 0.5 * len(tuned) + 2.0)))
    shown = np.where(np.isfinite(median) & (median > 0), median, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        im = ax.imshow(np.log10(shown), cmap="viridis", aspect="auto")
    fig.colorbar(im, ax=ax, label="log10 median cost")
    for i in range(len(tuned)):
        for j in range(len(run)):
            if np.isfinite(stable[i, j]):
                ax.text(j, i, f"{stable[i, j]:.0%}", ha="center", va="center", fontsize=8, color="w")
    run_s, run_k = _short(run)
    tuned_s, tuned_k = _short(tuned)
    ax.set_xticks(range(len(run)), run_s, rotation=20 if run_k == "" else 0, ha="right" if run_k == "" else "center", fontsize=8)
    ax.set_yticks(range(len(tuned)), tuned_s, fontsize=8)
    ax.set_xlabel("runs on (FD beam)" + (f": {run_k}" if run_k else ""))
    ax.set_ylabel("tuned on" + (f": {tuned_k}" if tuned_k else ""))
    ax.set_title(f"{look.label(optimizer)}: cross-evaluation (text: stable share)", y=1.0)
    fig.subplots_adjust(left=0.2, right=0.88, bottom=0.2, top=0.9)
    return fig
