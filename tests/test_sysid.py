"""Validation metrics, residual tests, decimation and FRF estimation against independent references."""

import numpy as np
import pytest
import scipy.signal

from flexid.errors import DataError
from flexid.ident import validation as sysid
from flexid.ident.arx import ArxModel, simulate
from flexid.ident.workflow import prepare, sweep, validate

# --------------------------------------------------------------------------- fit %, AIC, FPE


def test_fit_aic_fpe_reproduce_hand_computed_values():
    y = np.array([1.0, 2.0, 3.0, 4.0])
    y_hat = np.array([1.1, 1.9, 3.2, 3.8])
    # ‖y − ŷ‖ = √0.1, ‖y − ȳ‖ = √5  ->  100 (1 − √(0.1/5)) = 85.857864...
    assert sysid.fit_percent(y, y_hat) == pytest.approx(85.85786437626905, rel=1e-12)
    e = y - y_hat
    # V = 0.1/4 = 0.025, d = 2, N = 4
    assert sysid.loss(e) == pytest.approx(0.025, rel=1e-12)
    assert sysid.aic(e, 2) == pytest.approx(np.log(0.025) + 1.0, rel=1e-12)  # −2.688879...
    assert sysid.aic(e, 2) == pytest.approx(-2.6888794541139363, rel=1e-12)
    assert sysid.fpe(e, 2) == pytest.approx(0.075, rel=1e-12)  # 0.025 · 1.5 / 0.5
    assert sysid.mse(y, y_hat) == pytest.approx(0.025, rel=1e-12)


def test_aic_fpe_match_matlab_documented_example():
    # MATLAB's aic page (tfest on iddata1, N = 300): LossFcn 1.6575, FPE 1.7252, nAIC 0.5453,
    # AIC 1.0150e+03, mutually consistent with d = 6 parameters. Four printed digits, so
    # compare to half a unit of the last printed digit.
    n, d, v = 300, 6, 1.6575
    e = np.sqrt(v) * np.where(np.arange(n) % 2, 1.0, -1.0)
    assert sysid.fpe(e, d) == pytest.approx(1.7252, abs=5e-5)
    assert sysid.aic(e, d) == pytest.approx(0.5453, abs=5e-5)
    assert sysid.aic_raw(e, d) == pytest.approx(1.0150e3, abs=0.05e1)


def test_metrics_of_diverged_predictions_are_infinite_not_nan():
    y = np.arange(5.0)
    bad = np.array([0, 1, np.inf, 3, 4.0])
    assert sysid.mse(y, bad) == np.inf
    assert sysid.fit_percent(y, bad) == -np.inf
    assert sysid.aic(bad, 1) == np.inf and sysid.fpe(bad, 1) == np.inf


# --------------------------------------------------------------------------- residual tests


def test_whiteness_test_is_calibrated_on_white_noise_and_rejects_ar1():
    runs = 200
    rejected_white = 0
    rejected_ar = 0
    for seed in range(runs):
        rng = np.random.default_rng(seed)
        e = rng.standard_normal(1000)
        rejected_white += not sysid.whiteness(e).passed
        ar = scipy.signal.lfilter([1.0], [1.0, -0.5], e)
        rejected_ar += not sysid.whiteness(ar).passed
    # level 5 %: over 200 independent series the rejection count is Binomial(200, 0.05),
    # 10 ± 3.1; [2, 20] is a ±3σ band (Ljung–Box is slightly conservative at N = 1000)
    assert 2 <= rejected_white <= 20, rejected_white
    # AR(1) with pole 0.5: r(1) ≈ 0.5 against a band of 0.062, so every series is rejected
    assert rejected_ar == runs


def test_whiteness_band_and_lag_one_value():
    rng = np.random.default_rng(1)
    e = rng.standard_normal(5000)
    ar = scipy.signal.lfilter([1.0], [1.0, -0.8], e)
    test = sysid.whiteness(ar, max_lag=10)
    assert test.lags.tolist() == list(range(11))
    assert test.values[0] == pytest.approx(1.0)
    # AR(1) autocorrelation at lag k is 0.8^k; the sample value is within a few 1/√N of it
    np.testing.assert_allclose(test.values[1:4], 0.8 ** np.arange(1, 4), atol=0.05)
    assert test.bound == pytest.approx(1.96 / np.sqrt(5000))
    assert test.fraction_outside == 1.0
    # independent reference for the correlation: numpy.correlate
    x = ar - ar.mean()
    ref = np.correlate(x, x, "full")[x.size - 1 : x.size + 10] / (x @ x)
    np.testing.assert_allclose(test.values, ref, rtol=1e-10, atol=1e-12)


def test_cross_correlation_detects_input_left_in_the_residual():
    rng = np.random.default_rng(2)
    u = rng.standard_normal(4000)
    e = rng.standard_normal(4000)
    assert sysid.cross_correlation(e, u).passed
    leaked = e + 0.3 * np.roll(u, 3)  # the residual still contains u(t−3)
    test = sysid.cross_correlation(leaked, u)
    assert not test.passed
    k = int(test.lags[np.argmax(np.abs(test.values))])
    assert k == 3
    # independent reference: numpy.correlate at lag 3
    x, z = leaked - leaked.mean(), u - u.mean()
    ref = np.sum(x[3:] * z[:-3]) / np.sqrt((x @ x) * (z @ z))
    assert test.values[test.lags == 3][0] == pytest.approx(ref, rel=1e-10)
    # every lag, negative ones included, against numpy.correlate: r(k) = Σ ε(t+k) u(t), so a
    # residual holding u(t+3) peaks at k = −3
    ahead = e + 0.3 * np.roll(u, -3)
    test = sysid.cross_correlation(ahead, u)
    assert int(test.lags[np.argmax(np.abs(test.values))]) == -3
    x = ahead - ahead.mean()
    full = np.correlate(x, z, "full") / np.sqrt((x @ x) * (z @ z))  # index n − 1 + k holds lag k
    np.testing.assert_allclose(test.values, full[x.size - 1 - 25 : x.size + 25], rtol=1e-10, atol=1e-13)
    # a constant input (the paper's validation half, after the manoeuvre) leaves the test undefined
    undefined = sysid.cross_correlation(e, np.zeros(4000))
    assert undefined.passed is None and np.isnan(undefined.p_value)


# --------------------------------------------------------------------------- decimation, spectra


@pytest.mark.parametrize("q", [2, 5, 10])
def test_decimation_matches_scipy_decimate_away_from_the_ends(q):
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.standard_normal(5000)) * 0.01 + np.sin(np.arange(5000) * 0.01)
    ours = sysid.decimate(x, q)
    ref = scipy.signal.decimate(x, q, ftype="fir", zero_phase=True)
    assert ours.size == ref.size
    edge = 20  # the (20q + 1)-tap filter reaches 10 output samples into each end; padding differs there
    np.testing.assert_allclose(ours[edge:-edge], ref[edge:-edge], rtol=1e-10, atol=1e-12)


def test_decimation_keeps_in_band_tones_and_removes_aliases():
    ts, q = 2e-5, 50  # 20 µs -> 1 ms, new Nyquist 500 Hz
    t = np.arange(100_000) * ts
    low = np.sin(2 * np.pi * 47.0 * t + 0.3)
    high = np.sin(2 * np.pi * 1730.0 * t)  # would alias to 270 Hz
    out = sysid.decimate(low + high, q)
    td = t[::q]
    mid = slice(50, -50)
    # zero phase and unit gain at 47 Hz (0.09 of the new Nyquist, deep in the pass band):
    # Hamming FIR pass-band ripple is ~1e-3; the 1730 Hz tone is attenuated by > 50 dB
    np.testing.assert_allclose(out[mid], np.sin(2 * np.pi * 47.0 * td[mid] + 0.3), atol=5e-3)
    alias = sysid.decimate(high, q)
    assert np.max(np.abs(alias[mid])) < 10 ** (-50 / 20)


def test_decimation_does_not_ring_at_a_record_that_ends_away_from_zero():
    x = np.concatenate([np.zeros(1000), np.linspace(0, 1, 1000), np.ones(3000)])
    out = sysid.decimate(x, 25)
    # the end is a constant 1; scipy.signal.decimate's zero padding distorts it by ~9 %
    np.testing.assert_allclose(out[-5:], 1.0, atol=1e-3)
    assert abs(scipy.signal.decimate(x, 25, ftype="fir")[-1] - 1.0) > 0.05


def test_empirical_frf_matches_a_known_system():
    rng = np.random.default_rng(4)
    model = ArxModel([-1.6, 0.9], [0.5, 0.25], 1e-3)
    u = rng.standard_normal(2**16)
    y = simulate(model, u)
    f, h, coh = sysid.empirical_frf(u, y, 1e-3, nperseg=4096)
    g = model.frequency_response(f)
    band = (f > 5) & (f < 450)
    # noise-free: H1 is biased only by window leakage around the resonance (|pole| = 0.95,
    # a -3 dB width of ~8 Hz against 0.24 Hz bins), so the median error is well below 1 %
    rel = np.abs(h[band] - g[band]) / np.abs(g[band])
    assert np.median(rel) < 0.01
    assert np.min(coh[band]) > 0.95


# --------------------------------------------------------------------------- data checks


def test_prepare_refuses_bad_data_with_clear_messages():
    u = np.ones(1000)
    u[:500] = -1
    y = np.sin(np.arange(1000) * 0.1)
    bad = y.copy()
    bad[123] = np.nan
    with pytest.raises(DataError, match=r"tip has 1 non-finite .* sample 123"):
        prepare(u, bad, 0.01, output_name="tip")
    with pytest.raises(DataError, match=r"torque is constant"):
        prepare(np.full(1000, 0.3), y, 0.01, input_name="torque")
    with pytest.raises(DataError, match=r"too few samples for order 30"):
        prepare(u, y, 0.01, max_order=30)


def test_prepare_normalises_into_unit_range_and_splits():
    rng = np.random.default_rng(5)
    u, y = 3 * rng.standard_normal(1001), 0.02 * rng.standard_normal(1001)
    d = prepare(u, y, 0.01, split=0.5, max_order=2)
    assert d.n_estimation == 500 and d.n_validation == 501
    assert np.max(np.abs(d.u)) == 1.0 and np.max(np.abs(d.y)) == 1.0
    np.testing.assert_allclose(d.u * d.u_scale, u, rtol=1e-15)
    raw = prepare(u, y, 0.01, normalize=False)
    assert raw.u_scale == raw.y_scale == 1.0


def test_unstable_model_is_reported_not_raised():
    rng = np.random.default_rng(6)
    true = ArxModel([-1.5, 0.7], [1.0, 0.5], 0.01)
    u = rng.standard_normal(4000)
    d = prepare(u, simulate(true, u), 0.01)
    unstable = ArxModel([-2.2, 1.1], [1.0, 0.5], d.sample_time)  # poles 1.1 ± 0.3j
    out = validate(d, unstable)
    assert out["mse_simulation"] == np.inf and out["fit_percent"] == -np.inf
    assert not out["stable"] and out["diverged"]
    assert any("diverges" in w for w in out["warnings"])
    assert np.isfinite(out["mse_one_step"])


def test_sweep_recovers_the_true_order_on_noisy_data():
    rng = np.random.default_rng(7)
    true = ArxModel([-1.5, 0.7], [1.0, 0.5], 0.01)
    n = 6000
    u = rng.standard_normal(n)
    e = 0.05 * rng.standard_normal(n)
    y = simulate(true, u) + simulate(ArxModel(true.a, [1.0], 0.01, nk=0), e)
    d = prepare(u, y, 0.01, max_order=4)
    s = sweep(d, [1, 2, 3, 4], select="aic")
    assert s.best_fit.order == 2
    phys = s.best_fit.model.scaled(d.u_scale, d.y_scale)
    # 3000 estimation samples, noise 0.05: parameter std ≈ 0.05/√3000 ≈ 1e-3
    np.testing.assert_allclose(phys.theta, true.theta, atol=5e-3)
    assert s.best_fit.whiteness.passed and s.best_fit.cross_correlation.passed
    assert not s.fits[0].whiteness.passed  # order 1 leaves structure in the residual


@pytest.mark.parametrize("n, nperseg", [(5000, 512), (3001, 255)])  # even and odd segments, a partial last one
def test_welch_spectra_equal_scipy_signal(n, nperseg):
    # the in-house Welch estimates against scipy.signal.welch / csd / coherence with the same
    # defaults (periodic Hann, 50 % overlap, constant detrend, one-sided density): only the FFTs'
    # rounding separates them, 1e-10 relative of the largest value
    rng = np.random.default_rng(8)
    u = rng.standard_normal(n)
    y = scipy.signal.lfilter([0.0, 0.4, 0.2], [1.0, -1.2, 0.5], u) + 0.1 * rng.standard_normal(n)
    Ts = 2e-3
    f, pxx = sysid.spectrum(u, Ts, nperseg=nperseg)
    f_ref, p_ref = scipy.signal.welch(u, fs=1 / Ts, nperseg=nperseg)
    np.testing.assert_allclose(f, f_ref, rtol=1e-14)
    np.testing.assert_allclose(pxx, p_ref, rtol=0, atol=1e-10 * p_ref.max())
    f, h, coh = sysid.empirical_frf(u, y, Ts, nperseg=nperseg)
    _, suy = scipy.signal.csd(u, y, fs=1 / Ts, nperseg=nperseg)
    _, c_ref = scipy.signal.coherence(u, y, fs=1 / Ts, nperseg=nperseg)
    h_ref = suy / p_ref
    np.testing.assert_allclose(h, h_ref, rtol=0, atol=1e-10 * np.abs(h_ref).max())
    np.testing.assert_allclose(coh, c_ref, rtol=0, atol=1e-10)


def test_cross_correlation_fields_against_a_literal_computation():
    # every lag by a plain sum, the band, the fraction outside it, N Σ r² and its χ²(2M+1) p-value
    # (scipy.stats), for the leaked residual of the test above and for a shorter record (M = N // 4)
    from scipy.stats import chi2

    rng = np.random.default_rng(2)
    for n, max_lag in ((4000, 25), (40, 25)):
        u = rng.standard_normal(n)
        e = rng.standard_normal(n) + 0.3 * np.roll(u, 3)
        t = sysid.cross_correlation(e, u, max_lag=max_lag)
        m = min(max_lag, n // 4)
        x, z = e - e.mean(), u - u.mean()
        scale = np.sqrt((x @ x) * (z @ z))
        r = np.array([np.sum(x[k:] * z[: n - k]) if k >= 0 else np.sum(x[: n + k] * z[-k:]) for k in range(-m, m + 1)]) / scale
        assert t.lags.tolist() == list(range(-m, m + 1))
        np.testing.assert_allclose(t.values, r, rtol=0, atol=1e-12)
        assert t.bound == pytest.approx(1.96 / np.sqrt(n), rel=1e-15)
        assert t.fraction_outside == np.mean(np.abs(r) > 1.96 / np.sqrt(n))
        assert t.statistic == pytest.approx(n * np.sum(r**2), rel=1e-10)
        assert t.p_value == pytest.approx(chi2.sf(n * np.sum(r**2), 2 * m + 1), rel=1e-8, abs=1e-300)
        assert t.passed == (t.p_value >= 0.05)
    # the undefined case (a constant input) reports the band and nothing outside it
    undefined = sysid.cross_correlation(np.ones(100) + rng.standard_normal(100), np.zeros(100))
    assert undefined.bound == pytest.approx(0.196) and undefined.fraction_outside == 0.0
    assert np.isnan(undefined.statistic) and undefined.values.tolist() == [0.0] * 51
