"""One look per optimiser across every figure, derived from the optimiser registry."""

from __future__ import annotations

from flexid.optim import OPTIMIZERS

#: colours and line styles by registry position (GA, PSO, DE, then any registered later)
_COLORS = ("tab:purple", "tab:green", "tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
_LINES = ("-", "--", "-.", ":")


def optimizer_color(name: str) -> str:
    """Matplotlib colour of optimiser ``name``."""
    names = OPTIMIZERS.names()
    i = names.index(name) if name in names else len(names)
    return _COLORS[i % len(_COLORS)]


def optimizer_line(name: str) -> str:
    """Line style of optimiser ``name`` (distinct, so equal curves stay visible)."""
    names = OPTIMIZERS.names()
    i = names.index(name) if name in names else len(names)
    return _LINES[i % len(_LINES)]


def optimizer_label(name: str) -> str:
    """Display name of optimiser ``name`` ("GA")."""
    return OPTIMIZERS[name].label if name in OPTIMIZERS else name
