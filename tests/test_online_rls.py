"""Online RLS (flexid.ident.online) against independent references.

References: batch weighted least squares with weights λ^(N−k) solved here by numpy.linalg.lstsq
on the weighted rows; a known ARX system (coefficients written here) simulated by a literal loop;
the steady-state covariance of exponentially weighted least squares, σ²(1 − λ)/(1 + λ)·R⁻¹·… bounded
through R = E[φφᵀ] measured on the data; the pole-sensitivity formula checked by finite differences.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexid.ident.online import ArxRegressor, OnlineRls, modes_with_confidence
from tests.references import arx_regressor_rows


def _arx_data(a_before, b_before, a_after, b_after, n, jump, sigma, seed):
    """y(t) = −a1 y(t−1) − a2 y(t−2) + b1 u(t−1) + b2 u(t−2) + e(t), coefficients switching at ``jump``."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n)
    e = sigma * rng.standard_normal(n)
    y = np.zeros(n)
    phis = np.zeros((n, 4))
    for t in range(n):
        a, b = (a_before, b_before) if t < jump else (a_after, b_after)
        phi = np.array([-(y[t - 1] if t >= 1 else 0.0), -(y[t - 2] if t >= 2 else 0.0),
                        u[t - 1] if t >= 1 else 0.0, u[t - 2] if t >= 2 else 0.0])
        phis[t] = phi
        y[t] = phi @ np.concatenate([a, b]) + e[t]
    return phis, y


def _ewls(phi, y, lam):
    """The least squares of all rows weighted λ^(N−1−k) (lstsq), and its P = (Φᵀ W Φ)⁻¹."""
    w = np.sqrt(lam ** np.arange(len(y) - 1, -1, -1.0))
    theta, *_ = np.linalg.lstsq(phi * w[:, None], y * w, rcond=None)
    return theta, np.linalg.inv((phi * w[:, None]).T @ (phi * w[:, None]))


def test_online_rls_equals_batch_weighted_least_squares():
    lam = 0.99
    phi, y = _arx_data([-1.5, 0.7], [1.0, 0.5], [-1.2, 0.5], [0.8, 0.3], 600, 300, 0.05, seed=1)
    start = 20
    est = OnlineRls(*_ewls(phi[:start], y[:start], lam), lam)
    for t in range(start, len(y)):
        est.update_block(phi[t : t + 1], y[t : t + 1])  # one sample at a time
        if t in (start + 5, 299, 450, len(y) - 1):
            ref, _ = _ewls(phi[: t + 1], y[: t + 1], lam)
            # two exact solutions of one least-squares problem (cond ~10): rounding ≪ 1e-9
            np.testing.assert_allclose(est.theta, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_online_rls_tracks_a_parameter_jump_within_its_bound():
    lam, sigma, jump = 0.98, 0.02, 2000
    before = ([-1.5, 0.7], [1.0, 0.5])
    after = ([-1.2, 0.5], [0.8, 0.3])
    phi, y = _arx_data(*before, *after, 4000, jump, sigma, seed=2)
    est = OnlineRls(np.zeros(4), 1e4 * np.eye(4), lam)
    errors = []
    for t in range(len(y)):
        est.update_block(phi[t : t + 1], y[t : t + 1])
        errors.append(est.theta - np.array(after[0] + after[1]))
    errors = np.array(errors)
    R = phi[jump:].T @ phi[jump:] / (len(y) - jump)
    # EWLS after n samples of the new system: bias ≈ λⁿ‖Δθ‖ (old rows' weight), noise covariance
    # ≈ σ²(1 − λ)/(1 + λ) R⁻¹ (memory 1/(1 − λ)); 5 standard deviations and a factor 3 on the bias
    dtheta = np.linalg.norm(np.subtract(before[0] + before[1], after[0] + after[1]))
    noise = 5 * np.sqrt(sigma**2 * (1 - lam) / (1 + lam) * np.trace(np.linalg.inv(R)))
    for n in (200, 500, 1000, 1999):
        bound = 3 * lam**n * dtheta + noise
        assert np.linalg.norm(errors[jump + n]) <= bound, (n, np.linalg.norm(errors[jump + n]), bound)
    # and it did have to move: just after the jump the error is the jump itself
    assert np.linalg.norm(errors[jump]) > 0.5 * dtheta


def test_estimate_and_covariance_stay_bounded_without_excitation():
    # 60 s at 4 ms of an arm at rest: regressors of sensor-noise size only (1e-6), λ = 0.995
    lam, n = 0.995, 15000
    rng = np.random.default_rng(4)
    theta0 = np.array([-1.5, 0.7, 1.0, 0.5])
    P0 = 1e-2 * np.eye(4)
    p_max = 1.0
    regularised = OnlineRls(theta0, P0, lam, max_covariance=p_max)
    plain = OnlineRls(theta0, P0, lam)
    worst = 0.0
    for k in range(n):
        phi = 1e-6 * rng.standard_normal(4)
        w = 1e-6 * rng.standard_normal()
        regularised.update_block(phi[None], np.array([w]))
        plain.update_block(phi[None], np.array([w]))
        if k % 100 == 0 or k == n - 1:
            worst = max(worst, np.linalg.eigvalsh(regularised.P).max())
    # R_t ≥ λ^t R_0 + (1 − λ^t) I/p_max ≥ I/max(p_max, ‖P0‖) after every sample: P ≤ p_max here
    assert worst <= p_max * (1 + 1e-9)
    assert np.all(np.linalg.eigvalsh(regularised.P) > 0)
    assert np.linalg.norm(regularised.theta - theta0) < 1e-3  # nothing informative arrived, nothing moved
    # plain exponential forgetting winds up: P grows as λ^−n ≈ e^75 (until rounding caps it)
    assert np.trace(plain.P) > 1e10 * np.trace(P0)


def test_regularised_forgetting_still_tracks_in_excited_directions():
    # with p_max large against the data's information, the jump test's bound holds as for plain forgetting
    lam, sigma, jump = 0.98, 0.02, 2000
    phi, y = _arx_data([-1.5, 0.7], [1.0, 0.5], [-1.2, 0.5], [0.8, 0.3], 4000, jump, sigma, seed=2)
    est = OnlineRls(np.zeros(4), 1e4 * np.eye(4), lam, max_covariance=1e3)
    for t in range(len(y)):
        est.update_block(phi[t : t + 1], y[t : t + 1])
    R = phi[jump:].T @ phi[jump:] / (len(y) - jump)
    noise = 5 * np.sqrt(sigma**2 * (1 - lam) / (1 + lam) * np.trace(np.linalg.inv(R)))
    assert np.linalg.norm(est.theta - np.array([-1.2, 0.5, 0.8, 0.3])) <= noise


def test_block_regressor_builds_the_differenced_arx_regressor():
    from flexid.ident.online import BlockRegressor

    s = ArxRegressor(na=2, nb=2, nk=1, integrators=2)
    blocks = BlockRegressor(s, 5)
    rng = np.random.default_rng(0)
    y = np.cumsum(np.cumsum(rng.standard_normal(12)))
    u = rng.standard_normal(12)
    w_ref = np.diff(np.concatenate([[0.0, 0.0], y]), n=2)  # rest before t = 0
    got = [blocks.rows(y[a:b], u[a:b]) for a, b in ((0, 5), (5, 12))]  # the second block is not 5 long
    for t in range(12):
        want = np.array([-(w_ref[t - 1] if t >= 1 else 0), -(w_ref[t - 2] if t >= 2 else 0),
                         u[t - 1] if t >= 1 else 0, u[t - 2] if t >= 2 else 0])
        np.testing.assert_allclose(np.concatenate([g[0] for g in got])[t], want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.concatenate([g[1] for g in got]), w_ref, rtol=0, atol=1e-12)


def test_mode_confidence_matches_finite_differences():
    Ts = 0.004
    f0, zeta = 13.25, 0.01
    s = complex(-zeta * 2 * np.pi * f0, 2 * np.pi * f0 * np.sqrt(1 - zeta**2))
    z = np.exp(s * Ts)
    a = np.real(np.poly([z, z.conjugate(), 0.5]))[1:]
    P = np.diag([1.0, 2.0, 0.5]) * 1e-8
    modes = modes_with_confidence(a, P, 1.0, Ts)
    # the damped frequency |Im s|/2π, as model.json reports modes (flexid.ident.arx.modal_frequencies)
    assert len(modes) == 1 and modes[0].frequency_hz == pytest.approx(f0 * np.sqrt(1 - zeta**2), rel=1e-9)
    # finite-difference gradient of the frequency in each coefficient
    g = []
    for k in range(3):
        da = np.zeros(3)
        da[k] = 1e-7
        fp = modes_with_confidence(a + da, P, 1.0, Ts)[0].frequency_hz
        fm = modes_with_confidence(a - da, P, 1.0, Ts)[0].frequency_hz
        g.append((fp - fm) / 2e-7)
    g = np.array(g)
    assert modes[0].std_hz == pytest.approx(np.sqrt(g @ P @ g), rel=1e-5)


def test_butterworth_prefilter_matches_scipy():
    from scipy.signal import butter, sosfilt

    from flexid.ident.online import SosFilter, butterworth_lowpass

    Ts = 0.004
    ours = butterworth_lowpass(4, 20.0, Ts)
    ref = butter(4, 20.0, fs=1 / Ts, output="sos")
    x = np.random.default_rng(5).standard_normal(500)
    f = SosFilter(ours)
    y = np.array([f(v) for v in x])
    # one filter, two factorisations into sections: the outputs agree to rounding (1e-12 of the peak)
    np.testing.assert_allclose(y, sosfilt(ref, x), rtol=0, atol=1e-12 * np.abs(y).max())
    # two signals at once (as the adapt loop filters w and u) = each alone
    x2 = np.random.default_rng(6).standard_normal(500)
    both = SosFilter(ours, signals=2)
    yy = np.array([both(np.array([a, b])) for a, b in zip(x, x2)])
    np.testing.assert_allclose(yy[:, 0], sosfilt(ref, x), rtol=0, atol=1e-12 * np.abs(y).max())
    np.testing.assert_allclose(yy[:, 1], sosfilt(ref, x2), rtol=0, atol=1e-12 * np.abs(yy[:, 1]).max())


def test_block_updates_equal_the_weighted_least_squares_of_all_rows():
    lam = 0.99
    phi, y = _arx_data([-1.5, 0.7], [1.0, 0.5], [-1.2, 0.5], [0.8, 0.3], 600, 300, 0.05, seed=3)
    blk = OnlineRls(*_ewls(phi[:20], y[:20], lam), lam)
    for a in range(20, 600, 50):  # the last block is 30 rows
        blk.update_block(phi[a : a + 50], y[a : a + 50])
    theta, P = _ewls(phi, y, lam)
    # two exact solutions of one least-squares problem (cond ~10): rounding only
    np.testing.assert_allclose(blk.theta, theta, rtol=0, atol=1e-9 * np.abs(theta).max())
    np.testing.assert_allclose(blk.P, P, rtol=1e-8, atol=0)


def test_block_regressor_equals_the_per_sample_filter_and_literal_regressor():
    from flexid.ident.online import BlockRegressor, SosFilter, butterworth_lowpass

    s = ArxRegressor(na=3, nb=4, nk=1, integrators=2)
    sos = butterworth_lowpass(4, 15.0, 0.004)
    rng = np.random.default_rng(8)
    y = np.cumsum(np.cumsum(rng.standard_normal(200)))
    u = rng.standard_normal(200)
    fw, fu = SosFilter(sos), SosFilter(sos)
    w_ref = [fw(w) for w in np.diff(np.concatenate([[0.0, 0.0], y]), n=2)]  # rest before t = 0
    rows_ref = arx_regressor_rows(w_ref, [fu(v) for v in u], s.na, s.nb, s.nk)
    blocks = BlockRegressor(s, 50, sos)
    got = [blocks.rows(y[a : a + 50], u[a : a + 50]) for a in range(0, 200, 50)]
    phi = np.concatenate([g[0] for g in got])
    w = np.concatenate([g[1] for g in got])
    # the lifted filter is the recursion's closed form: rounding of sums of ≤ 50 terms
    np.testing.assert_allclose(phi, np.array(rows_ref), rtol=0, atol=1e-12 * np.abs(rows_ref).max())
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-12 * np.abs(w_ref).max())


def test_butterworth_highpass_matches_scipy():
    from scipy.signal import butter, sosfilt

    from flexid.ident.online import SosFilter, butterworth_highpass

    ours = butterworth_highpass(2, 2.0, 0.004)
    ref = butter(2, 2.0, btype="highpass", fs=250.0, output="sos")
    x = np.random.default_rng(9).standard_normal(800) + 3.0  # with a constant: removed
    f = SosFilter(ours)
    y = np.array([f(v) for v in x])
    np.testing.assert_allclose(y, sosfilt(ref, x), rtol=0, atol=1e-12 * np.abs(y).max())
