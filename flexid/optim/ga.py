"""Real-coded genetic algorithm of the paper's Sec. 3.1 (docs/contract.md §4), minimising over a box.

One generation: evaluate the population; keep the ``elite`` best unchanged; fill the rest
with children of parents drawn by the roulette wheel (eqs. 17–20), crossed by the arithmetic
crossover of eq. 21 with probability ``crossover_rate`` and mutated gene by gene with
probability ``mutation_rate`` by eqs. 22–23; clip to the bounds. The incumbent (best so far)
is kept apart, so the reported best cost never rises even with ``elite = 0``.

Four options leave the paper's operators for constrained searches (each default is the paper's):

* ``selection = "tournament"`` draws each parent by a binary tournament with the feasibility rules
  of Deb (2000), "An efficient constraint handling method for genetic algorithms" (feasible beats
  infeasible, the smaller violation wins between infeasible, the lower cost between feasible), in
  place of the roulette.
* ``crossover = "sbx"``: the simulated binary crossover of Deb & Agrawal (1995), "Simulated binary
  crossover for continuous search space" (:func:`sbx_crossover`, index ``crossover_eta``), in place of
  eq. 21: the children's spread is proportional to the parents' distance, so the search step
  shrinks with the population and can also leave the segment between the parents.
* ``mutation = "polynomial"``: the bounded polynomial mutation of Deb & Goyal (1996) as used in
  NSGA-II (:func:`polynomial_mutation`, index ``mutation_eta``), in place of eqs. 22–23.
* ``survival = "plus"``: (μ + λ) survival, as in NSGA-II: the children compete with the population
  they were bred from and the best ``population`` of both survive (``elite`` is then not used).

Together with the tournament these are the real-coded GA of Deb (2000) with NSGA-II's elitism.
``docs/tuning.md`` gives the measurements that motivate them.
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

__all__ = ["GASettings", "SELECTIONS", "CROSSOVERS", "MUTATIONS", "SURVIVALS", "roulette_probabilities",
           "roulette_select", "tournament_select", "crossover", "sbx_spread", "sbx_crossover", "mutate",
           "polynomial_mutation", "minimize_ga", "run_ga"]

#: parent selection rules of ``tune.ga.selection`` (the first is the paper's)
SELECTIONS = ("roulette", "tournament")
#: crossovers of ``tune.ga.crossover``: eq. 21 (the paper's) or the simulated binary crossover
CROSSOVERS = ("arithmetic", "sbx")
#: mutations of ``tune.ga.mutation``: eqs. 22–23 (the paper's) or the bounded polynomial mutation
MUTATIONS = ("gaussian", "polynomial")
#: survival schemes of ``tune.ga.survival``: children replace the population but ``elite`` (the paper's), or (μ + λ)
SURVIVALS = ("generational", "plus")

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


def sbx_spread(u: np.ndarray, eta: float) -> np.ndarray:
    """The spread factor β of the simulated binary crossover from uniform draws ``u`` in [0, 1).

    ``β = (2u)^(1/(η+1))`` for ``u ≤ 1/2``, ``(2(1 − u))^(−1/(η+1))`` above: the inverse of the CDF
    ``F(β) = β^(η+1)/2`` (β ≤ 1), ``1 − β^(−(η+1))/2`` (β > 1), i.e. of the density
    ``(η+1)/2 · β^η`` below 1 and ``(η+1)/2 · β^(−(η+2))`` above (Deb & Agrawal 1995, eqs. 4–5).
    """
    u = np.asarray(u, dtype=float)
    e = 1.0 / (eta + 1.0)
    return np.where(u <= 0.5, (2.0 * u) ** e, (2.0 * (1.0 - u)) ** -e)


def sbx_crossover(x1: np.ndarray, x2: np.ndarray, u: np.ndarray, eta: float) -> tuple[np.ndarray, np.ndarray]:
    """Simulated binary crossover, gene by gene: ``y1,2 = ((1 ∓ β) x1 + (1 ± β) x2)/2`` … with β = :func:`sbx_spread`.

    Precisely ``y1 = ((1 + β) x1 + (1 − β) x2)/2``, ``y2 = ((1 − β) x1 + (1 + β) x2)/2``: the children's
    mean is the parents' and their distance is β times the parents' (``|y2 − y1| = β |x2 − x1|``), so the
    step scales with the population's spread. Large ``eta`` keeps the children near the parents.

    Parameters
    ----------
    x1, x2 : ndarray, shape (pairs, D)
        The parents.
    u : ndarray, shape (pairs, D)
        Uniform draws in [0, 1), one per gene.
    eta : float
        Distribution index η_c > 0.
    """
    beta = sbx_spread(u, eta)
    m, d = 0.5 * (x1 + x2), 0.5 * (x2 - x1)
    return m - beta * d, m + beta * d


def polynomial_mutation(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, rate: float, eta: float,
                        rng: np.random.Generator) -> np.ndarray:
    """Bounded polynomial mutation (Deb & Goyal 1996; the form of NSGA-II's code): each gene with probability ``rate``.

    With ``Δ = upper − lower``, ``δ1 = (x − lower)/Δ``, ``δ2 = (upper − x)/Δ`` and ``u ~ U[0, 1)`` the
    gene moves by ``δ Δ`` with ``δ = (2u + (1 − 2u)(1 − δ1)^(η+1))^(1/(η+1)) − 1`` for ``u < 1/2`` and
    ``δ = 1 − (2(1 − u) + 2(u − 1/2)(1 − δ2)^(η+1))^(1/(η+1))`` otherwise. That is the density
    ``∝ (1 − |δ|)^η`` cut to the box, each side of ``x`` with probability 1/2: for ``−δ1 ≤ δ ≤ 0``
    ``P(D ≤ δ) = ((1 + δ)^(η+1) − (1 − δ1)^(η+1)) / (2(1 − (1 − δ1)^(η+1)))``. A mutated gene stays in
    the box. ``x`` must be inside it. Draws: ``rng.random(x.shape)`` for the hits, then one for ``u``.
    """
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    hit = rng.random(x.shape) < rate
    u = rng.random(x.shape)
    span = hi - lo
    d1 = np.clip((x - lo) / span, 0.0, 1.0)
    d2 = np.clip((hi - x) / span, 0.0, 1.0)
    e = 1.0 / (eta + 1.0)
    left = (2.0 * u + (1.0 - 2.0 * u) * (1.0 - d1) ** (eta + 1.0)) ** e - 1.0
    right = 1.0 - (2.0 * (1.0 - u) + 2.0 * (u - 0.5) * (1.0 - d2) ** (eta + 1.0)) ** e
    delta = np.where(u < 0.5, left, right)
    return np.where(hit, x + delta * span, x)


def mutate(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
    """Mutation of eqs. 22–23: each gene with probability ``rate`` becomes ``x + 0.1 (varmax − varmin) β``, β ~ N(0, 1)."""
    gamma = 0.1 * (upper - lower)
    hit = rng.random(x.shape) < rate
    beta = rng.standard_normal(x.shape)
    return np.where(hit, x + gamma * beta, x)


def minimize_ga(
    f: Objective, lower, upper, *, population: int = 50, generations: int = 100, crossover_rate: float = 0.8,
    mutation_rate: float = 0.2, elite: int = 1, selection: str = "roulette", crossover_kind: str = "arithmetic",
    crossover_eta: float = 15.0, mutation_kind: str = "gaussian", mutation_eta: float = 20.0,
    survival: str = "generational", rng: np.random.Generator, callback: Callable[[int], None] | None = None,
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
    crossover_kind : {"arithmetic", "sbx"}
        Eq. 21 (the paper's, one α per pair) or :func:`sbx_crossover` (one draw per gene).
    crossover_eta : float
        SBX distribution index η_c (``sbx`` only).
    mutation_kind : {"gaussian", "polynomial"}
        Eqs. 22–23 (the paper's) or :func:`polynomial_mutation`.
    mutation_eta : float
        Polynomial mutation index η_m (``polynomial`` only).
    survival : {"generational", "plus"}
        Children replace all but the ``elite`` best (the paper's), or (μ + λ): the best ``population``
        of the population and its children survive, and only the children are evaluated.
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
    for name, value, allowed in (("selection", selection, SELECTIONS), ("crossover", crossover_kind, CROSSOVERS),
                                 ("mutation", mutation_kind, MUTATIONS), ("survival", survival, SURVIVALS)):
        if value not in allowed:
            raise ValueError(f"need {name} in {allowed}; got {value!r}")
    if not (crossover_eta > 0 and mutation_eta > 0):
        raise ValueError(f"need crossover_eta > 0 and mutation_eta > 0; got {crossover_eta}, {mutation_eta}")
    plus = survival == "plus"
    X = lo + (hi - lo) * rng.random((population, D))
    cutoff = unstable_from(f)
    hist = History(cutoff)
    best_x, best_c = X[0].copy(), np.inf
    c = evaluate_batch(f, X)
    for g in range(generations):
        i = int(np.argmin(c))  # first of the minima: deterministic
        if c[i] < best_c:
            best_c, best_x = float(c[i]), X[i].copy()
        hist.record(c, best_c, best_x)
        if callback is not None:
            callback(g)
        if g == generations - 1:
            break
        if plus:
            elites, n_child = X[:0], population
        else:
            order = np.argsort(c, kind="stable")
            elites, n_child = X[order[:elite]], population - elite
        n_pairs = (n_child + 1) // 2
        if selection == "roulette":
            picks = roulette_select(roulette_probabilities(c, cutoff), 2 * n_pairs, rng)
        else:
            picks = tournament_select(c, 2 * n_pairs, rng)
        parents = X[picks].reshape(n_pairs, 2, D)
        if crossover_kind == "arithmetic":
            alpha = rng.random(n_pairs)
            cross = rng.random(n_pairs) < crossover_rate
            y1, y2 = crossover(parents[:, 0], parents[:, 1], alpha)
        else:
            cross = rng.random(n_pairs) < crossover_rate
            u = rng.random((n_pairs, D))
            y1, y2 = sbx_crossover(parents[:, 0], parents[:, 1], u, crossover_eta)
        y1 = np.where(cross[:, None], y1, parents[:, 0])
        y2 = np.where(cross[:, None], y2, parents[:, 1])
        children = np.stack([y1, y2], axis=1).reshape(2 * n_pairs, D)[:n_child]
        if mutation_kind == "gaussian":
            children = np.clip(mutate(children, lo, hi, mutation_rate, rng), lo, hi)
        else:
            # SBX children may leave the box; the polynomial mutation needs them inside
            children = np.clip(polynomial_mutation(np.clip(children, lo, hi), lo, hi, mutation_rate, mutation_eta, rng),
                               lo, hi)
        X_new = np.concatenate([elites, children], axis=0)
        c_new = evaluate_batch(f, X_new)  # the elites are re-evaluated (generational)
        if plus:
            # (μ + λ): the best `population` of the parents' population and its children, stable order
            X_all, c_all = np.concatenate([X, X_new]), np.concatenate([c, c_new])
            keep = np.argsort(c_all, kind="stable")[:population]
            X, c = X_all[keep], c_all[keep]
        else:
            X, c = X_new, c_new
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
    crossover: Literal[CROSSOVERS] = Field(
        "arithmetic", description="crossover: arithmetic (eq. 21) or sbx (simulated binary crossover, Deb & Agrawal 1995)")
    crossover_eta: float = Field(15.0, gt=0, description="distribution index of the sbx crossover (larger: children nearer the parents)")
    mutation: Literal[MUTATIONS] = Field(
        "gaussian", description="mutation: gaussian (eqs. 22-23, step 0.1 of the box) or polynomial (bounded, Deb & Goyal 1996)")
    mutation_eta: float = Field(20.0, gt=0, description="distribution index of the polynomial mutation (larger: smaller steps)")
    survival: Literal[SURVIVALS] = Field(
        "generational", description="generational (children replace all but the elite) or plus (the best of parents and children survive)")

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
                       selection=s.selection, crossover_kind=s.crossover, crossover_eta=s.crossover_eta,
                       mutation_kind=s.mutation, mutation_eta=s.mutation_eta, survival=s.survival, rng=rng,
                       callback=callback)
