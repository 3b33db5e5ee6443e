"""The evaluate workflow's numerics: the tuned loops on the identified model and on the FD beam
(step and disturbed runs, step metrics, margins, stability), and the robustness table over FD beam
variants. The evaluate stage reads the artifacts, calls :func:`evaluate_controllers` and
:func:`robustness_table`, and writes.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from flexid.control.cost import loop_cost
from flexid.control.loops import (
    build_arx_loop,
    build_fd_loop,
    closed_loop_poles,
    plant_polynomials,
    simulate_fd_loop,
)
from flexid.control.lti import state_space_frequency_response, zoh_discretise
from flexid.control.metrics import (
    deviation,
    effort,
    residual_vibration,
    sensitivity_peak,
    stability_margins,
    step_info,
)
from flexid.control.pid import Notch, PIDStructure
from flexid.control.robust import fd_plant, frequency_grid, model_plant
from flexid.control.shaped_loops import pair_residuals, shape_runs

__all__ = ["evaluate_controllers", "robustness_table", "loop_frequency_response"]


def _setpoint(structure: PIDStructure, gains) -> float:
    return float(gains[3]) if structure.two_dof and len(gains) > 3 else 1.0


def loop_frequency_response(structure: PIDStructure, gains, plant_response):
    """``L(z) = C_fb(z) G(z)`` as a function of ``z`` (for :func:`flexid.control.metrics.stability_margins`).

    At a pole of ``C_fb`` or ``G`` on the unit circle (the integrators at z = 1, reached in
    floating point by the lowest grid frequencies) ``L`` is inf or nan; those points are expected,
    not errors, and ``stability_margins`` leaves non-finite values out, so numpy's warnings about
    them are silenced here (and only here).
    """
    g = [list(gains[:3])]

    def L(z):
        z = np.atleast_1d(np.asarray(z, dtype=complex))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return structure.feedback_response(g, z)[0] * plant_response(z)

    return L


def _model_plant(a, b, nk, structure, gains, N, Ts, r, d, u_scale):
    """Both runs (step, disturbed) of one controller on the ARX model."""
    kp, ki, kd = gains[:3]
    poles = closed_loop_poles(a, b, kp, ki, kd, N, Ts, nk, structure=structure)
    A_, B_ = plant_polynomials(a, b, nk)  # A(z^-1) = 1 + a1 z^-1 + ..., B(z^-1) = z^-nk (b1 + b2 z^-1 + ...)
    runs = {}
    loop_ss = build_arx_loop(a, b, kp=kp, ki=ki, kd=kd, N=N, Ts=Ts, u_scale=u_scale, nk=nk, structure=structure,
                             setpoint_weight=_setpoint(structure, gains))
    dc = 1.0 if ki != 0 else loop_ss.dc_gain("y")  # with integral action 1 (docs/contract.md §4)
    for label, dist in (("step", None), ("disturbed", d)):
        with np.errstate(over="ignore", invalid="ignore"):
            resp = simulate_fd_loop(loop_ss, r, dist)
        runs[label] = {"t": resp.t, "y": resp.y, "e": r - resp.y, "u": resp.u, "torque": resp.torque}

    def G(z):  # inf at the model's integrators (A = 0 at z = 1): see loop_frequency_response
        zi = 1.0 / z
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.polyval(B_[::-1], zi) / np.polyval(A_[::-1], zi)

    return runs, poles, dc, stability_margins(loop_frequency_response(structure, gains, G), Ts)


def _fd_plant(ss, hold, fd_dt, structure, gains, N, u_scale, y_scale, r, d, G_fd):
    loop = build_fd_loop(ss.A, ss.B, ss.C, fd_time_step=fd_dt, hold=hold, kp=gains[0], ki=gains[1], kd=gains[2], N=N,
                         u_scale=u_scale, y_scale=y_scale, structure=structure,
                         setpoint_weight=_setpoint(structure, gains))
    runs = {}
    for label, dist in (("step", None), ("disturbed", d)):
        with np.errstate(over="ignore", invalid="ignore"):
            runs[label] = _fd_run(simulate_fd_loop(loop, r, dist, fine=True), r)
    L = loop_frequency_response(structure, gains, lambda z: G_fd(z) * (u_scale / y_scale))  # G in normalised units
    return runs, loop.poles(), loop.dc_gain("y"), stability_margins(L, loop.sample_time)


def _fd_run(resp, r: np.ndarray) -> dict:
    """The record of one FD run (``*_fine`` at every FD step: the controller samples when ``hold = 1``)."""
    return {
        "t": resp.t, "y": resp.y, "e": r - resp.y, "u": resp.u, "torque": resp.torque,
        "tip_displacement": resp.tip_displacement, "tip_deflection": resp.tip_deflection,
        "t_fine": resp.t_fine, "tip_deflection_fine": resp.tip_deflection_fine,
    }


def _step_entry(info, stable: bool) -> dict:
    """A robustness entry's step metrics: those of ``info`` for a stable loop, else nan and inf."""
    return {"overshoot_percent": info.overshoot_percent if stable else float("nan"),
            "settling_time": info.settling_time if stable else float("inf"),
            "settled": bool(stable and info.settled)}


def _unstable_modes_hz(poles: np.ndarray, Ts: float, most: int = 4) -> list[float]:
    """Frequencies |arg z|/(2π Ts), Hz, of the fastest-growing closed-loop poles (one per pair).

    Only poles with ``|z| > 1 + 1e-9`` count: an undamped mode that the loop leaves on the
    unit circle sits at ``|z| = 1`` up to rounding and is marginal, not growing.
    """
    p = poles[np.isfinite(poles) & (np.abs(poles) > 1.0 + 1e-9) & (poles.imag >= 0)]
    p = p[np.argsort(-np.abs(p))][:most]
    return [float(abs(np.angle(z)) / (2 * np.pi * Ts)) for z in p]


def _summarise(runs, poles, dc, margins, r0, cfg, Ts, cost_kind, fd: bool, y_scale: float) -> dict:
    rho = float(np.max(np.abs(poles))) if poles.size else 0.0
    stable = bool(np.isfinite(rho) and rho < 1.0)
    # the final value of a stable loop is its DC gain times the reference (docs/contract.md §4); an
    # unstable loop has none, so its metrics are taken relative to the reference
    final = dc * r0 if stable and np.isfinite(dc) else r0
    out = {}
    for label, run in runs.items():
        m = asdict(step_info(run["t"], run["y"], final_value=final, reference=r0, settling_band=cfg.settling_band,
                             rise_limits=tuple(cfg.rise_limits)))
        m["cost"] = loop_cost(run["e"], Ts, cost_kind)
        eff = effort(run["torque"])
        m["effort"] = {"peak_torque": eff["peak"], "rms_torque": eff["rms"]}
        if fd:
            m["residual_vibration"] = residual_vibration(run["t_fine"], run["tip_deflection_fine"], m["settling_time"])
            m["peak_tip_deflection"] = effort(run["tip_deflection_fine"])["peak"]
            m["final_tip_displacement"] = float(run["tip_displacement"][-1])
        out[label] = m
    report = out["step"]
    dist = out["disturbed"]
    dist["deviation"] = deviation(runs["disturbed"]["y"], runs["step"]["y"])  # peak and rms
    if fd:
        dev_m = deviation(runs["disturbed"]["tip_displacement"], runs["step"]["tip_displacement"])
        dist["deviation"].update({"peak_m": dev_m["peak"], "rms_m": dev_m["rms"]})
    # Under a periodic disturbance there is no constant final value, so the DC-gain formula would
    # just repeat the undisturbed number: report the mean error over the last full period instead.
    period = float(cfg.disturbance.times[-1])
    t_dist, e_dist = runs["disturbed"]["t"], runs["disturbed"]["e"]
    last = t_dist >= t_dist[-1] - period
    if t_dist[-1] - t_dist[0] >= period and last.any():
        dist["steady_state_error"] = float(np.mean(e_dist[last]) / r0)
        dist["steady_state_error_definition"] = "mean error over the last disturbance period / reference"
    report["disturbed"] = dist
    if not stable:
        report["steady_state_error"] = dist["steady_state_error"] = float("nan")
    report["stable"] = stable
    report["unstable_modes_hz"] = _unstable_modes_hz(poles, Ts)
    report["spectral_radius"] = rho
    report["dc_gain"] = dc
    # an infinite margin (no crossover) is written as null: say which crossovers exist
    report["margins"] = {**asdict(margins), "phase_crossover": bool(np.isfinite(margins.phase_crossover_hz)),
                         "gain_crossover": bool(np.isfinite(margins.gain_crossover_hz))}
    if fd:
        report["reference_m"] = r0 * y_scale
    return report


def evaluate_controllers(*, a, b, nk: int, Ts: float, N: float, controller: str, gains: dict, r: np.ndarray,
                         d: np.ndarray, cfg, cost_kind: str, u_scale: float, y_scale: float, fd=None,
                         progress=None, notch: Notch | None = None, on_plant=None, shaper=None) -> tuple[dict, dict]:
    """Every optimiser's controller on every plant of ``evaluate.plants``: both runs and their summary.

    Parameters
    ----------
    a, b, nk, Ts : ARX model (normalised units), delay (samples) and sample time (s).
    N : float
        Derivative filter coefficient, 1/s.
    controller : str
        ``pid`` or ``pid2dof``.
    notch : Notch, optional
        The notch on the measurement the controller was tuned with.
    gains : dict
        optimiser → gain tuple (``kp, ki, kd[, b]``).
    r, d : ndarray (K,)
        Reference and the disturbance added at the plant input (normalised).
    cfg : EvaluateConfig
    cost_kind : str
        Cost name of :data:`flexid.control.cost.COSTS`.
    u_scale, y_scale : float
        Normalisation, N m and m per unit.
    fd : tuple, optional
        ``(state_space, hold, fd_dt)`` of the FD beam, for the ``fd`` plant.
    progress : context manager with ``update()``, optional
    on_plant : callable, optional
        ``on_plant(plant, summaries, signals)`` once all optimisers are done on ``plant`` (the
        plants in ``evaluate.plants`` order), with that plant's ``{opt: summary}`` and
        ``{(opt, plant): runs}``; the stage queues a plant's figures from it while the next
        plant is simulated.
    shaper : GridShaper, optional
        The input shaper on the reference (tune.shaper, docs/shaping.md): then ``controllers[opt][plant]``
        is the shaped loop with the unshaped one under ``unshaped``, both with ``residual_tip_deflection``
        on the FD beam, and the runs gain an ``unshaped`` step record.

    Returns
    -------
    controllers : dict
        ``controllers[opt][plant]``: the ``report.json`` entries (metrics of docs/contract.md §3).
    signals : dict
        ``(opt, plant) → {"step": run, "disturbed": run}`` with the simulated records.
    """
    structure = PIDStructure.named(controller, N, Ts, notch)
    r0 = float(r[0]) if r.size else 1.0
    G_fd = None
    if fd is not None:
        ss, hold, fd_dt = fd
        Ad, Bd, _, _ = zoh_discretise(ss.A, ss.B, hold)
        G_fd = state_space_frequency_response(Ad, Bd, ss.C[1])
    summaries: dict = {}
    records: dict = {}
    simulated: dict = {}  # optimisers that found the same gains share one simulation per plant
    for plant in cfg.plants:  # plant by plant, so on_plant can hand the model's runs on early
        for opt, g in gains.items():
            key = (plant, tuple(np.asarray(g, dtype=float).tolist()))
            if key not in simulated:
                simulated[key] = (_model_plant(a, b, nk, structure, g, N, Ts, r, d, u_scale) if plant == "model"
                                  else _fd_plant(ss, hold, fd_dt, structure, g, N, u_scale, y_scale, r, d, G_fd))
            runs, poles, dc, mg = simulated[key]
            summaries[(opt, plant)] = _summarise(runs, poles, dc, mg, r0, cfg, Ts, cost_kind, plant == "fd", y_scale)
            records[(opt, plant)] = runs
            if shaper is not None:
                summaries[(opt, plant)], records[(opt, plant)] = _shaped_pair(
                    runs, summaries[(opt, plant)], shaper, (poles, dc, mg, r0, cfg, Ts, cost_kind), plant == "fd",
                    y_scale, hold if plant == "fd" else 1)
            if progress is not None:
                progress.update()
        if on_plant is not None:
            on_plant(plant, {opt: summaries[(opt, plant)] for opt in gains},
                     {(opt, plant): records[(opt, plant)] for opt in gains})
    # report order: optimiser by optimiser, each with its plants in evaluate.plants order
    controllers = {opt: {"gains": dict(zip(structure.gain_names, g)), **{p: summaries[(opt, p)] for p in cfg.plants}}
                   for opt, g in gains.items()}
    signals = {(opt, p): records[(opt, p)] for opt in gains for p in cfg.plants}
    return controllers, signals


def _shaped_pair(runs, unshaped: dict, shaper, args, fd: bool, y_scale: float, hold: int) -> tuple[dict, dict]:
    """The shaped loop's summary (its runs by superposition) with the unshaped one under ``unshaped``."""
    poles, dc, mg, r0, cfg, Ts, cost_kind = args
    shaped_runs = shape_runs(runs, shaper, r0, hold)
    shaped = _summarise(shaped_runs, poles, dc, mg, r0, cfg, Ts, cost_kind, fd, y_scale)
    if fd:
        rs, ru, start = pair_residuals(shaped_runs["step"], runs["step"], shaped["settling_time"], unshaped["settling_time"])
        shaped["residual_tip_deflection"], unshaped["residual_tip_deflection"] = rs, ru
        shaped["residual_from"] = unshaped["residual_from"] = start
    else:  # the identified model has no tip deflection output
        shaped["residual_tip_deflection"] = unshaped["residual_tip_deflection"] = None
    shaped["unshaped"] = unshaped
    return shaped, {**shaped_runs, "unshaped": runs["step"]}


def _sensitivity_peak(structure: PIDStructure, gains, Gf, w, zw, Gw) -> float:
    """Ms = max |1/(1 + C_fb G)| (:func:`flexid.control.metrics.sensitivity_peak`, refined as the tune stage's Ms);
    the grid's G is ``Gw = Gf(zw)``."""
    L = loop_frequency_response(structure, gains, Gf)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        Lw = structure.feedback_response([list(gains[:3])], zw)[0] * Gw
    return sensitivity_peak(lambda wv: L(np.exp(1j * np.asarray(wv, dtype=float) * structure.Ts)), w, Lw)


def robustness_table(*, beam, variants, hold: int, Ts: float, N: float, controller: str, gains: dict, r: np.ndarray,
                     u_scale: float, y_scale: float, settling_band: float, rise_limits,
                     notch: Notch | None = None, shaper=None) -> tuple[list, dict]:
    """Every optimiser's controller on every FD variant (``report.json`` ``robustness``, docs/contract.md §3).

    With ``shaper`` (tune.shaper) the entries are the shaped loop's, the unshaped loop's under ``unshaped``,
    both with ``residual_tip_deflection`` (docs/shaping.md).

    Returns the entries (``optimizer``, ``damping_ratio``, ``payload_mass``, ``stable``,
    ``overshoot_percent``, ``settling_time``, ``peak_torque`` N m, ``peak_tip_deflection`` m,
    ``sensitivity_peak``) and ``(opt, ζ, payload) → (t, tip displacement m)`` of the step responses.
    """
    structure = PIDStructure.named(controller, N, Ts, notch)
    entries, curves = [], {}
    r0 = float(r[0])
    for z, m in variants:
        ss = beam.state_space(z, m)
        plant = fd_plant(ss, hold, u_scale, y_scale, damping_ratio=z, payload_mass=m)
        w = frequency_grid([plant], Ts)
        zw = np.exp(1j * w * Ts)
        Gf = state_space_frequency_response(plant.A, plant.B, plant.C)  # G(z), one Schur form per variant
        Gw = Gf(zw)
        for opt, g in gains.items():
            loop = build_fd_loop(ss.A, ss.B, ss.C, fd_time_step=ss.dt, hold=hold, kp=g[0], ki=g[1], kd=g[2], N=N,
                                 u_scale=u_scale, y_scale=y_scale, structure=structure,
                                 setpoint_weight=_setpoint(structure, g))
            with np.errstate(over="ignore", invalid="ignore"):
                resp = simulate_fd_loop(loop, r, None, fine=True)
            stable = bool(resp.spectral_radius < 1.0)
            dc = resp.dc_gain if stable and np.isfinite(resp.dc_gain) else 1.0
            info = step_info(resp.t, resp.y, final_value=dc * r0, reference=r0, settling_band=settling_band,
                             rise_limits=tuple(rise_limits))
            ms = _sensitivity_peak(structure, g, Gf, w, zw, Gw)
            entries.append({
                "optimizer": opt, "damping_ratio": z, "payload_mass": m, "stable": stable,
                "spectral_radius": float(resp.spectral_radius), **_step_entry(info, stable),
                "peak_torque": effort(resp.torque)["peak"],
                "peak_tip_deflection": effort(resp.tip_deflection_fine)["peak"],
                "sensitivity_peak": ms,
            })
            curves[(opt, z, m)] = (resp.t, resp.tip_displacement)
            if shaper is not None:
                entries[-1], curves[(opt, z, m)] = _shaped_variant(entries[-1], resp, r, dc, shaper, hold,
                                                                   settling_band, rise_limits)
    return entries, curves


def model_robustness_table(*, models: list, nk: int, Ts: float, N: float, controller: str, gains: dict, r: np.ndarray,
                           u_scale: float, settling_band: float, rise_limits, notch: Notch | None = None) -> list:
    """Every optimiser's controller on every model of tune's ``uncertainty_models`` (``report.json``
    ``model_robustness``): the same entries as :func:`robustness_table` with the model's ``plant`` name
    in place of the FD variant (no beam: no tip deflection)."""
    structure = PIDStructure.named(controller, N, Ts, notch)
    entries = []
    r0 = float(r[0])
    for m in models:
        a, b = np.asarray(m["a"], dtype=float), np.asarray(m["b"], dtype=float)
        plant = model_plant(a, b, nk, Ts, u_scale)
        zw = np.exp(1j * frequency_grid([plant], Ts) * Ts)
        Gw = plant.frequency_response(zw)
        for opt, g in gains.items():
            loop = build_arx_loop(a, b, kp=g[0], ki=g[1], kd=g[2], N=N, Ts=Ts, u_scale=u_scale, nk=nk,
                                  structure=structure, setpoint_weight=_setpoint(structure, g))
            with np.errstate(over="ignore", invalid="ignore"):
                resp = simulate_fd_loop(loop, r, None)
            stable = bool(resp.spectral_radius < 1.0)
            info = step_info(resp.t, resp.y, final_value=r0 if g[1] != 0 else (loop.dc_gain("y") * r0), reference=r0,
                             settling_band=settling_band, rise_limits=tuple(rise_limits))
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                ms = float(np.max(1.0 / np.abs(1.0 + structure.feedback_response([list(g[:3])], zw)[0] * Gw)))
            entries.append({
                "optimizer": opt, "plant": m["name"], "stable": stable, "spectral_radius": float(resp.spectral_radius),
                **_step_entry(info, stable), "peak_torque": effort(resp.torque)["peak"],
                "sensitivity_peak": ms,
            })
    return entries


def _shaped_variant(entry: dict, resp, r: np.ndarray, dc: float, shaper, hold: int, settling_band: float, rise_limits):
    """A robustness entry of the shaped loop (by superposition), the unshaped one under ``unshaped``; ``dc`` the
    unshaped entry's DC gain (1 for an unstable loop or a DC gain that is not finite)."""
    r0 = float(r[0])
    step = _fd_run(resp, r)
    shaped = shape_runs({"step": step}, shaper, r0, hold)["step"]
    info = step_info(resp.t, shaped["y"], final_value=dc * r0, reference=r0, settling_band=settling_band,
                     rise_limits=tuple(rise_limits))
    out = {**entry, **_step_entry(info, entry["stable"]),
           "peak_torque": effort(shaped["torque"])["peak"],
           "peak_tip_deflection": effort(shaped["tip_deflection_fine"])["peak"]}
    rs, ru, start = pair_residuals(shaped, step, out["settling_time"], entry["settling_time"])
    out["residual_tip_deflection"], out["residual_from"] = rs, start
    out["unshaped"] = {k: entry[k] for k in ("overshoot_percent", "settling_time", "settled", "peak_torque",
                                             "peak_tip_deflection")}
    out["unshaped"]["residual_tip_deflection"] = ru
    return out, (resp.t, shaped["tip_displacement"])
