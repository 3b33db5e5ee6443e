# A measured recording in place of the simulator: ingest -> identify -> tune (model samples) -> evaluate -> export.
# The files are an example rig's logs made by flexid's own FD simulator (not shipped: write them with
#   python tests/ingest_fixtures.py configs/   -> configs/recordings/rig-prbs.csv and rig-manoeuvre.csv
# ); replace them by your rig's CSV / .mat / MCAP and the channels below (docs/recordings.md).
# The example rig is configs/recommended.yaml's 0.9 m aluminium beam (first modes 13.25, 34.83,
# 63.49 Hz), logged at 1 kHz: 6 s of PRBS torque to estimate, and the bang-bang manoeuvre the
# controller must make, from rest, to validate. docs/recordings.md states what this config gives.
name: recording
seed: 1

ingest:
  estimation:
    path: recordings/rig-prbs.csv   # relative to this file
    time: time                      # the time column, s (else sample_time: 0.001)
    channels: &channels             # name -> column (header name or 0-based index), unit, scale to SI
      torque: {column: torque, unit: N m}
      hub: {column: encoder, unit: rad, scale: 0.0015339807878856412}   # 2π / 4096 counts per revolution
      tip: {column: tip, unit: m}
    start: 0.05                     # s: drop the first samples (trimming by record time)
  validation:                       # a second experiment from rest: what the free-run fit is measured on
    path: recordings/rig-manoeuvre.csv
    time: time
    channels: *channels
  detrend: none                     # none | mean | linear; both experiments start at rest, so none

identify:
  input: torque                     # channel names of ingest
  output: tip
  decimate: 4                       # 1 kHz -> 4 ms: Nyquist 125 Hz is 2x the third mode (63.5 Hz)
  decimation_filter: causal         # the anti-alias FIR applied causally (needed with integrators)
  orders: [10, 12, 14]              # degree of A' and B: each flexible mode needs 2 poles, the rest shapes the noise
  integrators: 2                    # the rigid body: A = (1 - q^-1)^2 A'
  validation: experiment            # free run from rest on ingest's validation.mcap (the manoeuvre)
  initial_covariance: exact         # least squares on all data
  select: fit_percent               # the order whose free run fits the manoeuvre best

tune:
  controller: pid2dof               # set-point weight b, derivative on the measurement: no kick
  filter_coefficient: 10.0          # N, 1/s: derivative filter corner 1.6 Hz, below the first mode
  notch: {enabled: true, mode: 1, zeta_zero: 0.05, zeta_pole: 0.5}   # at the first identified mode (13.25 Hz)
  bounds: {kp: [0, 8], ki: [0, 8], kd: [0, 3], b: [0, 2]}   # normalised units; no tuned gain on an edge
  horizon: 8.0                      # s: well past the 3 s settling target
  cost: itae                        # ITAE of the step error ...
  load_disturbance: {amplitude: 0.2, weight: 1.0}   # ... + IAE of the tip after a step load
  constraints: {overshoot_percent: 5.0, settling_time: 3.0, peak_torque: 1.0, sensitivity_peak: 2.0}   # on every plant
  plants: [model, model_samples, model_modes]   # no FD beam for a recording: the model's uncertainty instead
  # 10 models drawn from the parameter covariance, and the 4 with every mode at f·(1 ± 5 %), ζ·2, ζ/2
  # (a payload or a temperature change of the rig; the data fix the modes to ~0.1 %)
  uncertainty: {samples: 10, frequency_percent: 5.0, damping_factor: 2.0}
  optimizers: [pso, de]             # both meet every constraint on all 15 plants (docs/recordings.md)
  pso: {particles: 30, iterations: 80}
  de: {population: 30, generations: 40}

evaluate:
  plants: [model]                   # the default for an ingest config; the robustness table uses tune's samples
  disturbance: {kind: repeating_sequence, times: [0.0, 2.0], values: [0.0, 2.0], start: 0.0, gain: 0.1}   # a load
                                    # torque ramp to 0.2 (normalised), configs/recommended.yaml's

# export:
#   torque_limits: [-0.5, 0.5]      # N m: your actuator's limits; the exported C step function clamps the torque
