"""What summary.json says about a record: ranges, clipping, the excited band, coherence (pure numerics).

* **Clipping**: the samples at the channel's extreme values (``fraction_at_max``/``min``) and the
  longest run of consecutive samples there; flagged (``suspected``) for a non-input channel with
  more than :data:`CLIP_FRACTION` of its samples on one extreme in runs of ≥ :data:`CLIP_RUN`
  (a saturated sensor or ADC). The input sits on its extremes by design (PRBS, bang-bang).
* **Excited band**: the frequencies where the input's Welch PSD is within :data:`BAND_DB` dB of
  its peak (lowest and highest such bin, and the fraction of the input power in between).
* **Coherence**: magnitude-squared coherence γ²(f) = |P_uy|²/(P_uu P_yy) of the input and each
  output (``scipy.signal.coherence``, Welch, Hann, :data:`SEGMENT` samples, the record's mean removed); its mean over the
  excited band. γ² near 1: y is linear in u there; low: noise, nonlinearity or no excitation.
"""

from __future__ import annotations

import numpy as np

CLIP_FRACTION = 0.001
CLIP_RUN = 3
BAND_DB = 20.0
SEGMENT = 1024


def _longest_run(mask: np.ndarray) -> int:
    if not mask.any():
        return 0
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.view(np.int8), [0]))))
    return int(np.max(edges[1::2] - edges[::2]))


def channel_stats(x: np.ndarray, is_input: bool) -> dict:
    lo, hi = float(np.min(x)), float(np.max(x))
    at_hi, at_lo = x == hi, x == lo
    run = max(_longest_run(at_hi), _longest_run(at_lo))
    frac = max(float(at_hi.mean()), float(at_lo.mean()))
    return {
        "min": lo, "max": hi, "mean": float(np.mean(x)), "std": float(np.std(x)), "rms": float(np.sqrt(np.mean(x * x))),
        "clipping": {"fraction_at_max": float(at_hi.mean()), "fraction_at_min": float(at_lo.mean()),
                     "longest_run_at_extreme": run,
                     "suspected": bool(not is_input and hi > lo and frac > CLIP_FRACTION and run >= CLIP_RUN)},
    }


def welch(x: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD (Hann, :data:`SEGMENT` samples, 50 % overlap), units²/Hz."""
    from scipy.signal import welch as _welch

    x = np.asarray(x, dtype=float)
    return _welch(x - np.mean(x), fs=1.0 / ts, nperseg=min(SEGMENT, x.size), detrend=False)


def excited_band(u: np.ndarray, ts: float) -> dict:
    f, p = welch(u, ts)
    if not np.any(p > 0):
        return {"low_hz": None, "high_hz": None, "power_fraction": 0.0, "threshold_db": BAND_DB}
    on = np.flatnonzero(p >= p.max() * 10 ** (-BAND_DB / 10))
    lo, hi = int(on[0]), int(on[-1])
    return {"low_hz": float(f[lo]), "high_hz": float(f[hi]), "power_fraction": float(p[lo:hi + 1].sum() / p.sum()),
            "threshold_db": BAND_DB, "peak_hz": float(f[int(np.argmax(p))])}


def coherence(u: np.ndarray, y: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Magnitude-squared coherence of u and y (scipy.signal.coherence, Hann, :data:`SEGMENT` samples)."""
    from scipy.signal import coherence as _coherence

    u, y = np.asarray(u, dtype=float), np.asarray(y, dtype=float)  # means removed once (detrend per segment is slow)
    return _coherence(u - np.mean(u), y - np.mean(y), fs=1.0 / ts, nperseg=min(SEGMENT, u.size), detrend=False)


def band_mean(f: np.ndarray, c: np.ndarray, band: dict) -> float | None:
    if band.get("low_hz") is None:
        return None
    sel = (f >= band["low_hz"]) & (f <= band["high_hz"])
    return float(np.mean(c[sel])) if sel.any() else None
