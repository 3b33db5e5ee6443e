"""``flexid identify CONFIG``: ARX models by RLS on the simulated data (paper Sec. 2.2–2.3).

Reads ``simulate/signals.mcap`` (``/signals``) and ``simulate/summary.json`` (and
``simulate/validation.mcap`` with ``identify.validation: experiment``) -- or the same files of
``ingest/`` for a config with an ``ingest`` section, whose channel names ``input``/``output`` name; writes
``identify/model.json``, ``identify/fit.mcap`` and ``identify/plots/``. The numerics are
:mod:`flexid.ident.workflow`'s (structures, validation kinds: docs/identification.md §7).

* ``model.json``: the selected order (docs/contract.md §3 keys) and a ``sweep`` entry per order
  with its coefficients, poles, modal frequencies and validation metrics. ``a``/``b`` map
  the normalised input u/u_scale to the normalised output y/y_scale; MSE, AIC and FPE are
  in those normalised units. A non-finite value is written as null; ``stable`` and ``diverged``
  (the free-run simulation blew up) say why.
* ``fit.mcap``: topic ``/fit``, one message per validation sample of
  the selected order, in physical units (y in the output's unit): ``t`` (record time, s; the
  validation experiment's own time from 0 with ``validation: experiment``),
  ``y``, ``y_one_step``, ``y_simulated``, ``error`` = y − y_one_step, ``error_simulated``
  = y − y_simulated. Topic ``/parameters``: the RLS trajectory β(t) of every order at up
  to ``PARAMETER_SNAPSHOTS`` (1 000) instants (``order``, ``samples`` rows used, ``t``, ``a`` (A′ with
  built-in integrators), ``b``, normalised), logged at the sample of the last row used.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel

from flexid.decades import decade, decade_unit, in_decades
from flexid.documents import Recording, Summary, built
from flexid.errors import ConfigError, DataError
from flexid.ident import validation as sysid
from flexid.ident.arx import MODE_DAMPING_MAX, lightly_damped_modes
from flexid.ident.workflow import (
    OrderFit,
    Sweep,
    beam_mode_errors,
    mode_table,
    prepare,
    sweep,
)
from flexid.plots.lines import SPECTRUM_MODES
from flexid.stages import StageContext
from flexid.store import catalog
from flexid.store.encoding import json_safe
from flexid.store.mcap import SIGNAL_FIELDS, read_signals, sample_time_ns, write_signals
from flexid.text import MISSING, number

STAGE = "identify"
PARAMETER_SNAPSHOTS = 1000
#: the simulated beam's signals and their units (a recording's channels add theirs)
UNITS = {k: unit for k, (_, unit) in SIGNAL_FIELDS.items() if k != "t"}


class ParameterSnapshot(BaseModel):
    """RLS estimate β(t) of one ARX order after ``samples`` regressor rows (normalised units)."""

    order: int
    samples: int
    t: float
    a: list[float]
    b: list[float]


def _test(t: sysid.CorrelationTest) -> dict:
    return {"p_value": t.p_value, "passed": t.passed, "fraction_outside": t.fraction_outside, "bound": t.bound,
            "statistic": t.statistic, "max_lag": int(np.max(np.abs(t.lags)))}


#: the fields of the ARX model and of its fit that a sweep entry of model.json holds as they are
MODEL_FIELDS = ("na", "nb", "nk", "a", "b", "a_prime", "max_pole_magnitude", "max_free_pole_magnitude")
FIT_FIELDS = ("order", "condition_number", "modal_frequencies_hz", "damping_ratios", "stable", "diverged", "mse_one_step",
              "mse_simulation", "fit_percent", "fit_percent_one_step", "aic", "fpe", "mse_one_step_estimation",
              "aic_estimation", "fpe_estimation", "residual_record", "batch_ls_relative_difference",
              # σ̂²(ΦᵀΦ)⁻¹ of β = [a_prime, b] (normalised units), for tune.plants: model_samples
              "parameter_covariance", "noise_variance")


def _entry(fit: OrderFit, data, natural=()) -> dict:
    return {
        **{k: getattr(fit.model, k) for k in MODEL_FIELDS},
        **{k: getattr(fit, k) for k in FIT_FIELDS},
        "b_physical": fit.model.b * (data.y_scale / data.u_scale),
        "poles": [[float(z.real), float(z.imag)] for z in fit.poles],  # [re, im], as result.json's
        "modes": mode_table(fit.modal_frequencies_hz, fit.damping_ratios, natural),
        "whiteness": _test(fit.whiteness),
        "cross_correlation": _test(fit.cross_correlation),
    }


def model_dict(result: Sweep, cfg, natural: list[float], units: dict = UNITS) -> dict:
    """model.json contents (docs/contract.md §3 keys plus the sweep details); ``natural``: the FD beam's
    natural frequencies (Hz) of the source's summary.json (none for a recording)."""
    data, best = result.data, result.best_fit
    entry = _entry(best, data, natural)
    return {
        **{k: entry[k] for k in ("order", "na", "nb", "nk", "a", "b", "b_physical", "poles", "modal_frequencies_hz",
                                 "damping_ratios", "stable", "diverged", "mse_one_step", "mse_simulation", "fit_percent", "aic", "fpe",
                                 "modes", "condition_number", "a_prime", "parameter_covariance", "noise_variance")},
        "beam_modes": beam_mode_errors(entry["modes"], natural, 0.5 / data.sample_time),
        "structure": {"output": cfg.output, "delay": cfg.delay, "integrators": cfg.integrators,
                      "a_prime_degree": best.order, "b_degree": best.order - 1 + best.model.nk},
        "validation": {"kind": data.validation, "samples": int(data.n_validation), "fit_percent": best.fit_percent,
                       "mse_simulation": best.mse_simulation, "initial_state": best.initial_state,
                       "residual_record": best.residual_record},
        "num": best.model.num,
        "den": best.model.den,
        "sample_time": data.sample_time,
        "normalization": {"u_scale": data.u_scale, "y_scale": data.y_scale, "enabled": cfg.normalize},
        "input": cfg.input,
        "output": cfg.output,
        "units": {"input": units.get(cfg.input, ""), "output": units.get(cfg.output, ""),
                  "metrics": "normalised output units (y / y_scale)"},
        "decimate": data.decimate,
        "decimation_filter": data.decimation_filter,
        "select": result.select,
        "split": cfg.split,
        "forgetting_factor": cfg.forgetting_factor,
        "initial_covariance": cfg.initial_covariance,
        "samples": int(data.y.size),
        "estimation_samples": int(data.n_estimation),
        "validation_samples": int(data.n_validation),
        "natural_frequencies_hz": natural,
        "sweep": [_entry(f, data, natural) for f in result.fits],
        "warnings": result.warnings,
    }


def structure_label(fit: OrderFit) -> str:
    """``ARX(na, nb, nk)``, with the built-in integrators named (e.g. ``ARX(18, 16, 1), A = Δ²A'``)."""
    m = fit.model
    label = f"ARX({m.na},{m.nb},{m.nk})"
    return label + (f", A = Δ{'²' if m.integrators == 2 else ''}A'" if m.integrators else "")


#: the mode table's last line when no mode has an FD beam mode to compare with (a recording)
UNCOMPARED = ("no FD or analytic modes to compare with (the signals are a recording): these are the model's "
              "lightly damped pole pairs, none checked against a beam model")


def mode_lines(modes: list[dict]) -> str:
    """The mode table of the selected model as text: identified vs FD beam, or (a recording, no beam
    frequency for any mode) the identified modes alone and :data:`UNCOMPARED`."""
    if not modes:
        return "no lightly damped mode identified"
    if all(m["beam_frequency_hz"] is None for m in modes):
        lines = [f"{'mode':>4}  {'f (Hz)':>9}  {'ζ':>7}"]
        lines += [f"{i:>4}  {m['frequency_hz']:9.3f}  {m['damping_ratio']:7.4f}" for i, m in enumerate(modes, 1)]
        return "\n".join(lines + [UNCOMPARED])
    lines = [f"{'mode':>4}  {'f (Hz)':>9}  {'ζ':>7}  {'FD f (Hz)':>9}  {'error %':>8}  matched"]
    for i, m in enumerate(modes, 1):
        lines.append(f"{i:>4}  {m['frequency_hz']:9.3f}  {m['damping_ratio']:7.4f}  {number(m['beam_frequency_hz'], '.3f'):>9}  "
                     f"{number(m['relative_error'], '+.3f', scale=100):>8}  {'yes' if m.get('matched') else 'no (extra pole pair)'}")
    return "\n".join(lines)


def sweep_table(result: Sweep) -> str:
    """The sweep as a fixed-width text table (the paper's Table 1 plus the other criteria)."""
    head = (f"{'order':>5}  {'MSE 1-step':>11}  {'MSE sim':>11}  {'fit %':>9}  {'nAIC':>9}  {'FPE':>11}  {'stable':>6}  "
            f"modes, ζ < {MODE_DAMPING_MAX} (Hz)")
    lines = [head, "-" * len(head)]
    for i, f in enumerate(result.fits):
        modes = ", ".join(f"{x:.2f}" for x in lightly_damped_modes(f.modal_frequencies_hz, f.damping_ratios)) or MISSING
        mark = "*" if i == result.best else " "
        lines.append(
            f"{f.order:>4}{mark}  {number(f.mse_one_step, '11.4e')}  {number(f.mse_simulation, '11.4e'):>11}  "
            f"{number(f.fit_percent, '9.3f'):>9}  {number(f.aic, '9.3f'):>9}  {number(f.fpe, '11.4e'):>11}  "
            f"{'yes' if f.stable else 'no':>6}  {modes}"
        )
    where = "validation experiment" if result.data.validation == "experiment" else "validation part"
    lines.append(f"* best by {result.select} ({where}; MSE in normalised units)")
    return "\n".join(lines)


def _parameter_messages(result: Sweep, dt_ns: int):
    msgs = []
    for fit in result.fits:
        na = fit.order  # β = [a' (A' of degree order), b]
        idx = fit.t0 + fit.rls.samples - 1  # sample of the last regressor row used
        for i, rows, theta in zip(idx, fit.rls.samples, fit.rls.trajectory):
            payload = {"order": fit.order, "samples": int(rows), "t": float(result.data.t[i]),
                       "a": theta[:na].tolist(), "b": theta[na:].tolist()}
            msgs.append((int(i) * dt_ns, fit.order, payload))
    msgs.sort(key=lambda m: (m[0], m[1]))
    return [(t, p) for t, _, p in msgs]


def run(ctx: StageContext) -> None:
    cfg = ctx.config.identify
    src = catalog.source_of(ctx.config)  # simulate, or ingest for a recording
    ctx.require_current(src)
    signals_path = ctx.run.path(src, "signals")
    source = ctx.source(src, "signals")
    signals = read_signals(source, "/signals")
    for name in (cfg.input, cfg.output):
        if name not in signals:
            have = ", ".join(k for k in signals if k != "sample_time")
            raise source.fail(f"no signal '{name}' on /signals (it has: {have})")
    summary = ctx.read_document(src, "summary")  # a Summary, or a recording's (its channels' units)
    units = {**UNITS, **summary.units} if src != "simulate" else UNITS
    inputs = [signals_path, ctx.run.path(src, "summary")]
    validation = None
    if cfg.validation == "experiment":
        vsrc = ctx.source(src, "validation")
        if not vsrc.path.is_file():
            raise vsrc.fail(f"missing: identify.validation is 'experiment' but {src} did not write the validation "
                            f"experiment (set {src}.validation)")
        vsig = read_signals(vsrc, "/signals")
        validation = (vsig[cfg.input], vsig[cfg.output])
        inputs.append(ctx.run.path(src, "validation"))
    try:
        data = prepare(
            signals[cfg.input], signals[cfg.output], signals["sample_time"],
            decimate=cfg.decimate, normalize=cfg.normalize, split=cfg.split, max_order=max(cfg.orders) + cfg.integrators,
            input_name=cfg.input, output_name=cfg.output, validation=validation,
            decimation_filter=cfg.decimation_filter, n_parameters=2 * max(cfg.orders),
        )
        sample_time_ns(data.sample_time)
    except DataError as exc:
        raise DataError(f"{signals_path}: {exc}") from None
    except ValueError as exc:  # a decimated sample time that is not whole nanoseconds
        raise ConfigError(f"identify.decimate = {cfg.decimate}: {exc}") from None

    with ctx.progress(len(cfg.orders), "identify: RLS sweep") as bar:
        result = sweep(
            data, cfg.orders, delay=cfg.delay, integrators=cfg.integrators, forgetting_factor=cfg.forgetting_factor,
            initial_covariance=cfg.initial_covariance, initial_state=cfg.initial_state, select=cfg.select,
            snapshots=PARAMETER_SNAPSHOTS, on_order=lambda _fit: bar.update(),
        )
    for w in result.warnings:
        ctx.warn(w)

    natural = summary.natural_frequencies_hz
    with ctx.output(STAGE, inputs) as out:
        _write(ctx, out, result, cfg, summary, natural, units)
    best = result.best_fit
    ctx.echo(sweep_table(result))
    ctx.echo(mode_lines(mode_table(best.modal_frequencies_hz, best.damping_ratios, natural)))
    modes = ", ".join(f"{x:.2f}" for x in lightly_damped_modes(best.modal_frequencies_hz, best.damping_ratios))
    modes = f"lightly damped modes at {modes} Hz" if modes else "no lightly damped modes"
    ctx.echo_committed(STAGE, f"identify: {structure_label(best)}, validation fit {number(best.fit_percent, '.2f')} % "
                              f"({result.data.validation}) at Ts = {result.data.sample_time:g} s, {modes} "
                              f"-> {ctx.run.stage_dir(STAGE)}")


def _write(ctx: StageContext, out, result: Sweep, cfg, summary: Summary | Recording, natural: list,
           units: dict) -> None:
    """The figures (queued first: drawn while this process encodes), fit.mcap and model.json."""
    data, best = result.data, result.best_fit
    ys = data.y_scale
    t_val = data.t_validation
    y_val = data.validation_signals[1] * ys
    y1, ysim = best.y_one_step * ys, best.y_simulated * ys
    unit = units.get(cfg.output, "")
    _plots(ctx.plots("identify"), out, result, t_val, y_val, y1, ysim, unit, natural, cfg, summary, units)
    with open(out.artifact("fit"), "wb") as f:
        m = ctx.mcap(f, STAGE)
        columns = {"t": t_val, "y": y_val, "y_one_step": y1, "y_simulated": ysim,
                   "error": y_val - y1, "error_simulated": y_val - ysim}
        write_signals(m, "/fit", "Fit", columns, data.sample_time,
                      first_index=data.n_estimation if data.validation == "split" else 0,
                      doc=f"validation sample ({data.validation}) of {structure_label(best)}: t s; y, predictions "
                          f"and errors in {unit or 'output units'}",
                      units={k: unit for k in columns if k != "t"} if unit else None)
        m.write_messages("/parameters", ParameterSnapshot, _parameter_messages(result, sample_time_ns(data.sample_time)),
                         units={"order": "1 (ARX order)", "samples": "1 (regressor rows)", "t": "s", "a": "1 (normalised)",
                                "b": "1 (normalised)"})
        m.finish()
    out.write_document("model", built(STAGE, "model", json_safe(model_dict(result, cfg, natural, units))))


def _plots(plots, out, result: Sweep, t_val, y_val, y1, ysim, unit, natural, cfg, summary, units) -> None:
    data, best = result.data, result.best_fit
    ts = data.sample_time
    nyq = 0.5 / ts
    fmax = min(nyq, 1.5 * natural[min(SPECTRUM_MODES, len(natural)) - 1]) if natural else nyq
    plots.output_fit(out.plot("output_fit.png"), t_val, y_val, y1, ysim, best.order, unit)
    plots.absolute_error(out.plot("absolute_error.png"), t_val, y_val - y1, y_val - ysim, unit)
    e = decade(y_val)  # a tiny output (squares below double precision's range): its PSD in (10^e unit)²/Hz
    f, p_act = sysid.spectrum(in_decades(y_val, e), ts)
    p_sim = sysid.spectrum(in_decades(ysim, e), ts)[1] if np.all(np.isfinite(ysim)) else None
    plots.output_spectrum(out.plot("output_spectrum.png"), f, p_act, p_sim, natural, fmax, decade_unit(unit, e))
    # frequency response in physical units over the whole record (of a tiny channel: from the normalised record)
    u, y = data.u * data.u_scale, data.y * data.y_scale
    if decade(u) or decade(y):
        fe, h, coh = sysid.empirical_frf(data.u, data.y, ts)
        h = h * (data.y_scale / data.u_scale)
    else:
        fe, h, coh = sysid.empirical_frf(u, y, ts)
    f_model = np.geomspace(fe[1], fmax, 2000)  # dense, so the model's resonances are drawn in full
    h_model = best.model.scaled(data.u_scale, data.y_scale).frequency_response(f_model)
    in_unit = units.get(cfg.input, "")
    plots.frequency_response(out.plot("frequency_response.png"), fe, h, coh, f_model, h_model, natural, fmax,
                             f"{unit}/{in_unit}" if unit and in_unit else "")
    plots.pole_map(out.plot("poles.png"), [f.order for f in result.fits], [f.poles for f in result.fits], result.best)
    plots.mse_vs_order(out.plot("mse_vs_order.png"), [f.order for f in result.fits],
                       [f.mse_one_step for f in result.fits], [f.mse_simulation for f in result.fits],
                       result.best, result.select)
    plots.residual_tests_on(out.plot("residuals.png"), best.whiteness, best.cross_correlation,
                            f"Residual tests, ARX({best.order},{best.order}), validation data")
    label = structure_label(best)
    where = "validation experiment, from rest" if data.validation == "experiment" else (
        f"validation part, {best.initial_state} start")
    plots.free_run_validation(out.plot("validation_free_run.png"), t_val, y_val, ysim,
                              f"{label}, free run on the {where}: fit {number(best.fit_percent, '.2f')} %", unit)
    plots.residual_tests_on(out.plot("residual_tests.png"), best.whiteness, best.cross_correlation,
                            f"Residual tests, {label}, {best.residual_record} record")
    plots.pole_map_modes(out.plot("poles_modes.png"), best.poles, best.model.integrators, natural, ts,
                         summary.damping_ratio, f"{label}: poles and FD beam modes")
    # the RLS trajectory is in fit.mcap /parameters (plot it in Foxglove); no PNG, to keep the stage fast
