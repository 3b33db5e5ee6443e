"""Particle swarm optimisation of the paper's Sec. 3.2 (docs/contract.md §4), minimising over a box.

Velocity and position updates (the paper's eqs. 25 and 24 of Sec. 3.2.1)::

    v ← w v + c1 r1 (x_local − x) + c2 r2 (x_global − x)        r1, r2 ~ U(0, 1) per particle and dimension
    x ← x + v

``w`` falls linearly from ``inertia[0]`` at the first update to ``inertia[1]`` at the last;
each velocity component is clamped to ``±velocity_clamp·(upper − lower)``; a position that
leaves the box is put back on the wall and that velocity component set to zero (an
absorbing wall), so every evaluated point lies inside the bounds.

A personal or global best is replaced only by a strictly lower value, so on a ranked objective
(:func:`flexid.control.robust.rank_value`: feasible below infeasible, infeasible by violation,
feasible by cost) the bests follow Deb's (2000) feasibility rules. The defaults are the paper's
(``c1 = c2 = 2``, ``w`` 0.9 → 0.4); those lie outside the swarm's order-2 stability region
``c1 + c2 < 24 (1 − w²)/(7 − 5w)`` (Poli 2009) while ``w > 0.49``. Clerc & Kennedy's (2002)
``c1 = c2 = 1.49618`` with ``w`` from 0.7298 down to 0.4 stay inside it at every update, which
``configs/recommended.yaml`` uses (``docs/tuning.md`` §11 gives the measurements).
"""

from __future__ import annotations

from typing import Annotated, Callable, ClassVar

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

__all__ = ["PSOSettings", "inertia_schedule", "minimize_pso", "run_pso"]


def inertia_schedule(w_start: float, w_end: float, updates: int) -> np.ndarray:
    """Inertia weight of each of ``updates`` velocity updates, linear from ``w_start`` to ``w_end`` (one: ``w_start``)."""
    return np.linspace(float(w_start), float(w_end), max(updates, 0))


def minimize_pso(
    f: Objective, lower, upper, *, particles: int = 50, iterations: int = 100, c1: float = 2.0, c2: float = 2.0,
    inertia: tuple[float, float] = (0.9, 0.4), velocity_clamp: float = 0.2, rng: np.random.Generator,
    callback: Callable[[int], None] | None = None,
) -> OptimResult:
    """Minimise ``f`` over the box ``[lower, upper]`` with the PSO of Sec. 3.2.

    Parameters
    ----------
    f : callable
        Vectorised objective: ``f(X)`` with X (P, D) returns P costs (``inf`` allowed).
    lower, upper : array_like, shape (D,)
        Bounds.
    particles : int
        Swarm size.
    iterations : int
        Swarm evaluations, the random initial swarm included (``evaluations = particles × iterations``).
    c1, c2 : float
        Cognitive and social coefficients (the paper: ``c1 + c2 = 4``).
    inertia : (float, float)
        Inertia weight at the first and at the last update.
    velocity_clamp : float
        Largest velocity component as a fraction of the bound's width.
    rng : numpy.random.Generator
        The only source of randomness.
    callback : callable, optional
        ``callback(iteration_index)`` after each iteration.

    Returns
    -------
    OptimResult
    """
    lo, hi = box_bounds(lower, upper)
    D = lo.size
    if particles < 1 or iterations < 1:
        raise ValueError(f"need particles ≥ 1 and iterations ≥ 1, got {particles}, {iterations}")
    vmax = velocity_clamp * (hi - lo)
    X = lo + (hi - lo) * rng.random((particles, D))
    V = vmax * (2.0 * rng.random((particles, D)) - 1.0)
    weights = inertia_schedule(inertia[0], inertia[1], iterations - 1)
    hist = History(unstable_from(f))
    pbest_x, pbest_c = X.copy(), np.full(particles, np.inf)
    gbest_x, gbest_c = X[0].copy(), np.inf
    for t in range(iterations):
        c = evaluate_batch(f, X)
        better = c < pbest_c
        pbest_c = np.where(better, c, pbest_c)
        pbest_x = np.where(better[:, None], X, pbest_x)
        i = int(np.argmin(pbest_c))
        if pbest_c[i] < gbest_c:
            gbest_c, gbest_x = float(pbest_c[i]), pbest_x[i].copy()
        hist.record(c, gbest_c, gbest_x)
        if callback is not None:
            callback(t)
        if t == iterations - 1:
            break
        r1 = rng.random((particles, D))
        r2 = rng.random((particles, D))
        V = weights[t] * V + c1 * r1 * (pbest_x - X) + c2 * r2 * (gbest_x - X)
        V = np.clip(V, -vmax, vmax)
        X = X + V
        out = (X < lo) | (X > hi)
        X = np.clip(X, lo, hi)
        V = np.where(out, 0.0, V)
    return hist.result(gbest_x, gbest_c, particles * iterations)


class PSOSettings(PopulationSettings):
    """``tune.pso``: the PSO of Sec. 3.2."""

    SIZE: ClassVar[str] = "particles"
    STEPS: ClassVar[str] = "iterations"

    particles: Annotated[int, cap(10_000, EACH_ONE_COSTS)] = Field(50, ge=2, description="swarm size")
    iterations: Annotated[int, cap(100_000, EVERY_GENERATION)] = Field(100, ge=1, description="number of iterations")
    c1: float = Field(2.0, ge=0, description="cognitive coefficient (pull to the particle's best), 1")
    c2: float = Field(2.0, ge=0, description="social coefficient (pull to the swarm's best), 1")
    inertia: tuple[float, float] = Field((0.9, 0.4), description="inertia weight w, linearly from the first to the second value")
    velocity_clamp: float = Field(
        0.2, gt=0, le=1, description="largest velocity per iteration as a fraction of each bound's width"
    )


def run_pso(f: Objective, lower, upper, s: PSOSettings, rng: np.random.Generator,
            callback: Callable[[int], None] | None = None) -> OptimResult:
    """:func:`minimize_pso` with the settings of ``tune.pso``."""
    return minimize_pso(f, lower, upper, particles=s.particles, iterations=s.iterations, c1=s.c1, c2=s.c2,
                        inertia=tuple(s.inertia), velocity_clamp=s.velocity_clamp, rng=rng, callback=callback)
