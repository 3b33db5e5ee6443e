"""``flexid simulate CONFIG``: the FD hub-beam-payload under a bang-bang torque (DESIGN.md §4).

Writes ``signals.mcap`` (topic ``/signals``: t, torque, hub_angle, tip_displacement,
tip_deflection; titles and units in its schema), ``summary.json`` and ``plots/``.

Output noise: ``numpy.random.default_rng(seed)`` draws one white sequence of std
``simulate.output_noise_std`` (m), added to the recorded tip displacement. The recorded
tip deflection gets the same sequence, as if it were computed from the noisy tip measurement
and the (noise-free) hub encoder, so ``tip_deflection = tip_displacement − L·hub_angle``
holds exactly on the recorded data. No noise is drawn when the std is 0.
"""

from __future__ import annotations

import numpy as np

from flexid.plant.beam import build_fd_model, max_stable_time_step
from flexid.plant.excitation import (
    active_end,
    amplitude_spectrum,
    excitation_summary,
    generate_excitation,
)
from flexid.stages import StageContext
from flexid.store.mcap import write_signals

STAGE = "simulate"
SPECTRUM_MODES = 6  # natural frequencies drawn on the spectrum plot


def run(ctx: StageContext) -> None:
    cfg = ctx.config.simulate
    props = cfg.beam_properties()
    dt, n = cfg.time_step, cfg.samples
    with ctx.progress(4, "simulate") as bar:
        model = build_fd_model(props, cfg.sections, dt, cfg.damping_ratio)
        tq = cfg.torque
        # the excitation's own stream: the noise draw below keeps default_rng(seed) (0.1's numbers)
        torque = generate_excitation(tq, n, dt, np.random.default_rng((ctx.config.seed, 1)))
        response = model.simulate(torque)
        tip = response.tip_displacement
        deflection = response.tip_deflection
        if cfg.output_noise_std > 0:
            noise = np.random.default_rng(ctx.config.seed).standard_normal(n) * cfg.output_noise_std
            tip = tip + noise
            deflection = deflection + noise
        t = np.arange(n) * dt
        bar.update()

        pulse_end = active_end(torque)
        free = slice(pulse_end, None) if n - pulse_end >= 64 else slice(None)
        freq, amp = amplitude_spectrum(deflection[free], dt)
        freqs = model.natural_frequencies_hz
        summary = {
            "natural_frequencies_hz": freqs,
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
            "beam": {
                "length": props.length,
                "flexural_rigidity": props.flexural_rigidity,
                "mass_per_length": props.mass_per_length,
                "hub_inertia": props.hub_inertia,
                "payload_mass": props.payload_mass,
            },
            "torque": excitation_summary(tq, torque, dt, props.rigid_body_inertia),
            "noise": {"output_noise_std": cfg.output_noise_std, "seed": ctx.config.seed,
                      "applied_to": ["tip_displacement", "tip_deflection"]},
            "peaks": {
                "hub_angle": float(np.max(np.abs(response.hub_angle))),
                "tip_displacement": float(np.max(np.abs(response.tip_displacement))),
                "tip_deflection": float(np.max(np.abs(response.tip_deflection))),
            },
            "units": {"t": "s", "torque": "N m", "hub_angle": "rad", "tip_displacement": "m", "tip_deflection": "m"},
        }
        columns = {"t": t, "torque": torque, "hub_angle": response.hub_angle, "tip_displacement": tip,
                   "tip_deflection": deflection}

        with ctx.output(STAGE, []) as out:
            with open(out.artifact("signals"), "wb") as f:
                m = ctx.mcap(f, STAGE)
                write_signals(m, "/signals", "Signals", columns, dt,
                              doc="one FD sample: t s, torque N m, hub_angle rad, tip_displacement m, tip_deflection m")
                m.finish()
            bar.update()
            out.write_json("summary", summary)
            plots = ctx.plots("simulate")  # drawn by the plot process while this one finishes
            plots.torque(out.plot("torque.png"), t, torque)
            plots.tip_displacement(out.plot("tip_displacement.png"), t, tip)
            plots.tip_deflection(out.plot("tip_deflection.png"), t, deflection)
            bar.update()
            fmax = 1.25 * freqs[min(SPECTRUM_MODES, len(freqs)) - 1]
            plots.spectrum(out.plot("spectrum.png"), freq, amp, freqs[:SPECTRUM_MODES], min(fmax, 0.5 / dt))
            bar.update()
    shown = ", ".join(f"{f:.2f}" for f in freqs[:4])
    ctx.echo(f"simulate: {n} samples at {dt:g} s, λ² = {model.lambda_squared:.4g}, modes {shown} Hz "
             f"-> {ctx.run.stage_dir(STAGE)}")
