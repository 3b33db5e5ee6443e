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
* ``report.md`` (:mod:`flexid.stages.report`) and ``plots/``.

:func:`run` is :func:`_read` (the documents, as :class:`Inputs`), :func:`compute` (the numerics, no file touched:
an :class:`Evaluation` with the report.json document) and :func:`_write`. The loops' figures are queued while
:func:`compute` runs, as soon as their data exist: the disturbance and the model's step responses are drawn during
the FD simulations, the figures of every loop while the FD variants and the open-loop manoeuvres are computed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexid.control.evaluation import (
    evaluate_controllers,
    model_robustness_table,
    robustness_table,
)
from flexid.control.pid import CONTROLLERS, Notch
from flexid.control.shaping import GridShaper, grid_shaper_from_document
from flexid.control.tuning import BeamSource, fd_hold, fd_variants
from flexid.documents import Model, PlantSignals, Recording, Report, Result, Summary
from flexid.errors import ConfigError, DataError, UpstreamError
from flexid.optim import OPTIMIZERS
from flexid.plant.beam import FDModel
from flexid.plant.excitation import repeating_sequence
from flexid.plots.evaluate import CUT
from flexid.plots.lines import envelope
from flexid.plots.style import Palette
from flexid.stages import StageContext
from flexid.store import catalog
from flexid.store.encoding import from_json_float
from flexid.store.mcap import SIGNAL_FIELDS, write_signals
from flexid.text import MISSING, mm

STAGE = "evaluate"
#: units of the responses.mcap fields that are not in flexid.store.mcap.SIGNAL_FIELDS
RESPONSE_UNITS = {"reference": "1 (normalised output)", "output": "1 (normalised output)",
                  "control": "1 (normalised control)", "disturbance": "1 (normalised control)"}


@dataclass(frozen=True)
class Loops:
    """What evaluate simulates, from result.json and model.json (normalised units; Ts, horizon in s)."""

    a: np.ndarray
    b: np.ndarray
    nk: int
    order: int
    Ts: float
    N: float
    K: int
    horizon: float
    r0: float
    cost_kind: str
    u_scale: float
    y_scale: float
    optimizers: list
    controller: str
    notch: Notch | None
    gains: dict
    shaper: GridShaper | None = None  # tune.shaper on the reference (docs/shaping.md)
    #: the plant's input and output as the figures, responses.mcap and report.md name them (a recording's channels)
    signals: PlantSignals = PlantSignals()


def _loops(ctx: StageContext, result, model) -> Loops:
    """The tuned loops of ``result`` (typed result.json) on the model of ``model`` (typed model.json)."""
    rpath, tcmd = ctx.run.path("tune", "result"), ctx.run.command("tune")
    Ts = result.sample_time
    optimizers = [o for o in OPTIMIZERS if o in result.controllers()]  # registry order
    if not optimizers:
        raise UpstreamError(f"{rpath}: no tuned controller (none of {', '.join(OPTIMIZERS)})", tcmd)
    if (why := result.missing(ctx.config.tune.optimizers)) is not None:
        raise UpstreamError(f"{rpath}: {why}", tcmd)
    controller = result.controller
    if (gain_names := CONTROLLERS.get(controller)) is None:
        raise UpstreamError(f"{rpath}: unknown controller {controller!r} (allowed: {', '.join(CONTROLLERS)})", tcmd)
    shaper = grid_shaper_from_document(result.shaper) if result.shaper is not None else None
    return Loops(
        a=np.asarray(result.a, dtype=float), b=np.asarray(result.b, dtype=float),
        nk=result.nk if result.nk is not None else model.nk,
        order=result.model_order if result.model_order is not None else model.order, Ts=Ts, N=result.filter_coefficient,
        K=result.samples if result.samples is not None else int(round(result.horizon / Ts)), horizon=result.horizon,
        r0=result.reference, cost_kind=result.cost, u_scale=model.normalization.u_scale,
        y_scale=model.normalization.y_scale, optimizers=optimizers, controller=controller,
        notch=Notch.from_document(result.notch, Ts) if result.notch is not None else None,
        gains={o: tuple(float(getattr(getattr(result, o), g)) for g in gain_names) for o in optimizers}, shaper=shaper,
        signals=model.plant_signals(recorded=catalog.source_of(ctx.config) != "simulate"))


def _beam(cfg, summary: Summary, Ts: float):
    """``(beam, fd_ss, hold)`` of the FD beam when evaluate needs it, else Nones."""
    if not ("fd" in cfg.plants or cfg.variants.damping_ratio or cfg.variants.payload_mass or cfg.open_loop is not None):
        return None, None, None
    beam = BeamSource.from_summary(summary)
    try:
        hold = fd_hold(Ts, beam.time_step)
    except DataError as exc:
        raise DataError(f"{exc} (evaluate.plants: drop 'fd' or re-identify)") from None
    return beam, beam.state_space(beam.damping_ratio, beam.props.payload_mass), hold


def _open_loop(cfg, modes: list | None, beam, Ts: float, hold: int | None) -> dict:
    """``evaluate.open_loop``: the manoeuvre on the FD beam and every FD variant, unshaped and shaped,
    and the robustness curves (analytic, and measured on the nominal beam and the variants)."""
    import dataclasses

    from flexid.control import open_loop as ol_core
    from flexid.control.shaping import build_shaper, shaper_modes
    from flexid.plant.beam import build_fd_model
    from flexid.plant.excitation import (
        active_end,
        excitation_problems,
        generate_excitation,
    )

    ol, key = cfg.open_loop, "evaluate.open_loop.shaper"
    if beam is None or hold is None:
        raise ConfigError("evaluate.open_loop: needs the simulated FD beam (simulate/summary.json) at a whole number "
                          "of FD steps per controller sample")
    dt = beam.time_step
    n = int(round(ol.duration / dt))
    for field, msg in excitation_problems(ol.torque, dt, ol.duration):
        raise ConfigError(f"evaluate.open_loop.torque.{field}: {msg}")
    try:
        shaper = build_shaper(ol.shaper, modes, Ts, key, horizon_samples=n // hold)
        freqs, zetas = shaper_modes(ol.shaper, modes, key)
    except ValueError as exc:
        raise ConfigError(f"{exc} (evaluate.open_loop.duration: {ol.duration:g} s)" if "horizon" in str(exc) else str(exc)) from None
    torque = generate_excitation(ol.torque, n, dt, np.random.default_rng(np.random.SeedSequence(0)))
    ratios = np.round(np.linspace(0.5, 1.5, 11), 12)  # true/design frequency ratios of the measured curve
    last = active_end(torque) * dt  # s: the torque's end
    # the shaped manoeuvre's end, with the longest shaper of the curve (designed at f/1.5), and a sample
    if last + ratios[-1] * shaper.duration + Ts >= (n - 1) * dt:
        raise ConfigError(f"evaluate.open_loop.duration: {ol.duration:g} s leaves no free vibration after the shaped "
                          f"manoeuvre (torque {'cut off at' if last >= n * dt else 'until'} {last:.4g} s, then up to "
                          f"{ratios[-1] * shaper.duration:.4g} s of shaper) to measure the residual on; lengthen it")

    def fd(z, m):
        return build_fd_model(dataclasses.replace(beam.props, payload_mass=float(m)), beam.sections, dt, float(z))

    models = {"fd": fd(beam.damping_ratio, beam.props.payload_mass)}
    for z, m in fd_variants(beam, cfg.variants):
        models[f"fd:damping_ratio={z:g},payload_mass={m:g}"] = fd(z, m)
    plants = ol_core.open_loop_manoeuvre(models, torque, shaper, dt)
    records = plants.pop("_records")
    for name, entry in plants.items():
        f1 = float(models[name].natural_frequencies_hz[0])
        entry.update({"first_mode_hz": f1, "frequency_ratio": f1 / freqs[0]})
    analytic = ol_core.analytic_curves(ol.shaper.kinds, freqs, zetas, ol.shaper.tolerance, Ts, ol.shaper.timing,
                                       bands=ol.shaper.bands, grid=shaper)
    measured = ol_core.measured_ratio_curve(models["fd"], torque, ol.shaper, freqs, zetas, Ts, ratios)
    return {"plants": plants, "shaper": shaper, "records": records, "analytic": analytic,
            "measured": (ratios, measured), "torque": torque, "time_step": dt}


def _band(b) -> list:
    return [from_json_float(b[0]), from_json_float(b[1])]


def _shaping_entries(shaper, shaping) -> dict:
    """report.json's shaping keys (docs/shaping.md); none when neither shaper is configured."""
    if shaper is None and shaping is None:
        return {}
    out = {"shaper": (shaper if shaper is not None else shaping["shaper"]).as_dict()}
    if shaping is not None:
        a = shaping["analytic"]
        ratios, measured = shaping["measured"]
        out["open_loop"] = shaping["plants"]
        out["open_loop_shaper"] = shaping["shaper"].as_dict()
        out["shaper_robustness"] = {
            "level": a["level"],
            "band": _band(a["configured"]["band"]),
            "kinds": {k: {"band": _band(v["band"]), "duration": v["duration"]} for k, v in a["kinds"].items()},
            "measured": {"ratios": ratios.tolist(), "residual_ratio": measured.tolist()},
            "definition": "band: frequency ratios (true/design) around 1 where the residual vibration (S1) is ≤ level; "
                          "configured shaper: the largest over its design modes, all scaled by the ratio; kinds: "
                          "each kind alone at the first design mode; measured: open-loop residual shaped/unshaped "
                          "on the nominal FD beam with the shaper designed at f/ratio",
        }
    return out


def _shaping_figures(ctx, out, shaper, shaping, signals) -> list[str]:
    """Queue the shaping figures (flexid.plots.shaping); their file names."""
    plots = ctx.plots("shaping")
    names = []
    if shaping is not None:
        variants = {n: (e["frequency_ratio"], e["ratio"]) for n, e in shaping["plants"].items()}
        plots.robustness_curves(out.plot("shaper_robustness.png"), shaping["analytic"], shaping["measured"], variants,
                                "Residual vibration vs true/design frequency: analytic (S1) and measured (FD beams)")
        plots.open_loop(out.plot("open_loop.png"), {name: (envelope(t, un), envelope(t, sh)) for name, (t, un, sh)
                                                    in shaping["records"].items()}, shaping["plants"],
                        "Open-loop manoeuvre: tip deflection unshaped and shaped")
        names += ["shaper_robustness.png", "open_loop.png"]
    if shaper is not None:
        curves = {opt: tuple(envelope(runs[k]["t_fine"], runs[k]["tip_deflection_fine"]) for k in ("unshaped", "step"))
                  for (opt, plant), runs in signals.items() if plant == "fd"}
        if curves:
            plots.closed_loop(out.plot("shaped_loops.png"), curves, "Closed loop on the FD beam: tip deflection "
                              "without and with the shaper on the reference", Palette.of_registry())
            names.append("shaped_loops.png")
    return names


def _echo_shaping(ctx, controllers: dict, shaping, shaper) -> None:
    sh = shaper if shaper is not None else (shaping or {}).get("shaper")
    if sh is not None and sh.bands:
        ctx.echo(f"evaluate: shaper: {len(sh.samples)} impulses over {sh.duration:.4g} s, residual vibration (S1) on the "
                 "bands " + ", ".join(f"{lo:g}–{hi:g}: {100 * v:.3g} %" for (lo, hi), v in zip(sh.bands, sh.band_residuals())))
    if shaping is not None:
        for name, e in shaping["plants"].items():
            ctx.echo(f"evaluate: open loop on {name}: residual tip deflection {_mm(e['unshaped']['residual_tip_deflection'])} "
                     f"unshaped, {_mm(e['shaped']['residual_tip_deflection'])} shaped ({100 * e['ratio']:.3g} %)")
        a = shaping["analytic"]
        for kind, v in [("configured", a["configured"]), *a["kinds"].items()]:
            lo, hi = v["band"]
            ctx.echo(f"evaluate: shaper {kind}: residual ≤ {100 * a['level']:g} % for true/design frequency "
                     f"{lo:.3f}–{hi:.3f} (−{100 * (1 - lo):.1f} %/+{100 * (hi - 1):.1f} %)")
    if shaper is None:
        return
    for opt, per in controllers.items():
        c = per.get("fd")
        if isinstance(c, dict) and "unshaped" in c:
            u = c["unshaped"]
            ctx.echo(f"evaluate: {opt.upper():3s} on fd    shaped: residual tip deflection "
                     f"{_mm(c.get('residual_tip_deflection'))} (unshaped {_mm(u.get('residual_tip_deflection'))}), "
                     f"overshoot {c['overshoot_percent']:.3g} % (unshaped {u['overshoot_percent']:.3g} %)")


def _mm(v) -> str:
    """A length in m shown in mm (:func:`flexid.text.mm`), with its unit."""
    return mm(v) + ("" if v is None else " mm")


@dataclass(frozen=True)
class Inputs:
    """What evaluate reads: tune's result, identify's model, the source's summary, and what is built from them."""

    paths: list  # the files read (the manifest's inputs)
    result: Result
    model: Model
    summary: Summary | Recording  # a Recording has no FD beam (the config then allows no fd plant)
    loops: Loops
    t: np.ndarray  # s
    r: np.ndarray  # the reference, normalised output
    d: np.ndarray  # the repeating-sequence disturbance, normalised control
    #: the FD beam (:func:`_beam`; its time step ``beam.time_step``, s), its state space and FD steps per controller
    #: sample; None where evaluate needs no beam
    beam: BeamSource | None = None
    fd_ss: FDModel | None = None
    hold: int | None = None


@dataclass(frozen=True)
class Evaluation:
    """What evaluate computes from its :class:`Inputs`: report.json and what the figures, responses.mcap and
    report.md show besides."""

    report: Report
    #: report.json's ``controllers``: optimiser -> its ``gains``, ``tuned_cost`` and per plant the step metrics
    controllers: dict
    signals: dict  # (optimiser, plant) -> label -> the loop's samples
    robustness: list  # report.json's ``robustness`` (FD variants)
    robust_curves: dict  # the FD variants' step responses, for fd_variants.png
    model_rows: list  # report.json's ``model_robustness`` (tune's uncertain models)
    shaping: dict | None  # evaluate.open_loop's manoeuvres (:func:`_open_loop`)


def _read(ctx: StageContext) -> Inputs:
    """tune's result, identify's model and the source's summary (simulate's, or ingest's for a recording)."""
    cfg = ctx.config.evaluate
    ctx.require_current("tune")
    src = catalog.source_of(ctx.config)
    result, model = ctx.read_document("tune", "result"), ctx.read_document("identify", "model")
    summary = ctx.read_document(src, "summary")
    L = _loops(ctx, result, model)
    t = np.arange(L.K) * L.Ts
    dcfg = cfg.disturbance
    d = repeating_sequence(t, dcfg.times, dcfg.values, start=dcfg.start, gain=dcfg.gain)
    return Inputs([ctx.run.path("tune", "result"), ctx.run.path("identify", "model"), ctx.run.path(src, "summary")],
                  result, model, summary, L, t, np.full(L.K, L.r0), d, *_beam(cfg, summary, L.Ts))


def compute(cfg, inp: Inputs, progress, on_plant=None) -> Evaluation:
    """Every loop of ``inp`` (each optimiser on each plant of ``cfg.plants``, with and without the disturbance), the
    FD variants, tune's uncertain models and ``cfg.open_loop``'s manoeuvres, and report.json from them.

    ``progress(total, label)``: the progress bar of the loops (:meth:`StageContext.progress`), advanced per
    (optimiser, plant); ``on_plant(plant, summaries, runs)``: called once each plant's loops are simulated
    (:func:`flexid.control.evaluation.evaluate_controllers`; evaluate queues a figure there).
    """
    L, r, result = inp.loops, inp.r, inp.result
    with progress(len(L.optimizers) * len(cfg.plants), "evaluate") as bar:
        runs_by_plant, signals = evaluate_controllers(
            a=L.a, b=L.b, nk=L.nk, Ts=L.Ts, N=L.N, controller=L.controller, gains=L.gains, r=r, d=inp.d, cfg=cfg,
            cost_kind=L.cost_kind, u_scale=L.u_scale, y_scale=L.y_scale,
            fd=(inp.fd_ss, inp.hold, inp.beam.time_step) if "fd" in cfg.plants else None, progress=bar, notch=L.notch,
            on_plant=on_plant, shaper=L.shaper)
    controllers = {opt: {"gains": runs_by_plant[opt].pop("gains"), "tuned_cost": from_json_float(getattr(result, opt).cost),
                         **runs_by_plant[opt]} for opt in L.optimizers}
    robustness, robust_curves = [], {}
    if inp.beam is not None and (cfg.variants.damping_ratio or cfg.variants.payload_mass):
        robustness, robust_curves = robustness_table(
            beam=inp.beam, variants=fd_variants(inp.beam, cfg.variants), hold=inp.hold, Ts=L.Ts, N=L.N,
            controller=L.controller, gains=L.gains, r=r, u_scale=L.u_scale, y_scale=L.y_scale,
            settling_band=cfg.settling_band, rise_limits=cfg.rise_limits, notch=L.notch, shaper=L.shaper)
    modes = None if inp.model.modes is None else [m.model_dump() for m in inp.model.modes]  # the open-loop shaper's
    shaping = _open_loop(cfg, modes, inp.beam, L.Ts, inp.hold) if cfg.open_loop is not None else None
    rows = _model_robustness(cfg, L, r, result)
    report = _report(cfg, inp, controllers, robustness, rows, shaping)
    return Evaluation(report, controllers, signals, robustness, robust_curves, rows, shaping)


def _loop_figures(plots, out, L: Loops, plants: list) -> tuple:
    """``(on_plant, names)``: :func:`compute`'s ``on_plant``, which queues the step responses on the identified model
    once they exist and, once the last of ``plants`` is simulated, the figures of every loop (:func:`_figures`: drawn
    while the FD variants and the open-loop manoeuvres are computed); ``names`` fills with their file names."""
    summaries, signals, names = {}, {}, []

    def queue(plant: str, by_opt: dict, runs: dict) -> None:
        summaries.update({(opt, plant): c for opt, c in by_opt.items()})
        signals.update(runs)
        if plant == "model":
            unstable = {(opt, plant) for opt, c in by_opt.items() if not c["stable"]}
            curves = {key: _sent(rr["step"]["t"], rr["step"]["y"], CUT * abs(L.r0) if key in unstable else None)
                      for key, rr in runs.items()}
            plots.step_responses(out.plot("step_responses.png"), curves, L.r0,
                                 "Step responses on the identified model (Figs. 13, 15)", unstable, L.y_scale,
                                 L.signals.output_unit, L.signals.output, Palette.of_registry())
        if plant == plants[-1]:  # in compute's order of the loops: optimiser by optimiser, each with its plants
            loops = {(opt, p): signals[opt, p] for opt in by_opt for p in plants}
            names.extend(_figures(plots, out, L, loops, summaries))
    return queue, names


def _write(ctx: StageContext, out, inp: Inputs, ev: Evaluation, plots, figures: list) -> None:
    """The FD variants' and the shaping figures, responses.mcap, report.json and report.md (``figures``: the names of
    the figures queued so far, in report.md's order)."""
    from flexid.stages import report as report_md

    L, figures = inp.loops, list(figures)
    if ev.robust_curves:
        plots.variant_responses(out.plot("fd_variants.png"), ev.robust_curves, L.r0 * L.y_scale,  # masks, then envelopes
                                "FD step responses across the beam variants", Palette.of_registry())
        figures.append("fd_variants.png")
    figures += _shaping_figures(ctx, out, L.shaper, ev.shaping, ev.signals)
    _write_responses(ctx, out, ev.signals, inp.r, inp.d, L, ctx.config.evaluate.response_samples)
    out.write_document("report", ev.report)
    out.artifact("report_md").write_text(report_md.render(ev.report, inp.model, inp.result, inp.summary, figures,
                                                          ctx.run.root, plot_format=ctx.plot_format, signals=L.signals),
                                         encoding="utf-8")


def run(ctx: StageContext) -> None:
    """Read tune, identify and the source (:func:`_read`); simulate every loop (:func:`compute`, queueing the loops'
    figures as it goes: :func:`_loop_figures`); write report.json, report.md, responses.mcap and the other figures
    (:func:`_write`)."""
    cfg = ctx.config.evaluate
    inp = _read(ctx)
    L = inp.loops
    plots = ctx.plots("evaluate")
    with ctx.output(STAGE, inp.paths) as out:
        # a figure is queued once its data exist: the disturbance (and the model's step responses, through on_plant)
        # are drawn while the FD loops run (a figure's curves: _sent)
        plots.disturbance(out.plot("disturbance.png"), *envelope(inp.t, inp.d),
                          "Repeating-sequence disturbance added after the controller (Fig. 14)", L.u_scale,
                          L.signals.input_label())
        on_plant, figures = _loop_figures(plots, out, L, list(cfg.plants))
        ev = compute(cfg, inp, ctx.progress, on_plant=on_plant)
        _write(ctx, out, inp, ev, plots, figures)
    _echo(ctx, cfg, L, ev.controllers, ev.robustness, inp.result, ev.shaping)
    _echo_model_robustness(ctx, L, ev.model_rows)


def _model_robustness(cfg, L: Loops, r, result) -> list:
    """Every controller on tune's ``uncertainty_models`` (the same models): report.json's ``model_robustness``."""
    return model_robustness_table(
        models=[m.model_dump() for m in result.uncertainty_models], nk=L.nk, Ts=L.Ts, N=L.N, controller=L.controller,
        gains=L.gains, r=r, u_scale=L.u_scale, settling_band=cfg.settling_band, rise_limits=cfg.rise_limits,
        notch=L.notch)


def _echo_model_robustness(ctx: StageContext, L: Loops, rows: list) -> None:
    for opt in L.optimizers if rows else ():
        mine = [e for e in rows if e["optimizer"] == opt]
        stable = [e for e in mine if e["stable"]]
        worst = max((e["overshoot_percent"] for e in stable), default=float("nan"))
        ctx.echo(f"evaluate: {opt.upper():3s} on {len(mine)} uncertain models: {len(stable)} stable, worst overshoot "
                 f"{worst:.3g} %, worst Ms {max((e['sensitivity_peak'] for e in mine), default=float('nan')):.3g}")


def _report(cfg, inp: Inputs, controllers: dict, robustness: list, model_rows: list, shaping) -> Report:
    """report.json (docs/contract.md §3) as its document (written with its non-finite numbers null)."""
    L, d, summary = inp.loops, inp.d, inp.summary
    return Report.model_validate({
        "controllers": controllers,
        "controller": L.controller,
        "notch": L.notch.as_dict() if L.notch is not None else None,
        "nk": L.nk,
        "plants": list(cfg.plants),
        "optimizers": L.optimizers,
        "sample_time": L.Ts,
        "samples": L.K,
        "horizon": L.horizon,
        "reference": L.r0,
        "cost": L.cost_kind,
        "filter_coefficient": L.N,
        "normalization": {"u_scale": L.u_scale, "y_scale": L.y_scale},
        "model": {"order": L.order, "a": L.a.tolist(), "b": L.b.tolist()},
        "fd": {"time_step": inp.beam.time_step, "hold": inp.hold, "sections": summary.sections,
               "damping_ratio": summary.damping_ratio, "natural_frequencies_hz": summary.natural_frequencies_hz[:5]}
        if inp.fd_ss is not None else None,
        "disturbance": {**cfg.disturbance.model_dump(mode="json"), "peak": float(np.max(np.abs(d))) if d.size else 0.0,
                        "peak_torque": float(L.u_scale * np.max(np.abs(d))) if d.size else 0.0},
        "robustness": robustness,
        "settling_band": cfg.settling_band,
        "rise_limits": list(cfg.rise_limits),
        "units": {
            "rise_time": "s", "settling_time": "s", "peak_time": "s", "overshoot_percent": "%",
            "peak": "normalised output", "steady_state_error": "fraction of the reference",
            "cost": f"{L.cost_kind} of the normalised error", "effort": L.signals.input_unit or "1",
            "residual_vibration": "m (RMS elastic tip deflection after settling)",
            "deviation": f"normalised output (peak_m, rms_m: {L.signals.output_unit or '1'})",
            "margins": "gain 1 (and dB), phase degrees, crossovers Hz",
        },
        **({"model_robustness": model_rows} if model_rows else {}),
        **_shaping_entries(L.shaper, shaping),
    })


def _sent(t: np.ndarray, y: np.ndarray, cut: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """What a figure gets of one curve: its min/max envelope (what it draws); for a diverging loop (``cut``: where the
    figure cuts it, ±cut) every sample up to where it first leaves ±2·cut, so the figure's own cut lies inside, and
    the last sample (the figure's time axis ends there)."""
    if cut is None:
        return envelope(t, y)
    out = np.flatnonzero(~(np.abs(y) <= 2 * cut))  # not finite counts as beyond
    keep = np.r_[: out[0] + 1, t.size - 1] if out.size and out[0] + 1 < t.size - 1 else slice(None)
    return t[keep], y[keep]


def _figures(plots, out, L: Loops, signals: dict, summaries: dict) -> list[str]:
    """Queue the figures of the simulated loops (``summaries``: (optimiser, plant) -> its step metrics); the names
    report.md shows, in its order."""
    ps = L.signals
    diverging = {key for key in signals if not summaries[key]["stable"]}
    cut = {key: CUT * abs(L.r0) for key in diverging}  # where the figures cut them (normalised; × y_scale in m)
    step = {key: _sent(runs["step"]["t"], runs["step"]["y"], cut.get(key)) for key, runs in signals.items()}
    stable_peaks = [summaries[key]["effort"]["peak_torque"] for key in signals if key not in diverging]
    torque_limit = 3 * max(stable_peaks) if stable_peaks else 10 * L.u_scale
    figures = ["step_responses.png"] if any(k[1] == "model" for k in step) else []  # queued at the model's on_plant
    look = Palette.of_registry()
    plots.step_responses(out.plot("step_responses_all.png"), step, L.r0,
                         "Step responses: model (solid) and FD beam (dashed)" if any(k[1] == "fd" for k in step) else
                         "Step responses on the identified model", diverging, L.y_scale, ps.output_unit, ps.output,
                         look)
    figures += ["step_responses_all.png", "disturbance.png"]  # the disturbance was queued first
    dist = {key: _sent(runs["disturbed"]["t"], runs["disturbed"]["y"], cut.get(key)) for key, runs in signals.items()}
    plots.step_responses(out.plot("disturbed.png"), dist, L.r0, "Step responses with the disturbance", diverging,
                         L.y_scale, ps.output_unit, ps.output, look)
    plots.control_signals(out.plot("control.png"), {key: _sent(runs["step"]["t"], runs["step"]["torque"],
                                                               torque_limit if key in diverging else None)
                                                    for key, runs in signals.items()},
                          f"The input {ps.input} of each loop (step)" if ps.recorded else "Hub torque of each loop (step)",
                          torque_limit, diverging, ps.input_label(), look)
    figures += ["disturbed.png", "control.png"]
    fd_keys = [k for k in signals if k[1] == "fd"]
    if fd_keys:
        m = {k: c * abs(L.y_scale) for k, c in cut.items()}
        tip = {k: _sent(signals[k]["step"]["t"], signals[k]["step"]["tip_displacement"], m.get(k)) for k in fd_keys}
        defl = {k: _sent(signals[k]["step"]["t_fine"], signals[k]["step"]["tip_deflection_fine"], m.get(k)) for k in fd_keys}
        plots.fd_responses(out.plot("fd_responses.png"), tip, defl, L.r0 * L.y_scale, "The tuned PIDs on the FD beam",
                           diverging, look)
        figures.append("fd_responses.png")
    return figures


def _write_responses(ctx: StageContext, out, signals: dict, r, d, L: Loops, most: int) -> None:
    """responses.mcap: every loop's step and disturbed run, every stride-th sample, stride = ⌈K / ``most``⌉."""
    stride = max(1, -(-L.K // most))
    shaped_r = r if L.shaper is None else L.r0 * L.shaper.step_levels(L.K)  # the loop's reference (docs/shaping.md)
    ps = L.signals  # a recording's torque field is its input channel: titled by its name, in its unit
    known = {"t": SIGNAL_FIELDS["t"], "output": (f"{ps.output} (normalised)", ""), "torque": (ps.input, ps.input_unit)
             } if ps.recorded else SIGNAL_FIELDS
    torque = f"torque {ps.input_unit or '1'} (the input {ps.input})" if ps.recorded else "torque N m"
    with open(out.artifact("responses"), "wb") as f:
        m = ctx.mcap(f, STAGE)
        for (opt, plant), runs in signals.items():
            for label, run_ in runs.items():
                ref = r if label == "unshaped" else shaped_r
                cols = {"t": run_["t"], "reference": ref, "output": run_["y"], "control": run_["u"],
                        "torque": run_["torque"], "disturbance": d if label == "disturbed" else np.zeros(L.K)}
                if plant == "fd":
                    cols["tip_displacement"] = run_["tip_displacement"]
                    cols["tip_deflection"] = run_["tip_deflection"]
                # one schema per message type: the FD messages also carry the beam's tip signals
                write_signals(m, f"/{opt}/{plant}/{label}", "Response" if plant == "model" else "FdResponse",
                              {k: v[::stride] for k, v in cols.items()}, L.Ts * stride, units=RESPONSE_UNITS,
                              doc=f"closed-loop sample: t s, reference/output normalised, control normalised, "
                                  f"{torque}, disturbance normalised"
                                  + (", tip_displacement m, tip_deflection m" if plant == "fd" else ""), known=known)
        m.finish()


def _echo(ctx: StageContext, cfg, L: Loops, controllers: dict, robustness: list, result, shaping=None) -> None:
    for opt in L.optimizers:
        for plant in cfg.plants:
            c = controllers[opt][plant]
            if c["stable"]:
                rise = f"rise {c['rise_time']:.3g} s" if c["rose"] else "does not rise"  # as report.md says them
                settling = f"settling {c['settling_time']:.3g} s" if c["settled"] else "not settled"
                detail = f"stable    {rise}, overshoot {c['overshoot_percent']:.3g} %, {settling}, {L.cost_kind} {c['cost']:.3g}"
            else:
                modes = ", ".join(f"{f:.3g}" for f in c["unstable_modes_hz"]) or MISSING
                detail = f"UNSTABLE  spectral radius {c['spectral_radius']:.8g}, growing poles at {modes} Hz"
            ctx.echo(f"evaluate: {opt.upper():3s} on {plant:5s}: {detail}")
        if result.controllers()[opt].feasible is False:
            ctx.echo(f"evaluate: {opt.upper():3s} is INFEASIBLE: tune found no candidate meeting every constraint; "
                     f"this is the least-violating one")
    _echo_shaping(ctx, controllers, shaping, L.shaper)
    for e in robustness:
        settling = f"settling {e['settling_time']:.3g} s" if e["settled"] else "not settled"
        detail = (f"stable, overshoot {e['overshoot_percent']:.3g} %, {settling}, peak torque {e['peak_torque']:.3g} N m, "
                  f"Ms {e['sensitivity_peak']:.3g}") if e["stable"] else "UNSTABLE"
        ctx.echo(f"evaluate: {e['optimizer'].upper():3s} on FD ζ={e['damping_ratio']:g}, payload {e['payload_mass']:g} kg: {detail}")
    ctx.echo_committed(STAGE, f"evaluate: -> {ctx.run.stage_dir(STAGE)}")
