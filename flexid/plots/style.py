"""One look per optimiser across every figure, by its position in the optimiser registry.

Colour, line style and label by registry position; :meth:`Palette.style` adds width, marker
and drawing order so that curves of two optimisers that coincide stay visible: the first (GA)
wide and pale with open circles underneath, the others narrow on top with their own markers,
spread along the curve and shifted per optimiser so the markers do not sit on each other.

A stage passes its :class:`Palette` (:meth:`Palette.of_registry`) with a figure's data: the plot
processes then never import the registry (:mod:`flexid.optim` imports pydantic, ~40 ms of their
start), and an optimiser the caller registered gets its own look there too.
"""

from __future__ import annotations

from typing import NamedTuple

#: colours by registry position (GA, PSO, DE, then any registered later)
_COLORS = ("tab:purple", "tab:green", "tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
#: per registry position: line width, opacity, marker (the first optimiser is drawn wide underneath)
_WIDTHS = (2.6, 1.1, 1.1, 1.1)
_ALPHAS = (0.55, 1.0, 1.0, 1.0)
_MARKERS = ("o", "x", "^", "s", "v", "D", "+")
#: markers per curve
MARKERS_PER_CURVE = 12


class Palette(NamedTuple):
    """The optimisers in registry order and their display names (``{"ga": "GA", ...}``)."""

    names: tuple[str, ...]
    labels: dict[str, str]

    @classmethod
    def of_registry(cls) -> "Palette":
        """The palette of :data:`flexid.optim.OPTIMIZERS` as registered in this process."""
        from flexid.optim import OPTIMIZERS

        return cls(OPTIMIZERS.names(), {n: o.label for n, o in OPTIMIZERS.items()})

    def _position(self, name: str) -> int:
        return self.names.index(name) if name in self.names else len(self.names)

    def color(self, name: str) -> str:
        """Matplotlib colour of optimiser ``name``."""
        return _COLORS[self._position(name) % len(_COLORS)]

    def label(self, name: str) -> str:
        """Display name of optimiser ``name`` ("GA"; an unknown name as it is)."""
        return self.labels.get(name, name)

    def style(self, name: str, points: int | None = None) -> dict:
        """``Axes.plot`` keyword arguments for optimiser ``name`` (colour, width, marker, z-order).

        With ``points`` (the curve's length) ``markevery`` spreads :data:`MARKERS_PER_CURVE`
        markers over the curve, offset by a fraction of the spacing per optimiser.
        """
        i = self._position(name)
        style = {"color": self.color(name), "lw": _WIDTHS[min(i, len(_WIDTHS) - 1)],
                 "alpha": _ALPHAS[min(i, len(_ALPHAS) - 1)], "marker": _MARKERS[i % len(_MARKERS)], "ms": 4.5,
                 "zorder": 2 if i == 0 else 3}
        if style["marker"] not in ("x", "+"):
            style["mfc"] = "none"
        if points is not None:
            every = max(1, points // MARKERS_PER_CURVE)
            style["markevery"] = (min(points - 1, (every * (i % 4)) // 4), every)
        return style


def palette(given: Palette | None) -> Palette:
    """``given``, or the registry's palette when a figure is drawn without one (in the calling process)."""
    return given if given is not None else Palette.of_registry()
