"""The configs of flexid 0.1 keep their numbers (architecture issue: new keys default to the paper path).

``tests/data/v0_1/{paper,recommended}.yaml`` are the shipped configs of 0.1.0 (commit 7fb74b4)
and ``expected.json`` their headline numbers from ``make reproduce`` at that commit, extracted
by ``tests/regression_numbers.py``. This is a regression pin, not a correctness reference (the
correctness of each number is tested against independent references elsewhere): it fails when
a refactoring or a new key changes what an 0.1 config computes.

The pin was written on one machine; another CPU (other SIMD kernels in numpy, another OpenBLAS
core) rounds differently, and the pipeline amplifies that rounding. Each figure's tolerance is
therefore derived from its sensitivity, not fixed at the last bits (`tolerance`):

* **the identified model** is a least-squares solution, so a relative rounding of ``u`` in the data
  moves its coefficients by up to ``ε_model = cond(Φ)·u`` (``u`` = 2⁻⁵³, ``cond(Φ)`` the selected
  order's regressor condition number from ``model.json``: 1.1e10 on the paper config → 1.2e-6;
  6.4e4 on the recommended one → 7e-12). Every figure computed on the model (the tuned cost, the
  model's step metrics) inherits it;
* **the FD beam's loop** does not depend on the model, only on the gains and on the beam's own ZOH
  and modal basis of a stiff 44-state system: ``ε_beam = 1e-9`` (the spread measured across three
  arithmetic variants — the pinning machine, an AVX2 machine, and SSE-only numpy with OpenBLAS'
  Prescott kernels — was 1.2e-9);
* **a gain inside its box** is the argmin of a cost known to ``ε_model``: near a minimum
  ``J(k) − J(k*) ≈ ½J''(k − k*)²``, so the optimiser can only resolve ``k`` to ``√ε_model`` (the
  recommended config: √7e-12 = 2.6e-6; PSO's kp moved 2.7e-6). That optimiser's gains and every
  figure downstream of them inherit ``√ε_model``. A gain on a bound is clipped to it, exactly;
* **a diverging response** (the paper config's unstable FD loops, |x| > 1e30) grows like e^{σt}: a
  relative error ε in σ becomes ``ln|x|·ε`` in x;
* **a zero** (steady-state error of a loop that settles exactly) is compared absolutely, to 1e-12
  of the unit reference (one rounding of a sum of ~1 000 unit-size terms is ~1e-13).

The tolerance is ``SAFETY = 30`` times that (the largest figure/ε ratio measured on the three
variants was 0.3 on the paper config, 0.2 for the recommended PSO figures). A real change of the
arithmetic moves these figures by far more: ``tests/test_regression_v01.py`` was checked against
the mutants listed in docs/testing.md (§ "The 0.1 regression pin").
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from regression_numbers import OPTIMIZERS, headline
from typer.testing import CliRunner

from flexid.cli import app

DATA = Path(__file__).parent / "data" / "v0_1"
EXPECTED = json.loads((DATA / "expected.json").read_text())

UNIT_ROUNDOFF = 2.0**-53
BEAM_EPS = 1e-9
SAFETY = 30.0
ZERO_FLOOR = 1e-12
DIVERGING = 1e30
GAINS = ("kp", "ki", "kd")


def sensitivities(run: Path) -> dict:
    """Rounding sensitivities of a run: ``{'model': ε_model, 'gain.<opt>': ε_gain, 'bound.<opt>': gains on a bound}``."""
    model = json.loads((run / "identify" / "model.json").read_text())
    result = json.loads((run / "tune" / "result.json").read_text())
    eps_model = float(model["condition_number"]) * UNIT_ROUNDOFF
    out: dict = {"model": eps_model}
    for opt in OPTIMIZERS:
        on_bound = set(result[opt]["at_bounds"])
        out[f"bound.{opt}"] = on_bound
        out[f"gain.{opt}"] = math.sqrt(eps_model) if set(GAINS) - on_bound else 0.0
    return out


def tolerance(key: str, want: float, eps: dict) -> tuple[float, float]:
    """``(rel_tol, abs_tol)`` for one dotted headline key (see the module docstring)."""
    stage, opt, what = key.split(".", 2)
    gain_eps = eps[f"gain.{opt}"]
    if stage == "tune" and what in GAINS:
        own = 0.0 if what in eps[f"bound.{opt}"] else gain_eps  # a bound is exact; an interior gain an argmin
    elif stage == "tune" or what.startswith("model."):
        own = eps["model"] + gain_eps
    else:  # evaluate.<opt>.fd.*: the beam's loop, at the tuned gains
        own = BEAM_EPS + gain_eps
    if abs(want) > DIVERGING:
        own *= math.log(abs(want))
    return SAFETY * own, (ZERO_FLOOR if want == 0 else 0.0)


def mismatches(got: dict, expected: dict, eps: dict) -> list[str]:
    """One line per figure outside its tolerance (booleans and missing values must match exactly)."""
    bad = []
    for key, want in expected.items():
        have = got[key]
        if isinstance(want, bool) or want is None or have is None:
            ok = have == want
        else:
            rel, abs_ = tolerance(key, want, eps)
            ok = math.isclose(have, want, rel_tol=rel, abs_tol=abs_)
        if not ok:
            bad.append(f"{key}: {have!r} != {want!r} (rel {abs(have - want) / max(abs(want), 1e-300):.2g})")
    return bad


@pytest.mark.slow
@pytest.mark.cpu_variant
@pytest.mark.parametrize("name", ["paper", "recommended"])
def test_v01_config_keeps_its_numbers(name, tmp_path):
    config = tmp_path / f"{name}.yaml"
    shutil.copy(DATA / f"{name}.yaml", config)
    result = CliRunner().invoke(app, ["run", str(config), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    assert result.exit_code == 0, result.output
    run = tmp_path / "runs" / name
    got = headline(run)
    expected = EXPECTED[name]
    assert set(got) == set(expected)
    bad = mismatches(got, expected, sensitivities(run))
    assert not bad, "\n".join(bad)


def test_tolerances_follow_each_figures_sensitivity():
    """The rules of the module docstring on hand-made cases (paper-like and recommended-like runs)."""
    paper = {"model": 1.1e10 * UNIT_ROUNDOFF, "gain.ga": 0.0, "bound.ga": set(GAINS)}
    rel, _ = tolerance("tune.ga.kp", 10.0, paper)
    assert rel == 0.0  # a gain on its bound is exact
    rel, _ = tolerance("evaluate.ga.model.cost", 0.02, paper)
    assert rel == pytest.approx(SAFETY * 1.1e10 * UNIT_ROUNDOFF)
    rel, _ = tolerance("evaluate.ga.fd.rise_time", 0.015, paper)
    assert rel == pytest.approx(SAFETY * BEAM_EPS)  # the FD loop does not see the model
    rel, _ = tolerance("evaluate.ga.fd.cost", 1e115, paper)
    assert rel == pytest.approx(SAFETY * BEAM_EPS * math.log(1e115))
    rec = {"model": 6.4e4 * UNIT_ROUNDOFF, "gain.pso": math.sqrt(6.4e4 * UNIT_ROUNDOFF), "bound.pso": {"ki", "kd"}}
    rel, _ = tolerance("tune.pso.kp", 0.143, rec)
    assert rel == pytest.approx(SAFETY * math.sqrt(6.4e4 * UNIT_ROUNDOFF))
    assert rel < 1e-4  # still far tighter than any change of the arithmetic (docs/testing.md)
    assert tolerance("tune.pso.ki", 0.01, rec)[0] == 0.0  # on its bound, though kp is not
    rel, _ = tolerance("evaluate.pso.fd.overshoot_percent", 18.1, rec)
    assert rel == pytest.approx(SAFETY * (BEAM_EPS + math.sqrt(6.4e4 * UNIT_ROUNDOFF)))


def test_a_changed_figure_is_reported_and_a_rounding_is_not():
    """A figure moved by 1e-3 fails the pin; one moved by its rounding sensitivity passes; a zero has a floor."""
    eps = {"model": 1e-6, "gain.ga": 0.0, "bound.ga": set(GAINS)}
    expected = {"evaluate.ga.model.cost": 0.02, "evaluate.ga.fd.steady_state_error": 0.0, "tune.ga.kp": 10.0}
    assert mismatches({"evaluate.ga.model.cost": 0.02 * (1 + 1e-6), "evaluate.ga.fd.steady_state_error": 2.2e-16,
                       "tune.ga.kp": 10.0}, expected, eps) == []
    bad = mismatches({"evaluate.ga.model.cost": 0.02 * (1 + 1e-3), "evaluate.ga.fd.steady_state_error": 1e-9,
                      "tune.ga.kp": 10.0 * (1 - 1e-15)}, expected, eps)
    assert [line.split(":")[0] for line in bad] == list(expected)
