"""Helpers every figure module shares: a figure's scaffolding, what a screen can show of a long
signal, plain log labels, and a second axis in physical units (the look per optimiser is in
:mod:`flexid.plots.style`).

:func:`figure`, :func:`finish`
    A bare figure at 100 dpi and its axes; grid, fixed margins and :func:`save_figure`.

:func:`envelope`
    A long evenly sampled signal reduced to the minimum and the maximum of each of ``bins``
    consecutive groups of samples, in the order they occur. Drawn as a line it covers the
    same pixels as the whole signal (every extreme is kept, which striding would skip) from
    at most ``2 * bins`` points, so drawing, pickling and the vector formats stay cheap.
:func:`physical_axis`
    A secondary y axis that reads a normalised quantity in physical units (``value * scale``).
:func:`save_figure`
    ``fig.savefig`` with the PNG written at zlib level 1 (docs/performance.md), SVG and PDF
    without dates or random ids (the same figure gives the same bytes).
"""

from __future__ import annotations

import numpy as np

#: zlib level of the PNG files: level 1 takes ~8 ms less per figure than Pillow's default 6, for 4-9 % more bytes
PNG_COMPRESS_LEVEL = 1


def save_figure(fig, path) -> None:
    """Write ``fig`` to ``path`` in the format its suffix names, the same bytes for the same figure.

    PNG at :data:`PNG_COMPRESS_LEVEL`; SVG and PDF without the creation date matplotlib writes by
    default, and SVG with element ids from a fixed hash salt instead of random ones.
    """
    suffix = str(path).lower().rsplit(".", 1)[-1]
    if suffix == "png":
        fig.savefig(path, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    elif suffix == "svg":
        import matplotlib

        with matplotlib.rc_context({"svg.hashsalt": "flexid"}):
            fig.savefig(path, metadata={"Date": None})
    elif suffix == "pdf":
        fig.savefig(path, metadata={"CreationDate": None})
    else:
        fig.savefig(path)


#: natural frequencies marked on a spectrum figure (simulate's and identify's)
SPECTRUM_MODES = 6

#: the figure size most figures use, inches (640 × 360 pixels at 100 dpi)
FIGSIZE = (6.4, 3.6)


def figure(figsize: tuple[float, float] = FIGSIZE, nrows: int = 1, ncols: int = 1, **kw):
    """A bare :class:`~matplotlib.figure.Figure` at 100 dpi and its axes (``kw``: :meth:`Figure.subplots`'s).

    No pyplot: its import and figure manager cost ~0.1 s per process, and a bare figure needs no closing.
    """
    from matplotlib.figure import (
        Figure,  # here: the stages import this module for envelope(), not matplotlib
    )

    fig = Figure(figsize=figsize, dpi=100)
    return fig, fig.subplots(nrows, ncols, **kw)


def finish(fig, path, axes, **margins) -> None:
    """Grid every axes of ``axes``, set the figure's fixed ``margins`` and save it to ``path``.

    Fixed margins instead of ``tight_layout``: its layout pass costs as much as drawing. Titles are
    set at an explicit ``y = 1.0`` (matplotlib's default height), which turns off the automatic
    title placement, whose tight-bbox pass over the tick labels costs ~15-50 ms per axes and moves
    nothing here (no ticks or offset text above these axes).
    """
    for ax in np.atleast_1d(axes):
        ax.grid(True, alpha=0.3)
    fig.subplots_adjust(**margins)
    save_figure(fig, path)

#: groups per curve in :func:`envelope`: ~4× the ~530-pixel-wide axes of a 6.4-inch figure at 100 dpi
DEFAULT_BINS = 2000
#: pixel columns of a 6.4 in wide figure at 100 dpi: an envelope of this many groups has at least
#: one group per pixel column of any axes in it
FIGURE_PIXELS = 640

def envelope(x: np.ndarray, y: np.ndarray, bins: int = DEFAULT_BINS) -> tuple[np.ndarray, np.ndarray]:
    """Min/max envelope of ``y`` over ``bins`` equal groups of consecutive samples.

    Parameters
    ----------
    x, y : array_like
        Abscissa (monotone, e.g. time in s) and ordinate of one curve, same length.
    bins : int
        Number of groups; a curve of at most ``2 * bins + 2`` samples (an envelope of ``bins`` groups
        itself) is returned unchanged.

    Returns
    -------
    x, y : ndarray
        At most ``2 * bins + 2`` samples of the input (the first and last sample always among
        them): per group the sample of its minimum and of its maximum, in time order.
        Non-finite samples never win a group; a group with no finite sample keeps one
        non-finite sample, so the drawn line breaks there as it would on the full signal.
    """
    x = np.asarray(x)
    y = np.asarray(y, dtype=float)
    n = y.size
    if x.shape != y.shape or y.ndim != 1:
        raise ValueError(f"envelope: x and y must be 1-D of one length, got {x.shape} and {y.shape}")
    if n <= 2 * bins + 2 or bins < 1:
        return x, y
    per = -(-n // bins)
    groups = -(-n // per)
    padded = np.empty(groups * per)
    padded[:n] = y
    block = padded.reshape(groups, per)
    if np.isfinite(y).all():  # the usual case, without the masked copies (half the time)
        padded[n:] = y[-1]  # a tie goes to the first index: never to a padding sample
        lo, hi = block.argmin(axis=1), block.argmax(axis=1)
    else:
        padded[n:] = np.nan
        finite = np.isfinite(block)
        lo = np.where(finite, block, np.inf).argmin(axis=1)
        hi = np.where(finite, block, -np.inf).argmax(axis=1)
    start = np.arange(groups) * per
    idx = np.concatenate(([0], (start[:, None] + np.sort(np.stack([lo, hi], axis=1), axis=1)).ravel(), [n - 1]))
    idx = np.unique(np.minimum(idx, n - 1))
    return x[idx], y[idx]


def envelope_curves(t: np.ndarray, channels: dict) -> dict:
    """``{name: envelope(t, x, FIGURE_PIXELS)}`` for every channel: what a figure of a long record draws."""
    return {name: envelope(t, x, FIGURE_PIXELS) for name, x in channels.items()}


def plain_log_labels(ax, minor: bool = False) -> None:
    """Log axes of ``ax`` labelled in plain text ("1e-06"), not in matplotlib's default mathtext (10⁻⁶).

    The mathtext parser costs a plot process ~0.05 s to build and every label a parse (a tune's cost history:
    0.07–0.10 s instead of 0.09–0.13 s, docs/performance.md). ``minor``: keep the minor ticks, labelled where
    matplotlib labels them by default (on an axis spanning about a decade or less: 2e-02, 3e-02, ...); else labels on
    the decades only and no minor ticks, each a Tick object to build and draw.
    """
    from matplotlib.ticker import LogFormatter, NullLocator

    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() == "log":
            axis.set_major_formatter(LogFormatter(labelOnlyBase=not minor))
            if minor:
                axis.set_minor_formatter(LogFormatter(labelOnlyBase=False))
            else:
                axis.set_minor_locator(NullLocator())


#: largest |limit| a physical axis is drawn for (either side, value or value × scale): matplotlib's tick
#: locator multiplies the limits by its steps, which overflows near 1e308 ("Axis limits cannot be NaN or Inf")
PHYSICAL_AXIS_MAX = 1e300


def physical_axis(ax, scale: float, label: str):
    """A secondary right-hand y axis showing ``value * scale`` (e.g. normalised output -> m), added after the data.

    None if ``scale`` is unusable, or if the data's limits in either unit exceed :data:`PHYSICAL_AXIS_MAX`
    (a diverged response: its physical values would overflow the tick locator, and mean nothing).
    """
    try:
        s = float(scale)
    except (TypeError, ValueError):
        return None
    if not np.isfinite(s) or s == 0:
        return None
    with np.errstate(over="ignore", invalid="ignore"):
        reach = max(abs(v) for v in ax.get_ylim()) * max(1.0, abs(s), 1.0 / abs(s))
    if not reach <= PHYSICAL_AXIS_MAX:
        return None
    sec = ax.secondary_yaxis("right", functions=(lambda v: v * s, lambda v: v / s))
    sec.set_ylabel(label)
    return sec
