"""``flexid adapt``: the beam picks up a payload while it runs; the fixed controller and the self-tuning one
on the same scenario and noise draw (docs/adaptive.md).

Reads ``simulate/summary.json``, ``identify/model.json`` and ``tune/result.json``; writes
``adapt/report.json``, ``adapt/report.md``, ``adapt/trace.mcap`` (topic ``/adapt`` per sample of the
adaptive run, ``/adapt/fixed`` of the fixed one, ``/adapt/tracked`` and ``/adapt/updates`` events) and
figures. Optional: runs only for a config with an ``adapt:`` section.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from flexid.control.adaptive import (
    Adaptation,
    ControllerDesign,
    GainSchedule,
    RunningModelPlant,
    Scenario,
    active_design_at,
    loop_metrics,
    manoeuvre_metrics,
    manoeuvre_reference,
    residual_start,
    run_scenario,
    time_to_adapt,
)
from flexid.control.robust import RobustCost, fd_plant, frequency_grid
from flexid.control.shaping import ShaperSettings, shaper_text
from flexid.control.tuning import BeamSource, TuningPlant, fd_hold, tune_controller
from flexid.documents import Model, Result, Summary, built
from flexid.errors import ConfigError, DataError, UpstreamError
from flexid.ident.arx import ArxModel
from flexid.ident.online import ArxRegressor, butterworth_highpass, butterworth_lowpass
from flexid.optim import OPTIMIZERS
from flexid.plant.beam import build_fd_model
from flexid.plant.payload import PayloadChange, schedule
from flexid.stages import StageContext
from flexid.stages.adapt_report import must_show, render_markdown
from flexid.store.catalog import STAGES
from flexid.store.encoding import json_safe
from flexid.text import moves_text

STAGE = "adapt"
#: spawn key (under the run seed) of the scenario's sensor noise and dither, apart from every other stream
NOISE_STREAM = 25


@dataclass
class Setup:
    """Everything the runs share: the beam, scales, the model's structure and the initial controller."""

    beam_source: BeamSource
    hold: int
    Ts: float
    u_scale: float
    y_scale: float
    structure: ArxRegressor
    theta0: np.ndarray
    design0: ControllerDesign
    #: whether tune's controller the runs start from meets tune.constraints (true without constraints)
    feasible0: bool
    targets: np.ndarray
    starts: np.ndarray
    scenario: Scenario


def run(ctx: StageContext) -> None:
    cfg = ctx.config.adapt
    if cfg is None:
        raise ConfigError(f"{ctx.run.config_path}: adapt: this config has no adapt section; add one "
                          f"(see configs/adaptive.yaml) to run flexid adapt")
    for up in reversed(STAGES[STAGE].upstream):  # the catalog's, the farthest first
        ctx.require_current(up)
    setup, adaptation, table = prepare(ctx)
    if adaptation.retune is not None:
        # once per process, untimed: numba loads the re-tuning's compiled loops (~3 s here) at their first call; the
        # result is dropped (each re-tune draws from its own fixed stream, so the runs below are unchanged)
        adaptation.retune(setup.theta0, setup.design0.notch_hz or setup.design0.shaper_hz, setup.design0)
    t0 = time.perf_counter()
    fixed = run_scenario(setup.scenario, setup.design0)
    t1 = time.perf_counter()
    adaptive = run_scenario(setup.scenario, setup.design0, adaptation)
    t2 = time.perf_counter()
    rest = _rest_check(ctx, setup, adaptation)
    for what, lost in (("the adaptive run", adaptive.estimator_lost_at), ("the rest check", rest.get("estimator_lost_at"))):
        if lost is not None:
            ctx.warn(f"adapt: in {what} the RLS's covariance wound up past double precision at {lost:g} s (no mode "
                     f"tracked after it); adapt.max_covariance bounds it (null: plain forgetting, unbounded at rest)")
    report = _report(ctx, setup, fixed, adaptive, rest, table, (t1 - t0, t2 - t1))
    inputs = [ctx.run.path(s, k) for s, k in (("simulate", "summary"), ("identify", "model"), ("tune", "result"))]
    with ctx.output(STAGE, inputs) as out:
        _figures(out, ctx.plots(STAGE), report, fixed, adaptive, setup)
        _trace(ctx, out, fixed, adaptive)
        out.write_document("report", built(STAGE, "report", json_safe(report)))
        out.artifact("report_md").write_text(render_markdown(report), encoding="utf-8")
    ms = report["must_show"]
    ctx.echo(f"adapt: {len(adaptive.updates)} update(s); residual after the change {ms['residual_ratio_text']}; "
             f"tracked first mode {ms['tracked_mode_text']}; time to adapt: {moves_text(report['time_to_adapt_manoeuvres'])}")


def prepare(ctx: StageContext) -> tuple[Setup, Adaptation, list[dict]]:
    """The scenario, the initial controller, the gain schedule (tuned here) and the adaptation's parameters,
    from the documents of identify, tune and simulate."""
    model, result = ctx.read_document("identify", "model"), ctx.read_document("tune", "result")
    setup = _setup(ctx, model, result, ctx.read_document("simulate", "summary"))
    _note_tune_shaper(ctx, result)
    # the schedule is tuned only where it is used (update: schedule | both); re-tuning alone needs none
    sched, table = (None, []) if ctx.config.adapt.update == "retune" else _gain_schedule(ctx, setup, model)
    return setup, _adaptation(ctx, setup, sched), table


def _note_tune_shaper(ctx: StageContext, result: Result) -> None:
    """Warn when tune had a shaper: both loops shape their reference with adapt's (docs/adaptive.md), so the fixed
    loop is tune's gains on another step than the one they were tuned on."""
    if result.shaper is None:
        return
    cfg = ctx.config.adapt
    own = f"{cfg.shaper_kind.upper()} at the tracked first mode" if cfg.shaper else "none, adapt.shaper: false"
    ctx.warn(f"adapt: the fixed and the adaptive loops shape the reference with adapt's shaper ({own}), not with "
             f"tune.shaper ({shaper_text(result.shaper.modes)}): the fixed loop is tune's gains on a step they were "
             f"not tuned on")


def _setup(ctx: StageContext, model: Model, result: Result, summary: Summary) -> Setup:
    cfg, tcfg = ctx.config.adapt, ctx.config.tune
    src = BeamSource.from_summary(summary)
    Ts = model.sample_time
    hold = fd_hold(Ts, src.time_step)
    u_scale, y_scale = model.normalization.u_scale, model.normalization.y_scale
    st = model.structure
    if st is None or None in (st.a_prime_degree, st.b_degree, st.delay):
        raise UpstreamError(f"{ctx.run.path('identify', 'model')}: structure needs a_prime_degree, b_degree and delay "
                            f"(adapt rebuilds the model's regressor from them)", ctx.run.command("identify"))
    structure = ArxRegressor(st.a_prime_degree, st.b_degree, st.delay, st.integrators)
    arx = ArxModel(np.asarray(model.a, float), np.asarray(model.b, float), Ts, structure.nk, structure.integrators)
    theta0 = np.concatenate([arx.a_prime, arx.b])
    best = result.best_optimizer
    g = result.controllers().get(best)
    if g is None or result.controller != "pid2dof" or g.b is None:
        raise ConfigError(f"{ctx.run.config_path}: adapt needs tune.controller: pid2dof with a stable tuned controller "
                          f"(tune/result.json has controller {result.controller!r}, best {best!r})")
    modes = [m for m in model.modes or [] if m.frequency_hz is not None]
    if not modes:
        raise ConfigError(f"{ctx.run.config_path}: adapt: identify/model.json lists no lightly damped mode to track; "
                          f"choose identify.orders (and identify.integrators) that resolve the beam's first mode")
    first = min(modes, key=lambda m: m.frequency_hz)
    notch = result.notch
    design0 = ControllerDesign(
        (g.kp, g.ki, g.kd, float(g.b)), result.filter_coefficient, Ts,
        None if notch is None else notch.frequency_hz,
        (0.05, 0.5) if notch is None else (notch.zeta_zero, notch.zeta_pole),
        first.frequency_hz if cfg.shaper else None, float(first.damping_ratio), cfg.shaper_kind,
        cfg.shaper_tolerance)
    if design0.notch_hz is None and design0.shaper_hz is None:
        raise ConfigError(f"{ctx.run.config_path}: adapt: with neither tune.notch nor adapt.shaper there is no "
                          f"mode-dependent element to re-design; enable one")
    if g.feasible is False:
        ctx.warn(f"adapt: tune's {best} controller, where the fixed and the adaptive loops start, does not meet "
                 f"tune.constraints ({', '.join(g.binding) or 'see tune/result.json'})")
    targets = (np.array([tcfg.reference if k % 2 == 0 else 0.0 for k in range(cfg.manoeuvres)])
               if isinstance(cfg.manoeuvres, int) else np.asarray(cfg.manoeuvres, float))
    r, starts = _manoeuvres(ctx, targets, Ts)
    K = r.size
    beam = schedule(src.props, src.sections, src.time_step, src.damping_ratio, hold,
                    [PayloadChange(cfg.payload_change.time, cfg.payload_change.mass)])
    rng = np.random.default_rng(np.random.SeedSequence(ctx.config.seed, spawn_key=(NOISE_STREAM,)))
    sigma = (cfg.sensor_noise_std if cfg.sensor_noise_std is not None
             else ctx.config.simulate.output_noise_std / np.sqrt(hold))
    noise = sigma * rng.standard_normal(K)
    dither = cfg.dither * np.sign(rng.standard_normal(K)) if cfg.dither > 0 else None
    load = np.where(np.arange(K) * Ts >= cfg.load.start, cfg.load.amplitude, 0.0)
    sc = Scenario(r, load, noise, beam, u_scale, y_scale, dither)
    return Setup(src, hold, Ts, u_scale, y_scale, structure, theta0, design0, g.feasible is not False, targets, starts, sc)


def _first_mode_hz(src: BeamSource, payload: float) -> float:
    props = dataclasses.replace(src.props, payload_mass=float(payload))
    return float(build_fd_model(props, src.sections, src.time_step, src.damping_ratio).natural_frequencies_hz[0])


def _manoeuvres(ctx: StageContext, targets: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """The reference of the moves to ``targets`` and their start samples, once the adapt settings that depend on the
    controller's sample time ``Ts`` (s) are checked against it (each a ConfigError naming its key)."""
    cfg, where = ctx.config.adapt, ctx.run.config_path
    try:
        r, starts = manoeuvre_reference(targets, cfg.manoeuvre_duration, Ts)
    except ValueError as exc:
        raise ConfigError(f"{where}: adapt.manoeuvre_duration: {exc}") from None
    rest = round(cfg.rest_duration / Ts)
    if 2 <= rest < cfg.mode_every:
        raise ConfigError(f"{where}: adapt.rest_duration: {cfg.rest_duration:g} s is {rest} samples of Ts = {Ts:g} s, "
                          f"fewer than one mode check (adapt.mode_every: {cfg.mode_every}); use at least "
                          f"{cfg.mode_every * Ts:g} s, or 0 for no rest check")
    change = round(cfg.payload_change.time / Ts)  # the sample of the change (PayloadSchedule.change_samples)
    if not 0 < change <= starts[-1]:
        # a move must start before the change (the level residual_before_change is measured on) and one at or after
        # it (time_to_adapt_manoeuvres counts those): at 0 s, or in the last move, they reported "none" for want of one
        raise ConfigError(f"{where}: adapt.payload_change.time: {cfg.payload_change.time:g} s must be after the first "
                          f"move's start (0 s) and at or before the last move's start ({starts[-1] * Ts:g} s of the "
                          f"{r.size * Ts:g} s of adapt.manoeuvres × adapt.manoeuvre_duration, at Ts = {Ts:g} s), so "
                          f"that the moves before and after the change can be compared")
    last = int(round(cfg.manoeuvre_duration / Ts)) - 1  # a move's last sample, counted from its start
    if residual_start(cfg.residual_after, Ts) > last:
        raise ConfigError(f"{where}: adapt.residual_after: {cfg.residual_after:g} s leaves no sample of "
                          f"a move for its residual vibration (its last sample is {last * Ts:g} s after its start: "
                          f"adapt.manoeuvre_duration {cfg.manoeuvre_duration:g} s at {Ts:g} s)")
    return r, starts


def _gain_schedule(ctx: StageContext, setup: Setup, model: Model) -> tuple[GainSchedule, list[dict]]:
    """Gains tuned offline on the FD beams at each ``adapt.schedule_payloads`` (tune's spec, DE), by first mode."""
    cfg, tcfg = ctx.config.adapt, ctx.config.tune
    src, d0 = setup.beam_source, setup.design0
    rows = []
    for m in cfg.schedule_payloads:
        f = _first_mode_hz(src, m)
        if m == src.props.payload_mass:
            rows.append({"payload_mass": m, "first_mode_hz": f, "gains": list(d0.gains), "source": "tune/result.json",
                         "feasible": setup.feasible0})
            continue
        sub = tcfg.model_copy(update={
            "plants": ["fd"], "optimizers": ["de"], "on_bound": "warn",
            "variants": tcfg.variants.model_copy(update={"payload_mass": [m]}),
            "notch": tcfg.notch.model_copy(update={"enabled": d0.notch_hz is not None, "mode": 1}),
            "shaper": schedule_shaper(d0, f),
        })
        plant = TuningPlant(np.asarray(model.a, float), np.asarray(model.b, float), setup.structure.nk, model.order,
                            setup.Ts, modes=[{"frequency_hz": f}])
        try:
            outcome = tune_controller(plant, sub, ctx.config.seed, normalization=model.normalization,
                                      beam=src, progress=lambda total, label: ctx.progress(total, f"gain schedule {m * 1000:g} g: {label}"))
        except (ConfigError, DataError) as exc:  # tune's words name tune's keys: say which schedule point they are about
            raise ConfigError(f"{ctx.run.config_path}: adapt.schedule_payloads: the point at {m:g} kg (tuned on its FD "
                              f"beam with tune's settings): {exc}") from None
        de = outcome.result["de"]
        source = "DE on FD beams at this payload" + ("" if sub.shaper is None else ", step through the loop's shaper")
        rows.append({"payload_mass": m, "first_mode_hz": f, "gains": [de["kp"], de["ki"], de["kd"], de["b"]],
                     "source": source, "feasible": bool(de.get("feasible", True)), "binding": de.get("binding", [])})
    rows.sort(key=lambda r: r["first_mode_hz"])
    sched = GainSchedule(np.array([r["first_mode_hz"] for r in rows]), np.array([r["gains"] for r in rows], float))
    return sched, rows


def schedule_shaper(design: ControllerDesign, frequency_hz: float):
    """``tune.shaper`` for a schedule point: the loop's shaper (kind, ζ, tolerance) at that point's first mode.

    The adaptive loop re-designs the shaper at the tracked frequency and the scheduled gains then follow the
    shaped step, so each point is tuned on that step (as tune tunes on tune.shaper's); None without a shaper.
    """
    if design.shaper_hz is None:
        return None
    return ShaperSettings(kinds=[design.shaper_kind], frequencies_hz=[float(frequency_hz)], damping=design.shaper_zeta,
                          tolerance=design.shaper_tolerance, timing="split")


def _adaptation(ctx: StageContext, setup: Setup, sched: GainSchedule | None) -> Adaptation:
    cfg = ctx.config.adapt
    limit = cfg.ms_limit or ctx.config.tune.constraints.sensitivity_peak or 2.0
    pre = None
    nyquist = 0.5 / setup.Ts
    pf = cfg.prefilter
    if pf.enabled and not (pf.cutoff_hz < nyquist and (pf.highpass_hz is None or pf.highpass_hz < pf.cutoff_hz)):
        raise ConfigError(f"{ctx.run.config_path}: adapt.prefilter: cutoff_hz {pf.cutoff_hz:g} must be below the controller's "
                          f"Nyquist frequency {nyquist:g} Hz and above highpass_hz ({pf.highpass_hz})")
    if pf.enabled:
        pre = butterworth_lowpass(pf.order, pf.cutoff_hz, setup.Ts)
        if pf.highpass_hz is not None:
            pre = np.vstack([pre, butterworth_highpass(2, pf.highpass_hz, setup.Ts)])
    return Adaptation(
        setup.structure, setup.theta0, cfg.initial_covariance * np.eye(setup.theta0.size), cfg.forgetting_factor,
        cfg.max_covariance if cfg.max_covariance is not None else np.inf, cfg.mode_every, cfg.confidence,
        cfg.shift_threshold, float(limit), sched, min_interval=int(round(cfg.min_interval / setup.Ts)),
        prefilter=pre, update=cfg.update, retune=_retuner(ctx, setup) if cfg.update != "schedule" else None,
        proposal_samples=_proposal_samples(setup.starts, cfg.mode_every) if cfg.update_at == "manoeuvre_start" else None)


def _proposal_samples(starts: np.ndarray, every: int) -> frozenset:
    """The mode checks (multiples of ``every`` samples) at or just after each manoeuvre's start sample."""
    return frozenset(int(-(-int(s) // every) * every) for s in starts)


def _retuner(ctx: StageContext, setup: Setup):
    """``retune(theta, f, design) → gains or None``: DE on the running model with tune's cost and constraints."""
    cfg, tcfg = ctx.config.adapt, ctx.config.tune
    names = ("kp", "ki", "kd", "b")
    lo = np.array([getattr(tcfg.bounds, g)[0] for g in names])
    hi = np.array([getattr(tcfg.bounds, g)[1] for g in names])
    settings = type(tcfg.de).model_validate({**tcfg.de.model_dump(), "population": cfg.retune.population,
                                             "generations": cfg.retune.generations})

    def retune(theta, f, design):
        plant = RunningModelPlant.of(theta, setup.structure, setup.Ts, setup.u_scale)
        cand = design.retuned(f, design.gains)
        ld = tcfg.load_disturbance
        K = int(round(tcfg.horizon / setup.Ts))
        shaper = cand.shaper()  # the step the loop will follow: through the shaper re-designed at f (as tune.shaper)
        seq = None if shaper is None else tcfg.reference * shaper.step_levels(K)
        cost = RobustCost([plant], cand.structure, K, tcfg.reference, tcfg.cost,
                          load_amplitude=ld.amplitude, load_weight=ld.weight, constraints=tcfg.constraints.limits(),
                          settling_band=tcfg.settling_band, reference_sequence=seq)
        rng = np.random.default_rng(np.random.SeedSequence(ctx.config.seed, spawn_key=(NOISE_STREAM, 1)))
        res = OPTIMIZERS["de"].run(cost, lo, hi, settings, rng)
        return res.x if bool(cost.evaluate(res.x[None, :]).feasible[0]) else None

    return retune


def _rest_check(ctx: StageContext, setup: Setup, adaptation: Adaptation) -> dict:
    """The adaptive loop with the arm at rest (r = 0, no load, no dither, sensor noise only) for ``rest_duration``."""
    cfg = ctx.config.adapt
    K = int(round(cfg.rest_duration / setup.Ts))
    if K < 2:
        return {"duration": cfg.rest_duration, "skipped": True}
    beam = schedule(setup.beam_source.props, setup.beam_source.sections, setup.beam_source.time_step,
        setup.beam_source.damping_ratio, setup.hold, [])
    noise = np.resize(setup.scenario.noise, K)
    sc = Scenario(np.zeros(K), np.zeros(K), noise, beam, setup.u_scale, setup.y_scale, None)
    rec = run_scenario(sc, setup.design0, adaptation)
    dtheta = np.linalg.norm(rec.theta - setup.theta0[None, :], axis=1) / np.linalg.norm(setup.theta0)
    freqs = [m["frequency_hz"] for m in rec.tracked if m["frequency_hz"] is not None]
    p_max = adaptation.max_covariance
    lam = adaptation.forgetting_factor
    p0_trace = float(np.trace(adaptation.P0))
    # P ≤ p_max/(1 − λ^t) under regularised forgetting; without forgetting (λ = 1) P only shrinks: tr P ≤ tr P(0)
    bound = p0_trace if lam == 1.0 else (float(p_max * setup.theta0.size / (1 - lam ** adaptation.mode_every))
                                         if np.isfinite(p_max) else None)
    return {
        "duration": K * setup.Ts, "max_trace_P": float(np.max(rec.trace_P)), "initial_trace_P": p0_trace,
        "trace_bound": bound,
        "max_relative_parameter_change": float(np.max(dtheta)),
        "tracked_first_mode_hz": {"min": float(min(freqs)) if freqs else None, "max": float(max(freqs)) if freqs else None},
        "updates": len(rec.updates),
        "bounded": bool(np.all(np.isfinite(rec.trace_P)) and np.isfinite(dtheta).all()),
        "estimator_lost_at": rec.estimator_lost_at,
    }


def _true_plant(setup: Setup, payload: float):
    """The FD beam at ``payload`` as the controller sees it, with its frequency response on a grid."""
    src = setup.beam_source
    plant = fd_plant(src.state_space(src.damping_ratio, payload), setup.hold, setup.u_scale, setup.y_scale,
                     damping_ratio=src.damping_ratio, payload_mass=payload)
    w = frequency_grid([plant], setup.Ts)
    return plant, w, plant.frequency_response(np.exp(1j * w * setup.Ts))


def _true_checks(setup: Setup, designs_at: list[tuple[float, ControllerDesign]]) -> list[tuple[bool, float]]:
    plants = {m: _true_plant(setup, m) for m in {m for m, _ in designs_at}}  # each payload's beam once
    out = []
    for m, d in designs_at:
        plant, w, resp = plants[m]
        out.append(loop_metrics(plant.A, plant.B, plant.C, resp, w, d))
    return out


def _per_move(setup: Setup, rec, cfg, band: float) -> list[dict]:
    moves = manoeuvre_metrics(rec, setup.starts, setup.targets, setup.y_scale, cfg.residual_after, band)
    designs = [(float(rec.payload_mass[min(s, rec.t.size - 1)]), active_design_at(rec, setup.design0, int(s)))
               for s in setup.starts]
    for mv, (m, d), (ok, ms) in zip(moves, designs, _true_checks(setup, designs)):
        mv.update(controller=d.as_dict(), payload_mass=m, stable_on_true_plant=ok, ms_true_plant=ms)
    return moves


def _report(ctx: StageContext, setup: Setup, fixed, adaptive, rest: dict, table: list[dict], walls) -> dict:
    cfg = ctx.config.adapt
    band = ctx.config.tune.settling_band
    fixed_moves = _per_move(setup, fixed, cfg, band)
    adaptive_moves = _per_move(setup, adaptive, cfg, band)
    src = setup.beam_source
    m_after = cfg.payload_change.mass
    checks = _true_checks(setup, [(float(adaptive.payload_mass[u["sample"]]), u["design"]) for u in adaptive.updates])
    updates = [{"t": u["t"], **u["design"].as_dict(), "ms_true_plant": ms, "stable_on_true_plant": ok,
                "ms_running_model": u["ms_model"], "kind": u["kind"]} for u, (ok, ms) in zip(adaptive.updates, checks)]
    change_sample = setup.scenario.beam.change_samples()[0]
    first_after = int(np.searchsorted(setup.starts, change_sample, side="left"))
    residuals = [m["residual_tip_deflection"] for m in adaptive_moves]
    before = residuals[1:first_after] or residuals[:first_after]
    level = float(np.median(before)) if before else float("nan")
    report = {
        "scenario": {"manoeuvres": len(setup.targets), "manoeuvre_duration": cfg.manoeuvre_duration,
                     "targets": setup.targets.tolist(), "payload_change": {"time": change_sample * setup.Ts,
                                                                           "mass": m_after},
                     "first_manoeuvre_after_change": first_after, "sample_time": setup.Ts,
                     "sensor_noise_std": float(np.std(setup.scenario.noise)) if setup.scenario.noise.size else 0.0,
                     "dither": cfg.dither, "load": cfg.load.model_dump(), "seed": ctx.config.seed},
        "true_first_mode_hz": {"before": _first_mode_hz(src, src.props.payload_mass), "after": _first_mode_hz(src, m_after)},
        "fixed": {"manoeuvres": fixed_moves, "controller": setup.design0.as_dict(),
                  "stable_on_true_plant": all(m["stable_on_true_plant"] for m in fixed_moves)},
        "adaptive": {"manoeuvres": adaptive_moves,
                     "stable_on_true_plant": all(m["stable_on_true_plant"] for m in adaptive_moves)
                     and all(u["stable_on_true_plant"] for u in updates),
                     "tracked_modes": [{"t": m["t"], "frequency_hz": m["frequency_hz"], "std_hz": m["std_hz"],
                                        "accepted": m["accepted"]} for m in adaptive.tracked],
                     "updates": updates, "rejected": adaptive.rejected, "rest_check": rest,
                     "forgetting_factor": cfg.forgetting_factor, "update": cfg.update},
        "gain_schedule": table,
        "residual_before_change": level,
        "time_to_adapt_manoeuvres": time_to_adapt(residuals, first_after, level),
        # each move's residual over that level, from the first move after the change (time to adapt: the first ≤ 1.2)
        "residual_over_before_change": [r / level if level > 0 else None for r in residuals[first_after:]],
        "wall_time_s": {"fixed": walls[0], "adaptive": walls[1], "ratio": walls[1] / walls[0] if walls[0] > 0 else None},
        "units": {"residual_tip_deflection": "m (RMS elastic tip deflection from adapt.residual_after s after the move's start)",
                  "overshoot_percent": "% of the move", "settling_time": "s after the move's start (2 % band)",
                  "peak_torque": "N m", "frequency_hz": "Hz", "t": "s", "kp, ki, kd, b": "normalised (tune.bounds)"},
    }
    report["must_show"] = must_show(report, ctx.config.tune.constraints)
    return report


def _figures(out, plots, report: dict, fixed, adaptive, setup: Setup) -> None:
    tracked = [(m["t"], m["frequency_hz"], m["accepted"]) for m in report["adaptive"]["tracked_modes"]
               if m["frequency_hz"] is not None]
    change_t = report["scenario"]["payload_change"]["time"]
    k0 = report["scenario"]["first_manoeuvre_after_change"]
    plots.tracked_mode(out.plot("tracked_mode.png"), tracked, report["true_first_mode_hz"], change_t,
                       [u["t"] for u in report["adaptive"]["updates"]])
    plots.residual_per_manoeuvre(out.plot("residual_per_manoeuvre.png"),
                                 [m["residual_tip_deflection"] for m in report["fixed"]["manoeuvres"]],
                                 [m["residual_tip_deflection"] for m in report["adaptive"]["manoeuvres"]], k0)
    picks = [i for i in (k0 - 2, k0, k0 + 2, len(setup.starts) - 2) if 0 <= i < len(setup.starts)]
    per = int(setup.starts[1] - setup.starts[0]) if len(setup.starts) > 1 else fixed.t.size
    curves = {name: [(i, rec.t[: per], rec.tip_deflection[setup.starts[i]: setup.starts[i] + per]) for i in picks]
              for name, rec in (("fixed", fixed), ("adaptive", adaptive))}
    plots.manoeuvres_overlaid(out.plot("manoeuvres.png"), curves, k0)


def _trace(ctx: StageContext, out, fixed, adaptive) -> None:
    from flexid.store.mcap import sample_model

    units = {"r": "normalised output", "u": "normalised control", "y": "normalised output (measured)",
             "tip_deflection": "m", "payload_mass": "kg", "torque": "N m", "tip_displacement": "m",
             "shaped_reference": "normalised output"}
    with open(out.artifact("trace"), "wb") as f:
        m = ctx.mcap(f, STAGE)
        # one message per controller sample (the scenario runs at the controller rate, ≤ 4 ms: what
        # Foxglove plots and what the issue names), not the store's blocks of samples
        for topic, rec in (("/adapt", adaptive), ("/adapt/fixed", fixed)):
            cols = {"t": rec.t, "r": rec.reference, "u": rec.u, "y": rec.y, "tip_deflection": rec.tip_deflection,
                    "payload_mass": rec.payload_mass, "shaped_reference": rec.shaped_reference,
                    "torque": rec.torque, "tip_displacement": rec.tip_displacement}
            model = sample_model("AdaptSample", list(cols), doc="closed-loop sample of the adapt scenario", units=units)
            rows = np.column_stack([np.asarray(c, dtype=float) for c in cols.values()])
            m.write_messages(topic, model, ((int(round(row[0] * 1e9)), dict(zip(cols, row.tolist()))) for row in rows))
        track = sample_model("TrackedMode", ["t", "frequency_hz", "std_hz", "accepted", "trace_P", "theta"])
        m.write_messages("/adapt/tracked", track, (
            (int(round(e["t"] * 1e9)), {**e, "trace_P": tp, "theta": th.tolist()})
            for e, tp, th in zip(adaptive.tracked, adaptive.trace_P, adaptive.theta)))
        upd = sample_model("ControllerUpdate", ["t", "kind", "kp", "ki", "kd", "b", "notch_hz", "shaper_hz", "ms_model"])
        m.write_messages("/adapt/updates", upd, (
            (int(round(u["t"] * 1e9)), {"t": u["t"], "kind": u["kind"], **u["design"].as_dict(), "ms_model": u["ms_model"]})
            for u in adaptive.updates))
        m.finish()
