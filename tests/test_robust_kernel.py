"""The compiled evaluator of robust tuning (flexid.control.kernel behind RobustCost) against the
per-sample recursion it replaced, written out in tests/references.py (robust_responses,
step_metrics, closed_loop_radius), on the recommended configuration's tuning plants: the
identified order-14 model (tests/data/recommended_model.json) and the four FD beam variants
through a ZOH at 4 ms, with and without the notch.

Tolerances: every cost, peak torque and settling time to 1e-9 relative; the overshoot on the scale
of the response it is taken from (``max y/final`` to 1e-9 relative: an overshoot of 1e-3 % is the
difference of two numbers near 1, so its own relative error is that of y divided by 1e-5). The
two recursions differ only in the order of the additions (modal 2×2 blocks and the ARX difference
equation against a dense product), i.e. by rounding (measured: ≤ 2e-11 relative); the settling
time is interpolated from such samples, so one interpolation step's rounding is its tolerance too.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from flexid.control.pid import Notch, PIDStructure
from flexid.control.robust import RobustCost, fd_plant, model_plant
from flexid.control.tuning import BeamSource
from flexid.plant.beam import BeamProperties
from tests.references import (
    closed_loop_radius,
    robust_responses,
    sensitivity_peak,
    step_metrics,
)

DATA = json.loads((Path(__file__).parent / "data" / "recommended_model.json").read_text())
TS = DATA["sample_time"]


def _beam() -> BeamSource:
    """The FD beam of DATA's ``summary``: the part of simulate/summary.json a BeamSource is built from."""
    s = DATA["summary"]
    return BeamSource(BeamProperties(**s["beam"]), s["sections"], s["sample_time"], s["damping_ratio"])
N = 10.0
K = 2000
R = 1.0
LOAD = 0.2
BAND = 0.02
CANDIDATES = 200
LO = np.array([0.0, 0.0, 0.0, 0.0])
HI = np.array([8.0, 8.0, 3.0, 2.0])


@pytest.fixture(scope="module")
def plants():
    beam = _beam()
    norm = DATA["normalization"]
    out = [model_plant(DATA["a"], DATA["b"], DATA["nk"], TS, norm["u_scale"])]
    hold = int(round(TS / beam.time_step))
    for z in (0.002, 0.01):
        for m in (0.0, 0.02):
            out.append(fd_plant(beam.state_space(z, m), hold, norm["u_scale"], norm["y_scale"], damping_ratio=z,
                                payload_mass=m))
    return out


def _notch():
    f = sorted(m["frequency_hz"] for m in DATA["modes"])[0]
    return Notch(f, 0.05, 0.5, TS)


def _candidates(plants, structure, seed):
    G = LO + (HI - LO) * np.random.default_rng(seed).random((CANDIDATES, 4))
    # one strongly unstable candidate per plant: large gains destabilise every plant here
    extra = np.array([[8.0, 8.0, 3.0, 2.0], [0.0, 8.0, 0.0, 1.0], [8.0, 0.0, 3.0, 0.5],
                      [6.0, 7.5, 2.9, 1.0], [7.9, 7.9, 0.01, 1.5]])
    return np.vstack([G, extra])


@pytest.mark.parametrize("with_notch", [True, False], ids=["notch", "no-notch"])
def test_kernel_equals_the_dense_per_sample_recursion(plants, with_notch):
    notch = _notch() if with_notch else None
    s = PIDStructure(N, TS, two_dof=True, notch=notch)
    G = _candidates(plants, s, 3 if with_notch else 4)
    rc = RobustCost(plants, s, K, R, "itae", load_amplitude=LOAD, load_weight=1.0,
                    constraints={"overshoot_percent": 5.0, "settling_time": 3.0, "peak_torque": 1.0},
                    settling_band=BAND)
    ev = rc.evaluate(G)
    nt = None if notch is None else (notch.frequency_hz, notch.zeta_zero, notch.zeta_pole)
    dense = [(p.A, p.B, p.C) for p in plants]
    y, u, yl = robust_responses(dense, G, N, TS, K, R, LOAD, True, nt)
    t = np.arange(K) * TS
    unstable_seen = np.zeros(len(plants), dtype=bool)
    for i, p in enumerate(plants):
        rho = closed_loop_radius(p.A, p.B, p.C, G, N, TS, True, nt)
        finite = np.isfinite(y[i]).all(axis=1) & np.isfinite(u[i]).all(axis=1) & np.isfinite(yl[i]).all(axis=1)
        stable = finite & (rho < 1.0)
        np.testing.assert_array_equal(ev.stable[i], stable, err_msg=p.name)
        unstable_seen[i] = (~stable).any()
        with np.errstate(over="ignore", invalid="ignore"):
            cost = TS * np.sum(t * np.abs(R - y[i]), axis=1) + TS * np.sum(np.abs(yl[i]), axis=1)
        f = finite & np.isfinite(cost)
        np.testing.assert_allclose(ev.plant_cost[i, f], cost[f], rtol=1e-9, atol=0, err_msg=p.name)
        final = rc.dc_gain(G)[i] * R
        os_ref, st_ref, _ = step_metrics(y[i][f], TS, final[f], BAND)
        np.testing.assert_allclose(1 + ev.metrics["overshoot_percent"][i, f] / 100, 1 + os_ref / 100, rtol=1e-9, atol=0)
        ok = np.isfinite(st_ref)
        np.testing.assert_array_equal(np.isfinite(ev.metrics["settling_time"][i, f]), ok, err_msg=p.name)
        np.testing.assert_allclose(ev.metrics["settling_time"][i, f][ok], st_ref[ok], rtol=1e-9, atol=TS * 1e-9)
        np.testing.assert_allclose(ev.metrics["peak_torque"][i, f], np.max(np.abs(u[i][f]), axis=1) * p.u_scale,
                                   rtol=1e-9, atol=0)
        # the stable ones: the spectral radius the ranking reports
        sel = stable & np.isfinite(ev.spectral_radius[i])
        np.testing.assert_allclose(ev.spectral_radius[i, sel], rho[sel], rtol=1e-9)
    assert unstable_seen.all(), "every plant must see an unstable candidate"
    assert ev.stable.all(axis=0).sum() > 20, "and many candidates stable on all plants"


def test_reference_sequence_is_fed_to_the_controller(plants):
    """A shaped reference (here: a 2-impulse shaper, half the step now and half 0.1 s later) equals
    the reference recursion driven by the same sequence; the error is measured against the step."""
    s = PIDStructure(N, TS, two_dof=True, notch=_notch())
    G = LO + (HI - LO) * np.random.default_rng(9).random((20, 4))
    delay = 25
    rseq = np.full(K, 0.5)
    rseq[delay:] = 1.0
    rc = RobustCost(plants[:2], s, K, R, "iae", reference_sequence=rseq)
    sim = rc.simulate(G)
    ref = _reference_with_sequence(plants[:2], G, s, rseq)
    # to 1e-9 of each response's own scale (superposing two shifted responses rounds differently)
    scale = np.abs(ref).max(axis=-1, keepdims=True)
    assert np.all(np.abs(sim["y_step"] - ref) <= 1e-9 * scale)


def _reference_with_sequence(plants, G, s, rseq):
    """The reference recursion with a time-varying r: the loop is linear, so the response to
    ``0.5 step(k) + 0.5 step(k − 25)`` is the sum of two shifted step responses."""
    nt = (s.notch.frequency_hz, s.notch.zeta_zero, s.notch.zeta_pole)
    y, _, _ = robust_responses([(p.A, p.B, p.C) for p in plants], G, N, TS, K, 1.0, 0.0, True, nt)
    delay = int(np.argmax(rseq > rseq[0]))
    out = rseq[0] * y
    out[..., delay:] += (rseq[-1] - rseq[0]) * y[..., : K - delay]
    return out


def test_sensitivity_peak_is_the_refined_peak_on_a_lightly_damped_beam():
    """ζ = 0.001: the grid (3 000 log points + 81 per resonance) misses the top of the sharp peaks of
    |S|; Ms must be the refined peak (reference: a direct solve on a denser grid, every local maximum
    refined by scipy's bounded scalar minimisation) to 1e-6 relative, and never below the grid value."""
    beam = _beam()
    norm = DATA["normalization"]
    hold = int(round(TS / beam.time_step))
    p = fd_plant(beam.state_space(0.001, 0.0), hold, norm["u_scale"], norm["y_scale"], damping_ratio=0.001,
                 payload_mass=0.0)
    notch = _notch()
    s = PIDStructure(N, TS, two_dof=True, notch=notch)
    G = LO + (HI - LO) * np.random.default_rng(11).random((40, 4))
    rc = RobustCost([p], s, 200, R, "iae", constraints={"sensitivity_peak": 2.0})
    ev = rc.evaluate(G, radius=True)
    sel = np.flatnonzero(ev.stable[0])[:12]
    assert sel.size >= 8
    nt = (notch.frequency_hz, notch.zeta_zero, notch.zeta_pole)
    ref = sensitivity_peak(p.A, p.B, p.C, G[sel], N, TS, True, nt)
    ms = ev.metrics["sensitivity_peak"][0, sel]
    np.testing.assert_allclose(ms, ref, rtol=1e-6)
    # never below the grid value of 3c27dcf (max of |S| on frequency_grid)
    z = np.exp(1j * rc._w * TS)
    grid = np.max(1.0 / np.abs(1.0 + s.feedback_response(G[sel], z) * p.frequency_response(z)[None, :]), axis=1)
    assert np.all(ms >= grid * (1 - 1e-12))
    assert np.max(ref / grid) > 1.001, "the refinement must matter on this beam (else the test cannot fail)"


def test_evaluate_stage_robustness_table_reports_the_refined_peak():
    """The evaluate stage's robustness table gives the same refined Ms as the reference (1e-6)."""
    from flexid.control.evaluation import robustness_table

    beam = _beam()
    norm = DATA["normalization"]
    hold = int(round(TS / beam.time_step))
    notch = _notch()
    gains = {"a": (0.9, 0.5, 0.05, 1.0), "b": (0.5, 0.3, 0.02, 0.8)}
    entries, _ = robustness_table(beam=beam, variants=[(0.001, 0.0)], hold=hold, Ts=TS, N=N, controller="pid2dof",
                                  gains=gains, r=np.ones(300), u_scale=norm["u_scale"], y_scale=norm["y_scale"],
                                  settling_band=BAND, rise_limits=(0.1, 0.9), notch=notch)
    p = fd_plant(beam.state_space(0.001, 0.0), hold, norm["u_scale"], norm["y_scale"], damping_ratio=0.001,
                 payload_mass=0.0)
    nt = (notch.frequency_hz, notch.zeta_zero, notch.zeta_pole)
    ref = sensitivity_peak(p.A, p.B, p.C, np.array(list(gains.values())), N, TS, True, nt)
    np.testing.assert_allclose([e["sensitivity_peak"] for e in entries], ref, rtol=1e-6)


def test_lean_call_ranks_exactly_as_the_full_evaluation(plants):
    """The optimisers' call skips the simulation of candidates unstable on some plant: their ranked
    value depends on the spectral radii alone, so every value equals the full evaluation's."""
    s = PIDStructure(N, TS, two_dof=True, notch=_notch())
    G = _candidates(plants, s, 5)[::4]
    rc = RobustCost(plants, s, K, R, "itae", load_amplitude=LOAD, load_weight=1.0,
                    constraints={"overshoot_percent": 5.0, "sensitivity_peak": 2.0}, settling_band=BAND)
    full = rc.evaluate(G)
    assert (full.value >= 2.0).any() and (full.value < 2.0).any()
    np.testing.assert_array_equal(rc(G), full.value)


def test_a_gain_vector_seen_before_gets_the_value_a_fresh_evaluation_gives(plants):
    """The optimisers' call remembers the ranked value of every gain vector it evaluated (the GA's
    elite comes back each generation): a population mixing seen, repeated and new vectors gets, bit
    for bit, what a fresh RobustCost gives it, and every candidate is counted."""
    s = PIDStructure(N, TS, two_dof=True, notch=_notch())
    G = _candidates(plants, s, 6)[:24]
    make = lambda: RobustCost(plants, s, K, R, "itae", load_amplitude=LOAD, load_weight=1.0,  # noqa: E731
                              constraints={"overshoot_percent": 5.0, "sensitivity_peak": 2.0}, settling_band=BAND)
    rc = make()
    first = rc(G[:12])
    mixed = np.vstack([G[12:18], G[3:9], G[12:14], G[18:]])  # new, seen, repeated within the call, new
    np.testing.assert_array_equal(rc(mixed), make()(mixed))
    np.testing.assert_array_equal(first, make()(G[:12]))
    assert rc.evaluations == 12 + mixed.shape[0]
    assert len(set(rc(mixed).tolist())) > 10, "distinct values (else the test cannot tell them apart)"
