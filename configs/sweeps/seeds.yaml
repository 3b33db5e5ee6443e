# GA against PSO against DE over 20 seeds on the engineering path: every point is
# configs/recommended.yaml with its own seed, which draws the output noise of the identification
# experiment and each optimiser's random stream; DE (scipy) runs on the same budget as GA and PSO
# (50 x 100 evaluations). `make sweep` runs this file; results go to runs/sweeps/seeds/
# (summary.csv, summary.json, report.md, plots/).
name: seeds
base: ../recommended.yaml
overrides:
  tune.optimizers: [ga, pso, de]
grid:
  seed: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
