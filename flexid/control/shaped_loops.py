"""The shaper in the loop's reference path (docs/shaping.md): the shaped loops of the evaluate stage,
by superposition.

Every loop here is linear and time-invariant and starts from rest, and the shaper only acts on the
reference: the response to the shaped step ``r_k = R Σ_{n_i ≤ k} A_i`` is the same combination of
delayed unit-step responses, ``y_k = Σ_i A_i y^{step}_{k − n_i}`` (and the same for the control
signal, the torque and every beam output; at the FD step a controller sample's delay is ``hold``
FD steps). So shaping costs a few vector additions per impulse, not a second simulation, and the
feedback path (PID, notch: stability, Ms, margins) is the unshaped loop's. The tuning evaluator
(``RobustCost``) simulates the shaped reference sequence itself (its ``reference_sequence``); the
evaluate stage superposes (:func:`shape_runs`). The error and the cost
are those of the commanded step ``R − y``: the shaper's delay counts in the cost and the settling
time, as the controller's own lag does.
"""

from __future__ import annotations

from flexid.control.open_loop import closed_loop_residual
from flexid.control.shaping import GridShaper

__all__ = ["shape_runs", "pair_residuals"]


def shape_runs(runs: dict, shaper: GridShaper, reference: float, hold: int = 1) -> dict:
    """The evaluate stage's ``{"step", "disturbed"}`` records of one loop, with the shaper on the reference.

    ``step``: every signal superposed (the ``*_fine`` signals on the FD grid, ``hold`` FD steps per
    sample); ``disturbed`` (if given) = shaped step + (disturbed − step) (the disturbance's part is
    unshaped); ``e = reference − y`` in both.
    """
    step = runs["step"]
    fine = GridShaper(shaper.samples * int(hold), shaper.amplitudes, shaper.time_step / int(hold), shaper.design)
    out_step = {}
    for k, v in step.items():
        if k in ("t", "t_fine", "e"):
            out_step[k] = v
        elif k.endswith("_fine"):
            out_step[k] = fine.apply(v)
        else:
            out_step[k] = shaper.apply(v)
    out_step["e"] = reference - out_step["y"]
    dist = runs.get("disturbed")
    if dist is None:
        return {"step": out_step}
    out_dist = {k: (v if k in ("t", "t_fine") else out_step[k] + (dist[k] - step[k])) for k, v in dist.items()}
    out_dist["e"] = reference - out_dist["y"]
    return {"step": out_step, "disturbed": out_dist}


def pair_residuals(shaped: dict, unshaped: dict, t_shaped: float, t_unshaped: float) -> tuple[float, float, float]:
    """Largest |tip deflection| (m) of the shaped and the unshaped step response after both have settled.

    The window is common to both, from the later of the two settling times ``t_shaped``,
    ``t_unshaped`` (s; inf: never settled, then both residuals are nan). Returns the two residuals
    and the window's start.
    """
    start = max(float(t_shaped), float(t_unshaped))  # closed_loop_residual: nan from a start that is not finite
    return (closed_loop_residual(shaped["t_fine"], shaped["tip_deflection_fine"], start),
            closed_loop_residual(unshaped["t_fine"], unshaped["tip_deflection_fine"], start), start)
