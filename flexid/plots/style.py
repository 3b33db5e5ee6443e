"""One look per optimiser across every figure, derived from the optimiser registry (which imports
pydantic: the figure modules that draw no optimiser take their scaffolding from :mod:`flexid.plots.lines`).

Colour, line style and label by registry position; :func:`optimizer_style` adds width, marker
and drawing order so that curves of two optimisers that coincide stay visible: the first (GA)
wide and pale with open circles underneath, the others narrow on top with their own markers,
spread along the curve and shifted per optimiser so the markers do not sit on each other.
"""

from __future__ import annotations

from flexid.optim import OPTIMIZERS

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
