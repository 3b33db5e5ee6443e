"""The controller of eq. 24, the closed loop, and the exact fast cost, against independent references.

References used here: python-control (transfer functions, feedback, poles, DC gain), a literal
per-sample simulation of the two difference equations (tests/references.py, in float64 and in
80-bit long double), scipy's lfilter on the z-domain error transfer function (at a coarse
sample time, where that polynomial is well conditioned), and scipy's cont2discrete for the plants.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

control = pytest.importorskip("control")

from flexid.control.loops import (  # noqa: E402
    build_arx_loop,
    closed_loop_poles,
    plant_delta,
    simulate_fd_loop,
    spectral_radius,
    step_responses_at,
)
from flexid.control.pid import check_filter_coefficient, pid_transfer_function  # noqa: E402
from flexid.control.step_cost import StepCost, step_cost  # noqa: E402
from flexid.errors import ConfigError, UserError  # noqa: E402
from tests.references import literal_loop, step_cost_lfilter  # noqa: E402


def arx_plant(Ts: float, w: float = 2 * np.pi, zeta: float = 0.3, lag: float | None = None):
    """ZOH discretisation of w²/(s² + 2ζws + w²) (optionally times 1/(lag s + 1)) as ARX a, b (nk = 1)."""
    den = [1.0, 2 * zeta * w, w * w]
    if lag is not None:
        den = np.polymul(den, [lag, 1.0])
    num, dd, _ = cont2discrete(([w * w], den), Ts, "zoh")
    num = np.ravel(num) / dd[0]
    dd = np.asarray(dd) / dd[0]
    assert abs(num[0]) < 1e-15  # strictly proper: b0 = 0, so nk = 1
    return dd[1:], num[1:]


# ----------------------------------------------------------------------------- eq. 24


def test_pid_transfer_function_matches_eq24_built_in_python_control():
    kp, ki, kd, N, Ts = 2.5, 1.3, 0.4, 50.0, 0.01
    num, den = pid_transfer_function(kp, ki, kd, N, Ts)
    z = control.tf([1, 0], [1], dt=Ts)  # the shift operator z
    ref = kp + ki * Ts / (z - 1) + kd * N / (1 + N * Ts / (z - 1))  # eq. 24 literally
    ours = control.tf(num, den, dt=Ts)  # ascending z^-1 == descending z for equal lengths
    w = np.logspace(-2, np.log10(np.pi / Ts) - 0.01, 40)
    # both are exact rational functions; 1e-12 leaves room for rounding in python-control's tf algebra
    np.testing.assert_allclose(ours(np.exp(1j * w * Ts)), ref(np.exp(1j * w * Ts)), rtol=1e-12)
    assert den[0] == 1.0 and den[1] == pytest.approx(-(2 - N * Ts)) and den[2] == pytest.approx(1 - N * Ts)


@pytest.mark.parametrize("N, Ts", [(100.0, 0.02), (2000.0, 1e-3), (-1.0, 1e-3), (0.0, 1e-3)])
def test_filter_coefficient_outside_range_is_refused(N, Ts):
    with pytest.raises(ConfigError) as exc:
        check_filter_coefficient(N, Ts)
    assert isinstance(exc.value, UserError)
    assert "tune.filter_coefficient" in str(exc.value) and "0 < N·Ts < 2" in str(exc.value)
    if np.isfinite(N) and N > 0:  # the message gives the pole and the largest allowed N for this Ts
        assert f"1 − N·Ts = {1 - N * Ts:g}" in str(exc.value) and f"< {2.0 / Ts:g} 1/s" in str(exc.value)


@pytest.mark.parametrize("N, Ts", [(100.0, 2e-5), (1999.0, 1e-3), (1e-6, 1e-3), (np.nextafter(2.0, 0.0), 1.0)])
def test_filter_coefficient_inside_range_passes(N, Ts):
    # strictly inside 0 < N·Ts < 2 (the last case one ulp below the bound, where eq. 24's filter
    # pole 1 − N·Ts is just inside −1): accepted, nothing returned; N·Ts = 2 itself is refused above
    assert check_filter_coefficient(N, Ts) is None


# ----------------------------------------------------------------------------- closed loop


@pytest.mark.parametrize("gains", [(2.0, 1.0, 0.1), (0.8, 0.0, 0.05), (5.0, 3.0, 0.0)])
def test_closed_loop_equals_python_control_feedback(gains):
    Ts, N, K = 0.01, 50.0, 5000
    a, b = arx_plant(Ts)
    kp, ki, kd = gains
    num, den = pid_transfer_function(kp, ki, kd, N, Ts)
    G = control.tf(np.r_[0.0, b], np.r_[1.0, a], dt=Ts)
    C = control.tf(num, den, dt=Ts)
    T = control.feedback(C * G, 1)
    t = np.arange(K) * Ts
    ref = control.forced_response(T, t, np.ones(K)).outputs
    # the evaluate stage's loop (regressor realisation, build_arx_loop) and tune's (δ-loop, step_responses_at)
    ours = simulate_fd_loop(build_arx_loop(a, b, kp=kp, ki=ki, kd=kd, N=N, Ts=Ts), np.ones(K))
    y_step, _ = step_responses_at(a, b, [gains], N, Ts, 1, K)
    # same LTI system by two routes (polynomial algebra + state space vs ours); errors are rounding, O(1e-12)
    np.testing.assert_allclose(ours.y, ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(y_step[0], ref, rtol=0, atol=1e-9)
    dc = control.dcgain(control.minreal(T, verbose=False))  # minreal: Ki = 0 leaves a 0/0 at z = 1
    # slowest time constant of these loops ≈ 3 s, so after 50 s the response is within e^-16 of its final value
    assert ours.y[-1] == pytest.approx(dc, abs=1e-6)
    if ki > 0:
        assert dc == pytest.approx(1.0, abs=1e-9)  # integral action: no steady-state error
    # poles: python-control's (minus the cancelled z = 1 of a Ki = 0 loop) against ours
    p_ref = control.poles(control.minreal(T, verbose=False)) if ki == 0 else control.poles(T)
    p_ours = closed_loop_poles(a, b, kp, ki, kd, N, Ts)
    # sorted by angle and modulus; 1e-7: python-control's roots of the z-polynomial carry its conditioning
    np.testing.assert_allclose(np.sort_complex(p_ours), np.sort_complex(np.asarray(p_ref)), atol=1e-7)


def test_closed_loop_with_disturbance_matches_literal_loop():
    Ts, N, K = 1e-3, 100.0, 4000
    a, b = arx_plant(Ts, lag=0.2)
    rng = np.random.default_rng(3)
    r = np.where(np.arange(K) > 200, 1.0, 0.0)
    d = 0.3 * np.sin(np.arange(K) * Ts * 7.0) + 0.05 * rng.standard_normal(K)
    for kp, ki, kd in [(1.5, 0.7, 0.05), (0.9, 0.0, 0.1)]:
        y, u, e = (v.astype(float) for v in literal_loop(a, b, kp, ki, kd, N, Ts, r, d, dtype=np.longdouble))
        out = simulate_fd_loop(build_arx_loop(a, b, kp=kp, ki=ki, kd=kd, N=N, Ts=Ts), r, d)  # evaluate's loop
        # 1e-6 of the peak: the regressor coordinates of this triple pole cluster near z = 1 cancel
        # (‖A¹⁶‖∞ ≈ 2.5e3) and simulate_lti's 16-sample lifting carries that: measured 9.3e-8 (y) and
        # 4.1e-8 (u) relative, 2e-10 when the same matrices are stepped sample by sample. The loop
        # algebra itself is pinned to 1e-12 on a better conditioned plant (test_pid2dof_robust.py).
        scale = np.abs(y).max()
        np.testing.assert_allclose(out.y, y, atol=1e-6 * scale)
        np.testing.assert_allclose(out.u, u, atol=1e-6 * np.abs(u).max())  # u before the disturbance
        np.testing.assert_allclose(r - out.y, e, atol=1e-6 * scale)  # the error evaluate records (r − y)


def test_delta_plant_has_the_arx_transfer_function():
    for Ts in (1e-3, 2e-5):
        a, b = arx_plant(Ts, w=30.0, lag=0.05)
        P = plant_delta(a, b, Ts)
        z = np.exp(1j * np.array([1e-3, 0.01, 0.3, 1.5]))
        Gz = np.polyval(np.r_[0.0, b][::-1], 1 / z) / np.polyval(np.r_[1.0, a][::-1], 1 / z)
        delta = (z - 1) / Ts
        Gd = np.array([P.C @ np.linalg.solve(dd * np.eye(P.order) - P.A, P.B) for dd in delta])
        # at z near 1 the z-polynomials themselves cancel to ~1e-16/|A(z)|; 1e-6 relative is what they resolve
        np.testing.assert_allclose(Gd, Gz, rtol=1e-6)


# ----------------------------------------------------------------------------- cost


def _mse(e):
    return float(np.mean(np.asarray(e, dtype=np.longdouble) ** 2))


@pytest.mark.parametrize("gains", [(2.0, 1.0, 0.1), (5.0, 3.0, 0.5), (1.0, 0.0, 0.2), (0.5, 0.2, 0.0), (0.0, 0.5, 0.0)])
def test_cost_equals_literal_loop_at_1ms(gains):
    Ts, N, K = 1e-3, 100.0, 5000
    a, b = arx_plant(Ts)
    _, _, e = literal_loop(a, b, *gains, N, Ts, np.ones(K))
    c = step_cost(a, b, np.array([gains]), N, Ts, K)[0]
    # the bar: 1e-9 relative (measured: ~1e-13)
    assert c == pytest.approx(_mse(e), rel=1e-9)


def test_cost_equals_lfilter_at_coarse_sample_time():
    # lfilter of the z-domain e = Dc·A/Q is exact only while Q is well conditioned: Ts = 0.05 s here.
    Ts, N, K = 0.05, 10.0, 600
    a, b = arx_plant(Ts)
    rng = np.random.default_rng(0)
    G = rng.uniform([0, 0, 0], [12, 4, 1.0], size=(40, 3))
    fast = step_cost(a, b, G, N, Ts, K)
    ref = step_cost_lfilter(a, b, G, N, Ts, K)
    assert np.isfinite(fast).sum() > 10 and np.isinf(fast).sum() > 0  # both branches exercised
    np.testing.assert_array_equal(np.isinf(fast), np.isinf(ref))
    fin = np.isfinite(fast)
    np.testing.assert_allclose(fast[fin], ref[fin], rtol=1e-9)


def test_cost_at_20us_matches_long_double_loop():
    """Ts = 20 µs: every pole within ~1e-4 of z = 1; the float64 loop itself drifts by ~1e-11 here."""
    Ts, N, K = 2e-5, 100.0, 60000
    a, b = arx_plant(Ts)
    G = np.array([[2.0, 1.0, 0.1], [1.0, 0.0, 0.2]])
    fast = step_cost(a, b, G, N, Ts, K)
    for g, c in zip(G, fast):
        _, _, e_ld = literal_loop(a, b, *g, N, Ts, np.ones(K), dtype=np.longdouble)
        _, _, e_64 = literal_loop(a, b, *g, N, Ts, np.ones(K))
        # 1e-9 relative is the bar; measured ~1e-14 against long double, ~1e-11 against float64
        assert c == pytest.approx(_mse(e_ld), rel=1e-9)
        assert c == pytest.approx(_mse(e_64), rel=1e-9)
    # and the z-domain lfilter evaluation is visibly wrong here (why it is not the evaluator)
    slow = step_cost_lfilter(a, b, G[:1], N, Ts, K)[0]
    assert not slow == pytest.approx(fast[0], rel=1e-6)


@pytest.mark.parametrize("K", [1, 2, 3, 7, 64, 65, 1023, 1024, 1025])
def test_cost_exact_for_every_horizon_length(K):
    # binary doubling must be exact for every bit pattern of K (powers of two and their neighbours)
    Ts, N = 0.01, 50.0
    a, b = arx_plant(Ts)
    g = (2.0, 1.0, 0.1)
    _, _, e = literal_loop(a, b, *g, N, Ts, np.ones(K))
    assert step_cost(a, b, np.array([g]), N, Ts, K)[0] == pytest.approx(_mse(e), rel=1e-11)


@pytest.mark.parametrize("K", [800, 1537])  # one block; several blocks with a partial last one (block = 512)
def test_other_costs_and_reference_scaling(K):
    Ts, N = 0.01, 50.0
    a, b = arx_plant(Ts)
    g = np.array([[2.0, 1.0, 0.1]])
    _, _, e = literal_loop(a, b, 2.0, 1.0, 0.1, N, Ts, np.full(K, 0.7))
    t = np.arange(K) * Ts
    assert step_cost(a, b, g, N, Ts, K, 0.7, "ise")[0] == pytest.approx(Ts * np.sum(e**2), rel=1e-10)
    assert step_cost(a, b, g, N, Ts, K, 0.7, "iae")[0] == pytest.approx(Ts * np.sum(np.abs(e)), rel=1e-10)
    assert step_cost(a, b, g, N, Ts, K, 0.7, "itae")[0] == pytest.approx(Ts * np.sum(t * np.abs(e)), rel=1e-10)
    # linearity: the MSE scales with R²
    assert step_cost(a, b, g, N, Ts, K, -2.0)[0] == pytest.approx(step_cost(a, b, g, N, Ts, K, 1.0)[0] * 4, rel=1e-12)


def test_unstable_loops_cost_inf_never_nan_and_agree_with_python_control():
    Ts, N, K = 0.01, 50.0, 1000
    a, b = arx_plant(Ts, lag=0.5)
    rng = np.random.default_rng(5)
    G = np.vstack([rng.uniform([0, 0, 0], [10, 10, 1], size=(60, 3)), [[1e12, 1e12, 1e12], [0.3, 0.0, 0.0]]])
    c = StepCost(a, b, N, Ts, K)(G)
    assert not np.isnan(c).any()
    ref_unstable, ref_rho = [], []
    for kp, ki, kd in G:
        num, den = pid_transfer_function(kp, ki, kd, N, Ts)
        T = control.feedback(control.tf(num, den, dt=Ts) * control.tf(np.r_[0.0, b], np.r_[1.0, a], dt=Ts), 1)
        p = np.asarray(control.poles(T))
        if ki == 0:
            p = np.delete(p, np.argmin(np.abs(p - 1)))
        ref_unstable.append(np.abs(p).max() >= 1)
        ref_rho.append(np.abs(p).max())
    np.testing.assert_array_equal(np.isinf(c), ref_unstable)
    assert 5 < np.sum(ref_unstable) < len(G) - 5  # the draw covers both cases
    rho = spectral_radius(a, b, G[:, 0], G[:, 1], G[:, 2], N, Ts)
    np.testing.assert_array_equal(rho >= 1, ref_unstable)
    # and the value itself for the moderate gains (the 1e12 row's poles are beyond the polynomial
    # roots' accuracy): python-control's roots of the z-polynomial carry its conditioning, 1e-7
    np.testing.assert_allclose(rho[:60], np.array(ref_rho[:60]), rtol=1e-7)


@pytest.mark.parametrize("Ts, K", [(1e-3, 5000), (2e-5, 40000)])
def test_step_response_at_chosen_samples_equals_literal_loop(Ts, K):
    a, b = arx_plant(Ts, lag=0.1)
    step = K // 300
    idx = np.arange(300) * step
    from flexid.control.loops import step_responses_at

    for g in [(2.0, 1.0, 0.1), (1.0, 0.0, 0.2)]:
        y, u, _ = literal_loop(a, b, *g, 100.0, Ts, np.full(K, 0.5), dtype=np.longdouble)
        sy, su = step_responses_at(a, b, [g], 100.0, Ts, step, 300, 0.5)
        # powers of F in the E = F − I form: agrees with the long-double loop to rounding
        np.testing.assert_allclose(sy[0], y[idx].astype(float), atol=1e-10)
        np.testing.assert_allclose(su[0], u[idx].astype(float), atol=1e-10 * np.abs(u).max().astype(float))


def test_step_responses_of_a_population_equal_literal_loops():
    """The batched picked-sample responses (tune's /step history) of several gain vectors at once,
    against the long-double literal loop of each: the same tolerance as one at a time (rounding)."""
    from flexid.control.loops import step_responses_at

    Ts, K = 1e-3, 5000
    a, b = arx_plant(Ts, lag=0.1)
    step = K // 250
    idx = np.arange(250) * step
    G = np.array([(2.0, 1.0, 0.1), (1.0, 0.0, 0.2), (0.5, 3.0, 0.0), (4.0, 2.0, 0.05)])
    Y, U = step_responses_at(a, b, G, 100.0, Ts, step, 250, 0.5)
    assert Y.shape == U.shape == (4, 250)
    for i, g in enumerate(G):
        y, u, _ = literal_loop(a, b, *g, 100.0, Ts, np.full(K, 0.5), dtype=np.longdouble)
        np.testing.assert_allclose(Y[i], y[idx].astype(float), atol=1e-10)
        np.testing.assert_allclose(U[i], u[idx].astype(float), atol=1e-10 * np.abs(u).max().astype(float))


def test_shaped_step_responses_of_a_population_equal_literal_loops_with_the_shaped_reference():
    """tune's /step history with tune.shaper: the batched responses to the shaped step, against the
    long-double literal loop of each gain vector fed with r_k = R Σ_{n_i ≤ k} A_i (ZVD × ZV, split
    impulses). Same tolerance as the unshaped batch: the literal loop sums in another order and the
    shaper's FFT convolution adds ≤ 1e-15 of max |y| per impulse (docs/shaping.md)."""
    from flexid.control.loops import step_responses_at
    from flexid.control.shaping import design_shaper

    Ts, K = 1e-3, 3000
    a, b = arx_plant(Ts, lag=0.1)
    shaper = design_shaper(["zvd", "zv"], [3.1, 11.0], [0.02, 0.01]).on_grid(Ts, "split")
    step = K // 150
    idx = np.arange(150) * step
    G = np.array([(2.0, 1.0, 0.1), (1.0, 0.0, 0.2), (0.5, 3.0, 0.0), (4.0, 2.0, 0.05)])
    Y, U = step_responses_at(a, b, G, 100.0, Ts, step, 150, 0.5, shaper=shaper)
    assert Y.shape == U.shape == (4, 150)
    r = 0.5 * shaper.step_levels(K)
    assert r[idx[3]] < 0.5 == r[-1]  # the shaped step is still rising at the 4th picked sample
    for i, g in enumerate(G):
        y, u, _ = literal_loop(a, b, *g, 100.0, Ts, r, dtype=np.longdouble)
        np.testing.assert_allclose(Y[i], y[idx].astype(float), atol=1e-10)
        np.testing.assert_allclose(U[i], u[idx].astype(float), atol=1e-10 * np.abs(u).max().astype(float))


# the order-4 ARX model identify picked for configs/paper.yaml (20 µs): two poles near z = 1, a
# resonance at z ≈ −0.7 (δ-eigenvalues from ~1 to ~8e4 1/s), and one pole just outside the unit circle
PAPER_A = [-0.9973011015009206, -0.4987174398896853, -0.000707647120682013, 0.496726068668513]
PAPER_B = [-1.1048988601836679e-07, 4.172387706507176e-10, 4.126043494129049e-10, 1.6518181811070435e-07]


def test_stiff_paper_model_simulation_and_cost_match_long_double_loop():
    Ts, N, K = 2e-5, 100.0, 40000
    g = (10.0, 10.0, 1.0)
    y, u, e = literal_loop(PAPER_A, PAPER_B, *g, N, Ts, np.ones(K), dtype=np.longdouble)
    Y, U = step_responses_at(PAPER_A, PAPER_B, [g], N, Ts, 1, K)  # tune's δ-loop, every sample
    # the δ-loop matches to ~1e-14 (the float64 literal loop: ~2e-12)
    np.testing.assert_allclose(Y[0], y.astype(float), atol=1e-10)
    np.testing.assert_allclose(U[0], u.astype(float), atol=1e-10 * float(np.abs(u).max()))
    # evaluate's loop (regressor coordinates, block-lifted by 16): 1.2e-10 measured, its slowest poles
    # 3e-5 from z = 1 (time constant ~0.7 s = 35 000 samples) accumulating the rounding of the steps
    out = simulate_fd_loop(build_arx_loop(PAPER_A, PAPER_B, kp=g[0], ki=g[1], kd=g[2], N=N, Ts=Ts), np.ones(K))
    np.testing.assert_allclose(out.y, y.astype(float), atol=1e-9)
    np.testing.assert_allclose(out.u, u.astype(float), atol=1e-9 * float(np.abs(u).max()))
    c = step_cost(PAPER_A, PAPER_B, np.array([g]), N, Ts, K)[0]
    assert c == pytest.approx(float(np.mean(e**2)), rel=1e-9)
