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


# many segments; the shortest record of 8 full segments; one sample less (half the segment: 16 of them); a
# 1024-sample record (128-sample segments: 15); a short, odd one (128: 11)
@pytest.mark.parametrize("n, nperseg", [(50_000, 1024), (4608, 1024), (4607, 512), (1024, 128), (777, 128)])
def test_psd_and_coherence_equal_scipy_signal(n, nperseg):
    """A record shorter than 8 half-overlapping segments of 1024 samples is cut into the largest power-of-two
    segments that give 8 (one segment gives γ² ≡ 1): the estimates are scipy.signal's with that nperseg."""
    ts = 1e-3
    rec = _record(n)
    s = spectra(rec, "u", ts)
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

def _recording(tmp_path, tip: str = "", orders: str = "2", n: int = 6000, ts: float = 1e-3) -> dict:
    """rec.csv (t, torque, tip: :func:`_record`, seed 9) and c.yaml ingesting it (``tip``: more keys of the tip channel)."""
    rec = _record(n, seed=9)
    write_text(tmp_path / "rec.csv", np.arange(n) * ts, rec["u"], rec["y"])
    (tmp_path / "c.yaml").write_text(
        "name: c\ningest:\n  estimation:\n    path: rec.csv\n    time: t\n    channels:\n"
        f"      u: {{column: torque, unit: N m}}\n      tip: {{column: tip, unit: m{tip}}}\n"
        f"identify: {{input: u, output: tip, orders: [{orders}]}}\n")
    return rec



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
    rec = _recording(tmp_path, n=n, ts=ts)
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
    # the CSV holds 17 significant digits: the values read back are the same doubles; the mean over the excited bins
    assert summary["channels"]["tip"]["coherence_in_band"] == pytest.approx(float(np.mean(c[on])), abs=RTOL)


def test_a_prbs_null_inside_the_band_is_listed_and_left_out_of_the_coherence_mean():
    """A PRBS held for 4 samples has sinc² nulls at fs/4 = 250 Hz (and fs/2): the band runs from 0 to above the
    null's side lobe, with the bins below −20 dB around 250 Hz listed as unexcited (scipy.signal.welch's PSD and
    the same threshold), and the coherence's mean is over the excited bins only."""
    ts, n = 1e-3, 40 * SEGMENT
    rec = _record(n, seed=2)
    s = spectra(rec, "u", ts)
    band = excited_band(s.f, s.psd["u"])
    f, pu = signal.welch(rec["u"] - rec["u"].mean(), fs=1 / ts, window="hann", nperseg=SEGMENT, detrend=False)
    excited = pu >= pu.max() * 10 ** (-20 / 10)
    inside = (f >= band["low_hz"]) & (f <= band["high_hz"])
    cold = f[inside & ~excited]
    assert cold.size and 200 < cold.min() and cold.max() < 300  # around the 250 Hz null, nothing else
    runs, start = [], None  # the stretches of unexcited bins, by a plain loop
    for k in np.flatnonzero(inside):
        if not excited[k] and start is None:
            start = k
        if excited[k] and start is not None:
            runs.append([float(f[start]), float(f[k - 1])])
            start = None
    assert band["unexcited_hz"] == runs and band["unexcited_count"] == len(runs)
    _, c = signal.coherence(rec["u"] - rec["u"].mean(), rec["y"] - rec["y"].mean(), fs=1 / ts, window="hann",
                            nperseg=SEGMENT, detrend=False)
    assert analysis.band_mean(s.coherence["y"], s.psd["u"], s.method["segments"]) == pytest.approx(
        float(np.mean(c[inside & excited])), abs=RTOL)


def test_the_coherence_mean_leaves_out_every_null_of_a_periodic_input_however_many(tmp_path):
    """A 127-sample PRBS period repeated has a line spectrum: with Hann leakage the bins between the lines fall below
    −20 dB, dozens of stretches (more than summary.json lists): the mean is still over the excited bins only (the
    excited bins from scipy.signal.welch's PSD, the coherence scipy.signal.coherence's)."""
    ts, n = 1e-3, 20 * SEGMENT
    rng = np.random.default_rng(8)
    period = rng.choice([-1.0, 1.0], size=127)
    u = np.resize(period, n)
    y = signal.lfilter([0.0, 0.2, 0.1], [1.0, -1.5, 0.7], u) + 0.05 * rng.standard_normal(n)
    s = spectra({"u": u, "y": y}, "u", ts)
    band = excited_band(s.f, s.psd["u"])
    assert band["unexcited_count"] > analysis.UNEXCITED_LISTED
    _, pu = signal.welch(u - u.mean(), fs=1 / ts, window="hann", nperseg=SEGMENT, detrend=False)
    _, c = signal.coherence(u - u.mean(), y - y.mean(), fs=1 / ts, window="hann", nperseg=SEGMENT, detrend=False)
    on = pu >= pu.max() * 10 ** (-20 / 10)
    assert analysis.band_mean(s.coherence["y"], s.psd["u"], s.method["segments"]) == pytest.approx(
        float(np.mean(c[on])), abs=RTOL)


def test_a_single_segment_gives_no_coherence_mean():
    """γ² from one segment is 1 at every frequency (nothing averaged): its mean is None, not a perfect 1."""
    rec = _record(20)
    s = spectra(rec, "u", 1e-3)
    assert s.method["segments"] == 1 and np.allclose(s.coherence["y"][s.psd["u"] > 0], 1.0)
    assert analysis.band_mean(s.coherence["y"], s.psd["u"], s.method["segments"]) is None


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


#: the recorded channels of _record are 1.3 (u) and ~3.1 (y) at most: x · 10^e with e = -250, -90, -310 is a
#: channel whose largest value lies in [10^e, 10^(e+1)), analysed in units of 10^e (flexid.decades)
TINY_SCALES = [1e-250, 1e-90, 1e-310]


@pytest.mark.parametrize("scale", [1e-250, 1e-310])
def test_a_tiny_channels_std_and_rms_are_numpys_of_the_unscaled_channel_times_the_scale(scale):
    """std and rms of x · 1e-250 (squares below double precision's range: 0 before) = numpy's of x × 1e-250.
    Tolerance 1e-12 relative: x · scale and its return from 10^-e are each rounded once (~1e-16); of a subnormal
    channel (1e-310, ~2.6e13 levels below its peak) the values themselves are off by up to 4e-14 of the peak."""
    x = _record(6000)["y"]
    got = analysis.channel_stats(x * scale, is_input=False)
    assert got["std"] == pytest.approx(float(np.std(x)) * scale, rel=1e-12 if scale > 1e-300 else 1e-10, abs=0)
    assert got["rms"] == pytest.approx(float(np.sqrt(np.mean(x * x))) * scale, rel=1e-12 if scale > 1e-300 else 1e-10,
                                       abs=0)


@pytest.mark.parametrize("scale", TINY_SCALES)
@pytest.mark.parametrize("tiny", [("u", "y"), ("y",)])
def test_a_tiny_channels_coherence_is_the_unscaled_ones_and_its_psd_is_in_units_of_its_decade(scale, tiny):
    """Coherence is scale-free: that of the channels × scale equals scipy.signal.coherence of the channels as
    recorded (1e-90 on both: fourth powers of 1e-360, a coherence of 0 without the scaling); the PSD of a tiny
    channel is in (10^e unit)²/Hz, e = log10(scale) here: scipy.signal.welch of the unscaled channel."""
    ts, n = 1e-3, 20_000
    rec = {k: v for k, v in _record(n).items() if k in ("u", "y")}
    s = spectra({k: x * scale if k in tiny else x for k, x in rec.items()}, "u", ts)
    u, y = rec["u"] - rec["u"].mean(), rec["y"] - rec["y"].mean()
    _, c = signal.coherence(u, y, fs=1 / ts, window="hann", nperseg=SEGMENT, noverlap=SEGMENT // 2, detrend=False)
    np.testing.assert_allclose(s.coherence["y"], c, rtol=0, atol=RTOL)
    for k in tiny:
        _, p = signal.welch(rec[k] - rec[k].mean(), fs=1 / ts, window="hann", nperseg=SEGMENT, detrend=False)
        np.testing.assert_allclose(s.psd[k], p, rtol=0, atol=RTOL * p.max())
    assert s.decades == {k: round(np.log10(scale)) for k in tiny}  # the unit spectra.png's label names


@pytest.mark.parametrize("scale", [1.0, 1e-50, 1e50])
def test_a_channel_of_1e_50_or_more_is_analysed_as_it_is(scale):
    """No scaling below the threshold's other side: std and rms are numpy's of the channel, to the bit, and
    no channel is in units of a decade (summary.json and spectra.png as before tiny channels were handled)."""
    x = _record(6000)["y"] * scale / np.max(np.abs(_record(6000)["y"]))  # largest |value| exactly scale
    assert np.max(np.abs(x)) == scale
    got = analysis.channel_stats(x, is_input=False)
    assert got["std"] == float(np.std(x)) and got["rms"] == float(np.sqrt(np.mean(x * x)))
    assert spectra({"u": _record(6000)["u"], "y": x}, "u", 1e-3).decades == {}


def test_ingest_and_identify_of_a_channel_scaled_by_1e_250_exit_0_without_a_warning(tmp_path):
    """A legal tip channel × 1e-250 (scale in the config): both stages exit 0 with nothing on stderr (no
    RuntimeWarning, no matplotlib log-axis warning from a PSD of zeros), and summary.json's std of the tip is
    numpy's of the CSV column × 1e-250 (1e-12 relative, as above) with a coherence in the band of the
    unscaled channels' (scipy.signal.coherence, the band from the input's PSD, as the test above)."""
    ts = 1e-3
    rec = _recording(tmp_path, tip=", scale: 1.0e-250", orders="2, 4", ts=ts)
    for stage in ("ingest", "identify"):
        r = flexid_cli(stage, "c.yaml", "--quiet", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert "warning" not in r.stderr.lower(), r.stderr
    tip = json.loads((tmp_path / "runs/c/ingest/summary.json").read_text())["channels"]["tip"]
    assert tip["std"] == pytest.approx(float(np.std(rec["y"])) * 1e-250, rel=1e-12, abs=0)
    u, y = rec["u"], rec["y"]
    _, pu = signal.welch(u - u.mean(), fs=1 / ts, nperseg=SEGMENT, detrend=False)
    _, c = signal.coherence(u - u.mean(), y - y.mean(), fs=1 / ts, nperseg=SEGMENT, detrend=False)
    on = np.flatnonzero(pu >= pu.max() * 10 ** (-20 / 10))
    assert tip["coherence_in_band"] == pytest.approx(float(np.mean(c[on])), abs=RTOL)


def test_spectra_labels_square_a_compound_unit_whole(monkeypatch, tmp_path):
    """A PSD is in unit²/Hz of the whole unit: configs/recording.yaml's torque in 'N m' was labelled 'N m²/Hz' (a
    newton times a square metre), 'rad/s' 'rad/s²/Hz' (an acceleration); a one-word unit and a tiny channel's
    bracketed decade unit keep their form."""
    from matplotlib.figure import Figure

    from flexid.plots import ingest as plots

    saved = []
    monkeypatch.setattr(Figure, "savefig", lambda self, path, **kw: saved.append(self))
    f = np.linspace(0.0, 500.0, 65)
    units = {"torque": "N m", "tip": "m", "rate": "rad/s", "gauge": "", "acc": "m/s²", "tiny": "m"}
    plots.spectra(tmp_path / "s.png", f, {k: np.ones_like(f) for k in units}, units, None, {"tiny": -250})
    labels = [line.get_label() for line in saved[0].axes[0].get_lines()]
    assert labels == ["torque ((N m)²/Hz)", "tip (m²/Hz)", "rate ((rad/s)²/Hz)", "gauge", "acc ((m/s²)²/Hz)",
                      "tiny ((1e-250 m)²/Hz)"]
