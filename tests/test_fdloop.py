"""The FD beam in closed loop with the PID, against straightforward re-implementations.

References: a sample-by-sample loop written here (PID difference equations of eq. 24, the beam
stepped at its own Δt with the torque held), the beam's own modal simulation
(:meth:`flexid.beam.FDModel.simulate`) replaying the loop's torque, and eq. 24 filtered term by
term with scipy.signal.lfilter.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from flexid.control.loops import build_arx_loop, build_fd_loop, simulate_fd_loop
from flexid.control.lti import (
    simulate_lti,
    state_space_frequency_response,
    zoh_discretise,
)
from flexid.control.pid import Notch, PIDStructure, controller_state_space
from flexid.plant.beam import BeamProperties, build_fd_model
from tests.references import _notch_quadratic, closed_loop_radius, zoh_hold

# the paper's aluminium beam, coarse (6 sections) so that the straightforward loop is quick
E, W, TH, RHO, L = 71e9, 0.019008, 0.0032004, 2710.0, 0.9
PROPS = BeamProperties(L, E * W * TH**3 / 12, RHO * W * TH, 5.8598e-4)
DT, HOLD = 1e-4, 10  # FD step and hold: controller at 1 ms
U_SCALE, Y_SCALE = 0.3, 0.6  # N m and m per normalised unit
N_FILT = 10.0


@pytest.fixture(scope="module")
def beam():
    return build_fd_model(PROPS, 6, DT, damping_ratio=0.02)


def _loop(beam, kp, ki, kd):
    ss = beam.state_space()
    return build_fd_loop(
        ss.A, ss.B, ss.C, fd_time_step=DT, hold=HOLD, kp=kp, ki=ki, kd=kd, N=N_FILT, u_scale=U_SCALE, y_scale=Y_SCALE
    )


def test_simulate_lti_equals_recursion():
    rng = np.random.default_rng(3)
    n, q, p, K = 7, 2, 3, 1037  # K not a multiple of the block
    A = rng.standard_normal((n, n))
    A *= 0.97 / np.max(np.abs(np.linalg.eigvals(A)))
    B, C, D = rng.standard_normal((n, q)), rng.standard_normal((p, n)), rng.standard_normal((p, q))
    U = rng.standard_normal((K, q))
    x = np.zeros(n)
    Y = np.empty((K, p))
    for j in range(K):
        Y[j] = C @ x + D @ U[j]
        x = A @ x + B @ U[j]
    for block in (1, 16, 64, 5000):
        # same arithmetic reordered: agreement to rounding, scaled by the response size
        np.testing.assert_allclose(simulate_lti(A, B, C, D, U, block=block), Y, rtol=0, atol=1e-11 * np.abs(Y).max())


def _error_realisation(kp, ki, kd, N, Ts):
    """eq. 24's realisation with e = r − y as the input: its reference column (the measurement's is −it)."""
    M = controller_state_space(PIDStructure(N, Ts), [[kp, ki, kd]])
    return M.A[0], M.B[0, :, 0], M.C[0], float(M.D[0, 0])


def test_controller_state_space_is_eq_24():
    kp, ki, kd, N, Ts = 2.0, 0.7, 0.3, 20.0, 1e-3
    Ac, Bc, Cc, Dc = _error_realisation(kp, ki, kd, N, Ts)
    e = np.random.default_rng(0).standard_normal(400)
    # eq. 24 term by term in z^-1: Kp + Ki Ts z^-1/(1 - z^-1) + Kd N (1 - z^-1)/(1 - (1 - N Ts) z^-1)
    ref = kp * e + lfilter([0, ki * Ts], [1, -1], e) + lfilter([kd * N, -kd * N], [1, -(1 - N * Ts)], e)
    u = simulate_lti(Ac, Bc[:, None], Cc[None, :], np.array([[Dc]]), e)[:, 0]
    # identical filters, different arithmetic order: rounding only
    np.testing.assert_allclose(u, ref, rtol=0, atol=1e-10 * np.abs(ref).max())


def test_zoh_discretisation_is_k_fd_steps(beam):
    ss = beam.state_space()
    Ad, Bd, _, _ = zoh_discretise(ss.A, ss.B, HOLD)
    x = np.random.default_rng(1).standard_normal(ss.A.shape[0]) * 1e-3
    y = x.copy()
    for _ in range(HOLD):
        y = ss.A @ y + ss.B * 0.2
    np.testing.assert_allclose(Ad @ x + Bd * 0.2, y, rtol=0, atol=1e-12 * np.abs(y).max())


def _straightforward(beam, kp, ki, kd, r, d, hold=HOLD, two_dof=False, b=1.0, notch=None):
    """Per-sample loop: measure, notch, PID difference equations, hold the torque for ``hold`` FD steps.

    The PID of eq. 24 (derivative on the error) or, with ``two_dof``, ``u = Kp (b r − y) + I − D``
    with the derivative on the measurement; ``notch = (f0, ζz, ζp)`` filters the measurement
    first, ``y_f = g (y + c1 y(−1) + c2 y(−2)) − d1 y_f(−1) − d2 y_f(−2)`` (docs/contract.md §4).
    Returns the controller-sample signals and ``defl_fine``, the tip deflection at every FD step.
    """
    ss = beam.state_space()
    Ts = hold * DT
    p = 1 - N_FILT * Ts
    if notch is not None:
        c1, c2 = _notch_quadratic(notch[0], notch[1], Ts)
        d1, d2 = _notch_quadratic(notch[0], notch[2], Ts)
        g = (1.0 + d1 + d2) / (1.0 + c1 + c2)
    x = np.zeros(ss.A.shape[0])
    integ = 0.0  # Ki Ts Σ e (forward Euler)
    x_prev = 0.0  # the derivative's previous input
    ud_prev = 0.0
    ym = [0.0, 0.0]  # y(−1), y(−2)
    yfm = [0.0, 0.0]  # y_f(−1), y_f(−2)
    out = {name: [] for name in ("y", "u", "torque", "hub_angle", "tip_displacement", "tip_deflection", "defl_fine")}
    for j in range(r.size):
        yn = ss.C[1] @ x / Y_SCALE
        yf = yn if notch is None else g * (yn + c1 * ym[0] + c2 * ym[1]) - d1 * yfm[0] - d2 * yfm[1]
        ym, yfm = [yn, ym[0]], [yf, yfm[0]]
        e = r[j] - yf
        xd = -yf if two_dof else e
        # derivative filter of eq. 24: u_D = p u_D(-1) + Kd N (x - x(-1))
        ud = p * ud_prev + kd * N_FILT * (xd - x_prev)
        u = kp * ((b * r[j] - yf) if two_dof else e) + integ + ud
        integ += ki * Ts * e
        x_prev, ud_prev = xd, ud
        tau = U_SCALE * (u + d[j])
        for name, v in zip(("y", "u", "torque", "hub_angle", "tip_displacement", "tip_deflection"),
                           (yn, u, tau, ss.C[0] @ x, ss.C[1] @ x, ss.C[2] @ x)):
            out[name].append(v)
        for _ in range(hold):
            out["defl_fine"].append(ss.C[2] @ x)
            x = ss.A @ x + ss.B * tau
    return {name: np.array(v) for name, v in out.items()}


def test_closed_loop_equals_straightforward_loop(beam):
    K = 600
    r = np.ones(K)
    d = 0.3 * np.sin(np.arange(K) * 0.02)
    kp, ki, kd = 2.0, 1.0, 0.5
    ref = _straightforward(beam, kp, ki, kd, r, d)
    y, tq, defl = ref["y"], ref["torque"], ref["defl_fine"]
    resp = simulate_fd_loop(_loop(beam, kp, ki, kd), r, d, fine=True)
    # exact LTI reformulation of the same recursion: agreement to rounding
    np.testing.assert_allclose(resp.y, y, rtol=0, atol=1e-10)
    np.testing.assert_allclose(resp.torque, tq, rtol=0, atol=1e-10)
    np.testing.assert_allclose(resp.tip_deflection_fine, defl, rtol=0, atol=1e-12)
    np.testing.assert_allclose(resp.tip_deflection, defl[::HOLD], rtol=0, atol=1e-12)


@pytest.mark.parametrize("hold", [1, HOLD])
@pytest.mark.parametrize("controller, gains, notch", [
    ("pid", (2.0, 1.0, 0.5, 1.0), None),
    ("pid", (1.2, 0.0, 0.3, 1.0), (12.7, 0.05, 0.5)),  # Ki = 0: the idle integrator parked
    ("pid2dof", (2.0, 1.0, 0.5, 0.6), None),
    ("pid2dof", (2.0, 1.0, 0.5, 0.6), (12.7, 0.05, 0.5)),  # notch near the first mode (12.7 Hz)
])
def test_every_structure_equals_straightforward_loop(beam, hold, controller, gains, notch):
    """Both PID forms, with and without the notch, the hold 1 and 10: every output of the loop, its
    poles (a loop matrix built in tests/references.py around tests' own ZOH) and its DC gain."""
    K = 3000 if hold == 1 else 600
    r = np.ones(K)
    d = 0.3 * np.sin(np.arange(K) * 0.02 * hold)
    kp, ki, kd, bw = gains
    Ts = hold * DT
    nt = None if notch is None else Notch(*notch, Ts)
    ss = beam.state_space()
    loop = build_fd_loop(ss.A, ss.B, ss.C, fd_time_step=DT, hold=hold, kp=kp, ki=ki, kd=kd, N=N_FILT, u_scale=U_SCALE,
                         y_scale=Y_SCALE, structure=PIDStructure.named(controller, N_FILT, Ts, nt), setpoint_weight=bw)
    ref = _straightforward(beam, kp, ki, kd, r, d, hold, controller == "pid2dof", bw, notch)
    resp = simulate_fd_loop(loop, r, d, fine=True)
    # the same recursion, reordered (ZOH matrix powers, block lifting): rounding, 1e-10 of each signal's peak
    for name in ("y", "u", "torque", "hub_angle", "tip_displacement", "tip_deflection"):
        np.testing.assert_allclose(getattr(resp, name), ref[name], rtol=0, atol=1e-10 * np.abs(ref[name]).max())
    np.testing.assert_allclose(resp.tip_deflection_fine, ref["defl_fine"], rtol=0,
                               atol=1e-10 * np.abs(ref["defl_fine"]).max())
    Ad, Bd = zoh_hold(ss.A, ss.B, hold)
    two_dof = controller == "pid2dof"
    rho = closed_loop_radius(Ad, U_SCALE * Bd, ss.C[1] / Y_SCALE, [gains], N_FILT, Ts, two_dof, notch)[0]
    # hold 1: ≤ 2.4e-14 apart; hold 10: 2.7e-12, the two A¹⁰ (repeated products, one power of the augmented
    # matrix) rounding differently and the slowest pole pair (|z| ≈ 0.9994, the rigid body's) sensitive to that
    assert rho < 1.0 and loop.spectral_radius == pytest.approx(rho, abs=1e-10)
    # DC gain r -> y: 1 (integral action, or Kp e = 0 without it: the beam is a free rigid body, no torque at rest)
    assert loop.dc_gain("y") == pytest.approx(1.0, abs=1e-9)
    assert loop.dc_gain("tip_displacement") == pytest.approx(Y_SCALE, rel=1e-9)


def test_closed_loop_torque_replayed_through_modal_beam(beam):
    # engineer A's modal lfilter simulation of the same beam, fed the loop's held torque,
    # must reproduce the tip the loop saw (two independent evaluations of the FD scheme)
    K = 500
    resp = simulate_fd_loop(_loop(beam, 2.0, 1.0, 0.5), np.ones(K), fine=True)
    open_loop = beam.simulate(np.repeat(resp.torque, HOLD))
    np.testing.assert_allclose(open_loop.tip_displacement[::HOLD], resp.tip_displacement, rtol=0, atol=1e-11)
    np.testing.assert_allclose(open_loop.tip_deflection, resp.tip_deflection_fine, rtol=0, atol=1e-11)


def test_zero_gains_nothing_moves(beam):
    resp = simulate_fd_loop(_loop(beam, 0.0, 0.0, 0.0), np.ones(300), fine=True)
    for sig in (resp.y, resp.u, resp.torque, resp.tip_displacement, resp.tip_deflection_fine, resp.hub_angle):
        assert np.all(sig == 0.0)


def test_stabilising_pid_reaches_reference_in_metres(beam):
    kp, ki, kd = 2.0, 1.0, 0.5
    loop = _loop(beam, kp, ki, kd)
    assert loop.spectral_radius < 1.0
    # integral action: the DC gain r -> y is exactly 1 (the integrator state's row forces e = 0)
    assert loop.dc_gain("y") == pytest.approx(1.0, abs=1e-9)
    assert loop.dc_gain("tip_displacement") == pytest.approx(Y_SCALE, rel=1e-9)
    r = 0.5
    resp = simulate_fd_loop(loop, np.full(60000, r))  # 60 s at 1 ms
    # slowest closed-loop pole |z| = spectral radius: after 60 s the remaining transient is
    # rho^60000 ~ 1e-9 relative, so 1e-6 m is a loose bound
    assert resp.tip_displacement[-1] == pytest.approx(r * Y_SCALE, abs=1e-6)
    assert abs(resp.tip_deflection[-1]) < 1e-6  # at rest the beam is straight
    assert resp.torque[-1] == pytest.approx(0.0, abs=1e-6)  # no torque holds a free rigid body


def test_state_space_frequency_response_matches_solve(beam):
    ss = beam.state_space()
    Ad, Bd, _, _ = zoh_discretise(ss.A, ss.B, HOLD)
    z = np.exp(1j * np.array([0.01, 0.3, 1.0, 2.0, 3.1]))
    direct = np.array([ss.C[1] @ np.linalg.solve(zi * np.eye(Ad.shape[0]) - Ad, Bd) for zi in z])
    got = state_space_frequency_response(Ad, Bd, ss.C[1], z)
    # both are backward-stable solves of the same system
    np.testing.assert_allclose(got, direct, rtol=1e-7)


def test_fd_plant_frequency_response_is_rigid_body_at_low_frequency(beam):
    # closed-form physics: well below the first mode the tip follows the rigid rotation,
    # y = L θ with J θ'' = τ, so |G(jω)| = L / (J ω²). J is the discretised beam's rotary inertia
    # q_rᵀ M q_r for the rigid mode q_r = [1, x_1..x_n] with the lumped (trapezoidal) masses: with
    # 6 sections it is 1.4 % above the continuum I_h + ρA L³/3 (73 vs 72 ρA Δx³), an O(Δx²) effect.
    ss = beam.state_space()
    Ad, Bd, _, _ = zoh_discretise(ss.A, ss.B, HOLD)
    G = state_space_frequency_response(Ad, Bd, ss.C[1])
    Ts = HOLD * DT
    q = np.concatenate([[1.0], np.arange(1, beam.sections + 1) * beam.dx])
    J = float(q @ (beam.mass * q))
    assert J == pytest.approx(PROPS.rigid_body_inertia, rel=0.02)
    for w in (0.2, 1.0):
        g = G(np.exp(1j * w * Ts))[0]
        # the beam's quasi-static bending under the rigid acceleration adds a term of relative
        # size ~(ω/ω1)² < 1e-3 here, and the ZOH one of (ωTs)²; 2e-3 bounds both
        assert abs(g) == pytest.approx(L / (J * w * w), rel=2e-3)
        assert g.real < 0  # a double integrator: phase ≈ -180°


def test_arx_loop_is_the_difference_equation():
    # the PID around an ARX(3,3) model, written out sample by sample (nk = 1, v = u + d)
    a = np.array([-2.6, 2.27, -0.668])  # open-loop poles 0.965 and 0.817 ± 0.155j
    b = np.array([0.01, 0.02, -0.005])
    kp, ki, kd, N, Ts, us = 1.5, 0.8, 0.2, 20.0, 1e-2, 0.3
    K = 700
    r = np.ones(K)
    d = 0.2 * np.sin(0.05 * np.arange(K))
    y = np.zeros(K)
    v = np.zeros(K)
    tq = np.zeros(K)
    p = 1 - N * Ts
    integ = ud = e_prev = 0.0
    for k in range(K):
        y[k] = -sum(a[i] * y[k - 1 - i] for i in range(3) if k > i) + sum(b[i] * v[k - 1 - i] for i in range(3) if k > i)
        e = r[k] - y[k]
        ud = p * ud + kd * N * (e - e_prev)
        u = kp * e + integ + ud
        integ += ki * Ts * e
        e_prev = e
        v[k] = u + d[k]
        tq[k] = us * v[k]
    resp = simulate_fd_loop(build_arx_loop(a, b, kp=kp, ki=ki, kd=kd, N=N, Ts=Ts, u_scale=us), r, d)
    # the same recursion, reordered by the block lifting: rounding only
    np.testing.assert_allclose(resp.y, y, rtol=0, atol=1e-11 * np.abs(y).max())
    np.testing.assert_allclose(resp.torque, tq, rtol=0, atol=1e-11 * np.abs(tq).max())


def test_fd_loop_margins_agree_with_python_control(beam):
    import warnings

    import control

    from flexid.control.metrics import stability_margins
    from flexid.control.pid import pid_transfer_function

    ss = beam.state_space()
    Ts = HOLD * DT
    Ad, Bd, _, _ = zoh_discretise(ss.A, ss.B, HOLD)
    num, den = pid_transfer_function(2.0, 1.0, 0.5, N_FILT, Ts)
    G = state_space_frequency_response(Ad, Bd, ss.C[1])

    def L(z):
        return G(z) * U_SCALE / Y_SCALE * np.polyval(num[::-1], 1 / z) / np.polyval(den[::-1], 1 / z)

    ours = stability_margins(L, Ts)
    # python-control evaluates the same loop from its own state-space and transfer-function
    # objects on a dense grid and refines the crossings (its 'frd' path)
    P = control.ss(Ad, Bd.reshape(-1, 1), (ss.C[1] * U_SCALE / Y_SCALE).reshape(1, -1), 0, Ts)
    Cz = control.tf(list(num), list(den), Ts)  # equal-length z^-1 and z coefficient lists coincide
    w = np.geomspace(1e-4 * np.pi / Ts, np.pi / Ts, 8000)[:-1]
    Lr = control.frequency_response(P, w).complex.ravel() * control.frequency_response(Cz, w).complex.ravel()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, sm, wpc, wgc, _ = control.stability_margins((np.abs(Lr), np.angle(Lr, deg=True), w))
    # both refine crossings of smooth data (measured agreement here ~1e-11); 1e-6 allows for the
    # spline interpolation python-control puts between its 8 000 grid points
    assert ours.gain_margin == pytest.approx(gm, rel=1e-6)
    assert ours.phase_margin_deg == pytest.approx(pm, rel=1e-6, abs=1e-6)
    assert ours.phase_crossover_hz == pytest.approx(wpc / (2 * np.pi), rel=1e-6)
    assert ours.gain_crossover_hz == pytest.approx(wgc / (2 * np.pi), rel=1e-6)
    # stability margin: ours is a grid minimum (20 000 points), theirs a refined minimum
    assert ours.stability_margin == pytest.approx(sm, rel=1e-3)


def test_pd_without_integrator_has_no_spurious_pole_at_one():
    # Ki = 0: eq. 24 reduces to PD with the derivative filter; its realisation must not carry a
    # marginal integrator pole (which would flag every PD loop "unstable")
    Ts, N = 1e-3, 10.0
    Ac, Bc, Cc, Dc = _error_realisation(2.0, 0.0, 0.1, N, Ts)
    assert np.max(np.abs(np.linalg.eigvals(Ac))) < 1.0
    # same transfer function as eq. 24 with Ki = 0, checked at a few points of the unit circle
    for z in np.exp(1j * np.array([0.3, 1.0, 2.5])):
        ss = Cc @ np.linalg.solve(z * np.eye(2) - Ac, Bc) + Dc
        eq24 = 2.0 + 0.1 * N / (1 + N * Ts / (z - 1))
        assert abs(ss - eq24) < 1e-12 * abs(eq24)  # rounding only
