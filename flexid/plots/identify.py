"""Figures of the identify stage: estimated vs actual output (paper Fig. 6), absolute error
(Fig. 7), spectrum of actual vs simulated output (Fig. 8), the model's frequency response
against the empirical H1 estimate, pole map, MSE vs order (Table 1 as a figure), residual
tests.

Only draws: every array comes from the stage. Long signals are drawn through their min/max
envelope (:func:`flexid.plots.lines.envelope`). Legends sit beside the axes, not on the data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from flexid.decades import squared_unit
from flexid.plots.lines import envelope, figure, finish, plain_log_labels

#: a free run whose peak exceeds this multiple of the measured range is drawn clipped, not scaled to
FREE_RUN_RANGE = 1.5


def _legend_outside(ax) -> None:
    # beside the axes (the right margin of the figure is widened for it): never over a curve
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8)


def _finish(fig, ax, path: Path, **margins) -> None:
    for a in np.atleast_1d(ax):
        plain_log_labels(a)
    finish(fig, path, ax, **({"left": 0.15, "right": 0.97, "bottom": 0.13, "top": 0.91} | margins))


def _modes(ax, natural_hz: Sequence[float], fmax: float) -> None:
    for i, f in enumerate([f for f in natural_hz if f <= fmax]):
        ax.axvline(f, color="0.4", ls=":", lw=0.8, label="FD natural frequencies" if i == 0 else None)


def output_fit(path: Path, t, y, y_one_step, y_simulated, order: int, unit: str) -> None:
    """Validation output: measured, one-step prediction (eq. 15) and free-run simulation (Fig. 6).

    The y range is set by the measured output and the one-step prediction; a free run that
    leaves it (a diverging model) is drawn clipped at the axes and labelled so.
    """
    fig, ax = figure()
    ax.plot(*envelope(t, y), color="C3", lw=1.4, label="actual")
    ax.plot(*envelope(t, y_one_step), color="C0", lw=1.0, ls="--", label="one-step prediction")
    ref = np.concatenate([np.asarray(y, float), np.asarray(y_one_step, float)])
    ref = ref[np.isfinite(ref)]
    lo, hi = (float(ref.min()), float(ref.max())) if ref.size else (-1.0, 1.0)
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1e-300)
    sim = np.asarray(y_simulated, float)
    fin = sim[np.isfinite(sim)]
    leaves = fin.size < sim.size or (fin.size and (fin.min() < lo - FREE_RUN_RANGE * (hi - lo) or
                                                   fin.max() > hi + FREE_RUN_RANGE * (hi - lo)))
    label = "free-run simulation" + (" (diverges, clipped)" if leaves else "")
    ax.plot(*envelope(t, np.clip(np.where(np.isfinite(sim), sim, np.nan), -1e300, 1e300)), color="C2", lw=1.0,
            label=label)
    if leaves:
        ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"output ({unit})")
    ax.set_title(f"ARX({order},{order}) on the validation data", y=1.0)
    _legend_outside(ax)
    _finish(fig, ax, path, left=0.13, right=0.74)


def absolute_error(path: Path, t, error_one_step, error_simulated, unit: str) -> None:
    """|y − ŷ| of the one-step prediction and of the free run, log scale (Fig. 7)."""
    fig, ax = figure()
    tiny = np.finfo(float).tiny
    te, e1 = envelope(t, np.abs(np.asarray(error_one_step, float)))
    ax.semilogy(te, np.maximum(e1, tiny), color="C0", lw=0.8, label="one-step")
    if np.all(np.isfinite(error_simulated)):
        te, es = envelope(t, np.abs(np.asarray(error_simulated, float)))
        ax.semilogy(te, np.maximum(es, tiny), color="C2", lw=0.8, label="free run")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"absolute error ({unit})")
    ax.set_title("Absolute error between actual and estimated output", y=1.0)
    _legend_outside(ax)
    _finish(fig, ax, path, left=0.13, right=0.80)


def output_spectrum(path: Path, f, p_actual, p_simulated, natural_hz, fmax: float, unit: str) -> None:
    """Welch PSD of the actual and the simulated validation output (Fig. 8)."""
    keep = (f > 0) & (f <= fmax)
    fig, ax = figure()
    ax.loglog(f[keep], p_actual[keep], color="C0", lw=1.0, label="actual")
    if p_simulated is not None and np.all(np.isfinite(p_simulated)):
        ax.loglog(f[keep], p_simulated[keep], color="C2", lw=1.0, ls="--", label="simulated (free run)")
    _modes(ax, natural_hz, fmax)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(f"PSD ({squared_unit(unit)}/Hz)" if unit else "PSD (1/Hz)")  # a unitless channel: its square is 1
    ax.set_title("Spectrum of actual vs simulated output", y=1.0)
    ax.legend(loc="upper right")
    _finish(fig, ax, path)


def frequency_response(path: Path, f, h_empirical, coherence, f_model, h_model, natural_hz, fmax: float, unit: str) -> None:
    """|G| and phase of the identified model (on its own grid ``f_model``) against the Welch H1 estimate, with coherence."""
    keep = (f > 0) & (f <= fmax)
    km = (f_model > 0) & (f_model <= fmax)
    fig, axes = figure((6.4, 6.4), 3, 1, sharex=True, height_ratios=[2, 1.3, 1])
    tiny = np.finfo(float).tiny
    axes[0].loglog(f[keep], np.maximum(np.abs(h_empirical[keep]), tiny), color="C0", lw=1.0, label="empirical H1 (Welch)")
    axes[0].loglog(f_model[km], np.maximum(np.abs(h_model[km]), tiny), color="C3", lw=1.0, ls="--", label="ARX model")
    _modes(axes[0], natural_hz, fmax)
    axes[0].set_ylabel(f"|G| ({unit})")
    axes[0].set_title("Frequency response: model vs empirical estimate", y=1.0)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].semilogx(f[keep], np.degrees(np.angle(h_empirical[keep])), color="C0", lw=0.8)
    axes[1].semilogx(f_model[km], np.degrees(np.angle(h_model[km])), color="C3", lw=0.8, ls="--")
    axes[1].set_ylabel("phase (deg)")
    axes[2].semilogx(f[keep], coherence[keep], color="C7", lw=0.8)
    axes[2].set_ylim(0, 1.05)
    axes[2].set_ylabel("coherence")
    axes[2].set_xlabel("frequency (Hz)")
    _finish(fig, axes, path, left=0.14, bottom=0.08, top=0.94, hspace=0.12)


def pole_map(path: Path, orders: Sequence[int], poles: Sequence[np.ndarray], best: int) -> None:
    """Poles of every swept order in the z-plane, with the unit circle and a zoom near z = 1."""
    fig, axes = figure((8.0, 4.0), 1, 2)
    th = np.linspace(0, 2 * np.pi, 400)
    d = np.concatenate([np.abs(np.asarray(p) - 1) for p in poles]) if len(poles) else np.zeros(0)
    d = d[d < 0.3]
    zoom = 1.2 * float(d.max()) + 1e-6 if d.size else None  # the poles crowding at z = 1
    for ax, lim in zip(axes, (None, zoom)):
        ax.plot(np.cos(th), np.sin(th), color="0.5", lw=0.8)
        for i, (order, p) in enumerate(zip(orders, poles)):
            ax.plot(p.real, p.imag, "x" if i != best else "o", ms=7 if i == best else 5, mfc="none",
                    label=f"order {order}" + (" (best)" if i == best else ""))
        ax.set_aspect("equal")
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        if lim is not None:
            ax.set_xlim(1 - 2 * lim, 1 + lim)
            ax.set_ylim(-1.5 * lim, 1.5 * lim)
            ax.set_title("zoom near z = 1", y=1.0)
        else:
            ax.set_title("poles", y=1.0)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", fontsize=7, borderaxespad=0.3)
    _finish(fig, axes, path, left=0.1, right=0.84, wspace=0.4)


def mse_vs_order(path: Path, orders, mse_one_step, mse_simulation, best: int, criterion: str) -> None:
    """Validation MSE of the one-step prediction (the paper's Table 1) and of the free run, vs order."""
    fig, ax = figure()
    o = np.asarray(orders)
    m1, ms = np.asarray(mse_one_step, float), np.asarray(mse_simulation, float)
    ax.semilogy(o, np.where(m1 > 0, m1, np.nan), "o-", color="C0", label="one-step MSE (Table 1)")
    fin = np.isfinite(ms) & (ms > 0)
    ax.semilogy(o[fin], ms[fin], "s-", color="C2", label="free-run MSE")
    for oi in o[~np.isfinite(ms)]:
        ax.annotate("diverges", (oi, np.nanmax(np.where(fin, ms, np.nan)) if fin.any() else 1.0), color="C2", fontsize=8)
    ax.axvline(o[best], color="C3", ls="--", lw=0.8, label=f"best by {criterion}")
    ax.set_xticks(o)
    ax.set_xlabel("model order (na = nb)")
    ax.set_ylabel("MSE (normalised units²)")
    ax.set_title("Validation MSE vs model order", y=1.0)
    _legend_outside(ax)
    _finish(fig, ax, path, left=0.13, right=0.72)


def free_run_validation(path: Path, t, y, y_simulated, title: str, unit: str) -> None:
    """Measured output against the model's free run on the validation samples, with the error beneath."""
    fig, axes = figure((6.4, 5.0), 2, 1, sharex=True, height_ratios=[2, 1])
    axes[0].plot(*envelope(t, y), color="C3", lw=1.4, label="measured")
    finite = np.all(np.isfinite(y_simulated)) and np.max(np.abs(y_simulated)) < 1e3 * max(np.max(np.abs(y)), 1e-300)
    if finite:
        axes[0].plot(*envelope(t, y_simulated), color="C2", lw=1.0, ls="--", label="model, free run")
        axes[1].plot(*envelope(t, y - y_simulated), color="C0", lw=0.8)
    axes[0].set_ylabel(f"output ({unit})")
    axes[0].set_title(title, y=1.0, fontsize=9)
    axes[0].legend(loc="lower right", fontsize=8)
    axes[1].set_ylabel(f"error ({unit})")
    axes[1].set_xlabel("time (s)")
    _finish(fig, axes, path, bottom=0.1, top=0.93, hspace=0.12)


def residual_tests_on(path: Path, whiteness, cross, title: str) -> None:
    """Residual autocorrelation and residual–input cross-correlation with their 95 % bands, titled by the record used."""
    fig, axes = figure((6.4, 5.0), 2, 1)
    for ax, test, name in (
        (axes[0], whiteness, f"autocorrelation of the one-step residual (Ljung–Box p = {whiteness.p_value:.3g})"),
        (axes[1], cross, "residual–input cross-correlation " + (
            f"(p = {cross.p_value:.3g})" if cross.passed is not None else "(undefined: the input is constant here)")),
    ):
        ax.vlines(test.lags, 0.0, test.values, color="C0", lw=2.0)
        ax.axhspan(-test.bound, test.bound, color="C1", alpha=0.25, label="±1.96/√N")
        ax.set_title(name, fontsize=9, y=1.0)
        ax.set_xlabel("lag (samples)")
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(title, fontsize=10)
    _finish(fig, axes, path, bottom=0.09, top=0.88, hspace=0.55)


def pole_map_modes(path: Path, poles: np.ndarray, integrators: int, natural_hz: Sequence[float], sample_time: float,
                   damping_ratio: float, title: str) -> None:
    """The selected model's poles with the beam's modes marked where they would sit in the z-plane.

    A beam mode of frequency f and damping ζ maps to z = exp(s Ts), s = −ζω ± jω√(1 − ζ²), ω = 2πf;
    the built-in integrators (z = 1) are drawn apart from the estimated poles.
    """
    fig, axes = figure((8.0, 4.0), 1, 2)
    th = np.linspace(0, 2 * np.pi, 400)
    p = np.asarray(poles, dtype=complex)
    if integrators:
        p = p[np.argsort(np.abs(p - 1.0))][integrators:]  # drop the exact integrators, drawn separately
    w = 2 * np.pi * np.asarray([f for f in natural_hz if f < 0.5 / sample_time], float)
    s = -damping_ratio * w + 1j * w * np.sqrt(max(0.0, 1 - damping_ratio**2))
    zb = np.exp(s * sample_time)
    # the zoom frames z = 1 and the first beam mode (at a fast sample time all modes crowd there)
    lim = max(0.02, 1.5 * float(np.abs(zb[0] - 1.0))) if zb.size else 0.3
    for ax, zoom in zip(axes, (False, True)):
        ax.plot(np.cos(th), np.sin(th), color="0.5", lw=0.8)
        ax.plot(p.real, p.imag, "x", color="C0", ms=6, label="estimated poles")
        if integrators:
            ax.plot([1.0], [0.0], "s", mfc="none", color="C2", ms=8, label=f"built-in integrators ({integrators})")
        if zb.size:
            ax.plot(zb.real, zb.imag, "o", mfc="none", color="C3", ms=9, label="FD beam modes")
            ax.plot(zb.real, -zb.imag, "o", mfc="none", color="C3", ms=9)
        ax.set_aspect("equal")
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        if zoom:
            ax.set_xlim(1 - 1.2 * lim, 1 + 0.2 * lim)
            ax.set_ylim(-0.7 * lim, 0.7 * lim)
            ax.set_title("zoom near z = 1 (first mode)", y=1.0, fontsize=9)
        else:
            ax.set_title(title, y=1.0, fontsize=9)
    axes[0].legend(loc="lower left", fontsize=7)
    _finish(fig, axes, path, left=0.09, wspace=0.35)
