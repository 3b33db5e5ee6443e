"""A channel's values in powers of ten when they are too small for their fourth powers (tiny channels).

A channel whose values are all ~1e-250 (a legal recording: a unit chosen badly, or a sensor scale
of 1e-250) has squares below double precision's range (~1e-308): its PSD, std and rms compute as 0
and a coherence |P_uy|² / (P_uu P_yy) as 0/0. :func:`decade` finds ``e`` with the largest |value| / 10^e
in [1, 10), and the spectra and statistics are computed on x / 10^e (:func:`in_decades`) and, where
they are not ratios, scaled back (:func:`from_decades`) or labelled in (10^e unit) (:func:`decade_unit`).

A leaf module (numpy only): ingest's analysis (:mod:`flexid.ingest.analysis`), identify's figures
(:mod:`flexid.stages.identify`) and the plot process (:mod:`flexid.plots.ingest`) use it, none of them
through another.
"""

from __future__ import annotations

import numpy as np

#: a channel whose largest |value| is below this is analysed in units of 10^e (:func:`decade`). The mirror of
#: ingest's bound :data:`flexid.ingest.process.MAX_MAGNITUDE` = 1e50: a coherence takes fourth powers
#: (P_uu P_yy ~ 4 x⁴ / fs² for white channels), ~4e-200 / fs² for two channels of 1e-50, normal for any rate
#: below 1e40 Hz; two channels of 1e-75 (at 1 kHz) gave a coherence off by 8e-10 (subnormal products), two of
#: 1e-90 a coherence of 0 (not ~1)
TINY = 1e-50


def decade(x: np.ndarray) -> int:
    """``e`` with 1 ≤ max|x| / 10^e < 10 when 0 < max|x| < :data:`TINY` (a channel whose powers would underflow),
    else 0 (the channel is analysed as it is: every other record's numbers are unchanged)."""
    peak = float(np.max(np.abs(x))) if np.size(x) else 0.0
    if not 0 < peak < TINY:
        return 0
    return int(np.floor(np.log10(peak)))


def in_decades(x, e: int):
    """``x / 10^e`` (``x`` itself for e = 0; for e below −300 in two steps: 10^−e itself would overflow)."""
    if not e:
        return x
    return x * 10.0 ** -e if e >= -300 else (x * 1e300) * 10.0 ** (-e - 300)


def from_decades(v, e: int):
    """``v · 10^e``, the inverse of :func:`in_decades` (10^e of a subnormal channel is not a double either)."""
    if not e:
        return v
    return v * 10.0 ** e if e >= -300 else (v * 1e-300) * 10.0 ** (e + 300)


def decade_unit(unit: str, e: int) -> str:
    """The unit of x / 10^e, bracketed to be squared: ``"(1e-250 m)"``, ``"(1e-250)"`` without a unit; ``unit``
    itself for e = 0."""
    if not e:
        return unit
    return f"(1e{e} {unit})" if unit else f"(1e{e})"


def squared_unit(unit: str) -> str:
    """``unit`` squared for a PSD's label: ``"m²"``, ``"(N m)²"``, ``"(rad/s)²"`` -- a unit that is not one word
    (or already one bracket, as :func:`decade_unit`'s) is bracketed first; ``""`` for none."""
    if not unit:
        return ""
    depth, closed_early = 0, False
    for k, c in enumerate(unit):
        depth += (c == "(") - (c == ")")
        closed_early |= depth == 0 and k < len(unit) - 1
    bracketed = unit[0] == "(" and unit[-1] == ")" and not closed_early
    return f"{unit}²" if bracketed or unit.isalpha() or unit in ("%", "°") else f"({unit})²"
