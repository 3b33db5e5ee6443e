"""The ingest stage's spectra, coherence and excited band against scipy.signal (an independent estimator).

flexid.ingest.analysis computes Welch PSDs and cross-spectra from one numpy FFT per channel;
scipy.signal.welch / coherence compute each curve separately with their own segmenting and
scaling. Tolerance: the two sum the same ~10³ segment periodograms in a different order (and
scipy's ShortTimeFFT scales before summing), so they agree to ~1e-15 relative to the curve's
peak; 1e-10 leaves margin for other BLAS/FFT builds and still catches a wrong window, overlap,
scaling or one-sided factor (all ≥ 1e-3 relative).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from ingest_fixtures import write_text
from scipy import signal
from small_config import flexid_cli

from flexid.ingest import analysis
from flexid.ingest.analysis import SEGMENT, excited_band, spectra
from tests.references import clipping_literal

RTOL = 1e-10


def _record(n: int, seed: int = 4) -> dict:
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.choice([-1.0, 1.0], size=n // 4 + 1), 4)[:n] + 0.3
    y = signal.lfilter([0.0, 0.2, 0.1], [1.0, -1.5, 0.7], u) + 1e-2 * rng.standard_normal(n)
    return {"u": u, "y": y, "z": np.cumsum(u) * 1e-3 + rng.standard_normal(n)}


@pytest.mark.parametrize("n", [50_000, 1024, 777])  # many segments; exactly one; a short, odd record
def test_psd_and_coherence_equal_scipy_signal(n):
    ts = 1e-3
    rec = _record(n)
    s = spectra(rec, "u", ts)
    nperseg = min(SEGMENT, n)
    for name, x in rec.items():
        f, p = signal.welch(x - x.mean(), fs=1 / ts, window="hann", nperseg=nperseg, noverlap=nperseg // 2,
                            detrend=False)
        np.testing.assert_array_equal(s.f, f)
        np.testing.assert_allclose(s.psd[name], p, rtol=0, atol=RTOL * p.max())
    for name in ("y", "z"):
        u, x = rec["u"], rec[name]
        _, c = signal.coherence(u - u.mean(), x - x.mean(), fs=1 / ts, window="hann", nperseg=nperseg,
                                noverlap=nperseg // 2, detrend=False)
        np.testing.assert_allclose(s.coherence[name], c, rtol=0, atol=RTOL)
    assert set(s.coherence) == {"y", "z"}
    assert s.method["segments"] == (n - nperseg) // (nperseg // 2) + 1
    assert s.method["resolution_hz"] == pytest.approx(1 / (ts * nperseg), rel=1e-15)


def test_a_constant_output_has_zero_coherence_not_nan():
    rec = _record(5000)
    rec["z"] = np.full(5000, 2.5)
    s = spectra(rec, "u", 1e-3)
    assert np.all(s.coherence["z"] == 0.0) and np.all(s.psd["z"] == 0.0)


def test_the_excited_band_of_a_sine_is_its_bin():
    ts, n = 1e-3, 20 * SEGMENT
    f0 = 125.0  # a bin centre: 128 × fs / SEGMENT
    u = np.sin(2 * np.pi * f0 * np.arange(n) * ts)
    s = spectra({"u": u, "y": u.copy()}, "u", ts)
    band = excited_band(s.f, s.psd["u"])
    # Hann's main lobe: the bins at f0 ± fs/SEGMENT hold 1/4 of the peak's amplitude (-12 dB), inside -20 dB
    step = 1 / (ts * SEGMENT)
    assert band["peak_hz"] == pytest.approx(f0) and band["low_hz"] == pytest.approx(f0 - step)
    assert band["high_hz"] == pytest.approx(f0 + step) and band["power_fraction"] > 0.999


def test_the_ingest_summary_states_the_estimator_and_its_coherence_matches_scipy(tmp_path):
    n, ts = 6000, 1e-3
    rec = _record(n, seed=9)
    write_text(tmp_path / "rec.csv", np.arange(n) * ts, rec["u"], rec["y"])
    (tmp_path / "c.yaml").write_text(
        "name: c\ningest:\n  estimation:\n    path: rec.csv\n    time: t\n    channels:\n"
        "      u: {column: torque, unit: N m}\n      tip: {column: tip, unit: m}\n"
        "identify: {input: u, output: tip, orders: [2]}\n")
    r = flexid_cli("ingest", "c.yaml", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "runs/c/ingest/summary.json").read_text())
    assert summary["spectra"] == {"method": "welch", "window": "hann", "segment_samples": SEGMENT,
                                  "overlap_samples": SEGMENT // 2, "segments": (n - SEGMENT) // (SEGMENT // 2) + 1,
                                  "resolution_hz": 1 / (ts * SEGMENT), "mean_removed": True}
    u, y = rec["u"], rec["y"]
    f, pu = signal.welch(u - u.mean(), fs=1 / ts, nperseg=SEGMENT, detrend=False)
    _, c = signal.coherence(u - u.mean(), y - y.mean(), fs=1 / ts, nperseg=SEGMENT, detrend=False)
    on = np.flatnonzero(pu >= pu.max() * 10 ** (-20 / 10))
    band = summary["excited_band_hz"]
    assert band["low_hz"] == pytest.approx(f[on[0]]) and band["high_hz"] == pytest.approx(f[on[-1]])
    sel = (f >= f[on[0]]) & (f <= f[on[-1]])
    # the CSV holds 17 significant digits: the values read back are the same doubles
    assert summary["channels"]["tip"]["coherence_in_band"] == pytest.approx(float(np.mean(c[sel])), abs=RTOL)


@pytest.mark.parametrize("kind", ["prbs", "clipped", "single_peak", "constant"])
def test_clipping_figures_equal_a_literal_loop(kind):
    """fraction at max/min and the longest run at an extreme, exactly (counts and their ratios)."""
    rng = np.random.default_rng(7)
    x = {"prbs": np.repeat(rng.choice([-1.0, 1.0], size=500), rng.integers(1, 9, size=500)),
         "clipped": np.clip(rng.standard_normal(3000), -1.5, 1.2),
         "single_peak": rng.standard_normal(2000),
         "constant": np.full(50, 0.25)}[kind]
    got = analysis.channel_stats(x, is_input=False)["clipping"]
    want = clipping_literal(x.tolist())
    assert {k: got[k] for k in want} == want
