"""``flexid evaluate CONFIG``: the tuned loops on the identified model and on the FD beam (paper Sec. 4).

Reads ``tune/result.json`` (gains, the ARX model they were tuned on, horizon, reference, N),
``identify/model.json`` (normalisation scales, decimation, the order sweep for the report) and
``simulate/summary.json`` (the beam, to rebuild the FD model). For each optimiser and each plant
of ``evaluate.plants`` it simulates the step response with and without the repeating-sequence
disturbance (Fig. 14) over the tuning horizon and writes

* ``report.json`` -- ``controllers.<ga|pso>.<model|fd>``: step metrics (DESIGN.md §4), cost,
  effort, margins, stability, residual vibration (FD), and the same under ``disturbed``;
* ``responses.mcap`` -- topics ``/<opt>/<plant>/step`` and ``/<opt>/<plant>/disturbed``
  (thinned by an integer stride to at most ``evaluate.response_samples`` samples);
* ``report.md`` (:mod:`flexid.report`) and ``plots/``.
"""

from __future__ import annotations

import numpy as np

from flexid.control.cost import loop_cost
from flexid.control.loops import (
    build_arx_loop,
    build_fd_loop,
    closed_loop_poles,
    simulate_fd_loop,
)
from flexid.control.lti import state_space_frequency_response, zoh_discretise
from flexid.control.metrics import (
    closed_loop_dc_gain,
    deviation,
    effort,
    residual_vibration,
    stability_margins,
    step_info,
)
from flexid.control.pid import pid_transfer_function
from flexid.errors import DataError, UpstreamError
from flexid.optim import OPTIMIZERS
from flexid.plant.beam import BeamProperties, build_fd_model
from flexid.plant.excitation import repeating_sequence
from flexid.stages import StageContext
from flexid.store.artifacts import from_json_float
from flexid.store.mcap import write_signals

STAGE = "evaluate"
#: units of the responses.mcap fields that are not in flexid.store.mcap.SIGNAL_FIELDS
RESPONSE_UNITS = {"reference": "1 (normalised output)", "output": "1 (normalised output)",
                  "control": "1 (normalised control)", "disturbance": "1 (normalised control)"}


def _field(doc: dict, key: str, path, command: str):
    try:
        return doc[key]
    except KeyError:
        raise UpstreamError(f"{path}: no '{key}' key (written by an older flexid?)", command) from None


def _step_metrics(t, y, e, final_value, reference, cfg, Ts, cost_kind) -> dict:
    info = step_info(
        t, y, final_value=final_value, reference=reference,
        settling_band=cfg.settling_band, rise_limits=tuple(cfg.rise_limits),
    ).as_dict()
    info["cost"] = loop_cost(e, Ts, cost_kind)
    return info


def _model_plant(a, b, gains, N, Ts, r, d, cfg, cost_kind, u_scale):
    """Both runs (step, disturbed) of one controller on the ARX model."""
    kp, ki, kd = gains
    poles = closed_loop_poles(a, b, kp, ki, kd, N, Ts)
    A_ = np.concatenate([[1.0], a])  # A(z^-1) = 1 + a1 z^-1 + ..., B(z^-1) = b1 z^-1 + ... (nk = 1)
    B_ = np.concatenate([[0.0], b])
    A1, B1 = float(np.sum(A_)), float(np.sum(B_))
    dc = closed_loop_dc_gain(kp, ki, B1 / A1 if A1 != 0 else float("inf"))
    K = r.size
    t = np.arange(K) * Ts
    runs = {}
    loop_ss = build_arx_loop(a, b, kp=kp, ki=ki, kd=kd, N=N, Ts=Ts, u_scale=u_scale)
    for label, dist in (("step", None), ("disturbed", d)):
        with np.errstate(over="ignore", invalid="ignore"):
            resp = simulate_fd_loop(loop_ss, r, dist)
        runs[label] = {"t": t, "y": resp.y, "e": r - resp.y, "u": resp.u, "torque": resp.torque}
    num, den = pid_transfer_function(kp, ki, kd, N, Ts)

    def loop(z):
        zi = 1.0 / z
        G = np.polyval(B_[::-1], zi) / np.polyval(A_[::-1], zi)
        return G * np.polyval(num[::-1], zi) / np.polyval(den[::-1], zi)

    return runs, poles, dc, stability_margins(loop, Ts)


def _fd_plant(ss, hold, fd_dt, gains, N, u_scale, y_scale, r, d, G_fd):
    kp, ki, kd = gains
    loop = build_fd_loop(ss.A, ss.B, ss.C, fd_time_step=fd_dt, hold=hold, kp=kp, ki=ki, kd=kd, N=N,
                         u_scale=u_scale, y_scale=y_scale)
    runs = {}
    for label, dist in (("step", None), ("disturbed", d)):
        with np.errstate(over="ignore", invalid="ignore"):
            resp = simulate_fd_loop(loop, r, dist, fine=hold > 1)
        runs[label] = {
            "t": resp.t, "y": resp.y, "e": r - resp.y, "u": resp.u, "torque": resp.torque,
            "tip_displacement": resp.tip_displacement, "tip_deflection": resp.tip_deflection,
            "t_fine": resp.t_fine if hold > 1 else resp.t,
            "tip_deflection_fine": resp.tip_deflection_fine if hold > 1 else resp.tip_deflection,
        }
    Ts = hold * fd_dt
    num, den = pid_transfer_function(kp, ki, kd, N, Ts)

    def L(z):
        zi = 1.0 / z
        return G_fd(z) * (u_scale / y_scale) * np.polyval(num[::-1], zi) / np.polyval(den[::-1], zi)

    return runs, loop.poles(), loop.dc_gain("y"), stability_margins(L, Ts)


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
    # the final value of a stable loop is its DC gain times the reference (DESIGN.md §4); an
    # unstable loop has none, so its metrics are taken relative to the reference
    final = dc * r0 if stable and np.isfinite(dc) else r0
    out = {}
    for label, run in runs.items():
        m = _step_metrics(run["t"], run["y"], run["e"], final, r0, cfg, Ts, cost_kind)
        eff = effort(run["torque"])
        m["effort"] = {"peak_torque": eff["peak"], "rms_torque": eff["rms"]}
        if fd:
            m["residual_vibration"] = residual_vibration(run["t_fine"], run["tip_deflection_fine"], m["settling_time"])
            m["peak_tip_deflection"] = effort(run["tip_deflection_fine"])["peak"]
            m["final_tip_displacement"] = float(run["tip_displacement"][-1])
        out[label] = m
    report = out["step"]
    dist = out["disturbed"]
    dev = deviation(runs["disturbed"]["y"], runs["step"]["y"])
    dist["deviation"] = {"peak": dev["peak"], "rms": dev["rms"]}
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
    report["margins"] = margins.as_dict()
    # an infinite margin (no crossover) is written as null: say which crossovers exist
    report["margins"]["phase_crossover"] = bool(np.isfinite(margins.phase_crossover_hz))
    report["margins"]["gain_crossover"] = bool(np.isfinite(margins.gain_crossover_hz))
    if fd:
        report["reference_m"] = r0 * y_scale
    return report


def _thin(n: int, most: int) -> int:
    return max(1, -(-n // most))


def run(ctx: StageContext) -> None:
    cfg = ctx.config.evaluate
    ctx.run.require_current("tune", ctx.config)
    inputs = [ctx.run.path("tune", "result"), ctx.run.path("identify", "model"), ctx.run.path("simulate", "summary")]
    result = ctx.read_json("tune", "result")
    model = ctx.read_json("identify", "model")
    summary = ctx.read_json("simulate", "summary")
    rpath, tcmd = ctx.run.path("tune", "result"), ctx.run.command("tune")
    mpath, icmd = ctx.run.path("identify", "model"), ctx.run.command("identify")
    spath, scmd = ctx.run.path("simulate", "summary"), ctx.run.command("simulate")

    with ctx.parsing("tune", "result"):  # result.json and the model.json fields it relies on
        a = np.asarray(_field(result, "a", rpath, tcmd), dtype=float)
        b = np.asarray(_field(result, "b", rpath, tcmd), dtype=float)
        Ts = float(_field(result, "sample_time", rpath, tcmd))
        N = float(_field(result, "filter_coefficient", rpath, tcmd))
        horizon = float(_field(result, "horizon", rpath, tcmd))
        r0 = float(_field(result, "reference", rpath, tcmd))
        cost_kind = str(result.get("cost", "mse"))
        K = int(result.get("samples", int(round(horizon / Ts))))
        norm = _field(model, "normalization", mpath, icmd)
        u_scale, y_scale = float(norm["u_scale"]), float(norm["y_scale"])
        optimizers = [o for o in OPTIMIZERS if o in result]  # registry order
        if not optimizers:
            raise UpstreamError(f"{rpath}: no tuned controller (none of {', '.join(OPTIMIZERS)})", tcmd)
        gains = {o: tuple(float(result[o][g]) for g in ("kp", "ki", "kd")) for o in optimizers}

    t = np.arange(K) * Ts
    r = np.full(K, r0)
    dcfg = cfg.disturbance
    d = repeating_sequence(t, dcfg.times, dcfg.values, start=dcfg.start, gain=dcfg.gain)

    fd_ss = hold = fd_dt = G_fd = None
    if "fd" in cfg.plants:
        fd_dt = float(_field(summary, "sample_time", spath, scmd))
        hold = int(round(Ts / fd_dt))
        if hold < 1 or abs(hold * fd_dt - Ts) > 1e-9 * Ts:
            raise DataError(
                f"the model's sample time {Ts:g} s is not a whole number of FD steps of {fd_dt:g} s; "
                f"the FD closed loop needs identify.decimate to be an integer (evaluate.plants: drop 'fd' or re-identify)"
            )
        beam = _field(summary, "beam", spath, scmd)
        fdm = build_fd_model(
            BeamProperties(**{k: float(beam[k]) for k in ("length", "flexural_rigidity", "mass_per_length", "hub_inertia", "payload_mass")}),
            int(_field(summary, "sections", spath, scmd)), fd_dt, float(summary.get("damping_ratio", 0.0)),
        )
        fd_ss = fdm.state_space()
        Ad, Bd, _, _ = zoh_discretise(fd_ss.A, fd_ss.B, hold)
        G_fd = state_space_frequency_response(Ad, Bd, fd_ss.C[1])

    controllers: dict = {}
    signals: dict = {}
    simulated: dict = {}
    with ctx.progress(len(optimizers) * len(cfg.plants), "evaluate") as bar:
        for opt in optimizers:
            controllers[opt] = {"gains": dict(zip(("kp", "ki", "kd"), gains[opt])),
                                "tuned_cost": from_json_float(result[opt].get("cost"))}
            for plant in cfg.plants:
                key = (plant, gains[opt])  # optimisers that found the same gains share one simulation
                if key in simulated:
                    runs, poles, dc, mg = simulated[key]
                elif plant == "model":
                    runs, poles, dc, mg = simulated[key] = _model_plant(a, b, gains[opt], N, Ts, r, d, cfg, cost_kind, u_scale)
                else:
                    runs, poles, dc, mg = simulated[key] = _fd_plant(fd_ss, hold, fd_dt, gains[opt], N, u_scale, y_scale,
                                                                     r, d, G_fd)
                controllers[opt][plant] = _summarise(runs, poles, dc, mg, r0, cfg, Ts, cost_kind, plant == "fd", y_scale)
                signals[(opt, plant)] = runs
                bar.update()

    report = {
        "controllers": controllers,
        "plants": list(cfg.plants),
        "optimizers": optimizers,
        "sample_time": Ts,
        "samples": K,
        "horizon": horizon,
        "reference": r0,
        "cost": cost_kind,
        "filter_coefficient": N,
        "normalization": {"u_scale": u_scale, "y_scale": y_scale},
        "model": {"order": result.get("model_order", model.get("order")), "a": a.tolist(), "b": b.tolist()},
        "fd": {"time_step": fd_dt, "hold": hold, "sections": summary.get("sections"),
               "damping_ratio": summary.get("damping_ratio"),
               "natural_frequencies_hz": summary.get("natural_frequencies_hz", [])[:5]} if fd_ss is not None else None,
        "disturbance": {**dcfg.model_dump(mode="json"), "peak": float(np.max(np.abs(d))) if d.size else 0.0,
                        "peak_torque": float(u_scale * np.max(np.abs(d))) if d.size else 0.0},
        "settling_band": cfg.settling_band,
        "rise_limits": list(cfg.rise_limits),
        "units": {
            "rise_time": "s", "settling_time": "s", "peak_time": "s", "overshoot_percent": "%",
            "peak": "normalised output", "steady_state_error": "fraction of the reference",
            "cost": f"{cost_kind} of the normalised error", "effort": "N m", "residual_vibration": "m (RMS elastic tip deflection after settling)",
            "deviation": "normalised output (peak_m, rms_m: m)", "margins": "gain 1 (and dB), phase degrees, crossovers Hz",
        },
    }

    from flexid.stages import report as report_md

    plots = ctx.plots("evaluate")
    y_unit = (model.get("units") or {}).get("output") or "m"

    with ctx.output(STAGE, inputs) as out:
        stride = _thin(K, cfg.response_samples)
        with open(out.artifact("responses"), "wb") as f:
            m = ctx.mcap(f, STAGE)
            for (opt, plant), runs in signals.items():
                for label, run_ in runs.items():
                    cols = {
                        "t": run_["t"][::stride],
                        "reference": r[::stride],
                        "output": run_["y"][::stride],
                        "control": run_["u"][::stride],
                        "torque": run_["torque"][::stride],
                        "disturbance": (d if label == "disturbed" else np.zeros(K))[::stride],
                    }
                    if plant == "fd":
                        cols["tip_displacement"] = run_["tip_displacement"][::stride]
                        cols["tip_deflection"] = run_["tip_deflection"][::stride]
                    # one schema per message type: the FD messages also carry the beam's tip signals
                    write_signals(m, f"/{opt}/{plant}/{label}", "Response" if plant == "model" else "FdResponse",
                                  cols, Ts * stride, units=RESPONSE_UNITS,
                                  doc="closed-loop sample: t s, reference/output normalised, control normalised, "
                                      "torque N m, disturbance normalised"
                                      + (", tip_displacement m, tip_deflection m" if plant == "fd" else ""))
            m.finish()
        out.write_json("report", report)

        step = {key: (runs["step"]["t"], runs["step"]["y"]) for key, runs in signals.items()}
        diverging = {key for key in signals if not controllers[key[0]][key[1]]["stable"]}
        stable_peaks = [controllers[o][p]["effort"]["peak_torque"] for (o, p) in signals if (o, p) not in diverging]
        torque_limit = 3 * max(stable_peaks) if stable_peaks else 10 * u_scale
        model_curves = {k: v for k, v in step.items() if k[1] == "model"}
        figures = []
        if model_curves:
            plots.step_responses(out.plot("step_responses.png"), model_curves, r0,
                                 "Step responses on the identified model (Figs. 13, 15)", diverging, y_scale, y_unit)
            figures.append("step_responses.png")
        plots.step_responses(out.plot("step_responses_all.png"), step, r0,
                             "Step responses: model (solid) and FD beam (dashed)", diverging, y_scale, y_unit)
        figures.append("step_responses_all.png")
        plots.disturbance(out.plot("disturbance.png"), t, d, "Repeating-sequence disturbance added after the controller (Fig. 14)",
                          u_scale)
        figures.append("disturbance.png")
        dist = {key: (runs["disturbed"]["t"], runs["disturbed"]["y"]) for key, runs in signals.items()}
        plots.step_responses(out.plot("disturbed.png"), dist, r0, "Step responses with the disturbance", diverging, y_scale, y_unit)
        figures.append("disturbed.png")
        plots.control_signals(out.plot("control.png"), {key: (runs["step"]["t"], runs["step"]["torque"]) for key, runs in signals.items()},
                              "Hub torque of each loop (step)", torque_limit, diverging)
        figures.append("control.png")
        fd_keys = [k for k in signals if k[1] == "fd"]
        if fd_keys:
            tip = {k: (signals[k]["step"]["t"], signals[k]["step"]["tip_displacement"]) for k in fd_keys}
            defl = {k: (signals[k]["step"]["t_fine"], signals[k]["step"]["tip_deflection_fine"]) for k in fd_keys}
            plots.fd_responses(out.plot("fd_responses.png"), tip, defl, r0 * y_scale, "The tuned PIDs on the FD beam", diverging)
            figures.append("fd_responses.png")
        text = report_md.render(report, model, result, summary, figures, ctx.run.root, plot_format=ctx.plot_format)
        out.write_text("report_md", text)

    for opt in optimizers:
        for plant in cfg.plants:
            c = controllers[opt][plant]
            if c["stable"]:
                detail = (
                    f"stable    rise {c['rise_time']:.3g} s, overshoot {c['overshoot_percent']:.3g} %, "
                    f"settling {c['settling_time']:.3g} s, {cost_kind} {c['cost']:.3g}"
                )
            else:
                modes = ", ".join(f"{f:.3g}" for f in c["unstable_modes_hz"]) or "-"
                detail = f"UNSTABLE  spectral radius {c['spectral_radius']:.8g}, growing poles at {modes} Hz"
            ctx.echo(f"evaluate: {opt.upper():3s} on {plant:5s}: {detail}")
    ctx.echo(f"evaluate: -> {ctx.run.stage_dir(STAGE)}")
