"""ARX regressors, RLS, prediction and simulation against independent references.

References: systems with known coefficients, numpy.linalg.lstsq, normal equations solved in
long double, a literal implementation
of the covariance-form RLS update (written here, independently of flexid.arx), the
asymptotic covariance of least squares, and python-control.
"""

import control
import numpy as np
import pytest

from flexid.ident.arx import (
    ArxModel,
    modal_frequencies,
    predict_one_step,
    regressors,
    rls,
    simulate,
)


def random_arx(order: int, rng: np.random.Generator, radius=(0.3, 0.95)) -> ArxModel:
    """A stable ARX(order, order) with random poles (complex pairs + one real if odd)."""
    poles = []
    for _ in range(order // 2):
        r, w = rng.uniform(*radius), rng.uniform(0.1, 3.0)
        poles += [r * np.exp(1j * w), r * np.exp(-1j * w)]
    if order % 2:
        poles.append(rng.uniform(-0.9, 0.9))
    a = np.poly(poles).real[1:]
    b = rng.standard_normal(order)
    b[0] = np.sign(b[0]) * (0.5 + abs(b[0]))
    return ArxModel(a, b, 1.0)


def normal_equations_long_double(phi, y):
    """Least squares by the normal equations in long double: Gaussian elimination with partial pivoting."""
    P = np.asarray(phi, dtype=np.longdouble)
    M = P.T @ P
    v = P.T @ np.asarray(y, dtype=np.longdouble)
    n = M.shape[0]
    for c in range(n):
        piv = c + int(np.argmax(np.abs(M[c:, c])))
        M[[c, piv]], v[[c, piv]] = M[[piv, c]], v[[piv, c]]
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            M[r, c:] -= f * M[c, c:]
            v[r] -= f * v[c]
    x = np.zeros(n, dtype=np.longdouble)
    for r in range(n - 1, -1, -1):
        x[r] = (v[r] - M[r, r + 1 :] @ x[r + 1 :]) / M[r, r]
    return x.astype(float)


def literal_rls(phi, y, gamma, p0, symmetrize=True):
    """Eqs. 12-14 in the standard form of docs/contract.md §4, one sample at a time.

    K = Pφ/(γ + φᵀPφ); β ← β + K(y − φᵀβ); P ← (P − KφᵀP)/γ. P is re-symmetrised each
    step: without it the skew part of P grows like γ^-t and the recursion diverges for
    γ < 1 on long records (a known property of the covariance form).
    """
    m, p = phi.shape
    P = p0 * np.eye(p)
    th = np.zeros(p)
    out = np.empty((m, p))
    for k in range(m):
        f = phi[k]
        Pf = P @ f
        K = Pf / (gamma + f @ Pf)
        th = th + K * (y[k] - f @ th)
        P = (P - np.outer(K, f @ P)) / gamma
        if symmetrize:
            P = 0.5 * (P + P.T)
        out[k] = th
    return out


# --------------------------------------------------------------------------- regressors


def test_regressor_rows_follow_the_convention():
    u = np.arange(10.0)
    y = 100 + np.arange(10.0)
    phi, target, t0 = regressors(u, y, na=2, nb=3, nk=1)
    assert t0 == 3
    # row for t = 3: [-y(2), -y(1), u(2), u(1), u(0)]
    np.testing.assert_array_equal(phi[0], [-102, -101, 2, 1, 0])
    np.testing.assert_array_equal(target[:2], [103, 104])
    assert phi.shape == (7, 5)


def test_regressors_reject_too_short_records():
    with pytest.raises(ValueError, match="too few"):
        regressors(np.ones(3), np.ones(3), 3, 3)


# --------------------------------------------------------------------------- recovery


@pytest.mark.parametrize("order", range(1, 9))
def test_noise_free_data_recover_known_coefficients(order):
    for seed in (0, 1, 2):
        rng = np.random.default_rng(seed * 100 + order)
        true = random_arx(order, rng)
        u = rng.standard_normal(3000)
        y = simulate(true, u)
        phi, target, _ = regressors(u, y, order, order)
        est = rls(phi, target, 1.0, initial_covariance=1e12)
        # 1e-8 relative: the P(0) prior biases β by at most ‖(ΦᵀΦ)⁻¹‖/P0 ≈ 1e-12/(3000·var)
        # and an orthogonal solve loses cond(Φ)·eps ≈ 1e-13; 1e-8 leaves room for
        # ill-conditioned draws (poles at radius 0.95) without hiding a wrong convention.
        rel = np.linalg.norm(est.theta - true.theta) / np.linalg.norm(true.theta)
        assert rel < 1e-8, (order, seed, rel)


def test_parameter_error_shrinks_like_one_over_sqrt_n():
    true = ArxModel([-1.5, 0.7], [1.0, 0.5], 1.0)
    sigma = 0.1
    sizes = [500, 2000, 8000, 32000]
    seeds = 30
    rms, predicted = [], []
    for n in sizes:
        err2, pred2 = [], []
        for seed in range(seeds):
            rng = np.random.default_rng(10_000 + seed)
            u = rng.standard_normal(n)
            e = sigma * rng.standard_normal(n)
            # A(q) y = B(q) u + e: equation noise enters through 1/A
            y = simulate(true, u) + simulate(ArxModel(true.a, [1.0], 1.0, nk=0), e)
            phi, target, _ = regressors(u, y, 2, 2)
            est = rls(phi, target, 1.0, 1e8, snapshots=1)
            err2.append(np.sum((est.theta - true.theta) ** 2))
            # asymptotic least-squares covariance σ²(ΦᵀΦ)⁻¹ (Ljung 1999, eq. 9.17)
            pred2.append(sigma**2 * np.trace(np.linalg.inv(phi.T @ phi)))
        rms.append(np.sqrt(np.mean(err2)))
        predicted.append(np.sqrt(np.mean(pred2)))
    slope = np.polyfit(np.log(sizes), np.log(rms), 1)[0]
    # 30 seeds x 4 parameters: each RMS is known to about ±7 % (1σ), so the fitted slope
    # over a 64x range of N is good to about ±0.05; ±0.1 is a 2σ band around -1/2
    assert abs(slope + 0.5) < 0.1, slope
    # and the level matches the theory within the same Monte-Carlo scatter (3σ ≈ 25 %)
    np.testing.assert_allclose(rms, predicted, rtol=0.25)


# --------------------------------------------------------------------------- RLS algebra


def test_rls_with_unit_forgetting_and_large_p0_equals_batch_least_squares():
    rng = np.random.default_rng(3)
    true = random_arx(4, rng)
    u = rng.standard_normal(20000)
    y = simulate(true, u) + 0.05 * rng.standard_normal(20000)
    phi, target, _ = regressors(u, y, 4, 4)
    est = rls(phi, target, 1.0, initial_covariance=1e8)
    ref = np.linalg.lstsq(phi, target, rcond=None)[0]
    # 1e-6 (the bound): the prior's ridge term shifts β by ~‖(ΦᵀΦ)⁻¹‖·‖β‖/P0 ≈ 1e-12
    rel = np.linalg.norm(est.theta - ref) / np.linalg.norm(ref)
    assert rel < 1e-6, rel
    # numpy's lstsq against the normal equations ΦᵀΦ β = Φᵀy formed and solved in 80-bit long double
    # (no LAPACK, no SVD): cond(ΦᵀΦ) ≈ 7e2 here, so the reference is good to ~1e-16; the SVD
    # solution carries ~cond(Φ)·eps ≈ 1e-14 (measured 9e-15), 1e-11 leaves room
    np.testing.assert_allclose(ref, normal_equations_long_double(phi, target), rtol=1e-11)
    # and on noise-free data the known coefficients themselves (rounding of the simulation only)
    y0 = simulate(true, u)
    phi0, target0, _ = regressors(u, y0, 4, 4)
    np.testing.assert_allclose(np.linalg.lstsq(phi0, target0, rcond=None)[0], np.r_[true.a, true.b], rtol=0, atol=1e-10)
    # the prior-free solution from the same QR factors is the batch least squares itself
    np.testing.assert_allclose(est.theta_without_prior, ref, rtol=1e-10)


@pytest.mark.parametrize("gamma", [1.0, 0.98])
def test_rls_equals_the_literal_covariance_recursion(gamma):
    rng = np.random.default_rng(4)
    true = random_arx(2, rng)
    u = rng.standard_normal(1500)
    y = simulate(true, u) + 0.1 * rng.standard_normal(1500)
    phi, target, _ = regressors(u, y, 2, 2)
    theta0 = np.array([0.1, -0.2, 0.3, 0.0])
    ref = literal_rls(phi, target - 0.0, gamma, 50.0)
    # literal reference with a non-zero β0: run it on shifted data y − φᵀβ0 and add β0
    ref0 = literal_rls(phi, target - phi @ theta0, gamma, 50.0) + theta0
    est = rls(phi, target, gamma, 50.0, snapshots=100)
    est0 = rls(phi, target, gamma, 50.0, theta0=theta0, snapshots=100)
    assert est.samples[-1] == phi.shape[0] and len(est.samples) == 100
    # both are exact algorithms for the same estimate; the covariance recursion carries
    # rounding of order cond(R)·eps per step, so 1e-9 relative is a generous bound
    scale = np.abs(ref).max()
    np.testing.assert_allclose(est.trajectory, ref[est.samples - 1], atol=1e-9 * scale)
    np.testing.assert_allclose(est0.trajectory, ref0[est0.samples - 1], atol=1e-9 * scale)
    np.testing.assert_allclose(est.theta, ref[-1], atol=1e-9 * scale)
    # without the prior: the exponentially weighted least squares, solved directly here
    w = gamma ** (0.5 * (phi.shape[0] - 1 - np.arange(phi.shape[0])))
    direct = np.linalg.lstsq(phi * w[:, None], target * w, rcond=None)[0]
    np.testing.assert_allclose(est.theta_without_prior, direct, rtol=1e-10)


def test_rls_first_rows_are_dominated_by_the_prior():
    # with one row and P0 = p0·I the RLS step is β = p0 φ y / (1 + p0 φᵀφ) exactly
    phi = np.array([[1.0, 2.0]])
    est = rls(phi, np.array([3.0]), 1.0, 0.5, snapshots=1)
    np.testing.assert_allclose(est.theta, 0.5 * phi[0] * 3.0 / (1 + 0.5 * 5.0), rtol=1e-14)


@pytest.mark.parametrize("gamma", [0.99, 0.995])
def test_forgetting_tracks_a_parameter_step_with_memory_one_over_one_minus_gamma(gamma):
    rng = np.random.default_rng(5)
    n, t_step = 6000, 3000
    u = rng.standard_normal(n)
    old, new = np.array([-0.8, 1.0]), np.array([-0.8, 2.0])  # [a1, b1]: b1 steps 1 -> 2
    y = np.zeros(n)
    for t in range(1, n):
        a1, b1 = old if t < t_step else new
        y[t] = -a1 * y[t - 1] + b1 * u[t - 1]
    phi, target, t0 = regressors(u, y, 1, 1)
    est = rls(phi, target, gamma, 1e6, snapshots=phi.shape[0])
    times = t0 + est.samples - 1
    err = np.linalg.norm(est.trajectory - new, axis=1) / np.linalg.norm(new - old)
    memory = 1.0 / (1.0 - gamma)
    window = (times >= t_step) & (times < t_step + 3 * memory)
    tau = -1.0 / np.polyfit(times[window] - t_step, np.log(err[window]), 1)[0]
    # noise-free data: θ_t − θ_new = R_t⁻¹ γ^(t−t_step) R_step (θ_old − θ_new) ≈ γ^(t−t_step)
    # (θ_old − θ_new) for stationary regressors, a time constant −1/ln γ ≈ 1/(1−γ); the
    # sample information matrices over a window of ~100-200 rows fluctuate by ~10 %
    assert tau == pytest.approx(memory, rel=0.15)
    assert err[times == t_step + 5 * int(memory)][0] < 0.03  # e^-5 ≈ 0.007 plus the fluctuation
    # no forgetting: the same step is still mostly unlearnt after 3 memories
    flat = rls(phi, target, 1.0, 1e6, snapshots=phi.shape[0])
    err_flat = np.linalg.norm(flat.trajectory - new, axis=1) / np.linalg.norm(new - old)
    assert err_flat[times == t_step + 3 * int(memory)][0] > 0.5


def test_rls_rejects_bad_arguments():
    phi = np.ones((5, 2))
    with pytest.raises(ValueError, match="forgetting"):
        rls(phi, np.ones(5), 1.5)
    with pytest.raises(ValueError, match="covariance"):
        rls(phi, np.ones(5), 1.0, 0.0)
    with pytest.raises(ValueError, match="rows"):
        rls(phi, np.ones(4))


# --------------------------------------------------------------------------- model use


def test_transfer_function_convention_matches_python_control():
    model = ArxModel([-1.6, 0.9], [0.5, 0.25], 0.01)
    # A(z⁻¹) y = B(z⁻¹) u with nk = 1  <=>  G(z) = (b1 z + b2) / (z² + a1 z + a2)
    g = control.tf([0.5, 0.25], [1.0, -1.6, 0.9], 0.01)
    np.testing.assert_allclose(np.sort_complex(model.poles), np.sort_complex(control.poles(g)), rtol=1e-12)
    u = np.random.default_rng(6).standard_normal(400)
    ref = control.forced_response(g, T=np.arange(400) * 0.01, U=u).outputs
    np.testing.assert_allclose(simulate(model, u), ref, rtol=1e-10, atol=1e-12)
    f = np.array([0.5, 3.0, 20.0])
    ref_h = np.array([complex(g(np.exp(2j * np.pi * fk * 0.01))) for fk in f])
    np.testing.assert_allclose(model.frequency_response(f), ref_h, rtol=1e-12)


def test_one_step_prediction_is_phi_theta():
    rng = np.random.default_rng(7)
    model = random_arx(3, rng)
    u, y = rng.standard_normal(200), rng.standard_normal(200)
    phi, _, t0 = regressors(u, y, 3, 3)
    np.testing.assert_allclose(predict_one_step(model, u, y)[t0:], phi @ model.theta, rtol=1e-12, atol=1e-13)


def test_simulation_from_measured_state_continues_the_record():
    rng = np.random.default_rng(8)
    model = random_arx(4, rng)
    u = rng.standard_normal(600)
    y = simulate(model, u)
    tail = simulate(model, u[300:], u_past=u[290:300], y_past=y[290:300])
    np.testing.assert_allclose(tail, y[300:], rtol=1e-10, atol=1e-12)


def test_scaled_model_maps_physical_units():
    model = ArxModel([-0.5], [2.0], 0.1)
    phys = model.scaled(u_scale=4.0, y_scale=0.5)
    u = np.random.default_rng(9).standard_normal(50)
    np.testing.assert_allclose(simulate(phys, 4.0 * u), 0.5 * simulate(model, u), rtol=1e-12)


def test_modal_frequencies_of_known_continuous_modes():
    ts = 1e-3
    f_true, z_true = np.array([15.0, 47.0, 98.0]), np.array([0.01, 0.02, 0.05])
    wn = 2 * np.pi * f_true
    s = -z_true * wn + 1j * wn * np.sqrt(1 - z_true**2)
    # the damped frequency is what |arg z|/(2π Ts) measures
    fd = wn * np.sqrt(1 - z_true**2) / (2 * np.pi)
    poles = np.concatenate([np.exp(s * ts), np.exp(np.conj(s) * ts), [1.0, 1.0, -0.5]])
    f, zeta = modal_frequencies(poles, ts)
    np.testing.assert_allclose(f, fd, rtol=1e-12)
    np.testing.assert_allclose(zeta, z_true, rtol=1e-9)
    model = ArxModel(np.poly(poles).real[1:], [1.0], ts)
    np.testing.assert_allclose(modal_frequencies(model.poles, ts)[0], fd, rtol=1e-6)


def test_lightly_damped_modes_drop_rigid_body_and_noise_pairs():
    from flexid.ident.arx import lightly_damped_modes

    # the recommended model's kind of list: split rigid-body pair, two modes, a ζ = 0.11 pair, a mode
    freqs = [0.0092, 13.25, 34.82, 59.3, 63.52]
    zetas = [0.02, 0.0101, 0.0100, 0.11, 0.0142]
    assert lightly_damped_modes(freqs, zetas) == [13.25, 34.82, 63.52]


def test_from_theta_splits_beta_of_eq_10():
    m = ArxModel.from_theta(np.array([0.5, -0.2, 1.5, 0.25, 9.0]), 2, 2, 1e-3)
    assert m.a.tolist() == [0.5, -0.2] and m.b.tolist() == [1.5, 0.25]  # the trailing entry is not used
    assert m.sample_time == 1e-3 and m.nk == 1
    assert ArxModel.from_theta(np.zeros(2), 1, 1, 0.5, nk=3).nk == 3


def test_modal_frequencies_of_real_poles_are_empty():
    # no oscillatory pole: nothing to report, in two empty arrays
    f, zeta = modal_frequencies(np.array([0.9, -0.5, 0.99 + 0.0j]), 1e-3)
    assert f.shape == (0,) and zeta.shape == (0,)
