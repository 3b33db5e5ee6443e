"""Model uncertainty for a recording: the parameter covariance, the sampler, and the perturbed modes.

References: σ̂²(ΦᵀΦ)⁻¹ written out with numpy's inverse of the normal matrix (the textbook formula);
an ARX record made by a literal difference-equation loop; pole frequencies and damping from
``np.roots``. The sampler's sample covariance is compared with the covariance it draws from at
N = 10 000 to 1e-2 (relative Frobenius norm; the Sobol' points converge faster than N^-1/2, which
alone would give ≈1.4e-2).
"""

from __future__ import annotations

import numpy as np

from flexid.ident.uncertainty import (
    model_samples,
    parameter_covariance,
    perturbed_modes,
    sample_parameters,
)


def _regression(noise: float, n: int = 3000, seed: int = 4):
    rng = np.random.default_rng(seed)
    phi = rng.standard_normal((n, 4)) @ np.array([[1, 0.5, 0, 0], [0, 1, 0.2, 0], [0, 0, 1, 0.9], [0, 0, 0, 0.3]])
    theta = np.array([0.5, -0.2, 1.5, 0.7])
    w = phi @ theta + noise * rng.standard_normal(n)
    est = np.linalg.lstsq(phi, w, rcond=None)[0]
    return phi, w, est


def test_covariance_is_sigma2_times_the_inverse_normal_matrix():
    phi, w, est = _regression(0.1)
    e = w - phi @ est
    cov, s2 = parameter_covariance(phi, e)
    ref_s2 = float(e @ e) / (phi.shape[0] - phi.shape[1])
    np.testing.assert_allclose(s2, ref_s2, rtol=1e-12)
    np.testing.assert_allclose(cov, ref_s2 * np.linalg.inv(phi.T @ phi), rtol=1e-9, atol=0)


def test_sample_covariance_converges_to_the_parameter_covariance():
    phi, w, est = _regression(0.1)
    cov, _ = parameter_covariance(phi, w - phi @ est)
    draws = sample_parameters(est, cov, 10_000, np.random.default_rng(7))
    assert draws.shape == (10_000, 4)
    S = np.cov(draws, rowvar=False)
    assert np.linalg.norm(S - cov) / np.linalg.norm(cov) < 1e-2
    np.testing.assert_allclose(draws.mean(axis=0), est, atol=0.05 * np.sqrt(np.diag(cov)).max())


def test_the_same_seed_draws_the_same_samples():
    phi, w, est = _regression(0.1)
    cov, _ = parameter_covariance(phi, w - phi @ est)
    a = sample_parameters(est, cov, 20, np.random.default_rng(3))
    b = sample_parameters(est, cov, 20, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, sample_parameters(est, cov, 20, np.random.default_rng(4)))


def test_noise_free_arx_data_give_samples_equal_to_the_estimate():
    a_true, b_true = np.array([-1.5, 0.7]), np.array([0.2, 0.1])
    rng = np.random.default_rng(1)
    u = rng.standard_normal(2000)
    y = np.zeros_like(u)
    for k in range(2, u.size):  # y(k) = −a1 y(k−1) − a2 y(k−2) + b1 u(k−1) + b2 u(k−2)
        y[k] = -a_true[0] * y[k - 1] - a_true[1] * y[k - 2] + b_true[0] * u[k - 1] + b_true[1] * u[k - 2]
    phi = np.column_stack([-y[1:-1], -y[:-2], u[1:-1], u[:-2]])
    target = y[2:]
    est = np.linalg.lstsq(phi, target, rcond=None)[0]
    cov, s2 = parameter_covariance(phi, target - phi @ est)
    assert s2 < 1e-28
    for a_i, b_i in model_samples(est[:2], est[2:], cov, 0, 25, np.random.default_rng(9)):
        np.testing.assert_allclose(a_i, est[:2], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(b_i, est[2:], rtol=1e-9, atol=1e-12)
    exact = model_samples(est[:2], est[2:], np.zeros((4, 4)), 0, 5, np.random.default_rng(9))
    assert all(np.array_equal(a_i, est[:2]) and np.array_equal(b_i, est[2:]) for a_i, b_i in exact)


def test_model_samples_expand_the_integrators():
    cov = np.diag([1e-6, 1e-6, 1e-6])
    (a, b), = model_samples(np.array([-0.5]), np.array([0.1, 0.2]), cov, 1, 1, np.random.default_rng(0))
    assert a.size == 2 and b.size == 2
    np.testing.assert_allclose(np.polyval(np.concatenate([[1.0], a]), 1.0), 0.0, atol=1e-15)  # A(z = 1) = 0


def _modes(a, Ts):
    p = np.roots(np.concatenate([[1.0], a]))
    s = np.log(p[p.imag > 1e-9]) / Ts
    return sorted(zip(np.abs(s) / (2 * np.pi), -s.real / np.abs(s)))


def test_perturbed_modes_move_frequency_and_damping_only():
    Ts = 0.001
    pair = lambda f, z: np.exp((-z * 2 * np.pi * f + 1j * 2 * np.pi * f * np.sqrt(1 - z * z)) * Ts)  # noqa: E731
    poles = [pair(13.0, 0.02), pair(41.0, 0.01)]
    A = np.array([1.0])
    for p in poles:
        A = np.convolve(A, [1.0, -2 * p.real, abs(p) ** 2])
    A = np.convolve(A, [1.0, -0.9])  # a real pole that must stay
    b = np.array([0.3, 0.1])
    out = perturbed_modes(A[1:], b, Ts, 0.1, 2.0)
    assert len(out) == 4
    for label, a, b2 in out:
        sf = 0.9 if "f-" in label else 1.1
        sd = 0.5 if "zeta/" in label else 2.0
        got = _modes(a, Ts)
        np.testing.assert_allclose([f for f, _ in got], [13.0 * sf, 41.0 * sf], rtol=1e-9)
        np.testing.assert_allclose([z for _, z in got], [0.02 * sd, 0.01 * sd], rtol=1e-7)
        real = np.roots(np.concatenate([[1.0], a]))
        assert np.min(np.abs(real - 0.9)) < 1e-9
        np.testing.assert_array_equal(b2, b)


def test_model_modes_of_a_model_without_a_lightly_damped_mode_are_warned_about():
    """The 4 model_modes models of a model with real poles only (or with frequency_percent 0 and damping_factor 1)
    are the model itself: tune says so instead of tuning on 4 copies as if they were robustness."""
    from flexid.control.tuning import _idle_mode_models
    from flexid.ident.uncertainty import perturbed_modes

    b = np.array([0.1, 0.05])
    real = np.poly([0.2, 0.3])[1:]  # two real poles: no mode
    r, theta = 0.999, 2 * np.pi * 5 * 0.002  # a 5 Hz pair, ζ ≈ 0.016 at Ts = 2 ms
    resonant = np.poly([r * np.exp(1j * theta), r * np.exp(-1j * theta)]).real[1:]
    for a, fraction, factor, idle in ((real, 0.1, 2.0, True), (resonant, 0.1, 2.0, False), (resonant, 0.0, 1.0, True)):
        moved = [(f"model_modes:{lab}", a_i, b_i) for lab, a_i, b_i in perturbed_modes(a, b, 0.002, fraction, factor)]
        warned = _idle_mode_models(moved, a)
        assert bool(warned) == idle, (a, fraction, factor, warned)
        if idle:
            assert "model_modes: its 4 models equal the tuned model" in warned[0]
    assert _idle_mode_models([("model_sample:0", real, b)], real) == []  # samples are not model_modes
