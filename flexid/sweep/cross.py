"""Cross-evaluation: every tuned controller of a sweep on every FD beam of the sweep.

A controller tuned at one payload (or damping, or beam) is run on the FD beam of every other
point by the evaluate stage's own numerics, :func:`flexid.control.evaluation.evaluate_controllers`
with the ``fd`` plant only: the beam at its FD step under a zero-order hold at the controller's
sample time, the controller as tuned (PID or 2-DOF PID, notch and ``tune.shaper`` included), the step and the
disturbed run of the controller's own ``evaluate`` section, and the same step metrics
(docs/contract.md §3–4). On its own beam a controller therefore reproduces its point's
``report.json`` FD entry exactly.

Pure numerical core on already-read documents (:mod:`flexid.documents`): the controller point's
``report.json`` (model, controller, gains, N, Ts, reference, horizon samples, normalisation, cost)
and its validated ``evaluate`` section, its ``tune/result.json`` shaper (when it has one), and the
plant point's ``simulate/summary.json`` (the beam).
"""

from __future__ import annotations

import numpy as np
import orjson

from flexid.control.evaluation import evaluate_controllers
from flexid.control.pid import CONTROLLERS, Notch
from flexid.control.shaping import grid_shaper_from_document
from flexid.control.tuning import BeamSource, fd_hold
from flexid.documents import Report, ShaperDocument, Summary
from flexid.errors import DataError
from flexid.plant.excitation import repeating_sequence

#: summary.json keys that define the FD plant (the seed's noise does not change the beam)
PLANT_KEYS = ("beam", "sections", "sample_time", "damping_ratio")
#: per-entry metrics of the cross table (the undisturbed step on the beam; report.json's fd entry)
CROSS_METRICS = ("rise_time", "overshoot_percent", "settling_time", "peak", "cost")


#: the keys of report.json the cross-evaluation needs that its document leaves optional (null when absent)
NEEDED = ("nk", "cost", "samples", "reference", "filter_coefficient", "normalization", "model")


def plant_key(summary: Summary) -> bytes:
    """Canonical bytes of the beam a ``summary.json`` describes (equal for points sharing the plant)."""
    return orjson.dumps(summary.model_dump(include=set(PLANT_KEYS)), option=orjson.OPT_SORT_KEYS)


def fd_entries(report: Report, evaluate_cfg, summary: Summary, shaper: ShaperDocument | None = None) -> dict:
    """Every controller of one point's ``report.json`` on the FD beam of one ``summary.json``.

    Parameters
    ----------
    report : Report
        The controller's point's ``evaluate/report.json``.
    evaluate_cfg : EvaluateConfig
        That point's ``evaluate`` section (disturbance, settling band, rise limits).
    summary : Summary
        The plant's point's ``simulate/summary.json``.
    shaper : ShaperDocument, optional
        The controller point's ``tune/result.json`` ``shaper`` (``tune.shaper``, on the reference), as
        the evaluate stage applies it; None without one.

    Returns
    -------
    dict
        optimiser -> the ``report.json`` ``controllers.<opt>.fd`` entry of that controller on that beam.
    """
    if missing := [k for k in NEEDED if getattr(report, k) is None]:
        raise DataError(f"report.json has no {', '.join(missing)}: rerun evaluate")
    Ts, controller = report.sample_time, report.controller
    gains = {opt: tuple(report.controllers[opt].gains[g] for g in CONTROLLERS[controller])
             for opt in report.optimizers}
    notch = Notch.from_document(report.notch, Ts) if report.notch is not None else None
    beam = BeamSource.from_summary(summary)
    hold = fd_hold(Ts, beam.time_step)
    ss = beam.state_space(beam.damping_ratio, beam.props.payload_mass)
    t = np.arange(report.samples) * Ts
    dcfg = evaluate_cfg.disturbance
    d = repeating_sequence(t, dcfg.times, dcfg.values, start=dcfg.start, gain=dcfg.gain)
    norm = report.normalization
    controllers, _ = evaluate_controllers(
        a=np.asarray(report.model.a, dtype=float), b=np.asarray(report.model.b, dtype=float), nk=report.nk, Ts=Ts,
        N=report.filter_coefficient, controller=controller, gains=gains, r=np.full(t.size, report.reference), d=d,
        cfg=evaluate_cfg.model_copy(update={"plants": ["fd"]}), cost_kind=report.cost, u_scale=norm.u_scale,
        y_scale=norm.y_scale, fd=(ss, hold, beam.time_step), notch=notch,
        shaper=None if shaper is None else grid_shaper_from_document(shaper))
    return {opt: controllers[opt]["fd"] for opt in gains}


def cross_point(point: str, tuned_on: str, report: Report, config_path: str, plants: list[tuple[str, Summary]],
                shaper: ShaperDocument | None = None) -> list[dict]:
    """Every controller of one point on every plant ``(label, summary.json)``: rows of the cross table.

    ``config_path`` is the point's materialised config (its ``evaluate`` section is used); ``shaper`` its
    ``tune/result.json`` shaper (None without ``tune.shaper``).
    """
    from flexid.settings import load_config

    evaluate_cfg = load_config(config_path)[0].evaluate
    out = []
    for label, summary in plants:
        try:
            fd, error = fd_entries(report, evaluate_cfg, summary, shaper), None
        except DataError as exc:  # e.g. a controller sample time that is not a whole number of FD steps
            fd, error = {}, str(exc)
        for opt in report.optimizers:
            m = fd.get(opt, {})
            out.append({"controller": point, "optimizer": opt, "tuned_on": tuned_on, "plant": label,
                        "stable": m.get("stable"), "spectral_radius": m.get("spectral_radius"),
                        **{k: m.get(k) for k in CROSS_METRICS}, "error": error})
    return out
