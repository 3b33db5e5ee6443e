"""Tuning costs: the ``COSTS`` registry (eq. 25's MSE and the standard ISE, IAE, ITAE).

Each cost is defined once, on an error record ``e_k = r − y_k``, ``k = 0 … K−1``, ``t_k = k Ts``:

====  ==============================  =====================
mse   ``(1/K) Σ e_k²``  (eq. 25)      exact sums: Σe²
ise   ``Ts Σ e_k²``                   Σe²
iae   ``Ts Σ |e_k|``                  Σ|e|
itae  ``Ts Σ t_k |e_k|``              Σ k|e|
====  ==============================  =====================

:func:`loop_cost` (any simulated record, the evaluate stage) and :class:`~flexid.control.step_cost.StepCost`
(the optimisers' exact evaluator, from the error sums of a unit step) both read this table.

Adding a cost: one :func:`register_cost` call with its ``of_error`` formula; give a
``from_sums`` form when the cost is a combination of the three sums, so that the exact
evaluator can use it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from flexid.registry import Registry

__all__ = ["COSTS", "Cost", "ErrorSums", "loop_cost", "register_cost"]


class ErrorSums(NamedTuple):
    """Sums over ``k < K`` of a unit-step error record: ``Σ e_k²``, ``Σ |e_k|``, ``Σ k |e_k|`` (arrays, one per candidate)."""

    square: np.ndarray
    absolute: np.ndarray | None
    time_absolute: np.ndarray | None


@dataclass(frozen=True)
class Cost:
    """One registered cost.

    Attributes
    ----------
    of_error : callable
        ``of_error(e, Ts)`` → cost of each record along the last axis of ``e``; ``Ts`` in s.
    from_sums : callable or None
        ``from_sums(sums: ErrorSums, K, Ts, R)`` → the same cost of a step of height ``R``
        from its unit-step sums (the error scales with ``R``).
    squared_only : bool
        ``from_sums`` uses ``sums.square`` alone (the evaluator's O(log K) doubling applies).
    description : str
        The formula, for docs and messages.
    """

    of_error: Callable[[np.ndarray, float], np.ndarray]
    from_sums: Callable[[ErrorSums, int, float, float], np.ndarray] | None = None
    squared_only: bool = False
    description: str = ""


COSTS: Registry[Cost] = Registry("cost")


def register_cost(name: str, cost: Cost, *, replace: bool = False) -> Cost:
    """Register ``cost`` under ``name`` (the value of ``tune.cost``)."""
    return COSTS.register(name, cost, replace=replace)


register_cost("mse", Cost(
    of_error=lambda e, Ts: np.mean(e * e, axis=-1),
    from_sums=lambda s, K, Ts, R: R * R * s.square / K,
    squared_only=True, description="(1/K) Σ e_k² (eq. 25)"))
register_cost("ise", Cost(
    of_error=lambda e, Ts: Ts * np.sum(e * e, axis=-1),
    from_sums=lambda s, K, Ts, R: R * R * s.square * Ts,
    squared_only=True, description="Ts Σ e_k²"))
register_cost("iae", Cost(
    of_error=lambda e, Ts: Ts * np.sum(np.abs(e), axis=-1),
    from_sums=lambda s, K, Ts, R: Ts * abs(R) * s.absolute,
    description="Ts Σ |e_k|"))
register_cost("itae", Cost(
    of_error=lambda e, Ts: Ts * np.sum(np.arange(e.shape[-1]) * Ts * np.abs(e), axis=-1),
    from_sums=lambda s, K, Ts, R: Ts * abs(R) * (Ts * s.time_absolute),
    description="Ts Σ t_k |e_k|"))


def loop_cost(e: np.ndarray, sample_time: float, kind: str = "mse") -> float:
    """Cost ``kind`` of an error record ``e_k``, ``k = 0 … K−1`` (see the table above).

    Parameters
    ----------
    e : array_like, shape (K,)
        Error record, output units.
    sample_time : float
        Ts, s.
    kind : str
        A name in :data:`COSTS`.

    Returns
    -------
    float
        The cost; ``+inf`` for a non-finite record or result.
    """
    e = np.asarray(e, dtype=float)
    if not np.isfinite(e).all():
        return float("inf")
    v = float(COSTS[kind].of_error(e, sample_time))
    return v if np.isfinite(v) else float("inf")
