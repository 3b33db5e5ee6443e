"""PSO and DE on constrained problems with known optima, through Deb's feasibility rule as one scalar.

The tune stage hands the optimisers one ranked value per candidate (``flexid.control.robust.rank_value``:
``J/(1 + J)`` if feasible, ``1 + V/(1 + V)`` if not, V the total violation), and PSO's bests and DE's
selection only compare values, so they select by Deb's (2000) rules. Here the same scalar is written out
literally (:func:`ranked`, nothing imported from flexid) on problems whose constrained optimum lies on
the constraint boundary and is known in closed form or from scipy's SLSQP:

* a disk: ``min (x1 − 2)² + (x2 − 1)²`` subject to ``x1² + x2² ≤ 1``; optimum ``(2, 1)/√5``,
  ``J* = (√5 − 1)²``;
* a rotated slab (the shape of the Ms ≤ 2 sheet of ``configs/recommended.yaml``, thin and not aligned
  with the axes): ``min |x − x0|²`` subject to ``0 ≤ a·x ≤ w`` in 4-D; optimum ``x0 − (a·x0 − w) a``;
* a convex quadratic with a nonlinear inequality in 3-D, against SLSQP.

The settings are ``configs/recommended.yaml``'s own ``tune.pso`` and ``tune.de`` (30 × 40, 1 200
evaluations each), so the tests follow the config; the paper's PSO coefficients and scipy's CR 0.7
(the settings before) miss the slab tolerances, so the tests can fail.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from flexid.optim.de import run_de
from flexid.optim.pso import run_pso
from flexid.settings import load_config

RECOMMENDED = Path(__file__).resolve().parents[1] / "configs" / "recommended.yaml"


@pytest.fixture(scope="module")
def settings():
    cfg, _ = load_config(RECOMMENDED)
    return cfg.tune.pso, cfg.tune.de


def ranked(cost: np.ndarray, violation: np.ndarray) -> np.ndarray:
    """Deb's rule as one scalar (costs ≥ 0): feasible ``J/(1 + J)`` in [0, 1), infeasible ``1 + V/(1 + V)``."""
    return np.where(violation <= 0, cost / (1.0 + cost), 1.0 + violation / (1.0 + violation))


def cost_of(value: float) -> float:
    assert value < 1.0, f"infeasible result (ranked value {value})"
    return value / (1.0 - value)


def disk(X):
    return ranked(((X - [2.0, 1.0]) ** 2).sum(axis=1), np.maximum(0.0, (X**2).sum(axis=1) - 1.0))


DISK_X = np.array([2.0, 1.0]) / np.sqrt(5.0)
DISK_J = (np.sqrt(5.0) - 1.0) ** 2

SLAB_A = np.array([1.0, 2.0, -1.0, 3.0]) / np.sqrt(15.0)
SLAB_X0 = np.full(4, 0.8)


def slab(width: float):
    def f(X):
        s = X @ SLAB_A
        return ranked(((X - SLAB_X0) ** 2).sum(axis=1), np.maximum(0.0, s - width) + np.maximum(0.0, -s))
    x = SLAB_X0 - (SLAB_X0 @ SLAB_A - width) * SLAB_A  # a·x0 = 1.24 > w: the upper face is active
    return f, x, float(((x - SLAB_X0) ** 2).sum())


def _quadratic(X):
    return (X[:, 0] - 1.0) ** 2 + (X[:, 1] - 2.0) ** 2 + (X[:, 2] - 0.5) ** 2 + X[:, 0] * X[:, 1]


def _bowl(X):
    return X[:, 0] ** 2 + 2.0 * X[:, 1] ** 2 + X[:, 2] - 1.5  # ≤ 0 feasible


def quadratic(X):
    return ranked(_quadratic(X) + 1.0, np.maximum(0.0, _bowl(X)))  # + 1: the cost stays ≥ 0 on the box


def _run(kind, f, lo, hi, s, seed):
    run = run_pso if kind == "pso" else run_de
    return run(f, np.asarray(lo, float), np.asarray(hi, float), s, np.random.default_rng(seed))


@pytest.mark.parametrize("kind", ["pso", "de"])
def test_recommended_settings_reach_the_disk_optimum_on_its_boundary(settings, kind):
    # measured over seeds 0-19: PSO |J - J*| ≤ 1.7e-3 (median 1.7e-4), x within 1.6e-2; DE ≤ 3e-5, 1.8e-3.
    # J* = 1.528, so 2.5e-3 is 0.16 % of it; the paper's PSO coefficients exceed 2e-3 on 7 of 20 seeds
    s = settings[0] if kind == "pso" else settings[1]
    for seed in range(10):
        r = _run(kind, disk, [-2.0, -2.0], [2.0, 2.0], s, seed)
        assert abs(cost_of(r.cost) - DISK_J) < 2.5e-3, seed
        assert np.abs(r.x - DISK_X).max() < 0.03, seed
        assert (r.x**2).sum() <= 1.0  # feasible: on or inside the circle
        assert r.evaluations == 1200


def test_recommended_de_follows_a_thin_rotated_slab_where_cr_07_does_not(settings):
    # the slab is 0.02 wide in a box 4 wide (0.5 %), its normal not along an axis. CR 0.9 measured within
    # 0.5 % of J* on 20/20 seeds, CR 0.7 within 1 % on 5/20 (up to 7 % above): the binomial crossover's
    # axis-aligned trials leave the slab
    f, x_star, j_star = slab(0.02)
    de = settings[1]
    assert de.recombination == 0.9
    lo, hi = np.full(4, -2.0), np.full(4, 2.0)
    new = [cost_of(_run("de", f, lo, hi, de, seed).cost) / j_star - 1.0 for seed in range(20)]
    old_settings = de.model_copy(update={"recombination": 0.7})
    old = [cost_of(_run("de", f, lo, hi, old_settings, seed).cost) / j_star - 1.0 for seed in range(20)]
    assert max(new) < 0.01, new
    assert sum(e < 0.01 for e in old) <= 10, old
    assert min(new + old) > -1e-12  # nothing below the closed-form optimum (every result is feasible)


def test_recommended_pso_follows_a_rotated_slab_better_than_the_papers_coefficients(settings):
    # slab 0.1 wide (2.5 % of the box). Measured over seeds 0-19: Clerc-Kennedy coefficients with the
    # inertia 0.7298 -> 0.4 within 1.9 % of J* on all, within 1 % on 19; the paper's c1 = c2 = 2,
    # 0.9 -> 0.4 within 1 % on 11 (up to 7.7 % above)
    f, x_star, j_star = slab(0.1)
    pso = settings[0]
    assert (pso.c1, pso.c2, tuple(pso.inertia)) == (1.49618, 1.49618, (0.7298, 0.4))
    lo, hi = np.full(4, -2.0), np.full(4, 2.0)
    new = [cost_of(_run("pso", f, lo, hi, pso, seed).cost) / j_star - 1.0 for seed in range(20)]
    paper = pso.model_copy(update={"c1": 2.0, "c2": 2.0, "inertia": (0.9, 0.4)})
    old = [cost_of(_run("pso", f, lo, hi, paper, seed).cost) / j_star - 1.0 for seed in range(20)]
    assert max(new) < 0.025 and sum(e < 0.01 for e in new) >= 18, new
    assert sum(e < 0.01 for e in old) <= 14, old
    assert min(new + old) > -1e-12


@pytest.mark.parametrize("kind", ["pso", "de"])
def test_recommended_settings_reach_the_slsqp_optimum_of_a_nonlinear_constraint(settings, kind):
    cons = {"type": "ineq", "fun": lambda x: -_bowl(x[None, :])[0]}
    ref = min((minimize(lambda x: _quadratic(x[None, :])[0], x0, method="SLSQP", constraints=[cons],
                        bounds=[(-2, 2)] * 3, options={"ftol": 1e-14, "maxiter": 500})
               for x0 in ([0.0, 0.0, 0.0], [1.0, 0.5, -1.0], [-1.0, -0.5, 1.0])), key=lambda r: r.fun)
    assert ref.success and abs(_bowl(ref.x[None, :])[0]) < 1e-9  # the optimum is on the boundary
    s = settings[0] if kind == "pso" else settings[1]
    for seed in range(5):
        r = _run(kind, quadratic, [-2.0] * 3, [2.0] * 3, s, seed)
        j = cost_of(r.cost) - 1.0
        # measured ≤ 8.4e-3 (PSO) and ≤ 5.2e-4 (DE) above SLSQP's 2.2986 over seeds 0-19, i.e. 0.37 % and
        # 0.02 %; 1.5e-2 (0.65 %) leaves margin. Never below it (beyond SLSQP's own tolerance): every
        # returned point is feasible
        assert ref.fun - 1e-9 <= j < ref.fun + 1.5e-2, (seed, j, ref.fun)
        assert _bowl(r.x[None, :])[0] <= 0.0


def _deb_better(p, q) -> bool:
    """Deb's rules on ``(violation, cost)`` pairs, literally: feasible beats infeasible, the smaller
    violation between infeasible ones, the lower cost between feasible ones."""
    (vp, cp), (vq, cq) = p, q
    if vp <= 0 and vq <= 0:
        return cp < cq
    if vp <= 0 or vq <= 0:
        return vp <= 0
    return vp < vq


@pytest.mark.parametrize("kind", ["pso", "de"])
def test_the_result_is_the_winner_of_debs_rules_over_every_candidate_evaluated(settings, kind):
    # hand-made constraint: feasible only in a thin ring, the cost lowest outside it, so the unconstrained
    # minimum (cost 0 at x = 0) is infeasible and a cost-only comparison would return it
    seen = []

    def f(X):
        r2 = (X**2).sum(axis=1)
        cost = r2
        violation = np.maximum(0.0, 0.81 - r2) + np.maximum(0.0, r2 - 1.0)
        seen.extend(zip(violation.tolist(), cost.tolist(), map(tuple, X)))
        return ranked(cost, violation)

    s = settings[0] if kind == "pso" else settings[1]
    r = _run(kind, f, [-2.0, -2.0], [2.0, 2.0], s, 3)
    best = seen[0]
    for cand in seen[1:]:
        if _deb_better(cand[:2], best[:2]):
            best = cand
    assert best[0] <= 0  # some candidate was feasible
    np.testing.assert_array_equal(r.x, np.array(best[2]))
    assert r.cost == ranked(np.array([best[1]]), np.array([best[0]]))[0]
    assert any(v > 0 and c < best[1] for v, c, _ in seen)  # a cheaper infeasible candidate was beaten


@pytest.mark.parametrize("kind", ["pso", "de"])
def test_same_seed_same_constrained_result_bit_for_bit(settings, kind):
    s = settings[0] if kind == "pso" else settings[1]
    f, _, _ = slab(0.1)
    a = _run(kind, f, [-2.0] * 4, [2.0] * 4, s, 11)
    b = _run(kind, f, [-2.0] * 4, [2.0] * 4, s, 11)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.cost == b.cost
    for field in ("best", "best_x", "generation_best", "mean", "worst", "unstable"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
