"""What summary.json says about a record: ranges, clipping, the excited band, coherence (pure numerics).

* **Clipping**: the samples at the channel's extreme values (``fraction_at_max``/``min``) and the
  longest run of consecutive samples there; flagged (``suspected``) for a non-input channel with
  more than :data:`CLIP_FRACTION` of its samples on one extreme in runs of ≥ :data:`CLIP_RUN`
  (a saturated sensor or ADC). The input sits on its extremes by design (PRBS, bang-bang).
* **Excited band**: the frequencies where the input's Welch PSD is within :data:`BAND_DB` dB of
  its peak (lowest and highest such bin, the fraction of the input power in between, and the
  stretches in between that are not: a PRBS's spectral nulls).
* **Spectra** (:func:`spectra`): Welch's averaged periodogram of every channel, the record's mean
  removed, segments of :data:`SEGMENT` samples (fewer for a short record: :func:`segment_length`), periodic Hann window,
  50 % overlap, the one-sided PSD in unit²/Hz (the conventions and numbers of
  ``scipy.signal.welch``): frequency resolution fs/:data:`SEGMENT` (0.98 Hz at 1 kHz), and for N
  samples ⌊(N − SEGMENT)/(SEGMENT/2)⌋ + 1 segments averaged. Each channel is transformed once
  (numpy's FFT, :data:`BATCH` segments at a time) and the same segment spectra give every PSD and
  cross-spectrum: 3 transforms for three channels, where scipy.signal's ``welch`` per channel and
  ``coherence`` per output transform 10 times (and importing scipy.signal costs more than the
  transforms of a 10⁶-sample record). The cost is linear in N, the memory bounded by BATCH segments.
* **Coherence**: magnitude-squared coherence γ²(f) = |P_uy|²/(P_uu P_yy) of the input and each
  output from the same averaged spectra (``scipy.signal.coherence``'s estimate; tests/test_ingest_analysis.py
  compares both with scipy.signal); its mean over the excited band. γ² near 1: y is linear in u
  there; low: noise, nonlinearity or no excitation. Its mean is taken over the excited bins only (not a null's),
  and is None from a single segment (γ² ≡ 1 there: nothing was averaged).
* **Tiny channels**: a channel whose values are all below :data:`flexid.decades.TINY` (1e-50) in magnitude (legal:
  1e-250 V) has squares or fourth powers below double precision's range (~1e-308: its PSD, std and rms would
  be 0 and its coherence 0/0). It is analysed as x / 10^e (:func:`flexid.decades.decade`): std and rms are scaled back, the PSD
  stays in (10^e unit)²/Hz (``Spectra.decades``, the figure's label says so), coherence and the
  excited band are ratios and need no scaling back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexid.decades import decade, from_decades, in_decades

CLIP_FRACTION = 0.001
CLIP_RUN = 3
BAND_DB = 20.0
SEGMENT = 1024
#: segments a short record is cut into at least (half-overlapping), when it is long enough (:func:`segment_length`)
MIN_SEGMENTS = 8
#: the shortest segment, samples
MIN_SEGMENT = 16
#: unexcited stretches listed in the excited band, at most
UNEXCITED_LISTED = 20
#: segments transformed at once (bounds the memory: BATCH · SEGMENT complex values per channel)
BATCH = 256


def _longest_run(mask: np.ndarray) -> int:
    """The longest run of consecutive True in ``mask``, from the indices of its True samples only (a channel
    has few samples at its extremes: no pass over an int64 copy of the whole mask, 10 ms per channel of 10⁶)."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return 0
    breaks = np.flatnonzero(np.diff(idx) != 1)  # a run ends where the next True index is not adjacent
    return int(np.max(np.diff(np.concatenate(([-1], breaks, [idx.size - 1])))))  # a run: from one end to the next


def channel_stats(x: np.ndarray, is_input: bool) -> dict:
    lo, hi = float(np.min(x)), float(np.max(x))
    at_hi, at_lo = x == hi, x == lo
    run = max(_longest_run(at_hi), _longest_run(at_lo))
    f_hi, f_lo = np.count_nonzero(at_hi) / x.size, np.count_nonzero(at_lo) / x.size  # = the bool masks' mean
    frac = max(f_hi, f_lo)
    e = decade(x)
    xs = in_decades(x, e)  # a tiny channel's squares in range (module docstring)
    std, rms = float(from_decades(np.std(xs), e)), float(from_decades(np.sqrt(np.mean(xs * xs)), e))
    return {
        "min": lo, "max": hi, "mean": float(np.mean(x)), "std": std, "rms": rms,
        "clipping": {"fraction_at_max": f_hi, "fraction_at_min": f_lo,
                     "longest_run_at_extreme": run,
                     "suspected": bool(not is_input and hi > lo and frac > CLIP_FRACTION and run >= CLIP_RUN)},
    }


@dataclass
class Spectra:
    """Welch estimates of a record: ``f`` (Hz), ``psd[name]`` (unit²/Hz), ``coherence[output]`` (0..1)."""

    f: np.ndarray
    psd: dict[str, np.ndarray]
    coherence: dict[str, np.ndarray] = field(default_factory=dict)
    #: how they were estimated (summary.json ``spectra``)
    method: dict = field(default_factory=dict)
    #: channel -> e of a tiny channel (:func:`flexid.decades.decade`), whose ``psd`` is in (10^e unit)²/Hz
    decades: dict[str, int] = field(default_factory=dict)


def hann(n: int) -> np.ndarray:
    """Periodic Hann window w[k] = 0.5 − 0.5 cos(2πk/n), k = 0..n−1 (``scipy.signal.get_window("hann", n)``)."""
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)


def _segment_spectra(x: np.ndarray, mean: float, starts: np.ndarray, window: np.ndarray) -> np.ndarray:
    """rfft of the windowed segments ``x[s : s + len(window)] − mean`` for ``s`` in ``starts`` (one row each)."""
    view = np.lib.stride_tricks.sliding_window_view(x, window.size)  # a view: only the batch is copied
    return np.fft.rfft((view[starts] - mean) * window, axis=1)


def spectra(channels: dict[str, np.ndarray], input_name: str, ts: float) -> Spectra:
    """PSD of every channel and the coherence of ``input_name`` with every other (module docstring).

    Parameters
    ----------
    channels : dict of 1-D arrays
        The record's channels, all of one length N ≥ 2.
    input_name : str
        The channel whose coherence with each other channel is estimated.
    ts : float
        Sample time (s); fs = 1/ts.

    Returns
    -------
    Spectra
        ``P_xx(f) = c_f · mean_s |X_s(f)|² / (fs · Σ w²)`` (c_f = 2 except at 0 and fs/2), the
        cross-spectra likewise with X_s* Y_s, γ² = |P_uy|² / (P_uu P_yy) (0 where P_uu P_yy = 0); a tiny
        channel's PSD in (10^e unit)²/Hz, e in ``decades``.
    """
    names = list(channels)
    n = next(iter(channels.values())).size
    nperseg = segment_length(n)
    hop = max(1, nperseg // 2)
    starts = np.arange(0, n - nperseg + 1, hop)
    window = hann(nperseg)
    arrays = {k: np.asarray(x, dtype=float) for k, x in channels.items()}
    decades = {k: e for k, x in arrays.items() if (e := decade(x))}
    arrays.update({k: in_decades(arrays[k], e) for k, e in decades.items()})
    means = {k: float(np.mean(x)) for k, x in arrays.items()}
    power = {k: np.zeros(nperseg // 2 + 1) for k in names}
    cross = {k: np.zeros(nperseg // 2 + 1, dtype=complex) for k in names if k != input_name}
    for lo in range(0, starts.size, BATCH):
        part = starts[lo:lo + BATCH]
        xu = _segment_spectra(arrays[input_name], means[input_name], part, window)
        power[input_name] += np.sum(xu.real ** 2 + xu.imag ** 2, axis=0)
        for k in cross:
            xk = _segment_spectra(arrays[k], means[k], part, window)
            power[k] += np.sum(xk.real ** 2 + xk.imag ** 2, axis=0)
            cross[k] += np.sum(np.conj(xu) * xk, axis=0)
    fs = 1.0 / ts
    scale = np.full(nperseg // 2 + 1, 2.0 / (fs * np.sum(window ** 2) * starts.size))
    scale[0] /= 2
    if nperseg % 2 == 0:
        scale[-1] /= 2
    psd = {k: power[k] * scale for k in names}
    coh = {}
    for k in cross:  # γ² = 0 where a spectrum is 0 (a constant channel: nothing of it is linear in u)
        den = psd[input_name] * psd[k]
        coh[k] = np.divide(np.abs(cross[k] * scale) ** 2, den, out=np.zeros_like(den), where=den > 0)
    method = {"method": "welch", "window": "hann", "segment_samples": int(nperseg), "overlap_samples": int(nperseg - hop),
              "segments": int(starts.size), "resolution_hz": fs / nperseg, "mean_removed": True}
    return Spectra(np.fft.rfftfreq(nperseg, ts), psd, coh, method, decades)


def segment_length(n: int) -> int:
    """Samples per Welch segment of an ``n``-sample record: :data:`SEGMENT`; for a record too short for
    :data:`MIN_SEGMENTS` half-overlapping segments of it, the largest power of two that gives that many (at
    least :data:`MIN_SEGMENT`, at most ``n``): one segment of a short record would give γ² ≡ 1."""
    if 2 * n >= (MIN_SEGMENTS + 1) * SEGMENT:
        return SEGMENT
    fitting = 2 ** int(np.floor(np.log2(max(2 * n / (MIN_SEGMENTS + 1), 1.0))))
    return min(max(fitting, MIN_SEGMENT), SEGMENT, n)


def excited(p: np.ndarray) -> np.ndarray:
    """Whether each bin of the input's PSD ``p`` is within :data:`BAND_DB` dB of its peak (all False for p ≡ 0)."""
    return (p >= p.max() * 10 ** (-BAND_DB / 10)) & (p > 0)


def excited_band(f: np.ndarray, p: np.ndarray) -> dict:
    """Where the input's PSD ``p`` (over ``f``, Hz) is within :data:`BAND_DB` dB of its peak (:func:`excited`): the
    lowest and highest such frequency, and ``unexcited_hz``, every stretch ``[from, to]`` in between where it is not
    (summary.json lists :data:`UNEXCITED_LISTED` of them, ``unexcited_count`` in all)."""
    mask = excited(p)
    on = np.flatnonzero(mask)
    if on.size == 0:
        return {"low_hz": None, "high_hz": None, "power_fraction": 0.0, "threshold_db": BAND_DB}
    lo, hi = int(on[0]), int(on[-1])
    edges = np.flatnonzero(np.diff(np.concatenate(([0], (~mask[lo:hi + 1]).view(np.int8), [0])))) + lo
    gaps = [[float(f[a]), float(f[b - 1])] for a, b in zip(edges[::2], edges[1::2])]
    return {"low_hz": float(f[lo]), "high_hz": float(f[hi]), "power_fraction": float(p[lo:hi + 1].sum() / p.sum()),
            "threshold_db": BAND_DB, "peak_hz": float(f[int(np.argmax(p))]), "unexcited_hz": gaps,
            "unexcited_count": len(gaps)}


def band_mean(c: np.ndarray, p: np.ndarray, segments: int) -> float | None:
    """The mean of ``c`` (a coherence) over the bins the input's PSD ``p`` excites (:func:`excited`); None where it
    excites none, or from ``segments`` < 2 (a single segment's γ² is 1 at every frequency)."""
    sel = excited(p)
    return float(np.mean(c[sel])) if sel.any() and segments >= 2 else None
