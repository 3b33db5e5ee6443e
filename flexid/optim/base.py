"""What every optimiser shares: the objective type, the result object, the per-generation
history, the box check, the batch evaluation and the base of the population-search settings. Public, so that each optimiser module (and an
optimiser registered from outside the package) uses the same ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

from flexid.schema import Section

__all__ = ["BOUND_TOLERANCE", "Objective", "OptimResult", "History", "PopulationSettings", "at_bound", "box_bounds",
           "evaluate_batch", "unstable_from"]

Objective = Callable[[np.ndarray], np.ndarray]


def unstable_from(f: Objective) -> float:
    """The value from which ``f``'s costs mean an unstable candidate: ``f.unstable_from`` if the
    objective has it (a ranked cost that grades unstable candidates by finite values, such as
    :class:`flexid.control.robust.RobustCost`), else ``inf`` (unstable costs ``+inf``)."""
    return float(getattr(f, "unstable_from", np.inf))


@dataclass
class OptimResult:
    """Outcome of an optimiser's run (GA, PSO, DE or one registered from outside).

    Attributes
    ----------
    x : ndarray, shape (D,)
        Best point found.
    cost : float
        Its cost (``inf`` if nothing finite was found).
    evaluations : int
        Objective evaluations (points), initial population included.
    best : ndarray, shape (G,)
        Best cost so far after each generation/iteration (non-increasing).
    best_x : ndarray, shape (G, D)
        The best-so-far point after each generation.
    generation_best, mean, worst : ndarray, shape (G,)
        Best, mean and worst cost of each generation's population (mean and worst over the
        stable candidates' costs; ``inf`` when there is none).
    unstable : ndarray, shape (G,)
        How many points of each generation were unstable (an infinite cost, or one at or above
        the objective's :func:`unstable_from`).
    """

    x: np.ndarray
    cost: float
    evaluations: int
    best: np.ndarray
    best_x: np.ndarray
    generation_best: np.ndarray
    mean: np.ndarray
    worst: np.ndarray
    unstable: np.ndarray


class History:
    """Per-generation record of a population-based search, turned into an :class:`OptimResult`.

    ``unstable_from``: costs at or above it (and non-finite ones) count as unstable.
    """

    def __init__(self, unstable_from: float = np.inf):
        self.best, self.best_x, self.gbest, self.mean, self.worst, self.unstable = [], [], [], [], [], []
        self.unstable_from = float(unstable_from)

    def record(self, costs: np.ndarray, best_cost: float, best_x: np.ndarray) -> None:
        fin = costs[np.isfinite(costs) & (costs < self.unstable_from)]
        self.best.append(best_cost)
        self.best_x.append(best_x.copy())
        self.gbest.append(float(costs.min()))
        self.mean.append(float(fin.mean()) if fin.size else np.inf)
        self.worst.append(float(fin.max()) if fin.size else np.inf)
        self.unstable.append(int(costs.size - fin.size))

    def result(self, x: np.ndarray, cost: float, evaluations: int) -> OptimResult:
        return OptimResult(
            x=x.copy(), cost=float(cost), evaluations=int(evaluations),
            best=np.array(self.best), best_x=np.array(self.best_x), generation_best=np.array(self.gbest),
            mean=np.array(self.mean), worst=np.array(self.worst), unstable=np.array(self.unstable),
        )


#: a parameter is on a bound of its search box within this fraction of the box's width
BOUND_TOLERANCE = 1e-4


def at_bound(value: float, lower: float, upper: float, tolerance: float = BOUND_TOLERANCE) -> str | None:
    """``"lower"`` or ``"upper"`` when ``value`` lies within ``tolerance·(upper − lower)`` of that bound, else None.

    The one "on the bound" rule: tune's ``at_bounds`` (result.json) and report.md use it.
    """
    tol = tolerance * (float(upper) - float(lower))
    if value <= lower + tol:
        return "lower"
    if value >= upper - tol:
        return "upper"
    return None


def box_bounds(lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """The box as two float vectors; ``ValueError`` unless ``lower < upper`` elementwise."""
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    if lo.shape != hi.shape or lo.ndim != 1 or not np.all(lo < hi):
        raise ValueError(f"bounds must be two equal-length vectors with lower < upper, got {lo} and {hi}")
    return lo, hi


def evaluate_batch(f: Objective, X: np.ndarray) -> np.ndarray:
    """``f(X)`` as P floats, NaN replaced by ``+inf`` (NaN is never a valid cost)."""
    c = np.asarray(f(X), dtype=float).reshape(X.shape[0])
    return np.where(np.isnan(c), np.inf, c)


class PopulationSettings(Section):
    """Settings of a search that evaluates ``size`` points per step for ``steps`` steps.

    Subclasses name their two fields in :attr:`SIZE` and :attr:`STEPS` (``population`` and
    ``generations``; ``particles`` and ``iterations``).
    """

    SIZE: ClassVar[str] = "population"
    STEPS: ClassVar[str] = "generations"

    @property
    def generation_count(self) -> int:
        """Steps of the search (for progress bars)."""
        return getattr(self, self.STEPS)

    @property
    def evaluation_count(self) -> int:
        """Cost evaluations of a run, size × steps (capped by tune)."""
        return getattr(self, self.SIZE) * getattr(self, self.STEPS)
