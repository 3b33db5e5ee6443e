"""Two checks a mutation probe showed were missing (issue 21, "test gaps"), each against an
independent reference in tests/references.py:

* RLS with ``initial_covariance: exact`` starts at the first full-rank snapshot, and the
  trajectory before and after that start is the row-by-row recursion of eqs. 12–14;
* the *registered* ``prbs`` excitation (the registry entry and ``generate_excitation``, as the
  simulate stage calls them, on the settings a config validates to) switches only on its clock grid.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexid.ident.arx import rls
from flexid.plant.excitation import EXCITATIONS, generate_excitation
from flexid.settings import validate_config
from tests.references import clock_grid, sequential_exact_rls

BETA = np.array([1.95, -0.8])


def _regression(near_singular: bool) -> tuple[np.ndarray, np.ndarray]:
    """60 rows, 2 parameters; the first 7 rows are collinear ([x, 2x]), exactly or to 1e-14."""
    rng = np.random.default_rng(7)
    phi = rng.normal(size=(60, 2))
    x = rng.normal(size=7)
    phi[:7, 0] = x
    phi[:7, 1] = 2.0 * x * (1.0 + (1e-14 * rng.normal(size=7) if near_singular else 0.0))
    target = phi @ BETA + 0.01 * rng.normal(size=60)
    return phi, target


@pytest.mark.parametrize("near_singular", [False, True], ids=["exactly_singular_start", "nearly_singular_start"])
def test_exact_rls_starts_at_the_first_full_rank_snapshot_with_the_recursions_trajectory(near_singular):
    phi, target = _regression(near_singular)
    res = rls(phi, target, initial_covariance="exact", snapshots=12)
    # 12 snapshots of 5 rows each (documented: equally spaced in rows, the last at row 60)
    assert res.samples.tolist() == list(range(5, 61, 5))
    start, trajectory = sequential_exact_rls(phi, target, res.samples)
    # the first 5 rows are collinear (rank 1); rows 8-10 complete the rank: the batch start is 10 rows
    assert start == 10 and res.start == start
    # QR blocks vs rank-one updates: equal up to rounding × cond(Φ)² (≈ 1e2 here), so 1e-8 relative is
    # loose; a start one snapshot early puts the near-singular solution (entries ≈ ±50, or an error) there
    np.testing.assert_allclose(res.trajectory, trajectory, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(res.trajectory[0], trajectory[1], rtol=1e-8)  # before the start: the start's β
    np.testing.assert_allclose(res.theta, np.linalg.lstsq(phi, target, rcond=None)[0], rtol=1e-8)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_registered_prbs_switches_only_on_its_clock_grid(seed):
    # Δt = 2^-14 s, clock = 2.5 Δt, start = 2 Δt: exact in binary, and edges fall between samples
    # (rounded half up), so a generator that switches every sample or ignores the rounding is caught
    dt = 2.0**-14
    clock, start, amplitude, n = 2.5 * dt, 2 * dt, 0.3, 400
    cfg = validate_config({"simulate": {"time_step": dt, "duration": n * dt, "sections": 4,
                                        "torque": {"kind": "prbs", "amplitude": amplitude, "clock": clock, "start": start}}})
    settings = cfg.simulate.torque
    assert cfg.simulate.samples == n
    entry = EXCITATIONS["prbs"]
    rng = lambda: np.random.default_rng(np.random.SeedSequence(seed))  # noqa: E731
    torque = entry.generate(settings, n, dt, rng())
    np.testing.assert_array_equal(generate_excitation(settings, n, dt, rng()), torque)  # the stage's call

    grid = clock_grid(n, dt, clock, start)
    s = grid[0]
    assert s == 2 and grid[1:4] == [5, 7, 10]  # 2 + ⌊2.5j + ½⌋: the edges at 2.5, 5.0, 7.5 samples
    assert np.all(torque[:s] == 0.0) and np.all(np.abs(torque[s:]) == amplitude)
    switches = np.flatnonzero(np.diff(torque)) + 1
    assert set(switches.tolist()) <= set(grid), sorted(set(switches.tolist()) - set(grid))[:10]
    # independent signs per period: about half of the 159 edges switch; far from none and from all
    assert 40 < switches.size - 1 < 120
