"""Real-coded genetic algorithm of the paper's Sec. 3.1 (docs/contract.md §4), minimising over a box.

One generation: evaluate the population; keep the ``elite`` best unchanged; fill the rest
with children of parents drawn by the roulette wheel (eqs. 17–20), crossed by the arithmetic
crossover of eq. 21 with probability ``crossover_rate`` and mutated gene by gene with
probability ``mutation_rate`` by eqs. 22–23; clip to the bounds. The incumbent (best so far)
is kept apart, so the reported best cost never rises even with ``elite = 0``.

One option leaves the paper's operators for constrained searches (the default is the paper's):
``selection = "tournament"`` draws each parent by a binary tournament with the feasibility rules
of Deb (2000), "An efficient constraint handling method for genetic algorithms" (feasible beats
infeasible, the smaller violation wins between infeasible, the lower cost between feasible), in
place of the roulette; crossover and mutation are unchanged. ``docs/tuning.md`` gives the
measurements that motivate it.
"""

from __future__ import annotations

from typing import Annotated, Callable, Literal

import numpy as np
from pydantic import Field, model_validator

from flexid.optim.base import (
    History,
    Objective,
    OptimResult,
    PopulationSettings,
    box_bounds,
    evaluate_batch,
    unstable_from,
)
from flexid.schema import EACH_ONE_COSTS, EVERY_GENERATION, cap

__all__ = ["GASettings", "SELECTIONS", "roulette_probabilities", "roulette_select", "tournament_select", "crossover",
           "mutate", "minimize_ga", "run_ga"]

#: parent selection rules of ``tune.ga.selection`` (the first is the paper's)
SELECTIONS = ("roulette", "tournament")

def roulette_probabilities(costs: np.ndarray, cutoff: float = np.inf) -> np.ndarray:
    """Selection probabilities of eq. 17, ``P_i = (c_max − c_i) / Σ_j (c_max − c_j)``.

    ``c_max`` is the largest *finite* cost below ``cutoff`` (the objective's
    :func:`~flexid.optim.base.unstable_from`); infinite (or NaN) costs, and costs at or above
    ``cutoff`` while any cost is below it, get probability 0. When every counted cost is equal
    (the sum is 0) those are equally likely; when none is finite all are.
    """
    c = np.asarray(costs, dtype=float)
    fin = np.isfinite(c) & (c < cutoff)
    if not fin.any():
        fin = np.isfinite(c)
    if not fin.any():
        return np.full(c.size, 1.0 / c.size)
    cmax = c[fin].max()
    w = np.where(fin, cmax - np.where(fin, c, cmax), 0.0)
    s = w.sum()
    if not s > 0:
        return fin / fin.sum()
    return w / s


def roulette_select(p: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices drawn by eqs. 18–20: cumulative ``v_i = Σ_{j≤i} p_j``, ``i = min{j | r ≤ v_j}``.

    ``r`` is uniform on ``(0, v_n]`` (``1 − U[0, 1)`` scaled by the rounded total), so a
    zero-probability entry can never be picked.
    """
    v = np.cumsum(p)
    r = (1.0 - rng.random(count)) * v[-1]
    return np.minimum(np.searchsorted(v, r, side="left"), p.size - 1)


def tournament_select(costs: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices drawn by ``count`` binary tournaments with Deb's (2000) feasibility rules.

    Each tournament draws two indices ``i``, ``j`` uniformly with replacement (``rng.integers(0, n,
    (2, count))``: row 0 the ``i``, row 1 the ``j``) and keeps the one with the lower value, ``i`` on a
    tie. On a ranked objective whose values order candidates by the rules (feasible below infeasible,
    infeasible by violation, feasible by cost, as :func:`flexid.control.robust.rank_value` does) the
    lower value is the rules' winner; no fitness scaling is involved, only comparisons. NaN counts
    as ``+inf``.

    Parameters
    ----------
    costs : ndarray, shape (n,)
        Values of the population (lower is better).
    count : int
        Parents to draw.
    rng : numpy.random.Generator
        Source of the draws.

    Returns
    -------
    ndarray of int, shape (count,)
    """
    c = np.asarray(costs, dtype=float)
    c = np.where(np.isnan(c), np.inf, c)
    i, j = rng.integers(0, c.size, size=(2, count))
    return np.where(c[j] < c[i], j, i)


def crossover(x1: np.ndarray, x2: np.ndarray, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arithmetic crossover of eq. 21: ``y1 = α x1 + (1 − α) x2``, ``y2 = α x2 + (1 − α) x1`` (α per pair)."""
    alpha = np.asarray(alpha, dtype=float)[..., None]
    return alpha * x1 + (1.0 - alpha) * x2, alpha * x2 + (1.0 - alpha) * x1


def mutate(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
    """Mutation of eqs. 22–23: each gene with probability ``rate`` becomes ``x + 0.1 (varmax − varmin) β``, β ~ N(0, 1)."""
    gamma = 0.1 * (upper - lower)
    hit = rng.random(x.shape) < rate
    beta = rng.standard_normal(x.shape)
    return np.where(hit, x + gamma * beta, x)


def minimize_ga(
    f: Objective, lower, upper, *, population: int = 50, generations: int = 100, crossover_rate: float = 0.8,
    mutation_rate: float = 0.2, elite: int = 1, selection: str = "roulette", rng: np.random.Generator,
    callback: Callable[[int], None] | None = None,
) -> OptimResult:
    """Minimise ``f`` over the box ``[lower, upper]`` with the GA of Sec. 3.1.

    Parameters
    ----------
    f : callable
        Vectorised objective: ``f(X)`` with X (P, D) returns P costs (``inf`` allowed).
    lower, upper : array_like, shape (D,)
        Bounds (``varmin``, ``varmax`` of eq. 23).
    population : int
        Chromosomes per generation.
    generations : int
        Populations evaluated, the random initial one included (``evaluations = population × generations``).
    crossover_rate, mutation_rate : float
        Probability that a selected pair is crossed (eq. 21), that a gene is mutated (eq. 22).
    elite : int
        Best chromosomes copied unchanged into the next generation.
    selection : {"roulette", "tournament"}
        Parent selection: the roulette wheel of eqs. 17–20 (the paper's) or :func:`tournament_select`.
    rng : numpy.random.Generator
        The only source of randomness (same generator state → same result, bit for bit).
    callback : callable, optional
        ``callback(generation_index)`` after each generation (progress bars).

    Returns
    -------
    OptimResult
    """
    lo, hi = box_bounds(lower, upper)
    D = lo.size
    if population < 2 or generations < 1 or not 0 <= elite < population:
        raise ValueError(f"need population ≥ 2, generations ≥ 1, 0 ≤ elite < population; got {population}, {generations}, {elite}")
    if selection not in SELECTIONS:
        raise ValueError(f"need selection in {SELECTIONS}; got {selection!r}")
    X = lo + (hi - lo) * rng.random((population, D))
    cutoff = unstable_from(f)
    hist = History(cutoff)
    best_x, best_c = X[0].copy(), np.inf
    for g in range(generations):
        c = evaluate_batch(f, X)
        i = int(np.argmin(c))  # first of the minima: deterministic
        if c[i] < best_c:
            best_c, best_x = float(c[i]), X[i].copy()
        hist.record(c, best_c, best_x)
        if callback is not None:
            callback(g)
        if g == generations - 1:
            break
        order = np.argsort(c, kind="stable")
        elites = X[order[:elite]]
        n_child = population - elite
        n_pairs = (n_child + 1) // 2
        if selection == "roulette":
            picks = roulette_select(roulette_probabilities(c, cutoff), 2 * n_pairs, rng)
        else:
            picks = tournament_select(c, 2 * n_pairs, rng)
        parents = X[picks].reshape(n_pairs, 2, D)
        alpha = rng.random(n_pairs)
        cross = rng.random(n_pairs) < crossover_rate
        y1, y2 = crossover(parents[:, 0], parents[:, 1], alpha)
        y1 = np.where(cross[:, None], y1, parents[:, 0])
        y2 = np.where(cross[:, None], y2, parents[:, 1])
        children = np.stack([y1, y2], axis=1).reshape(2 * n_pairs, D)[:n_child]
        children = np.clip(mutate(children, lo, hi, mutation_rate, rng), lo, hi)
        X = np.concatenate([elites, children], axis=0)
    return hist.result(best_x, best_c, population * generations)


class GASettings(PopulationSettings):
    """``tune.ga``: the GA of Sec. 3.1."""

    population: Annotated[int, cap(10_000, EACH_ONE_COSTS)] = Field(50, ge=2, description="chromosomes per generation")
    generations: Annotated[int, cap(100_000, EVERY_GENERATION)] = Field(100, ge=1, description="number of generations")
    crossover_rate: float = Field(0.8, ge=0, le=1, description="probability a selected pair is crossed (eq. 21)")
    mutation_rate: float = Field(0.2, ge=0, le=1, description="probability a gene is mutated (eqs. 22-23)")
    elite: int = Field(1, ge=0, description="best chromosomes copied unchanged into the next generation")
    selection: Literal[SELECTIONS] = Field(
        "roulette", description="parent selection: roulette (eqs. 17-20) or tournament (binary, Deb's feasibility rules)")

    @model_validator(mode="after")
    def _elite(self) -> "GASettings":
        if self.elite >= self.population:
            raise ValueError(f"elite must be smaller than population ({self.population}), got {self.elite}")
        return self


def run_ga(f: Objective, lower, upper, s: GASettings, rng: np.random.Generator,
           callback: Callable[[int], None] | None = None) -> OptimResult:
    """:func:`minimize_ga` with the settings of ``tune.ga``."""
    return minimize_ga(f, lower, upper, population=s.population, generations=s.generations,
                       crossover_rate=s.crossover_rate, mutation_rate=s.mutation_rate, elite=s.elite,
                       selection=s.selection, rng=rng, callback=callback)
