"""Values as people read them: numbers in tables and terminal lines (one spelling of missing, nan and ±inf),
config values in sweep point ids."""

from __future__ import annotations

import math
from typing import Any

#: what a missing value (JSON null without a status, an absent key) is shown as
MISSING = "–"


def number(v: Any, spec: str = ".4g", scale: float = 1.0) -> str:
    """``scale·v`` formatted with ``spec``; ``–`` for None, ``nan``, ``inf`` and ``-inf`` for the non-finite.

    ``scale`` converts units for display (1e3: m shown in mm).
    """
    if v is None:
        return MISSING
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return format(x * scale, spec)


def mm(v: Any) -> str:
    """A length ``v`` in m shown in mm, 4 significant digits (:func:`number`: ``–`` for None)."""
    return number(v, ".4g", scale=1e3)


def table_number(v: Any, digits: int = 4) -> str:
    """:func:`number` with ``digits`` significant digits, in e-notation below 1e-3 and from 1e5 on."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return number(v)
    if math.isfinite(x) and x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e5):
        return f"{x:.{digits - 1}e}"
    return number(x, f".{digits}g")


def moves_text(moves: int | None) -> str:
    """adapt's time to adapt as the terminal, report.md and ``flexid show`` say it (None: no move was back in band)."""
    return "none within the run's moves" if moves is None else f"{moves} move(s)"


def format_value(value: Any) -> str:
    """A config value as a sweep point id shows it: ``0.02``, ``true``, lists joined by ``+``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "+".join(format_value(v) for v in value)
    if isinstance(value, dict):
        return "+".join(f"{k}-{format_value(v)}" for k, v in value.items())
    return str(value)
