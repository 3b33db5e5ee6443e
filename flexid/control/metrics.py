"""Closed-loop metrics (docs/contract.md §4 "Step metrics"; paper Sec. 4, Figs. 13-15).

Pure numerical core: numpy/scipy only, no file I/O, no config objects.

* :func:`step_info` -- step-response metrics as MATLAB's ``stepinfo``: rise time between two
  fractions of the final value (interpolated between samples), settling time (interpolated),
  overshoot, undershoot, peak and peak time; well defined (``inf``/``nan`` with flags) for a
  response that never rises, never settles or diverges.
* :func:`stability_margins` -- gain, phase and stability margins of a discrete loop transfer
  function evaluated on the unit circle (the conventions of python-control's ``stability_margins``).
* :func:`effort` and :func:`residual_vibration` -- peak/RMS summaries used by the evaluate stage.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class StepInfo:
    """Step-response metrics (the fields of MATLAB's ``stepinfo`` plus flags).

    Attributes
    ----------
    rise_time : float
        Time from the low to the high rise limit (default 10 % to 90 %) of the step
        ``final_value - y[0]``, s; ``inf`` if the high limit is never reached.
    settling_time : float
        Time after which ``|y - final_value|`` stays within ``settling_band`` times the step, s
        (measured from the first sample); ``inf`` if the response is still outside the band
        at the last sample.
    overshoot_percent : float
        ``100 (max y - final) / (final - initial)`` (for a negative step the mirrored
        quantity), clipped at 0, %.
    undershoot_percent : float
        How far the response goes the wrong way first, in % of the step, clipped at 0.
    peak : float
        Largest ``|y|``, output units.
    peak_time : float
        Time of the peak, s.
    final_value : float
        The final value the metrics refer to (the DC gain times the reference for a stable loop).
    steady_state_error : float
        ``(reference - final_value) / reference``, 1 (``nan`` if no reference was given).
    end_error : float
        ``(reference - y[-1]) / reference`` at the end of the record, 1.
    rose, settled, finite : bool
        Whether the high rise limit was reached, whether the response ended inside the band,
        and whether every sample was finite.
    """

    rise_time: float
    settling_time: float
    overshoot_percent: float
    undershoot_percent: float
    peak: float
    peak_time: float
    final_value: float
    steady_state_error: float
    end_error: float
    rose: bool
    settled: bool
    finite: bool


def _crossing_time(t: np.ndarray, y: np.ndarray, i: int, level: float) -> float:
    """Linear interpolation of the time where y crosses ``level`` between samples i-1 and i."""
    if i == 0:
        return float(t[0])
    y0, y1 = y[i - 1], y[i]
    if y1 == y0:
        return float(t[i])
    frac = (level - y0) / (y1 - y0)
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def step_info(
    t: np.ndarray,
    y: np.ndarray,
    *,
    final_value: float | None = None,
    reference: float | None = None,
    settling_band: float = 0.02,
    rise_limits: tuple[float, float] = (0.1, 0.9),
) -> StepInfo:
    """Step metrics of a sampled response, as MATLAB's ``stepinfo(y, t, yfinal)``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s, increasing (t[0] is the time of the step, y[0] the value before it).
    y : array_like, shape (n,)
        Response, output units.
    final_value : float, optional
        Steady-state value ``yfinal``; default ``y[-1]``. Pass the DC gain times the
        reference for a stable loop (docs/contract.md §4).
    reference : float, optional
        Step amplitude, for the relative steady-state error.
    settling_band : float
        Settling band as a fraction of the step ``|final - initial|`` (MATLAB: 0.02).
    rise_limits : (float, float)
        Fractions of the step between which the rise time is measured (MATLAB: 0.1, 0.9).

    Returns
    -------
    StepInfo

    Notes
    -----
    * Rise time: ``t_high`` is the first (interpolated) crossing of
      ``initial + high * step``; ``t_low`` the last crossing of ``initial + low * step``
      before ``t_high`` (so an initial undershoot of a non-minimum-phase loop does not count).
    * Settling time: the last sample outside the band is found; the exit from the band is
      interpolated between it and the next sample, as MATLAB does.
    * A response with a non-finite sample (a diverging loop) gets every time ``inf`` and
      every amplitude ``nan`` except the peak (``inf``).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1 or t.size < 2:
        raise ValueError(f"t and y must be 1-D arrays of the same length >= 2, got {t.shape} and {y.shape}")
    lo, hi = rise_limits
    if not 0 <= lo < hi <= 1:
        raise ValueError(f"rise_limits must satisfy 0 <= low < high <= 1, got {rise_limits}")
    nan, inf = float("nan"), float("inf")
    finite = bool(np.isfinite(y).all())
    r = float(reference) if reference is not None else nan
    if not finite:
        return StepInfo(inf, inf, nan, nan, inf, inf, nan, nan, nan, False, False, False)

    y0 = float(y[0])
    yf = float(y[-1]) if final_value is None else float(final_value)
    end_error = (r - float(y[-1])) / r if reference is not None else nan
    sse = (r - yf) / r if reference is not None and np.isfinite(yf) else nan

    ipk = int(np.argmax(np.abs(y)))
    peak, peak_time = float(abs(y[ipk])), float(t[ipk] - t[0])

    step = yf - y0
    if not np.isfinite(yf) or step == 0:
        # no step to measure against: relative metrics are undefined
        return StepInfo(nan, nan, nan, nan, peak, peak_time, yf, sse, end_error, False, False, True)

    # work on the normalised response: 0 before the step, 1 at the final value
    s = (y - y0) / step
    tr = t - t[0]

    # rise time
    above = np.nonzero(s >= hi)[0]
    if above.size == 0:
        rise, rose = inf, False
    else:
        ih = int(above[0])
        t_high = _crossing_time(tr, s, ih, hi)
        below = np.nonzero(s[: ih + 1] < lo)[0]
        t_low = _crossing_time(tr, s, int(below[-1]) + 1 if below.size else 0, lo)
        rise, rose = t_high - t_low, True

    # settling time
    err = np.abs(s - 1.0)
    outside = np.nonzero(err > settling_band)[0]
    if outside.size == 0:
        settling, settled = 0.0, True
    elif outside[-1] == s.size - 1:
        settling, settled = inf, False
    else:
        i = int(outside[-1]) + 1
        e0, e1 = err[i - 1], err[i]
        frac = (e0 - settling_band) / (e0 - e1) if e0 != e1 else 1.0
        settling, settled = float(tr[i - 1] + frac * (tr[i] - tr[i - 1])), True

    overshoot = max(0.0, float(np.max(s)) - 1.0) * 100.0
    undershoot = max(0.0, -float(np.min(s))) * 100.0
    return StepInfo(
        float(rise), float(settling), overshoot, undershoot, peak, peak_time, yf, sse, end_error, rose, settled, True
    )


@dataclass(frozen=True)
class Margins:
    """Classical margins of a loop ``L`` under unity negative feedback.

    Attributes
    ----------
    gain_margin : float
        ``1/|L|`` at the phase crossover (``L`` real and negative) whose margin is nearest
        to 1 in the log sense (python-control's choice), 1; ``inf`` if there is none.
    gain_margin_db : float
        ``20 log10(gain_margin)``, dB.
    phase_margin_deg : float
        ``180° + arg L`` at the gain crossover (``|L| = 1``) with the smallest ``|margin|``,
        in (-180, 180], degrees; ``inf`` if ``|L|`` never crosses 1.
    stability_margin : float
        Smallest distance of ``L`` from -1 on the grid (``1/max|S|``), 1.
    phase_crossover_hz, gain_crossover_hz : float
        Frequencies of the two crossovers, Hz (``nan`` if none).
    """

    gain_margin: float
    gain_margin_db: float
    phase_margin_deg: float
    stability_margin: float
    phase_crossover_hz: float
    gain_crossover_hz: float


def bisect_roots(f: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, sign_lo: np.ndarray,
                 rtol: float = 1e-13) -> np.ndarray:
    """Roots of ``f`` in every bracket ``[lo_i, hi_i]`` at once, by bisection.

    Parameters
    ----------
    f : callable
        Vectorised: ``f(x)`` for an array ``x`` returns ``f`` at each point.
    lo, hi : ndarray
        Brackets with ``0 < lo < hi``; ``f`` changes sign across each.
    sign_lo : ndarray
        ``sign(f(lo))`` (±1).
    rtol : float
        Relative width at which a bracket is resolved; its midpoint is returned.

    Returns
    -------
    ndarray
        One root per bracket: of the resolved bracket's ends and its false-position point, the
        one where ``|f|`` is least. Every step halves
        all brackets with one call of ``f`` on all midpoints, so the ``ceil(log2(width / (rtol lo)))``
        steps cost as many vectorised calls, not a scalar call per step per root (Brent's method
        in a loop).
    """
    a, b = np.array(lo, dtype=float), np.array(hi, dtype=float)
    if a.size == 0:
        return a
    sa = np.asarray(sign_lo, dtype=float)
    fa, fb = np.asarray(f(a), dtype=float), np.asarray(f(b), dtype=float)
    steps = int(np.ceil(np.log2(max(float(np.max((b - a) / (rtol * a))), 1.0))))
    for _ in range(steps):
        m = 0.5 * (a + b)
        fm = np.asarray(f(m), dtype=float)
        same = np.sign(fm) == sa  # the root lies above m (a non-finite value keeps the lower half)
        a, fa = np.where(same, m, a), np.where(same, fm, fa)
        b, fb = np.where(same, b, m), np.where(same, fb, fm)
    # one false-position step on the resolved bracket: f is linear there, so this lands on the zero
    # itself (a steep f, e.g. Im L beside a lightly damped resonance, is far from 0 at the midpoint)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a + (b - a) * fa / (fa - fb)
    x = np.where(np.isfinite(x) & (x >= a) & (x <= b), x, 0.5 * (a + b))
    # of the three points the one where |f| is least (as Brent's method returns its best point):
    # a loop evaluated near z = 1 is noisy at this resolution
    cand = np.stack([x, a, b])
    err = np.abs(np.stack([np.asarray(f(x), dtype=float), fa, fb]))
    err = np.where(np.isfinite(err), err, np.inf)
    return cand[np.argmin(err, axis=0), np.arange(x.size)]


def stability_margins(
    loop: Callable[[np.ndarray], np.ndarray], sample_time: float, *, points: int = 20000, decades: float = 9.0
) -> Margins:
    """Gain, phase and stability margins of a discrete loop on the unit circle.

    Parameters
    ----------
    loop : callable
        ``loop(z) -> L(z)`` for an array of complex ``z`` on the unit circle (vectorised).
    sample_time : float
        Sample time Ts of the loop, s; frequencies run up to Nyquist ``π/Ts`` rad/s.
    points : int
        Log-spaced grid points between ``π/Ts · 10^-decades`` and ``π/Ts``; every sign
        change on the grid is refined by :func:`bisect_roots` to 1e-13 relative.
    decades : float
        Span of the grid below Nyquist.

    Returns
    -------
    Margins

    Notes
    -----
    Phase crossovers are roots of ``Im L(e^{jωTs}) = 0`` with ``Re L < 0`` (a sign change
    of ``Im L`` through a pole of ``L`` on the circle is rejected); gain crossovers are
    roots of ``log|L| = 0``. Crossovers closer together than the grid spacing can be
    missed; the grid resolves a resonance with damping ratio down to ~1e-3.
    """
    wn = np.pi / sample_time
    w = np.geomspace(wn * 10.0**-decades, wn, points)
    w[-1] = wn

    def L(wv):
        return np.asarray(loop(np.exp(1j * np.asarray(wv, dtype=float) * sample_time)), dtype=complex)

    Lw = L(w)
    ok = np.isfinite(Lw)
    im = Lw.imag
    with np.errstate(divide="ignore"):
        lm = np.log(np.abs(Lw))

    def roots(f_grid, f, accept):
        s = np.sign(f_grid)
        idx = np.nonzero((s[:-1] * s[1:] < 0) & ok[:-1] & ok[1:])[0]
        found = bisect_roots(f, w[idx], w[idx + 1], s[idx])
        found = found[accept(found)] if found.size else found
        on_grid = w[np.nonzero((f_grid == 0) & ok)[0]]  # exact zeros on the grid
        if on_grid.size:
            found = np.concatenate([found, on_grid[accept(on_grid)]])
        return np.sort(found)

    def lm_f(x):
        with np.errstate(divide="ignore"):
            return np.log(np.abs(L(x)))

    def is_real_negative(x):
        v = L(x)
        return np.isfinite(v) & (v.real < 0) & (np.abs(v.imag) <= 1e-6 * np.abs(v))

    w180 = roots(im, lambda x: L(x).imag, is_real_negative)
    # Nyquist: L(-1) is real for a real system; a negative value is a phase crossover
    if ok[-1] and Lw[-1].real < 0 and abs(Lw[-1].imag) <= 1e-9 * abs(Lw[-1]) and not (w180.size and np.isclose(w180[-1], wn)):
        w180 = np.append(w180, wn)
    wc = roots(np.where(np.isfinite(lm), lm, np.sign(lm)), lm_f, lambda x: np.ones(x.shape, dtype=bool))

    nan, inf = float("nan"), float("inf")
    if w180.size:
        with np.errstate(divide="ignore"):
            gms = 1.0 / np.abs(L(w180))
            pick = int(np.argmin(np.abs(np.log(gms))))
        gm, wpc = float(gms[pick]), float(w180[pick])
    else:
        gm, wpc = inf, nan
    if wc.size:
        pms = np.remainder(np.angle(L(wc), deg=True), 360.0) - 180.0
        pick = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[pick]), float(wc[pick])
    else:
        pm, wgc = inf, nan
    sm = nan
    if ok.any():  # min |1 + L| on the circle = 1/Ms
        peak = sensitivity_peak(L, w[ok], Lw[ok])
        sm = float(1.0 / peak) if peak > 0 else inf
    with np.errstate(divide="ignore"):
        gm_db = float(20 * np.log10(gm)) if gm > 0 else -inf
    return Margins(gm, gm_db, pm, sm, wpc / (2 * np.pi), wgc / (2 * np.pi))


def sensitivity_peak(L: Callable[[np.ndarray], np.ndarray], w: np.ndarray, Lw: np.ndarray) -> float:
    """Ms = max |1/(1 + L)| on the unit circle: ``L(ω)`` the loop at ``exp(jωTs)`` (vectorised, ω in rad/s),
    ``Lw`` its values on the ascending grid ``w`` (rad/s), every local maximum of ``|S|`` near the grid's largest
    refined (:func:`flexid.control.frequency.refined_peak`): the grid alone misses the top of sharp peaks."""
    from flexid.control.frequency import refined_peak

    def S(x):  # called inside the errstate below, as refined_peak's searches run
        return 1.0 / np.abs(1.0 + L(x))

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return refined_peak(S, w, 1.0 / np.abs(1.0 + Lw))


def effort(torque: np.ndarray) -> dict:
    """Peak ``max|τ|`` and RMS of a control signal (same units as ``torque``)."""
    x = np.asarray(torque, dtype=float)
    if not np.isfinite(x).all():
        return {"peak": float("inf"), "rms": float("inf")}
    with np.errstate(over="ignore"):  # a diverging loop's 1e200: its square is inf, said without a RuntimeWarning
        rms = float(np.sqrt(np.mean(x * x)))
    return {"peak": float(np.max(np.abs(x))), "rms": rms}


def residual_vibration(t: np.ndarray, deflection: np.ndarray, settling_time: float) -> float:
    """RMS of the elastic tip deflection after the settling time, m.

    ``nan`` when the response never settled within the record (nothing to measure), ``inf``
    when the deflection is not finite.
    """
    t = np.asarray(t, dtype=float)
    w = np.asarray(deflection, dtype=float)
    if not np.isfinite(w).all():
        return float("inf")
    after = w[(t - t[0]) >= settling_time]
    if not np.isfinite(settling_time) or after.size == 0:
        return float("nan")
    return float(np.sqrt(np.mean(after * after)))


def deviation(y_disturbed: np.ndarray, y_nominal: np.ndarray) -> dict:
    """Peak and RMS (:func:`effort`) of the deviation a disturbance causes, ``y_disturbed - y_nominal``.

    Two diverged responses (inf − inf) give an infinite deviation, without numpy's RuntimeWarning on stderr.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        d = np.asarray(y_disturbed, dtype=float) - np.asarray(y_nominal, dtype=float)
    return effort(d)

