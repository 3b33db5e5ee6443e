"""Step metrics and stability margins against independent references.

References: python-control's ``step_info`` and ``stability_margins`` (test-only dependency),
MATLAB's documented ``stepinfo`` example, and closed-form second-order formulas.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from flexid.control.metrics import (
    deviation,
    effort,
    residual_vibration,
    stability_margins,
    step_info,
)


def _step(sys, t):
    t, y = control.step_response(sys, t)
    return np.asarray(t), np.asarray(y).ravel()


SYSTEMS = [
    control.tf([1], [1, 0.6, 1]),  # underdamped, zeta = 0.3
    control.tf([4], [1, 2.8, 4]),  # zeta = 0.7, little overshoot
    control.tf([2], [1, 3, 2]),  # overdamped (poles -1, -2)
    control.tf([-0.5, 1], [1, 1.2, 1]),  # non-minimum phase: undershoot first
    control.tf([1, 5, 5], [1, 1.65, 5, 6.5, 2]),  # MATLAB's stepinfo example
]


@pytest.mark.parametrize("k", range(len(SYSTEMS)))
def test_agrees_with_python_control_step_info(k):
    sys = SYSTEMS[k]
    dt = 0.01
    t = np.arange(0, 60, dt)
    t, y = _step(sys, t)
    yf = float(control.dcgain(sys))
    ref = control.step_info(y, t, yfinal=yf)
    ours = step_info(t, y, final_value=yf, reference=1.0)
    # python-control reads rise and settling times off the sample grid, we interpolate
    # between samples: the two may differ by at most one sample period.
    assert abs(ours.rise_time - ref["RiseTime"]) <= dt
    assert abs(ours.settling_time - ref["SettlingTime"]) <= dt
    # overshoot, undershoot, peak and peak time use the same samples and the same formulas:
    # agreement to rounding.
    assert ours.overshoot_percent == pytest.approx(ref["Overshoot"], abs=1e-9)
    assert ours.undershoot_percent == pytest.approx(ref["Undershoot"], abs=1e-9)
    assert ours.peak == pytest.approx(ref["Peak"], rel=1e-12)
    assert ours.peak_time == pytest.approx(ref["PeakTime"], abs=1e-12)
    assert ours.steady_state_error == pytest.approx(1 - yf, abs=1e-12)


def test_matlab_documented_stepinfo_example():
    # MATLAB documentation, "stepinfo": sys = tf([1 5 5],[1 1.65 5 6.5 2]); S = stepinfo(sys)
    # RiseTime 3.8456, SettlingTime 27.9762, Overshoot 7.4915, PeakTime 8.0530.
    sys = SYSTEMS[4]
    t = np.arange(0, 60, 1e-3)
    t, y = _step(sys, t)
    s = step_info(t, y, final_value=float(control.dcgain(sys)))
    # MATLAB evaluates on its own (coarser, automatically chosen) grid; on a fine grid the
    # exact values differ from its printed ones by < 0.4 %, hence the 0.5 % of the issue.
    assert s.rise_time == pytest.approx(3.8456, rel=5e-3)
    assert s.settling_time == pytest.approx(27.9762, rel=5e-3)
    assert s.overshoot_percent == pytest.approx(7.4915, rel=5e-3)
    assert s.peak_time == pytest.approx(8.0530, rel=5e-3)


def test_second_order_closed_form():
    # Standard second-order system: overshoot exp(-pi zeta / sqrt(1 - zeta^2)), peak time
    # pi / (wn sqrt(1 - zeta^2)); exact formulas, so only the grid (1e-4 s) limits agreement.
    zeta, wn = 0.2, 3.0
    wd = wn * np.sqrt(1 - zeta**2)
    t = np.arange(0, 30, 1e-4)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
    s = step_info(t, y, final_value=1.0, reference=1.0)
    assert s.overshoot_percent == pytest.approx(100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)), rel=1e-6)
    assert s.peak_time == pytest.approx(np.pi / wd, abs=1e-4)
    # first-order: rise 10-90 % of 1 - exp(-t/T) is T ln 9, exactly; interpolation error O(dt^2)
    T = 0.5
    y1 = 1 - np.exp(-t / T)
    s1 = step_info(t, y1, final_value=1.0)
    assert s1.rise_time == pytest.approx(T * np.log(9), abs=1e-6)
    assert s1.settling_time == pytest.approx(T * np.log(50), abs=1e-6)  # exp(-t/T) = 0.02
    assert s1.overshoot_percent == 0.0


def test_negative_step_mirrors_positive():
    t = np.linspace(0, 10, 2001)
    y = 1 - np.exp(-t) * np.cos(3 * t)
    a = step_info(t, y, final_value=1.0, reference=1.0)
    b = step_info(t, -y, final_value=-1.0, reference=-1.0)
    for f in ("rise_time", "settling_time", "overshoot_percent", "peak", "peak_time", "steady_state_error"):
        assert getattr(a, f) == pytest.approx(getattr(b, f), rel=1e-12, abs=1e-15)


def test_degenerate_responses_are_well_defined():
    t = np.linspace(0, 1, 101)
    # diverging: non-finite samples -> inf times, nan amplitudes, flag
    y = np.where(t < 0.5, np.exp(t), np.inf)
    s = step_info(t, y, reference=1.0)
    assert not s.finite and s.rise_time == np.inf and s.settling_time == np.inf
    # never reaches 90 %: rise inf, not settled
    s = step_info(t, 0.5 * t, final_value=1.0, reference=1.0)
    assert not s.rose and s.rise_time == np.inf and not s.settled and s.settling_time == np.inf
    assert s.steady_state_error == 0.0 and s.end_error == pytest.approx(0.5)
    # nothing moves: relative metrics undefined (nan), no crash
    s = step_info(t, np.zeros_like(t), final_value=0.0, reference=1.0)
    assert np.isnan(s.rise_time) and np.isnan(s.overshoot_percent) and s.steady_state_error == 1.0


def test_effort_deviation_residual():
    t = np.linspace(0, 2, 2001)
    x = np.sin(2 * np.pi * 5 * t)
    # RMS of a sine over whole periods is 1/sqrt(2) (the grid includes both end points: O(1/n))
    assert effort(x)["rms"] == pytest.approx(1 / np.sqrt(2), rel=1e-3)
    assert effort(-3 * x)["peak"] == pytest.approx(3.0, rel=1e-6)
    assert deviation(x + 0.1, x) == pytest.approx({"peak": 0.1, "rms": 0.1})
    w = np.where(t >= 1.0, 0.01 * x, 1.0)
    assert residual_vibration(t, w, 1.0) == pytest.approx(0.01 / np.sqrt(2), rel=2e-3)
    assert np.isnan(residual_vibration(t, w, np.inf))


def test_effort_deviation_residual_by_hand():
    # small records worked out by hand: peak = max|x|, rms = sqrt(mean x²)
    assert effort(np.array([3.0, -4.0, 0.0, 0.0])) == {"peak": 4.0, "rms": 2.5}
    d = deviation(np.array([1.0, 2.0, 0.0, 5.0]), np.array([1.0, 5.0, 4.0, 5.0]))  # differences 0, −3, −4, 0
    assert d == {"peak": 4.0, "rms": 2.5}
    for f in (effort, lambda x: deviation(x, np.zeros(3))):
        assert f(np.array([1.0, np.inf, 0.0])) == {"peak": np.inf, "rms": np.inf}
        assert f(np.array([1.0, np.nan, 0.0])) == {"peak": np.inf, "rms": np.inf}
    # residual vibration: RMS of the samples from t0 + settling on; the record may start at t0 ≠ 0
    t = 10.0 + np.arange(6) * 0.5  # 10.0 … 12.5 s
    w = np.array([9.0, 9.0, 3.0, -4.0, 0.0, 0.0])
    assert residual_vibration(t, w, 1.0) == 2.5  # samples at t − t0 ≥ 1 s: 3, −4, 0, 0
    assert np.isnan(residual_vibration(t, w, 3.0))  # nothing left after settling
    assert residual_vibration(t, np.array([0.0, np.inf, 0, 0, 0, 0]), 1.0) == np.inf


def _loop_callable(num, den):
    def L(z):
        return np.polyval(num, z) / np.polyval(den, z)

    return L


@pytest.mark.parametrize(
    "num,den,dt",
    [
        # PI-like loop around a discretised second-order plant
        (None, None, 0.01),
        # double integrator plus PID (the flexid situation), Ts = 1 ms
        ("pid", None, 1e-3),
        # third-order lag with a pure gain: finite gain margin
        ([0.0, 0.0, 0.0, 0.05], [1.0, -2.4, 1.92, -0.512], 0.1),
    ],
)
def test_margins_agree_with_python_control(num, den, dt):
    if num is None:
        G = control.c2d(control.tf([1], [1, 0.4, 1]), dt, "zoh")
        Cz = control.tf([2.0, -1.9], [1.0, -1.0], dt)
        L = Cz * G
    elif num == "pid":
        # double integrator (rigid link, 11 /s^2 in normalised units) with the PID of eq. 24;
        # the loop is built from polynomials: python-control's algebra on 1/(1 + N Ts/(z-1))
        # leaves an uncancelled (z-1) factor.
        G = control.c2d(control.tf([11.0], [1, 0, 0]), dt, "zoh")
        kp, ki, kd, N = 2.0, 0.5, 0.8, 100.0
        p = 1 - N * dt
        cn = kp * np.polymul([1, -1], [1, -p]) + ki * dt * np.array([0, 1, -p]) + kd * N * np.polymul([1, -1], [1, -1])
        cd = np.polymul([1, -1], [1, -p])
        L = control.tf(np.polymul(cn, np.ravel(G.num[0][0])), np.polymul(cd, np.ravel(G.den[0][0])), dt)
    else:
        L = control.tf(num, den, dt)
    nL, dL = np.ravel(L.num[0][0]), np.ravel(L.den[0][0])
    # python-control's 'poly' method loses accuracy when poles cluster at z = 1 (it warns;
    # for the first loop its gain crossover has |L| = 1.00008, for the PID loop it finds three
    # different phase margins); its 'frd' method (grid + Brent refinement) is used there.
    method = "poly" if den is not None else "frd"
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(L, method=method)
    m = stability_margins(_loop_callable(nL, dL), dt)
    # both refine crossings to ~1e-10 relative; python-control's 'frd' method interpolates a
    # smoothed grid (measured disagreement <= 3e-5), hence 1e-4 for it and 1e-6 for 'poly'.
    tol = 1e-4 if method == "frd" else 1e-6
    if np.isfinite(gm):
        assert m.gain_margin == pytest.approx(gm, rel=tol)
        assert m.phase_crossover_hz == pytest.approx(wpc / (2 * np.pi), rel=tol)
    else:
        assert m.gain_margin == np.inf
    assert m.phase_margin_deg == pytest.approx(pm, rel=tol, abs=1e-6)
    assert m.gain_crossover_hz == pytest.approx(wgc / (2 * np.pi), rel=tol)
    # definition check, independent of python-control: |L| = 1 at the gain crossover, and at the
    # phase crossover L is real and negative: Re L < 0 and Im L changes sign within 1e-9 relative
    # in frequency (crossings are resolved to 1e-13). Not |Im L| ≈ 0 at one point: near z = 1 the
    # polynomial loop of the PID case is evaluated with ~1e-5 rounding noise in Im L, so a zero
    # of it is only defined as a sign change
    Lf = _loop_callable(nL, dL)
    assert abs(Lf(np.exp(2j * np.pi * m.gain_crossover_hz * dt))) == pytest.approx(1.0, abs=1e-8)
    if np.isfinite(m.gain_margin):
        w180 = 2 * np.pi * m.phase_crossover_hz
        v = Lf(np.exp(1j * w180 * (1 + np.linspace(-1e-9, 1e-9, 201)) * dt))
        assert np.all(v.real < 0) and v.imag.min() < 0 < v.imag.max()
    # stability margin: ours is the grid minimum (20 000 points), theirs is refined
    assert m.stability_margin == pytest.approx(sm, rel=1e-3)


def test_the_deviation_of_two_diverged_responses_is_infinite_without_a_runtime_warning():
    import warnings

    from flexid.control.metrics import deviation

    y = np.array([0.0, 1e308, np.inf, -np.inf])  # an unstable loop's response, overflowed
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's "invalid value encountered in subtract" reached the user's terminal
        assert deviation(y, y) == {"peak": float("inf"), "rms": float("inf")}
    assert deviation(np.array([1.0, -3.0]), np.array([0.0, 1.0])) == {"peak": 4.0, "rms": float(np.sqrt(8.5))}


def test_the_effort_of_a_diverging_signal_is_infinite_rms_without_a_runtime_warning():
    import warnings

    from flexid.control.metrics import effort

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's "overflow encountered in multiply" reached the user's terminal
        assert effort(np.array([0.0, -1e200, 3.0])) == {"peak": 1e200, "rms": float("inf")}
    assert effort(np.array([3.0, -4.0])) == {"peak": 4.0, "rms": float(np.sqrt(12.5))}
