"""The minimum-duration robust shaper on the controller grid, by linear programming (docs/shaping.md, S6).

The closed-form shapers of :mod:`flexid.control.shaping` cancel each mode at one frequency and buy
robustness by convolution (each ZVD/ZVDD derivative adds half a period, and the modes' durations
add). When each mode is known to lie in a band of frequencies — a payload the arm must carry, the
spread of the FD variants — the shortest shaper on the grid ``t_n = n Δt`` that keeps every mode's
residual vibration (S1) at or below ``V`` on its whole band is a linear program in the amplitudes
(the specified-insensitivity idea of Singhose, Derezinski & Singer 1996, posed on the sample grid,
for all modes at once):

    minimise s  over  A_0 … A_N ≥ 0,  Σ A_n = 1,
    subject to  Re(e^{−jθ_m} Σ_n A_n c_n(ω)) ≤ s cos(π/M)   for every sampled ω and θ_m = 2πm/M     (S6)

with ``c_n(ω) = e^{ζω(t_n − t_N)} e^{jω_d t_n}`` the terms of (S1). The M half-planes are the sides
of the regular M-gon inscribed in the circle of radius ``s``, so each sampled ``|Σ A_n c_n| ≤ s``.
The ω samples start ``Δω t_N ≤`` :data:`PHASE_STEP` apart; the V of the solution is then evaluated
on a grid :data:`REFINE` times finer and any finer point above ``s`` is added (cutting planes), so
the reported V is that of the impulses returned, not of the samples. ``s*(N)`` does not increase
with N (the solution at N, padded with a zero impulse, is feasible at N + 1 with every ``c_n``
scaled by ``e^{−ζωΔt} ≤ 1``), so the shortest N with ``V ≤ tolerance`` is found by bisection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LPShaper", "lp_shaper", "band_residual", "DIRECTIONS", "PHASE_STEP", "REFINE", "MAX_LP_BYTES"]

#: sides of the polygon bounding |Σ A c| (its circumradius is s: |·| ≤ s exactly at the samples)
DIRECTIONS = 16
#: spacing of the sampled ω: Δω · t_N ≤ this (rad)
PHASE_STEP = 0.2
#: the check grid is this many times finer than the sampled ω
REFINE = 32
#: cutting-plane rounds per LP (points of the finer grid above s added each round)
ROUNDS = 6
#: the most memory one trial's matrices may take, bytes (:func:`_lp_bytes`). It grows as the highest band
#: frequency × N²: a 1 Hz and a 60 Hz mode on [0.5, 2] at 4 ms (N up to 2000) asked for tens of GB and ended in a
#: MemoryError (or the machine's swap); the shipped bands take 3 MB
MAX_LP_BYTES = 2**30


@dataclass(frozen=True)
class LPShaper:
    """The LP's answer: ``samples`` (from 0) and ``amplitudes`` (sum 1) on the grid, and the largest
    residual (S1) of those impulses on each mode's band, evaluated on the check grid."""

    samples: np.ndarray
    amplitudes: np.ndarray
    band_residuals: tuple


def _omegas(f: float, band, t_span: float, refine: int = 1) -> np.ndarray:
    """Angular frequencies (rad/s) over ``f × band``, ``Δω t_span ≤ PHASE_STEP / refine`` apart, ends included."""
    lo, hi = 2.0 * np.pi * f * float(band[0]), 2.0 * np.pi * f * float(band[1])
    count = max(2, int(np.ceil((hi - lo) * max(t_span, 1e-12) * refine / PHASE_STEP)) + 1)
    return np.linspace(lo, hi, count) if hi > lo else np.array([lo])


def _terms(t: np.ndarray, w: np.ndarray, zeta: float) -> np.ndarray:
    """``c_n(ω)`` of (S6), shape (len(w), len(t)): ``e^{ζω(t_n − t_N)} e^{jω_d t_n}``."""
    wd = w * np.sqrt(1.0 - zeta * zeta)
    return np.exp(zeta * w[:, None] * (t - t[-1])[None, :]) * np.exp(1j * wd[:, None] * t[None, :])


def band_residual(times, amplitudes, frequency_hz: float, zeta: float, band, refine: int = REFINE) -> float:
    """The largest (S1) of the impulses over ``frequency_hz × band`` (ratios), on the check grid."""
    t = np.asarray(times, dtype=float)
    a = np.asarray(amplitudes, dtype=float)
    w = _omegas(frequency_hz, band, float(t[-1] - t[0]), refine)
    return float(np.max(np.abs(_terms(t, w, zeta) @ a)) / a.sum())


def _solve(N: int, dt: float, modes, directions: int, limit: float, proof: bool = False):
    """(S6) for N + 1 samples: ``(s, amplitudes)`` with the cutting planes, or ``(inf, None)`` if the LP
    fails or ``s`` exceeds ``limit`` (more points can only raise it, so the rounds stop there).

    ``proof``: stop as soon as the amplitudes' V on the check grid is ≤ ``limit`` (they show that N
    samples suffice; the design itself is then solved to the end).
    """
    # imported here: scipy.optimize costs ~0.3 s to import, and most runs shape nothing
    from scipy.optimize import linprog

    t = np.arange(N + 1) * dt
    theta = np.exp(-1j * 2.0 * np.pi * np.arange(directions) / directions)
    points = [_omegas(f, band, t[-1]) for f, _, band in modes]
    fine = [_omegas(f, band, t[-1], REFINE) for f, _, band in modes]  # the check grid: fixed for this N
    fine_terms = [_terms(t, w, z) for w, (_, z, _) in zip(fine, modes)]
    a = None
    for _ in range(ROUNDS):
        rows = np.concatenate([(theta[:, None, None] * _terms(t, w, z)[None]).real.reshape(-1, N + 1)
                               for w, (_, z, _) in zip(points, modes)])
        c = np.zeros(N + 2)
        c[-1] = 1.0
        A_ub = np.hstack([rows, np.full((rows.shape[0], 1), -np.cos(np.pi / directions))])
        A_eq = np.ones((1, N + 2))
        A_eq[0, -1] = 0.0
        res = linprog(c, A_ub=A_ub, b_ub=np.zeros(rows.shape[0]), A_eq=A_eq, b_eq=[1.0],
                      bounds=[(0.0, None)] * (N + 2), method="highs")
        if res.status != 0 or res.x[-1] > limit:
            return float("inf"), None
        s, a = float(res.x[-1]), np.clip(res.x[:-1], 0.0, None)
        added, worst = False, 0.0
        for i in range(len(modes)):
            v = np.abs(fine_terms[i] @ a) / a.sum()
            worst = max(worst, float(v.max()))
            over = fine[i][v > s * (1.0 + 1e-6)]
            if over.size:
                points[i] = np.union1d(points[i], over)
                added = True
        if not added or (proof and worst <= limit):
            break
    return s, a


def _lp_bytes(N: int, dt: float, modes) -> int:
    """The peak memory (bytes) of the LP of (S6) for N + 1 samples (:data:`MAX_LP_BYTES`), before its cutting planes.

    Per impulse: the check grid's terms (REFINE × the sampled ω of every mode; complex, with their real and complex
    temporaries: 40 B each) and the constraint rows (DIRECTIONS per sampled ω: the complex products, their real
    parts, the stacked ``A_ub`` and the solver's sparse copy, ~96 B each).
    """
    t_N = N * dt
    points = sum(_omegas(f, band, t_N).size for f, _, band in modes)
    fine = sum(_omegas(f, band, t_N, REFINE).size for f, _, band in modes)
    return (N + 2) * (40 * fine + 96 * DIRECTIONS * points)


def _trimmed(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Samples with an amplitude above 1e-12 of the largest (the solver's zeros), shifted to start at 0,
    renormalised to sum 1 (V moves by ≤ 1e-12 per dropped impulse)."""
    n = np.flatnonzero(a > 1e-12 * a.max())
    return (n - n[0]).astype(np.int64), a[n] / a[n].sum()


def lp_shaper(frequencies_hz, dampings, bands, tolerance: float, time_step: float, max_samples: int) -> LPShaper:
    """The shortest shaper on the grid ``time_step`` (s) with (S1) ≤ ``tolerance`` on every mode's band (S6).

    Parameters
    ----------
    frequencies_hz, dampings : sequence of float
        Design frequency (Hz) and damping ratio of each mode.
    bands : sequence of (float, float)
        Per mode, the ratios ``(low, high)`` of the true to the design frequency the limit must hold on.
    tolerance : float
        The limit V on (S1), in (0, 1).
    time_step : float
        The grid, s.
    max_samples : int
        The longest shaper tried (its last impulse at ``max_samples − 1``).

    Raises
    ------
    ValueError
        If no shaper of at most ``max_samples`` samples meets the limit.
    """
    modes = [(float(f), float(z), (float(b[0]), float(b[1]))) for f, z, b in zip(frequencies_hz, dampings, bands)]

    def check(N: int, proof: bool = True):
        s, a = _solve(N, time_step, modes, DIRECTIONS, tolerance, proof)
        if a is None:
            return None
        n, amp = _trimmed(a)
        worst = tuple(band_residual(n * time_step, amp, f, z, band) for f, z, band in modes)
        return (n, amp, worst) if max(worst) <= tolerance else None

    last = int(max_samples) - 1
    lo, hi, best = 0, 1, None  # N = 0 (one impulse) leaves V = 1; double N until one meets the limit
    while best is None:
        hi = min(hi, last)
        if (need := _lp_bytes(hi, time_step, modes)) > MAX_LP_BYTES:
            raise ValueError(f"no shaper of at most {lo + 1} samples ({lo * time_step:g} s) keeps the residual vibration "
                             f"≤ {tolerance:g} on the bands {[list(b) for *_, b in modes]}, and the next trial ({hi + 1} "
                             f"samples) needs {need / 2**30:.3g} GiB (at most {MAX_LP_BYTES / 2**30:g}): narrow the "
                             f"bands, raise tolerance, or shape the highest modes by a closed-form kind (kinds: [lp, zvd])")
        best = check(hi) if hi >= 1 else None
        if best is None and hi >= last:
            raise ValueError(f"no shaper of at most {max_samples} samples ({last * time_step:g} s) keeps the residual "
                             f"vibration ≤ {tolerance:g} on the bands {[list(b) for *_, b in modes]}: raise "
                             f"tolerance or narrow the bands")
        if best is None:
            lo, hi = hi, 2 * hi
    while hi - lo > 1:  # then bisect: the shortest N that meets it
        mid = (lo + hi) // 2
        found = check(mid)
        if found is None:
            lo = mid
        else:
            hi, best = mid, found
    final = check(hi, proof=False)  # the design: the LP at the shortest N solved to the end
    return LPShaper(*(final if final is not None else best))
