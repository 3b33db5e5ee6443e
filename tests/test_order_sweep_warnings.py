"""An order sweep warns once per kind of problem, naming every order that has it, not once per order.

The paper path (configs/paper.yaml: orders 2, 4, 6, 8 on a rigid body without built-in
integrators) printed "order N: poles on or outside the unit circle" four times on every run.
"""

import dataclasses

import numpy as np

from flexid.ident.arx import ArxModel, simulate
from flexid.ident.workflow import fit_order, prepare, sweep, sweep_warnings, validate


def _growing_mode_data():
    """A record of an ARX system with poles 1.0005 and 0.6: the slow growth stays bounded over 4000 samples
    (1.0005^4000 ≈ 7.4), so every order fitted to it is unstable without diverging."""
    rng = np.random.default_rng(1)
    u = rng.standard_normal(4000)
    true = ArxModel([-(1.0005 + 0.6), 1.0005 * 0.6], [1.0, 0.5], 0.01)
    y = simulate(true, u)
    return prepare(u, y + 1e-6 * np.std(y) * rng.standard_normal(y.size), 0.01)


def test_poles_outside_the_unit_circle_on_every_order_are_one_warning_line():
    result = sweep(_growing_mode_data(), [2, 3, 4], initial_covariance="exact")
    # each order's fit keeps its own warning; the sweep's (what the identify stage prints) is one line
    assert all(len(f.warnings) == 1 and "unit circle" in f.warnings[0] for f in result.fits)
    lines = [w for w in result.warnings if "unit circle" in w]
    assert len(lines) == 1, result.warnings
    assert lines[0].startswith("orders 2, 3, 4: poles on or outside the unit circle (largest magnitude ")
    # the magnitudes listed are each order's, in order (the true pole 1.0005 to the printed 9 digits)
    listed = lines[0].split("largest magnitude ")[1].split(")")[0].split(", ")
    assert [float(v) for v in listed] == [float(f"{f.model.max_pole_magnitude:.9g}") for f in result.fits]
    assert all(abs(float(v) - 1.0005) < 1e-6 for v in listed)


def test_diverging_free_runs_of_several_orders_are_one_warning_line():
    rng = np.random.default_rng(0)
    u = rng.standard_normal(3000)
    data = prepare(u, simulate(ArxModel([-1.5, 0.7], [1.0, 0.5], 0.01), u), 0.01)
    good = fit_order(data, 2)
    fits = [good]
    for order in (3, 4):  # poles 1.1 ± 0.3j: the free run diverges
        bad = ArxModel([-2.2, 1.1], [1.0, 0.5], data.sample_time)
        fits.append(dataclasses.replace(good, order=order, model=bad, **validate(data, bad, label=f"order {order}")))
    lines = sweep_warnings(fits, 1.0e6)
    diverging = [w for w in lines if "diverges" in w]
    assert len(diverging) == 1 and diverging[0].startswith("orders 3, 4: the free-run simulation diverges"), lines
    assert not any("unit circle" in w for w in lines)  # a diverging order is not also warned as unstable


def test_a_single_order_keeps_its_own_wording():
    result = sweep(_growing_mode_data(), [2], initial_covariance="exact")
    assert result.warnings == result.fits[0].warnings
