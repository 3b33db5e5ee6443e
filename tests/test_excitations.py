"""PRBS, multisine and chirp excitations against their definitions (independent references: scipy's
Welch PSD, zero crossings, the numpy FFT of the record, the sinc² law of a clocked binary signal).

Tolerances: the PRBS spectrum is estimated from 2^20 samples in 4 096 Welch segments (about 1.6 %
standard error per bin, 0.07 dB), so its theoretical −2.42 dB fall at 0.4/clock sits well inside
the 3 dB bound; the multisine's lines are compared at rounding level (1e-9 of the line amplitude);
the chirp's instantaneous frequency, from its zero crossings (half a period apart), is held to 1 %
of the band.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from flexid.plant.excitation import (
    ChirpSettings,
    MultisineSettings,
    PrbsSettings,
    chirp_torque,
    generate_excitation,
    multisine_lines,
    multisine_torque,
    prbs_torque,
)

DT = 1.0e-3


def _rng(seed):
    return np.random.default_rng((seed, 1))


def test_prbs_switches_only_on_its_clock_grid():
    clock, start, n = 0.0036180339887, 0.1, 20_000  # 3.618 samples: edges at round(k·3.618) after the start
    x = prbs_torque(n, DT, 0.2, clock, start, _rng(1))
    s = round(start / DT)
    assert np.all(x[:s] == 0) and set(np.unique(x[s:])) == {-0.2, 0.2}
    edges = set((s + np.round(np.arange(0, 10_000) * clock / DT)).astype(int).tolist())
    switches = np.flatnonzero(np.diff(x[s:])) + s + 1
    assert switches.size > 1000 and set(switches.tolist()) <= edges


def test_prbs_spectrum_is_flat_within_3_db_up_to_0p4_per_clock():
    clock_samples = 8
    x = prbs_torque(2**20, DT, 1.0, clock_samples * DT, 0.0, _rng(2))
    f, p = scipy.signal.welch(x, fs=1 / DT, nperseg=512)
    band = (f > f[1]) & (f <= 0.4 / (clock_samples * DT))  # without the first bin (each segment's mean is removed)
    assert band.sum() >= 20
    spread_db = 10 * np.log10(p[band].max() / p[band].min())
    assert spread_db < 3.0
    # and it is the sinc² law, not merely flat: A²·clock·sinc²(f·clock) (two-sided → one-sided ×2)
    theory = 2 * clock_samples * DT * np.sinc(f[band] * clock_samples * DT) ** 2
    np.testing.assert_allclose(p[band], theory, rtol=0.1)


def test_multisine_lines_in_band_equal_and_crest_factor_below_2():
    n, start, band, rms = 20_000, 0.5, (2.0, 40.0), 0.05
    x = multisine_torque(n, DT, rms, band, start, _rng(3))
    s = round(start / DT)
    period = x[s:]
    spec = np.abs(np.fft.rfft(period)) / period.size * 2  # amplitude per line
    f = np.fft.rfftfreq(period.size, DT)
    inside = (f >= band[0]) & (f <= band[1])
    amp = spec[inside]
    np.testing.assert_allclose(amp, rms * np.sqrt(2 / inside.sum()), rtol=1e-9)
    assert np.all(spec[~inside] < 1e-9 * amp.max())
    assert np.sqrt(np.mean(period**2)) == pytest.approx(rms, rel=1e-9)
    crest = np.max(np.abs(period)) / np.sqrt(np.mean(period**2))
    assert crest < 2.0
    assert multisine_lines(period.size, DT, band).size == inside.sum()


def test_chirp_instantaneous_frequency_sweeps_the_band():
    # instantaneous frequency from the zero crossings (half a period apart, linearly interpolated)
    f0, f1, T, start, dt = 2.0, 60.0, 4.0, 0.2, 1.0e-4
    n = round((start + T) / dt)
    x = chirp_torque(n, dt, 0.3, (f0, f1), start, T, _rng(4))
    s = round(start / dt)
    v = x[s:]
    i = np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)
    tc = (i + v[i] / (v[i] - v[i + 1])) * dt  # crossing times after the start, s
    mid = 0.5 * (tc[1:] + tc[:-1])
    f_cross = 0.5 / np.diff(tc)
    np.testing.assert_allclose(f_cross, f0 + (f1 - f0) * mid / T, atol=0.01 * (f1 - f0))
    assert f_cross.min() < f0 + 0.05 * (f1 - f0) and f_cross.max() > f1 - 0.01 * (f1 - f0)
    assert np.max(np.abs(x)) == pytest.approx(0.3, rel=1e-3)


@pytest.mark.cpu_variant
@pytest.mark.parametrize("settings", [PrbsSettings(), MultisineSettings(), ChirpSettings()])
def test_repeatable_per_seed_and_different_across_seeds(settings):
    n = 5000
    a = generate_excitation(settings, n, DT, _rng(1))
    b = generate_excitation(settings, n, DT, _rng(1))
    c = generate_excitation(settings, n, DT, _rng(2))
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)
