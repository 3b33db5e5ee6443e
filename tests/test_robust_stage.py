"""The constrained/robust tune path and the evaluate robustness table through the CLI (small run).

Checks the contract keys (docs/contract.md §3: ``b``, ``feasible``, ``constraints`` per plant, ``at_bounds``,
``robustness``), that the recorded constraint values are those of an independent recomputation
(the evaluate stage's simulator on the same FD variant), the plain infeasibility message and
``on_bound: error``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
from pydantic import Field
from typer.testing import CliRunner

from flexid.cli import app
from flexid.optim import OPTIMIZERS, History, box_bounds, register_optimizer
from flexid.schema import Section
from tests.small_config import small_config

TUNE = """
tune:
  controller: pid2dof
  filter_coefficient: 10.0
  horizon: 4.0
  cost: itae
  bounds: {kp: [0, 5], ki: [0, 5], kd: [0, 0.5], b: [0, 2]}
  load_disturbance: {amplitude: 0.1, weight: 1.0}
  constraints: {overshoot_percent: %(os)s, peak_torque: 5.0, sensitivity_peak: 3.0}
  plants: [model, fd]
  variants: {damping_ratio: [0.005, 0.02], payload_mass: [0.0]}
  optimizers: [ga, pso, de]
  on_bound: %(on_bound)s
  ga: {population: 12, generations: 6, crossover_rate: 0.8, mutation_rate: 0.2, elite: 1}
  pso: {particles: 12, iterations: 6, c1: 2.0, c2: 2.0, inertia: [0.9, 0.4]}
  de: {population: 12, generations: 6}
  step_points: 100
evaluate:
  plants: [model, fd]
  variants: {damping_ratio: [0.005, 0.02], payload_mass: [0.0, 0.01]}
"""

runner = CliRunner()


def cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def write(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / "robust.yaml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robust")
    cfg = write(tmp, small_config("robust", 2, TUNE % {"os": 20.0, "on_bound": "warn"}))
    runs = tmp / "runs"
    r = cli("run", cfg, "--runs-dir", runs)
    assert r.exit_code == 0, r.output
    root = runs / "robust"
    return tmp, cfg, runs, r.output, json.loads((root / "tune" / "result.json").read_text()), \
        json.loads((root / "evaluate" / "report.json").read_text()), (root / "evaluate" / "report.md").read_text()


def test_result_json_contract(run):
    _, _, _, out, result, report, md = run
    names = [p["name"] for p in result["plants"]]
    assert names[0] == "model" and len(names) == 3  # the model and two FD variants
    for opt in ("ga", "pso", "de"):
        e = result[opt]
        for key in ("kp", "ki", "kd", "b", "cost", "feasible", "constraints", "at_bounds", "history"):
            assert key in e, (opt, key)
        assert set(e["constraints"]) == {"overshoot_percent", "peak_torque", "sensitivity_peak"}
        for values in e["constraints"].values():
            assert set(values) == set(names)
        # the cost is the worst plant's
        assert e["cost"] == pytest.approx(max(v["cost"] for v in e["per_plant"].values()), rel=1e-12)
        assert isinstance(e["feasible"], bool)
    assert {"GA", "PSO", "DE"} <= {line.split()[0] for line in out.splitlines() if line.startswith("  ")}
    assert "## Robustness" in md


def test_robustness_table_matches_the_tuned_constraint_values(run):
    _, _, _, _, result, report, _ = run
    rows = report["robustness"]
    assert len(rows) == 3 * 4  # optimisers × (2 damping × 2 payload)
    for e in rows:
        for key in ("optimizer", "damping_ratio", "payload_mass", "stable", "overshoot_percent", "settling_time",
                    "peak_torque", "peak_tip_deflection", "sensitivity_peak"):
            assert key in e
    # the variants shared with tuning: two independent simulators and frequency grids agree
    for e in rows:
        if e["payload_mass"] != 0.0:
            continue
        name = f"fd:damping_ratio={e['damping_ratio']:g},payload_mass=0"
        tuned = result[e["optimizer"]]["per_plant"][name]
        if not tuned["stable"]:
            continue
        # same samples, two simulators (per-sample recursion vs block lifting): rounding only
        assert e["peak_torque"] == pytest.approx(tuned["peak_torque"], rel=1e-8)
        assert e["overshoot_percent"] == pytest.approx(tuned["overshoot_percent"], rel=1e-6, abs=1e-8)
        # Ms on two grids (tuning refines at every plant's resonances, evaluate at this variant's): ~1e-4
        assert e["sensitivity_peak"] == pytest.approx(tuned["sensitivity_peak"], rel=1e-3)


def test_infeasible_is_said_plainly(tmp_path, run):
    _, _, runs, *_ = run
    cfg = write(tmp_path, small_config("robust", 2, TUNE % {"os": 0.0, "on_bound": "warn"}))
    r = cli("run", cfg, "--runs-dir", runs)
    assert r.exit_code == 0, r.output
    result = json.loads((runs / "robust" / "tune" / "result.json").read_text())
    md = (runs / "robust" / "evaluate" / "report.md").read_text()
    for opt in ("ga", "pso", "de"):
        if not result[opt]["feasible"]:
            assert f"{opt.upper()} is INFEASIBLE" in r.output or "INFEASIBLE" in r.output
            assert f"**{opt.upper()}: NOT FEASIBLE.**" in md
    assert not all(result[o]["feasible"] for o in ("ga", "pso", "de"))  # 0 % overshoot on 3 plants
    assert "MSE of eq. 25" not in md.split("## Controllers")[-1]  # the cost is itae: the report says so, not "MSE"


class CornerSettings(Section):
    SIZE: ClassVar[str] = "points"
    points: int = Field(2, ge=2)

    @property
    def generation_count(self) -> int:
        return 1

    @property
    def evaluation_count(self) -> int:  # the settings' budget check asks every optimiser (points ** gains)
        return self.points ** 4


def corner_search(f, lower, upper, s, rng, callback=None):
    """A 2-point grid: the best corner of the box, so every gain ends on a bound."""
    lo, hi = box_bounds(lower, upper)
    X = np.stack(np.meshgrid(*[np.linspace(a, b, s.points) for a, b in zip(lo, hi)], indexing="ij"), -1).reshape(-1, lo.size)
    c = np.asarray(f(X), dtype=float)
    i = int(np.argmin(c))
    h = History()
    h.record(c, float(c[i]), X[i])
    return h.result(X[i], float(c[i]), X.shape[0])


@pytest.fixture
def corner_optimizer():
    register_optimizer("corner", corner_search, CornerSettings, "Corner", stream=98)
    yield
    OPTIMIZERS.unregister("corner")


def test_on_bound_error_names_the_gain(tmp_path, run, corner_optimizer):
    _, _, runs, *_ = run
    text = small_config("robust", 2, TUNE % {"os": 100.0, "on_bound": "error"}).replace(
        "optimizers: [ga, pso, de]", "optimizers: [corner]").replace("sensitivity_peak: 3.0", "sensitivity_peak: 100.0")
    cfg = write(tmp_path, text)
    r = cli("tune", cfg, "--runs-dir", runs)
    assert r.exit_code == 2, r.output
    assert "tune.on_bound" in r.output and "tune.bounds." in r.output and "widen" in r.output
    assert "Traceback" not in r.output
    cfg.write_text(text.replace("on_bound: error", "on_bound: warn"))
    r = cli("tune", cfg, "--runs-dir", runs)
    assert r.exit_code == 0, r.output
    assert "ended on a bound" in r.output or "at bounds" in r.output


@pytest.mark.parametrize("change, needle", [
    ("controller: pid2dof", "controller: pid3"),
    ("plants: [model, fd]\n  variants", "plants: [model, beam]\n  variants"),
    ("damping_ratio: [0.005, 0.02], payload_mass: [0.0]}", "damping_ratio: [1.5], payload_mass: [0.0]}"),
])
def test_bad_new_keys_exit_2(tmp_path, change, needle):
    text = small_config("robust", 2, TUNE % {"os": 20.0, "on_bound": "warn"}).replace(change, needle, 1)
    cfg = write(tmp_path, text)
    r = cli("tune", cfg, "--runs-dir", tmp_path / "runs")
    assert r.exit_code == 2, r.output
    assert "tune." in r.output and "Traceback" not in r.output


@pytest.mark.parametrize("value", ["rank", "1", "[roulette]", "Tournament"])
def test_a_bad_ga_selection_exits_2_naming_the_key_and_the_choices(tmp_path, value):
    text = small_config("robust", 2, TUNE % {"os": 20.0, "on_bound": "warn"}).replace(
        "elite: 1}", f"elite: 1, selection: {value}}}", 1)
    cfg = write(tmp_path, text)
    r = cli("tune", cfg, "--runs-dir", tmp_path / "runs")
    assert r.exit_code == 2, r.output
    assert "tune.ga.selection" in r.output and "'roulette'" in r.output and "'tournament'" in r.output, r.output
    assert "Traceback" not in r.output and not (tmp_path / "runs").exists()


@pytest.mark.parametrize("key, value, allowed", [
    ("crossover", "blx", ["'arithmetic'", "'sbx'"]),
    ("crossover", "SBX", ["'arithmetic'", "'sbx'"]),
    ("mutation", "cauchy", ["'gaussian'", "'polynomial'"]),
    ("mutation", "[polynomial]", ["'gaussian'", "'polynomial'"]),
    ("survival", "comma", ["'generational'", "'plus'"]),
    ("crossover_eta", "0", ["> 0"]),
    ("mutation_eta", "-5", ["> 0"]),
    ("mutation_eta", "fast", ["number"]),
])
def test_a_bad_ga_operator_exits_2_naming_the_key_and_the_choices(tmp_path, key, value, allowed):
    text = small_config("robust", 2, TUNE % {"os": 20.0, "on_bound": "warn"}).replace(
        "elite: 1}", f"elite: 1, {key}: {value}}}", 1)
    cfg = write(tmp_path, text)
    r = cli("tune", cfg, "--runs-dir", tmp_path / "runs")
    assert r.exit_code == 2, r.output
    assert f"tune.ga.{key}" in r.output and all(a in r.output for a in allowed), r.output
    assert "Traceback" not in r.output and not (tmp_path / "runs").exists()


def test_variants_product():
    from flexid.settings.tune import Variants

    v = Variants(damping_ratio=[0.1, 0.2], payload_mass=[])
    assert v.product(0.01, 0.05) == [(0.1, 0.05), (0.2, 0.05)]
    assert np.array(Variants(damping_ratio=[0.1], payload_mass=[0.0, 1.0]).product(0, 0)).shape == (2, 2)


def test_notch_needs_an_identified_mode(tmp_path, run):
    _, _, runs, *_ = run
    text = small_config("robust", 2, TUNE % {"os": 20.0, "on_bound": "warn"}).replace(
        "  plants: [model, fd]\n  variants", "  notch: {enabled: true, zeta_pole: 0.4}\n  plants: [model, fd]\n  variants", 1)
    cfg = write(tmp_path, text)
    r = cli("tune", cfg, "--runs-dir", runs)  # the shared small model (orders 2, 4) lists no lightly damped mode
    assert r.exit_code == 2 and "tune.notch.mode" in r.output and "Traceback" not in r.output


def test_notch_designed_from_the_modes_recorded_and_in_the_api():
    """tune_controller designs the notch at the lowest listed mode; the API's C_fb includes it."""
    control = pytest.importorskip("control")
    from scipy.signal import cont2discrete

    from flexid.api import Controller
    from flexid.control.pid import Notch, PIDStructure
    from flexid.control.tuning import TuningPlant, tune_controller
    from flexid.settings.tune import TuneConfig

    Ts = 0.01
    w = 2 * np.pi * 3.0
    num, den, _ = cont2discrete(([w * w], [1.0, 2 * 0.05 * w, w * w]), Ts, "zoh")
    plant = TuningPlant(den[1:], np.ravel(num)[1:], nk=1, order=2, sample_time=Ts,
                        modes=[{"frequency_hz": 7.0}, {"frequency_hz": 3.0}])
    cfg = TuneConfig(controller="pid2dof", filter_coefficient=10.0, horizon=3.0, cost="iae", optimizers=["de"],
                     notch={"enabled": True, "zeta_pole": 0.4}, constraints={"overshoot_percent": 20.0},
                     de={"population": 8, "generations": 3})
    out = tune_controller(plant, cfg, 1)
    assert out.result["notch"] == {"frequency_hz": 3.0, "zeta_zero": 0.05, "zeta_pole": 0.4}
    e = out.result["de"]
    c = Controller(name="de", kp=e["kp"], ki=e["ki"], kd=e["kd"], b=e["b"], N=10.0, Ts=Ts, cost=e["cost"], raw=e,
                   notch=out.result["notch"])
    s = PIDStructure(10.0, Ts, True, Notch(3.0, 0.05, 0.4, Ts))
    z = np.exp(1j * np.linspace(0.05, 3.0, 7))
    want = s.feedback_response([[c.kp, c.ki, c.kd, c.b]], z)[0]
    got = np.array([complex(control.evalfr(c.to_control(), zi)) for zi in z])
    assert np.max(np.abs(got - want) / np.abs(want)) <= 1e-9


def worst_corner_search(f, lower, upper, s, rng, callback=None):
    """The worst-ranked corner of the box: an optimiser whose answer is unstable (when a corner is)."""
    lo, hi = box_bounds(lower, upper)
    X = np.stack(np.meshgrid(*[np.linspace(a, b, s.points) for a, b in zip(lo, hi)], indexing="ij"), -1).reshape(-1, lo.size)
    c = np.asarray(f(X), dtype=float)
    i = int(np.argmax(c))
    h = History(2.0)
    h.record(c, float(c[i]), X[i])
    return h.result(X[i], float(c[i]), X.shape[0])


@pytest.fixture
def worst_optimizer():
    register_optimizer("worst", worst_corner_search, CornerSettings, "Worst", stream=97)
    yield
    OPTIMIZERS.unregister("worst")


def test_an_unstable_tuned_controller_is_said_plainly(tmp_path, run, worst_optimizer):
    """Review: an optimiser that ends unstable must be named on stderr, recorded stable: false (cost null),
    and report.md must not put its cost down to where the searches stopped."""
    _, _, runs, *_ = run
    text = small_config("robust", 2, TUNE % {"os": 20.0, "on_bound": "warn"}).replace(
        "optimizers: [ga, pso, de]", "optimizers: [ga, worst]")
    cfg = write(tmp_path, text)
    r = cli("run", cfg, "--runs-dir", runs)
    assert r.exit_code == 0, r.output
    result = json.loads((runs / "robust" / "tune" / "result.json").read_text())
    md = (runs / "robust" / "evaluate" / "report.md").read_text()
    w = result["worst"]
    assert w["rank_value"] >= 2.0  # the precondition: the worst corner is unstable on some tuning plant
    assert w["stable"] is False and w["cost"] is None and w["feasible"] is False and w["unstable_on"]
    assert result["ga"]["stable"] is True and result["best_optimizer"] == "ga"
    assert f"warning: worst: the tuned controller is UNSTABLE on {w['unstable_on'][0]}" in r.output
    assert "**WORST: UNSTABLE**" in md and "WORST ends UNSTABLE on" in md
    assert "where each search stopped" not in md
    assert "– (WORST)" in md and "none (WORST)" not in md  # its null cost spelled as every missing number is
