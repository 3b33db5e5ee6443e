"""Input shapers (flexid.control.shaping) against the published closed forms, a direct evaluation of
the residual-vibration formula, root-found insensitivity bands, and a lightly damped mode driven
by a shaped step (closed form and scipy.signal.lsim)."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.optimize import brentq
from scipy.signal import lsim

from flexid.control.shaping import (
    SHAPERS,
    ShaperSettings,
    build_shaper,
    design_shaper,
    insensitivity_band,
)

F = 13.25  # Hz: the recommended beam's first mode


def _K_Td(f, z):
    return math.exp(-z * math.pi / math.sqrt(1 - z * z)), 1.0 / (f * math.sqrt(1 - z * z))


def direct_V(times, amps, f, z):
    """V(ω) = e^{−ζωt_N} |Σ A_i e^{(ζω + jω_d) t_i}| / Σ A_i, written out term by term (Singer & Seering 1990).

    (The sign of ζω in the exponent is the physical one: the same as |Σ A_i e^{(−ζω + jω_d)(t_N − t_i)}|,
    the decay from each impulse to the last; with ζ = 0 both spellings agree.)
    """
    w = 2 * math.pi * f
    wd = w * math.sqrt(1 - z * z)
    s = 0j
    for t, a in zip(times, amps):
        s += a * cmath.exp(complex(-z * w * (times[-1] - t), wd * t))
    return abs(s) / sum(amps)


# -- closed forms -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("zeta", [0.0, 0.01, 0.1])
def test_zv_zvd_zvdd_match_the_closed_forms(zeta):
    K, Td = _K_Td(F, zeta)
    expected = {
        "zv": ([0, Td / 2], [1 / (1 + K), K / (1 + K)]),
        "zvd": ([0, Td / 2, Td], [1 / (1 + K) ** 2, 2 * K / (1 + K) ** 2, K * K / (1 + K) ** 2]),
        "zvdd": ([0, Td / 2, Td, 1.5 * Td], [1 / (1 + K) ** 3, 3 * K / (1 + K) ** 3, 3 * K * K / (1 + K) ** 3,
                                               K**3 / (1 + K) ** 3]),
    }
    for kind, (t, a) in expected.items():
        s = design_shaper([kind], [F], [zeta])
        np.testing.assert_allclose(s.times, t, rtol=1e-14, atol=1e-15)  # formulas: rounding only
        np.testing.assert_allclose(s.amplitudes, a, rtol=1e-14)
        assert s.amplitudes.sum() == pytest.approx(1.0, abs=1e-15)


def test_ei_matches_the_exact_undamped_form_within_the_fits_error():
    V = 0.05
    s = design_shaper(["ei"], [F], [0.0], tolerance=V)
    Td = 1 / F
    # the published damped fit at ζ = 0 differs from the exact undamped form by its own coefficients'
    # rounding: at V = 0.05 A1 by 3.4e-4, A3 by 2.7e-4, A2 = 1 − A1 − A3 by their sum 6.1e-4 (t2: 0.4999 vs 0.5)
    np.testing.assert_allclose(s.amplitudes, [(1 + V) / 4, (1 - V) / 2, (1 + V) / 4], atol=6.5e-4)
    np.testing.assert_allclose(s.times, [0, Td / 2, Td], atol=1.1e-4 * Td)


def test_ei_damped_matches_the_published_fit():
    V, z = 0.05, 0.02
    _, Td = _K_Td(F, z)
    a1 = 0.24968 + 0.24961 * V + (0.80008 + 1.23328 * V) * z + (0.49599 + 3.17316 * V) * z**2
    a3 = 0.25149 + 0.21474 * V + (-0.83249 + 1.41498 * V) * z + (0.85181 - 4.90094 * V) * z**2
    t2 = 0.4999 + (0.46159 + 8.57843 * V) * V * z + (4.26169 - 108.644 * V) * V * z**2 + (1.75601 + 336.989 * V) * V * z**3
    s = design_shaper(["ei"], [F], [z], tolerance=V)
    np.testing.assert_allclose(s.amplitudes, [a1, 1 - a1 - a3, a3], rtol=1e-13)
    np.testing.assert_allclose(s.times, [0, t2 * Td, Td], rtol=1e-13)
    # the fit does what EI promises: V at the design frequency within 2 % of the limit
    assert abs(direct_V(s.times, s.amplitudes, F, z) - V) < 0.02 * V


def test_convolution_is_every_pair_of_impulses():
    a = design_shaper(["zv"], [F], [0.01])
    b = design_shaper(["zvd"], [34.8], [0.01])
    ab = design_shaper(["zv", "zvd"], [F, 34.8], [0.01, 0.01])
    t = sorted((ta + tb, aa * ab_) for ta, aa in zip(a.times, a.amplitudes) for tb, ab_ in zip(b.times, b.amplitudes))
    np.testing.assert_allclose(ab.times, [x for x, _ in t], rtol=1e-14)
    np.testing.assert_allclose(ab.amplitudes, [y for _, y in t], rtol=1e-13)
    assert ab.duration == pytest.approx(a.duration + b.duration, rel=1e-14)
    # a shaper of two modes cancels both
    for f in (F, 34.8):
        assert direct_V(ab.times, ab.amplitudes, f, 0.01) < 1e-9


# -- sensitivity curves -----------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["zv", "zvd", "zvdd", "ei"])
@pytest.mark.parametrize("zeta", [0.0, 0.01])
def test_sensitivity_curve_matches_a_direct_evaluation(kind, zeta):
    s = design_shaper([kind], [F], [zeta])
    ratios = np.linspace(0.5, 1.5, 41)
    got = s.sensitivity(ratios)
    want = [direct_V(list(s.times), list(s.amplitudes), r * F, zeta) for r in ratios]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


def _root_band(s, level=0.05):
    """Edges of the V ≤ level band around ratio 1 by root finding on the direct formula."""
    f = lambda r: direct_V(list(s.times), list(s.amplitudes), r * F, 0.0) - level  # noqa: E731
    grid = np.linspace(1.0, 1.5, 2001)
    vals = np.array([f(r) for r in grid])
    hi_i = np.flatnonzero((vals[:-1] <= 1e-12) & (vals[1:] > 0))[0]  # last crossing out of the band going up
    hi = brentq(f, grid[hi_i], grid[hi_i + 1], xtol=1e-12)
    grid = np.linspace(1.0, 0.5, 2001)
    vals = np.array([f(r) for r in grid])
    lo_i = np.flatnonzero((vals[:-1] <= 1e-12) & (vals[1:] > 0))[0]
    lo = brentq(f, grid[lo_i + 1], grid[lo_i], xtol=1e-12)
    return lo, hi


@pytest.mark.parametrize("kind, half_width, tol", [("zv", 0.032, 5e-4), ("zvd", 0.144, 5e-4), ("ei", 0.20, 2e-3)])
def test_undamped_insensitivity_bands_at_5_percent(kind, half_width, tol):
    s = design_shaper([kind], [F], [0.0], tolerance=0.05)
    lo, hi = _root_band(s)
    # the literature's figures to their printed precision (±0.05 % of the ratio); EI by its damped fit,
    # whose t2 = 0.4999 T_d (not 0.5) at ζ = 0 moves the edges by 1.4e-3: ±0.2 %
    assert 1 - lo == pytest.approx(half_width, abs=tol)
    assert hi - 1 == pytest.approx(half_width, abs=tol)
    # flexid's band on a grid agrees with the roots within the grid's spacing
    r = np.linspace(0.5, 1.5, 10001)
    blo, bhi = insensitivity_band(r, s.sensitivity(r), 0.05)
    assert blo == pytest.approx(lo, abs=1e-4) and bhi == pytest.approx(hi, abs=1e-4)


def test_exact_undamped_ei_band_is_20_percent():
    V = 0.05
    Td = 1 / F

    class Exact:
        times = np.array([0, Td / 2, Td])
        amplitudes = np.array([(1 + V) / 4, (1 - V) / 2, (1 + V) / 4])

    lo, hi = _root_band(Exact)
    assert 1 - lo == pytest.approx(0.20, abs=5e-4) and hi - 1 == pytest.approx(0.20, abs=5e-4)


def test_undamped_zv_is_zero_at_the_design_frequency():
    s = design_shaper(["zv"], [F], [0.0])
    assert direct_V(list(s.times), list(s.amplitudes), F, 0.0) < 1e-15
    assert float(s.sensitivity([1.0])[0]) < 1e-15


# -- a lightly damped mode driven by a shaped step ---------------------------------------------------------

def _step(t, f, z):
    """Unit step response of ω²/(s² + 2ζωs + ω²), closed form; 0 for t < 0."""
    w = 2 * np.pi * f
    wd = w * np.sqrt(1 - z * z)
    y = 1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z) * np.sin(wd * t))
    return np.where(t >= 0, y, 0.0)


@pytest.mark.parametrize("kind", ["zv", "zvd", "zvdd"])
def test_shaped_step_leaves_no_residual_on_one_lightly_damped_mode(kind):
    z = 0.01
    s = design_shaper([kind], [F], [z])
    t = np.linspace(s.duration, s.duration + 2.0, 20001)
    shaped = sum(a * _step(t - ti, F, z) for ti, a in zip(s.times, s.amplitudes))
    unshaped = _step(t, F, z)
    res_s, res_u = np.max(np.abs(shaped - 1)), np.max(np.abs(unshaped - 1))
    assert res_s < 1e-6 * res_u  # exact times: only rounding is left (measured ~1e-13)


def test_shaped_step_on_a_grid_through_lsim():
    """The grid shaper applied to a sampled step, through scipy's lsim, at a frequency whose half period
    is a whole number of samples (exact times): residual < 1e-6 of the unshaped."""
    z = 0.01
    dt = 1e-4
    # choose f so that T_d/2 = 400 dt exactly
    f = 1.0 / (800 * dt * math.sqrt(1 - z * z))
    s = design_shaper(["zvd"], [f], [z]).on_grid(dt, "round")
    assert list(s.samples) == [0, 400, 800]
    n = 30000
    t = np.arange(n) * dt
    u = np.ones(n)
    u[0] = 0.0  # lsim interpolates linearly: every step of the shaped input a one-sample ramp alike
    w = 2 * np.pi * f
    sys = ([w * w], [1, 2 * z * w, w * w])
    _, y_u, _ = lsim(sys, u, t)
    _, y_s, _ = lsim(sys, s.apply(u), t)
    after = t >= s.duration + dt
    assert np.max(np.abs(y_s[after] - 1)) < 1e-6 * np.max(np.abs(y_u[after] - 1))


# -- the grid ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("timing", ["split", "round"])
def test_grid_shaper_keeps_unit_area_and_reports_its_residual(timing):
    s = design_shaper(["zvd", "zv", "zv"], [13.25, 34.82, 63.52], [0.01, 0.01, 0.014])
    g = s.on_grid(0.004, timing)
    assert g.amplitudes.sum() == pytest.approx(1.0, abs=1e-15)
    assert (g.amplitudes > 0).all() and (np.diff(g.samples) > 0).all() and g.samples[0] == 0
    # the stated effect of the move is (S1) on the moved impulses
    for (_, f, z), v in zip(s.modes, g.residuals()):
        assert v == pytest.approx(direct_V(list(g.times), list(g.amplitudes), f, z), rel=1e-12)
    if timing == "split":  # area and first moment (mean delay) of every impulse are kept
        assert float(g.times @ g.amplitudes) == pytest.approx(float(s.times @ s.amplitudes), rel=1e-12)
    levels = g.step_levels(40)
    assert levels[-1] == 1.0 and np.all(np.diff(levels) >= 0)


def test_grid_split_beats_rounding_on_the_first_mode_at_4_ms():
    s = design_shaper(["zvd"], [13.25], [0.01])
    split, rounded = s.on_grid(0.004, "split").residuals()[0], s.on_grid(0.004, "round").residuals()[0]
    assert split < rounded


# -- settings and bad input -------------------------------------------------------------------------------

def test_registry_holds_the_four_kinds():
    assert set(SHAPERS.names()) >= {"zv", "zvd", "zvdd", "ei"}


@pytest.mark.parametrize("bad, key", [
    ({"kinds": ["ei"], "modes": [1], "tolerance": 0.0}, "tolerance"),
    ({"kinds": ["ei"], "modes": [1], "tolerance": 1.0}, "tolerance"),
    ({"kinds": ["zz"], "modes": [1]}, "kinds"),
    ({"kinds": ["zv"], "modes": [1, 2]}, "one kind per mode"),
    ({"kinds": ["zv"], "modes": [0]}, "modes"),
    ({"kinds": ["zv"], "modes": [1], "frequencies_hz": [3.0]}, "either modes"),
    ({"kinds": ["zv"], "frequencies_hz": [3.0], "damping": 1.2}, "damping"),
])
def test_shaper_settings_refuse_bad_input(bad, key):
    with pytest.raises(ValidationError, match=key):
        ShaperSettings(**bad)


MODES = [{"frequency_hz": 13.25, "damping_ratio": 0.01}, {"frequency_hz": 34.8, "damping_ratio": 0.01}]


def test_build_shaper_names_the_key_for_a_missing_mode():
    with pytest.raises(ValueError, match=r"tune\.shaper\.modes: mode 3 is not in model\.json, which lists 2"):
        build_shaper(ShaperSettings(kinds=["zv"], modes=[3]), MODES, 0.004, "tune.shaper")


def test_build_shaper_refuses_a_frequency_above_nyquist():
    with pytest.raises(ValueError, match=r"tune\.shaper\.frequencies_hz: 130 Hz .* Nyquist frequency 125 Hz"):
        build_shaper(ShaperSettings(kinds=["zv"], frequencies_hz=[130.0]), MODES, 0.004, "tune.shaper")


def test_build_shaper_refuses_impulses_past_the_horizon():
    with pytest.raises(ValueError, match=r"tune\.shaper: the shaper lasts .* does not fit"):
        build_shaper(ShaperSettings(kinds=["zvd"], modes=[1]), MODES, 0.004, "tune.shaper", horizon_samples=10)


def test_build_shaper_uses_the_identified_modes_sorted_by_frequency():
    modes = list(reversed(MODES))
    g = build_shaper(ShaperSettings(kinds=["zv", "zv"], modes=[1, 2]), modes, 2e-5, "tune.shaper")
    assert [m[1] for m in g.design.modes] == [13.25, 34.8]
