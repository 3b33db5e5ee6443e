"""The cost evaluator on a high-order plant at a coarse sample time (the recommended config's case).

There the δ-operator realisation behind the O(log K) doubling is badly scaled (its coefficients
grow like Ts^−order), so :class:`flexid.pid.StepCost` must notice and simulate instead. The
reference is the literal per-sample loop of tests/references.py.
"""

import numpy as np
import pytest

from flexid.control.step_cost import StepCost
from tests.references import literal_loop

TS = 4e-3  # s, as configs/recommended.yaml identifies


def beam_like_arx(order_modes=(13.25, 34.8, 63.5, 101.0, 150.0, 210.0, 240.0), zeta=0.02):
    """Order-16 ARX: a near double integrator (rigid body) and seven lightly damped modes at TS."""
    poles = [0.9995, 0.99]
    for f in order_modes:
        w = 2 * np.pi * f
        r = np.exp(-zeta * w * TS)
        poles += [r * np.exp(1j * w * np.sqrt(1 - zeta**2) * TS), r * np.exp(-1j * w * np.sqrt(1 - zeta**2) * TS)]
    den = np.real(np.poly(poles))
    rng = np.random.default_rng(7)
    zeros = np.concatenate([rng.uniform(-0.9, 0.9, 4), [-0.5]])
    zeros = np.concatenate([zeros, 0.8 * np.exp(1j * np.array([0.5, 1.2, 2.0, 2.6, 3.0]))])
    zeros = np.concatenate([zeros, np.conj(zeros[-5:])])  # 15 zeros: b1..b16 with nk = 1
    num = np.real(np.poly(zeros))
    # B(1) = 2.7e-4: the normalised rigid-body gain of the recommended model, u_scale/(J y_scale)·Ts²
    num *= 2.7e-4 / num.sum()
    return den[1:], num


def _literal_cost(e: np.ndarray, cost: str) -> float:
    k = np.arange(e.size)
    return {"mse": np.mean(e * e), "ise": TS * np.sum(e * e), "iae": TS * np.sum(np.abs(e)),
            "itae": TS * np.sum(k * TS * np.abs(e))}[cost]


@pytest.mark.parametrize("cost_kind", ["mse", "iae", "itae"])
@pytest.mark.parametrize("gains", [(0.15, 0.01, 0.2), (0.5, 0.2, 0.1), (1.0, 0.05, 0.02)])
def test_cost_equals_literal_loop_on_order16_at_4ms(gains, cost_kind):
    a, b = beam_like_arx()
    assert a.size == 16 and b.size == 16
    K, N = 2500, 10.0
    sc = StepCost(a, b, N, TS, K, cost=cost_kind)
    rng = np.random.default_rng(0)
    population = np.vstack([gains, rng.uniform([0, 0, 0], [1, 1, 0.2], size=(30, 3))])
    cost = sc(population)[0]
    _, _, e = literal_loop(a, b, *gains, N, TS, np.ones(K))
    ref = _literal_cost(e, cost_kind)
    assert np.isfinite(ref)
    # the bar: equal to a straightforward per-sample simulation to 1e-9 relative
    assert cost == pytest.approx(ref, rel=1e-9)
    assert sc.check_error <= StepCost.CHECK_TOLERANCE


def test_doubling_alone_is_not_trusted_on_this_plant():
    # the reason the check exists: on this plant the O(log K) doubling, forced, is 1.5e-6 off the
    # literal loop (measured), far outside the 1e-9 bar; the checked evaluator must therefore not
    # pick it, and what it returns instead must meet the bar
    a, b = beam_like_arx()
    K, N, gains = 2500, 10.0, (0.15, 0.01, 0.2)
    _, _, e = literal_loop(a, b, *gains, N, TS, np.ones(K))
    ref = np.mean(e * e)
    forced = StepCost(a, b, N, TS, K)
    forced.method = "doubling"
    assert abs(forced(np.array([gains]))[0] - ref) > 1e-7 * ref  # the plant really defeats the doubling
    checked = StepCost(a, b, N, TS, K)
    cost = checked(np.array([gains]))[0]
    assert checked.method != "doubling"
    assert cost == pytest.approx(ref, rel=1e-9)  # measured 1.6e-11


@pytest.mark.parametrize("order", ["16", "18"])
def test_recommended_model_at_orders_16_and_18_gets_finite_costs_for_stable_loops(order):
    """The δ-form's powers lose every digit at na ≥ 18 on the recommended 4 ms model: StepCost judged
    every loop unstable (inf). The regressor-coordinates second opinion simulates the stable ones:
    the inf pattern must be the reference's (np.roots of the closed-loop polynomial, trustworthy at
    4 ms) and the costs the literal loop's to 1e-9 (both simulate every sample in double; they
    differ by rounding, measured ≤ 1e-11)."""
    import json
    from pathlib import Path

    from tests.references import step_cost_lfilter

    data = json.loads((Path(__file__).parent / "data" / "recommended_model.json").read_text())
    entry = data["higher_orders"][order]
    a, b, Ts = np.array(entry["a"]), np.array(entry["b"]), data["sample_time"]
    K, N = 2000, 10.0
    G = np.random.default_rng(1).uniform([0, 0, 0], [2, 2, 0.5], size=(24, 3))
    cost = StepCost(a, b, N, Ts, K, 1.0, "mse", 1)(G)
    ref = step_cost_lfilter(a, b, G, N, Ts, K)
    np.testing.assert_array_equal(np.isfinite(cost), np.isfinite(ref))
    assert np.isfinite(cost).sum() >= 8
    for i in np.flatnonzero(np.isfinite(cost)):
        _, _, e = literal_loop(a, b, *G[i], N, Ts, np.ones(K))
        np.testing.assert_allclose(cost[i], np.mean(e * e), rtol=1e-9)
