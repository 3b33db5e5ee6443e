"""The FD beam core against independent references.

References used here, none of them flexid's own output:
- the analytic Euler–Bernoulli frequency equation of the pinned hub-beam with hub inertia and
  tip mass (a 4×4 determinant written and solved in this file), and its textbook limits
  (clamped-free βL = 1.8751, 4.6941, 7.8548; pinned-free 3.9266, 7.0686, 10.2102);
- Newton's laws for the rigid rotation after a symmetric bang-bang pulse (τ₀T²/J_total) and
  conservation of angular momentum;
- a plain per-step ghost-node implementation of Tokhi's scheme written here from the PDE
  and the ghost-node formulas of docs/contract.md §4 (not from flexid's matrices);
- the logarithmic decrement of a damped free vibration.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from flexid.errors import ConfigError
from flexid.plant.base import OUTPUTS
from flexid.plant.beam import (
    LAMBDA_SQUARED_LIMIT,
    BeamProperties,
    UnstableTimeStepError,
    build_fd_model,
    lambda_squared,
    max_stable_time_step,
)
from flexid.plant.excitation import bang_bang_torque

# the lab beam of configs/paper.yaml: 900 x 19.008 x 3.2004 mm aluminium
L = 0.9
EI = 71e9 * 0.019008 * 0.0032004**3 / 12
RHOA = 2710 * 0.019008 * 0.0032004
IH = 5.8598e-4
J_BEAM = RHOA * L**3 / 3

CLAMPED_FREE = (1.8751, 4.6941, 7.8548)
PINNED_FREE = (3.9266, 7.0686, 10.2102)


# ----------------------------------------------------------------------------- analytic reference


def _frequency_determinant(beta: float, hub_inertia: float, payload: float) -> float:
    """det of the boundary conditions on Y = a1 cos βx + a2 sin βx + a3 cosh βx + a4 sinh βx.

    Rows: Y(0) = 0; hub −I_h ω² Y'(0) − EI Y''(0) = 0; Y''(L) = 0; tip −M_p ω² Y(L) − EI Y'''(L) = 0,
    with ω² = EI β⁴/ρA, each row divided by its power of β (and the whole by cosh βL to stay O(1)).
    """
    bl = beta * L
    c, s, ch, sh = math.cos(bl), math.sin(bl), math.cosh(bl), math.sinh(bl)
    h = hub_inertia * beta**3 / RHOA
    m = payload * beta / RHOA
    a = np.array(
        [
            [1.0, 0.0, 1.0, 0.0],
            [1.0, -h, -1.0, -h],
            [-c, -s, ch, sh],
            [m * c + s, m * s - c, m * ch + sh, m * sh + ch],
        ]
    )
    return float(np.linalg.det(a)) / ch


def analytic_beta_l(hub_inertia: float, payload: float = 0.0, count: int = 3) -> np.ndarray:
    """First ``count`` nonzero roots βL of the frequency equation (sign changes on a fine grid, then brentq)."""
    grid = np.linspace(0.05, 14.0, 6000) / L
    d = np.array([_frequency_determinant(b, hub_inertia, payload) for b in grid])
    roots = []
    for i in np.flatnonzero(np.sign(d[:-1]) != np.sign(d[1:])):
        roots.append(brentq(_frequency_determinant, grid[i], grid[i + 1], args=(hub_inertia, payload), xtol=1e-14) * L)
        if len(roots) == count:
            break
    return np.array(roots)


def analytic_hz(hub_inertia: float, payload: float = 0.0) -> np.ndarray:
    beta = analytic_beta_l(hub_inertia, payload) / L
    return beta**2 * math.sqrt(EI / RHOA) / (2 * math.pi)


def props(hub_inertia: float = IH, payload: float = 0.0) -> BeamProperties:
    return BeamProperties(length=L, flexural_rigidity=EI, mass_per_length=RHOA, hub_inertia=hub_inertia, payload_mass=payload)


def fd_hz(p: BeamProperties, sections: int) -> np.ndarray:
    # a tiny time step: only the eigenproblem matters here (it does not depend on Δt)
    return build_fd_model(p, sections, 1e-8).natural_frequencies_hz[:3]


CASES = {
    "lab": (IH, 0.0),
    "lab+payload": (IH, 0.5 * RHOA * L),  # payload half the beam's mass
    "clamped-limit": (1e6 * J_BEAM, 0.0),
    "pinned-limit": (1e-8 * J_BEAM, 0.0),
    "pinned-limit+payload": (1e-8 * J_BEAM, 0.3 * RHOA * L),
}


def test_analytic_solver_reproduces_textbook_limits():
    # The reference itself must be right: its limits are the tabulated roots (given to 5 digits,
    # hence 1e-4 absolute); I_h = 1e6 J_beam and 1e-8 J_beam are far enough into each limit.
    assert analytic_beta_l(1e6 * J_BEAM) == pytest.approx(CLAMPED_FREE, abs=1e-4)
    assert analytic_beta_l(1e-8 * J_BEAM) == pytest.approx(PINNED_FREE, abs=1e-4)
    # and a payload lowers every frequency (Rayleigh: more kinetic energy, same strain energy)
    assert np.all(analytic_beta_l(IH, 0.1) < analytic_beta_l(IH, 0.0))


@pytest.mark.parametrize("case", list(CASES))
def test_frequencies_against_analytic(case):
    ih, mp = CASES[case]
    exact = analytic_hz(ih, mp)
    rel20 = fd_hz(props(ih, mp), 20) / exact - 1
    rel80 = fd_hz(props(ih, mp), 80) / exact - 1
    # 20 sections: modes 1 and 2 within 2 %. Mode 3 within 3 %: the interior five-point stencil
    # alone lowers a wave of wavenumber β by (βΔx)²/12 (dispersion of Tokhi's scheme), which for
    # mode 3 at 20 sections is 1.3 % (clamped-free) to 2.2 % (pinned-free, βΔx = 0.51); the
    # boundary rows add ≤ 0.9 %. docs/beam_fd.md §6 tabulates it.
    assert np.all(np.abs(rel20[:2]) < 0.02), rel20
    assert abs(rel20[2]) < 0.03, rel20
    # 80 sections: all three within 0.3 % (the error is 16× smaller at second order)
    assert np.all(np.abs(rel80) < 0.003), rel80
    # the FD model is stiffness-consistent and lumped: it underestimates, as dispersion predicts
    assert np.all(rel20 < 0)


@pytest.mark.parametrize("ih,table", [(1e6 * J_BEAM, CLAMPED_FREE), (1e-8 * J_BEAM, PINNED_FREE)])
def test_limits_against_textbook_roots(ih, table):
    beta_l = np.sqrt(2 * math.pi * fd_hz(props(ih), 80) / math.sqrt(EI / RHOA)) * L
    # βL = L (ω √(ρA/EI))^½: half the frequency error, so 0.15 % from the 0.3 % frequency bound
    np.testing.assert_allclose(beta_l, table, rtol=1.5e-3)


@pytest.mark.parametrize("case", ["lab", "lab+payload", "clamped-limit", "pinned-limit"])
def test_second_order_convergence(case):
    ih, mp = CASES[case]
    exact = analytic_hz(ih, mp)
    err = [np.abs(fd_hz(props(ih, mp), n) / exact - 1) for n in (20, 40, 80)]
    ratios = np.concatenate([err[0] / err[1], err[1] / err[2]])
    # O(Δx²): halving Δx divides the error by 4; the measured 3.7–4.0 (20→40) approach 4 as the
    # higher-order terms fade, so [3.6, 4.4] separates second order from first (2) and third (8)
    assert np.all((ratios > 3.6) & (ratios < 4.4)), ratios


# ----------------------------------------------------------------------------- time domain

DT = 2.0e-4  # λ² = 0.218 at 20 sections: stable, coarse enough for fast tests


def test_rigid_rotation_and_angular_momentum_after_bang_bang():
    p = props()
    model = build_fd_model(p, 20, DT)
    tau0, width = 0.3, 0.3
    n = int(round(4.0 / DT))
    tau = bang_bang_torque(n, DT, tau0, 0.1, width)
    q = model.simulate_dofs(tau)
    r = model.simulate(tau)
    end = int(round((0.1 + 2 * width) / DT))
    # Newton: after ±τ₀ for T each, the rigid rotation is τ₀T²/J_total (J_total of the continuum).
    # The mean over the free vibration (3.3 s, ~44 periods of mode 1) removes the oscillation to
    # ~1e-4; the FD lumped inertia differs from ρAL³/3 by the trapezoid error Δx²/(2L²) = 0.13 %.
    expected = tau0 * width**2 / p.rigid_body_inertia
    assert r.hub_angle[end:].mean() == pytest.approx(expected, rel=5e-3)
    assert r.tip_displacement[end:].mean() / L == pytest.approx(expected, rel=5e-3)
    # angular momentum about the hub, from the nodal masses (trapezoid cells of ρAΔx, half at the tip)
    dx = L / 20
    m = np.full(20, RHOA * dx)
    m[-1] /= 2
    x = dx * np.arange(1, 21)
    vel = np.diff(q, axis=0) / DT
    h = IH * vel[:, 0] + vel[:, 1:] @ (m * x)
    peak = tau0 * width  # impulse of the first half
    assert h.max() == pytest.approx(peak, rel=1e-9)  # the scheme integrates the impulse exactly
    # after the pulse: zero to rounding (1e-9 of the peak; the exact value is 0)
    assert np.abs(h[end:]).max() < 1e-9 * peak
    # and no drift of the rotation: first and second half of the free motion agree (ω drift would
    # show as a difference of H·t/J; 1e-3 of the rotation is ~8 periods' averaging residue)
    half = (n - end) // 2
    assert r.hub_angle[end : end + half].mean() == pytest.approx(r.hub_angle[end + half :].mean(), rel=2e-3)


def test_free_vibration_spectrum_peaks_at_eigenfrequencies():
    model = build_fd_model(props(), 20, DT)
    n = int(round(8.0 / DT))
    tau = bang_bang_torque(n, DT, 0.3, 0.0, 0.005)  # a short pulse excites modes 1–3 alike
    w = model.simulate(tau).tip_deflection[int(0.01 / DT) :]
    pad = 8 * len(w)
    spec = np.abs(np.fft.rfft((w - w.mean()) * np.hanning(len(w)), pad))
    freq = np.fft.rfftfreq(pad, DT)
    for f in model.natural_frequencies_hz[:3]:
        band = (freq > 0.9 * f) & (freq < 1.1 * f)
        peak = freq[band][np.argmax(spec[band])]
        # resolution 1/8 s = 0.125 Hz (zero-padded ×8); the leapfrog shifts ω by ω²Δt²/24 ≤ 3e-4
        assert abs(peak - f) < 0.125, (peak, f)


def _ghost_node_reference(p: BeamProperties, n: int, dt: float, tau: np.ndarray, zeta: float = 0.0):
    """Tokhi's scheme step by step, written from the PDE and the ghost nodes (no matrices).

    y[0..n] nodal total displacements (y[0] = 0), th the hub angle. Per step:
      y₋₁ = y₁ − 2Δxθ,  y_{n+1} = 2y_n − y_{n−1},  y_{n+2} = 4y_n − 4y_{n−1} + y_{n−2} + (2Δx³M_p/EI) ÿ_n
      ρA ÿ_i = −EI δ⁴y_i/Δx⁴ (i = 1..n, the tip row solved for ÿ_n), I_h θ̈ = τ + EI (y₁ − 2y₀ + y₋₁)/Δx²
      central differences in time; with damping the acceleration gets −M⁻¹C v with the centred velocity.
    """
    dx = p.length / n
    ei, rha, ih, mp = p.flexural_rigidity, p.mass_per_length, p.hub_inertia, p.payload_mass

    def accel(y, th, torque):
        g = np.zeros(n + 5)  # indices: g[k] = y_{k-2}, k = 0..n+4
        g[2 : n + 3] = y
        g[1] = y[1] - 2 * dx * th
        g[n + 3] = 2 * y[n] - y[n - 1]
        g[n + 4] = 4 * y[n] - 4 * y[n - 1] + y[n - 2]  # payload term handled below
        d4 = (g[:-4] - 4 * g[1:-3] + 6 * g[2:-2] - 4 * g[3:-1] + g[4:]) / dx**4  # δ⁴y at nodes 0..n
        a = -ei * d4 / rha
        a[n] = -ei * d4[n] / (rha + 2 * mp / dx)  # ρA ÿ_n = −EI(δ⁴ + 2Δx³M_p ÿ_n/EI)/Δx⁴
        a[0] = 0.0
        ath = (torque + ei * (g[3] - 2 * g[2] + g[1]) / dx**2) / ih
        return a, ath

    if zeta > 0:
        # the same scheme as matrices, probed column by column from accel() (still no flexid code)
        dof = n + 1
        kmat = np.zeros((dof, dof))
        for k in range(dof):
            e = np.zeros(dof)
            e[k] = 1.0
            a, ath = accel(np.concatenate(([0.0], e[1:])), e[0], 0.0)
            kmat[0, k], kmat[1:, k] = -ath, -a[1:]  # M⁻¹K column
        mdiag = np.concatenate(([ih], np.full(n - 1, rha * dx), [rha * dx / 2 + mp]))
        w2, phi = np.linalg.eig(kmat)
        order = np.argsort(w2.real)
        w2, phi = np.clip(w2.real[order], 0, None), phi.real[:, order]
        phi /= np.sqrt(np.einsum("ik,i,ik->k", phi, mdiag, phi))
        cm = (mdiag[:, None] * phi) @ np.diag(2 * zeta * np.sqrt(w2)) @ (phi.T * mdiag)  # C = MΦ diag(2ζω)ΦᵀM
        lhs = np.diag(mdiag) + dt / 2 * cm
        out = np.zeros((len(tau), 3))
        q, qp = np.zeros(dof), np.zeros(dof)
        f = np.zeros(dof)
        for j, t in enumerate(tau):
            out[j] = q[0], q[-1], q[-1] - p.length * q[0]
            f[0] = t
            rhs = mdiag * (2 * q - qp) - dt**2 * mdiag * (kmat @ q) + dt / 2 * cm @ qp + dt**2 * f
            q, qp = np.linalg.solve(lhs, rhs), q
        return out
    y, yp = np.zeros(n + 1), np.zeros(n + 1)
    th, thp = 0.0, 0.0
    out = np.zeros((len(tau), 3))
    for j, t in enumerate(tau):
        out[j] = th, y[n], y[n] - p.length * th
        a, ath = accel(y, th, t)
        y, yp = 2 * y - yp + dt**2 * a, y
        th, thp = 2 * th - thp + dt**2 * ath, th
    return out


@pytest.mark.parametrize("payload,zeta", [(0.0, 0.0), (0.05, 0.0), (0.05, 0.03)])
def test_simulate_matches_plain_ghost_node_scheme(payload, zeta):
    p = props(payload=payload)
    n = 10
    dt = 0.5 * max_stable_time_step(p, n)  # λ² = 1/16
    tau = bang_bang_torque(4000, dt, 0.3, 20 * dt, 600 * dt)
    ref = _ghost_node_reference(p, n, dt, tau, zeta)
    r = build_fd_model(p, n, dt, zeta).simulate(tau)
    for k, name in enumerate(OUTPUTS):
        got = getattr(r, name)
        # same recursion, different rounding (modal vs nodal): 1e-9 of the signal's peak
        assert np.abs(got - ref[:, k]).max() < 1e-9 * np.abs(ref[:, k]).max(), name


def test_simulate_with_more_modes_than_one_block():
    # 70 sections: 71 modes, more than the 64 the modal simulation solves per block, so every output
    # is a sum over two blocks; against the plain ghost-node scheme as above
    p = props(payload=0.05)
    n = 70
    dt = 0.5 * max_stable_time_step(p, n)
    tau = bang_bang_torque(600, dt, 0.3, 20 * dt, 200 * dt)
    ref = _ghost_node_reference(p, n, dt, tau, 0.0)
    model = build_fd_model(p, n, dt)
    assert model.modes.shape[1] == n + 1 > 64
    r = model.simulate(tau)
    for k, name in enumerate(OUTPUTS):
        # same recursion, different rounding: 1e-9 of the peak, as above
        assert np.abs(getattr(r, name) - ref[:, k]).max() < 1e-9 * np.abs(ref[:, k]).max(), name
    q = model.simulate_dofs(tau)  # (samples, n + 1): θ, y_1 … y_n
    assert np.abs(q[:, 0] - ref[:, 0]).max() < 1e-9 * np.abs(ref[:, 0]).max()
    assert np.abs(q[:, n] - ref[:, 1]).max() < 1e-9 * np.abs(ref[:, 1]).max()


def _step(ss, tau):
    x = np.zeros(len(ss.B))
    y = np.empty((len(tau), len(ss.C)))
    for j, t in enumerate(tau):
        y[j] = ss.C @ x
        x = ss.A @ x + ss.B * t
    return y, x


@pytest.mark.parametrize("zeta", [0.0, 0.02])
def test_state_space_reproduces_simulate(zeta):
    model = build_fd_model(props(payload=0.1), 20, DT, zeta)
    tau = bang_bang_torque(10000, DT, 0.3, 0.1, 0.3)
    r = model.simulate(tau)
    n1 = 21
    for coords, tol in (("physical", 1e-9), ("modal", 1e-11)):
        ss = model.state_space(coords)
        assert ss.A.shape == (2 * n1, 2 * n1) and ss.B.shape == (2 * n1,) and ss.C.shape == (3, 2 * n1)
        assert ss.dt == DT and ss.outputs == OUTPUTS
        y, x = _step(ss, tau)
        for k, name in enumerate(OUTPUTS):
            got = getattr(r, name)
            # the same linear recursion; the difference is rounding. Physical coordinates: each step's
            # rounding of −P q (q dominated by the rigid rotation) feeds the rigid double integrator,
            # measured 2e-10–1e-9 of the peak over 10⁴–2·10⁴ steps (simulate() itself agrees with a
            # long-double run to 3e-12); modal coordinates have no such path, 1e-11 is ample
            assert np.abs(got - y[:, k]).max() <= tol * np.abs(got).max(), (coords, name)
        if coords == "physical":
            # documented state ordering: x = [q_j, q_j − q_{j−1}] with q = [θ, y_1..y_n]
            q = model.simulate_dofs(np.append(tau, 0.0))
            scale = np.abs(q).max()
            np.testing.assert_allclose(x[:n1], q[-1], rtol=0, atol=1e-9 * scale)
            np.testing.assert_allclose(x[n1:], q[-1] - q[-2], rtol=0, atol=1e-9 * scale)


def test_state_space_is_stable_and_conserves_the_rigid_mode():
    ss = build_fd_model(props(), 20, DT, 0.0).state_space()
    z = np.linalg.eigvals(ss.A)
    # undamped central differences: every eigenvalue on the unit circle (the rigid mode a double 1)
    np.testing.assert_allclose(np.abs(z), 1.0, atol=1e-6)
    ssd = build_fd_model(props(), 20, DT, 0.05).state_space()
    zd = np.sort(np.abs(np.linalg.eigvals(ssd.A)))
    assert zd[-1] <= 1.0 + 1e-6 and (zd < 1 - 1e-6).sum() == 2 * 20  # flexible modes decay, rigid pair does not


def test_modal_damping_log_decrement():
    zeta = 0.05
    model = build_fd_model(props(), 20, DT, zeta)
    n = int(round(2.5 / DT))
    w = model.simulate(bang_bang_torque(n, DT, 0.3, 0.0, 0.005)).tip_deflection
    # after 1 s modes ≥ 2 have decayed e^{−ζ(ω2−ω1)t} ≈ 1e-3 relative to mode 1: a pure damped sinusoid
    seg = w[int(1.0 / DT) :]
    peaks = np.flatnonzero((seg[1:-1] > seg[:-2]) & (seg[1:-1] >= seg[2:]) & (seg[1:-1] > 0)) + 1
    logs = np.log(seg[peaks])
    delta = -np.polyfit(np.arange(len(peaks)), logs, 1)[0]  # log decrement per period
    zeta_est = delta / math.sqrt(4 * math.pi**2 + delta**2)
    # 2 %: peak sampling (385 samples per period) and the residue of mode 2 (1e-3) both stay below it
    assert zeta_est == pytest.approx(zeta, rel=0.02)
    # and the period is that of mode 1 damped: ω_d = ω1 √(1 − ζ²)
    period = np.mean(np.diff(peaks)) * DT
    f1 = model.natural_frequencies_hz[0]
    assert 1 / period == pytest.approx(f1 * math.sqrt(1 - zeta**2), rel=2e-3)


# ----------------------------------------------------------------------------- stability


def test_lambda_squared_limit_refused_with_largest_step():
    p = props()
    best = math.sqrt(LAMBDA_SQUARED_LIMIT * RHOA * (L / 20) ** 4 / EI)  # λ² = 1/4 solved for Δt
    assert max_stable_time_step(p, 20) == pytest.approx(best, rel=1e-12)
    with pytest.raises(UnstableTimeStepError) as exc:
        build_fd_model(p, 20, 1.01 * best)
    msg = str(exc.value)
    assert isinstance(exc.value, ConfigError)
    assert "simulate.time_step" in msg and f"{best:.6g}" in msg and "λ²" in msg
    assert lambda_squared(p, 20, best) == pytest.approx(0.25)
    build_fd_model(p, 20, best * (1 - 1e-9))  # just inside: accepted


@pytest.mark.parametrize("sections", [6, 20, 80])
def test_payload_never_tightens_the_bound(sections):
    # a tip mass lowers the tip row's frequency: for the lab hub, any payload, λ² ≤ 1/4 governs
    lam_step = math.sqrt(LAMBDA_SQUARED_LIMIT * RHOA * (L / sections) ** 4 / EI)
    for payload in (0.0, 0.01, 1.0, 100.0):
        assert max_stable_time_step(props(payload=payload), sections) == pytest.approx(lam_step, rel=1e-12)


def test_tiny_hub_inertia_needs_the_spectral_condition():
    # I_h far below ρAΔx³/8: the hub row is stiffer than any interior row, λ² ≤ 1/4 is not enough
    p = props(hub_inertia=1e-9)
    n = 10
    lam_step = math.sqrt(LAMBDA_SQUARED_LIMIT * RHOA * (L / n) ** 4 / EI)
    best = max_stable_time_step(p, n)
    assert best < 0.5 * lam_step
    with pytest.raises(UnstableTimeStepError, match="ω_max"):
        build_fd_model(p, n, 0.5 * lam_step)  # λ² = 1/16, yet unstable
    # the check is real: the plain ghost-node scheme (no flexid code) blows up just above the
    # bound and stays bounded just below it
    tau = bang_bang_torque(3000, best, 1e-3, 0.0, 50 * best)
    with np.errstate(all="ignore"):  # the unstable run overflows to inf/nan
        below = _ghost_node_reference(p, n, best * 0.999, tau)
        above = _ghost_node_reference(p, n, best * 1.02, tau)
    grown = np.nan_to_num(np.abs(above[:, 2]), nan=np.inf).max()
    assert np.isfinite(below).all() and grown > 1e6 * np.abs(below[:, 2]).max()
    model = build_fd_model(p, n, best)
    assert np.isfinite(model.simulate(tau).tip_deflection).all()


# ----------------------------------------------------------------------------- small pieces


def test_bang_bang_torque_edges_and_impulse():
    tau = bang_bang_torque(100, 0.01, 2.0, 0.1, 0.3)
    expected = np.zeros(100)
    expected[10:40] = 2.0
    expected[40:70] = -2.0
    np.testing.assert_array_equal(tau, expected)
    # 0.1/2e-5 is 5000.000000000001 in binary: edges are rounded to whole samples, halves equal
    tau = bang_bang_torque(137686, 2e-5, 0.3, 0.1, 0.3)
    assert (tau > 0).sum() == (tau < 0).sum() == 15000 and np.flatnonzero(tau)[0] == 5000
    assert bang_bang_torque(50, 0.01, 1.0, 0.3, 0.3)[30:].tolist() == [1.0] * 20  # cut at the end


def test_properties_validation_and_rigid_inertia():
    p = props(payload=0.2)
    assert p.rigid_body_inertia == pytest.approx(IH + RHOA * L**3 / 3 + 0.2 * L**2, rel=1e-15)
    with pytest.raises(ValueError, match="hub_inertia"):
        props(hub_inertia=0.0)
    with pytest.raises(ValueError, match="payload_mass"):
        props(payload=-1.0)
    with pytest.raises(ValueError, match="sections"):
        build_fd_model(props(), 3, 1e-6)


def test_zero_torque_stays_at_rest_and_outputs_are_consistent():
    model = build_fd_model(props(payload=0.1), 12, DT)
    assert not model.simulate(np.zeros(50)).tip_displacement.any()
    r = model.simulate(bang_bang_torque(3000, DT, 0.3, 0.0, 0.1))
    np.testing.assert_allclose(r.tip_deflection, r.tip_displacement - L * r.hub_angle, rtol=0, atol=1e-15)
    # sample 0 is the rest state; τ_0 enters sample 1 (θ_1 = Δt²τ_0/I_h: only the hub row is forced)
    assert r.hub_angle[0] == 0.0 and r.hub_angle[1] == pytest.approx(DT**2 * 0.3 / IH, rel=1e-12)


def test_time_step_beyond_the_stiffest_boundary_row_is_refused():
    # with a very light hub the hub row is the stiffest: Δt·ω_max reaches 2 (the centred scheme's
    # limit) long before λ² reaches 1/4, and that check must refuse the step. ω_max here from a dense
    # eigen-solve of M⁻¹K (flexid uses a banded symmetric one)
    p = props(hub_inertia=1e-8)
    model = build_fd_model(p, 20, 1e-6)
    w_max = float(np.sqrt(np.max(np.linalg.eigvals(model.stiffness / model.mass[:, None]).real)))
    dt = 2.0 / w_max
    assert lambda_squared(p, 20, 1.01 * dt) < 0.01 * LAMBDA_SQUARED_LIMIT
    with pytest.raises(UnstableTimeStepError, match="ω_max"):
        build_fd_model(p, 20, 1.01 * dt)
    # the largest accepted step is this limit (less 1e-9), and a step just inside it is accepted
    assert max_stable_time_step(p, 20) == pytest.approx(dt, rel=1e-8)
    build_fd_model(p, 20, 0.99 * dt)
