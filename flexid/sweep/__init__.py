"""Sweeps (``flexid sweep SWEEP.yaml``): a grid of configs run as full runs on dask.distributed.

* :mod:`flexid.sweep.grid` -- the sweep file, grid expansion, point ids, point configs;
* :mod:`flexid.sweep.runner` -- the points on a dask cluster, the aggregation and its files;
* :mod:`flexid.sweep.summary` -- rows and statistics from the points' artifacts (pure);
* :mod:`flexid.sweep.cross` -- every tuned controller on every FD beam of the sweep (pure).

dask itself is imported only when a sweep runs.
"""

from flexid.sweep.grid import Point, Sweep, load_sweep
from flexid.sweep.runner import SweepOutcome, run_sweep

__all__ = ["Point", "Sweep", "SweepOutcome", "load_sweep", "run_sweep"]
