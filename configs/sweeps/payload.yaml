# Does a controller tuned at one payload survive another? configs/recommended.yaml at four tip
# payloads (0 to 50 g, against the 0.15 kg beam) over five seeds; each point identifies and tunes
# at its own payload. cross_evaluate then runs every tuned controller on every payload's FD beam
# (cross.csv, cross.json, plots/cross_<optimizer>.png: rows = tuned on, columns = runs on).
name: payload
base: ../recommended.yaml
overrides:
  tune.optimizers: [ga, pso, de]
grid:
  seed: [1, 2, 3, 4, 5]
  simulate.payload_mass: [0.0, 0.01, 0.02, 0.05]   # kg
cross_evaluate: true
