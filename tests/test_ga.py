"""GA of Sec. 3.1: the operators against the paper's equations on hand examples, and the whole
algorithm on standard functions with known minima (several seeds)."""

from __future__ import annotations

import numpy as np
import pytest

from flexid.optim.ga import (
    crossover,
    minimize_ga,
    mutate,
    polynomial_mutation,
    roulette_probabilities,
    roulette_select,
    sbx_crossover,
    sbx_spread,
    tournament_select,
)
from tests.optim_functions import rastrigin, rosenbrock, sphere

# ----------------------------------------------------------------------------- eqs. 17-20


@pytest.mark.parametrize(
    "costs, expected",
    [
        ([1.0, 2.0, 4.0], [3 / 5, 2 / 5, 0.0]),  # eq. 17: c_max = 4, weights 3, 2, 0
        ([0.5, 0.25, 0.25, 1.0], [0.5 / 2.0, 0.75 / 2.0, 0.75 / 2.0, 0.0]),
        ([2.0, 2.0, 2.0], [1 / 3, 1 / 3, 1 / 3]),  # all equal: uniform
        ([1.0, np.inf, 3.0, 2.0], [2 / 3, 0.0, 0.0, 1 / 3]),  # inf: probability 0, c_max over finite costs
        ([5.0, np.inf, 5.0], [0.5, 0.0, 0.5]),  # equal finite costs with an inf
        ([np.inf, np.inf], [0.5, 0.5]),  # nothing finite: uniform
        ([1.0, np.nan, 2.0], [1.0, 0.0, 0.0]),  # NaN treated like inf
    ],
)
def test_roulette_probabilities_follow_eq17(costs, expected):
    p = roulette_probabilities(np.array(costs))
    np.testing.assert_allclose(p, expected, rtol=0, atol=1e-15)
    assert p.sum() == pytest.approx(1.0, abs=1e-15)


class _FixedRandom:
    """Stands in for a Generator: returns the given U[0, 1) values."""

    def __init__(self, values):
        self.values = np.asarray(values, dtype=float)

    def random(self, n):
        assert n == self.values.size
        return self.values


def test_roulette_select_is_eq20_min_index_with_r_le_v():
    p = np.array([0.2, 0.0, 0.5, 0.3])  # v = [0.2, 0.2, 0.7, 1.0]
    # r = 1 − u: u = 0.8 → r = 0.2 = v_0 → index 0 (r ≤ v_j, first j); u = 0.7999 → r just above 0.2 → index 2
    # (never 1: zero probability); u = 0.3 → r = 0.7 → 2; u = 0 → r = 1 → 3; u tiny below 1 → r > 0 → 0
    idx = roulette_select(p, 5, _FixedRandom([0.8, 0.7999, 0.3, 0.0, 1 - 1e-16]))
    assert idx.tolist() == [0, 2, 2, 3, 0]


def test_roulette_select_frequencies_match_probabilities():
    p = roulette_probabilities(np.array([1.0, 2.0, np.inf, 3.0, 0.5, 3.0]))
    n = 400_000
    counts = np.bincount(roulette_select(p, n, np.random.default_rng(7)), minlength=p.size)
    # binomial standard error sqrt(p(1−p)/n) ≤ 8e-4; 5 of them keeps a false failure below 1e-6
    np.testing.assert_allclose(counts / n, p, atol=5 * np.sqrt(0.25 / n))
    assert counts[2] == 0 and counts[3] == 0 and counts[5] == 0  # inf and the worst (c_max) are never drawn


# ----------------------------------------------------------------------------- tournament (Deb 2000)


def _deb_winner(p, q, pop) -> int:
    """Deb's (2000) rules on raw (cost, violation) pairs: feasible beats infeasible, the smaller
    violation wins between infeasible ones, the lower cost between feasible ones; ``p`` on a tie."""
    (cp, vp), (cq, vq) = pop[p], pop[q]
    if (vp == 0) != (vq == 0):
        return p if vp == 0 else q
    if vp > 0:
        return q if vq < vp else p
    return q if cq < cp else p


def test_tournament_follows_debs_feasibility_rules_on_a_ranked_population():
    from flexid.control.robust import rank_value

    # hand-made (cost J, total violation V): a feasible point of huge cost, infeasible points of tiny and
    # large violation but small cost, feasible points of small cost; values by the constrained cost's ranking
    pop = [(50.0, 0.0), (0.01, 1e-6), (0.02, 3.0), (0.3, 0.0), (0.1, 0.0), (0.001, 0.5), (0.05, 1e-6)]
    J = np.array([c for c, _ in pop])
    V = np.array([v for _, v in pop])
    values = rank_value(J, V, np.ones(len(pop), bool))
    count = 5000
    winners = tournament_select(values, count, np.random.default_rng(3))
    # the reference draws: two uniform indices per tournament from the same seeded generator
    i, j = np.random.default_rng(3).integers(0, len(pop), size=(2, count))
    expected = [_deb_winner(a, b, pop) for a, b in zip(i, j)]
    assert winners.tolist() == expected
    # the three rules, each met by at least one drawn pair
    pairs = list(zip(i.tolist(), j.tolist()))
    assert (0, 1) in pairs or (1, 0) in pairs  # feasible (cost 50) against infeasible (V 1e-6): 0 wins
    assert all(w == 0 for (a, b), w in zip(pairs, winners) if {a, b} == {0, 1})
    assert all(w == 1 for (a, b), w in zip(pairs, winners) if {a, b} == {1, 2})  # smaller violation
    assert all(w == 4 for (a, b), w in zip(pairs, winners) if {a, b} == {3, 4})  # lower cost among feasible
    # the same generator state gives the same parents; another seed others
    assert np.array_equal(tournament_select(values, count, np.random.default_rng(3)), winners)
    assert not np.array_equal(tournament_select(values, count, np.random.default_rng(4)), winners)


def test_tournament_win_frequencies_are_the_binary_tournament_closed_form():
    # n distinct values: the k-th best (k = 0 best) wins a binary tournament with replacement with
    # probability ((n − k)² − (n − k − 1)²) / n² (both draws among the n − k not better, not both
    # among the n − k − 1 worse); inf and NaN tie as the worst (NaN counts as inf), so each wins only the
    # two draws where it is first against one of them: 2/n²
    values = np.array([0.3, np.inf, 1.5, 0.1, 2.5, np.nan, 1.2])
    order = [3, 0, 6, 2, 4, 1, 5]  # best to worst (the two non-finite last)
    n, draws = values.size, 400_000
    counts = np.bincount(tournament_select(values, draws, np.random.default_rng(9)), minlength=n) / draws
    k = np.arange(n)
    p = ((n - k) ** 2 - (n - k - 1) ** 2) / n**2
    p[-2:] = 2 / n**2
    # binomial standard error ≤ sqrt(0.25/n_draws) = 7.9e-4; 5 of them keeps a false failure below 1e-6
    np.testing.assert_allclose(counts[order], p, atol=5 * np.sqrt(0.25 / draws))


def test_tournament_selection_replaces_only_the_parent_draw():
    # the tournament GA, replayed from the same seeded generator: the first generation's children are
    # built from the tournament winners by the same crossover and mutation as the roulette GA (eqs. 21-23)
    lo, hi = np.array([0.0, -2.0]), np.array([4.0, 2.0])
    target = np.array([1.0, 0.5])
    seen = []

    def f(X):
        seen.append(X.copy())
        return ((X - target) ** 2).sum(axis=1)

    rng = np.random.default_rng(5)
    minimize_ga(f, lo, hi, population=5, generations=2, crossover_rate=0.5, mutation_rate=0.3, elite=1,
                selection="tournament", rng=rng)
    ref = np.random.default_rng(5)
    X0 = lo + (hi - lo) * ref.random((5, 2))
    c = ((X0 - target) ** 2).sum(axis=1)
    a, b = ref.integers(0, 5, size=(2, 4))
    picks = np.where(c[b] < c[a], b, a)
    alpha, u_cross = ref.random(2), ref.random(2)
    u_mut, beta = ref.random((4, 2)), ref.standard_normal((4, 2))
    children = []
    for k in range(2):
        x1, x2 = X0[picks[2 * k]], X0[picks[2 * k + 1]]
        if u_cross[k] < 0.5:
            children += [alpha[k] * x1 + (1 - alpha[k]) * x2, alpha[k] * x2 + (1 - alpha[k]) * x1]
        else:
            children += [x1.copy(), x2.copy()]
    children = np.array(children)
    step = np.where(u_mut < 0.3, 0.1 * (hi - lo) * beta, 0.0)
    children = np.clip(children + step, lo, hi)
    np.testing.assert_array_equal(seen[0], X0)
    np.testing.assert_allclose(seen[1], np.vstack([X0[np.argmin(c)], children]), rtol=0, atol=1e-15)


def test_selection_is_checked():
    with pytest.raises(ValueError, match="selection in"):
        minimize_ga(sphere, np.zeros(2), np.ones(2), population=4, generations=2, selection="rank",
                    rng=np.random.default_rng(0))


# ----------------------------------------------------------------------------- eqs. 21-23


def test_crossover_is_eq21():
    x1 = np.array([[1.0, 2.0, 3.0]])
    x2 = np.array([[5.0, -2.0, 0.0]])
    y1, y2 = crossover(x1, x2, np.array([0.25]))
    np.testing.assert_allclose(y1, [[4.0, -1.0, 0.75]], atol=1e-15)
    np.testing.assert_allclose(y2, [[2.0, 1.0, 2.25]], atol=1e-15)
    np.testing.assert_allclose(y1 + y2, x1 + x2, atol=1e-15)


def test_mutation_is_eq22_23():
    lo, hi = np.array([0.0, -1.0, 10.0]), np.array([10.0, 1.0, 11.0])
    x = np.tile((lo + hi) / 2, (200_000, 1))
    np.testing.assert_array_equal(mutate(x, lo, hi, 0.0, np.random.default_rng(0)), x)
    y = mutate(x, lo, hi, 1.0, np.random.default_rng(0))
    # γ = 0.1 (varmax − varmin) times a standard normal: sample std within 1 % (SE of a std ≈ 0.16 %)
    np.testing.assert_allclose((y - x).std(axis=0), 0.1 * (hi - lo), rtol=0.01)
    np.testing.assert_allclose((y - x).mean(axis=0), 0.0, atol=0.01 * 0.1 * (hi - lo).max())
    frac = (mutate(x, lo, hi, 0.2, np.random.default_rng(1)) != x).mean()
    assert frac == pytest.approx(0.2, abs=0.005)  # SE 0.0005


class _ScriptedRandom:
    """Stands in for a Generator: hands out the given arrays in order, uniform and normal draws apart."""

    def __init__(self, uniform, normal):
        self.uniform = [np.asarray(x, dtype=float) for x in uniform]
        self.normal = [np.asarray(x, dtype=float) for x in normal]

    def random(self, shape):
        x = self.uniform.pop(0)
        assert x.shape == tuple(np.atleast_1d(shape)), (x.shape, shape)
        return x

    def standard_normal(self, shape):
        x = self.normal.pop(0)
        assert x.shape == tuple(np.atleast_1d(shape)), (x.shape, shape)
        return x


def test_one_generation_is_eqs_17_to_23_with_elitism():
    # one generation written out per pair and per gene: roulette selection (eqs. 17-20), arithmetic
    # crossover with its own α per pair, applied with probability crossover_rate (eq. 21), Gaussian
    # mutation of a gene with probability mutation_rate (eqs. 22-23) clipped to the box, the best
    # chromosome copied unchanged
    lo, hi = np.array([0.0, -2.0]), np.array([4.0, 2.0])
    P, elite, rate_x, rate_m = 5, 1, 0.5, 0.3
    target = np.array([1.0, 0.5])
    seen = []

    def f(X):
        seen.append(X.copy())
        return ((X - target) ** 2).sum(axis=1)

    R_x = np.array([[0.1, 0.5], [0.3, 0.9], [0.8, 0.2], [0.5, 0.6], [0.95, 0.05]])
    u_sel = np.array([0.9, 0.2, 0.55, 0.05])  # two pairs of parents
    alpha = np.array([0.25, 0.6])
    u_cross = np.array([0.3, 0.7])  # pair 0 crossed, pair 1 copied
    u_mut = np.array([[0.5, 0.1], [0.9, 0.8], [0.2, 0.95], [0.6, 0.4]])  # genes (0,1) and (2,0) mutate
    beta = np.array([[0.3, 1.5], [-0.7, 0.2], [-9.0, 1.1], [0.4, -0.8]])  # (2,0) leaves the box
    rng = _ScriptedRandom([R_x, u_sel, alpha, u_cross, u_mut], [beta])
    r = minimize_ga(f, lo, hi, population=P, generations=2, crossover_rate=rate_x, mutation_rate=rate_m,
                    elite=elite, rng=rng)
    assert rng.uniform == [] and rng.normal == []

    X0 = lo + (hi - lo) * R_x
    c = ((X0 - target) ** 2).sum(axis=1)
    w = c.max() - c  # eq. 17
    v = np.cumsum(w / w.sum())  # eq. 19
    picks = [int(np.flatnonzero((1.0 - u) * v[-1] <= v)[0]) for u in u_sel]  # eq. 20: first j with r ≤ v_j
    children = []
    for k in range(2):
        x1, x2 = X0[picks[2 * k]], X0[picks[2 * k + 1]]
        if u_cross[k] < rate_x:
            children += [alpha[k] * x1 + (1 - alpha[k]) * x2, alpha[k] * x2 + (1 - alpha[k]) * x1]
        else:
            children += [x1.copy(), x2.copy()]
    children = np.array(children)
    for i in range(4):
        for j in range(2):
            if u_mut[i, j] < rate_m:
                children[i, j] = min(max(children[i, j] + 0.1 * (hi[j] - lo[j]) * beta[i, j], lo[j]), hi[j])
    X1 = np.vstack([X0[np.argmin(c)], children])
    assert children[2, 0] == lo[0]  # the clipped gene
    np.testing.assert_array_equal(seen[0], X0)
    # same doubles through the same operations, grouped differently: 1e-15
    np.testing.assert_allclose(seen[1], X1, rtol=0, atol=1e-15)
    c1 = ((X1 - target) ** 2).sum(axis=1)
    assert r.cost == pytest.approx(min(c.min(), c1.min()), abs=1e-15)


def test_arguments_are_checked():
    lo, hi = np.zeros(2), np.ones(2)
    for kw in ({"population": 1}, {"generations": 0}, {"elite": 3, "population": 3}, {"elite": -1}):
        with pytest.raises(ValueError, match="population ≥ 2, generations ≥ 1, 0 ≤ elite < population"):
            minimize_ga(sphere, lo, hi, **{"population": 4, "generations": 2, **kw}, rng=np.random.default_rng(0))
    # the smallest valid ones run: two chromosomes, no elite, one generation
    r = minimize_ga(sphere, lo, hi, population=2, generations=1, elite=0, rng=np.random.default_rng(0))
    assert r.evaluations == 2
    with pytest.raises(ValueError, match="lower < upper"):
        minimize_ga(sphere, hi, lo, rng=np.random.default_rng(0))


# ----------------------------------------------------------------------------- the algorithm


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_ga_finds_known_minima_in_3d(seed):
    kw = dict(population=50, generations=400, elite=2, rng=None)
    lo3 = lambda v: np.full(3, -v)  # noqa: E731
    # sphere on [-5, 5]^3: within 0.02 of the minimiser (the fixed mutation step is 1.0 here,
    # so the last digits come from crossover contraction)
    r = minimize_ga(sphere, lo3(5), -lo3(5), **{**kw, "rng": np.random.default_rng(seed)})
    assert np.abs(r.x - 0.3).max() < 0.02 and r.cost < 1e-3
    # Rastrigin on [-5.12, 5.12]^3: in the global basin (every other local minimum costs ≥ 0.99)
    r = minimize_ga(rastrigin, lo3(5.12), -lo3(5.12), **{**kw, "rng": np.random.default_rng(seed)})
    assert r.cost < 0.01 and np.abs(r.x).max() < 0.01
    # Rosenbrock on [-2, 2]^3: on the valley floor near (1, 1, 1); measured ≤ 0.17 over seeds 0-4
    r = minimize_ga(rosenbrock, lo3(2), -lo3(2), **{**kw, "rng": np.random.default_rng(seed)})
    assert r.cost < 0.3 and np.abs(r.x - 1).max() < 0.6
    assert r.evaluations == 50 * 400


@pytest.mark.parametrize("f, lo, tol", [(sphere, 5.0, 1e-3), (rastrigin, 5.12, 0.01)])
def test_tolerances_are_not_met_without_the_generations(f, lo, tol):
    # the same budget (20 000 evaluations) spent on one uniform population, with no selection,
    # crossover or mutation, misses the sphere and Rastrigin tolerances of the known-minima test:
    # what meets them there is the generational loop. (Not so for Rosenbrock: one population of
    # that budget reaches ~0.1, better than the paper's GA, whose fixed mutation step
    # 0.1·(varmax − varmin) is too coarse for the curved valley; see docs/tuning.md.) With one
    # generation the result is exactly the best point evaluated.
    seen = []

    def rec(X):
        seen.append(X.copy())
        return f(X)

    lower, upper = np.full(3, -lo), np.full(3, lo)
    r = minimize_ga(rec, lower, upper, population=20_000, generations=1, rng=np.random.default_rng(0))
    (X,) = seen
    assert X.shape == (20_000, 3) and np.all(X >= lower) and np.all(X <= upper)
    costs = f(X)
    assert r.cost == costs.min() and np.array_equal(r.x, X[np.argmin(costs)])
    assert r.cost > tol


def test_elitism_best_never_rises_and_points_stay_in_bounds():
    lo, hi = np.array([-5.12, -1.0, 0.0]), np.array([5.12, 3.0, 0.5])
    seen = []

    def f(X):
        seen.append(X.copy())
        c = rastrigin(X)
        c[X[:, 0] > 3] = np.inf  # some infeasible points
        return c

    r = minimize_ga(f, lo, hi, population=30, generations=60, elite=1, mutation_rate=0.5, rng=np.random.default_rng(4))
    assert np.all(np.diff(r.best) <= 0)
    assert np.all(np.diff(r.generation_best) <= 0)  # the elite is re-evaluated unchanged each generation
    X = np.concatenate(seen)
    assert X.shape == (30 * 60, 3) and np.all(X >= lo) and np.all(X <= hi)
    assert r.cost == r.best[-1] == f(r.x[None])[0]
    assert r.unstable.sum() > 0 and np.all(np.isfinite(r.mean))
    # the per-generation history, recomputed from the points evaluated (seen has 60 + 1 calls now)
    C = rastrigin(X).reshape(60, 30)
    C[X.reshape(60, 30, 3)[:, :, 0] > 3] = np.inf
    fin = np.where(np.isfinite(C), C, np.nan)
    np.testing.assert_array_equal(r.generation_best, C.min(axis=1))
    np.testing.assert_array_equal(r.unstable, np.isinf(C).sum(axis=1))
    np.testing.assert_allclose(r.mean, np.nanmean(fin, axis=1), rtol=1e-14)
    np.testing.assert_array_equal(r.worst, np.nanmax(fin, axis=1))
    np.testing.assert_array_equal(r.best, np.minimum.accumulate(C.min(axis=1)))
    assert r.best_x.shape == (60, 3) and np.array_equal(r.best_x[-1], r.x)
    np.testing.assert_array_equal(f(r.best_x), r.best)


def test_callback_gets_each_generation_index():
    calls = []
    minimize_ga(sphere, np.zeros(2), np.ones(2), population=4, generations=5, rng=np.random.default_rng(0), callback=calls.append)
    assert calls == [0, 1, 2, 3, 4]


@pytest.mark.cpu_variant
def test_same_seed_same_result_bit_for_bit():
    a = minimize_ga(rosenbrock, np.full(3, -2.0), np.full(3, 2.0), population=20, generations=30, rng=np.random.default_rng(11))
    b = minimize_ga(rosenbrock, np.full(3, -2.0), np.full(3, 2.0), population=20, generations=30, rng=np.random.default_rng(11))
    c = minimize_ga(rosenbrock, np.full(3, -2.0), np.full(3, 2.0), population=20, generations=30, rng=np.random.default_rng(12))
    assert a.x.tobytes() == b.x.tobytes() and a.best.tobytes() == b.best.tobytes() and a.mean.tobytes() == b.mean.tobytes()
    assert a.x.tobytes() != c.x.tobytes()


def test_bounds_and_objective_values_are_checked_and_normalised():
    lo, hi = np.zeros(2), np.ones(2)
    for bad_hi in (np.ones(3), np.array([1.0, 0.0])):  # shape mismatch; an empty side (lower == upper)
        with pytest.raises(ValueError, match="lower < upper"):
            minimize_ga(sphere, lo, bad_hi, population=4, generations=2, rng=np.random.default_rng(0))
    # an objective returning a column, NaN for some points and nothing finite in one generation:
    # NaN counts as inf, the column is read as one cost per point, an all-inf generation has inf
    # mean and worst
    calls = []

    def f(X):
        calls.append(len(calls))
        c = sphere(X)
        c[::2] = np.nan
        if len(calls) == 1:
            c[:] = np.inf
        return c[:, None]

    r = minimize_ga(f, lo, hi, population=6, generations=3, elite=1, rng=np.random.default_rng(1))
    assert r.unstable.tolist() == [6, 3, 3]
    assert r.mean[0] == np.inf and r.worst[0] == np.inf and np.isfinite(r.mean[1:]).all()
    assert np.isfinite(r.cost) and r.cost == r.best[-1]


# ----------------------------------------------------------------------------- the options of Deb (2000) and NSGA-II


@pytest.mark.parametrize("eta", [2.0, 15.0])
def test_sbx_spread_follows_its_closed_form_distribution(eta):
    # the closed-form CDF of Deb & Agrawal (1995): F(β) = β^(η+1)/2 below 1, 1 − β^(−(η+1))/2 above;
    # Kolmogorov-Smirnov on 200 000 draws: a false failure at p < 1e-6 is that unlikely, and a wrong
    # exponent (η in place of η + 1, say) gives D ≈ 0.02, p ≈ 1e-70
    from scipy.stats import kstest

    beta = sbx_spread(np.random.default_rng(21).random(200_000), eta)

    def cdf(b):
        return np.where(b <= 1.0, 0.5 * b ** (eta + 1.0), 1.0 - 0.5 * b ** -(eta + 1.0))

    assert kstest(beta, cdf).pvalue > 1e-6
    assert np.mean(beta <= 1.0) == pytest.approx(0.5, abs=5 * np.sqrt(0.25 / beta.size))


def test_sbx_children_keep_the_parents_mean_and_spread_by_beta():
    rng = np.random.default_rng(3)
    x1, x2 = rng.normal(size=(50, 4)), rng.normal(size=(50, 4))
    u = rng.random((50, 4))
    y1, y2 = sbx_crossover(x1, x2, u, 15.0)
    np.testing.assert_allclose(y1 + y2, x1 + x2, rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.abs(y2 - y1), sbx_spread(u, 15.0) * np.abs(x2 - x1), rtol=1e-13, atol=1e-14)
    # u = 1/2 (β = 1) returns the parents themselves
    z1, z2 = sbx_crossover(x1, x2, np.full((50, 4), 0.5), 15.0)
    np.testing.assert_allclose(z1, x1, atol=1e-15) and np.testing.assert_allclose(z2, x2, atol=1e-15)


@pytest.mark.parametrize("where", [0.1, 0.5, 0.97])
def test_polynomial_mutation_follows_its_closed_form_distribution(where):
    # the bounded polynomial mutation: density ∝ (1 − |δ|)^η cut to [−δ1, δ2], mass 1/2 on each side
    # of x; its CDF written out independently, KS on 100 000 draws (a false failure at p < 1e-6 is
    # that unlikely). Near a bound (δ1 = 0.1, δ2 = 0.03) the truncation matters: the unbounded
    # form's CDF fails there
    from scipy.stats import kstest

    eta, n = 20.0, 100_000
    lo, hi = np.array([-1.0]), np.array([3.0])
    x = lo + where * (hi - lo)
    y = polynomial_mutation(np.full((n, 1), x), lo, hi, 1.0, eta, np.random.default_rng(8))[:, 0]
    assert np.all(y >= lo) and np.all(y <= hi)
    d = (y - x[0]) / (hi - lo)[0]
    d1, d2 = where, 1.0 - where
    tl, tr = (1.0 - d1) ** (eta + 1.0), (1.0 - d2) ** (eta + 1.0)

    def cdf(t):
        t = np.asarray(t, dtype=float)
        left = ((1.0 + np.minimum(t, 0.0)) ** (eta + 1.0) - tl) / (2.0 * (1.0 - tl))
        right = 0.5 + (1.0 - (1.0 - np.maximum(t, 0.0)) ** (eta + 1.0)) / (2.0 * (1.0 - tr))
        return np.clip(np.where(t < 0.0, left, right), 0.0, 1.0)

    assert kstest(d, cdf).pvalue > 1e-6
    if where != 0.5:
        unbounded = lambda t: np.where(np.asarray(t) < 0, 0.5 * (1 + np.minimum(t, 0)) ** (eta + 1),  # noqa: E731
                                       1 - 0.5 * (1 - np.maximum(t, 0)) ** (eta + 1))
        assert kstest(d, unbounded).pvalue < 1e-6


def test_polynomial_mutation_hits_genes_at_the_rate():
    x = np.full((20_000, 4), 0.5)
    y = polynomial_mutation(x, np.zeros(4), np.ones(4), 0.25, 20.0, np.random.default_rng(2))
    # binomial standard error sqrt(0.25 · 0.75 / 80 000) = 1.5e-3; 5 of them
    assert np.mean(y != x) == pytest.approx(0.25, abs=5 * 1.5e-3)


def test_plus_survival_never_loses_a_better_member():
    # (μ + λ): the survivors are the best `population` of parents and children, so every order
    # statistic of the population's costs is non-increasing; generational replacement (the paper's)
    # does not have this (its population mean rises in some generations here)
    kw = dict(population=20, generations=40, selection="tournament", rng=None)
    lo, hi = np.full(3, -2.0), np.full(3, 2.0)
    seen = []

    def f(X):
        seen.append(X.copy())
        return rosenbrock(X)

    r = minimize_ga(f, lo, hi, **{**kw, "rng": np.random.default_rng(1)}, crossover_kind="sbx", mutation_kind="polynomial",
                    survival="plus")
    assert len(seen) == 40 and all(X.shape == (20, 3) for X in seen) and r.evaluations == 20 * 40
    assert np.all(np.diff(r.worst) <= 0) and np.all(np.diff(r.mean) <= 1e-15) and np.all(np.diff(r.generation_best) <= 0)
    X = np.concatenate(seen)
    assert np.all(X >= lo) and np.all(X <= hi)
    g = minimize_ga(rosenbrock, lo, hi, **{**kw, "rng": np.random.default_rng(1)})
    assert np.any(np.diff(g.mean) > 0)


def test_new_options_are_checked():
    for kw, name in (({"crossover_kind": "blx"}, "crossover"), ({"mutation_kind": "cauchy"}, "mutation"),
                     ({"survival": "comma"}, "survival")):
        with pytest.raises(ValueError, match=f"need {name} in"):
            minimize_ga(sphere, np.zeros(2), np.ones(2), population=4, generations=2, rng=np.random.default_rng(0), **kw)
    with pytest.raises(ValueError, match="eta"):
        minimize_ga(sphere, np.zeros(2), np.ones(2), population=4, generations=2, rng=np.random.default_rng(0),
                    mutation_eta=0.0)
