"""PSO of Sec. 3.2: known minima of standard functions (several seeds), the inertia schedule,
velocity clamping, bounds and determinism."""

from __future__ import annotations

import numpy as np
import pytest

from flexid.optim.pso import inertia_schedule, minimize_pso
from tests.optim_functions import rastrigin, rosenbrock, sphere


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_pso_finds_known_minima_in_3d(seed):
    kw = dict(particles=40, iterations=300, c1=2.0, c2=2.0, inertia=(0.9, 0.4))
    r = minimize_pso(sphere, np.full(3, -5.0), np.full(3, 5.0), rng=np.random.default_rng(seed), **kw)
    assert np.abs(r.x - 0.3).max() < 1e-6  # measured ~1e-12: the swarm collapses on a convex bowl
    r = minimize_pso(rastrigin, np.full(3, -5.12), np.full(3, 5.12), rng=np.random.default_rng(seed), **kw)
    assert r.cost < 1e-6  # global basin (other local minima cost ≥ 0.99); measured 0
    r = minimize_pso(rosenbrock, np.full(3, -2.0), np.full(3, 2.0), rng=np.random.default_rng(seed), **kw)
    assert r.cost < 0.05 and np.abs(r.x - 1).max() < 0.3  # measured ≤ 0.018 over seeds 0-4 (valley floor)
    assert r.evaluations == 40 * 300


@pytest.mark.parametrize("f, lo, tol", [(sphere, 5.0, 1e-6), (rosenbrock, 2.0, 0.05)])
def test_tolerances_are_not_met_without_the_swarm_updates(f, lo, tol):
    # the same budget (12 000 evaluations) spent on one uniform swarm, with no velocity update, misses
    # the tolerances of the known-minima test: what meets them there is the update loop. And with
    # one iteration the result is exactly the best point evaluated.
    seen = []

    def rec(X):
        seen.append(X.copy())
        return f(X)

    lower, upper = np.full(3, -lo), np.full(3, lo)
    r = minimize_pso(rec, lower, upper, particles=12_000, iterations=1, rng=np.random.default_rng(1))
    (X,) = seen
    assert X.shape == (12_000, 3) and np.all(X >= lower) and np.all(X <= upper)
    costs = f(X)
    assert r.cost == costs.min() and np.array_equal(r.x, X[np.argmin(costs)])
    assert r.cost > tol


class _ScriptedRandom:
    """Stands in for a Generator: hands out the given U[0, 1) arrays in order, checking each shape."""

    def __init__(self, arrays):
        self.arrays = [np.asarray(x, dtype=float) for x in arrays]

    def random(self, shape):
        x = self.arrays.pop(0)
        assert x.shape == tuple(np.atleast_1d(shape)), (x.shape, shape)
        return x


def _literal_pso_updates(X, V, draws, lo, hi, vmax, c1, c2, weights, f):
    """Eqs. 24-25 of Sec. 3.2 one particle and one dimension at a time, with the clamp and the wall.

    v ← w v + c1 r1 (x_local − x) + c2 r2 (x_global − x); v clamped to ±vmax; x ← x + v; a
    component that leaves [lo, hi] is put on the wall and its velocity set to 0. Returns every
    swarm evaluated and what the step exercised.
    """
    P, D = X.shape
    X, V = [list(map(float, row)) for row in X], [list(map(float, row)) for row in V]
    seen, hits = [], {"clamped": 0, "wall": 0, "cognitive": 0, "inertia": 0}
    pbest, pcost, gbest, gcost = [None] * P, [np.inf] * P, None, np.inf
    for t in range(len(weights) + 1):
        seen.append(np.array(X))
        c = f(np.array(X))
        for i in range(P):
            if c[i] < pcost[i]:
                pcost[i], pbest[i] = c[i], list(X[i])
        i = int(np.argmin(pcost))
        if pcost[i] < gcost:
            gcost, gbest = pcost[i], list(pbest[i])
        if t == len(weights):
            break
        r1, r2 = draws[2 * t], draws[2 * t + 1]
        for i in range(P):
            for j in range(D):
                hits["cognitive"] += pbest[i][j] != X[i][j]
                hits["inertia"] += V[i][j] != 0
                v = weights[t] * V[i][j] + c1 * r1[i][j] * (pbest[i][j] - X[i][j]) + c2 * r2[i][j] * (gbest[j] - X[i][j])
                if abs(v) > vmax[j]:
                    v, hits["clamped"] = float(np.sign(v) * vmax[j]), hits["clamped"] + 1
                x = X[i][j] + v
                if x < lo[j] or x > hi[j]:
                    x, v, hits["wall"] = min(max(x, lo[j]), hi[j]), 0.0, hits["wall"] + 1
                X[i][j], V[i][j] = x, v
    return seen, hits, np.array(gbest), gcost


def test_one_pso_step_is_eqs_24_25_with_clamp_and_absorbing_wall():
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 4.0])
    c1, c2, clamp = 1.5, 2.5, 0.25
    vmax = clamp * (hi - lo)  # [0.5, 1.0]
    target = np.array([0.2, 1.0])

    def f(X):
        seen.append(X.copy())
        return ((X - target) ** 2).sum(axis=1)

    R_x = np.array([[0.5, 0.25], [0.9, 0.5], [0.1, 0.95]])  # x0 = lo + (hi − lo) R_x
    R_v = np.array([[0.5, 0.75], [0.25, 0.5], [0.9, 0.95]])  # v0 = vmax (2 R_v − 1)
    draws = [np.array([[0.3, 0.6], [0.2, 0.4], [0.7, 0.1]]), np.array([[0.5, 0.2], [0.8, 0.9], [0.4, 0.01]]),  # r1, r2
             np.array([[0.9, 0.35], [0.15, 0.8], [0.6, 0.45]]), np.array([[0.05, 0.7], [0.55, 0.25], [0.95, 0.05]])]
    rng = _ScriptedRandom([R_x, R_v, *draws])
    seen = []
    # three swarm evaluations: two velocity updates, with w = 0.9 and w = 0.4 (the linear schedule's ends)
    r = minimize_pso(f, lo, hi, particles=3, iterations=3, c1=c1, c2=c2, inertia=(0.9, 0.4), velocity_clamp=clamp, rng=rng)
    assert rng.arrays == []  # every scripted draw used, none more
    got = seen
    seen = []
    X0, V0 = lo + (hi - lo) * R_x, vmax * (2 * R_v - 1)
    expect, hits, gbest, gcost = _literal_pso_updates(X0, V0, draws, lo, hi, vmax, c1, c2, [0.9, 0.4], f)
    # the step exercised every term: inertia, the cognitive pull (a particle whose second position is
    # worse than its first), the clamp and the wall
    assert min(hits.values()) > 0, hits
    assert len(got) == 3
    # same operations on the same doubles (numpy elementwise vs Python floats): equal up to the order
    # of the three additions, 1e-15
    for g, e in zip(got, expect):
        np.testing.assert_allclose(g, e, rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.x, gbest, rtol=0, atol=1e-15)
    assert r.cost == pytest.approx(gcost, abs=1e-15)


def test_inertia_schedule_is_linear():
    w = inertia_schedule(0.9, 0.4, 99)
    assert w[0] == 0.9 and w[-1] == 0.4 and w.size == 99
    np.testing.assert_allclose(np.diff(w), -0.5 / 98, atol=1e-15)
    # one update uses the starting weight; none, nothing
    assert inertia_schedule(0.9, 0.4, 1).tolist() == [0.9] and inertia_schedule(0.9, 0.4, 0).size == 0


def test_arguments_are_checked_and_the_smallest_swarm_runs():
    lo, hi = np.zeros(2), np.ones(2)
    for kw in ({"particles": 0}, {"iterations": 0}):
        with pytest.raises(ValueError, match="need particles ≥ 1 and iterations ≥ 1"):
            minimize_pso(sphere, lo, hi, **{"particles": 3, "iterations": 2, **kw}, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="lower < upper"):
        minimize_pso(sphere, hi, lo, rng=np.random.default_rng(0))
    calls = []
    r = minimize_pso(sphere, lo, hi, particles=1, iterations=4, rng=np.random.default_rng(0), callback=calls.append)
    assert r.evaluations == 4 and calls == [0, 1, 2, 3]


def test_velocity_clamp_bounds_and_best_never_rises():
    lo, hi = np.array([-5.0, 0.0, -1.0]), np.array([5.0, 10.0, 1.0])
    seen = []

    def f(X):
        seen.append(X.copy())
        c = sphere(X)
        c[X[:, 1] > 8] = np.inf
        return c

    r = minimize_pso(f, lo, hi, particles=25, iterations=50, velocity_clamp=0.1, rng=np.random.default_rng(2))
    X = np.stack(seen)  # (iterations, particles, D)
    assert np.all(X >= lo) and np.all(X <= hi)
    step = np.abs(np.diff(X, axis=0))
    # the step is the clamped velocity (clipping at a wall only shortens it); 1e-12 for rounding of x + v
    assert np.all(step <= 0.1 * (hi - lo) + 1e-12)
    assert np.all(np.diff(r.best) <= 0)
    assert r.cost == r.best[-1] == f(r.x[None])[0]


@pytest.mark.cpu_variant
def test_same_seed_same_result_bit_for_bit():
    run = lambda s: minimize_pso(rosenbrock, np.full(3, -2.0), np.full(3, 2.0), particles=15, iterations=40, rng=np.random.default_rng(s))  # noqa: E731
    a, b, c = run(5), run(5), run(6)
    assert a.x.tobytes() == b.x.tobytes() and a.best.tobytes() == b.best.tobytes() and a.best_x.tobytes() == b.best_x.tobytes()
    assert a.x.tobytes() != c.x.tobytes()
