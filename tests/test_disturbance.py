"""Simulink's Repeating Sequence (the disturbance of Fig. 14) against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from flexid.plant.excitation import repeating_sequence


def test_sawtooth_simulink_default():
    # times [0, 2], values [0, 2]: d(t) = t mod 2, values worked out by hand
    t = np.array([0.0, 0.5, 1.0, 1.999, 2.0, 2.5, 3.0, 5.75])
    expect = np.array([0.0, 0.5, 1.0, 1.999, 0.0, 0.5, 1.0, 1.75])
    # linear interpolation of exact breakpoints: only rounding of t mod 2 separates them
    np.testing.assert_allclose(repeating_sequence(t, [0, 2], [0, 2]), expect, atol=1e-12)


def test_triangle_with_start_and_gain():
    # one period 0 -> 1 -> 0 over 2 s, switched on at 1 s, doubled: by hand,
    # d(1.5) = 2 * 0.5, d(2) = 2 * 1, d(2.5) = 2 * 0.5, d(3) = 0, d(3.25) = 2 * 0.25
    t = np.array([0.0, 0.99, 1.0, 1.5, 2.0, 2.5, 3.0, 3.25, 4.0, 4.6])
    expect = np.array([0.0, 0.0, 0.0, 1.0, 2.0, 1.0, 0.0, 0.5, 2.0, 0.8])
    got = repeating_sequence(t, [0, 1, 2], [0, 1, 0], start=1.0, gain=2.0)
    np.testing.assert_allclose(got, expect, atol=1e-12)


def test_square_wave_from_repeated_breakpoints():
    # a repeated time is a jump: 1 on [0, 1), -1 on [1, 2); at the jump the later value applies
    t = np.array([0.0, 0.5, 0.999, 1.0, 1.5, 2.0, 2.5])
    got = repeating_sequence(t, [0, 1, 1, 2], [1, 1, -1, -1])
    np.testing.assert_allclose(got, [1, 1, 1, -1, -1, 1, 1], atol=1e-12)


def test_jump_at_the_start_of_a_short_period_and_an_offset_start():
    # times [0, 0, 0.5], values [1, -1, 1]: the repeated time 0 is a jump (the later value, -1, applies),
    # then a ramp to 1 over a 0.5 s period; switched on at 0.2 s (not half a period, so t − start and
    # t + start differ): d = −1 + 4τ with τ = (t − 0.2) mod 0.5, by hand
    t = np.array([0.1, 0.2, 0.3, 0.45, 0.8, 1.15])
    expect = np.array([0.0, -1.0, -0.6, 0.0, -0.6, 0.8])
    got = repeating_sequence(t, [0.0, 0.0, 0.5], [1.0, -1.0, 1.0], start=0.2)
    # rounding of t − start and of the mod (τ = 0.1 comes out as 0.1 + 9e-17): 1e-12
    np.testing.assert_allclose(got, expect, atol=1e-12)


def test_periodic_and_bounded():
    t = np.linspace(0, 20, 20001)
    d = repeating_sequence(t, [0.0, 0.3, 2.0], [0.0, 3.0, -1.0], start=0.0, gain=0.5)
    period = 2000  # samples in 2 s at 1 ms
    # periodicity exactly (up to the rounding of t mod 2)
    np.testing.assert_allclose(d[period:], d[:-period], atol=1e-9)
    assert d.max() == pytest.approx(1.5, abs=1e-12)
    # the minimum -0.5 sits at the wrap t = 2 s, which takes the next period's value 0; the last
    # sample before it (1.999 s) is 0.5 * 4 * 1e-3 / 1.7 = 1.18e-3 above -0.5
    assert d.min() == pytest.approx(-0.5 + 0.5 * 4e-3 / 1.7, abs=1e-9)


def test_bad_breakpoints_rejected():
    with pytest.raises(ValueError):
        repeating_sequence([0.0], [0.5, 1.0], [0, 1])
    with pytest.raises(ValueError):
        repeating_sequence([0.0], [0, 2, 1], [0, 1, 2])
