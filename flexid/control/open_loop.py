"""Residual vibration: the open-loop torque manoeuvre on the FD beam and its variants, unshaped and
shaped (:mod:`flexid.control.shaping`), and the residual metrics of docs/shaping.md.

The open loop needs no controller: the torque record (an excitation of
:data:`flexid.plant.excitation.EXCITATIONS`, N m, at the FD step Δt) drives the beam from rest
(:meth:`flexid.plant.beam.FDModel.simulate`, exact for the FD scheme), once as given and once
convolved with the shaper. Both residuals are measured on the same window, from the end of the
*shaped* manoeuvre (its last non-zero torque sample) to the end of the record, so the shaper is not
credited with the time it adds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from flexid.control.shaping import (
    JOINT_SHAPERS,
    SHAPERS,
    GridShaper,
    design_grid_shaper,
    design_shaper,
    insensitivity_band,
    residual_vibration,
)
from flexid.plant.excitation import active_end

__all__ = ["ResidualMetrics", "residual_metrics", "rigid_tip_motion", "open_loop_manoeuvre",
           "closed_loop_residual", "analytic_curves", "measured_ratio_curve", "RATIOS"]

#: ratios of the true to the design frequency of the robustness curves
RATIOS = np.linspace(0.5, 1.5, 1001)


@dataclass(frozen=True)
class ResidualMetrics:
    """What is left after a manoeuvre (m): the largest |tip deflection| and the largest |tip
    displacement − its rigid-body motion| on ``t ≥ start`` (s), and the RMS deflection there."""

    residual_tip_deflection: float
    residual_tip_displacement: float
    rms_tip_deflection: float
    start: float


def residual_metrics(t, tip_deflection, start: float, flexible_tip_displacement=None) -> ResidualMetrics:
    """Residual metrics of records at times ``t`` (s) from ``start`` (s) on.

    ``flexible_tip_displacement`` is the tip displacement minus its rigid-body motion (the
    deviation from the final value the tip would come to rest at); omitted, its metric is nan.
    ``nan`` throughout when ``start`` is not finite or past the record, ``inf`` for a non-finite record.
    """
    t = np.asarray(t, dtype=float)
    w = np.asarray(tip_deflection, dtype=float)
    nan = float("nan")
    sel = t >= start - 1e-12
    if not (np.isfinite(start) and sel.any()):
        return ResidualMetrics(nan, nan, nan, float(start))
    after = w[sel]
    if not np.isfinite(after).all():
        return ResidualMetrics(float("inf"), float("inf"), float("inf"), float(start))
    disp = nan
    if flexible_tip_displacement is not None:
        disp = float(np.max(np.abs(np.asarray(flexible_tip_displacement, dtype=float)[sel])))
    return ResidualMetrics(float(np.max(np.abs(after))), disp, float(np.sqrt(np.mean(after * after))), float(start))


def rigid_tip_motion(fd_model, torque: np.ndarray) -> np.ndarray:
    """The rigid-body mode's part of the tip displacement, m, at every FD step (from rest).

    The rigid mode (ω = 0) of the FD scheme obeys ``η_{j+1} = 2η_j − η_{j−1} + g τ_j`` with
    ``g = Δt² φ₀ᵀ F`` (φ₀ its mass-normalised shape, F the torque's force vector), i.e. two running
    sums; the tip displacement's rigid part is ``(C φ₀)_tip η``. The rest of the tip displacement
    is the flexible modes' sum, which decays to zero: its largest value after a manoeuvre is the
    tip's deviation from where it comes to rest.
    """
    tau = np.asarray(torque, dtype=float)
    phi0 = fd_model.modes[:, 0]
    g = fd_model.time_step**2 * float(phi0 @ fd_model.force)
    c = float((fd_model.output_matrix @ phi0)[1])
    rhs = np.concatenate([[0.0], tau[:-1]])
    return c * g * np.cumsum(np.cumsum(rhs))


def open_loop_manoeuvre(fd_models: dict, torque: np.ndarray, shaper: GridShaper, time_step: float) -> dict:
    """The torque manoeuvre on every FD beam, unshaped and shaped, and its residual metrics.

    Parameters
    ----------
    fd_models : dict
        ``name → FDModel`` (:func:`flexid.plant.beam.build_fd_model`), all at ``time_step``.
    torque : ndarray (N,)
        Hub torque, N m, per FD step.
    shaper : GridShaper
        On the FD grid (``shaper.time_step == time_step``) or on a multiple of it (impulse ``i``
        then shifts the torque by ``samples[i] · (shaper.time_step / time_step)`` FD steps).
    time_step : float
        Δt, s.

    Returns
    -------
    dict
        ``name → {"unshaped": the ResidualMetrics fields + peak, "shaped": …, "ratio": shaped/unshaped
        residual tip deflection}`` and ``"_records"``: ``name → (t, deflection unshaped, shaped)``.
    """
    hold = int(round(shaper.time_step / time_step))
    if hold < 1 or abs(hold * time_step - shaper.time_step) > 1e-9 * shaper.time_step:
        raise ValueError(f"the shaper's grid {shaper.time_step:g} s is not a multiple of the FD step {time_step:g} s")
    fine = GridShaper(shaper.samples * hold, shaper.amplitudes, time_step, shaper.design)
    tau = np.asarray(torque, dtype=float)
    shaped_tau = fine.apply(tau)
    start = active_end(shaped_tau) * time_step
    t = np.arange(tau.size) * time_step
    out: dict = {"_records": {}}
    for name, model in fd_models.items():
        entry = {}
        curves = []
        for label, u in (("unshaped", tau), ("shaped", shaped_tau)):
            resp = model.simulate(u)
            flex = resp.tip_displacement - rigid_tip_motion(model, u)
            m = dataclasses.asdict(residual_metrics(t, resp.tip_deflection, start, flex))
            m["peak_tip_deflection"] = float(np.max(np.abs(resp.tip_deflection)))
            m["manoeuvre_end"] = active_end(u) * time_step
            entry[label] = m
            curves.append(resp.tip_deflection)
        un = entry["unshaped"]["residual_tip_deflection"]
        entry["ratio"] = float(entry["shaped"]["residual_tip_deflection"] / un) if un > 0 else float("nan")
        out[name] = entry
        out["_records"][name] = (t, curves[0], curves[1])
    return out


def closed_loop_residual(t_fine, deflection_fine, start: float) -> float:
    """The largest |tip deflection| (m) of a closed-loop record from ``start`` (s) on (nan if none, inf if not finite).

    ``t_fine`` ascending (the FD steps); the samples with ``t ≥ start`` (to 1e-12 s), as
    :func:`residual_metrics`, found by bisection rather than a mask over the record.
    """
    i0 = int(np.searchsorted(np.asarray(t_fine), start - 1e-12, side="left"))
    after = np.asarray(deflection_fine, dtype=float)[i0:]
    if not np.isfinite(start) or after.size == 0:
        return float("nan")
    peak = float(np.max(np.abs(after)))
    return peak if np.isfinite(peak) else float("inf")


def analytic_curves(kinds, freqs, zetas, tolerance: float, time_step: float, timing: str,
                    ratios: np.ndarray = RATIOS, level: float = 0.05, bands=None,
                    grid: GridShaper | None = None) -> dict:
    """Sensitivity curves (S1) against the ratio of the true to the design frequency, and their ±bands.

    ``"configured"``: the configured shaper (``grid``, or every kind designed by
    :func:`~flexid.control.shaping.design_grid_shaper` on the grid ``time_step``) at each design mode,
    all modes' true frequencies scaled by the ratio, and the largest over the modes; ``kind`` (each
    registered one): that kind alone at the first design mode, continuous times (a joint kind, such as
    ``lp``, on the grid with the first mode's band, when ``bands`` are given).
    Each entry ``{"V": …, "band": (low, high)}`` (``band`` where V ≤ ``level``, ratios).
    """
    out: dict = {"ratios": ratios, "level": level, "kinds": {}}
    if grid is None:
        grid = design_grid_shaper(kinds, freqs, zetas, tolerance, time_step, timing, bands)
    per_mode = [residual_vibration(grid.times, grid.amplitudes, ratios * f, z) for f, z in zip(freqs, zetas)]
    worst = np.max(per_mode, axis=0)
    out["configured"] = {"per_mode": per_mode, "V": worst, "band": insensitivity_band(ratios, worst, level)}
    for kind in SHAPERS.names():
        s = design_shaper([kind], [freqs[0]], [zetas[0]], tolerance)
        v = s.sensitivity(ratios)
        out["kinds"][kind] = {"V": v, "band": insensitivity_band(ratios, v, level), "duration": s.duration}
    for kind in JOINT_SHAPERS.names() if bands is not None else ():
        g = design_grid_shaper([kind], [freqs[0]], [zetas[0]], tolerance, time_step, timing, [bands[0]])
        v = residual_vibration(g.times, g.amplitudes, ratios * freqs[0], zetas[0])
        out["kinds"][kind] = {"V": v, "band": insensitivity_band(ratios, v, level), "duration": g.duration}
    return out


def measured_ratio_curve(fd_model, torque: np.ndarray, settings, freqs, zetas, time_step: float,
                         ratios) -> np.ndarray:
    """Measured open-loop residual (shaped / unshaped) on ``fd_model`` with the shaper designed at
    ``f_i / ratio`` for every ratio (the classic experiment: the true frequency is ``ratio`` × the design's)."""
    out = []
    for r in ratios:
        g = design_grid_shaper(settings.kinds, [f / r for f in freqs], zetas, settings.tolerance, time_step,
                               settings.timing, settings.bands)
        res = open_loop_manoeuvre({"fd": fd_model}, torque, g, fd_model.time_step)
        out.append(res["fd"]["ratio"])
    return np.array(out)
