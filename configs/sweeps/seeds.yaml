# GA against PSO (and DE, once tune.optimizers accepts it) over 20 seeds on the engineering path:
# every point is configs/recommended.yaml with its own seed, which draws the output noise of the
# identification experiment and the optimisers' random streams. `make sweep` runs this file;
# results go to runs/sweeps/seeds/ (summary.csv, summary.json, report.md, plots/).
# To add DE when it exists, list it in the base's tune.optimizers (or add
# `tune.optimizers: [[ga, pso, de]]` to the grid: one value, a list).
name: seeds
base: ../recommended.yaml
grid:
  seed: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
