"""GA and PSO tune the PID of eq. 24 to a known MSE optimum (found independently by scipy)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import differential_evolution, minimize
from scipy.signal import cont2discrete

from flexid.control.step_cost import StepCost
from flexid.optim.ga import minimize_ga
from flexid.optim.pso import minimize_pso


@pytest.fixture(scope="module")
def problem():
    # third-order plant 4/((s² + 0.8 s + 4)(0.5 s + 1)), ZOH at 10 ms, 10 s horizon: ~20 % of the box is unstable
    Ts = 0.01
    num, den, _ = cont2discrete(([4.0], np.polymul([1.0, 0.8, 4.0], [0.5, 1.0])), Ts, "zoh")
    a, b = den[1:] / den[0], np.ravel(num)[1:] / den[0]
    cost = StepCost(a, b, 20.0, Ts, 1000)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([2.0, 4.0, 2.0])
    de = differential_evolution(
        lambda X: cost(X.T), list(zip(lo, hi)), vectorized=True, updating="deferred",
        seed=0, popsize=40, tol=1e-14, atol=0, maxiter=3000, polish=True,
    )
    # confirm with an independent local refinement from the DE point (Nelder–Mead, no gradients)
    nm = minimize(lambda x: cost(np.clip(x, lo, hi)[None])[0], de.x, method="Nelder-Mead",
                  options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 4000})
    best = min(de.fun, nm.fun)
    assert abs(de.fun - nm.fun) <= 1e-9 * best  # the two agree: the reference minimum is trustworthy
    return cost, lo, hi, best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ga_reaches_the_known_optimum_within_0p1_percent(problem, seed):
    cost, lo, hi, best = problem
    r = minimize_ga(cost, lo, hi, population=50, generations=100, rng=np.random.default_rng(seed))
    # the bar: within 0.1 % of the optimal cost (measured 1e-8 … 5e-6 relative over seeds 0-4)
    assert best * (1 - 1e-12) <= r.cost <= best * 1.001


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pso_reaches_the_known_optimum_within_0p1_percent(problem, seed):
    cost, lo, hi, best = problem
    r = minimize_pso(cost, lo, hi, particles=50, iterations=100, rng=np.random.default_rng(seed))
    # within 0.1 %; measured ~1e-14 relative, the swarm converges onto the optimum
    assert best * (1 - 1e-12) <= r.cost <= best * 1.001


def test_the_optimisers_of_one_tune_share_one_accuracy_check(monkeypatch):
    """On the paper path GA and PSO tune one plant with one cost: the long-double check runs once,
    its verdict is reported for both, and each optimiser still counts only its own evaluations."""
    from flexid.control.tuning import TuningPlant, tune_controller
    from flexid.settings.tune import TuneConfig

    calls = []
    real = StepCost.simulated

    def counting(self, gains, dtype=np.float64, block=None):
        calls.append(np.dtype(dtype))
        return real(self, gains, dtype, block)

    monkeypatch.setattr(StepCost, "simulated", counting)
    a, b = [-1.6, 0.64], [0.02, 0.015]  # poles at z = 0.8 (double), well damped
    plant = TuningPlant(a, b, nk=1, order=2, sample_time=0.01)
    cfg = TuneConfig(filter_coefficient=20.0, horizon=2.0, cost="mse", plants=["model"], optimizers=["ga", "pso"],
                     bounds={"kp": [0, 2], "ki": [0, 2], "kd": [0, 0.1]}, on_bound="warn",
                     ga={"population": 12, "generations": 5}, pso={"particles": 10, "iterations": 4})
    assert cfg.paper_path
    out = tune_controller(plant, cfg, 1)
    assert calls == [np.dtype(np.longdouble)]  # one check, before either optimiser
    ga, pso = out.result["ga"], out.result["pso"]
    assert ga["cost_method"] == pso["cost_method"] == "doubling"
    assert ga["cost_check_error"] == pso["cost_check_error"] <= StepCost.CHECK_TOLERANCE
    assert (ga["evaluations"], pso["evaluations"]) == (12 * 5, 10 * 4)
    # docs/tuning.md §6: an optimiser's result does not depend on which others ran before it
    alone = tune_controller(plant, cfg.model_copy(update={"optimizers": ["pso"]}), 1).result["pso"]
    assert {k: alone[k] for k in ("kp", "ki", "kd", "cost", "cost_check_error", "evaluations")} == \
        {k: pso[k] for k in ("kp", "ki", "kd", "cost", "cost_check_error", "evaluations")}
