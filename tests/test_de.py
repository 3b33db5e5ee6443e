"""DE (scipy.optimize.differential_evolution) behind the optimiser registry.

Reference: a direct call of scipy's differential_evolution with the same seed and the same
arguments finds the same optimum, bit for bit, on the GA/PSO test functions and on the
paper config's tuning cost; the budget is ``population × generations`` evaluations.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import differential_evolution

from flexid.optim.de import de_arguments, minimize_de
from tests.optim_functions import rastrigin, rosenbrock, sphere


def direct(f, lo, hi, population, generations, seed):
    kwargs = de_arguments(lo, hi, population=population, generations=generations, rng=np.random.default_rng(seed))
    res = differential_evolution(lambda xt: f(np.atleast_2d(xt.T)), **kwargs)
    return res.x, res.fun, res.nfev


@pytest.mark.parametrize("f, lo, hi", [
    (sphere, [-1.0] * 3, [1.0] * 3),
    (rosenbrock, [-2.0] * 3, [2.0] * 3),
    (rastrigin, [-5.12] * 3, [5.12] * 3),
])
@pytest.mark.cpu_variant
def test_de_equals_direct_scipy_call(f, lo, hi):
    res = minimize_de(f, lo, hi, population=30, generations=150, rng=np.random.default_rng(7))
    x, fun, nfev = direct(f, lo, hi, 30, 150, 7)
    np.testing.assert_array_equal(res.x, x)
    assert res.cost == fun
    # scipy's nfev counts vectorised calls (one per generation, each the whole population); it stops
    # before the budget only when every point has the same cost (rastrigin's 30 + … − 30 rounds to
    # one value near its minimum)
    assert nfev <= 150 and res.evaluations == 30 * nfev == 30 * res.best.size
    assert np.all(np.diff(res.best) <= 0)


@pytest.mark.parametrize("f, lo, hi, xstar", [
    (sphere, [-1.0] * 3, [1.0] * 3, [0.3] * 3),
    (rosenbrock, [-2.0] * 3, [2.0] * 3, [1.0] * 3),
])
def test_de_finds_known_minima(f, lo, hi, xstar):
    # 4 500 evaluations bring DE within 1e-3 of these minima on every seed tried; 2e-3 leaves margin
    for seed in (1, 2, 3):
        res = minimize_de(f, lo, hi, population=30, generations=150, rng=np.random.default_rng(seed))
        np.testing.assert_allclose(res.x, xstar, atol=2e-3)


def test_de_on_rastrigin_reaches_the_global_basin():
    # the local minima nearest the global one cost ≈ 0.995; below 0.5 means the global basin
    costs = [minimize_de(rastrigin, [-5.12] * 3, [5.12] * 3, population=40, generations=200,
                         rng=np.random.default_rng(s)).cost for s in (1, 2, 3, 4)]
    assert sum(c < 0.5 for c in costs) >= 3, costs


def test_de_on_the_paper_cost_equals_direct_call():
    # the paper config's cost on a known order-2 ARX plant (Ts = 1 ms, a sampled 2nd-order lag):
    # same gains as scipy called directly
    from flexid.control.step_cost import StepCost

    Ts = 1e-3
    a, b = np.array([-1.98, 0.9802]), np.array([1e-4, 0.9e-4])
    lo, hi = [0.0, 0.0, 0.0], [10.0, 10.0, 1.0]
    mine = minimize_de(StepCost(a, b, 100.0, Ts, 2000, 1.0, "mse"), lo, hi, population=20, generations=15,
                       rng=np.random.default_rng(1))
    x, fun, nfev = direct(StepCost(a, b, 100.0, Ts, 2000, 1.0, "mse"), lo, hi, 20, 15, 1)
    np.testing.assert_array_equal(mine.x, x)
    assert mine.cost == fun and np.isfinite(fun)


def test_de_rejects_a_population_below_five():
    with pytest.raises(ValueError, match="population ≥ 5"):
        minimize_de(sphere, [0.0], [1.0], population=4, generations=3, rng=np.random.default_rng(0))
