"""Each extension point takes a new entry from outside the package (architecture issue).

A toy excitation, a toy cost and a toy optimiser are registered from this module and run
through the public path (the CLI on a small run); each test checks the toy's effect against a
value computed here, then unregisters it.
"""

from __future__ import annotations

import json
from typing import Literal

import numpy as np
import pytest
from pydantic import Field
from typer.testing import CliRunner

from flexid.cli import app
from flexid.control.cost import COSTS, Cost, register_cost
from flexid.optim import OPTIMIZERS, History, box_bounds, register_optimizer
from flexid.plant.excitation import EXCITATIONS, register_excitation
from flexid.schema import Section
from flexid.store.mcap import McapSource, read_signals
from tests.small_config import small_config

runner = CliRunner()


def cli(*args):
    return runner.invoke(app, [str(a) for a in args])


class StepTorque(Section):
    kind: Literal["toy_step"] = "toy_step"
    level: float = Field(0.05, description="N m")
    start: float = 0.2


def step_torque(s: StepTorque, n: int, dt: float, rng) -> np.ndarray:
    return np.where(np.arange(n) * dt >= s.start, s.level, 0.0)


@pytest.fixture
def toy_excitation():
    register_excitation("toy_step", StepTorque, step_torque, "a torque step")
    yield
    EXCITATIONS.unregister("toy_step")


def test_toy_excitation_runs_through_simulate(toy_excitation, tmp_path):
    text = small_config("toyexc", 1, "").replace(
        "  damping_ratio: 0.02\n", "  damping_ratio: 0.02\n  torque: {kind: toy_step, level: 0.07, start: 0.5}\n"
    )
    cfg = tmp_path / "toyexc.yaml"
    cfg.write_text(text)
    res = cli("simulate", cfg, "--runs-dir", tmp_path / "runs", "--quiet")
    assert res.exit_code == 0, res.output
    data = read_signals(McapSource(tmp_path / "runs" / "toyexc" / "simulate" / "signals.mcap"), "/signals")
    t, tau = np.asarray(data["t"]), np.asarray(data["torque"])
    np.testing.assert_array_equal(tau, np.where(t >= 0.5 - 1e-12, 0.07, 0.0))


def test_unknown_excitation_lists_the_registered_ones(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(small_config("bad", 1, "").replace("  damping_ratio: 0.02\n", "  damping_ratio: 0.02\n  torque: {kind: nope}\n"))
    res = cli("simulate", cfg, "--runs-dir", tmp_path / "runs", "--quiet")
    assert res.exit_code == 2
    assert "simulate.torque" in res.output and "bang_bang" in res.output


TUNE = """
tune:
  filter_coefficient: 10.0
  horizon: 4.0
  bounds: {kp: [0, 2], ki: [0, 2], kd: [0, 0.5]}
  ga: {population: 10, generations: 4}
  pso: {particles: 10, iterations: 4}
"""


@pytest.fixture
def toy_cost():
    # twice the ISE: an exact-sum form, so the batched evaluator takes it
    register_cost("twice_ise", Cost(of_error=lambda e, Ts: 2 * Ts * np.sum(e * e, axis=-1),
                                    from_sums=lambda s, K, Ts, R: 2 * R * R * s.square * Ts, squared_only=True))
    yield
    COSTS.unregister("twice_ise")


def _tune(tmp_path, name, extra):
    cfg = tmp_path / f"{name}.yaml"
    cfg.write_text(small_config(name, 2, TUNE + extra))
    for stage in ("simulate", "identify"):
        assert cli(stage, cfg, "--runs-dir", tmp_path / "runs", "--quiet").exit_code == 0
    res = cli("tune", cfg, "--runs-dir", tmp_path / "runs", "--quiet")
    assert res.exit_code == 0, res.output
    return json.loads((tmp_path / "runs" / name / "tune" / "result.json").read_text())


def test_toy_cost_runs_through_tune(toy_cost, tmp_path):
    ise = _tune(tmp_path, "ise", "  cost: ise\n  optimizers: [ga]\n")
    twice = _tune(tmp_path, "twice", "  cost: twice_ise\n  optimizers: [ga]\n")
    # same search (same seed, the ranking of 2·ISE is ISE's), costs exactly doubled
    assert [twice["ga"][k] for k in ("kp", "ki", "kd")] == [ise["ga"][k] for k in ("kp", "ki", "kd")]
    assert twice["ga"]["cost"] == pytest.approx(2 * ise["ga"]["cost"], rel=1e-12)


class GridSettings(Section):
    points: int = Field(5, ge=2)

    @property
    def generation_count(self) -> int:
        return 1


def grid_search(f, lower, upper, s: GridSettings, rng, callback=None):
    lo, hi = box_bounds(lower, upper)
    axes = [np.linspace(a, b, s.points) for a, b in zip(lo, hi)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, lo.size)
    c = np.asarray(f(X), dtype=float)
    i = int(np.argmin(c))
    h = History()
    h.record(c, float(c[i]), X[i])
    if callback:
        callback(0)
    return h.result(X[i], float(c[i]), X.shape[0])


@pytest.fixture
def toy_optimizer():
    register_optimizer("grid", grid_search, GridSettings, "Grid", stream=99)
    yield
    OPTIMIZERS.unregister("grid")


def test_toy_optimizer_runs_through_tune_and_evaluate(toy_optimizer, tmp_path):
    result = _tune(tmp_path, "grid", "  optimizers: [grid]\n  grid: {points: 4}\n")
    assert result["grid"]["evaluations"] == 4**3
    # the grid's best gains lie on the 4-point grid of each bound
    for key, (lo, hi) in {"kp": (0, 2), "ki": (0, 2), "kd": (0, 0.5)}.items():
        assert min(abs(result["grid"][key] - v) for v in np.linspace(lo, hi, 4)) < 1e-12
    cfg = tmp_path / "grid.yaml"
    res = cli("evaluate", cfg, "--runs-dir", tmp_path / "runs", "--quiet")
    assert res.exit_code == 0, res.output
    report = json.loads((tmp_path / "runs" / "grid" / "evaluate" / "report.json").read_text())
    assert "grid" in report["controllers"]


def test_unknown_optimizer_names_the_registered_ones(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(small_config("bad", 1, TUNE + "  optimizers: [ga, simplex]\n"))
    res = cli("tune", cfg, "--runs-dir", tmp_path / "runs", "--quiet")
    assert res.exit_code == 2
    assert "tune.optimizers" in res.output and "de" in res.output
