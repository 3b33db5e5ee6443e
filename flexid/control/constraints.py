"""The ``tune.constraints`` a tuned loop may be held to: each one's sense and unit, in one place.

Read by the tuning (:mod:`flexid.control.robust`, :mod:`flexid.control.tuning`), ``report.md`` and
the API's :attr:`flexid.api.Controller.violated`. This module imports nothing, so ``flexid runs``
and ``flexid show`` read it without numpy or scipy.
"""

from __future__ import annotations

#: constraint name → (sense, unit); "max": value ≤ limit, "min": value ≥ limit
CONSTRAINTS = {
    "overshoot_percent": ("max", "%"),
    "settling_time": ("max", "s"),
    "peak_torque": ("max", "N m"),
    "sensitivity_peak": ("max", "1"),
    "gain_margin_db": ("min", "dB"),
    "phase_margin_deg": ("min", "deg"),
}


def is_lower_limit(name: str) -> bool:
    """Whether constraint ``name`` is a lower limit (value ≥ limit); a name not in :data:`CONSTRAINTS`, from a
    newer artifact, is read as an upper limit."""
    return CONSTRAINTS.get(name, ("max",))[0] == "min"


def holds(name: str, value: float, limit: float) -> bool:
    """Whether ``value`` meets the limit of constraint ``name`` (:func:`is_lower_limit`; nan never does)."""
    return value >= limit if is_lower_limit(name) else value <= limit
