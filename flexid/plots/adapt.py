"""Figures of the adapt stage: the tracked first mode against the true FD one, the residual vibration per
move (fixed vs adaptive), and moves before and after the payload change overlaid.

Only draws: every array comes from the stage.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexid.plots.lines import figure, finish

#: the fixed margins of the one-panel figures
MARGINS = {"left": 0.13, "right": 0.97, "bottom": 0.14, "top": 0.9}


def tracked_mode(path: Path, tracked, true_hz: dict, change_t: float, update_times) -> None:
    """``tracked``: ``(t, frequency_hz, accepted)`` per mode check; the true FD first mode before/after the change."""
    fig, ax = figure()
    if tracked:
        t, f, acc = (np.array(v) for v in zip(*tracked))
        acc = acc.astype(bool)
        ax.plot(t[~acc], f[~acc], ".", color="0.6", ms=2, label="tracked (not accepted)")
        ax.plot(t[acc], f[acc], ".", color="C0", ms=2, label="tracked (accepted)")
        end = float(t.max())
    else:
        end = change_t * 2
    ax.plot([0, change_t, change_t, end], [true_hz["before"], true_hz["before"], true_hz["after"], true_hz["after"]],
            color="k", lw=1.2, label="true FD first mode")
    for i, tu in enumerate(update_times):
        ax.axvline(tu, color="C3", lw=0.6, alpha=0.6, label="controller update" if i == 0 else None)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("first mode (Hz)")
    ax.set_title("Tracked first mode vs the true FD beam", y=1.0)
    ax.legend(fontsize=7, loc="best")
    finish(fig, path, ax, **MARGINS)


def residual_per_manoeuvre(path: Path, fixed, adaptive, first_after: int) -> None:
    """Residual vibration (RMS tip deflection, m) of each move, both loops; the change before move ``first_after``."""
    fig, ax = figure()
    k = np.arange(1, len(fixed) + 1)
    ax.bar(k - 0.2, np.asarray(fixed) * 1e3, width=0.4, label="fixed", color="0.55")
    ax.bar(k + 0.2, np.asarray(adaptive) * 1e3, width=0.4, label="adaptive", color="C0")
    ax.axvline(first_after + 0.5, color="k", lw=0.8, ls="--", label="payload picked up")
    ax.set_xlabel("move")
    ax.set_ylabel("residual tip deflection, RMS (mm)")
    ax.set_title("Residual vibration per move: fixed vs adaptive", y=1.0)
    ax.legend(fontsize=7)
    finish(fig, path, ax, **MARGINS)


def manoeuvres_overlaid(path: Path, curves: dict, first_after: int) -> None:
    """``curves[name] = [(move index, t, tip deflection m), …]``; one panel per loop."""
    fig, axes = figure((6.4, 5.0), len(curves), 1, sharex=True)
    axes = np.atleast_1d(axes)
    for ax, (name, items) in zip(axes, curves.items()):
        for idx, t, w in items:
            when = "before" if idx < first_after else "after"
            ax.plot(t[: w.size], w * 1e3, lw=0.8, ls="-" if when == "after" else "--",
                    label=f"move {idx + 1} ({when} the pickup)")
        ax.set_ylabel("tip deflection (mm)")
        ax.set_title(name, y=1.0, fontsize=9)
        ax.legend(fontsize=6, loc="upper right")
    axes[-1].set_xlabel("time in the move (s)")
    finish(fig, path, axes, left=0.13, right=0.97, bottom=0.1, top=0.93, hspace=0.3)
