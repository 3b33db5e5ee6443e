"""The self-tuning loop (flexid.control.adaptive) against independent references.

References: the literal per-FD-step scenario loop of ``tests/references.py`` (physical FD state space
stepped at Δt, the pickup written out, the 2-DOF PID, notch and shaper as difference equations); for
the bumpless switch, the same run without the switch (the control signal up to the switch is the
same record, so u at the switch must be the old controller's). The shaper is flexid.control.shaping's
(tested against the closed forms in tests/test_shaping.py); here, that the loop uses exactly that design
at the frequency it re-designs at.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexid.control.adaptive import (
    ControllerDesign,
    GainSchedule,
    Scenario,
    run_scenario,
)
from flexid.control.pid import Notch
from flexid.control.shaping import design_shaper
from flexid.plant.beam import BeamProperties, build_fd_model
from flexid.plant.payload import PayloadChange, schedule
from tests.references import literal_payload_loop

L = 0.9
EI = 71e9 * 0.019008 * 0.0032004**3 / 12
RHOA = 2710 * 0.019008 * 0.0032004
PROPS = BeamProperties(L, EI, RHOA, 5.8598e-4, 0.0)
DT, HOLD, TS = 2e-5, 200, 0.004
U_SCALE, Y_SCALE = 0.1766, 1.058
GAINS = (3.306, 2.926, 1.175, 0.510)  # configs/recommended.yaml's DE controller (normalised)


def _design(f=13.25):
    return ControllerDesign(GAINS, 10.0, TS, f, (0.05, 0.5), f, 0.01)


def _dense(grid):
    """The grid shaper's impulses as weights ``w[n]`` (for the literal loop's ``Σ_i w_i r_{j−i}``)."""
    w = np.zeros(int(grid.samples[-1]) + 1)
    np.add.at(w, grid.samples, grid.amplitudes)
    return w


def _scenario(K, change_t, noise_std=3.5e-5, dither=0.02, load=0.05, seed=0):
    rng = np.random.default_rng(seed)
    beam = schedule(PROPS, 20, DT, 0.01, HOLD, [PayloadChange(change_t, 0.04)])
    t = np.arange(K) * TS
    r = np.where((t // 0.6) % 2 == 0, 1.0, 0.0)
    return Scenario(r, np.where(t >= 0.3, load, 0.0), noise_std * rng.standard_normal(K), beam, U_SCALE, Y_SCALE,
                    dither * np.sign(rng.standard_normal(K)))


def test_scenario_loop_matches_the_literal_fd_step_loop():
    K = 400
    sc = _scenario(K, change_t=0.8)
    d = _design()
    rec = run_scenario(sc, d)
    before = build_fd_model(PROPS, 20, DT, 0.01)
    after = build_fd_model(BeamProperties(L, EI, RHOA, 5.8598e-4, 0.04), 20, DT, 0.01)
    s0, s1 = before.state_space("physical"), after.state_space("physical")
    ref = literal_payload_loop(s0.A, s0.B, s1.A, s1.B, s0.C, (before.mass[-1], after.mass[-1]), HOLD,
                               sc.beam.change_samples()[0], GAINS, 10.0, TS,
                               Notch(13.25, 0.05, 0.5, TS).coefficients(), _dense(design_shaper(["zvd"], [13.25], [0.01]).on_grid(TS, "split")),
                               U_SCALE, Y_SCALE, sc.reference, sc.load, sc.noise, sc.dither)
    # the physical state space stepped 8·10⁴ FD steps drifts ~1e-9 of the peak against the modal
    # recursion (docs/beam_fd.md §5); 1e-8 of each signal's peak
    for key, ours in (("y", rec.y), ("u", rec.u), ("torque", rec.torque), ("tip_deflection", rec.tip_deflection),
                      ("tip_displacement", rec.tip_displacement)):
        peak = np.abs(ref[key]).max()
        np.testing.assert_allclose(ours, ref[key], rtol=0, atol=1e-8 * peak, err_msg=key)


def test_controller_update_is_bumpless():
    K, j = 300, 180  # the switch in mid-move, with the beam ringing
    sc = _scenario(K, change_t=0.2, noise_std=0.0, dither=0.0, load=0.0)
    old = _design(13.25)
    new = ControllerDesign((2.1, 1.7, 0.9, 0.7), 10.0, TS, 10.6, (0.05, 0.5), 10.6, 0.01)
    base = run_scenario(sc, old)
    switched = run_scenario(sc, old, forced={j: new})
    np.testing.assert_array_equal(switched.u[:j], base.u[:j])
    # u at the switch is the old controller's: rounding of a few sums of O(1) terms, 1e-12 relative
    assert switched.u[j] == pytest.approx(base.u[j], rel=1e-12, abs=1e-12 * np.abs(base.u).max())
    # and the new controller does act afterwards
    assert np.abs(switched.u[j + 5:] - base.u[j + 5:]).max() > 1e-3 * np.abs(base.u).max()
    assert switched.final_design is new


def test_an_unbumped_switch_would_jump():
    # the same switch without the state transfer (a fresh controller state) jumps: the test above can fail
    from flexid.control.adaptive import bumpless_state

    old, new = _design(13.25), ControllerDesign((2.1, 1.7, 0.9, 0.7), 10.0, TS, 10.6, (0.05, 0.5), 10.6, 0.01)
    x_old = np.array([0.3, -0.2, 0.1, 0.05])
    Mo, Mn = old.matrices(), new.matrices()
    u_old = Mo.C[0] @ x_old + Mo.D[0] @ [0.8, 0.7]
    naive = Mn.C[0] @ x_old + Mn.D[0] @ [0.8, 0.7]
    assert abs(naive - u_old) > 1e-2
    x = bumpless_state(old, x_old, new, 0.8, 0.8, 0.7)
    assert Mn.C[0] @ x + Mn.D[0] @ [0.8, 0.7] == pytest.approx(u_old, rel=1e-12)


@pytest.mark.parametrize("kind", ["zvd", "ei"])
def test_the_loops_shaper_is_shapings_design_at_the_tracked_frequency(kind):
    # an update re-centres the design at the tracked frequency (ControllerDesign.retuned); the reference
    # the loop then shapes is design_shaper([kind], [f], [ζ]).on_grid(Ts, "split") applied to r
    K, j, f = 600, 150, 10.6
    sc = _scenario(K, change_t=0.2, noise_std=0.0, dither=0.0, load=0.0)
    old = ControllerDesign(GAINS, 10.0, TS, 13.25, (0.05, 0.5), 13.25, 0.01, kind, 0.05)
    new = old.retuned(f, (2.1, 1.7, 0.9, 0.7))
    want = design_shaper([kind], [f], [0.01], 0.05).on_grid(TS, "split")
    got = new.shaper()
    np.testing.assert_array_equal(got.samples, want.samples)
    np.testing.assert_array_equal(got.amplitudes, want.amplitudes)
    rec = run_scenario(sc, old, forced={j: new})
    # the arm is at rest at 0 before t = 0 (the first move, a step at t = 0, is shaped too); apply() takes 0 there
    shaped_new = want.apply(sc.reference)
    shaped_old = design_shaper([kind], [13.25], [0.01], 0.05).on_grid(TS, "split").apply(sc.reference)
    # sums of ≤ 6 terms of O(1) in another order: 1e-14
    np.testing.assert_allclose(rec.shaped_reference[j:], shaped_new[j:], rtol=0, atol=1e-14)
    np.testing.assert_allclose(rec.shaped_reference[:j], shaped_old[:j], rtol=0, atol=1e-14)
    assert np.abs(shaped_new - shaped_old).max() > 1e-2  # the two designs differ: the check can fail


def test_a_proposal_without_integral_action_is_rejected_not_switched_to():
    """A switch is bumpless through the new controller's integrator (bumpless_state raises without one): a schedule
    point with ki = 0 (DE's polish can end on a bound of 0) crashed the run (exit 1); it is now a rejected proposal
    with its reason, and the fallback skips such a design."""
    from flexid.control.adaptive import Adaptation, _Tracker
    from flexid.ident.online import ArxRegressor

    class NoIntegral:
        def at(self, frequency_hz):
            return np.array([1.0, 0.0, 0.5, 0.6])

    theta0 = np.r_[np.zeros(4), 0.01 * np.ones(4)]
    ad = Adaptation(ArxRegressor(4, 4, 1, 2), theta0, 1e6 * np.eye(8), 0.99, np.inf, 20, 0.02, 0.03, 2.0, NoIntegral())
    cand, ms, why = _Tracker(ad, _design(), TS)._candidate(12.0, _design())
    assert cand is None and ms is None and why == "no integral action (ki = 0): no bumpless switch to it"
    assert not _design().retuned(12.0, NoIntegral().at(12.0)).switchable and _design().switchable


def test_gain_schedule_interpolates_in_frequency():
    s = GainSchedule(np.array([10.0, 12.0]), np.array([[1.0, 2.0, 3.0, 4.0], [3.0, 2.0, 1.0, 0.0]]))
    np.testing.assert_allclose(s.at(11.0), [2.0, 2.0, 2.0, 2.0])
    np.testing.assert_allclose(s.at(9.0), [1.0, 2.0, 3.0, 4.0])  # clamped at the ends


@pytest.mark.parametrize("kind", ["zvd", "ei"])
def test_schedule_points_are_tuned_on_the_step_through_the_loops_shaper(kind):
    # a schedule point at first mode f is tuned (tune.shaper) on the step the loop follows once it has
    # re-designed the shaper there: the same impulses as ControllerDesign.retuned(f).shaper(), whose
    # ZVD is the closed form 1/(1+K)², 2K/(1+K)², K²/(1+K)² at 0, T_d/2, T_d (K = exp(−ζπ/√(1−ζ²)))
    from flexid.control.shaping import build_shaper
    from flexid.stages.adapt import schedule_shaper

    f = 10.6
    d = ControllerDesign(GAINS, 10.0, TS, 13.25, (0.05, 0.5), 13.25, 0.01, kind, 0.05)
    settings = schedule_shaper(d, f)
    grid = build_shaper(settings, [], TS, "adapt")
    loop = d.retuned(f, GAINS).shaper()
    np.testing.assert_array_equal(grid.samples, loop.samples)
    np.testing.assert_array_equal(grid.amplitudes, loop.amplitudes)
    if kind == "zvd":
        z = 0.01
        K = np.exp(-z * np.pi / np.sqrt(1 - z * z))
        Td = 1.0 / (f * np.sqrt(1 - z * z))
        times, amps = np.array([0.0, Td / 2, Td]), np.array([1.0, 2 * K, K * K]) / (1 + K) ** 2
        # split timing: each impulse shared between its two neighbouring samples in proportion (1e-12: sums of O(1))
        want = np.zeros(int(np.ceil(Td / TS)) + 2)
        for t, a in zip(times, amps):
            n, frac = int(np.floor(t / TS)), t / TS - np.floor(t / TS)
            want[n] += a * (1 - frac)
            want[n + 1] += a * frac
        got = _dense(grid)
        n = max(got.size, want.size)
        np.testing.assert_allclose(np.pad(got, (0, n - got.size)), np.pad(want, (0, n - want.size)), rtol=0, atol=1e-12)
    assert schedule_shaper(ControllerDesign(GAINS, 10.0, TS, 13.25, (0.05, 0.5), None, 0.01), f) is None


def test_running_model_response_matches_scipy_freqz():
    # G(z) = z^-nk B / ((1 - z^-1)^d A') in factored form against scipy.signal.freqz of the expanded
    # polynomials, away from z = 1 where the expanded form keeps its digits (1e-9 relative: freqz's
    # Horner sums of ~20 O(1) terms); and the plant's state space (C (zI - A)^-1 B) agrees too
    from scipy.signal import freqz

    from flexid.control.adaptive import RunningModelPlant, running_model_response
    from flexid.ident.online import ArxRegressor

    rng = np.random.default_rng(3)
    s = ArxRegressor(6, 5, 1, 2)
    roots = 0.9 * np.exp(1j * np.array([0.3, 1.1, 2.0]))
    a_prime = np.real(np.poly(np.concatenate([roots, roots.conj()])))[1:]
    theta = np.concatenate([a_prime, rng.normal(size=5)])
    w = np.linspace(0.05, np.pi, 400)
    a_full = np.convolve(np.convolve([1.0, -1.0], [1.0, -1.0]), np.concatenate([[1.0], a_prime]))
    _, want = freqz(np.concatenate([[0.0], theta[6:]]), a_full, worN=w)
    got = running_model_response(theta, s, np.exp(1j * w))
    np.testing.assert_allclose(got, want, rtol=1e-9)
    plant = RunningModelPlant.of(theta, s, 1.0, 1.0)
    ss = np.array([plant.C @ np.linalg.solve(np.exp(1j * wi) * np.eye(plant.A.shape[0]) - plant.A, plant.B) for wi in w])
    np.testing.assert_allclose(ss.ravel(), want, rtol=1e-7)


def test_a_residual_window_from_a_moves_last_sample_holds_that_sample_in_every_move():
    """adapt.residual_after at a move's last sample ((per − 1) Ts, which the adapt stage accepts since 1ec6817) leaves
    that one sample in every move: t[a + k] − t[a] rounds below k Ts in some moves (moves 16-20 at Ts = 4 ms, 1 s
    moves), whose residual was nan. Reference: the RMS of the one sample, |deflection|."""
    from flexid.control.adaptive import LoopRecord, manoeuvre_metrics

    Ts, per, moves = 0.004, 250, 24
    K = per * moves
    defl = np.sin(np.arange(K) * 0.37) + 2.0  # no zero: the RMS of one sample is its |value|
    z = np.zeros(K)
    rec = LoopRecord(t=np.arange(K) * Ts, reference=z, shaped_reference=z, u=z, torque=z, y=z, tip_displacement=z,
                     tip_deflection=defl, payload_mass=z)
    starts = np.arange(moves) * per
    out = manoeuvre_metrics(rec, starts, np.ones(moves), 1.0, residual_after=(per - 1) * Ts)
    assert [m["residual_tip_deflection"] for m in out] == pytest.approx(np.abs(defl[starts + per - 1]), rel=1e-15)


def test_plain_forgetting_at_rest_winds_up_without_a_crash():
    """``adapt.max_covariance: null`` (plain forgetting, documented) at rest: the information matrix decays as
    λ^t (no data: r = 0, no noise, no dither, so y = u = 0 and every row is 0), so tr P = λ^−t tr P(0) exactly
    until λ^t R(0) underflows; the singular matrix then crashed run_scenario (exit 1 of flexid adapt). Now the
    estimator is marked lost at that check, tr P is inf from there on, and the last finite estimate is kept."""
    from flexid.control.adaptive import Adaptation
    from flexid.ident.online import ArxRegressor

    K, every, lam, p0 = 3000, 20, 0.5, 1e6
    beam = schedule(PROPS, 20, DT, 0.01, HOLD, [])
    theta0 = np.r_[np.zeros(4), 0.01 * np.ones(4)]
    ad = Adaptation(ArxRegressor(4, 4, 1, 2), theta0, p0 * np.eye(8), lam, np.inf, every, 0.02, 0.03, 2.0, None)
    rec = run_scenario(Scenario(np.zeros(K), np.zeros(K), np.zeros(K), beam, U_SCALE, Y_SCALE, None), _design(), ad)
    assert not np.any(rec.y) and not np.any(rec.u)  # no data: the closed form below holds
    finite = np.isfinite(rec.trace_P)
    n = int(finite.sum())
    assert 0 < n < finite.size and finite[:n].all()  # finite, then lost for good
    checks = np.arange(1, n + 1) * every
    assert np.allclose(rec.trace_P[:n], 8 * p0 * lam ** (-checks.astype(float)), rtol=1e-9)
    assert rec.estimator_lost_at == pytest.approx((n + 1) * every * TS)
    assert np.array_equal(rec.theta[-1], theta0) and not rec.updates
