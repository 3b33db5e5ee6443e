"""Input shapers: impulse sequences that cancel the vibration of lightly damped modes (docs/shaping.md).

A shaper is a sequence of impulses ``A_i δ(t − t_i)`` (``Σ A_i = 1``, so the shaped command keeps
the final value of the command it shapes); convolving a command with it leaves a mode of natural
frequency ω and damping ζ with the residual vibration (Singer & Seering 1990, eq. S1)::

    V(ω, ζ) = e^{−ζ ω t_N} |Σ_i A_i e^{ζ ω t_i} e^{j ω_d t_i}| / Σ_i A_i,     ω_d = ω √(1 − ζ²)      (S1)

relative to the same command unshaped (``t_N`` the last impulse). The kinds of :data:`SHAPERS` are
the standard closed forms with ``K = exp(−ζ π / √(1 − ζ²))`` and the damped period
``T_d = 2π / ω_d`` (S2–S5); several modes are shaped by the convolution of one shaper per mode
(:meth:`Shaper.convolve`). A discrete controller can only issue impulses at its samples:
:meth:`Shaper.on_grid` moves them there, by rounding or by splitting each impulse between its two
neighbouring samples (the linear-interpolation fractional delay), and the effect is measured by
evaluating (S1) on the moved impulses (:meth:`GridShaper.residuals`).

Adding a kind: ``register_shaper("name", ShaperKind(design, "one line"))`` with
``design(frequency_hz, damping_ratio, tolerance) → (times s, amplitudes)``. A kind of
:data:`JOINT_SHAPERS` (``lp``, :mod:`flexid.control.shaper_lp`) is designed for all the modes that
name it at once, directly on the controller grid, to hold (S1) ≤ ``tolerance`` on each mode's
frequency band (``bands``); :func:`design_grid_shaper` convolves it with the closed-form kinds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Optional, Union

import numpy as np
from pydantic import Field, field_validator, model_validator

from flexid.documents import ShaperDocument
from flexid.registry import Registry
from flexid.schema import Section
from flexid.text import number

__all__ = ["SHAPERS", "ShaperKind", "register_shaper", "JOINT_SHAPERS", "JointShaperKind",
           "Shaper", "GridShaper", "ShaperSettings", "design_shaper", "design_grid_shaper", "residual_vibration", "insensitivity_band", "shaper_modes", "build_shaper",
           "grid_shaper_from_document", "shaper_export_fields"]


@dataclass(frozen=True)
class ShaperKind:
    """One registered shaper: ``design(frequency_hz, damping_ratio, tolerance) → (times, amplitudes)``."""

    design: Callable[[float, float, float], tuple[np.ndarray, np.ndarray]]
    description: str = ""


SHAPERS: Registry[ShaperKind] = Registry("shaper")


def register_shaper(name: str, kind: ShaperKind, *, replace: bool = False) -> ShaperKind:
    """Register a shaper kind under ``name`` (a value of ``tune.shaper.kinds``)."""
    return SHAPERS.register(name, kind, replace=replace)


def _k_and_period(frequency_hz: float, zeta: float) -> tuple[float, float]:
    """``K = exp(−ζπ/√(1−ζ²))`` and the damped period ``T_d = 1/(f √(1−ζ²))``, s."""
    root = np.sqrt(1.0 - zeta * zeta)
    return float(np.exp(-zeta * np.pi / root)), float(1.0 / (frequency_hz * root))


def _binomial_shaper(order: int):
    """ZV (order 1), ZVD (2), ZVDD (3): ``A_i ∝ C(n, i) K^i`` at ``t_i = i T_d/2`` (S2–S4).

    Singer & Seering (1990): ZV ``[1, K]/(1+K)``; each further derivative constraint convolves
    the ZV once more, so order n gives ``C(n, i) K^i / (1 + K)^n``.
    """
    from math import comb

    def design(frequency_hz: float, zeta: float, tolerance: float):
        K, Td = _k_and_period(frequency_hz, zeta)
        i = np.arange(order + 1)
        amps = np.array([comb(order, int(j)) for j in i], dtype=float) * K**i / (1.0 + K) ** order
        return i * Td / 2.0, amps

    return design


def _ei(frequency_hz: float, zeta: float, tolerance: float):
    """Extra-insensitive shaper with vibration limit V = ``tolerance`` at the design frequency (S5).

    Undamped, the exact form is ``[(1+V)/4, (1−V)/2, (1+V)/4]`` at ``0, T_d/2, T_d`` (Singhose,
    Seering & Singer 1994). With damping, the published polynomial fit of the numerically designed
    EI shaper (Singhose, Porter, Tuttle & Singer 1997, J. Dyn. Syst. Meas. Control 119(2), as also
    used by Klipper's input shaper), stated for ζ ≤ 0.3 and small V::

        A1 = 0.24968 + 0.24961 V + (0.80008 + 1.23328 V) ζ + (0.49599 + 3.17316 V) ζ²
        A3 = 0.25149 + 0.21474 V + (−0.83249 + 1.41498 V) ζ + (0.85181 − 4.90094 V) ζ²
        A2 = 1 − A1 − A3
        t2 / T_d = 0.4999 + (0.46159 + 8.57843 V) V ζ + (4.26169 − 108.644 V) V ζ² + (1.75601 + 336.989 V) V ζ³
        t3 = T_d

    The fit is used for every ζ (at ζ = 0 it differs from the exact form by ≤ 6.1e-4 in the
    amplitudes and 1e-4 T_d in t2), so the design is continuous in ζ.
    """
    V, z = float(tolerance), float(zeta)
    _, Td = _k_and_period(frequency_hz, z)
    a1 = 0.24968 + 0.24961 * V + (0.80008 + 1.23328 * V) * z + (0.49599 + 3.17316 * V) * z * z
    a3 = 0.25149 + 0.21474 * V + (-0.83249 + 1.41498 * V) * z + (0.85181 - 4.90094 * V) * z * z
    t2 = 0.4999 + ((0.46159 + 8.57843 * V) * V * z + (4.26169 - 108.644 * V) * V * z * z
                   + (1.75601 + 336.989 * V) * V * z**3)
    return np.array([0.0, t2 * Td, Td]), np.array([a1, 1.0 - a1 - a3, a3])


register_shaper("zv", ShaperKind(_binomial_shaper(1), "zero vibration: 2 impulses over T_d/2 (±3 % at 5 %)"))
register_shaper("zvd", ShaperKind(_binomial_shaper(2), "zero vibration and derivative: 3 impulses over T_d"))
register_shaper("zvdd", ShaperKind(_binomial_shaper(3), "ZVD with the second derivative: 4 impulses over 1.5 T_d"))
register_shaper("ei", ShaperKind(_ei, "extra insensitive at vibration limit V (tolerance): 3 impulses over T_d"))


@dataclass(frozen=True)
class JointShaperKind:
    """A shaper designed for several modes at once on the grid:
    ``design(frequencies_hz, dampings, bands, tolerance, time_step, max_samples) → (samples, amplitudes)``
    (``bands``: per mode the ratios ``(low, high)`` of the true to the design frequency)."""

    design: Callable
    description: str = ""


JOINT_SHAPERS: Registry[JointShaperKind] = Registry("joint shaper")


def _lp(frequencies_hz, dampings, bands, tolerance, time_step, max_samples):
    """The minimum-duration robust shaper (S6) of :func:`flexid.control.shaper_lp.lp_shaper`."""
    from flexid.control.shaper_lp import lp_shaper

    out = lp_shaper(frequencies_hz, dampings, bands, tolerance, time_step, max_samples)
    return out.samples, out.amplitudes


JOINT_SHAPERS.register("lp", JointShaperKind(
    _lp, "minimum duration with V ≤ tolerance on each mode's band: a linear program on the controller grid"))


def residual_vibration(times, amplitudes, frequency_hz, zeta) -> np.ndarray:
    """Residual vibration (S1) of a unit mode after the impulses, relative to one impulse of the same area.

    Parameters
    ----------
    times, amplitudes : array_like (n,)
        Impulse times (s) and amplitudes.
    frequency_hz : float or ndarray
        Natural frequency of the mode, Hz (any shape: evaluated elementwise).
    zeta : float
        Its damping ratio, 0 ≤ ζ < 1.

    Returns
    -------
    ndarray, the shape of ``frequency_hz``: ``V`` ≥ 0 (1 for a single impulse).
    """
    t = np.asarray(times, dtype=float)
    A = np.asarray(amplitudes, dtype=float)
    w = 2.0 * np.pi * np.asarray(frequency_hz, dtype=float)[..., None]
    wd = w * np.sqrt(1.0 - zeta * zeta)
    terms = A * np.exp(zeta * w * (t - t[-1])) * np.exp(1j * wd * t)
    return np.abs(terms.sum(axis=-1)) / A.sum()


def insensitivity_band(ratios: np.ndarray, V: np.ndarray, level: float = 0.05) -> tuple[float, float]:
    """The interval of frequency ratios around 1 on which ``V ≤ level`` (edges interpolated linearly).

    The run of grid points with ``V ≤ level`` through the point nearest ratio 1. An EI shaper
    designed at V = level sits *on* the level at ratio 1 (its fit a little above or below it), so
    the run is first taken with 2 % slack on the level and then trimmed at both ends to the points
    strictly within it; its edges are then interpolated at ``level``. ``(nan, nan)`` if there is
    no such run.
    """
    r = np.asarray(ratios, dtype=float)
    v = np.asarray(V, dtype=float)
    slack = v <= level * 1.02
    i0 = int(np.argmin(np.abs(r - 1.0)))
    if not slack[i0]:
        return float("nan"), float("nan")
    outside = np.flatnonzero(~slack)  # the run through i0 lies between two of these
    lo = int(outside[outside < i0].max(initial=-1)) + 1
    hi = int(outside[outside > i0].min(initial=r.size)) - 1
    within = lo + np.flatnonzero(v[lo:hi + 1] <= level)  # the run trimmed to the points within the level
    if not within.size:
        return float("nan"), float("nan")
    lo, hi = int(within[0]), int(within[-1])

    def edge(i_in: int, i_out: int) -> float:
        if i_out < 0 or i_out >= r.size:
            return float(r[i_in])
        f = (level - v[i_in]) / (v[i_out] - v[i_in])
        return float(r[i_in] + np.clip(f, 0.0, 1.0) * (r[i_out] - r[i_in]))

    return edge(lo, lo - 1), edge(hi, hi + 1)


@dataclass(frozen=True)
class Shaper:
    """An impulse sequence in continuous time: ``times`` (s, ascending, first 0), ``amplitudes`` (sum 1).

    ``modes`` records what it was designed for: ``(kind, frequency_hz, damping_ratio)`` per mode.
    """

    times: np.ndarray
    amplitudes: np.ndarray
    modes: tuple = ()

    @property
    def duration(self) -> float:
        """The last impulse time, s: the delay the shaper adds to the command's end."""
        return float(self.times[-1])

    def convolve(self, other: "Shaper") -> "Shaper":
        """The shaper of both in series: every pair of impulses, coincident times merged."""
        t = (self.times[:, None] + other.times[None, :]).ravel()
        a = (self.amplitudes[:, None] * other.amplitudes[None, :]).ravel()
        return _merge(t, a, self.modes + other.modes)

    def sensitivity(self, ratios, mode: int = 0) -> np.ndarray:
        """(S1) of design mode ``mode`` (0-based) at ``ratio × its design frequency``, its design damping."""
        _, f, z = self.modes[mode]
        return residual_vibration(self.times, self.amplitudes, np.asarray(ratios, dtype=float) * f, z)

    def on_grid(self, time_step: float, timing: Literal["split", "round"] = "split") -> "GridShaper":
        """The impulses moved to the samples ``n Δt`` of a discrete command.

        ``round``: each impulse to the nearest sample (a timing error ≤ Δt/2). ``split``: an impulse
        at ``(n + f) Δt`` becomes ``(1 − f) A`` at ``n`` and ``f A`` at ``n + 1`` (linear
        interpolation, exact for a command linear over the sample; it keeps the impulse's area and
        first moment, i.e. its mean delay). Times within 1e-9 Δt of a sample count as on it. The
        amplitudes still sum to 1.
        """
        x = self.times / float(time_step)
        n = np.round(x)
        exact = np.abs(x - n) <= 1e-9 * np.maximum(1.0, np.abs(x))
        if timing == "round":
            return _grid(n.astype(np.int64), self.amplitudes, time_step, self)
        lo = np.where(exact, n, np.floor(x))
        f = np.where(exact, 0.0, x - lo)
        idx = np.concatenate([lo, lo + 1]).astype(np.int64)
        amp = np.concatenate([self.amplitudes * (1.0 - f), self.amplitudes * f])
        keep = amp != 0.0
        return _grid(idx[keep], amp[keep], time_step, self)


def _merge(times, amps, modes) -> Shaper:
    """Sort the impulses and merge those within 1e-12 s (relative) of the one before (keeping its time)."""
    order = np.argsort(times, kind="stable")
    t, a = np.asarray(times, dtype=float)[order], np.asarray(amps, dtype=float)[order]
    new = np.ones(t.size, dtype=bool)
    new[1:] = np.diff(t) > 1e-12 * np.maximum(1.0, np.abs(t[1:]))
    group = np.cumsum(new) - 1
    out = np.zeros(int(group[-1]) + 1)
    np.add.at(out, group, a)
    return Shaper(t[new], out / out.sum(), tuple(modes))


@dataclass(frozen=True)
class GridShaper:
    """A shaper on a sample grid: ``samples`` (int, ascending, first ≥ 0), ``amplitudes`` (sum 1), ``time_step`` s.

    ``design`` is the continuous shaper it was moved from (its modes give the design frequencies);
    ``bands``, if given (``tune.shaper.bands``), the ratios ``(low, high)`` of the true to the design
    frequency each design mode must tolerate (:meth:`band_residuals`).
    """

    samples: np.ndarray
    amplitudes: np.ndarray
    time_step: float
    design: Shaper
    bands: tuple = ()

    @property
    def times(self) -> np.ndarray:
        """Impulse times, s."""
        return self.samples * self.time_step

    @property
    def duration(self) -> float:
        return float(self.samples[-1] * self.time_step)

    def residuals(self) -> list[float]:
        """(S1) of the grid impulses at each design mode: the effect of the rounding or the split."""
        return [float(residual_vibration(self.times, self.amplitudes, f, z)) for _, f, z in self.design.modes]

    def band_residuals(self) -> list[float]:
        """The largest (S1) of the grid impulses on each design mode's band (:attr:`bands`; [] without)."""
        from flexid.control.shaper_lp import band_residual

        return [band_residual(self.times, self.amplitudes, f, z, b) for (_, f, z), b in zip(self.design.modes, self.bands)]

    def convolve(self, other: "GridShaper") -> "GridShaper":
        """Both in series on the same grid: every pair of impulses, samples added, coincident ones merged."""
        idx = (self.samples[:, None] + other.samples[None, :]).ravel()
        amp = (self.amplitudes[:, None] * other.amplitudes[None, :]).ravel()
        return _grid(idx, amp, self.time_step, self.design.convolve(other.design))

    #: records at least this many (all rows together) are convolved by FFT, fewer impulse by impulse
    FFT_FROM = 50_000

    def apply(self, signal: np.ndarray) -> np.ndarray:
        """``y[k] = Σ_i A_i x[k − n_i]`` along the last axis (``x`` = 0 before its first sample), the shape of ``x``.

        A batch of records (``x`` with more than one row and ≥ :attr:`FFT_FROM` samples in all) is
        convolved by FFT, which is ~2× faster there and differs from the sum by rounding (≤ 1e-15 of
        the largest |x| per impulse, measured 7e-16). A single record whose delays share a factor
        ``h > 1`` (a controller-grid shaper moved to the FD steps: every ``n_i`` a multiple of the
        hold) and whose length is a multiple of it is a banded Toeplitz matrix (one row per ``h``
        samples, a diagonal per impulse) times the record seen as rows of ``h``
        (:meth:`_apply_rows`): the same sum in one cache-friendly pass, 4× faster on the 400 000
        FD steps of an 8 s horizon, equal to the impulse-by-impulse sum to rounding (≤ 1e-15 of
        max |x|). Otherwise the record is summed impulse by impulse.
        """
        x = np.asarray(signal, dtype=float)
        K = x.shape[-1]
        if x.ndim > 1 and x.size >= self.FFT_FROM and x.size > K:
            h = self.fir()
            L = 1 << int(np.ceil(np.log2(K + h.size)))
            y = np.fft.irfft(np.fft.rfft(x, L, axis=-1) * np.fft.rfft(h, L), L, axis=-1)[..., :K]
            return np.ascontiguousarray(y)
        step = int(np.gcd.reduce(self.samples)) if self.samples[-1] > 0 else 0
        if x.ndim == 1 and step > 1 and K % step == 0:
            return self._apply_rows(x, step)
        y = np.zeros_like(x)
        tmp = np.empty_like(x)
        for n, a in zip(self.samples, self.amplitudes):
            if n < K:
                part = tmp[..., : K - n]
                np.multiply(x[..., : K - n], a, out=part)
                y[..., n:] += part
        return y

    def _apply_rows(self, x: np.ndarray, step: int) -> np.ndarray:
        """:meth:`apply` of a record ``x`` (1-D, length a multiple of ``step``, every ``n_i`` one of it):
        ``Y = H X`` with ``X`` the record as rows of ``step`` samples and ``H[r, r − n_i/step] = A_i``."""
        from scipy.sparse import csr_matrix

        rows = x.size // step
        q = (self.samples // step)[::-1]  # descending delays: ascending columns in each row
        cols = np.arange(rows)[:, None] - q[None, :]
        keep = cols >= 0
        data = np.broadcast_to(self.amplitudes[::-1], cols.shape)[keep]
        indptr = np.concatenate([[0], np.cumsum(keep.sum(axis=1))])
        H = csr_matrix((data, cols[keep], indptr), shape=(rows, rows))
        return (H @ x.reshape(rows, step)).reshape(-1)

    def fir(self) -> np.ndarray:
        """``H(z) = Σ A_i z^(−n_i)`` as the coefficients of z⁰, z⁻¹, … z^(−n_last) (length ``n_last + 1``)."""
        return _fir(self.samples, self.amplitudes)

    def step_levels(self, samples: int) -> np.ndarray:
        """The shaped unit step: ``Σ_{n_i ≤ k} A_i``, shape (samples,) (exactly 1.0 from the last impulse on)."""
        out = np.ones(int(samples))
        k = min(out.size, int(self.samples[-1]))
        out[:k] = np.cumsum(self.fir()[:k])  # the impulses' running sum, in their order
        return out

    def as_dict(self) -> dict:
        """``times`` (s), ``samples``, ``amplitudes``, ``duration`` (s), ``time_step`` (s), the design modes
        and the residual (S1) at each of them after the move to the grid."""
        return {
            "times": [float(t) for t in self.times],
            "samples": [int(n) for n in self.samples],
            "amplitudes": [float(a) for a in self.amplitudes],
            "duration": self.duration,
            "time_step": float(self.time_step),
            "modes": [{"kind": k, "frequency_hz": float(f), "damping_ratio": float(z)} for k, f, z in self.design.modes],
            "design_times": [float(t) for t in self.design.times],
            "design_amplitudes": [float(a) for a in self.design.amplitudes],
            "grid_residuals": self.residuals(),
            **({"bands": [[float(lo), float(hi)] for lo, hi in self.bands], "band_residuals": self.band_residuals()}
               if self.bands else {}),
        }


def grid_shaper_from_document(doc: ShaperDocument) -> GridShaper:
    """The inverse of :meth:`GridShaper.as_dict`: the shaper of a read result.json's (or report.json's) ``shaper``."""
    modes = tuple((m.kind, m.frequency_hz, m.damping_ratio) for m in doc.modes)
    design = Shaper(np.asarray(doc.design_times, dtype=float), np.asarray(doc.design_amplitudes, dtype=float), modes)
    return GridShaper(np.asarray(doc.samples, dtype=np.int64), np.asarray(doc.amplitudes, dtype=float), doc.time_step,
                      design, tuple((lo, hi) for lo, hi in doc.bands))


def shaper_export_fields(doc) -> dict[str, np.ndarray]:
    """The shaper of ``tune/result.json`` (its typed ``shaper``, :class:`flexid.documents.ShaperDocument`) for export.

    ``times`` (s), ``samples`` (the delays ``n_i`` on the controller grid), ``amplitudes`` ``A_i`` and
    ``fir`` (:meth:`GridShaper.fir`), so that the shaped reference is
    ``r_shaped[k] = Σ A_i r[k − n_i] = Σ_j fir[j] r[k − j]``; ``{}`` without a shaper. The one
    definition behind model.mat/npz's ``shaper_*`` and controller.json's ``shaper`` (flexid export).
    """
    if doc is None:
        return {}
    samples = np.asarray(doc.samples, dtype=np.int64)
    amps = np.asarray(doc.amplitudes, dtype=float)
    return {"times": np.asarray(doc.times, dtype=float), "samples": samples, "amplitudes": amps,
            "fir": _fir(samples, amps)}


def _fir(samples: np.ndarray, amplitudes: np.ndarray) -> np.ndarray:
    h = np.zeros(int(samples[-1]) + 1)
    np.add.at(h, samples, amplitudes)
    return h


def _grid(idx, amps, time_step, design) -> GridShaper:
    merged = _merge(idx, amps, ())  # coincident samples merged, as coincident times
    return GridShaper(merged.times.astype(np.int64), merged.amplitudes, float(time_step), design)


def _check_mode(f: float, z: float) -> None:
    if not (np.isfinite(f) and f > 0):
        raise ValueError(f"design frequency must be > 0 Hz, got {f}")
    if not 0.0 <= z < 1.0:
        raise ValueError(f"design damping must be in [0, 1), got {z}")


def design_shaper(kinds, frequencies_hz, dampings, tolerance: float = 0.05) -> Shaper:
    """The convolution of ``SHAPERS[kinds[i]]`` designed at ``frequencies_hz[i]`` (Hz), ``dampings[i]``.

    Raises ``ValueError`` for a frequency ≤ 0, a damping outside [0, 1) or V outside (0, 1).
    """
    if not 0.0 < tolerance < 1.0:
        raise ValueError(f"the vibration tolerance V must be in (0, 1), got {tolerance}")
    out = Shaper(np.zeros(1), np.ones(1))
    for kind, f, z in zip(kinds, frequencies_hz, dampings):
        _check_mode(f, z)
        t, a = SHAPERS[kind].design(float(f), float(z), float(tolerance))
        out = out.convolve(Shaper(np.asarray(t, float), np.asarray(a, float), ((kind, float(f), float(z)),)))
    return out


def design_grid_shaper(kinds, frequencies_hz, dampings, tolerance: float, time_step: float,
                       timing: Literal["split", "round"] = "split", bands=None,
                       max_samples: int | None = None) -> GridShaper:
    """The shaper of ``kinds`` on the grid ``time_step`` (s): the closed-form kinds (:data:`SHAPERS`) designed
    per mode, convolved and moved to the grid by ``timing``, in series with each :data:`JOINT_SHAPERS` kind
    designed on the grid for all the modes that name it (on their ``bands``, at most ``max_samples`` long).

    ``bands``: one ``(low, high)`` ratio pair per kind, or None (then no joint kind may be named). The result's
    ``design.modes`` follow ``kinds``' order; its ``bands`` are ``bands``.
    """
    for f, z in zip(frequencies_hz, dampings):
        _check_mode(f, z)
    closed = [i for i, k in enumerate(kinds) if k not in JOINT_SHAPERS]
    out = design_shaper([kinds[i] for i in closed], [frequencies_hz[i] for i in closed], [dampings[i] for i in closed],
                        tolerance).on_grid(time_step, timing)
    for name in dict.fromkeys(k for k in kinds if k in JOINT_SHAPERS):
        idx = [i for i, k in enumerate(kinds) if k == name]
        if bands is None:
            raise ValueError(f"the {name} shaper needs bands: the frequency ratios each mode must tolerate")
        f, z, b = ([seq[i] for i in idx] for seq in (frequencies_hz, dampings, bands))
        cap = int(np.ceil(_CAP_PERIODS / (min(fi * bi[0] for fi, bi in zip(f, b)) * time_step))) + 1
        limit = cap if max_samples is None else min(cap, int(max_samples))
        n, a = JOINT_SHAPERS[name].design(f, z, b, tolerance, time_step, limit)
        modes = tuple((name, float(fi), float(zi)) for fi, zi in zip(f, z))
        part = Shaper(np.asarray(n, dtype=float) * time_step, np.asarray(a, dtype=float), modes)
        out = out.convolve(GridShaper(np.asarray(n, dtype=np.int64), np.asarray(a, dtype=float), float(time_step), part))
    ordered = tuple((k, float(f), float(z)) for k, f, z in zip(kinds, frequencies_hz, dampings))
    design = Shaper(out.design.times, out.design.amplitudes, ordered)
    return GridShaper(out.samples, out.amplitudes, out.time_step, design,
                      tuple((float(lo), float(hi)) for lo, hi in bands) if bands is not None else ())


#: the longest jointly designed shaper tried, in periods of the lowest frequency of its bands
_CAP_PERIODS = 4.0
#: the widest band a ``bands`` entry may give, as ratios of the true to the design frequency; the lp design
#: time grows with the band (3 modes at 1 %: 1.6 s for the shipped bands, 28 s for [0.5, 2] on this machine)
BAND_RATIOS = (0.5, 2.0)


class ShaperSettings(Section):
    """``tune.shaper`` / ``evaluate.open_loop.shaper``: one shaper per mode, convolved (docs/shaping.md).

    The modes are either identified ones (``modes``: 1 = the lowest frequency of ``model.json``'s
    ``modes``, its damping too) or given (``frequencies_hz`` and ``damping``).
    """

    kinds: list[str] = Field(min_length=1, max_length=16, description="shaper per mode, each one of the SHAPERS registry (zv, zvd, zvdd, ei) or of JOINT_SHAPERS (lp)")
    modes: Optional[list[int]] = Field(None, description="identified modes of model.json to shape (1 = lowest), one per kind")
    frequencies_hz: Optional[list[float]] = Field(None, description="design frequencies, Hz, one per kind (instead of modes)")
    damping: Optional[Union[float, list[float]]] = Field(None, description="design damping ratio(s) with frequencies_hz (default 0)")
    tolerance: float = Field(0.05, description="EI's vibration limit V at the design frequency; lp's on its bands; in (0, 1)")
    bands: Optional[list[list[float]]] = Field(
        None, description="per kind, [low, high]: the ratios of the true to the design frequency the mode must tolerate "
                          "(lp holds V ≤ tolerance on them; the residual there is reported for every kind)")
    timing: Literal["split", "round"] = Field(
        "split", description="impulses between controller samples: split between the two neighbours, or round to the nearest")

    @field_validator("kinds")
    @classmethod
    def _kinds(cls, v: list[str]) -> list[str]:
        bad = [k for k in v if k not in SHAPERS and k not in JOINT_SHAPERS]
        if bad:
            raise ValueError(f"unknown shaper {bad[0]!r}; allowed: {', '.join(SHAPERS.names() + JOINT_SHAPERS.names())}")
        return v

    @field_validator("bands")
    @classmethod
    def _bands(cls, v):
        lo, hi = BAND_RATIOS
        for b in v or []:
            if len(b) != 2 or not (np.isfinite(b).all() and lo <= b[0] <= b[1] <= hi):
                raise ValueError(f"each band is [low, high] with {lo:g} ≤ low ≤ high ≤ {hi:g} (ratios of the true to "
                                 f"the design frequency; a mode that moves further needs re-identifying, and a wider "
                                 f"band an lp design of minutes), got {b}")
        return v

    @field_validator("tolerance")
    @classmethod
    def _tolerance(cls, v: float) -> float:
        if not 0.0 < v < 1.0:
            raise ValueError(f"tolerance (EI's V at the design frequency, lp's on its bands) must be in (0, 1), got {v}")
        return v

    @field_validator("modes")
    @classmethod
    def _modes(cls, v):
        if v is not None and any(m < 1 for m in v):
            raise ValueError(f"modes are 1-based indices into model.json's modes, got {v}")
        return v

    @field_validator("frequencies_hz")
    @classmethod
    def _freqs(cls, v):
        if v is not None and any(f <= 0 for f in v):
            raise ValueError(f"frequencies_hz must be > 0, got {v}")
        return v

    def warnings(self, key: str) -> list[str]:
        """Valid settings that are probably not what was meant (``key``: where this section is, ``tune.shaper``)."""
        twice = sorted({m for m in self.modes or () if self.modes.count(m) > 1})
        if not twice:
            return []
        return [f"{key}.modes: mode {', '.join(map(str, twice))} listed more than once, got {self.modes}: its shapers are "
                f"convolved on it (more robust, and longer), and a mode left out of the list is not shaped"]

    @model_validator(mode="after")
    def _source(self) -> "ShaperSettings":
        if (self.modes is None) == (self.frequencies_hz is None):
            raise ValueError("give either modes (identified) or frequencies_hz (with damping), not both or neither")
        given = self.modes if self.modes is not None else self.frequencies_hz
        if len(given) != len(self.kinds):
            which = "modes" if self.modes is not None else "frequencies_hz"
            raise ValueError(f"kinds has {len(self.kinds)} entries and {which} {len(given)}: one kind per mode")
        joint = [k for k in self.kinds if k in JOINT_SHAPERS]
        if joint and self.bands is None:
            raise ValueError(f"bands: the {joint[0]} shaper needs one [low, high] band per kind (the frequency ratios "
                             f"each mode must tolerate)")
        if self.bands is not None and len(self.bands) != len(self.kinds):
            raise ValueError(f"bands has {len(self.bands)} entries and kinds {len(self.kinds)}: one band per kind")
        if self.damping is not None:
            if self.modes is not None:
                raise ValueError("damping goes with frequencies_hz; identified modes carry their own damping")
            zs = self.damping if isinstance(self.damping, list) else [self.damping]
            if isinstance(self.damping, list) and len(zs) != len(self.frequencies_hz):
                raise ValueError(f"damping has {len(zs)} entries and frequencies_hz {len(self.frequencies_hz)}")
            if any(not 0.0 <= z < 1.0 for z in zs):
                raise ValueError(f"damping ratios must be in [0, 1), got {self.damping}")
        return self


def shaper_modes(settings: ShaperSettings, modes, key: str) -> tuple[list[float], list[float]]:
    """Design frequencies (Hz) and dampings of ``settings``: from ``model.json``'s ``modes`` or as given.

    ``modes``: the ``model.json`` list (dicts with ``frequency_hz``, ``damping_ratio``); mode ``m``
    is the m-th lowest frequency, as ``tune.notch.mode``. ``ValueError`` naming ``key`` for a mode
    the model does not have.
    """
    if settings.frequencies_hz is not None:
        z = settings.damping if settings.damping is not None else 0.0
        zs = list(z) if isinstance(z, list) else [float(z)] * len(settings.frequencies_hz)
        return [float(f) for f in settings.frequencies_hz], [float(v) for v in zs]
    table = sorted(((float(m["frequency_hz"]), float(m["damping_ratio"])) for m in (modes or [])
                    if np.isfinite(float(m["frequency_hz"]))), key=lambda fz: fz[0])
    missing = [m for m in settings.modes if m > len(table)]
    if missing:
        raise ValueError(f"{key}.modes: mode {missing[0]} is not in model.json, which lists {len(table)} "
                         f"mode(s){': ' + ', '.join(f'{f:.4g} Hz' for f, _ in table) if table else ''}")
    return [table[m - 1][0] for m in settings.modes], [table[m - 1][1] for m in settings.modes]


def build_shaper(settings: ShaperSettings, modes, time_step: float, key: str,
                 horizon_samples: int | None = None) -> GridShaper:
    """The shaper of ``settings`` on the grid ``time_step`` (s): designed, checked, moved to the grid.

    ``ValueError`` naming ``key`` for a mode the model lacks, a design frequency at or above
    Nyquist ``1/(2 Δt)``, or (with ``horizon_samples``) impulses that do not fit the horizon.
    """
    freqs, zetas = shaper_modes(settings, modes, key)
    nyq = 0.5 / float(time_step)
    above = f"is not below the Nyquist frequency {nyq:g} Hz of the {time_step:g} s grid the shaper acts on"
    for i, f in enumerate(freqs):
        if f >= nyq:
            src = f"{key}.modes: mode {settings.modes[i]} at" if settings.modes is not None else f"{key}.frequencies_hz:"
            raise ValueError(f"{src} {f:g} Hz {above}")
        if settings.bands is not None and f * settings.bands[i][1] >= nyq:
            raise ValueError(f"{key}.bands[{i}]: the band's top {f * settings.bands[i][1]:g} Hz "
                             f"({settings.bands[i][1]:g} × {f:g} Hz) {above}")
    try:
        grid = design_grid_shaper(settings.kinds, freqs, zetas, settings.tolerance, time_step, settings.timing,
                                  settings.bands, horizon_samples)
    except ValueError as exc:
        raise ValueError(f"{key}: {exc}") from None
    if horizon_samples is not None and grid.samples[-1] >= horizon_samples:
        raise ValueError(f"{key}: the shaper lasts {grid.duration:g} s, which does not fit the "
                         f"{horizon_samples * time_step:g} s horizon; lengthen the horizon or shape fewer modes")
    return grid


def shaper_text(modes) -> str:
    """The shaper's parts in series, each at its design frequencies (``modes``: result.json's ``shaper.modes``).

    A closed-form kind is one shaper per mode (``ZVD at 13.25 Hz × ZV at 34.83 Hz``); a joint kind
    (:data:`JOINT_SHAPERS`, ``lp``) is one shaper for every mode that names it
    (``LP on 13.25, 34.83, 63.5 Hz``), not one per mode (it had read ``LP x LP x LP``).
    """
    parts, joint = [], {}
    for m in modes:
        if m.kind in JOINT_SHAPERS:
            if m.kind not in joint:
                parts.append(m.kind)
            joint.setdefault(m.kind, []).append(m.frequency_hz)
        else:
            parts.append(f"{m.kind.upper()} at {number(m.frequency_hz)} Hz")
    return " × ".join(f"{p.upper()} on {', '.join(number(f) for f in joint[p])} Hz" if p in joint else p for p in parts)
