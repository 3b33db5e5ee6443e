"""Frequency-domain measures of a population of loops on the tuning plants (:class:`LoopFrequency`):
the sensitivity peak Ms as the refined peak of ``|S| = 1/|1 + L|`` on the unit circle, and the
closed loops' stability by the argument principle (the Nyquist count), both from one evaluation of
``f = 1 + C_fb G`` on a frequency grid per population. ``docs/tuning.md`` ("Ms and stability").

*Ms.* The grid (:func:`flexid.control.robust.frequency_grid`: 3 000 log points and 81 around each
lightly damped plant pole) misses the top of sharp peaks. Every local maximum of ``|S|`` on the
grid within :data:`REFINE_RATIO` of the grid's largest is refined by a golden-section search
between its grid neighbours to :data:`REFINE_RTOL` in frequency, i.e. far below 1e-6 in ``|S|``;
Ms is the largest of the grid values and the refined peaks (never below the grid value).

*Stability.* With ``f = 1 + L = det(zI − A_cl)/det(zI − A_ol)`` (plant and controller realised
together), the closed contour Γ — the unit circle, bulged outwards around ``z = 1`` by a half
circle of radius δ ≈ 3e-9 so that the integrators' poles lie inside — satisfies
``wind_Γ(f) = Z_in − P_in``. The closed loop has ``n_out − wind`` poles outside Γ, ``n_out`` the
open-loop poles outside Γ (the plant's, counted once; the controller's are inside). The winding is
counted on the upper half (the lower half mirrors it) by crossings of the negative real axis; it is
trusted only where every step between contour points turns ``f`` by less than 90° (so no
crossing can hide between two points) and ``f`` is finite: elsewhere the caller decides by
eigenvalues. A closed-loop pole within δ of ``z = 1`` outside the unit circle would be missed (a
drift slower than 1e-9 per sample).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: local maxima of |S| refined: those within this factor of the grid's largest (|S| ≥ ratio · Ms_grid)
REFINE_RATIO = 0.8
#: relative width in frequency at which a refinement stops
REFINE_RTOL = 1e-9
#: at most this many local maxima refined per loop and plant (the largest come first on the grid)
MAX_PEAKS = 12
#: log points below the grid's lowest frequency, down to π/Ts·1e-9, before the bulge around z = 1
LOW_POINTS = 24
BULGE_POINTS = 24


@dataclass
class Scan:
    """Per plant and candidate (nplants, P): ``ms`` (refined, or the grid's before :meth:`LoopFrequency.refine`),
    ``ms_grid``, ``stable`` (the Nyquist count says so), ``valid`` (the count is trusted); for the
    refinement, ``minf2`` (least ``|1 + L|²`` on the grid), the grid indices ``loc`` (nplants, P,
    :data:`MAX_PEAKS`) of the ``nloc`` local maxima of |S| to refine, and the controller's
    ``residues`` (``dy, rI, rf`` of :meth:`flexid.control.pid.PIDStructure.feedback_residues`)."""

    ms: np.ndarray
    ms_grid: np.ndarray
    stable: np.ndarray
    valid: np.ndarray
    minf2: np.ndarray
    loc: np.ndarray
    nloc: np.ndarray
    residues: tuple


class LoopFrequency:
    """The contour and the plants' responses on it, for :meth:`scan` of populations.

    Parameters
    ----------
    plants : sequence of LoopPlant
    kernel_plants : sequence of KernelPlant
        The same plants as :mod:`flexid.control.kernel` steps them (modal blocks or ARX), for
        evaluating ``G`` between grid points.
    structure : PIDStructure
    w : ndarray
        The grid (rad/s, ascending, up to π/Ts).
    """

    def __init__(self, plants, kernel_plants, structure, w: np.ndarray):
        self.structure = structure
        Ts = structure.Ts
        self.Ts = Ts
        w = np.asarray(w, dtype=float)
        wn = np.pi / Ts
        # the bulge's radius: 1e-9 of Nyquist, or 100 times the spread of the plants' poles at
        # z = 1 (a rigid body's double pole splits by rounding, ~4e-8 on the ZOH beam) if larger
        near = [np.abs(lam - 1.0)[np.abs(lam - 1.0) < 1e-5] for lam in (np.linalg.eigvals(p.A) for p in plants)]
        spread = max([float(v.max()) for v in near if v.size] + [0.0])
        w_start = max(wn * 1e-9, 100.0 * spread / Ts)
        if not w_start < 1e-3 * wn:
            raise ValueError(f"the plants' poles at z = 1 spread by {spread:.3g}: not a pole at z = 1")
        # the contour's points on the unit circle: a log run up to the grid, then the grid (its
        # points inside the bulge, ω < w_start, are off the contour: |S| ≈ 0 there anyway)
        w_low = np.geomspace(w_start, max(w[0], 10 * w_start), LOW_POINTS + 1)[:-1]
        self.wc = np.concatenate([w_low, w[w > w_low[-1]]])
        z0 = np.exp(1j * w_start * Ts)
        delta = abs(z0 - 1.0)
        phi = np.linspace(0.0, np.angle(z0 - 1.0), BULGE_POINTS)[:-1]
        zc = np.concatenate([1.0 + delta * np.exp(1j * phi), np.exp(1j * self.wc * Ts)])
        self.gstart = BULGE_POINTS - 1
        with np.errstate(divide="ignore", invalid="ignore"):
            a1 = 1.0 / (zc - 1.0)
            a2 = 1.0 / (zc - structure.pole)
            F = structure.notch.response(zc) if structure.notch is not None else np.ones(zc.size, dtype=complex)
        Gc = np.array([p.frequency_response(zc) for p in plants])
        H = np.stack([F * Gc, F * Gc * a1, F * Gc * a2], axis=1)  # (m, 3, W)
        self.H = np.ascontiguousarray(np.stack([H.real, H.imag], axis=2).reshape(len(plants), 6, -1))
        self.n_out = np.array([_outside(p.A, delta) for p in plants])
        self.kernel_plants = list(kernel_plants)
        self.plants = list(plants)
        # the notch's (g, c1, c2, d1, d2) for the compiled refinement (zeros without one)
        self.notch_c = np.array(structure.notch.coefficients()) if structure.notch is not None else np.zeros(5)

    def scan(self, G, tasks) -> Scan:
        """The Nyquist count and the grid's Ms (``ms = ms_grid``; :meth:`refine` refines it) of gains ``G`` (P, ·)
        on every plant.

        ``tasks``: a :class:`flexid.threads.TaskThreads` running the plants side by side (each
        plant's loops are independent, so the result is the same whatever its threads).
        """
        from flexid.control.kernel import compiled

        scan_contour = compiled().scan_contour
        res = tuple(np.ascontiguousarray(v, dtype=float) for v in self.structure.feedback_residues(G))
        P = res[0].size
        ratio = 1.0 / (REFINE_RATIO * REFINE_RATIO)

        def contour(i):
            minf2, wind = np.empty((1, P)), np.empty((1, P))
            valid = np.empty((1, P), dtype=np.bool_)
            loc = np.zeros((1, P, MAX_PEAKS), dtype=np.int64)
            nloc = np.zeros((1, P), dtype=np.int64)
            scan_contour(*res, self.H[i:i + 1], self.gstart, ratio, MAX_PEAKS, minf2, wind, valid, loc, nloc)
            return minf2[0], wind[0], valid[0], loc[0], nloc[0]

        parts = tasks.map(contour, range(len(self.plants)))
        minf2, wind, valid, loc, nloc = (np.array([p[j] for p in parts]) for j in range(5))
        with np.errstate(divide="ignore"):
            ms_grid = 1.0 / np.sqrt(minf2)
        # closed-loop poles outside Γ: n_out − wind (``wind`` is Δ arg f / π on the upper half,
        # i.e. the winding number of the whole contour)
        stable = valid & (wind == self.n_out[:, None])
        return Scan(ms=ms_grid, ms_grid=ms_grid, stable=stable, valid=valid, minf2=minf2, loc=loc, nloc=nloc, residues=res)

    def refine(self, i: int, G, scan: Scan, which: np.ndarray) -> np.ndarray:
        """Ms on plant ``i`` (P,): the refined peak for the candidates ``which`` (P,) of bool, the
        grid's for the others. Each local maximum of |S| that :meth:`scan` kept is refined between
        its grid neighbours (golden section to :data:`REFINE_RTOL`, compiled)."""
        from flexid.control.kernel import compiled

        refine_minima = compiled().refine_minima
        s, kp = self.structure, self.kernel_plants[i]
        nloc = np.where(which, scan.nloc[i], 0)
        best = scan.minf2[i].copy()
        cand = np.repeat(np.arange(nloc.size), nloc)
        if cand.size:
            k = scan.loc[i][np.arange(MAX_PEAKS)[None, :] < nloc[:, None]] - self.gstart  # candidate by candidate
            lo = self.wc[np.maximum(k - 1, 0)]
            hi = self.wc[np.minimum(k + 1, self.wc.size - 1)]
            if kp.kind == "arx" or kp.modal.modal:
                empty, mp = np.zeros(0), kp.modal
                args = ((1, np.zeros((0, 2, 2)), empty, empty, kp.a, kp.b) if kp.kind == "arx"
                        else (0, mp.pairs, mp.B, mp.C, empty, empty))
                out = np.empty(cand.size)
                refine_minima(lo, hi, cand, self.Ts, *scan.residues, s.pole, self.notch_c, s.notch is not None,
                              *args, REFINE_RTOL, out)
            else:  # a plant kept dense
                out = _refine_numpy(self.plants[i], s, G, cand, lo, hi)
            np.minimum.at(best, cand, out)
        with np.errstate(divide="ignore"):
            return np.maximum(scan.ms_grid[i], 1.0 / np.sqrt(best))


def _outside(A: np.ndarray, delta: float) -> int:
    """Open-loop poles outside the contour: ``|λ| > 1`` and not within the bulge around z = 1."""
    lam = np.linalg.eigvals(A)
    return int(np.sum((np.abs(lam) > 1.0) & (np.abs(lam - 1.0) > delta)))


def _refine_numpy(plant, structure, G, cand, lo, hi) -> np.ndarray:
    """The refinement for a plant kept dense: least ``|1 + C_fb G|²`` in each bracket, candidate ``cand_b``
    (:func:`_golden_max` of its negative, numpy, to :data:`REFINE_RTOL` as the compiled search)."""
    def neg_f2(w):
        z = np.exp(1j * w * structure.Ts)
        cf = np.array([structure.feedback_response(G[ci:ci + 1], z[j:j + 1])[0, 0] for j, ci in enumerate(cand)])
        return -np.abs(1.0 + cf * plant.frequency_response(z)) ** 2

    return -np.maximum(*_golden_max(neg_f2, lo, hi, REFINE_RTOL))


def _golden_max(f, x0: np.ndarray, x3: np.ndarray, rtol: float) -> tuple[np.ndarray, np.ndarray]:
    """Golden-section search for the maximum of the vectorised ``f`` in every bracket ``[x0, x3]`` at once,
    until each is narrower than ``rtol`` times its lower inner point; ``f`` at the last two inner points."""
    g = 0.3819660112501051
    x1, x2 = x0 + g * (x3 - x0), x3 - g * (x3 - x0)
    f1, f2 = f(x1), f(x2)
    while np.any(x3 - x0 > rtol * x1):
        left = f1 > f2  # the maximum is in [x0, x2]
        x3 = np.where(left, x2, x3)
        x0 = np.where(left, x0, x1)
        x1n = np.where(left, x0 + g * (x3 - x0), x2)
        x2n = np.where(left, x1, x3 - g * (x3 - x0))
        fn = f(np.where(left, x1n, x2n))
        f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
        x1, x2 = x1n, x2n
    return f1, f2


def refined_peak(magnitude, w: np.ndarray, values: np.ndarray, ratio: float = REFINE_RATIO,
                 rtol: float = REFINE_RTOL, most: int = 4 * MAX_PEAKS) -> float:
    """The largest value of ``magnitude(w)`` (a vectorised real function of frequency), refined.

    ``values`` are its samples on the ascending grid ``w``; every local maximum within ``ratio``
    of the largest sample (at most ``most``, the largest first) is refined by a golden-section
    search between its grid neighbours, all brackets at once, to ``rtol`` in frequency. Never below
    ``max(values)``. The numpy counterpart of the compiled refinement in :meth:`LoopFrequency.scan`,
    for a few loops (the evaluate stage).
    """
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    if not ok.any():
        return float("nan")
    top = float(np.max(v[ok]))
    vv = np.where(ok, v, -np.inf)
    left = np.r_[-np.inf, vv[:-1]]
    right = np.r_[vv[1:], -np.inf]
    idx = np.flatnonzero((vv >= left) & (vv >= right) & (vv >= ratio * top))
    idx = idx[np.argsort(-vv[idx])][:most]
    if not idx.size:
        return top
    x0 = w[np.maximum(idx - 1, 0)].astype(float)
    x3 = w[np.minimum(idx + 1, w.size - 1)].astype(float)
    best = np.nanmax(np.concatenate(_golden_max(magnitude, x0, x3, rtol)))
    return float(max(top, best))
