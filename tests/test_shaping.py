"""Input shapers (flexid.control.shaping) against the published closed forms, a direct evaluation of
the residual-vibration formula, root-found insensitivity bands, and a lightly damped mode driven
by a shaped step (closed form and scipy.signal.lsim)."""

from __future__ import annotations

import cmath
import json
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
from tests.small_config import SMALL_REST, flexid_cli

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
    ({"kinds": ["lp"], "modes": [1]}, "bands: the lp shaper needs"),
    ({"kinds": ["lp", "zv"], "modes": [1, 2], "bands": [[0.9, 1.1]]}, "one band per kind"),
    ({"kinds": ["lp"], "modes": [1], "bands": [[1.1, 0.9]]}, "bands"),
    ({"kinds": ["lp"], "modes": [1], "bands": [[0.0, 1.0]]}, "bands"),
    ({"kinds": ["lp"], "modes": [1], "bands": [[0.9]]}, "bands"),
    # wider than 0.5-2: the lp design would run for minutes (a hostile [0.01, 100] ran past 8 min)
    ({"kinds": ["lp"], "modes": [1], "bands": [[0.01, 100.0]]}, r"0\.5 ≤ low ≤ high ≤ 2"),
    ({"kinds": ["lp"], "modes": [1], "bands": [[0.49, 1.0]]}, r"0\.5 ≤ low ≤ high ≤ 2"),
    ({"kinds": ["lp"], "modes": [1], "bands": [[1.0, 2.01]]}, r"0\.5 ≤ low ≤ high ≤ 2"),
])
def test_shaper_settings_refuse_bad_input(bad, key):
    with pytest.raises(ValidationError, match=key):
        ShaperSettings(**bad)


MODES = [{"frequency_hz": 13.25, "damping_ratio": 0.01}, {"frequency_hz": 34.8, "damping_ratio": 0.01}]


# -- the minimum-duration shaper by linear program (lp) ------------------------------------------------

TS = 0.004  # s: the recommended controller grid


@pytest.mark.parametrize("zeta", [0.0, 0.05])
def test_lp_shaper_at_one_frequency_is_the_zv_shaper(zeta):
    """At a single frequency the shortest positive shaper with V = 0 is ZV (two impulses half a damped
    period apart, [1, K]/(1 + K)); with T_d/2 = 10 samples exactly, the LP on the grid must find it.
    (Nine samples cannot: the impulses' phases would lie in an open half-plane.)"""
    from flexid.control.shaper_lp import lp_shaper

    f = 1.0 / (20 * TS * math.sqrt(1 - zeta * zeta))
    K, _ = _K_Td(f, zeta)
    out = lp_shaper([f], [zeta], [(1.0, 1.0)], 1e-7, TS, 200)
    assert out.samples.tolist() == [0, 10]
    # tolerance: V ≤ 1e-7 bounds the amplitudes' deviation from the closed form to ~1e-7
    np.testing.assert_allclose(out.amplitudes, [1 / (1 + K), K / (1 + K)], atol=1e-6)


@pytest.mark.parametrize("kind", ["ei", "zvd"])
def test_lp_shaper_is_no_longer_than_a_closed_form_that_meets_the_same_band(kind):
    """The undamped exact EI ``[(1+V)/4, (1−V)/2, (1+V)/4]`` (V = 4 %) and ZVD ``[1, 2, 1]/4`` at 0, T/2, T
    (T = 20 samples) stay below 5 % inside their root-found 5 % bands, so the shortest shaper for that band
    is at most 20 samples; the LP's must meet the limit there by a direct evaluation of (S1)."""
    from flexid.control.shaper_lp import lp_shaper

    f = 1.0 / (20 * TS)
    t = [0.0, 10 * TS, 20 * TS]
    a = [1.04 / 4, 0.96 / 2, 1.04 / 4] if kind == "ei" else [0.25, 0.5, 0.25]
    g = lambda r: direct_V(t, a, r * f, 0.0) - 0.05  # noqa: E731
    lo = brentq(g, 0.5, 1.0)
    hi = brentq(g, 1.0, 1.5)
    band = (lo + 1e-6, hi - 1e-6)  # just inside, so the closed form is strictly feasible
    out = lp_shaper([f], [0.0], [band], 0.05, TS, 200)
    assert out.samples[-1] <= 20
    assert (out.amplitudes > 0).all() and abs(out.amplitudes.sum() - 1.0) < 1e-12
    times = out.samples * TS
    worst = max(direct_V(times, out.amplitudes, r * f, 0.0) for r in np.linspace(*band, 2001))
    assert worst <= 0.05 + 5e-6  # the check grid's spacing bounds the excess between its points (shaper_lp)


def test_lp_shaper_meets_its_limit_on_every_band_by_direct_evaluation():
    """Three damped modes with bands as in configs/shaped.yaml: every mode's (S1), written out term by term,
    stays ≤ tolerance on its whole band (4001 points), equals the reported band residual, and the duration
    respects the closed-form lower bound of any positive shaper."""
    from flexid.control.shaper_lp import lp_shaper

    freqs, zetas = [13.25, 34.83, 63.5], [0.01, 0.01, 0.01]
    bands = [(0.85, 1.01), (0.9, 1.01), (0.9, 1.01)]
    out = lp_shaper(freqs, zetas, bands, 0.01, TS, 2000)
    assert out.samples[0] == 0 and (out.amplitudes > 0).all() and abs(out.amplitudes.sum() - 1.0) < 1e-12
    times = out.samples * TS
    for f, z, (lo, hi), reported in zip(freqs, zetas, bands, out.band_residuals):
        v = [direct_V(times, out.amplitudes, r * f, z) for r in np.linspace(lo, hi, 4001)]
        # tolerance: the check grid is 0.2/32 rad of ω·t_N apart; V's curvature bounds the excess between
        # its points by ½ (Δω t_N / 2)² ≈ 5e-6
        assert max(v) <= 0.01 + 5e-6
        assert abs(max(v) - reported) <= 5e-6
    # a positive shaper leaves V ≥ cos(ω t_N / 2) e^{−ζ ω t_N} while ω t_N < π (its phases in a half-plane):
    # at the lowest band frequency that alone asks t_N ≥ 2 acos(V)/ω (undamped) — the LP's is longer
    w = 2 * math.pi * freqs[0] * bands[0][0]
    assert times[-1] >= 2 * math.acos(0.01) / w


def test_closed_form_kinds_design_as_before_on_the_grid():
    """Without lp or bands, design_grid_shaper is design_shaper(...).on_grid(...) bit for bit and as_dict
    has no new keys (existing configs compute and write the same)."""
    from flexid.control.shaping import design_grid_shaper

    freqs, zetas = [13.25, 34.83, 63.5], [0.01, 0.011, 0.012]
    for timing in ("split", "round"):
        new = design_grid_shaper(["zvd", "zv", "ei"], freqs, zetas, 0.05, TS, timing)
        old = design_shaper(["zvd", "zv", "ei"], freqs, zetas, 0.05).on_grid(TS, timing)
        assert new.samples.tolist() == old.samples.tolist()
        assert new.amplitudes.tobytes() == old.amplitudes.tobytes()
        assert new.as_dict() == old.as_dict()
        assert "bands" not in new.as_dict()


def test_lp_and_closed_form_kinds_are_convolved_in_kinds_order():
    """lp on mode 1 in series with ZV on mode 2: every pair of impulses (samples added), the modes listed
    as configured, and the band residual of each mode stated."""
    from flexid.control.shaper_lp import lp_shaper
    from flexid.control.shaping import design_grid_shaper

    g = design_grid_shaper(["zv", "lp"], [34.8, 13.25], [0.01, 0.01], 0.02, TS, "split", [(1.0, 1.0), (0.9, 1.05)])
    lp = lp_shaper([13.25], [0.01], [(0.9, 1.05)], 0.02, TS, 200)
    zv = design_shaper(["zv"], [34.8], [0.01]).on_grid(TS, "split")
    want = np.zeros(lp.samples[-1] + zv.samples[-1] + 1)
    for n1, a1 in zip(lp.samples, lp.amplitudes):
        for n2, a2 in zip(zv.samples, zv.amplitudes):
            want[n1 + n2] += a1 * a2
    got = np.zeros_like(want)
    got[g.samples] = g.amplitudes
    np.testing.assert_allclose(got, want, atol=1e-15)
    d = g.as_dict()
    assert [m["kind"] for m in d["modes"]] == ["zv", "lp"]
    assert d["bands"] == [[1.0, 1.0], [0.9, 1.05]]
    assert d["band_residuals"][1] <= 0.02 + 1e-9
    from flexid.control.shaping import grid_shaper_from_document
    from flexid.documents import ShaperDocument

    assert grid_shaper_from_document(ShaperDocument.model_validate(d)).bands == g.bands


def test_build_shaper_names_the_key_when_no_lp_shaper_fits():
    """A ZV at 0.09 Hz needs 5.6 s; within a 5 s horizon no positive shaper meets V ≤ 0.1 %."""
    with pytest.raises(ValueError, match=r"tune\.shaper: no shaper of at most 5000 samples .* raise tolerance"):
        build_shaper(ShaperSettings(kinds=["lp"], frequencies_hz=[0.09], bands=[[1.0, 1.0]], tolerance=0.001),
                     None, 0.001, "tune.shaper", horizon_samples=5000)


def test_build_shaper_names_the_band_whose_top_is_above_nyquist():
    """Mode 2 at 100 Hz on a 4 ms grid (Nyquist 125 Hz): a band up to 1.3 asks V ≤ tol at 130 Hz, which the
    grid cannot represent; the band up to 1.2 (120 Hz) is accepted by the check."""
    settings = ShaperSettings(kinds=["zv", "lp"], frequencies_hz=[13.0, 100.0], bands=[[1.0, 1.0], [0.9, 1.3]])
    with pytest.raises(ValueError, match=r"tune\.shaper\.bands\[1\]: the band's top 130 Hz .* Nyquist frequency 125 Hz"):
        build_shaper(settings, None, 0.004, "tune.shaper")
    ok = ShaperSettings(kinds=["zv", "lp"], frequencies_hz=[13.0, 100.0], bands=[[1.0, 1.0], [0.9, 1.2]], tolerance=0.05)
    assert build_shaper(ok, None, 0.004, "tune.shaper").amplitudes.sum() == pytest.approx(1.0, abs=1e-12)


def test_shaping_on_the_fd_steps_equals_the_literal_impulse_sum():
    """A controller-grid shaper moved to the FD steps (every delay a multiple of the hold: the banded-matrix
    path) against Σ A_i x[k − n_i] written as a literal loop over the impulses."""
    from flexid.control.shaping import GridShaper

    g = design_shaper(["zvd", "zv"], [13.25, 34.8], [0.01, 0.01]).on_grid(TS, "split")
    hold = 50
    fine = GridShaper(g.samples * hold, g.amplitudes, TS / hold, g.design)
    x = np.random.default_rng(3).standard_normal(40 * hold)
    want = np.zeros_like(x)
    for n, a in zip(fine.samples, fine.amplitudes):
        for k in range(n, x.size):
            want[k] += a * x[k - n]
    # tolerance: the two sum the same products in another order, ≤ (impulses) ulp of max|x|
    np.testing.assert_allclose(fine.apply(x), want, rtol=0, atol=len(fine.samples) * 2.3e-16 * np.max(np.abs(x)))
    odd = x[:-7]  # a length that is no multiple of the hold: the impulse-by-impulse path, the same sum
    np.testing.assert_allclose(fine.apply(odd), want[:-7], rtol=0, atol=len(fine.samples) * 2.3e-16 * np.max(np.abs(x)))


def test_build_shaper_names_the_key_for_a_missing_mode():
    with pytest.raises(ValueError, match=r"tune\.shaper\.modes: mode 3 is not in model\.json, which lists 2"):
        build_shaper(ShaperSettings(kinds=["zv"], modes=[3]), MODES, 0.004, "tune.shaper")


def test_build_shaper_refuses_a_frequency_above_nyquist():
    with pytest.raises(ValueError, match=r"tune\.shaper\.frequencies_hz: 130 Hz is not below the Nyquist frequency 125 Hz"):
        build_shaper(ShaperSettings(kinds=["zv"], frequencies_hz=[130.0]), MODES, 0.004, "tune.shaper")


def test_build_shaper_refuses_impulses_past_the_horizon():
    with pytest.raises(ValueError, match=r"tune\.shaper: the shaper lasts .* does not fit"):
        build_shaper(ShaperSettings(kinds=["zvd"], modes=[1]), MODES, 0.004, "tune.shaper", horizon_samples=10)


def test_build_shaper_uses_the_identified_modes_sorted_by_frequency():
    modes = list(reversed(MODES))
    g = build_shaper(ShaperSettings(kinds=["zv", "zv"], modes=[1, 2]), modes, 2e-5, "tune.shaper")
    assert [m[1] for m in g.design.modes] == [13.25, 34.8]


# -- the shaper in the loop, against a literal loop driven by the shaped reference ----------------------

def _small_beam(zeta=0.02, payload=0.0):
    from flexid.plant.beam import BeamProperties, build_fd_model

    props = BeamProperties(length=0.9, flexural_rigidity=71e9 * 0.019008 * 0.0032004**3 / 12,
                           mass_per_length=2710 * 0.019008 * 0.0032004, hub_inertia=5.8598e-4, payload_mass=payload)
    return build_fd_model(props, 6, 2e-4, zeta)


def test_shaped_cost_and_evaluate_match_a_literal_loop_with_the_shaped_reference():
    """Tune's RobustCost with the shaped step as its reference sequence and evaluate_controllers(shaper=...) against tests/references.literal_fd_loop fed
    with r_k = R Σ_{n_i ≤ k} A_i: eq. 24's PID written sample by sample around the ZOH beam."""
    from references import literal_fd_loop, zoh_hold

    from flexid.control.evaluation import evaluate_controllers
    from flexid.control.pid import PIDStructure
    from flexid.control.robust import RobustCost, fd_plant
    from flexid.settings.evaluate import EvaluateConfig

    fd = _small_beam()
    ss = fd.state_space()
    hold, Ts, K = 5, 1e-3, 1500
    kp, ki, kd, N, us, ys, R = 2.0, 0.8, 0.3, 10.0, 0.2, 0.7, 0.9
    f1 = float(fd.natural_frequencies_hz[0])
    shaper = design_shaper(["zvd", "zv"], [f1, float(fd.natural_frequencies_hz[1])], [0.02, 0.02]).on_grid(Ts, "split")
    r = R * shaper.step_levels(K)
    Ad, Bd = zoh_hold(ss.A, ss.B, hold)
    ref = literal_fd_loop(Ad, Bd, ss.C, 1, kp, ki, kd, N, Ts, us, ys, r)
    scale = np.max(np.abs(ref["y"]))
    # tolerance: the literal loop sums in another order; the loop is stable (no growth of rounding),
    # measured differences ~1e-13 relative
    plant = fd_plant(ss, hold, us, ys, damping_ratio=0.02, payload_mass=0.0)
    cost = RobustCost([plant], PIDStructure(N, Ts), K, R, "itae", reference_sequence=r)  # as tuning.cost_for builds it
    for P in (1, 40):  # one candidate (summed impulse by impulse) and a population (convolved by FFT)
        sim = cost.simulate(np.tile([[kp, ki, kd]], (P, 1)))
        np.testing.assert_allclose(sim["y_step"][0, -1], ref["y"], atol=1e-9 * scale)
        np.testing.assert_allclose(sim["u_step"][0, -1] * us, ref["torque"], atol=1e-9 * np.max(np.abs(ref["torque"])))
    assert 40 * K >= shaper.FFT_FROM
    cfg = EvaluateConfig(plants=["fd"])
    controllers, signals = evaluate_controllers(
        a=np.array([-1.0]), b=np.array([1.0]), nk=1, Ts=Ts, N=N, controller="pid", gains={"ga": (kp, ki, kd)},
        r=np.full(K, R), d=np.zeros(K), cfg=cfg, cost_kind="itae", u_scale=us, y_scale=ys, fd=(ss, hold, ss.dt),
        shaper=shaper)
    run = signals[("ga", "fd")]
    np.testing.assert_allclose(run["step"]["y"], ref["y"], atol=1e-9 * scale)
    np.testing.assert_allclose(run["step"]["tip_deflection"], ref["outputs"][:, 2],
                               atol=1e-9 * np.max(np.abs(ref["outputs"][:, 2])))
    c = controllers["ga"]["fd"]
    assert c["unshaped"]["overshoot_percent"] >= c["overshoot_percent"]
    # the error is the commanded step's, R − y: the shaper's delay counts in the cost
    np.testing.assert_allclose(run["step"]["e"], R - ref["y"], atol=1e-9 * scale)


def test_open_loop_residual_is_measured_after_the_shaped_manoeuvre_on_both():
    from flexid.control.open_loop import open_loop_manoeuvre, rigid_tip_motion
    from flexid.plant.excitation import bang_bang_torque

    fd = _small_beam()
    dt = fd.time_step
    tau = bang_bang_torque(int(round(3.0 / dt)), dt, 0.3, 0.1, 0.275)
    f = fd.natural_frequencies_hz
    shaper = design_shaper(["zvd", "zv"], [f[0], f[1]], [0.02, 0.02]).on_grid(dt, "split")
    res = open_loop_manoeuvre({"fd": fd}, tau, shaper, dt)["fd"]
    end = (0.1 + 2 * 0.275) + shaper.duration
    assert res["shaped"]["start"] == res["unshaped"]["start"] == pytest.approx(end, abs=2 * dt)
    # independent check of the unshaped residual: the simulated deflection itself after that time
    resp = fd.simulate(tau)
    t = np.arange(tau.size) * dt
    assert res["unshaped"]["residual_tip_deflection"] == np.max(np.abs(resp.tip_deflection[t >= res["shaped"]["start"] - 1e-12]))
    # the tip's rigid-body part: the bang-bang's zero net impulse leaves it at rest, at L·θ of the moment balance
    rigid = rigid_tip_motion(fd, tau)
    assert np.ptp(rigid[t > 0.66]) < 1e-12 * np.max(np.abs(rigid))
    assert res["ratio"] < 0.1  # two of six modes shaped: the rest is mostly the unshaped third (measured 4.5 %)


# -- the recommended beam, shaper from the identified modes (end to end) -------------------------------

@pytest.fixture(scope="module")
def recommended_identified(tmp_path_factory):
    """simulate + identify of configs/recommended.yaml (its beam and identified modes)."""
    import json
    from pathlib import Path

    from small_config import flexid_cli

    tmp = tmp_path_factory.mktemp("shaping_recommended")
    src = Path(__file__).resolve().parent.parent / "configs" / "recommended.yaml"
    (tmp / "recommended.yaml").write_text(src.read_text())
    for stage in ("simulate", "identify"):
        proc = flexid_cli(stage, "recommended.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp, timeout=600)
        assert proc.returncode == 0, proc.stderr
    root = tmp / "runs" / "recommended"
    return (json.loads((root / "simulate" / "summary.json").read_text()),
            json.loads((root / "identify" / "model.json").read_text()))


#: gains tuned by configs/recommended.yaml without a shaper (its DE, seed 1): a controller to shape
RECOMMENDED_DE = (3.3061414260021276, 2.9257255767561348, 1.1749744549856862, 0.5103506650446528)


@pytest.mark.slow
def test_recommended_beam_shaped_from_identified_modes(recommended_identified):
    import dataclasses
    from pathlib import Path

    from flexid.control.evaluation import robustness_table
    from flexid.control.open_loop import open_loop_manoeuvre
    from flexid.control.pid import Notch
    from flexid.control.tuning import BeamSource
    from flexid.plant.beam import build_fd_model
    from flexid.plant.excitation import bang_bang_torque
    from flexid.settings import load_config

    summary, model = recommended_identified
    beam = BeamSource.from_summary(summary)
    Ts = float(model["sample_time"])
    hold = int(round(Ts / beam.time_step))
    # the shipped design: configs/shaped.yaml's shaper (the same in the loop and open loop)
    cfg, _ = load_config(Path(__file__).resolve().parent.parent / "configs" / "shaped.yaml")
    assert cfg.tune.shaper == cfg.evaluate.open_loop.shaper
    shaper = build_shaper(cfg.tune.shaper, model["modes"], Ts, "tune.shaper")
    assert shaper.duration <= 0.1 + 1e-12
    # open loop on the simulated beam and every FD variant: the paper's manoeuvre, residual ≤ 1 % of the unshaped
    variants = [(z, m) for z in (0.002, 0.01) for m in (0.0, 0.02)]
    fds = {(z, m): build_fd_model(dataclasses.replace(beam.props, payload_mass=m), beam.sections, beam.time_step, z)
           for z, m in [(beam.damping_ratio, beam.props.payload_mass), *variants]}
    tau = bang_bang_torque(int(round(3.0 / beam.time_step)), beam.time_step, 0.3, 0.1, 0.275)
    res = open_loop_manoeuvre(fds, tau, shaper, beam.time_step)
    for key in fds:
        assert res[key]["ratio"] <= 0.01, (key, res[key])
    # closed loop on every FD variant: the recommended controller with and without the shaper
    u_scale, y_scale = model["normalization"]["u_scale"], model["normalization"]["y_scale"]
    freqs = sorted(m["frequency_hz"] for m in model["modes"])
    notch = Notch(freqs[0], 0.05, 0.5, Ts)
    K = int(round(8.0 / Ts))
    entries, _ = robustness_table(beam=beam, variants=variants, hold=hold, Ts=Ts, N=10.0, controller="pid2dof",
                                  gains={"de": RECOMMENDED_DE}, r=np.ones(K), u_scale=u_scale, y_scale=y_scale,
                                  settling_band=0.02, rise_limits=(0.1, 0.9), notch=notch, shaper=shaper)
    assert len(entries) == 4
    for e in entries:
        u = e["unshaped"]
        assert e["stable"] and np.isfinite(e["residual_tip_deflection"]), e
        assert e["residual_tip_deflection"] < u["residual_tip_deflection"], e
        assert e["overshoot_percent"] < u["overshoot_percent"], e


# -- the stages: keys, artifacts, bad input --------------------------------------------------------------

def _with(run, tune_extra: str = "", evaluate_extra: str = "", horizon: str | None = None):
    """The small run's config with lines added under tune: and evaluate:."""
    text = run.config.read_text()
    if tune_extra:
        text = text.replace("tune:\n", "tune:\n" + tune_extra, 1)
    if evaluate_extra:
        text = text.replace("evaluate:\n", "evaluate:\n" + evaluate_extra, 1)
    if horizon is not None:
        text = text.replace("horizon: 5.0", f"horizon: {horizon}")
    run.config.write_text(text)
    return run


def _cli(run, *args):
    return flexid_cli(*args, run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd, timeout=600)


@pytest.mark.parametrize("extra, message", [
    ("  shaper: {kinds: [zv], modes: [7]}\n", "tune.shaper.modes: mode 7 is not in model.json"),
    ("  shaper: {kinds: [zv], frequencies_hz: [600.0]}\n",
     "tune.shaper.frequencies_hz: 600 Hz is not below the Nyquist frequency 500 Hz"),
    ("  shaper: {kinds: [zvd], frequencies_hz: [0.15]}\n", "tune.shaper: the shaper lasts"),
    ("  shaper: {kinds: [ei], frequencies_hz: [13.0], tolerance: 1.0}\n", "tune.shaper.tolerance"),
])
def test_bad_shaper_exits_2_naming_the_key_and_keeps_the_tune_artifacts(small_run, tmp_path, extra, message):
    run = _with(small_run.copy(tmp_path), tune_extra=extra)
    before = (run.root / "tune" / "result.json").read_bytes()
    proc = _cli(run, "tune")
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr and "Traceback" not in proc.stderr
    assert (run.root / "tune" / "result.json").read_bytes() == before


def test_open_loop_shaper_that_does_not_fit_the_duration_exits_2(small_run, tmp_path):
    run = _with(small_run.copy(tmp_path),
                evaluate_extra="  open_loop: {duration: 0.5, shaper: {kinds: [zvd], frequencies_hz: [1.5]}}\n")
    proc = _cli(run, "evaluate")
    assert proc.returncode == 2, proc.stderr
    assert "evaluate.open_loop.shaper: the shaper lasts" in proc.stderr and "Traceback" not in proc.stderr


def test_an_open_loop_that_ends_before_the_shaped_manoeuvre_exits_2(small_run, tmp_path):
    """The paper's bang-bang (0.1 s + 2 × 0.275 s) in a 0.4 s record: no free vibration after it, so every
    residual was nan and report.json's validation failed with a traceback (exit 1)."""
    run = _with(small_run.copy(tmp_path), evaluate_extra=(
        "  open_loop: {duration: 0.4, torque: {kind: bang_bang, amplitude: 0.3, start: 0.1, width: 0.275},\n"
        "              shaper: {kinds: [zv], frequencies_hz: [13.0]}}\n"))
    before = (run.root / "evaluate" / "report.json").read_bytes()
    proc = _cli(run, "evaluate")
    assert proc.returncode == 2, proc.stderr
    assert "evaluate.open_loop.duration: 0.4 s leaves no free vibration" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert (run.root / "evaluate" / "report.json").read_bytes() == before


@pytest.mark.parametrize("shaper, amplitude, null", [
    ("{kinds: [zvd], frequencies_hz: [13.0], damping: 0.99}", 0.3, "band"),  # EI alone has no band edge there
    ("{kinds: [zv], frequencies_hz: [13.0]}", 0.0, "residual_ratio"),  # no unshaped residual to divide by
])
def test_an_open_loop_robustness_without_a_number_is_written_null(small_run, tmp_path, shaper, amplitude, null):
    """A band edge that no ratio reaches, and a residual ratio of a zero-torque manoeuvre (0/0), are not numbers:
    report.json's shaper_robustness refused them (pydantic 'Input should be a finite number', exit 1); they are
    written null, as the other non-finite figures of report.json are (helper-62's reproductions)."""
    run = _with(small_run.copy(tmp_path), evaluate_extra=(
        f"  open_loop: {{duration: 2.0, torque: {{kind: bang_bang, amplitude: {amplitude}, start: 0.1, width: 0.275}},\n"
        f"              shaper: {shaper}}}\n"))
    proc = _cli(run, "evaluate")
    assert proc.returncode == 0, proc.stderr
    sr = json.loads((run.root / "evaluate" / "report.json").read_text())["shaper_robustness"]
    if null == "band":
        assert sr["kinds"]["ei"]["band"] == [None, None] and None not in sr["kinds"]["zvd"]["band"]
    else:
        assert sr["measured"]["residual_ratio"] == [None] * len(sr["measured"]["ratios"])


@pytest.fixture(scope="module")
def shaped_small_run(tmp_path_factory):
    """The small run with tune.shaper and evaluate.open_loop on the beam's first two modes, tuned and evaluated."""
    import shutil

    from tests.small_config import small_config

    tmp = tmp_path_factory.mktemp("shaped_small")
    rest = SMALL_REST.replace("tune:\n", "tune:\n  controller: pid2dof\n"
                              "  shaper: {kinds: [zvd, zv], frequencies_hz: [13.0, 40.0], damping: 0.02,\n"
                              "           bands: [[0.9, 1.1], [1.0, 1.0]]}\n", 1)
    rest = rest.replace("evaluate:\n", "evaluate:\n  variants: {payload_mass: [0.0, 0.01]}\n  open_loop:\n"
                        "    duration: 2.0\n    shaper: {kinds: [lp, zv], frequencies_hz: [13.0, 40.0], damping: 0.02,\n"
                        "             bands: [[0.9, 1.1], [1.0, 1.0]]}\n", 1)
    (tmp / "small.yaml").write_text(small_config("small", 5, rest))
    proc = flexid_cli("run", "small.yaml", "--runs-dir", "runs", "--quiet", cwd=tmp, timeout=600)
    assert proc.returncode == 0, proc.stderr
    yield tmp
    shutil.rmtree(tmp, ignore_errors=True)


def test_the_shaped_report_is_one_typed_document_written_with_its_keys(shaped_small_run):
    """report.json is the evaluate stage's documents.Report: every part typed (loops with margins and the
    unshaped loop, robustness rows, shaper, open loop, shaper robustness), and writing the parsed document
    again gives the file byte for byte (no key lost, none added, the same number spelling)."""
    import json

    from flexid.documents import (
        Loop,
        OpenLoop,
        Report,
        Robustness,
        ShaperDocument,
        ShaperRobustness,
        parse_document,
    )
    from flexid.store.encoding import to_json_bytes

    path = shaped_small_run / "runs" / "small" / "evaluate" / "report.json"
    report = parse_document("evaluate", "report", json.loads(path.read_text()))
    assert isinstance(report, Report) and to_json_bytes(report) == path.read_bytes()
    assert isinstance(report.shaper, ShaperDocument) and isinstance(report.open_loop_shaper, ShaperDocument)
    assert isinstance(report.shaper_robustness, ShaperRobustness) and report.open_loop
    assert all(isinstance(e, OpenLoop) and e.shaped.residual_tip_deflection is not None for e in report.open_loop.values())
    assert report.robustness and all(isinstance(e, Robustness) and e.unshaped is not None for e in report.robustness)
    for name, c in report.controllers.items():
        assert isinstance(c.fd, Loop) and isinstance(c.fd.unshaped, Loop), name
        assert c.fd.margins is not None and c.fd.disturbed.deviation.peak_m is not None, name


def test_shaped_run_writes_the_report_keys(shaped_small_run):
    import json

    report = json.loads((shaped_small_run / "runs" / "small" / "evaluate" / "report.json").read_text())
    result = json.loads((shaped_small_run / "runs" / "small" / "tune" / "result.json").read_text())
    sh = report["shaper"]
    assert sh == result["shaper"]
    assert sum(sh["amplitudes"]) == pytest.approx(1.0, abs=1e-12) and sh["duration"] == sh["times"][-1]
    for plant in report["open_loop"]:
        e = report["open_loop"][plant]
        assert e["shaped"]["residual_tip_deflection"] < e["unshaped"]["residual_tip_deflection"]
    assert set(report["open_loop"]) == {"fd", "fd:damping_ratio=0.02,payload_mass=0", "fd:damping_ratio=0.02,payload_mass=0.01"}
    for opt in report["optimizers"]:
        fd = report["controllers"][opt]["fd"]
        assert "residual_tip_deflection" in fd and "residual_tip_deflection" in fd["unshaped"]
        model = report["controllers"][opt]["model"]
        assert model["residual_tip_deflection"] is None and model["unshaped"]["residual_tip_deflection"] is None
    assert all("unshaped" in e and "residual_tip_deflection" in e for e in report["robustness"])
    md = (shaped_small_run / "runs" / "small" / "evaluate" / "report.md").read_text()
    assert "## Input shaping" in md
    # with bands: every kind's worst (S1) on its band, stated; checked against the direct evaluation
    assert "on each mode's band" in md
    assert sh["bands"] == [[0.9, 1.1], [1.0, 1.0]]
    worst = max(direct_V(sh["times"], sh["amplitudes"], r * 13.0, 0.02) for r in np.linspace(0.9, 1.1, 2001))
    assert sh["band_residuals"][0] == pytest.approx(worst, abs=5e-6)  # the check grid's bound (shaper_lp)
    assert sh["band_residuals"][1] == pytest.approx(sh["grid_residuals"][1], abs=1e-15)  # a one-point band
    ol_sh = report["open_loop_shaper"]
    assert [m["kind"] for m in ol_sh["modes"]] == ["lp", "zv"] and max(ol_sh["band_residuals"][:1]) <= 0.05 + 1e-9
    assert "lp" in report["shaper_robustness"]["kinds"]
    for png in ("shaper_robustness.png", "open_loop.png", "shaped_loops.png"):
        assert (shaped_small_run / "runs" / "small" / "evaluate" / "plots" / png).stat().st_size > 0


def test_show_and_export_carry_the_shaper(shaped_small_run):
    from scipy.io import loadmat

    proc = flexid_cli("show", "small.yaml", "--runs-dir", "runs", cwd=shaped_small_run)
    assert proc.returncode == 0, proc.stderr
    assert "shaper: ZVD at 13 Hz × ZV at 40 Hz" in proc.stdout and "residual shaped (mm)" in proc.stdout
    proc = flexid_cli("export", "small.yaml", "--runs-dir", "runs", "--quiet", cwd=shaped_small_run)
    assert proc.returncode == 0, proc.stderr
    import json

    sh = json.loads((shaped_small_run / "runs" / "small" / "tune" / "result.json").read_text())["shaper"]
    mat = loadmat(shaped_small_run / "runs" / "small" / "export" / "model.mat", squeeze_me=True, struct_as_record=False)
    ga = mat["ga"]
    np.testing.assert_array_equal(np.atleast_1d(ga.shaper_amplitudes), sh["amplitudes"])
    fir = np.atleast_1d(ga.shaper_fir)
    assert fir.size == sh["samples"][-1] + 1 and fir.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(fir[sh["samples"]], sh["amplitudes"])


def test_closed_loop_residual_equals_the_masked_definition():
    from flexid.control.open_loop import closed_loop_residual, residual_metrics

    t = np.arange(100_000) * 2e-5
    w = np.sin(2 * np.pi * 13.0 * t) * np.exp(-t)
    for start in (0.0, 0.5, 1.23456, 1.99998, 2.5, float("inf")):
        want = residual_metrics(t, w, start).residual_tip_deflection
        got = closed_loop_residual(t, w, start)
        assert (np.isnan(want) and np.isnan(got)) or got == want


def test_api_shaper_closes_the_loop_evaluate_reports(shaped_small_run):
    """flexid.api on a shaped run: S(z) is result.json's impulses (Σ A_i z^−n_i, written out), and
    S·C_r·feedback(G, C_y) reproduces report.json's shaped step (peak, overshoot), C_r·feedback(G, C_y) its unshaped one."""
    import control

    from flexid.api import open_run

    run = open_run(shaped_small_run / "runs" / "small")
    report = run.report
    sh = run.result["shaper"]
    G = control.ss(run.model.to_control())
    t = np.arange(report["samples"]) * run.model.Ts
    for name, c in run.controllers.items():
        S = c.to_control_shaper()
        for zi in np.exp(1j * np.array([0.01, 0.3, 1.0, 3.0])):
            want = sum(a * zi ** (-n) for a, n in zip(sh["amplitudes"], sh["samples"]))
            assert complex(S(zi)) == pytest.approx(want, rel=1e-12)
        C_r, C_y = c.to_control_2dof()
        loop = control.ss(C_r) * control.feedback(G, control.ss(C_y))
        model = report["controllers"][name]["model"]
        for T, entry in ((control.ss(S) * loop, model), (loop, model["unshaped"])):
            y = control.forced_response(T, t, np.full_like(t, report["reference"])).outputs
            assert y.max() == pytest.approx(entry["peak"], rel=1e-6)
            assert max(0.0, (y.max() / report["reference"] - 1) * 100) == pytest.approx(entry["overshoot_percent"],
                                                                                        rel=1e-6, abs=1e-9)
        assert model["peak"] != pytest.approx(model["unshaped"]["peak"], rel=1e-6)  # the shaper changes the step


def test_cross_evaluation_of_a_shaped_point_on_its_own_beam_is_its_reported_fd_step(shaped_small_run):
    """flexid sweep's cross table runs each controller as evaluate does, shaper on the reference included:
    on its own beam it gives the point's report.json fd entry (it gave the ``unshaped`` one)."""
    import json

    from flexid.documents import parse_document
    from flexid.sweep.cross import CROSS_METRICS, cross_point

    root = shaped_small_run / "runs" / "small"
    report = json.loads((root / "evaluate" / "report.json").read_text())
    docs = {(stage, key): parse_document(stage, key, json.loads((root / stage / f"{key}.json").read_text()))
            for stage, key in (("evaluate", "report"), ("simulate", "summary"), ("tune", "result"))}
    rows = cross_point("p", "p", docs["evaluate", "report"], str(shaped_small_run / "small.yaml"),
                       [("p", docs["simulate", "summary"])], docs["tune", "result"].shaper)
    assert {r["optimizer"] for r in rows} == set(report["optimizers"]) and all(r["error"] is None for r in rows)
    for row in rows:
        fd = report["controllers"][row["optimizer"]]["fd"]
        for k in CROSS_METRICS:
            if fd[k] is None:  # JSON null: a non-finite value (never settled), as the cross table's float
                assert row[k] is None or not np.isfinite(row[k]), k
            else:
                assert row[k] == pytest.approx(fd[k], rel=1e-12, abs=1e-15), k
        assert row["peak"] != pytest.approx(fd["unshaped"]["peak"], rel=1e-9)


def test_a_mode_listed_twice_in_tune_shaper_is_warned_about_by_its_key():
    """tune.shaper.modes [1, 1, 3] is valid (two shapers convolved on mode 1) but shapes no mode 2: a warning names
    tune.shaper.modes and the repeated mode; a list of distinct modes gives none."""
    from flexid.settings import validate_config

    def warnings(modes):
        cfg = validate_config({"tune": {"shaper": {"kinds": ["zv"] * len(modes), "modes": modes}}})
        return cfg.warnings("tune")

    found = warnings([1, 1, 3])
    assert len(found) == 1 and found[0].startswith("tune.shaper.modes: mode 1 listed more than once, got [1, 1, 3]")
    assert warnings([1, 2, 3]) == []


def test_an_lp_design_too_large_for_memory_is_refused_before_it_is_allocated():
    """A 1 Hz and a 60 Hz mode on [0.5, 2] at 4 ms: the doubling's trials grow as f_high × N² (tens of GB at
    N = 2000, the 8 s horizon), and the design ended in a MemoryError (exit 1) or the machine's swap. It is a
    ValueError (exit 2 through build_shaper's key) naming the size, before the trial's matrices exist."""
    import tracemalloc

    from flexid.control.shaper_lp import MAX_LP_BYTES
    from flexid.control.shaping import design_grid_shaper

    tracemalloc.start()
    with pytest.raises(ValueError, match=r"no shaper of at most 129 samples \(0\.512 s\) .* the next trial \(257 samples\) "
                                         r"needs .* GiB \(at most 1\): narrow the bands"):
        design_grid_shaper(["lp", "lp"], [1.0, 60.0], [0.0, 0.0], 0.01, 0.004, bands=[[0.5, 2.0], [0.5, 2.0]],
                           max_samples=2000)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < MAX_LP_BYTES / 2  # the trials that ran (N ≤ 128: 0.3 GB) were allowed; the 2 GiB one never started
