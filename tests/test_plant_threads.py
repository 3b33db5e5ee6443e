"""RobustCost's plants side by side (flexid.threads.TaskThreads): the same numbers, bit for bit,
whatever the number of threads, and the thread count's setting (FLEXID_PLANT_THREADS).

Exact equality (no tolerance) is the claim: every plant's kernel call, Nyquist scan and Ms
refinement reads shared inputs and writes only its own arrays, so the threads change when each
plant is computed, never what.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from flexid.control.pid import Notch, PIDStructure
from flexid.control.robust import RobustCost, fd_plant, model_plant
from flexid.control.tuning import BeamSource
from flexid.errors import UserError
from flexid.plant.beam import BeamProperties
from flexid.threads import (
    PLANT_THREADS_VARIABLE,
    TaskThreads,
    available_cpus,
    plant_threads,
)

DATA = json.loads((Path(__file__).parent / "data" / "recommended_model.json").read_text())
TS = DATA["sample_time"]


def _beam() -> BeamSource:
    """The FD beam of DATA's ``summary``: the part of simulate/summary.json a BeamSource is built from."""
    s = DATA["summary"]
    return BeamSource(BeamProperties(**s["beam"]), s["sections"], s["sample_time"], s["damping_ratio"])


@pytest.fixture(scope="module")
def plants():
    beam = _beam()
    norm = DATA["normalization"]
    hold = int(round(TS / beam.time_step))
    out = [model_plant(DATA["a"], DATA["b"], DATA["nk"], TS, norm["u_scale"])]
    for z in (0.002, 0.01):
        for m in (0.0, 0.02):
            out.append(fd_plant(beam.state_space(z, m), hold, norm["u_scale"], norm["y_scale"], damping_ratio=z,
                                payload_mass=m))
    return out


def _cost(plants):
    notch = Notch(sorted(m["frequency_hz"] for m in DATA["modes"])[0], 0.05, 0.5, TS)
    return RobustCost(plants, PIDStructure(10.0, TS, two_dof=True, notch=notch), 2000, 1.0, "itae",
                      load_amplitude=0.2, load_weight=1.0,
                      # loose enough that some random candidates are feasible
                      constraints={"overshoot_percent": 20.0, "settling_time": 6.0, "peak_torque": 2.0,
                                   "sensitivity_peak": 4.0, "gain_margin_db": 3.0})


def _evaluations(plants, threads, monkeypatch, G):
    monkeypatch.setenv(PLANT_THREADS_VARIABLE, str(threads))
    rc = _cost(plants)
    return rc.evaluate(G), rc.evaluate(G, radius=True), rc(G), rc.simulate(G[:4])


def test_robust_cost_is_the_same_bit_for_bit_on_one_and_on_several_threads(plants, monkeypatch):
    G = np.array([0, 0, 0, 0.0]) + np.array([8, 8, 3, 2.0]) * np.random.default_rng(21).random((40, 4))
    one = _evaluations(plants, 1, monkeypatch, G)
    for threads in (2, 5):
        many = _evaluations(plants, threads, monkeypatch, G)
        for a, b in zip(one[:2], many[:2]):
            for name in ("value", "cost", "plant_cost", "violation", "stable", "spectral_radius"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{threads}: {name}")
            for key in a.metrics:
                np.testing.assert_array_equal(a.metrics[key], b.metrics[key], err_msg=f"{threads}: {key}")
        np.testing.assert_array_equal(one[2], many[2])
        for key in one[3]:
            np.testing.assert_array_equal(one[3][key], many[3][key], err_msg=key)
    ev = one[0]
    # not vacuous: stable and unstable, feasible and infeasible candidates, Ms refined on every plant
    assert ev.feasible.any() and (~ev.feasible & (ev.value < 2)).any() and (ev.value >= 2).any()
    assert np.isfinite(ev.metrics["sensitivity_peak"]).all()


def test_task_threads_return_the_results_in_the_order_of_the_tasks():
    items = list(range(23))
    assert TaskThreads(3).map(lambda x: x * x, items) == [x * x for x in items]
    assert TaskThreads(1).map(str, items) == [str(x) for x in items]


def test_task_threads_pass_on_a_tasks_exception():
    def fail(x):
        if x == 2:
            raise ValueError("task 2")
        return x

    with pytest.raises(ValueError, match="task 2"):
        TaskThreads(2).map(fail, range(4))


def test_plant_threads_default_to_the_idle_cpus_capped_by_the_plants():
    cpus = available_cpus()
    assert plant_threads(5, {}, load=1.0) == min(5, cpus)  # this process alone
    assert plant_threads(5, {}, load=0.2) == min(5, cpus)
    assert plant_threads(5, {}, load=cpus + 4.0) == 1  # every core busy with other work
    assert plant_threads(5, {}, load=2.0) == max(1, min(5, cpus - 1))
    assert plant_threads(1, {}, load=0.0) == 1
    assert plant_threads(5, {PLANT_THREADS_VARIABLE: "3"}, load=50.0) == 3  # the user's choice, whatever the load
    assert plant_threads(2, {PLANT_THREADS_VARIABLE: "8"}) == 2
    assert plant_threads(5, {PLANT_THREADS_VARIABLE: " "}, load=1.0) == min(5, cpus)


@pytest.mark.parametrize("value", ["0", "-1", "two", "1.5"])
def test_a_bad_plant_thread_count_names_the_variable_and_what_is_allowed(value):
    with pytest.raises(UserError, match=rf"{PLANT_THREADS_VARIABLE}='{value}': must be a positive integer"):
        plant_threads(5, {PLANT_THREADS_VARIABLE: value})


def test_sweep_workers_get_their_share_of_the_cores_for_the_plant_threads(monkeypatch):
    """Two worker processes on the machine's cores: each runs its plants on cores // 2 threads (at
    least 1), unless the user set the variable."""
    import os

    from flexid.sweep.runner import _client

    monkeypatch.delenv(PLANT_THREADS_VARIABLE, raising=False)
    for env, expected in ((None, str(max(1, available_cpus() // 2))), ("3", "3")):
        if env is not None:
            monkeypatch.setenv(PLANT_THREADS_VARIABLE, env)
        client, cluster = _client(None, 2, False)
        try:
            seen = set(client.run(lambda: os.environ.get(PLANT_THREADS_VARIABLE)).values())
        finally:
            client.close()
            cluster.close()
        assert seen == {expected}
