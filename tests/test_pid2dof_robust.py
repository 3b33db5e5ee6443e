"""The 2-DOF PID and the constrained, robust tuning (issue: a controller that holds on the beam).

References are independent of the code under test: a literal per-sample loop of the 2-DOF law
(docs/contract.md §4), python-control (step_info, stability_margins, frequency response), per-plant costs
computed one loop at a time by the evaluate stage's simulator, and a brute-force grid optimum.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy.signal import cont2discrete

from flexid.control.cost import loop_cost
from flexid.control.loops import build_arx_loop, simulate_fd_loop, step_responses_at
from flexid.control.pid import PIDStructure, pid_polynomials
from flexid.control.robust import RobustCost, batch_margins, model_plant, rank_value
from flexid.optim import OPTIMIZERS

TS = 0.01


def _arx(w=2 * np.pi * 0.7, zeta=0.2, Ts=TS):
    num, den, _ = cont2discrete(([w * w], [1.0, 2 * zeta * w, w * w]), Ts, "zoh")
    return den[1:], np.ravel(num)[1:]


def _integrating_arx(Ts=TS):
    """A double integrator with a lightly damped mode (a beam-like plant), ZOH at Ts."""
    w = 2 * np.pi * 3.0
    sys = control.tf([1.0, 0.1, w * w], [1.0, 0.0, 0.0]) * control.tf([1.0], [1.0, 2 * 0.05 * w, w * w])
    d = control.sample_system(sys, Ts, "zoh")
    num, den = np.ravel(d.num[0][0]), np.ravel(d.den[0][0])
    num = num / den[0]
    den = den / den[0]
    pad = den.size - num.size
    b = np.concatenate([np.zeros(pad), num])[1:]
    return den[1:], b


def literal_loop(a, b, kp, ki, kd, N, Ts, r, d, bw=1.0, derivative_on_error=False):
    """docs/contract.md §4 written sample by sample: u = Kp(b r − y) + Ki Ts/(z−1)(r − y) − Kd N/(1 + N Ts/(z−1)) y."""
    K = len(r)
    na, nb = len(a), len(b)
    y = np.zeros(K)
    u = np.zeros(K)
    v = np.zeros(K)
    integ = 0.0
    deriv = 0.0
    p = 1.0 - N * Ts
    prev = 0.0
    for k in range(K):
        y[k] = -sum(a[i] * y[k - 1 - i] for i in range(na) if k - 1 - i >= 0) + sum(
            b[i] * v[k - 1 - i] for i in range(nb) if k - 1 - i >= 0)
        e = r[k] - y[k]
        x = e if derivative_on_error else -y[k]  # the derivative's input
        # D(z) = Kd N (z − 1)/(z − p) x: D_k = p D_{k−1} + Kd N (x_k − x_{k−1})
        deriv = p * deriv + kd * N * (x - prev)
        prev = x
        u[k] = kp * ((1.0 if derivative_on_error else bw) * r[k] - y[k]) + integ + deriv
        integ += ki * Ts * e
        v[k] = u[k] + d[k]
    return y, u


@pytest.mark.parametrize("gains", [(1.2, 0.8, 0.05, 0.4), (0.5, 2.0, 0.2, 0.0), (3.0, 0.0, 0.1, 1.3)])
def test_pid2dof_equals_literal_loop(gains):
    a, b = _arx()
    kp, ki, kd, bw = gains
    N, K = 20.0, 600
    r = np.ones(K)
    d = np.where(np.arange(K) >= 300, 0.3, 0.0)
    y_ref, u_ref = literal_loop(a, b, kp, ki, kd, N, TS, r, d, bw)
    s = PIDStructure(N, TS, two_dof=True)
    scale = max(np.abs(y_ref).max(), 1.0)
    loop = build_arx_loop(a, b, kp=kp, ki=ki, kd=kd, N=N, Ts=TS, structure=s, setpoint_weight=bw)
    resp = simulate_fd_loop(loop, r, d)  # the regressor realisation (evaluate stage)
    assert np.max(np.abs(resp.y - y_ref)) <= 1e-12 * scale
    assert np.max(np.abs(resp.u - u_ref)) <= 1e-12 * max(np.abs(u_ref).max(), 1.0)
    # the tuning simulator (step with r = 1; load with r = 0), the same law
    rc = RobustCost([model_plant(a, b, 1, TS, 1.0)], s, K, 1.0, "iae", load_amplitude=0.3, load_weight=1.0)
    sim = rc.simulate([[kp, ki, kd, bw]])
    y_step, u_step = literal_loop(a, b, kp, ki, kd, N, TS, r, np.zeros(K), bw)
    y_load, _ = literal_loop(a, b, kp, ki, kd, N, TS, np.zeros(K), np.full(K, 0.3), bw)
    assert np.max(np.abs(sim["y_step"][0, 0] - y_step)) <= 1e-12 * scale
    Y, U = step_responses_at(a, b, [[kp, ki, kd, bw]], N, TS, 1, K, structure=s)  # the δ-realisation (tune's plots)
    assert np.max(np.abs(Y[0] - y_step)) <= 1e-12 * scale
    assert np.max(np.abs(U[0] - u_step)) <= 1e-12 * max(np.abs(u_step).max(), 1.0)
    assert np.max(np.abs(sim["y_load"][0, 0] - y_load)) <= 1e-12 * max(np.abs(y_load).max(), 1.0)


def test_b1_with_derivative_on_error_is_eq24():
    a, b = _arx()
    kp, ki, kd, N, K = 1.1, 0.9, 0.07, 30.0, 500
    r = np.ones(K)
    d = np.zeros(K)
    y_ref, u_ref = literal_loop(a, b, kp, ki, kd, N, TS, r, d, derivative_on_error=True)
    out = simulate_fd_loop(build_arx_loop(a, b, kp=kp, ki=ki, kd=kd, N=N, Ts=TS), r, d)  # eq. 24, evaluate's loop
    assert np.max(np.abs(out.y - y_ref)) <= 1e-12 * np.abs(y_ref).max()
    assert np.max(np.abs(out.u - u_ref)) <= 1e-12 * np.abs(u_ref).max()
    # eq. 24's C(z) in closed form against the structure's feedback response and polynomials
    z = np.exp(1j * np.linspace(0.01, 3.0, 50))
    C = kp + ki * TS / (z - 1) + kd * N / (1 + N * TS / (z - 1))
    for two_dof in (False, True):
        s = PIDStructure(N, TS, two_dof)
        got = s.feedback_response([[kp, ki, kd] + ([0.3] if two_dof else [])], z)[0]
        assert np.max(np.abs(got - C) / np.abs(C)) <= 1e-12
    num, den = pid_polynomials(kp, ki, kd, N, TS)
    zi = 1 / z
    assert np.max(np.abs(np.polyval(num[::-1], zi) / np.polyval(den[::-1], zi) - C) / np.abs(C)) <= 1e-12


LOOPS = [(0.8, 0.5, 0.02, 0.6), (2.0, 1.0, 0.1, 1.0), (1.5, 0.8, 0.0, 0.2)]


@pytest.mark.parametrize("gains", LOOPS)
def test_constraint_values_against_python_control(gains):
    a, b = _arx()
    N = 20.0
    s = PIDStructure(N, TS, two_dof=True)
    K = 1500
    rc = RobustCost([model_plant(a, b, 1, TS, 0.5)], s, K, 1.0, "iae",
                    constraints={"overshoot_percent": 100.0, "settling_time": 100.0, "peak_torque": 100.0,
                                 "sensitivity_peak": 100.0, "gain_margin_db": -100.0, "phase_margin_deg": -180.0})
    ev = rc.evaluate([gains])
    assert ev.stable.all()
    G = control.tf(np.concatenate([[0.0], b]), np.concatenate([[1.0], a]), TS)
    kp, ki, kd, bw = gains
    z = control.tf([1, 0], [1], TS)
    Cfb = kp + ki * TS / (z - 1) + kd * N * (z - 1) / (z - (1 - N * TS))
    Cff = bw * kp + ki * TS / (z - 1)
    # state space, no pole-zero cancellation: y/r = Cff G/(1 + Cfb G), u/r = Cff/(1 + Cfb G)
    S_u = control.feedback(control.ss([], [], [], [[1.0]], TS), control.ss(G) * control.ss(Cfb))
    T = control.ss(G) * S_u * control.ss(Cff)
    t = np.arange(K) * TS
    _, y = control.step_response(T, T=t)
    info = control.step_info(np.ravel(y), T=t, yfinal=1.0, SettlingTimeThreshold=0.02)
    # overshoot: same final value (1, integral action) and the same samples
    assert ev.metrics["overshoot_percent"][0, 0] == pytest.approx(info["Overshoot"], rel=1e-6, abs=1e-6)
    # settling: python-control reports the first sample of the final stay in the band, flexid
    # interpolates the exit between samples (MATLAB): they differ by less than one sample
    assert abs(ev.metrics["settling_time"][0, 0] - info["SettlingTime"]) <= TS
    # peak torque: python-control's step of the r → u transfer function times u_scale
    U = S_u * control.ss(Cff)
    _, u = control.step_response(U, T=np.arange(K) * TS)
    assert ev.metrics["peak_torque"][0, 0] == pytest.approx(0.5 * np.max(np.abs(u)), rel=1e-9)
    # Ms from python-control's frequency response on a dense grid; margins from stability_margins
    w = np.linspace(1e-3, np.pi / TS, 400_000)
    L = Cfb * G
    resp = control.frequency_response(L, w)
    Lw = np.ravel(resp.complex)
    # the tuning grid (3000 log points + local points at resonances) finds the peak to ~1e-4 (measured 9e-5)
    assert ev.metrics["sensitivity_peak"][0, 0] == pytest.approx(np.max(1 / np.abs(1 + Lw)), rel=5e-4)
    gm, pm, *_ = control.stability_margins(L)
    if np.isfinite(gm):
        assert ev.metrics["gain_margin_db"][0, 0] == pytest.approx(20 * np.log10(gm), abs=0.05)
    assert ev.metrics["phase_margin_deg"][0, 0] == pytest.approx(pm, abs=0.1)


def test_margins_on_a_direct_grid():
    """batch_margins on an analytic loop L = k/(z(z − 0.5)) against python-control."""
    Ts = 1.0
    w = np.geomspace(1e-3, np.pi, 20000)
    zz = np.exp(1j * w)
    for k in (0.2, 0.4):
        L = k / (zz * (zz - 0.5))
        got = batch_margins(L[None, :])
        sys = control.tf([k], [1, -0.5, 0], Ts)
        gm, pm, *_ = control.stability_margins(sys)
        assert got["gain_margin_db"][0] == pytest.approx(20 * np.log10(gm), abs=1e-3)
        if np.isfinite(pm):
            assert got["phase_margin_deg"][0] == pytest.approx(pm, abs=1e-2)


def test_worst_plant_cost_is_the_max_of_per_plant_costs():
    plants = [model_plant(*_arx(zeta=z), 1, TS, 1.0) for z in (0.1, 0.3, 0.6)]
    s = PIDStructure(20.0, TS, two_dof=True)
    K, amp, wgt = 800, 0.2, 0.7
    G = np.array([[1.0, 0.6, 0.05, 0.5], [2.5, 1.5, 0.1, 0.8], [0.3, 0.1, 0.0, 1.0]])
    rc = RobustCost(plants, s, K, 1.0, "itae", load_amplitude=amp, load_weight=wgt)
    ev = rc.evaluate(G)
    for j, g in enumerate(G):
        costs = []
        for zeta in (0.1, 0.3, 0.6):
            a, b = _arx(zeta=zeta)
            loop = build_arx_loop(a, b, kp=g[0], ki=g[1], kd=g[2], N=20.0, Ts=TS, structure=s, setpoint_weight=g[3])
            step = simulate_fd_loop(loop, np.ones(K))
            load = simulate_fd_loop(loop, np.zeros(K), np.full(K, amp))
            costs.append(loop_cost(1.0 - step.y, TS, "itae") + wgt * loop_cost(-load.y, TS, "iae"))
        assert ev.cost[j] == pytest.approx(max(costs), rel=1e-10)
        assert ev.plant_cost[:, j] == pytest.approx(costs, rel=1e-10)


def test_feasibility_ranking_rule():
    rng = np.random.default_rng(3)
    cost = rng.uniform(0, 1e6, 200)
    viol = np.where(rng.random(200) < 0.5, 0.0, rng.uniform(1e-9, 1e3, 200))
    v = rank_value(cost, viol, np.ones(200, bool))
    feas = viol == 0
    assert v[feas].max() < v[~feas].min()  # feasible always beats infeasible, whatever the costs
    f = np.flatnonzero(feas)
    assert np.array_equal(np.argsort(v[f], kind="stable"), np.argsort(cost[f], kind="stable"))
    i = np.flatnonzero(~feas)
    assert np.array_equal(np.argsort(v[i], kind="stable"), np.argsort(viol[i], kind="stable"))
    assert rank_value([0.1], [0.0], [False])[0] >= 2.0  # unstable ranks after every stable candidate


def _small_problem():
    a, b = _arx(zeta=0.3)
    s = PIDStructure(10.0, TS, two_dof=False)
    return RobustCost([model_plant(a, b, 1, TS, 1.0)], s, 300, 1.0, "ise",
                      constraints={"overshoot_percent": 2.0, "peak_torque": 3.0})


@pytest.fixture(scope="module")
def brute_force_optimum():
    """The small problem, its box and its constrained optimum by brute force: a 41³ grid, then a finer
    grid around its best point (returns the cost J there)."""
    rc = _small_problem()
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([3.0, 3.0, 0.2])
    axes = [np.linspace(l, h, 41) for l, h in zip(lo, hi)]
    best_x, best_v = None, np.inf
    for _ in range(2):
        X = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        v = np.concatenate([rc(X[i:i + 8000]) for i in range(0, len(X), 8000)])
        i = int(np.argmin(v))
        if v[i] < best_v:
            best_x, best_v = X[i], v[i]
        step = [(h - l) / 40 for l, h in zip(lo, hi)]
        axes = [np.linspace(max(l, c - 2 * s_), min(h, c + 2 * s_), 41) for l, h, c, s_ in zip(lo, hi, best_x, step)]
    assert best_v < 1.0  # feasible
    return rc, lo, hi, best_v / (1 - best_v)


def test_optimisers_reach_the_brute_force_constrained_optimum(brute_force_optimum):
    rc, lo, hi, j_grid = brute_force_optimum
    for name in ("ga", "pso", "de"):
        opt = OPTIMIZERS[name]
        settings = opt.settings(**({"population": 40, "generations": 80} if name in ("ga", "de")
                                   else {"particles": 40, "iterations": 80}))
        res = opt.run(rc, lo, hi, settings, np.random.default_rng(7), None)
        ev = rc.evaluate(res.x[None])
        assert ev.feasible[0], name
        assert ev.cost[0] <= 1.01 * j_grid, (name, ev.cost[0], j_grid)


DEB_GA = {"selection": "tournament", "crossover": "sbx", "mutation": "polynomial", "survival": "plus",
          "mutation_rate": 0.25}


@pytest.mark.parametrize("operators", [{"selection": "tournament"}, DEB_GA], ids=["tournament", "deb"])
@pytest.mark.parametrize("seed", [7, 8, 9])
def test_tournament_ga_reaches_the_brute_force_constrained_optimum(brute_force_optimum, seed, operators):
    """The GA with Deb's tournament selection (tune.ga.selection), alone and with SBX, polynomial mutation
    and (μ + λ) survival (configs/recommended.yaml's GA), at that config's budget (30 × 80): feasible and
    within 1 % of the grid optimum. (The paper's roulette at this budget ended 0.2-6.9 % above it on
    seeds 7-12, three of them beyond 1 %; the tournament 0.07-0.15 %; with the other three options
    0.01-0.03 % on seeds 1-10, the tournament alone 0.04-0.16 %.)"""
    rc, lo, hi, j_grid = brute_force_optimum
    opt = OPTIMIZERS["ga"]
    settings = opt.settings(population=30, generations=80, **operators)
    res = opt.run(rc, lo, hi, settings, np.random.default_rng(seed), None)
    ev = rc.evaluate(res.x[None])
    assert ev.feasible[0]
    assert ev.cost[0] <= 1.01 * j_grid, (ev.cost[0], j_grid)


def test_delay_is_taken_from_nk_not_assumed():
    """nk = 2 is the same plant as nk = 1 with a leading zero b coefficient (evaluate reads nk from result.json)."""
    a, b = _arx()
    s = PIDStructure(20.0, TS, two_dof=True)
    K = 400
    r = np.ones(K)
    d = np.where(np.arange(K) > 200, 0.2, 0.0)
    l2 = build_arx_loop(a, b, kp=1.0, ki=0.5, kd=0.05, N=20.0, Ts=TS, nk=2, structure=s, setpoint_weight=0.6)
    l1 = build_arx_loop(a, np.concatenate([[0.0], b]), kp=1.0, ki=0.5, kd=0.05, N=20.0, Ts=TS, nk=1, structure=s,
                        setpoint_weight=0.6)
    y2, y1 = simulate_fd_loop(l2, r, d).y, simulate_fd_loop(l1, r, d).y
    assert np.max(np.abs(y2 - y1)) <= 1e-13
    y_lit, _ = literal_loop(a, np.concatenate([[0.0], b]), 1.0, 0.5, 0.05, 20.0, TS, r, d, 0.6)
    assert np.max(np.abs(y2 - y_lit)) <= 1e-12 * np.abs(y_lit).max()


def test_notch_in_the_feedback_path_equals_a_literal_filter():
    """The optional notch: y_f = F(z) y as its own difference equation, in front of the 2-DOF law."""
    from flexid.control.pid import Notch

    a, b = _arx(w=2 * np.pi * 3.0, zeta=0.05)
    notch = Notch(3.0, 0.05, 0.5, TS)
    g, c1, c2, d1, d2 = notch.coefficients()
    z = np.exp(1j * 2 * np.pi * np.array([0.0, 3.0]) * TS)
    F = g * (z * z + c1 * z + c2) / (z * z + d1 * z + d2)
    assert abs(F[0] - 1.0) < 1e-12 and abs(F[1]) < 0.1  # unit DC gain, a notch at 3 Hz
    kp, ki, kd, bw, N, K = 1.0, 0.6, 0.05, 0.5, 20.0, 500
    r = np.ones(K)
    d = np.where(np.arange(K) >= 250, 0.2, 0.0)
    # literal: plant, notch, then the 2-DOF law on y_f
    y = np.zeros(K)
    v = np.zeros(K)
    yf = np.zeros(K)
    u_ref = np.zeros(K)
    integ = deriv = prev = 0.0
    p = 1 - N * TS
    for k in range(K):
        y[k] = -sum(a[i] * y[k - 1 - i] for i in range(len(a)) if k - 1 - i >= 0) + sum(
            b[i] * v[k - 1 - i] for i in range(len(b)) if k - 1 - i >= 0)
        yk1 = y[k - 1] if k >= 1 else 0.0
        yk2 = y[k - 2] if k >= 2 else 0.0
        f1 = yf[k - 1] if k >= 1 else 0.0
        f2 = yf[k - 2] if k >= 2 else 0.0
        yf[k] = g * (y[k] + c1 * yk1 + c2 * yk2) - d1 * f1 - d2 * f2
        deriv = p * deriv + kd * N * (-yf[k] - prev)
        prev = -yf[k]
        u_ref[k] = kp * (bw * r[k] - yf[k]) + integ + deriv
        integ += ki * TS * (r[k] - yf[k])
        v[k] = u_ref[k] + d[k]
    s = PIDStructure(N, TS, True, notch)
    loop = build_arx_loop(a, b, kp=kp, ki=ki, kd=kd, N=N, Ts=TS, structure=s, setpoint_weight=bw)
    out = simulate_fd_loop(loop, r, d)  # evaluate's loop
    assert np.max(np.abs(out.y - y)) <= 1e-12 * np.abs(y).max()
    assert np.max(np.abs(out.u - u_ref)) <= 1e-11 * np.abs(u_ref).max()
    # tune's δ-loop: the step response, which the literal run is until the load enters at sample 250
    Y, U = step_responses_at(a, b, [[kp, ki, kd, bw]], N, TS, 1, 250, structure=s)
    assert np.max(np.abs(Y[0] - y[:250])) <= 1e-11 * np.abs(y).max()
    assert np.max(np.abs(U[0] - u_ref[:250])) <= 1e-11 * np.abs(u_ref).max()
    rc = RobustCost([model_plant(a, b, 1, TS, 1.0)], s, K, 1.0, "iae")
    y_step = rc.simulate([[kp, ki, kd, bw]])["y_step"][0, 0]
    loop_step = simulate_fd_loop(loop, r).y
    assert np.max(np.abs(y_step - loop_step)) <= 1e-12 * np.abs(loop_step).max()
    # C_fb of the structure is eq. 24's C(z) times F(z)
    zz = np.exp(1j * np.linspace(0.01, 3.0, 40))
    C = (kp + ki * TS / (zz - 1) + kd * N / (1 + N * TS / (zz - 1))) * notch.response(zz)
    got = s.feedback_response([[kp, ki, kd, bw]], zz)[0]
    assert np.max(np.abs(got - C) / np.abs(C)) <= 1e-12


def test_ranking_orders_feasible_infeasible_unstable_and_grades_instability():
    """docs/tuning.md §11: feasible < infeasible < unstable whatever the numbers; the less unstable wins."""
    rng = np.random.default_rng(5)
    n = 300
    cost = rng.uniform(0, 1e6, n)
    viol = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(1e-9, 1e60, n))
    stable = rng.random(n) < 0.6
    excess = rng.uniform(0, 1e3, n)  # Σ max(0, ρ − 1)
    v = rank_value(cost, viol, stable, np.where(stable, 0.0, excess))
    assert np.isfinite(v).all()
    feas, infeas, unst = stable & (viol == 0), stable & (viol > 0), ~stable
    assert v[feas].max() < v[infeas].min() <= v[infeas].max() < v[unst].min()
    u = np.flatnonzero(unst)
    assert np.array_equal(np.argsort(v[u], kind="stable"), np.argsort(excess[u], kind="stable"))
    assert v[unst].min() >= 2.0 and v[unst].max() < 3.0
    # an unmeasurable instability (nan/inf spectral radius, or none given) ranks last, at 3; a non-finite
    # cost of a loop with every ρ ≤ 1 at 2
    assert rank_value([0.1, 0.1, np.inf], [0.0, 0.0, 0.0], [False, False, True], [np.nan, np.inf, 0.0]).tolist() == [3.0, 3.0, 2.0]
    assert rank_value([0.1], [0.0], [False])[0] == 3.0
    assert rank_value([0.1], [0.0], [False], [0.0])[0] == 2.0  # marginal (ρ = 1) is still above every infeasible


def _python_control_stable(a, b, kp, ki, kd, N, Ts):
    """Eq. 24 typed into python-control, in unity feedback with the ARX model B/A (nk = 1)."""
    z = control.tf([1.0, 0.0], [1.0], Ts)
    C = kp + ki * Ts / (z - 1) + kd * N / (1 + N * Ts / (z - 1))
    G = control.tf(np.concatenate([[0.0], b]), np.concatenate([[1.0], a]), Ts)
    return bool(np.max(np.abs(control.poles(control.feedback(C * G, 1)))) < 1.0)


def test_pso_moves_out_of_an_entirely_unstable_first_swarm():
    """Review: with every unstable candidate at +inf, a swarm with no stable particle never moves its bests
    and returns its first particle. Box where 0.15 % of the volume is stable (4000 uniform points),
    seed chosen so that the whole first swarm is unstable."""
    a, b = _arx(zeta=0.3)
    N = 10.0
    rc = RobustCost([model_plant(a, b, 1, TS, 1.0)], PIDStructure(N, TS, two_dof=False), 300, 1.0, "ise",
                    constraints={"overshoot_percent": 2.0, "peak_torque": 3.0})
    lo, hi = np.zeros(3), np.array([1000.0, 1000.0, 50.0])
    X = lo + (hi - lo) * np.random.default_rng(0).random((4000, 3))
    assert rc.evaluate(X).stable.all(axis=0).mean() < 0.005  # the stable region is small
    settings = OPTIMIZERS["pso"].settings(particles=20, iterations=40)
    res = OPTIMIZERS["pso"].run(rc, lo, hi, settings, np.random.default_rng(11), None)
    assert res.unstable[0] == 20  # no particle of the first swarm is stable
    assert res.cost < 2.0  # ranked stable
    assert _python_control_stable(a, b, *res.x, N, TS)
    # the same run with unstable candidates at +inf (the old rule) stays on an unstable first particle
    old = OPTIMIZERS["pso"].run(lambda G: np.where(rc(G) >= 2.0, np.inf, rc(G)), lo, hi, settings,
                                np.random.default_rng(11), None)
    assert np.isinf(old.cost) and not _python_control_stable(a, b, *old.x, N, TS)
