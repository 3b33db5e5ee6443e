"""Cross-evaluation: every tuned controller of a sweep on every FD beam of the sweep.

A controller tuned at one payload (or damping, or beam) is run on the FD beam of every other
point, with the same closed loop as the evaluate stage (:func:`flexid.control.loops.build_fd_loop`,
:func:`flexid.control.loops.simulate_fd_loop`: the beam at its FD step under a zero-order hold at the
controller's sample time, DESIGN.md §4) and the same step metrics (:func:`flexid.control.metrics.step_info`
with the final value = DC gain × reference for a stable loop, the cost of eq. 25 by
:func:`flexid.control.cost.loop_cost`). The step only, without the disturbance.

Pure numerical core on already-read documents: ``report.json`` of the controller's point (gains,
N, Ts, reference, horizon samples, normalisation, settling band and rise limits) and
``simulate/summary.json`` of the plant's point (the beam).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import orjson

from flexid.plant.beam import BeamProperties, build_fd_model
from flexid.control.loops import build_fd_loop, simulate_fd_loop
from flexid.control.cost import loop_cost
from flexid.control.metrics import step_info

#: summary.json keys that define the FD plant (the seed's noise does not change the beam)
PLANT_KEYS = ("beam", "sections", "sample_time", "damping_ratio")
#: per-entry metrics of the cross table
CROSS_METRICS = ("rise_time", "overshoot_percent", "settling_time", "peak", "cost")


def plant_key(summary: Mapping) -> bytes:
    """Canonical bytes of the beam a ``summary.json`` describes (equal for points sharing the plant)."""
    return orjson.dumps({k: summary.get(k) for k in PLANT_KEYS}, option=orjson.OPT_SORT_KEYS)


def fd_state_space(summary: Mapping):
    """The FD beam of a ``simulate/summary.json`` as its discrete LTI system at the FD step (Δt).

    Returns
    -------
    ss : flexid.plant.beam.DiscreteStateSpace
        ``x⁺ = A x + B τ`` (τ in N m), rows of ``C``: hub angle (rad), tip displacement (m), tip deflection (m).
    time_step : float
        Δt, s.
    """
    beam = summary["beam"]
    props = BeamProperties(**{k: float(beam[k]) for k in
                              ("length", "flexural_rigidity", "mass_per_length", "hub_inertia", "payload_mass")})
    dt = float(summary["sample_time"])
    model = build_fd_model(props, int(summary["sections"]), dt, float(summary.get("damping_ratio", 0.0)))
    return model.state_space(), dt


def fd_step(report: Mapping, optimizer: str, ss, fd_time_step: float) -> dict:
    """Step response metrics of one tuned controller (from its ``report.json``) on one FD beam.

    Parameters
    ----------
    report : mapping
        The controller's point's ``evaluate/report.json``.
    optimizer : str
        Which controller of it (``ga``, ``pso``, ...).
    ss : DiscreteStateSpace
        The FD beam (:func:`fd_state_space`).
    fd_time_step : float
        Δt of ``ss``, s.

    Returns
    -------
    dict
        ``stable``, ``spectral_radius`` and :data:`CROSS_METRICS` (s, %, normalised output, cost
        of the controller's ``tune.cost``), or ``error`` if the sample times do not fit.
    """
    Ts = float(report["sample_time"])
    hold = int(round(Ts / fd_time_step))
    if hold < 1 or abs(hold * fd_time_step - Ts) > 1e-9 * Ts:
        return {"stable": None, "spectral_radius": None, **{m: None for m in CROSS_METRICS},
                "error": f"controller sample time {Ts:g} s is not a whole number of FD steps of {fd_time_step:g} s"}
    gains = report["controllers"][optimizer]["gains"]
    if float(gains.get("b", 1.0)) != 1.0:
        return {"stable": None, "spectral_radius": None, **{m: None for m in CROSS_METRICS},
                "error": "2-DOF controllers (b != 1) are not cross-evaluated"}
    norm = report["normalization"]
    r0 = float(report["reference"])
    K = int(report["samples"])
    loop = build_fd_loop(ss.A, ss.B, ss.C, fd_time_step=fd_time_step, hold=hold,
                         kp=float(gains["kp"]), ki=float(gains["ki"]), kd=float(gains["kd"]),
                         N=float(report["filter_coefficient"]),
                         u_scale=float(norm["u_scale"]), y_scale=float(norm["y_scale"]))
    r = np.full(K, r0)
    with np.errstate(over="ignore", invalid="ignore"):
        resp = simulate_fd_loop(loop, r)
    rho = loop.spectral_radius
    stable = bool(np.isfinite(rho) and rho < 1.0)
    dc = loop.dc_gain("y")
    final = dc * r0 if stable and np.isfinite(dc) else r0
    info = step_info(resp.t, resp.y, final_value=final, reference=r0,
                     settling_band=float(report["settling_band"]), rise_limits=tuple(report["rise_limits"])).as_dict()
    info["cost"] = loop_cost(r - resp.y, Ts, str(report.get("cost", "mse")))
    return {"stable": stable, "spectral_radius": rho, **{m: float(info[m]) for m in CROSS_METRICS}, "error": None}


def cross_point(point: str, tuned_on: str, report: Mapping, plants: list[tuple[str, Mapping]]) -> list[dict]:
    """Every controller of one point's ``report.json`` on every plant ``(label, summary.json)``."""
    out = []
    built = [(label, *fd_state_space(summary)) for label, summary in plants]
    for opt in report.get("optimizers", sorted(report["controllers"])):
        for label, ss, dt in built:
            out.append({"controller": point, "optimizer": opt, "tuned_on": tuned_on, "plant": label,
                        **fd_step(report, opt, ss, dt)})
    return out
