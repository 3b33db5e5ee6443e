"""A record's values in powers of ten when they are too small for their squares (tiny channels).

A channel whose values are all ~1e-250 (a legal recording: a unit chosen badly, or a sensor scale
of 1e-250) has squares below double precision's range (~1e-308): its PSD, std and rms compute as 0
and a coherence as 0/0. :func:`decade` finds ``e`` with the largest |value| / 10^e in [1, 10), and
the spectra and statistics are computed on x / 10^e (:func:`in_decades`) and, where they are not
ratios, scaled back (:func:`from_decades`) or labelled in (10^e unit).
"""

from __future__ import annotations

import numpy as np

#: a channel whose largest |value| is below this is analysed in units of 10^e (:func:`decade`): its squares
#: (down to 1e-200) keep full precision, where those of 1e-160 values would be subnormal and of 1e-250 zero
TINY = 1e-100


def decade(x: np.ndarray) -> int:
    """``e`` with 1 ≤ max|x| / 10^e < 10 when 0 < max|x| < :data:`TINY` (a channel whose squares would underflow),
    else 0 (the channel is analysed as it is: every other record's numbers are unchanged)."""
    peak = float(np.max(np.abs(x))) if x.size else 0.0
    if not 0 < peak < TINY:
        return 0
    return int(np.floor(np.log10(peak)))


def in_decades(x, e: int):
    """``x / 10^e`` (for e below −300 in two steps: 10^−e itself would overflow)."""
    return x * 10.0 ** -e if e >= -300 else (x * 1e300) * 10.0 ** (-e - 300)


def from_decades(v, e: int):
    """``v · 10^e``, the inverse of :func:`in_decades` (10^e of a subnormal channel is not a double either)."""
    return v * 10.0 ** e if e >= -300 else (v * 1e-300) * 10.0 ** (e + 300)
