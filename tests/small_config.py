"""The small run the stage and pipeline tests share: a 6-section beam, 2 s at 0.2 ms, ARX 2 and 4 at 1 ms.

Small enough that simulate + identify take well under a second, and still a real flexible beam
(first mode ~13 Hz, resolved at the decimated 1 ms).
"""

import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

UPSTREAM = """simulate:
  sections: 6
  time_step: 2.0e-4
  duration: 2.0
  damping_ratio: 0.02
identify:
  decimate: 5
  orders: [2, 4]
"""


def small_config(name: str, seed: int, rest: str) -> str:
    """Config text: the shared simulate/identify sections, then ``rest`` (tune/evaluate sections)."""
    return f"name: {name}\nseed: {seed}\n{UPSTREAM}{rest.lstrip(chr(10))}"


#: tune/evaluate sections of a whole small run with GA and PSO (tests/test_pipeline.py, tests/test_sweep.py)
GA_PSO_REST = """
tune:
  filter_coefficient: 10.0
  horizon: 5.0
  bounds: {kp: [0, 5], ki: [0, 2], kd: [0, 1]}
  ga: {population: 8, generations: 4}
  pso: {particles: 8, iterations: 4}
evaluate:
  plants: [model, fd]
"""

#: tune/evaluate sections for a whole small run in a few seconds (GA_PSO_REST plus DE)
SMALL_REST = """
tune:
  filter_coefficient: 10.0
  horizon: 5.0
  bounds: {kp: [0, 5], ki: [0, 2], kd: [0, 1]}
  optimizers: [ga, pso, de]
  ga: {population: 8, generations: 4}
  pso: {particles: 8, iterations: 4}
  de: {population: 8, generations: 4}
evaluate:
  plants: [model, fd]
"""


def flexid_cli(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    """``python -m flexid ARGS`` in ``cwd``, output captured as text."""
    return subprocess.run([sys.executable, "-m", "flexid", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


@dataclass(frozen=True)
class SmallRun:
    """A finished small run: ``cwd/small.yaml`` made ``cwd/runs/small/`` (all four stages)."""

    cwd: Path
    config: Path
    runs_dir: Path

    @property
    def root(self) -> Path:
        return self.runs_dir / "small"

    def copy(self, dest: Path) -> "SmallRun":
        """The same run (config and runs folder) under ``dest``, to change without touching the original."""
        dest.mkdir(parents=True, exist_ok=True)
        shutil.copy2(self.config, dest / self.config.name)
        shutil.copytree(self.runs_dir, dest / self.runs_dir.name)
        return SmallRun(dest, dest / self.config.name, dest / self.runs_dir.name)


#: tune/evaluate sections of a small constrained pid2dof run whose GA and PSO both end infeasible
#: (Ms ≤ 1.4 and 5 % overshoot cannot both hold with b ≥ 1 on this beam) and overshoot ~9 %
CONSTRAINED_REST = """
tune:
  controller: pid2dof
  filter_coefficient: 10.0
  horizon: 5.0
  bounds: {kp: [0, 5], ki: [0, 2], kd: [0, 1], b: [1, 2]}
  constraints: {overshoot_percent: 5.0, sensitivity_peak: 1.4}
  optimizers: [ga, pso]
  ga: {population: 8, generations: 4}
  pso: {particles: 8, iterations: 4}
evaluate:
  plants: [model]
"""
