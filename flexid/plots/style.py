"""One look per optimiser across every figure, derived from the optimiser registry, and the
scaffolding every figure module shares (:func:`figure`, :func:`finish`).

Colour, line style and label by registry position; :func:`optimizer_style` adds width, marker
and drawing order so that curves of two optimisers that coincide stay visible: the first (GA)
wide and pale with open circles underneath, the others narrow on top with their own markers,
spread along the curve and shifted per optimiser so the markers do not sit on each other.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from flexid.optim import OPTIMIZERS
from flexid.plots.lines import save_figure

#: the figure size most figures use, inches (640 × 360 pixels at 100 dpi)
FIGSIZE = (6.4, 3.6)


def figure(figsize: tuple[float, float] = FIGSIZE, nrows: int = 1, ncols: int = 1, **kw):
    """A bare :class:`~matplotlib.figure.Figure` at 100 dpi and its axes (``kw``: :meth:`Figure.subplots`'s).

    No pyplot: its import and figure manager cost ~0.1 s per process, and a bare figure needs no closing.
    """
    fig = Figure(figsize=figsize, dpi=100)
    return fig, fig.subplots(nrows, ncols, **kw)


def finish(fig, path, axes, **margins) -> None:
    """Grid every axes of ``axes``, set the figure's fixed ``margins`` and save it to ``path``.

    Fixed margins instead of ``tight_layout``: its layout pass costs as much as drawing. Titles are
    set at an explicit ``y = 1.0`` (matplotlib's default height), which turns off the automatic
    title placement, whose tight-bbox pass over the tick labels costs ~15-50 ms per axes and moves
    nothing here (no ticks or offset text above these axes).
    """
    for ax in np.atleast_1d(axes):
        ax.grid(True, alpha=0.3)
    fig.subplots_adjust(**margins)
    save_figure(fig, path)

#: colours by registry position (GA, PSO, DE, then any registered later)
_COLORS = ("tab:purple", "tab:green", "tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def optimizer_color(name: str) -> str:
    """Matplotlib colour of optimiser ``name``."""
    names = OPTIMIZERS.names()
    i = names.index(name) if name in names else len(names)
    return _COLORS[i % len(_COLORS)]


def optimizer_label(name: str) -> str:
    """Display name of optimiser ``name`` ("GA")."""
    return OPTIMIZERS[name].label if name in OPTIMIZERS else name


#: per registry position: line width, opacity, marker (the first optimiser is drawn wide underneath)
_WIDTHS = (2.6, 1.1, 1.1, 1.1)
_ALPHAS = (0.55, 1.0, 1.0, 1.0)
_MARKERS = ("o", "x", "^", "s", "v", "D", "+")
#: markers per curve
MARKERS_PER_CURVE = 12


def optimizer_style(name: str, points: int | None = None) -> dict:
    """``Axes.plot`` keyword arguments for optimiser ``name`` (colour, width, marker, z-order).

    With ``points`` (the curve's length) ``markevery`` spreads :data:`MARKERS_PER_CURVE`
    markers over the curve, offset by a fraction of the spacing per optimiser.
    """
    names = OPTIMIZERS.names()
    i = names.index(name) if name in names else len(names)
    style = {"color": optimizer_color(name), "lw": _WIDTHS[min(i, len(_WIDTHS) - 1)],
             "alpha": _ALPHAS[min(i, len(_ALPHAS) - 1)], "marker": _MARKERS[i % len(_MARKERS)], "ms": 4.5,
             "zorder": 2 if i == 0 else 3}
    if style["marker"] not in ("x", "+"):
        style["mfc"] = "none"
    if points is not None:
        every = max(1, points // MARKERS_PER_CURVE)
        style["markevery"] = (min(points - 1, (every * (i % 4)) // 4), every)
    return style
