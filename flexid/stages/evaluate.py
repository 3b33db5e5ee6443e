"""``flexid evaluate CONFIG``: the tuned loops on the identified model and on the FD beam (paper Sec. 4).

Reads ``tune/result.json`` (gains, the ARX model they were tuned on, horizon, reference, N),
``identify/model.json`` (normalisation scales, decimation, the order sweep for the report) and
``simulate/summary.json`` (the beam, to rebuild the FD model). For each optimiser and each plant
of ``evaluate.plants`` it simulates the step response with and without the repeating-sequence
disturbance (Fig. 14) over the tuning horizon and writes

* ``report.json`` -- ``controllers.<ga|pso>.<model|fd>``: step metrics (docs/contract.md §4), cost,
  effort, margins, stability, residual vibration (FD), and the same under ``disturbed``;
* ``responses.mcap`` -- topics ``/<opt>/<plant>/step`` and ``/<opt>/<plant>/disturbed``
  (thinned by an integer stride to at most ``evaluate.response_samples`` samples);
* ``report.md`` (:mod:`flexid.report`) and ``plots/``.
"""

from __future__ import annotations

import numpy as np

from flexid.control.evaluation import (
    evaluate_controllers,
    model_robustness_table,
    robustness_table,
)
from flexid.control.pid import CONTROLLERS, Notch
from flexid.control.tuning import BeamSource, fd_hold, fd_variants
from flexid.errors import DataError, UpstreamError
from flexid.optim import OPTIMIZERS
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


def _thin(n: int, most: int) -> int:
    return max(1, -(-n // most))


def run(ctx: StageContext) -> None:
    cfg = ctx.config.evaluate
    ctx.require_current("tune")
    src = ctx.signals_stage  # simulate, or ingest for a recording (no FD beam: the config allows no fd plant then)
    inputs = [ctx.run.path("tune", "result"), ctx.run.path("identify", "model"), ctx.run.path(src, "summary")]
    result = ctx.read_json("tune", "result")
    model = ctx.read_json("identify", "model")
    summary = ctx.read_json(src, "summary")
    rpath, tcmd = ctx.run.path("tune", "result"), ctx.run.command("tune")
    mpath, icmd = ctx.run.path("identify", "model"), ctx.run.command("identify")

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
        controller = str(result.get("controller", "pid"))
        gain_names = CONTROLLERS.get(controller)
        if gain_names is None:
            raise UpstreamError(f"{rpath}: unknown controller {controller!r} (allowed: {', '.join(CONTROLLERS)})", tcmd)
        nk = int(result.get("nk", model.get("nk", 1)))
        nd = result.get("notch")
        notch = Notch(float(nd["frequency_hz"]), float(nd["zeta_zero"]), float(nd["zeta_pole"]), Ts) if nd else None
        gains = {o: tuple(float(result[o][g]) for g in gain_names) for o in optimizers}

    t = np.arange(K) * Ts
    r = np.full(K, r0)
    dcfg = cfg.disturbance
    d = repeating_sequence(t, dcfg.times, dcfg.values, start=dcfg.start, gain=dcfg.gain)

    fd_ss = hold = fd_dt = beam = None
    if "fd" in cfg.plants or cfg.variants.damping_ratio or cfg.variants.payload_mass:
        with ctx.parsing("simulate", "summary"):
            beam = BeamSource.from_summary(summary)
        fd_dt = beam.time_step
        try:
            hold = fd_hold(Ts, fd_dt)
        except DataError as exc:
            raise DataError(f"{exc} (evaluate.plants: drop 'fd' or re-identify)") from None
        fd_ss = beam.state_space(beam.damping_ratio, beam.props.payload_mass)

    from flexid.stages import report as report_md

    plots = ctx.plots("evaluate")
    y_unit = (model.get("units") or {}).get("output") or "m"
    title_model = "Step responses on the identified model (Figs. 13, 15)"

    with ctx.output(STAGE, inputs) as out:
        # each figure is queued as soon as its data exist: the plot processes draw the disturbance
        # and the model's step responses while this process simulates the FD loops and encodes
        plots.disturbance(out.plot("disturbance.png"), t, d, "Repeating-sequence disturbance added after the controller (Fig. 14)",
                          u_scale)

        def model_figure(plant: str, summaries: dict, runs: dict) -> None:
            if plant == "model":
                curves = {key: (rr["step"]["t"], rr["step"]["y"]) for key, rr in runs.items()}
                unstable = {(opt, plant) for opt, c in summaries.items() if not c["stable"]}
                plots.step_responses(out.plot("step_responses.png"), curves, r0, title_model, unstable, y_scale, y_unit)

        with ctx.progress(len(optimizers) * len(cfg.plants), "evaluate") as bar:
            runs_by_plant, signals = evaluate_controllers(
                a=a, b=b, nk=nk, Ts=Ts, N=N, controller=controller, gains=gains, r=r, d=d, cfg=cfg, cost_kind=cost_kind,
                u_scale=u_scale, y_scale=y_scale, fd=(fd_ss, hold, fd_dt) if "fd" in cfg.plants else None, progress=bar,
                notch=notch, on_plant=model_figure)
        controllers = {
            opt: {"gains": runs_by_plant[opt].pop("gains"), "tuned_cost": from_json_float(result[opt].get("cost")),
                  **runs_by_plant[opt]}
            for opt in optimizers
        }
        robustness, robust_curves = [], {}
        if beam is not None and (cfg.variants.damping_ratio or cfg.variants.payload_mass):
            robustness, robust_curves = robustness_table(
                beam=beam, variants=fd_variants(beam, cfg.variants), hold=hold, Ts=Ts, N=N, controller=controller,
                gains=gains, r=r, u_scale=u_scale, y_scale=y_scale, settling_band=cfg.settling_band,
                rise_limits=cfg.rise_limits, notch=notch)

        uncertain = result.get("uncertainty_models") or []  # tune's model_samples / model_modes, the same models
        with ctx.parsing("tune", "result"):
            model_robustness = model_robustness_table(
                models=uncertain, nk=nk, Ts=Ts, N=N, controller=controller, gains=gains, r=r, u_scale=u_scale,
                settling_band=cfg.settling_band, rise_limits=cfg.rise_limits, notch=notch) if uncertain else []

        report = {
            "controllers": controllers,
            "controller": controller,
            "notch": notch.as_dict() if notch is not None else None,
            "nk": nk,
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
            "robustness": robustness,
            **({"model_robustness": model_robustness} if model_robustness else {}),
            "settling_band": cfg.settling_band,
            "rise_limits": list(cfg.rise_limits),
            "units": {
                "rise_time": "s", "settling_time": "s", "peak_time": "s", "overshoot_percent": "%",
                "peak": "normalised output", "steady_state_error": "fraction of the reference",
                "cost": f"{cost_kind} of the normalised error", "effort": "N m", "residual_vibration": "m (RMS elastic tip deflection after settling)",
                "deviation": "normalised output (peak_m, rms_m: m)", "margins": "gain 1 (and dB), phase degrees, crossovers Hz",
            },
        }


        step = {key: (runs["step"]["t"], runs["step"]["y"]) for key, runs in signals.items()}
        diverging = {key for key in signals if not controllers[key[0]][key[1]]["stable"]}
        stable_peaks = [controllers[o][p]["effort"]["peak_torque"] for (o, p) in signals if (o, p) not in diverging]
        torque_limit = 3 * max(stable_peaks) if stable_peaks else 10 * u_scale
        model_curves = {k: v for k, v in step.items() if k[1] == "model"}
        figures = []
        if model_curves:
            figures.append("step_responses.png")  # queued by model_figure
        plots.step_responses(out.plot("step_responses_all.png"), step, r0,
                             "Step responses: model (solid) and FD beam (dashed)", diverging, y_scale, y_unit)
        figures.append("step_responses_all.png")
        figures.append("disturbance.png")  # queued first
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
        if robust_curves:
            plots.variant_responses(out.plot("fd_variants.png"), robust_curves, r0 * y_scale,
                                    "FD step responses across the beam variants")
            figures.append("fd_variants.png")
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
        if result[opt].get("feasible") is False:
            ctx.echo(f"evaluate: {opt.upper():3s} is INFEASIBLE: tune found no candidate meeting every constraint; "
                     f"this is the least-violating one")
    for opt in optimizers if model_robustness else ():
        rows = [e for e in model_robustness if e["optimizer"] == opt]
        stable = [e for e in rows if e["stable"]]
        worst = max((e["overshoot_percent"] for e in stable), default=float("nan"))
        ctx.echo(f"evaluate: {opt.upper():3s} on {len(rows)} uncertain models: {len(stable)} stable, worst overshoot "
                 f"{worst:.3g} %, worst Ms {max((e['sensitivity_peak'] for e in rows), default=float('nan')):.3g}")
    for e in robustness:
        ctx.echo(f"evaluate: {e['optimizer'].upper():3s} on FD ζ={e['damping_ratio']:g}, payload {e['payload_mass']:g} kg: "
                 + (f"stable, overshoot {e['overshoot_percent']:.3g} %, settling {e['settling_time']:.3g} s, "
                    f"peak torque {e['peak_torque']:.3g} N m, Ms {e['sensitivity_peak']:.3g}" if e["stable"] else "UNSTABLE"))
    ctx.echo(f"evaluate: -> {ctx.run.stage_dir(STAGE)}")
