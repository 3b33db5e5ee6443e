"""PSO of Sec. 3.2: known minima of standard functions (several seeds), the inertia schedule,
velocity clamping, bounds and determinism."""

from __future__ import annotations

import numpy as np
import pytest

from flexid.optim.pso import inertia_schedule, minimize_pso
from tests.optim_functions import random_search, rastrigin, rosenbrock, sphere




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


def test_tolerances_are_not_met_by_random_search_of_the_same_budget():
    assert random_search(sphere, np.full(3, -5.0), np.full(3, 5.0), 12_000, 1) > 1e-6
    assert random_search(rosenbrock, np.full(3, -2.0), np.full(3, 2.0), 12_000, 1) > 0.05


def test_inertia_schedule_is_linear():
    w = inertia_schedule(0.9, 0.4, 99)
    assert w[0] == 0.9 and w[-1] == 0.4 and w.size == 99
    np.testing.assert_allclose(np.diff(w), -0.5 / 98, atol=1e-15)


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


def test_same_seed_same_result_bit_for_bit():
    run = lambda s: minimize_pso(rosenbrock, np.full(3, -2.0), np.full(3, 2.0), particles=15, iterations=40, rng=np.random.default_rng(s))  # noqa: E731
    a, b, c = run(5), run(5), run(6)
    assert a.x.tobytes() == b.x.tobytes() and a.best.tobytes() == b.best.tobytes() and a.best_x.tobytes() == b.best_x.tobytes()
    assert a.x.tobytes() != c.x.tobytes()
