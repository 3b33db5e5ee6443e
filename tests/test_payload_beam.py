"""The FD beam whose payload changes while it runs (flexid.plant.payload) against independent references.

References: conservation of angular momentum about the hub (the physical law; the masses and the
lever arms are written here from the beam's data, not taken from flexid's matrices), and today's
fixed-payload beam :meth:`FDModel.simulate` (the dtbtrs modal recursion at every FD step, a different
algorithm from the lifted 2×2 powers the payload beam steps with).
"""

from __future__ import annotations

import numpy as np
import pytest

from flexid.plant.beam import BeamProperties, build_fd_model
from flexid.plant.payload import PayloadChange, schedule

# the recommended beam (configs/recommended.yaml): 900 x 19.008 x 3.2004 mm aluminium
L = 0.9
EI = 71e9 * 0.019008 * 0.0032004**3 / 12
RHOA = 2710 * 0.019008 * 0.0032004
IH = 5.8598e-4
PROPS = BeamProperties(L, EI, RHOA, IH, 0.0)
N_SECTIONS = 20
DT = 2e-5


def _momentum(q_diff: np.ndarray, payload: float) -> float:
    """Σ m_i x_i ẏ_i + I_h θ̇ from the DOF differences (written here: lumped masses, lever arm x_i = iΔx)."""
    dx = L / N_SECTIONS
    masses = np.full(N_SECTIONS, RHOA * dx)
    masses[-1] = RHOA * dx / 2 + payload
    x = np.arange(1, N_SECTIONS + 1) * dx
    return (IH * q_diff[0] + np.sum(masses * x * q_diff[1:])) / DT


@pytest.mark.parametrize("hold,damping", [(1, 0.0), (200, 0.01)])
def test_pickup_conserves_angular_momentum_without_torque(hold, damping):
    # a torque pulse sets the beam moving and vibrating, then τ = 0; the 40 g mass is picked up at rest
    beam = schedule(PROPS, N_SECTIONS, DT, damping, hold, [PayloadChange(time=0.3, mass=0.04)])
    Ts = beam.sample_time
    K = int(round(0.5 / Ts))
    tau = np.zeros(K)
    tau[: max(1, int(round(0.05 / Ts)))] = 0.3
    _, states = beam.simulate(tau)
    s = beam.change_samples()[0]
    before, after = beam.beams
    # the state stored at sample s is already past the change: rebuild the one just before from s − 1
    x_minus = before.Ad @ states[s - 1] + before.Bd * tau[s - 1]
    h_before = _momentum(before.physical(x_minus)[1], 0.0)
    h_after = _momentum(after.physical(states[s])[1], 0.04)
    h_later = _momentum(after.physical(states[-1])[1], 0.04)
    # rounding only: ~1e-15 per operation on O(1) sums of 20 terms; 1e-9 relative is the bound
    assert h_before != 0.0
    assert abs(h_after - h_before) <= 1e-9 * abs(h_before)
    assert abs(h_later - h_before) <= 1e-9 * abs(h_before)  # conserved by the scheme afterwards (τ = 0)
    # and the pickup changed the velocity field (the test would pass vacuously otherwise)
    assert after.physical(states[s])[1][-1] != pytest.approx(before.physical(x_minus)[1][-1], rel=1e-3)


def test_pickup_keeps_displacements_continuous():
    beam = schedule(PROPS, N_SECTIONS, DT, 0.01, 200, [PayloadChange(time=0.2, mass=0.04)])
    tau = np.where(np.arange(100) < 10, 0.3, 0.0)
    _, states = beam.simulate(tau)
    s = beam.change_samples()[0]
    before, after = beam.beams
    x_minus = before.Ad @ states[s - 1] + before.Bd * tau[s - 1]
    q_minus, q_plus = before.physical(x_minus)[0], after.physical(states[s])[0]
    np.testing.assert_allclose(q_plus, q_minus, rtol=0, atol=1e-12 * np.abs(q_minus).max())


def test_set_down_keeps_velocities_and_removes_the_payloads_momentum():
    props = BeamProperties(L, EI, RHOA, IH, 0.04)
    beam = schedule(props, N_SECTIONS, DT, 0.0, 1, [PayloadChange(time=0.02, mass=0.0)])
    tau = np.where(np.arange(2000) < 200, 0.3, 0.0)
    _, states = beam.simulate(tau)
    s = beam.change_samples()[0]
    before, after = beam.beams
    x_minus = before.Ad @ states[s - 1] + before.Bd * tau[s - 1]
    d_minus, d_plus = before.physical(x_minus)[1], after.physical(states[s])[1]
    np.testing.assert_allclose(d_plus, d_minus, rtol=0, atol=1e-12 * np.abs(d_minus).max())
    released = 0.04 * L * d_minus[-1] / DT  # the payload's angular momentum as it leaves
    h_before = _momentum(d_minus, 0.04)
    assert _momentum(d_plus, 0.0) == pytest.approx(h_before - released, rel=1e-9)


def test_payload_placed_at_time_zero_is_the_fixed_payload_beam():
    from flexid.control.lti import zoh_discretise

    hold = 200
    beam = schedule(PROPS, N_SECTIONS, DT, 0.01, hold, [PayloadChange(time=0.0, mass=0.04)])
    rng = np.random.default_rng(3)
    tau = 0.1 * rng.standard_normal(500)
    out, _ = beam.simulate(tau)
    fixed = build_fd_model(BeamProperties(L, EI, RHOA, IH, 0.04), N_SECTIONS, DT, 0.01)
    # (a) today's fixed beam at the controller rate as the closed loops see it: the ZOH of its
    # state space by control/lti.zoh_discretise (full matrix products, not the payload module's 2×2
    # powers). Two roundings of one linear recursion over 500 samples: 1e-12 of the peak (the bound)
    ss = fixed.state_space("modal")
    Ad, Bd, _, _ = zoh_discretise(ss.A, ss.B, hold)
    x = np.zeros(Ad.shape[0])
    rows = []
    for t in tau:
        rows.append(ss.C @ x)
        x = Ad @ x + Bd * t
    rows = np.array(rows)
    for i in range(3):
        np.testing.assert_allclose(out[:-1, i], rows[:, i], rtol=0, atol=1e-12 * np.abs(rows[:, i]).max())
    # (b) today's FDModel.simulate at every FD step (LAPACK's banded solve, running sums for the rigid
    # mode): its own rounding over 10⁵ FD steps is ~1e-10 of the peak (measured 1.8e-10 on the
    # deflection, the same against (a)), so 1e-9 here
    ref = fixed.simulate(np.repeat(tau, hold))
    ref_rows = np.column_stack([ref.hub_angle, ref.tip_displacement, ref.tip_deflection])[::hold]
    for i in range(3):
        np.testing.assert_allclose(out[:-1, i], ref_rows[:, i], rtol=0, atol=1e-9 * np.abs(ref_rows[:, i]).max())


def test_payload_history_and_first_modes():
    beam = schedule(PROPS, N_SECTIONS, DT, 0.01, 200, [PayloadChange(time=1.0, mass=0.04)])
    m = beam.payload_at(500)
    assert m[249] == 0.0 and m[250] == 0.04
    # the issue's own FD figures: 13.25 Hz bare, 10.60 Hz with 40 g (configs/recommended.yaml's beam)
    assert beam.beams[0].first_mode_hz == pytest.approx(13.25, abs=0.005)
    assert beam.beams[1].first_mode_hz == pytest.approx(10.60, abs=0.005)


def test_changes_out_of_order_are_refused():
    from flexid.plant.payload import PayloadBeam

    with pytest.raises(ValueError, match="time order"):
        PayloadBeam(PROPS, N_SECTIONS, DT, 0.0, 200, (PayloadChange(2.0, 0.04), PayloadChange(1.0, 0.0)))
