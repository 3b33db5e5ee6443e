"""Figures of input shaping (docs/shaping.md): the robustness curves (analytic and measured), the
open-loop manoeuvre unshaped and shaped, and the closed loops with and without the shaper.

Only draws: every array comes from the evaluate stage. Long records are drawn through their
min/max envelope (:func:`flexid.plots.lines.envelope`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from flexid.plots import style
from flexid.plots.lines import envelope, figure, finish


def _finish(fig, ax, path: Path, xlabel: str, ylabel: str, title: str, legend_loc: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, y=1.0, fontsize=10)
    ax.legend(loc=legend_loc, fontsize=7)
    finish(fig, path, ax, left=0.1, right=0.97, bottom=0.11, top=0.92)


def _pct_band(band) -> str:
    lo, hi = band
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "no band"
    return f"−{100 * (1 - lo):.1f}/+{100 * (hi - 1):.1f} %"


def robustness_curves(path: Path, analytic: dict, measured, variants: Mapping[str, tuple[float, float]],
                      title: str) -> None:
    """Residual vibration (%) vs the ratio of the true to the design frequency.

    ``analytic``: :func:`flexid.control.open_loop.analytic_curves`; ``measured``: ``(ratios, residual
    ratios)`` on the nominal FD beam; ``variants``: ``name → (first-mode ratio, residual ratio)`` of the FD
    variants' open-loop manoeuvre.
    """
    fig, ax = figure((8, 5))
    r = analytic["ratios"]
    for kind, v in analytic["kinds"].items():
        ax.plot(r, 100 * v["V"], lw=1.0, alpha=0.8, label=f"{kind.upper()} alone (mode 1): {_pct_band(v['band'])}")
    conf = analytic["configured"]
    ax.plot(r, 100 * conf["V"], color="k", lw=2.2, label=f"configured, worst mode (S1): {_pct_band(conf['band'])}")
    mr, mv = measured
    ax.plot(mr, 100 * np.asarray(mv), "ko--", ms=5, lw=0.8, label="measured, nominal FD beam (designed at f/ratio)")
    for name, (ratio, res) in variants.items():
        ax.plot([ratio], [100 * res], marker="s", ms=7, ls="none", label=f"measured, {name}")
    ax.axhline(100 * analytic["level"], color="0.4", ls=":", lw=1.0)
    ax.set_xlim(float(r[0]), float(r[-1]))
    ax.set_ylim(0, 100)
    _finish(fig, ax, path, "true / design frequency", "residual vibration, % of unshaped", title, "upper center")


def open_loop(path: Path, records: Mapping[str, tuple], entries: Mapping[str, dict], title: str) -> None:
    """Tip deflection (mm) of the open-loop manoeuvre, unshaped and shaped, one panel per FD beam: ``records``
    ``name → ((t, unshaped), (t, shaped))`` (s, m; e.g. their envelopes)."""
    names = list(records)
    fig, axes = figure((8, 1.8 + 1.6 * len(names)), len(names), 1, sharex=True)
    axes = np.atleast_1d(axes)
    for ax, name in zip(axes, names):
        (tu, un), (ts, sh) = records[name]
        e = entries[name]
        ax.plot(*envelope(tu, 1e3 * np.asarray(un)), color="0.55", lw=0.8,
                label=f"unshaped: residual {1e3 * e['unshaped']['residual_tip_deflection']:.3g} mm")
        ax.plot(*envelope(ts, 1e3 * np.asarray(sh)), color="C3", lw=1.0,
                label=f"shaped: {1e3 * e['shaped']['residual_tip_deflection']:.3g} mm ({100 * e['ratio']:.2g} %)")
        ax.axvline(e["shaped"]["start"], color="k", ls=":", lw=0.8)
        ax.set_ylabel("mm", fontsize=8)
        ax.set_title(name, fontsize=8, y=1.0)
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(title, fontsize=10)
    axes[-1].set_xlabel("time, s (dotted: end of the shaped manoeuvre, where the residual is measured from)")
    finish(fig, path, axes, left=0.09, right=0.97, bottom=0.08, top=0.92, hspace=0.45)


def closed_loop(path: Path, curves: Mapping[str, tuple], title: str, palette: style.Palette | None = None) -> None:
    """Tip deflection (mm) of each optimiser's loop on the FD beam: ``opt → ((t, unshaped), (t, shaped))`` (s, m)."""
    look = style.palette(palette)
    fig, ax = figure((8, 4.5))
    for opt, ((tu, un), (ts, sh)) in curves.items():
        c = look.color(opt)
        ax.plot(*envelope(tu, 1e3 * np.asarray(un)), color=c, lw=0.7, ls="--", alpha=0.7,
                label=f"{look.label(opt)} unshaped")
        ax.plot(*envelope(ts, 1e3 * np.asarray(sh)), color=c, lw=1.2, label=f"{look.label(opt)} shaped")
    _finish(fig, ax, path, "time, s", "tip deflection, mm", title, "upper right")
