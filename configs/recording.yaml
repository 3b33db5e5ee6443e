# A measured recording in place of the simulator: ingest -> identify -> tune (model samples) -> evaluate -> export.
# The file is an example rig's log made by flexid's own FD simulator (not shipped: write it with
#   python tests/ingest_fixtures.py configs/      -> configs/recordings/rig-prbs.csv
# ); replace it by your rig's CSV / .mat / MCAP and the channels below (docs/recordings.md).
name: recording
seed: 1

ingest:
  estimation:
    path: recordings/rig-prbs.csv   # relative to this file
    time: time                      # the time column, s (else sample_time: 0.001)
    channels:                       # name -> column (header name or 0-based index), unit, scale to SI
      torque: {column: torque, unit: N m}
      hub: {column: encoder, unit: rad, scale: 0.0015339807878856412}   # 2π / 4096 counts per revolution
      tip: {column: tip, unit: m}
    start: 0.05                     # s: drop the first samples (trimming by record time)
  detrend: none                     # none | mean | linear; the beam starts at rest, so none

identify:
  input: torque                     # channel names of ingest
  output: tip
  decimate: 4                       # 1 kHz -> 250 Hz: the double difference of the tip rises above its noise
  orders: [4, 6]
  integrators: 2                    # the rigid body: A = (1 - q^-1)^2 A'
  decimation_filter: causal
  initial_covariance: exact
  select: fit_percent

tune:
  controller: pid
  filter_coefficient: 10.0
  horizon: 3.0
  bounds: {kp: [0, 8], ki: [0, 4], kd: [0, 2]}
  plants: [model, model_samples, model_modes]   # no FD beam for a recording: the model's uncertainty instead
  uncertainty: {samples: 10, frequency_percent: 10.0, damping_factor: 2.0}
  optimizers: [ga, pso]
  ga: {population: 16, generations: 10}
  pso: {particles: 16, iterations: 10}

evaluate:
  plants: [model]                   # the default for an ingest config; the robustness table uses tune's samples

# export:
#   torque_limits: [-0.5, 0.5]      # N m: your actuator's limits; the exported C step function clamps the torque
