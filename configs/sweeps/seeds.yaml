# GA against PSO against DE over 20 seeds on the engineering path: every point is
# configs/recommended.yaml with its own seed, which draws the PRBS and the noise of the identification
# experiment (so the rigid body's random walk, and with it the normalisation y_scale, 0.06-1.9 m over
# seeds 1-20) and each optimiser's random stream. The budgets
# are recommended.yaml's: GA 30 x 80 (2 400 evaluations), PSO and DE 30 x 40 (1 200 each).
# `make sweep` runs this file; results go to runs/sweeps/seeds/ (summary.csv, summary.json,
# report.md, plots/).
name: seeds
base: ../recommended.yaml
overrides:
  tune.optimizers: [ga, pso, de]
  # A seed comparison reports every point: a gain that ends on its box edge is a warning in the point's
  # sweep.log, not a failed point (recommended.yaml's own `error` is for a single run). With the refined
  # Ms (issue 22) seed 17's PSO ends with b = 0 on tune.bounds.b = [0, 2], which stopped `make sweep`
  # (the PSO settings of then; with recommended.yaml's current ones no gain of the 20 points ends on a bound).
  tune.on_bound: warn
grid:
  seed: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
