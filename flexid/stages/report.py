"""``report.md`` of the evaluate stage: the run's numbers beside the paper's, with reasons.

Pure text generation from the already computed documents (:mod:`flexid.documents`: ``report.json``
as written, the identify stage's ``model.json``, the tune stage's ``result.json``) and the simulate
stage's ``summary.json``; no numerics beyond formatting and simple ratios.

Paper values (Gol Zardian, Mat Darus & Miveh): Table 1 (one-step MSE per ARX order), eq. 16
(the order-2 model), and the step-response figures quoted in Sec. 4 (GA: rise 2.5 s with
13.6 % overshoot and 3.5 s with 1 %; PSO: 2.5 s with 12 %).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from flexid.control.constraints import is_lower_limit
from flexid.documents import Model, PlantSignals, Recording, Report, Result, Summary
from flexid.ident.arx import MODE_DAMPING_MAX, lightly_damped_modes
from flexid.optim.base import at_bound
from flexid.store import catalog
from flexid.store.encoding import from_json_float as _f  # null (not finite) -> nan
from flexid.text import mm, number, table_number

#: Table 1 of the paper: one-step-ahead MSE on the validation half, per model order
PAPER_TABLE1 = {2: 2.8546e-8, 4: 3.8546e-8, 6: 4.0289e-7, 8: 6.1127e-7}
#: eq. 16: G(z) = (b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)
PAPER_EQ16 = {"a1": -0.5, "a2": -0.5, "b1": -2.0733e-6, "b2": -2.091e-6}
#: Sec. 4: the two GA responses of Fig. 13 and the PSO response of Fig. 15
PAPER_STEPS = {
    "ga": [{"rise_time": 2.5, "overshoot_percent": 13.6}, {"rise_time": 3.5, "overshoot_percent": 1.0}],
    "pso": [{"rise_time": 2.5, "overshoot_percent": 12.0}],
}
#: Sec. 4.1: best GA cost
PAPER_GA_COST = 0.015


#: a number for a table (one spelling of missing, nan and ±inf: flexid.text)
fmt = table_number


def metric_cell(entry, key: str) -> str:
    """A metric of a loop (a :class:`flexid.documents.StepMetrics` or a robustness row) for a table; an
    unstable loop's growing response has no meaningful value. A non-finite metric is null in
    report.json; its status key says why.
    """
    if getattr(entry, "stable", True) is False:  # the unshaped rows of a variant have no stable key
        return "diverges"
    if key == "settling_time" and entry.settled is False:
        return "not settled"
    if key == "rise_time" and getattr(entry, "rose", None) is False:
        return "does not rise"
    return fmt(getattr(entry, key))


def _rise(m, word: str = "rise ") -> str:
    """``rise 0.8434 s`` (``word`` first) of a stable loop for a sentence; ``does not rise`` for one that does not
    (``rose`` false: its rise time is inf in evaluate's Report, null in report.json), as :func:`metric_cell` says."""
    cell = metric_cell(m, "rise_time")
    return cell if m.rose is False else f"{word}{cell} s"


def _loops(report: Report, controller) -> list[tuple[str, Any]]:
    """``(plant, Loop)`` of ``controller`` (a :class:`flexid.documents.ControllerReport`) on each plant of
    ``report.plants`` it was evaluated on (its entry is None on the others)."""
    return [(plant, getattr(controller, plant)) for plant in report.plants if getattr(controller, plant) is not None]


def _table(header: list[str], rows: Iterable[Iterable[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows])


def _summary(report: Report, model: Model) -> list[str]:
    out = ["## Summary", "", f"- Identified ARX order {model.order} at Ts = {fmt(model.sample_time)} s."]
    for opt, c in report.controllers.items():
        parts = [f"{plant}: stable, {_rise(m)}, overshoot {fmt(m.overshoot_percent)} %" if m.stable
                 else f"{plant}: **unstable**" for plant, m in _loops(report, c)]
        g = c.gains
        out.append(f"- {opt.upper()} (Kp {fmt(g['kp'])}, Ki {fmt(g['ki'])}, Kd {fmt(g['kd'])}): " + "; ".join(parts) + ".")
    return out + [""]


def _identification(model: Model, summary: Summary | Recording) -> list[str]:
    out = ["## Identification: Table 1 and eq. 16", ""]
    sweep = {e.order: e for e in model.sweep}
    rows = []
    for order in sorted(set(sweep) | set(PAPER_TABLE1)):
        e = sweep.get(order)
        rows.append([order, fmt(PAPER_TABLE1.get(order))] + (["–"] * 5 if e is None else [
            fmt(e.mse_one_step), fmt(e.mse_simulation), fmt(e.fit_percent), fmt(e.aic),
            "–" if e.stable is None else ("yes" if e.stable else "no")]))
    out += [_table(["order", "paper MSE (Table 1)", "run one-step MSE", "run simulation MSE", "fit %", "AIC", "stable"], rows), "",
            (f"The run identified at Ts = {fmt(model.sample_time)} s (decimation {model.decimate}) and selected order "
             f"**{model.order}**; the paper selected order 2 by the one-step MSE of 2.8546e-8.")]
    common = [o for o in PAPER_TABLE1 if o in sweep and math.isfinite(_f(sweep[o].mse_one_step))]
    if common:
        ratios = [(_f(sweep[o].mse_one_step) / PAPER_TABLE1[o]) for o in common]
        span = (f"MSE is {fmt(ratios[0], 2)}×" if len(ratios) == 1 else
                f"MSEs are {fmt(min(ratios), 2)}× to {fmt(max(ratios), 2)}×")
        why = ("which on a recording may be over-fitting its noise as well as ill-conditioned (or not converged) "
               "higher-order estimates" if isinstance(summary, Recording) else "which on noise-free simulated data "
               "points to ill-conditioned (or not converged) higher-order estimates rather than to over-fitting noise")
        out.append(
            f"Against Table 1 the run's one-step {span} the paper's. "
            "The paper gives neither the beam's parameters, the torque amplitude nor the noise, so its numbers cannot be "
            "matched exactly; more importantly a one-step MSE on finely sampled, normalised data is tiny for almost any "
            "model (consecutive samples barely differ), so it hardly separates the orders — the free-run simulation MSE "
            "and the fit % show the real differences. The paper's MSE *rising* with the order (2.85e-8 at order 2 to "
            "6.11e-7 at order 8) could not happen on the estimation data for nested least-squares fits; on the "
            f"validation half it means the higher orders generalise worse, {why}."
        )
    out += _eq16(sweep.get(2))
    freqs = summary.natural_frequencies_hz[:3]
    mf = lightly_damped_modes(model.modal_frequencies_hz, model.damping_ratios)
    if freqs:
        out.append("")
        out.append(
            f"The FD beam's first flexible modes are {', '.join(fmt(f) for f in freqs)} Hz; the selected model's "
            f"lightly damped poles (ζ < {MODE_DAMPING_MAX}) map to {', '.join(fmt(f) for f in mf) if mf else 'no'} Hz "
            f"(model.json lists every oscillatory pole, with its damping)."
        )
    out += ["", *_structure_and_modes(model)]
    return out


def _eq16(o2) -> list[str]:
    """The run's order-2 model (a sweep entry of model.json) against the paper's eq. 16 (coefficients and poles)."""
    if not (o2 and len(o2.a) >= 2 and len(o2.b) >= 2):
        return []
    a1, a2 = (_f(x) for x in o2.a[:2])
    b1, b2 = (_f(x) for x in o2.b[:2])
    poles = np.roots([1.0, a1, a2])
    pr = ", ".join(fmt(p.real, 6) if abs(p.imag) < 1e-12 else f"{p.real:.6f}{p.imag:+.6f}j" for p in poles)
    return [
        "",
        _table(["coefficient", "paper (eq. 16)", "run (order 2)"],
               [[k, fmt(PAPER_EQ16[k]), fmt(v)] for k, v in (("a1", a1), ("a2", a2), ("b1", b1), ("b2", b2))]),
        "",
        f"Eq. 16 has a1 = a2 = −0.5, i.e. poles at z = 1 and z = −0.5: a pole at −0.5 is an oscillation at the "
        f"Nyquist frequency ({fmt(0.5 / 2e-5)} Hz at 20 µs), which no mode of the beam has. The run's order-2 "
        f"poles are {pr}: "
        + ("both near z = 1, the double integrator of the rigid-body rotation (torque → tip position), which is "
           "what an order-2 ARX fit of this plant must find. " if np.all(np.abs(poles - 1) < 0.1) else
           "see the pole list in model.json. ")
        + "The b coefficients scale with the normalisation (u_scale, y_scale of model.json) and the sample time "
        "(a double integrator's b ∝ Ts²), so their size is not comparable with the paper's unless the data are.",
    ]


def _structure_and_modes(model: Model) -> list[str]:
    """The 0.2 structure, the validation it was judged on, and the mode table (identified vs FD beam)."""
    st, val = model.structure, model.validation
    if not st or not val:
        return []
    d = st.integrators
    where = ("the separate validation experiment, free run from rest" if val.kind == "experiment" else
             f"the rest of the record, free run from the {val.initial_state or 'measured'} state")
    return [
        "### Structure, validation and modes", "",
        f"Output `{st.output}`, delay nk = {st.delay}, "
        + (f"A = (1 − q⁻¹)^{d}·A′ ({d} built-in integrator{'s' if d > 1 else ''} at z = 1), " if d else "plain ARX, ")
        + f"na = {model.na}, nb = {model.nb}. Validated on {where} ({val.samples} samples): "
        f"fit **{fmt(val.fit_percent)} %**, simulation MSE {fmt(val.mse_simulation)}"
        + (f"; cond(Φ) = {fmt(model.condition_number, 3)}." if model.condition_number is not None else "."),
        *_mode_table(model.modes or []), "",
    ]


def _mode_table(modes: list) -> list[str]:
    """The identified lightly damped modes against the FD beam's; a recording's (no beam frequency for any
    mode: nothing was compared) alone, saying so."""
    if not modes:
        return []
    if all(m.beam_frequency_hz is None for m in modes):
        rows = [[i, fmt(m.frequency_hz), fmt(m.damping_ratio, 3)] for i, m in enumerate(modes, 1)]
        return ["", _table(["mode", "identified f (Hz)", "ζ"], rows), "",
                f"The signals are a recording: there are no FD or analytic beam modes to compare these with. They are "
                f"the model's lightly damped pole pairs (ζ < {MODE_DAMPING_MAX}): the rig's modes where the model fits "
                f"them, and possibly pairs the fit uses for unmodelled dynamics, the decimation filter or the noise."]
    rows = [[i, fmt(m.frequency_hz), fmt(m.damping_ratio, 3), fmt(m.beam_frequency_hz),
             number(m.relative_error, "+.3f", scale=100),
             "yes" if m.matched else "no (extra pole pair)"]
            for i, m in enumerate(modes, 1)]
    return ["", _table(["mode", "identified f (Hz)", "ζ", "nearest FD f (Hz)", "error (%)", "matched"], rows), "",
            "A matched mode is the identified one nearest to its FD mode; the others are pole pairs the fit "
            "uses for the truncated higher modes, the decimation filter and the noise (ζ of a few %)."]


def _controllers(report: Report, result: Result) -> list[str]:
    """The controllers section: the metrics table, feasibility, the paper's responses, the tuned costs."""
    return ["## Controllers: Figs. 13 and 15", "", *_metrics_table(report), *_feasibility(result),
            *_against_the_paper(report.controllers, result), *_tuned_costs(report.controllers, result), ""]


def _metrics_table(report: Report) -> list[str]:
    rows = []
    for opt, c in report.controllers.items():
        g = c.gains
        for plant, m in _loops(report, c):
            mg = m.margins
            gains = f"{fmt(g['kp'])} / {fmt(g['ki'])} / {fmt(g['kd'])}" + (f" / b {fmt(g['b'])}" if "b" in g else "")
            rows.append([opt.upper(), gains, plant,
                         "yes" if m.stable else "**no**", metric_cell(m, "rise_time"), metric_cell(m, "overshoot_percent"),
                         metric_cell(m, "settling_time"), metric_cell(m, "steady_state_error"), metric_cell(m, "cost"),
                         fmt(mg.gain_margin_db if mg else None), fmt(mg.phase_margin_deg if mg else None)])
    return [_table(["optimiser", "Kp / Ki / Kd (/ b)", "plant", "stable", "rise (s)", "overshoot (%)", "settling (s)",
                    "ss error", report.cost or "cost", "GM (dB)", "PM (°)"], rows), ""]


def _against_the_paper(ctl: dict, result: Result) -> list[str]:
    """Each optimiser's step on the model against the paper's Figs. 13 and 15, and whether the search box binds."""
    out = [
        "Margins follow python-control's convention: of all crossovers, the gain margin nearest to 1 (0 dB) and the "
        "phase margin smallest in magnitude. Around a double integrator with an integrating PID the loop is "
        "conditionally stable, so a negative gain margin in dB (instability if the gain *drops* that much) is normal; "
        "lightly damped resonances make |L| cross 1 several times, and a negative phase margin at such a crossing "
        "does not by itself mean instability — the closed-loop poles (the stable column) decide.",
        "",
        _table(["paper", "rise (s)", "overshoot (%)"],
               [["GA (Fig. 13, violet)", 2.5, 13.6], ["GA (Fig. 13, green)", 3.5, 1.0], ["PSO (Fig. 15)", 2.5, 12.0]]),
        "",
    ]
    bounds, tuned = result.bounds, result.controllers()
    for opt in ctl:
        m = ctl[opt].model
        ref = PAPER_STEPS.get(opt, [])
        if not m or not ref:
            continue
        p = ref[0]
        rt, os_ = _f(m.rise_time), _f(m.overshoot_percent)
        g = ctl[opt].gains
        # the gains result.json lists (tune's at_bounds), each on the side the one rule (optim.base.at_bound) gives
        side = {k: at_bound(g[k], *bounds[k]) for k in (tuned[opt].at_bounds if opt in tuned else ()) if k in bounds}
        at_upper = [k for k, where in side.items() if where == "upper"]
        at_lower = [k for k, where in side.items() if where == "lower"]
        step = f"{_rise(m)} and overshoot {fmt(os_)} %" if m.stable else "diverges"
        s = (f"- **{opt.upper()}** on the model: {step} against the paper's "
             f"{p['rise_time']} s and {p['overshoot_percent']} %")
        s += (f" ({fmt(p['rise_time'] / rt, 2)}× {'faster' if rt < p['rise_time'] else 'slower'} than the paper). "
              if math.isfinite(rt) and rt > 0 else ". ")
        if at_upper or at_lower:
            names = ", ".join(k.capitalize() for k in at_upper + at_lower)
            s += (f"{names} sit{'s' if len(at_upper + at_lower) == 1 else ''} on the search box "
                  f"({', '.join(f'{k} ≤ {fmt(bounds[k][1])}' for k in at_upper)}"
                  + (", " if at_upper and at_lower else "")
                  + f"{', '.join(f'{k} ≥ {fmt(bounds[k][0])}' for k in at_lower)}): the cost "
                  + ("(the MSE of eq. 25) " if result.cost == "mse" else f"({result.cost}) ")
                  + "keeps falling as the loop gets faster, so the box, not the cost, sets the response. ")
        s += ("The paper states neither its box nor the derivative filter N nor the plant gain in normalised units "
              "(u_scale/y_scale, set by the unstated torque amplitude and beam), which fix the speed of the optimum; "
              "its slower rise points to a tighter box or a smaller normalised gain.")
        out.append(s)
    if "ga" in ctl:
        out.append("- The paper shows two GA responses (13.6 % and 1 % overshoot, Fig. 13) as a trade-off to choose "
                   "from; with one cost, one seed and elitism the GA returns one optimum, reported above.")
    return out


def _tuned_costs(ctl: dict, result: Result) -> list[str]:
    """How the optimisers' tuned costs compare (with each other and the paper), and what the cost measures."""
    out = []
    tuned = {o: _f(ctl[o].tuned_cost) for o in ctl}
    tuned_controllers = result.controllers()
    if len(tuned) > 1:
        vals = list(tuned.values())
        same = all(math.isfinite(v) for v in vals) and max(vals) - min(vals) <= 1e-3 * max(abs(min(vals)), 1e-300)
        listed = ", ".join(f"{fmt(v if math.isfinite(v) else None)} ({o.upper()})" for o, v in tuned.items())
        unstable = [o for o in ctl if o in tuned_controllers and tuned_controllers[o].stable is False]
        infeasible = [o for o in ctl if o in tuned_controllers and tuned_controllers[o].feasible is False and o not in unstable]
        ended = ", ".join(o.upper() for o in infeasible) + " ended infeasible (its value ranks the least violation, not the cost)"
        if unstable:
            out.append(
                f"- The tuned costs are {listed}. "
                + "; ".join(f"{o.upper()} ends UNSTABLE on "
                            + (", ".join(tuned_controllers[o].unstable_on) or "the model") for o in unstable)
                + ": no candidate of that search stabilised every tuning plant, so its controller is the least "
                "unstable one found, not a tuned one, and its cost is not comparable"
                + ("; " + ended if infeasible else "") + "."
            )
        else:
            out.append(
                f"- The tuned costs are {listed}"
                + (" — the same optimum, as expected for a smooth problem with enough evaluations; the paper's different "
                   "GA and PSO responses (Figs. 13 vs 15) therefore come from where its searches stopped or from settings "
                   "it does not report, not from the plant or the cost."
                   if same else
                   "; they differ where each search stopped after its fixed budget of evaluations"
                   + (" and because " + ended if infeasible else "") + ".")
            )
    cost_name = result.cost
    what = {"mse": "the mean squared step error over the horizon (eq. 25), so it is dominated by the rise (the error "
                   "is ~1 until the output moves) and scales with how fast the loop can be",
            "ise": "the integral of the squared step error", "iae": "the integral of the absolute step error",
            "itae": "the time-weighted integral of the absolute step error"}.get(cost_name, f"the {cost_name} cost")
    load = result.load_disturbance or {}
    if _f(load.get("weight", 0.0)) > 0:
        what += f", plus {fmt(load['weight'])} × the IAE of the output after a load step at the plant input"
    if ctl and cost_name == "mse" and not result.constraint_limits:
        out.append(f"- The tuned costs compare with the paper's best GA cost of {PAPER_GA_COST}; the cost is {what}.")
    elif ctl:
        out.append(f"- The tuning cost is {what}" + ("; with constraints, the optimisers rank candidates by the rule in "
                   "docs/tuning.md (feasible first, then cost; infeasible by total violation)"
                   if result.constraint_limits else "") + ".")
    return out


def _feasibility(result: Result) -> list[str]:
    """What the constrained tuning achieved: feasible or, plainly, not (with the binding constraints)."""
    limits = result.constraint_limits
    if not limits:
        return []
    out = []
    nd = result.notch
    if nd:
        out += [f"The controller has a notch on the measurement at {fmt(nd.frequency_hz)} Hz (the first identified "
                f"mode; zeros damped {fmt(nd.zeta_zero)}, poles {fmt(nd.zeta_pole)}).", ""]
    out += ["Constraints on every tuning plant: " + ", ".join(f"{k} {'≥' if is_lower_limit(k) else '≤'} {fmt(v)}"
                                                          for k, v in limits.items()) + ".", ""]
    for opt, e in result.controllers().items():
        if e.feasible is None:
            continue
        if e.stable is False:
            out.append(f"- **{opt.upper()}: UNSTABLE** on {', '.join(e.unstable_on) or 'a tuning plant'}. No "
                       "candidate of this search stabilised every tuning plant; the controller reported is the least "
                       "unstable one (smallest total excess of the closed-loop spectral radius over 1), not a tuned one.")
        elif e.feasible:
            out.append(f"- **{opt.upper()}**: feasible (every constraint holds on every tuning plant); worst-plant cost {fmt(e.cost)}.")
        else:
            out.append(f"- **{opt.upper()}: NOT FEASIBLE.** No candidate met every constraint; the controller reported is the "
                       f"least-violating one (total relative violation {fmt(e.violation)}; binding: "
                       f"{', '.join(e.binding) or '–'}).")
    return out + [""]


def _robustness(report: Report) -> list[str]:
    rows = report.robustness
    if not rows:
        return []
    return ["## Robustness: the controllers on FD beam variants", "",
            _table(["optimiser", "ζ", "payload (kg)", "stable", "overshoot (%)", "settling (s)", "peak torque (N m)",
                    "peak tip deflection (m)", "Ms"],
                   [[e.optimizer.upper(), fmt(e.damping_ratio), fmt(e.payload_mass),
                     "yes" if e.stable else "**no**", metric_cell(e, "overshoot_percent"),
                     metric_cell(e, "settling_time"), metric_cell(e, "peak_torque"), metric_cell(e, "peak_tip_deflection"),
                     fmt(e.sensitivity_peak)] for e in rows]), "",
            ("Settling is MATLAB's: the 2 % band around the loop's steady-state value (the reference, with integral "
             "action), never around the last sample; Ms = max |1/(1 + C_fb G)| on the unit circle."), ""]


def _model_robustness(report: Report, signals: PlantSignals) -> list[str]:
    """The controllers on tune's uncertainty models (``model_robustness``: parameter samples, perturbed modes)."""
    rows = report.model_robustness
    if not rows:
        return []
    return ["## Robustness: the controllers on the model's uncertainty", "",
            ("Every controller on each of tune's uncertainty models (`tune.plants`: `model_samples` drawn from the "
             "parameter covariance σ̂²(ΦᵀΦ)⁻¹, `model_modes` with every identified mode moved), the same models it "
             "was tuned on:"), "",
            _table(["optimiser", "model", "stable", "overshoot (%)", "settling (s)", signals.peak_header(), "Ms"],
                   [[e.optimizer.upper(), e.plant, "yes" if e.stable else "**no**",
                     metric_cell(e, "overshoot_percent"), metric_cell(e, "settling_time"),
                     fmt(e.peak_torque) if e.stable else "diverges", fmt(e.sensitivity_peak)] for e in rows]), ""]


def _band_cell(band) -> str:
    lo, hi = (_f(b) for b in band)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "–"
    return f"{lo:.3f}–{hi:.3f} (−{100 * (1 - lo):.1f} / +{100 * (hi - 1):.1f} %)"


def _shaping(report: Report) -> list[str]:
    """Input shaping (docs/shaping.md): the shaper, the open-loop residuals, the shaped vs unshaped loops."""
    sh = report.shaper
    if not sh:
        return []
    kinds = " × ".join(f"{m.kind.upper()} at {m.frequency_hz:.4g} Hz (ζ {m.damping_ratio:.3g})" for m in sh.modes)
    out = ["## Input shaping", "",
           (f"Shaper: {kinds}; {len(sh.samples)} impulses on the {sh.time_step * 1e3:g} ms grid over "
            f"{sh.duration:.4g} s (the delay it adds). Residual vibration (S1) of the grid impulses at the design "
            f"modes: {', '.join(f'{100 * v:.2g} %' for v in sh.grid_residuals)} (0 for exact times).")]
    if sh.bands:
        out.append("Largest residual vibration (S1) on each mode's band of true/design frequency: "
                   + ", ".join(f"{100 * v:.3g} % on {lo:g}–{hi:g}" for (lo, hi), v in zip(sh.bands, sh.band_residuals))
                   + ".")
    out.append("")
    ol = report.open_loop
    if ol:
        out += [("Open loop (no controller): the manoeuvre's largest tip deflection after the shaped manoeuvre ends, "
                 "unshaped and shaped, on the same window:"), "",
                _table(["FD beam", "first mode (Hz)", "true/design", "unshaped (mm)", "shaped (mm)", "shaped/unshaped"],
                       [[name, fmt(e.first_mode_hz), f"{e.frequency_ratio:.3f}",
                         mm(e.unshaped.residual_tip_deflection), mm(e.shaped.residual_tip_deflection),
                         f"{100 * _f(e.ratio):.3g} %"] for name, e in ol.items()]), ""]
    rob = report.shaper_robustness
    if rob:
        rows = [["configured (worst design mode)", _band_cell(rob.band), f"{sh.duration:.4g}"]]
        rows += [[f"{k.upper()} alone", _band_cell(v.band), f"{v.duration:.4g}"] for k, v in rob.kinds.items()]
        out += [f"Band of true/design frequency within which the residual stays ≤ {100 * rob.level:g} % (S1):", "",
                _table(["shaper", "band", "duration (s)"], rows), ""]
    # (optimiser, FD beam, loop): the nominal beam's loops, then the variants'
    shaped = [(opt, "fd", per.fd) for opt, per in report.controllers.items() if per.fd is not None]
    shaped += [(e.optimizer, f"ζ {fmt(e.damping_ratio)}, {fmt(e.payload_mass)} kg", e) for e in report.robustness]
    rows = [[opt.upper(), beam, mm(e.unshaped.residual_tip_deflection), mm(e.residual_tip_deflection),
             metric_cell(e.unshaped, "overshoot_percent"), metric_cell(e, "overshoot_percent"),
             metric_cell(e.unshaped, "settling_time"), metric_cell(e, "settling_time")]
            for opt, beam, e in shaped if e.unshaped is not None]
    if rows:
        out += [("Closed loop, the tuned gains without and with the shaper on the reference (residual: the largest tip "
                 "deflection after both loops have settled):"), "",
                _table(["optimiser", "FD beam", "residual unshaped (mm)", "residual shaped (mm)", "overshoot unshaped (%)",
                        "overshoot shaped (%)", "settling unshaped (s)", "settling shaped (s)"], rows), ""]
    return out


def _disturbance(report: Report, signals: PlantSignals) -> list[str]:
    d = report.disturbance
    unit = f" {signals.input_unit}" if signals.input_unit else ""
    rows = []
    for opt, c in report.controllers.items():
        for plant, m in _loops(report, c):
            dm = m.disturbed
            if not m.stable:
                rows.append([opt.upper(), plant] + ["diverges"] * 6)
                continue
            # the step metrics as the controllers' table spells them (a repeating disturbance never settles)
            rows.append([opt.upper(), plant, fmt(dm.deviation.peak), fmt(dm.deviation.rms),
                         metric_cell(dm, "overshoot_percent"), metric_cell(dm, "settling_time"), metric_cell(dm, "cost"),
                         fmt(dm.effort.peak_torque if dm.effort else None)])
    return [
        "## Disturbance test: Fig. 14", "",
        (f"A repeating sequence (times {d.times}, values {d.values}, from {d.start} s, gain {d.gain}; "
         f"peak {fmt(d.peak)} in control units = {fmt(d.peak_torque)}{unit} of {signals.input}) is added to the "
         "controller's output."), "",
        _table(["optimiser", "plant", "peak deviation", "RMS deviation", "overshoot (%)", "settling (s)",
                report.cost or "cost", signals.peak_header()], rows), "",
        ("The paper shows the disturbance (Fig. 14) but no disturbed response or number; the deviation above is the "
         "disturbed output minus the undisturbed one (normalised units). A sawtooth is a ramp with resets: the PID's "
         "single integrator rejects its mean, but each ramp leaves a tracking error and each reset a step, so the "
         "deviation does not vanish."), "",
    ]


def _fd(report: Report) -> list[str]:
    if "fd" not in report.plants or not report.fd:
        return []
    fd = report.fd
    out = [
        "## The check the paper skipped: the controllers on the FD beam", "",
        (f"The PID runs at the model's Ts = {fmt(report.sample_time)} s with zero-order-hold torque; the beam runs "
         f"at its own {fmt(fd.time_step)} s ({fd.hold} FD steps per controller step), {fd.sections} sections, "
         f"damping ratio {fmt(fd.damping_ratio)}; first modes {', '.join(fmt(f) for f in fd.natural_frequencies_hz[:3])} Hz."),
        "", _fd_table(report), "",
    ]
    for opt, c in report.controllers.items():
        m, mm = c.fd, c.model
        if not m:
            continue
        if m.stable:
            s = (f"- **{opt.upper()}** is stable on the FD beam (spectral radius {fmt(m.spectral_radius, 8)}); "
                 f"{_rise(m)} and overshoot {fmt(m.overshoot_percent)} % there")
            if mm:
                s += (f", against {_rise(mm, '')} and {fmt(mm.overshoot_percent)} % on the model" if mm.stable else
                      ", against a diverging loop on the model")
            s += (". Differences come from the flexible modes the model does not capture (or captures only "
                  "approximately) and from the model's fit of the rigid-body gain.")
        else:
            modes = m.unstable_modes_hz
            beam = fd.natural_frequencies_hz
            near = ""
            if modes and beam:
                f0 = modes[0]
                k = int(np.argmin([abs(f0 - b) for b in beam]))
                if abs(f0 - beam[k]) < 0.3 * beam[k]:
                    near = f" — flexible mode {k + 1} of the beam ({fmt(beam[k])} Hz)"
                elif f0 < 0.5 * beam[0]:
                    near = " — a slow rigid-body (hub rotation) pole, below every flexible mode"
            s = (f"- **{opt.upper()}** is **unstable** on the FD beam (spectral radius {fmt(m.spectral_radius, 8)} ≥ 1; "
                 f"fastest-growing closed-loop pole{'s' if len(modes) > 1 else ''} at {', '.join(fmt(f) for f in modes) or '?'} Hz{near})")
            if mm and not mm.stable:
                out.append(s + ", and on the model it was tuned on: the search found no stabilising gains (see the "
                           "controllers section), so this is not a model-mismatch effect.")
                continue
            s += (", although it is "
                 + ("stable" if mm and mm.stable else "evaluated")
                 + " on the model it was tuned on. The model misses or misplaces the lightly damped flexible modes, so "
                 "the optimiser never saw what the loop's gain and phase there — the derivative term with its filter N, "
                 f"N = {fmt(report.filter_coefficient)} 1/s here — do to them"
                 + (" (with zero structural damping any phase shift at a mode moves it off the unit circle)"
                    if fd.damping_ratio == 0 else "")
                 + ". A controller tuned on an identified model must be checked on the system.")
        out.append(s)
    return out + [""]


def _fd_table(report: Report) -> str:
    rows = []
    for opt, c in report.controllers.items():
        m = c.fd
        if not m:
            continue
        rows.append([opt.upper(), "yes" if m.stable else "**no**", fmt(m.spectral_radius, 8),
                     ", ".join(fmt(f) for f in m.unstable_modes_hz) or "–",
                     metric_cell(m, "final_tip_displacement"), fmt(m.reference_m), metric_cell(m, "residual_vibration"),
                     metric_cell(m, "peak_tip_deflection"), fmt(m.effort.rms_torque) if m.stable else "diverges"])
    return _table(["optimiser", "stable", "spectral radius", "growing poles (Hz, fastest first)", "tip at horizon end (m)",
                  "reference (m)", "residual vibration (m RMS)", "peak deflection (m)", "RMS torque (N m)"], rows)


def _figure_link(alt: str, target: str) -> str:
    # PDF is not an image format of Markdown viewers: link it instead of embedding it
    return f"[{alt}]({target})" if target.endswith(".pdf") else f"![{alt}]({target})"


def _figures(figures: list[str], root: Path | None, plot_format: str = "png") -> list[str]:
    out = ["## Figures", ""]
    for name in figures:
        name = Path(name).with_suffix("." + plot_format).name
        out += [_figure_link(name, f"plots/{name}"), ""]
    if root is not None:
        upstream = catalog.STAGES["evaluate"].upstream  # with either source stage, in the catalog's order
        for stage in (s for s in catalog.STAGES if s in upstream or s in catalog.SOURCES):
            folder = Path(root) / stage / "plots"
            if folder.is_dir():
                for p in sorted(q for q in folder.iterdir() if q.suffix in (".png", ".svg", ".pdf")):
                    out += [_figure_link(f"{stage}: {p.name}", f"../{stage}/plots/{p.name}"), ""]
    return out


def render(report: Report, model: Model, result: Result, summary: Summary | Recording, figures: list[str], root: Path | None = None,
           plot_format: str = "png", signals: PlantSignals = PlantSignals()) -> str:
    """The Markdown report of one run.

    Parameters
    ----------
    report : Report
        The evaluate stage's ``report.json`` document.
    model, result : Model, Result
        ``identify/model.json`` and ``tune/result.json`` (:mod:`flexid.documents`).
    summary : Summary or Recording
        ``simulate/summary.json`` (or ingest's, which has no FD beam).
    figures : list of str
        File names under ``evaluate/plots/`` to embed.
    root : Path, optional
        The run folder; upstream stages' figures found there are embedded too.
    plot_format : str
        File format of this stage's figures (``figures`` are named ``*.png`` and get this suffix).
    signals : PlantSignals
        What the plant's input and output are called, in which unit (:meth:`flexid.documents.Model.plant_signals`).
    """
    name = Path(root).name if root is not None else "run"
    lines = [f"# flexid report: {name}", "",
             ("The run's results beside the paper's (Gol Zardian, Mat Darus & Miveh). Numbers come from this run's "
              "artifacts (`report.json`, `../identify/model.json`, `../tune/result.json`); every difference is followed "
              "by the reason it arises."), ""]
    lines += _summary(report, model)
    lines += _identification(model, summary)
    lines += _controllers(report, result)
    lines += _disturbance(report, signals)
    lines += _fd(report)
    lines += _robustness(report)
    lines += _model_robustness(report, signals)
    lines += _shaping(report)
    lines += _figures(figures, root, plot_format)
    return "\n".join(lines).rstrip() + "\n"
