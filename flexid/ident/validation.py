"""Validation metrics and signal tools for system identification (paper Sec. 2.2).

Pure numerical core: numpy/scipy only. Definitions follow MATLAB's System Identification
Toolbox (``compare``, ``aic``, ``fpe``, ``resid``) so the numbers can be held against it:

* fit % (``compare``): 100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)
* loss V = (1/N) Σ ε² (single output, so det of the residual covariance is V itself)
* normalised AIC (``aic(sys)``, ``Report.Fit.nAIC``): ln V + 2 d / N
* raw AIC (``aic(sys, 'aic')``): N ln V + 2 d + N (ln 2π + 1)
* FPE (``fpe``): V (1 + d/N) / (1 − d/N)

with d the number of estimated parameters and N the number of residuals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import (
    chdtrc,  # χ² survival function (what scipy.stats.chi2.sf evaluates)
)

# scipy.signal and scipy.stats are not imported at module level: importing them costs ~0.6 s
# per process, and the identify stage needs only the Welch estimates below (numpy) and, for
# decimate > 1, scipy.signal's polyphase resampler (imported there).

__all__ = [
    "mse",
    "fit_percent",
    "loss",
    "aic",
    "aic_raw",
    "fpe",
    "CorrelationTest",
    "whiteness",
    "cross_correlation",
    "decimate",
    "decimation_filter",
    "empirical_frf",
    "spectrum",
]


def mse(y: np.ndarray, y_hat: np.ndarray) -> float:
    """Mean squared error (1/N) Σ (y − ŷ)² (eq. 11), units of y²: :func:`loss` of y − ŷ; +inf if y or ŷ is not finite."""
    with np.errstate(over="ignore"):
        return loss(np.asarray(y, float) - np.asarray(y_hat, float))


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    """MATLAB ``compare`` fit: 100 (1 − ‖y − ŷ‖₂ / ‖y − ȳ‖₂), percent.

    100 is a perfect fit, 0 is no better than the mean, and it is unbounded below;
    −inf if ŷ is not finite, nan if y is constant.
    """
    y, y_hat = np.asarray(y, float), np.asarray(y_hat, float)
    if not np.isfinite(y_hat).all():
        return float("-inf")
    den = np.linalg.norm(y - y.mean())
    if den == 0.0:
        return float("nan")
    with np.errstate(over="ignore"):
        return float(100.0 * (1.0 - np.linalg.norm(y - y_hat) / den))


def loss(residuals: np.ndarray) -> float:
    """Loss function V = (1/N) Σ ε² (MATLAB ``LossFcn`` for one output)."""
    e = np.asarray(residuals, float)
    if not np.isfinite(e).all():
        return float("inf")
    return float(np.mean(e**2))


def aic(residuals: np.ndarray, n_params: int) -> float:
    """Normalised Akaike information criterion, MATLAB ``aic(sys)`` / ``Report.Fit.nAIC``.

    nAIC = ln V + 2 d / N with V = (1/N) Σ ε², d = ``n_params``, N = number of residuals.
    Dimensionless up to the units of V (only differences between models matter).
    """
    e = np.asarray(residuals, float)
    v = loss(e)
    if not np.isfinite(v):
        return float("inf")
    if v == 0.0:
        return float("-inf")
    return float(np.log(v) + 2.0 * n_params / e.size)


def aic_raw(residuals: np.ndarray, n_params: int) -> float:
    """Raw AIC, MATLAB ``aic(sys, 'aic')``: N ln V + 2 d + N (ln 2π + 1) (one output)."""
    n = np.asarray(residuals).size
    # N·(ln V + 2d/N) is N ln V + 2d: the normalised AIC scaled back, plus the Gaussian constant
    return float(n * aic(residuals, n_params) + n * (np.log(2 * np.pi) + 1.0))


def fpe(residuals: np.ndarray, n_params: int) -> float:
    """Akaike's final prediction error, MATLAB ``fpe``: V (1 + d/N) / (1 − d/N).

    Units of V (squared units of the output); +inf when d ≥ N.
    """
    e = np.asarray(residuals, float)
    v = loss(e)
    n = e.size
    if not np.isfinite(v) or n_params >= n:
        return float("inf")
    return float(v * (1.0 + n_params / n) / (1.0 - n_params / n))


# --------------------------------------------------------------------------- residual tests


@dataclass(frozen=True)
class CorrelationTest:
    """A normalised correlation function with its 95 % band.

    Attributes
    ----------
    lags : ndarray of int
    values : ndarray
        Normalised correlation at each lag (dimensionless, in [−1, 1]).
    bound : float
        1.96/√N: the 95 % band of the correlation of independent white sequences.
    fraction_outside : float
        Fraction of the tested lags (lag 0 excluded for the autocorrelation) outside the band.
    statistic : float
        Portmanteau statistic (Ljung–Box Q for whiteness, N Σ r² for cross-correlation).
    p_value : float
        Its χ² tail probability (degrees of freedom = number of tested lags).
    passed : bool or None
        ``p_value ≥ alpha``: no evidence against whiteness / independence at level alpha;
        None when the test is undefined (a constant input for the cross-correlation).
    """

    lags: np.ndarray
    values: np.ndarray
    bound: float
    fraction_outside: float
    statistic: float
    p_value: float
    passed: bool | None


def _xcorr(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """c[k] = Σ_t a(t+k) b(t) for k = −max_lag..max_lag, each lag summed directly (pairwise).

    For the few dozen lags of the tests this is ~4× faster than a zero-padded FFT of 2N samples
    and as accurate (numpy's pairwise summation: ~1e-15 of the largest |c| on 137 686 samples,
    as the FFT; measured against math.fsum).
    """
    n = a.size
    out = np.empty(2 * max_lag + 1)
    buf = np.empty(n)
    for k in range(-max_lag, max_lag + 1):
        if k >= 0:
            out[k + max_lag] = np.multiply(a[k:], b[: n - k], out=buf[: n - k]).sum()
        else:
            out[k + max_lag] = np.multiply(a[: n + k], b[-k:], out=buf[: n + k]).sum()
    return out


def whiteness(residuals: np.ndarray, max_lag: int = 25, alpha: float = 0.05) -> CorrelationTest:
    """Autocorrelation test of the residuals (MATLAB ``resid``; Ljung–Box portmanteau).

    Parameters
    ----------
    residuals : ndarray, shape (N,)
        One-step prediction errors ε(t).
    max_lag : int
        Lags 0..max_lag (MATLAB's default 25); capped at N//4.
    alpha : float
        Significance level of the Ljung–Box test.

    Returns
    -------
    CorrelationTest
        r(k) = Σ ε̃(t+k) ε̃(t) / Σ ε̃² with ε̃ = ε − mean ε (biased estimator), lags 0..M;
        band 1.96/√N; Q = N(N+2) Σ_{k=1..M} r(k)²/(N−k) ~ χ²(M) for white ε.
    """
    e = np.asarray(residuals, float)
    e = e - e.mean()
    n = e.size
    m = max(1, min(int(max_lag), n // 4))
    lags = np.arange(0, m + 1)
    energy = float(e @ e)
    if energy == 0.0 or not np.isfinite(energy):
        r = np.zeros(m + 1)
        r[0] = 1.0
        return CorrelationTest(lags, r, 1.96 / np.sqrt(n), 0.0, 0.0, 1.0, True)
    r = _xcorr(e, e, m)[m:] / energy
    bound = 1.96 / np.sqrt(n)
    q = float(n * (n + 2) * np.sum(r[1:] ** 2 / (n - lags[1:])))
    p = float(chdtrc(m, q))
    frac = float(np.mean(np.abs(r[1:]) > bound))
    return CorrelationTest(lags, r, float(bound), frac, q, p, p >= alpha)


def cross_correlation(residuals: np.ndarray, u: np.ndarray, max_lag: int = 25, alpha: float = 0.05) -> CorrelationTest:
    """Residual–input cross-correlation test (MATLAB ``resid``).

    r_εu(k) = Σ ε̃(t+k) ũ(t) / √(Σ ε̃² Σ ũ²) for k = −M..M (means removed). For a correct
    model ε is independent of past inputs; with ε white, N Σ r² ~ χ²(2M+1) and every
    |r| < 1.96/√N with 95 % probability. (A strongly coloured input, like a bang-bang
    pulse, makes the band approximate.)
    """
    e = np.asarray(residuals, float)
    x = np.asarray(u, float)
    e = e - e.mean()
    x = x - x.mean()
    n = e.size
    m = max(1, min(int(max_lag), n // 4))
    lags = np.arange(-m, m + 1)
    scale = float(np.sqrt((e @ e) * (x @ x)))
    bound = 1.96 / np.sqrt(n)
    if scale == 0.0 or not np.isfinite(scale):
        # a constant input (e.g. a validation part after the manoeuvre) carries no
        # information to correlate with: the test is undefined, not passed
        return CorrelationTest(lags, np.zeros(lags.size), float(bound), 0.0, float("nan"), float("nan"), None)
    r = _xcorr(e, x, m) / scale
    s = float(n * np.sum(r**2))
    p = float(chdtrc(lags.size, s))
    frac = float(np.mean(np.abs(r) > bound))
    return CorrelationTest(lags, r, float(bound), frac, s, p, p >= alpha)


# --------------------------------------------------------------------------- signals


def decimation_filter(q: int) -> np.ndarray:
    """Anti-aliasing FIR of :func:`decimate`: ``firwin(20q + 1, 1/q, window='hamming')``.

    The filter ``scipy.signal.decimate(ftype='fir')`` designs: linear phase, cut-off at
    the new Nyquist frequency (−6 dB there), stop-band ≈ −53 dB (Hamming).
    """
    import scipy.signal

    return scipy.signal.firwin(20 * q + 1, 1.0 / q, window="hamming")


DECIMATION_FILTERS = ("zero_phase", "causal")


def decimate(x: np.ndarray, q: int, filter: str = "zero_phase") -> np.ndarray:
    """Anti-aliased decimation by an integer factor ``q``.

    ``filter`` picks how: ``zero_phase`` (below, 0.1's behaviour) or ``causal`` — the same FIR
    applied causally, output k = Σ_j h_j x(kq − j) (``scipy.signal.upfirdn``, zeros before the
    record), so the filter's delay of 10q input samples stays in both u and y. Why offer the
    causal one: a zero-phase filter is non-causal, and equation-error ARX with built-in
    integrators fitted to zero-phase-filtered data gets a spurious real pole beyond −1
    (docs/contract.md §4, docs/identification.md, tests/test_identify_structures.py).

    Output sample k is the filtered signal at input sample k·q, so times stay aligned
    (t_k = k q Ts). Same filter and alignment as ``scipy.signal.decimate(x, q,
    ftype='fir', zero_phase=True)``, which calls ``resample_poly`` — but the signal is
    extended by a straight line fitted to its ends (``padtype='line'``) instead of
    zeros, so a record that ends away from zero (the tip after a manoeuvre) does not get
    a spurious filter transient at its end.

    Why FIR and zero phase: identification is offline, so a non-causal filter is fine;
    a linear-phase FIR with its delay removed adds no phase distortion, and applying the
    same linear filter to u and y keeps their input–output relation (filters commute
    with an LTI system), unlike the default Chebyshev IIR which has passband ripple.
    """
    x = np.asarray(x, dtype=float)
    q = int(q)
    if filter not in DECIMATION_FILTERS:
        raise ValueError(f"unknown decimation filter {filter!r}; allowed: {', '.join(DECIMATION_FILTERS)}")
    if q == 1:
        return x.copy()
    import scipy.signal

    if filter == "causal":
        return scipy.signal.upfirdn(decimation_filter(q), x, up=1, down=q)[: -(-x.size // q)]
    return scipy.signal.resample_poly(x, 1, q, window=decimation_filter(q), padtype="line")


def _nperseg(n: int) -> int:
    return int(min(n, max(256, 1 << int(np.round(np.log2(max(n, 2) / 4))))))


def empirical_frf(u: np.ndarray, y: np.ndarray, sample_time: float, nperseg: int | None = None):
    """H1 frequency-response estimate Ĝ(f) = S_uy(f) / S_uu(f) (Welch, Hann windows, 50 % overlap).

    Parameters
    ----------
    u, y : ndarray
        Input and output records.
    sample_time : float
        Ts, s.
    nperseg : int, optional
        Welch segment length (default: the power of two nearest N/4, at least 256: about seven
        averages, so the resonances of a transient record stay resolved).

    Returns
    -------
    frequencies_hz : ndarray
    frf : ndarray of complex
        Units of y per unit of u.
    coherence : ndarray
        Magnitude-squared coherence |S_uy|² / (S_uu S_yy), in [0, 1].
    """
    fs = 1.0 / sample_time
    seg = nperseg or _nperseg(len(u))
    f, (suu, syy, suy) = _welch(np.asarray(u, float), np.asarray(y, float), fs, seg)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = suy / suu
        coh = np.abs(suy) ** 2 / (suu * syy)
    return f, h, coh


def spectrum(x: np.ndarray, sample_time: float, nperseg: int | None = None):
    """Welch power spectral density (Hann, 50 % overlap): (frequencies Hz, PSD in units²/Hz)."""
    seg = nperseg or _nperseg(len(x))
    f, (pxx,) = _welch(np.asarray(x, float), None, 1.0 / sample_time, seg)
    return f, pxx


def _welch(x: np.ndarray, y: np.ndarray | None, fs: float, nperseg: int):
    """Welch estimates with ``scipy.signal.welch``/``csd``'s defaults, in numpy.

    Periodic Hann window of ``nperseg`` samples, 50 % overlap (``noverlap = nperseg // 2``),
    each segment's mean removed, one-sided density scaling ``1 / (fs Σ w²)`` with the
    non-DC (and non-Nyquist) bins doubled, the segments averaged. Equal to scipy's up to
    rounding (FFT implementation).

    Returns
    -------
    f : ndarray
        Frequencies, Hz.
    spectra : tuple of ndarray
        ``(S_xx,)`` when ``y`` is None, else ``(S_xx, S_yy, S_xy)`` with ``S_xy = E[conj(X) Y]``
        (scipy's ``csd(x, y)`` convention).
    """
    n = x.size
    seg = int(min(nperseg, n))
    step = seg - seg // 2
    k = np.arange(seg)
    win = 0.5 - 0.5 * np.cos(2.0 * np.pi * k / seg)  # scipy.signal.get_window("hann", seg): periodic
    scale = 1.0 / (fs * float(win @ win))
    starts = np.arange(0, n - seg + 1, step)
    idx = starts[:, None] + k[None, :]

    def spec(s):
        seg_ = s[idx]
        seg_ = seg_ - seg_.mean(axis=1, keepdims=True)
        return np.fft.rfft(seg_ * win, axis=1)

    def avg(p):
        p = p.mean(axis=0) * scale
        if seg % 2:
            p[1:] *= 2.0
        else:
            p[1:-1] *= 2.0
        return p

    f = np.fft.rfftfreq(seg, 1.0 / fs)
    X = spec(x)
    if y is None:
        return f, (avg((X.conj() * X).real),)
    Y = spec(y)
    return f, (avg((X.conj() * X).real), avg((Y.conj() * Y).real), avg(X.conj() * Y))
