"""``flexid simulate CONFIG``: the FD hub-beam-payload under the configured torque (docs/contract.md §4).

Writes ``signals.mcap`` (topic ``/signals``: t, torque, hub_angle, tip_displacement,
tip_deflection; titles and units in its schema), ``summary.json`` and ``plots/``; with
``simulate.validation`` also ``validation.mcap`` (same topics and fields), a second experiment
on the same beam with its own torque, duration and noise draws.

Random streams (:data:`STREAMS`): the estimation output noise is ``default_rng(seed)`` (0.1's
draw), every other draw has its own ``default_rng((seed, k))``: the excitation, the hub-angle
(encoder) noise, and the validation experiment's excitation, output noise and encoder noise.
The tip sensor's noise (std ``output_noise_std``, m) goes on the tip displacement, the
encoder's (``hub_angle_noise_std``, rad) on the hub angle; the recorded tip deflection is
computed from the recorded signals, so ``tip_deflection = tip_displacement − L·hub_angle``
holds exactly on the recorded data. No noise is drawn when a std is 0.
"""

from __future__ import annotations

import numpy as np

from flexid.documents import built
from flexid.errors import ConfigError
from flexid.plant.beam import build_fd_model, max_stable_time_step
from flexid.plant.excitation import (
    active_end,
    amplitude_spectrum,
    excitation_summary,
    generate_excitation,
)
from flexid.plots.lines import SPECTRUM_MODES
from flexid.stages import StageContext
from flexid.store.encoding import json_safe
from flexid.store.mcap import SIGNAL_FIELDS, write_signals

STAGE = "simulate"


#: independent random streams of one run, ``default_rng((seed, k))``; the estimation output noise keeps
#: ``default_rng(seed)`` so 0.1's numbers hold
STREAMS = {"excitation": 1, "hub_angle_noise": 2, "validation_excitation": 3, "validation_output_noise": 4,
           "validation_hub_angle_noise": 5}


def _rng(seed: int, stream: str) -> np.random.Generator:
    return np.random.default_rng((seed, STREAMS[stream]))


def record(model, torque_settings, n: int, dt: float, length: float, output_noise_std: float, hub_angle_noise_std: float,
           rng_excitation, rng_output_noise, rng_hub_noise) -> tuple[dict, object]:
    """One experiment: the torque, the FD response and the recorded (noisy) signals, physical units.

    The tip sensor's noise goes on the tip displacement, the encoder's on the hub angle; the recorded
    tip deflection is tip displacement − L·hub angle of the recorded signals, so it carries both.
    """
    torque = generate_excitation(torque_settings, n, dt, rng_excitation)
    response = model.simulate(torque)
    tip = response.tip_displacement
    deflection = response.tip_deflection
    hub = response.hub_angle
    if output_noise_std > 0:
        noise = rng_output_noise.standard_normal(n) * output_noise_std
        tip = tip + noise
        deflection = deflection + noise
    if hub_angle_noise_std > 0:
        enc = rng_hub_noise.standard_normal(n) * hub_angle_noise_std
        hub = hub + enc
        deflection = deflection - length * enc
    columns = {"t": np.arange(n) * dt, "torque": torque, "hub_angle": hub, "tip_displacement": tip,
               "tip_deflection": deflection}
    return columns, response


def run(ctx: StageContext) -> None:
    """Simulate the beam (and the validation experiment); write signals.mcap, validation.mcap, summary.json."""
    if ctx.config.ingest is not None:  # identify would read ingest's signals: a beam simulated here is used by nothing
        raise ConfigError(f"{ctx.run.config_path}: ingest: this config reads recordings (an ingest section), so its first "
                          f"stage is flexid ingest, not flexid simulate; remove the ingest section to simulate the beam")
    cfg = ctx.config.simulate
    seed = ctx.config.seed
    props = cfg.beam_properties()
    dt, n = cfg.time_step, cfg.samples
    val = cfg.validation
    with ctx.progress(4 + (val is not None), "simulate") as bar:
        model = build_fd_model(props, cfg.sections, dt, cfg.damping_ratio)
        columns, response = record(model, cfg.torque, n, dt, props.length, cfg.output_noise_std, cfg.hub_angle_noise_std,
                                   _rng(seed, "excitation"), np.random.default_rng(seed), _rng(seed, "hub_angle_noise"))
        bar.update()
        val_columns = None
        if val is not None:
            nv = int(round(val.duration / dt))
            val_columns, _ = record(model, val.torque, nv, dt, props.length, cfg.output_noise_std, cfg.hub_angle_noise_std,
                                    _rng(seed, "validation_excitation"), _rng(seed, "validation_output_noise"),
                                    _rng(seed, "validation_hub_angle_noise"))
            bar.update()
        summary = _summary(cfg, seed, model, columns, response, val_columns)
        with ctx.output(STAGE, []) as out:
            _figures(ctx.plots("simulate"), out, cfg, columns, val_columns, model.natural_frequencies_hz,
                     summary["torque"].get("band_hz"), bar)
            _write_records(ctx, out, columns, val_columns, dt)
            bar.update()
            out.write_document("summary", built(STAGE, "summary", json_safe(summary)))
    shown = ", ".join(f"{f:.2f}" for f in model.natural_frequencies_hz[:4])
    ctx.echo_committed(STAGE, f"simulate: {n} samples at {dt:g} s, λ² = {model.lambda_squared:.4g}, modes {shown} Hz "
                              f"-> {ctx.run.stage_dir(STAGE)}")


def _summary(cfg, seed: int, model, columns: dict, response, val_columns: dict | None) -> dict:
    """summary.json (docs/contract.md §3)."""
    props, dt, n = cfg.beam_properties(), cfg.time_step, cfg.samples
    summary = {
        "natural_frequencies_hz": model.natural_frequencies_hz,
        "natural_frequencies_discrete_time_hz": model.discrete_time_frequencies_hz,
        "lambda_squared": model.lambda_squared,
        "sample_time": dt,
        "samples": n,
        "duration": float(f"{n * dt:.12g}"),  # s, without the binary tail of n·Δt
        "rigid_body_inertia": props.rigid_body_inertia,
        "max_stable_time_step": max_stable_time_step(props, cfg.sections),
        "sections": cfg.sections,
        "section_length": model.dx,
        "damping_ratio": cfg.damping_ratio,
        "beam": {k: getattr(props, k) for k in ("length", "flexural_rigidity", "mass_per_length", "hub_inertia",
                                                 "payload_mass")},
        "torque": excitation_summary(cfg.torque, columns["torque"], dt, props.rigid_body_inertia),
        "noise": {"output_noise_std": cfg.output_noise_std, "hub_angle_noise_std": cfg.hub_angle_noise_std,
                  "seed": seed, "applied_to": ["tip_displacement", "tip_deflection"]
                  + (["hub_angle"] if cfg.hub_angle_noise_std > 0 else [])},
        "peaks": {k: float(np.max(np.abs(getattr(response, k)))) for k in ("hub_angle", "tip_displacement", "tip_deflection")},
        "units": {k: unit for k, (_, unit) in SIGNAL_FIELDS.items()},
    }
    if val_columns is not None:
        summary["validation"] = {
            "samples": int(val_columns["t"].size),
            "duration": float(f"{val_columns['t'].size * dt:.12g}"),
            "torque": excitation_summary(cfg.validation.torque, val_columns["torque"], dt, props.rigid_body_inertia),
        }
    return summary


def _figures(plots, out, cfg, columns: dict, val_columns: dict | None, freqs, band_hz, bar) -> None:
    """Queue the figures first: the plot processes draw them while this one encodes the MCAP files."""
    dt, t, torque, deflection = cfg.time_step, columns["t"], columns["torque"], columns["tip_deflection"]
    shown_max = 1.25 * freqs[min(SPECTRUM_MODES, len(freqs)) - 1]
    plots.torque(out.plot("torque.png"), t, torque)
    plots.torque_spectrum(out.plot("torque_spectrum.png"), *amplitude_spectrum(torque, dt),
                          band_hz, freqs[:SPECTRUM_MODES], min(shown_max, 0.5 / dt))
    if val_columns is not None:
        plots.torque(out.plot("validation_torque.png"), val_columns["t"], val_columns["torque"],
                     title="Validation experiment: torque")
    plots.tip_displacement(out.plot("tip_displacement.png"), t, columns["tip_displacement"])
    plots.tip_deflection(out.plot("tip_deflection.png"), t, deflection)
    bar.update()
    pulse_end = active_end(torque)
    free = slice(pulse_end, None) if t.size - pulse_end >= 64 else slice(None)
    freq, amp = amplitude_spectrum(deflection[free], dt)
    plots.spectrum(out.plot("spectrum.png"), freq, amp, freqs[:SPECTRUM_MODES], min(shown_max, 0.5 / dt))
    bar.update()


def _write_records(ctx: StageContext, out, columns: dict, val_columns: dict | None, dt: float) -> None:
    """signals.mcap and, with a validation experiment, validation.mcap (topic /signals)."""
    for key, cols, what in (("signals", columns, "one FD sample"),
                            ("validation", val_columns, "validation experiment, one FD sample")):
        if cols is None:
            continue
        with open(out.artifact(key), "wb") as f:
            m = ctx.mcap(f, STAGE)
            write_signals(m, "/signals", "Signals", cols, dt,
                          doc=f"{what}: t s, torque N m, hub_angle rad, tip_displacement m, tip_deflection m")
            m.finish()
