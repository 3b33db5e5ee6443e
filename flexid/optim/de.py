"""Differential evolution (Storn & Price), by :func:`scipy.optimize.differential_evolution`.

The third optimiser beside the paper's GA and PSO, on the same budget: a population of
``population`` points evaluated in one vectorised call per generation (``updating='deferred'``),
for ``generations`` generations, the random initial population included, so it spends
``population × generations`` evaluations like the others. No local polishing and no early stop
(``tol = atol = 0``), so the budget is exact; strategy ``best1bin`` with dithered mutation
``[0.5, 1)`` and recombination 0.7 (scipy's defaults).

scipy keeps a trial when its value is not above its target's, so on a ranked objective
(:func:`flexid.control.robust.rank_value`) the selection follows Deb's (2000) feasibility rules.
``configs/recommended.yaml`` sets recombination 0.9 (the high CR advised for non-separable
problems, Rönkkönen, Kukkonen & Price 2005): with 0.7 most trials change only some of the gains, i.e. move along the axes, and the
thin Ms ≤ 2 sheet of that problem is not aligned with them (``docs/tuning.md`` §11).
"""

from __future__ import annotations

from typing import Annotated, Callable, Literal

import numpy as np
from pydantic import Field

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

__all__ = ["DESettings", "de_arguments", "minimize_de", "run_de"]


class DESettings(PopulationSettings):
    """``tune.de``: scipy's differential evolution on the GA's budget."""

    population: Annotated[int, cap(10_000, EACH_ONE_COSTS)] = Field(50, ge=5, description="points per generation (scipy needs at least 5)")
    generations: Annotated[int, cap(100_000, EVERY_GENERATION)] = Field(100, ge=1, description="generations, the initial population included")
    mutation: tuple[float, float] = Field((0.5, 1.0), description="dithered differential weight F, drawn per generation from [lo, hi)")
    recombination: float = Field(0.7, ge=0, le=1, description="crossover probability CR")
    strategy: Literal["best1bin", "rand1bin", "currenttobest1bin", "best2bin", "rand2bin"] = Field(
        "best1bin", description="scipy's mutation strategy"
    )


def de_arguments(lower, upper, *, population: int, generations: int, rng: np.random.Generator,
                 mutation=(0.5, 1.0), recombination: float = 0.7, strategy: str = "best1bin") -> dict:
    """Keyword arguments of :func:`scipy.optimize.differential_evolution` for this budget.

    The initial population is uniform in the box, drawn from ``rng`` first; the same
    generator then drives scipy's search. A direct call of scipy with these arguments (and
    the objective transposed to scipy's ``(D, S)`` convention) is this optimiser.
    """
    lo, hi = box_bounds(lower, upper)
    init = lo + (hi - lo) * rng.random((population, lo.size))
    return dict(
        bounds=list(zip(lo.tolist(), hi.tolist())), strategy=strategy, maxiter=generations - 1,
        popsize=population, init=init, mutation=tuple(mutation), recombination=recombination, tol=0.0, atol=0.0,
        polish=False, updating="deferred", vectorized=True, rng=rng,
    )


def minimize_de(
    f: Objective, lower, upper, *, population: int = 50, generations: int = 100, mutation=(0.5, 1.0),
    recombination: float = 0.7, strategy: str = "best1bin", rng: np.random.Generator,
    callback: Callable[[int], None] | None = None,
) -> OptimResult:
    """Minimise ``f`` over the box ``[lower, upper]`` by differential evolution.

    Parameters
    ----------
    f : callable
        Vectorised objective: ``f(X)`` with X (P, D) returns P costs (``inf`` allowed).
    lower, upper : array_like, shape (D,)
        The box.
    population, generations : int
        Points per generation and generations (initial population included).
    mutation, recombination, strategy
        scipy's DE parameters.
    rng : numpy.random.Generator
        The only source of randomness.
    callback : callable, optional
        ``callback(generation_index)`` after each generation.

    Returns
    -------
    OptimResult
        ``best_x``/``best`` per generation; ``evaluations = population × generations``.
    """
    from scipy.optimize import differential_evolution

    if population < 5 or generations < 1:
        raise ValueError(f"need population ≥ 5 and generations ≥ 1, got {population}, {generations}")
    kwargs = de_arguments(lower, upper, population=population, generations=generations, rng=rng,
                          mutation=mutation, recombination=recombination, strategy=strategy)
    hist = History(unstable_from(f))
    state = {"x": None, "c": np.inf, "evals": 0}

    def objective(xt: np.ndarray) -> np.ndarray:
        X = np.ascontiguousarray(np.atleast_2d(xt.T))
        c = evaluate_batch(f, X)
        state["evals"] += c.size
        i = int(np.argmin(c))
        if state["x"] is None or c[i] < state["c"]:
            state["x"], state["c"] = X[i].copy(), float(c[i])
        hist.record(c, state["c"], state["x"])
        if callback is not None:
            callback(len(hist.best) - 1)  # the generation just recorded
        # scipy ranks by these energies; +inf is a valid (worst) energy for it
        return c

    res = differential_evolution(objective, **kwargs)
    # scipy's answer (its population best; on ties it may be another point of the same cost
    # than the first one found, so the result is scipy's, not the running record's)
    if np.isfinite(res.fun) and res.fun <= state["c"]:
        hist.best_x[-1] = np.asarray(res.x, dtype=float).copy()
        return hist.result(np.asarray(res.x, dtype=float), float(res.fun), state["evals"])
    return hist.result(state["x"], state["c"], state["evals"])


def run_de(f: Objective, lower, upper, s: DESettings, rng: np.random.Generator,
           callback: Callable[[int], None] | None = None) -> OptimResult:
    """:func:`minimize_de` with the settings of ``tune.de``."""
    return minimize_de(f, lower, upper, population=s.population, generations=s.generations, mutation=s.mutation,
                       recombination=s.recombination, strategy=s.strategy, rng=rng, callback=callback)
