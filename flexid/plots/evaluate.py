"""Figures of the evaluate stage: step responses GA vs PSO (paper Figs. 13 and 15), the
repeating-sequence disturbance (Fig. 14), the disturbed responses, and the FD-plant responses
with the elastic tip deflection.

Only draws: every array comes from the stage. Long signals are drawn through their min/max
envelope (:func:`flexid.plots.lines.envelope`); the stage sends them as that envelope already (an
envelope's envelope is itself), and a diverging loop's curves up to past their cut at :data:`CUT` ×
reference, so a figure's arguments pickle to well under 1 MB, not 16 MB. Optimisers differ in colour, width and
marker (:meth:`flexid.plots.style.Palette.style`), plants in line style, so coinciding GA
and PSO curves stay visible. Normalised axes carry a second axis in physical units when the
stage passes the scale.
"""

from __future__ import annotations

from pathlib import Path
from typing import Collection, Mapping

import numpy as np

from flexid.plots import style
from flexid.plots.lines import envelope, figure, finish, physical_axis

#: one line style per plant (the look per optimiser: flexid.plots.style)
STYLES = {"model": "-", "fd": "--"}
#: a diverging loop's curve ends where it first leaves ±CUT × the reference
CUT = 3.0

Curve = tuple[np.ndarray, np.ndarray]


def _cut_index(y: np.ndarray, limit: float | None) -> int | None:
    """Index of the first sample beyond ``±limit`` (or non-finite), None if there is none."""
    if limit is None:
        return None
    out = np.flatnonzero(~(np.abs(np.asarray(y, dtype=float)) <= limit))
    return int(out[0]) if out.size else None


def _lines(ax, curves: Mapping[tuple[str, str], Curve], palette: style.Palette | None, label_fmt: str = "{opt} on {plant}",
           limit: float | None = None, diverging: Collection = (), cut_times: Mapping | None = None) -> None:
    """Draw the curves; if every curve diverges, zoom the time axis onto the divergence.

    ``cut_times`` maps a curve to the time at which to end it (instead of its own excursion
    beyond ``limit``), so that two panels of one loop end at one instant.
    """
    look = style.palette(palette)
    ends = []
    for (opt, plant), (t, y) in curves.items():
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
        y = np.where(np.isfinite(y), y, np.nan)
        cut = False
        if cut_times is not None and (opt, plant) in cut_times:
            n = int(np.searchsorted(t, cut_times[(opt, plant)], side="right"))
            cut = True
        elif (opt, plant) in diverging:
            k = _cut_index(y, limit)
            n = len(t) if k is None else k + 1
            cut = k is not None
        else:
            n = len(t)
        n = max(1, min(n, len(t)))
        if cut:
            ends.append(float(t[n - 1]))
        label = label_fmt.format(opt=opt.upper(), plant=plant) + (" (diverges)" if cut else "")
        tt, yy = envelope(t[:n], y[:n])
        ax.plot(tt, yy, STYLES.get(plant, "-"), label=label, **look.style(opt, points=len(tt)))
    if ends and len(ends) == len(curves):
        ax.set_xlim(0, 1.05 * max(ends) if max(ends) > 0 else 1.0)


def _finish(fig, ax, path: Path, xlabel: str, ylabel: str, title: str, legend: bool = True, **margins) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, y=1.0)
    if legend:
        ax.legend(loc="best", fontsize=8)
    right = 0.89 if any(a.get_ylabel() for a in ax.child_axes) else 0.97
    finish(fig, path, ax, **({"left": 0.1, "right": right, "bottom": 0.12, "top": 0.92} | margins))


def step_responses(path: Path, curves: Mapping[tuple[str, str], Curve], reference: float, title: str,
                   diverging: Collection = (), y_scale: float | None = None, unit: str = "m",
                   output: str = "tip displacement", palette: style.Palette | None = None) -> None:
    """Closed-loop step responses, normalised output, per (optimiser, plant) (Figs. 13 and 15).

    Curves whose key is in ``diverging`` (unstable loops) are cut where they leave ±:data:`CUT` × reference.
    With ``y_scale`` a right-hand axis reads the output in ``unit`` (output × y_scale). ``output``: what the
    output is (a recording's output channel name).
    """
    fig, ax = figure((7.0, 4.0))
    t_end = max(float(t[-1]) for t, _ in curves.values())
    ax.plot([0, t_end], [reference, reference], ":", color="k", lw=1.0, label="reference")
    _lines(ax, curves, palette, limit=CUT * abs(reference), diverging=diverging)
    if y_scale is not None:
        physical_axis(ax, y_scale, f"{output} ({unit})" if unit else output)
    _finish(fig, ax, path, "time (s)", f"{output} (normalised)", title)


def disturbance(path: Path, t: np.ndarray, d: np.ndarray, title: str, u_scale: float | None = None,
                physical: str = "hub torque (N m)") -> None:
    """The repeating-sequence disturbance added to the control signal (Fig. 14); with ``u_scale``
    a right-hand axis reads it in physical units, labelled ``physical`` (the plant input and its unit)."""
    fig, ax = figure((7.0, 3.2))
    ax.plot(*envelope(t, d), color="tab:red", lw=1.2)
    if u_scale is not None:
        physical_axis(ax, u_scale, physical)
    _finish(fig, ax, path, "time (s)", "disturbance (normalised control)", title, legend=False, bottom=0.15, top=0.9)


def fd_responses(
    path: Path,
    tip: Mapping[tuple[str, str], Curve],
    deflection: Mapping[tuple[str, str], Curve],
    reference_m: float,
    title: str,
    diverging: Collection = (),
    palette: style.Palette | None = None,
) -> None:
    """FD-plant responses: tip displacement and elastic tip deflection, both in mm, one time axis.

    An unstable loop (key in ``diverging``) is cut in both panels at the same instant: the first
    time either its tip displacement or its deflection leaves ±:data:`CUT` × reference.
    """
    fig, (a1, a2) = figure((7.0, 5.6), 2, sharex=True)
    limit = 1e3 * CUT * abs(reference_m)  # in mm
    cuts = {}
    for key in diverging:
        if key in tip and key in deflection:
            times = []
            for t, y in (tip[key], deflection[key]):
                k = _cut_index(1e3 * np.asarray(y, dtype=float), limit)
                if k is not None:
                    times.append(float(np.asarray(t)[k]))
            if times:
                cuts[key] = min(times)
    t_end = max(float(t[-1]) for t, _ in tip.values())
    mm_tip = {key: (t, 1e3 * np.asarray(y, dtype=float)) for key, (t, y) in tip.items()}
    mm_defl = {key: (t, 1e3 * np.asarray(y, dtype=float)) for key, (t, y) in deflection.items()}
    a1.plot([0, t_end], [1e3 * reference_m] * 2, ":", color="k", lw=1.0, label="reference")
    _lines(a1, mm_tip, palette, "{opt} on the FD beam", cut_times=cuts)
    _lines(a2, mm_defl, palette, "{opt}", cut_times=cuts)
    if cuts and len(cuts) == len(tip):
        a1.set_xlim(0, 1.05 * max(cuts.values()) if max(cuts.values()) > 0 else 1.0)
    a1.set_ylabel("tip displacement (mm)")
    a1.set_title(title, y=1.0)
    a1.grid(True, alpha=0.3)
    a1.legend(loc="best", fontsize=8)
    _finish(fig, a2, path, "time (s)", "tip deflection (mm)", "elastic tip deflection w(L, t)", left=0.12,
            bottom=0.08, top=0.95, hspace=0.25)


def control_signals(path: Path, curves: Mapping[tuple[str, str], Curve], title: str, limit: float | None = None,
                    diverging: Collection = (), ylabel: str = "hub torque (N m)",
                    palette: style.Palette | None = None) -> None:
    """The plant input (hub torque, N m; a recording's input channel in its unit) commanded by each loop
    (unstable loops cut where they leave ``±limit``)."""
    fig, ax = figure((7.0, 3.6))
    _lines(ax, curves, palette, limit=limit, diverging=diverging)
    _finish(fig, ax, path, "time (s)", ylabel, title, left=0.12)  # room for a tick label such as "−0.10"


def variant_responses(path: Path, curves: Mapping[tuple, Curve], reference_m: float, title: str,
                      palette: style.Palette | None = None) -> None:
    """FD tip displacement (m) of each optimiser's loop on each beam variant ``(opt, ζ, payload)``."""
    look = style.palette(palette)
    fig, ax = figure((7.0, 4.2))
    t_end = max(float(t[-1]) for t, _ in curves.values())
    ax.plot([0, t_end], [reference_m, reference_m], ":", color="k", lw=1.0, label="reference")
    styles = {}
    for (opt, z, m), (t, y) in curves.items():
        ls = styles.setdefault((z, m), ["-", "--", "-.", ":"][len(styles) % 4])
        y = np.asarray(y, dtype=float)
        y = np.where(np.abs(y) <= CUT * abs(reference_m), y, np.nan)
        ax.plot(*envelope(np.asarray(t, dtype=float), y), ls, color=look.color(opt), lw=1.1,
                label=f"{look.label(opt)}, ζ={z:g}, {1e3 * m:g} g")
    _finish(fig, ax, path, "time (s)", "tip displacement (m)", title)
