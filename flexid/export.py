"""``flexid export CONFIG``: the tuned-on ARX plant and the controllers as MATLAB ``model.mat`` and ``model.npz``.

Writes ``<run>/export/model.mat`` (:func:`scipy.io.savemat`) and ``<run>/export/model.npz``
with a manifest, like a stage (docs/contract.md §2.1, §3): both files appear together or not at all,
and ``flexid runs`` reports the export stale once ``identify/model.json`` or
``tune/result.json`` changes. Identify and tune must be current.

Contents (normalised units, as the gains were tuned; ``u_scale``, ``y_scale`` convert)::

    A        [1, a1 … a_na]                  A(q⁻¹), integrators expanded
    B        [zeros(1, nk), b1 … b_nb]       b[j] multiplies u(t − nk − j) (docs/contract.md §2.1)
    Ts, nk, na, nb, order, u_scale, y_scale
    ga, pso, de (those in result.json): struct controller, Kp, Ki, Kd, b, N, Tf = 1/N, Ts, cost, feasible
                                        (controller: 'pid' (eq. 24) or 'pid2dof', tune.controller;
                                        b = 1 for the eq. 24 PID, the set-point weight for pid2dof;
                                        feasible = 1 when every tune.constraints limit held on every
                                        tuning plant, 0 for the least-violating infeasible candidate;
                                        notch_num, notch_den with a notch on the measurement;
                                        shaper_times (s), shaper_amplitudes, shaper_fir with
                                        tune.shaper on the reference, docs/shaping.md)

In MATLAB (System Identification and Control System toolboxes)::

    S = load('model.mat');  c = S.ga;
    G  = ss(tf(idpoly(S.A, S.B, 1, 1, 1, 0, S.Ts)));  % the ARX model, normalised units
    z  = tf('z', S.Ts);
    Cy = pid(c.Kp, c.Ki, c.Kd, c.Tf, S.Ts, ...
             'IFormula', 'ForwardEuler', 'DFormula', 'ForwardEuler');  % eq. 24, on the measurement
    Cr = Cy;                                          % eq. 24 (c.controller 'pid'): Cr = Cy before the notch
    if strcmp(c.controller, 'pid2dof'), Cr = c.b*c.Kp + c.Ki*S.Ts/(z - 1); end
    if isfield(c, 'notch_num'), Cy = Cy * tf(c.notch_num, c.notch_den, S.Ts); end
    if isfield(c, 'shaper_fir'), Cr = Cr * tf(c.shaper_fir, [1 zeros(1, numel(c.shaper_fir) - 1)], S.Ts); end
    T  = ss(Cr) * feedback(G, ss(Cy));                % y/r, u = Cr r - Cy y (docs/contract.md §4)

``controller.json``, ``flexid_controller.h`` and ``flexid_controller.c``: the controllers as a
realisation, difference equations and C99 code for a real-time target (:mod:`flexid.controller_c`).

``model.npz`` holds the same arrays, the structs flattened to ``ga.Kp``, ``ga.Ki``, … (``ga.controller`` a
string array: ``str(npz["ga.controller"])``). Both files
are byte-for-byte reproducible (fixed MAT header text, fixed zip timestamps).
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from flexid import __version__
from flexid.api import Run
from flexid.control.shaping import shaper_export_fields
from flexid.controller_c import c_sources, controller_document
from flexid.errors import UpstreamError
from flexid.store.commit import stage_output
from flexid.store.folder import RunFolder

STAGE = "export"
#: the 116-byte descriptive text at the start of a MAT 5 file; scipy writes the clock time there
MAT_HEADER_TEXT = f"MATLAB 5.0 MAT-file, written by flexid {__version__} (flexid export)"
#: zip member timestamp of model.npz (the earliest a zip file can hold), so the file is reproducible
NPZ_DATE_TIME = (1980, 1, 1, 0, 0, 0)


def export_contents(run: Run) -> dict[str, Any]:
    """The variables of model.mat: plant polynomials, scales and one struct (dict) per optimiser.

    The plant is the one in ``tune/result.json``, i.e. the model the gains were tuned on
    (identify's selected model unless ``tune.model_order`` picked another order).
    """
    result = run.document("tune", "result")[1]
    scales = run.model
    if result.nk is None:
        raise UpstreamError(f"{run.folder.path('tune', 'result')}: unexpected content\n  nk: required key is missing",
                            run.command("tune"))
    a, b = np.array(result.a, dtype=float), np.array(result.b, dtype=float)
    out: dict[str, Any] = {
        "A": np.concatenate([[1.0], a]),
        "B": np.concatenate([np.zeros(result.nk), b]),
        "Ts": result.sample_time,
        "nk": float(result.nk),
        "na": float(a.size),
        "nb": float(b.size),
        "order": float(scales.order if result.model_order is None else result.model_order),
        "u_scale": scales.u_scale,
        "y_scale": scales.y_scale,
    }
    # tune.shaper on the reference (docs/shaping.md): shaper_times (s), shaper_amplitudes and shaper_fir
    # (H(z) = Σ A_i z^(−n_i), coefficients of z⁰, z⁻¹, …); nothing without a shaper
    shaper = {f"shaper_{k}": v for k, v in shaper_export_fields(result.shaper).items() if k != "samples"}
    for name, c in run.controllers.items():
        out[name] = {
            "controller": c.controller, "Kp": c.kp, "Ki": c.ki, "Kd": c.kd, "b": 1.0 if c.b is None else c.b,
            "N": c.N, "Tf": 1.0 / c.N, "Ts": c.Ts, "cost": c.cost,
            "feasible": 0.0 if c.feasible is False else 1.0,
        }
        nf = c.notch_polynomials()
        if nf is not None:  # F(z) on the measurement, descending powers of z
            out[name]["notch_num"], out[name]["notch_den"] = nf
        out[name].update(shaper)
    return out


def limit_notes(config) -> list[str]:
    """A note when ``export.torque_limits`` exclude 0: the generated step clamps the controller's output at rest
    (u = 0, no error) to the nearer limit, a constant torque on an arm that was at rest."""
    limits = config.export.torque_limits if config.export is not None else None
    if limits is None or limits[0] <= 0.0 <= limits[1]:
        return []
    lo, hi = limits
    return [f"note: export.torque_limits [{lo:g}, {hi:g}] exclude 0: at rest (u = 0) the exported controller's "
            f"output is clamped to {lo if lo > 0 else hi:g}, a constant input; give limits around 0 (min ≤ 0 ≤ max)"]


def infeasible_notes(run: Run) -> list[str]:
    """One line per exported controller that did not meet ``tune.constraints``, or that tune found unstable on a
    tuning plant (result.json ``stable: false``: no candidate stabilised every one, with or without constraints;
    model.mat's ``feasible`` is 1 for it when unconstrained), as report.md says them (the CLI prints them)."""
    tuned = run.result_document.controllers()
    notes = []
    for name, c in run.controllers.items():
        entry = tuned.get(name)
        if entry is not None and entry.stable is False:
            notes.append(f"note: {name.upper()} is UNSTABLE on {', '.join(entry.unstable_on) or 'a tuning plant'} "
                         f"(tune/result.json: no candidate stabilised every tuning plant; exported as the least "
                         f"unstable one, not a tuned controller)")
        elif c.feasible is False:
            notes.append(f"note: {name.upper()} is infeasible (violates {', '.join(c.violated) or 'a constraint'}; "
                         f"exported as the least-violating candidate, feasible = 0)")
    return notes


def unstable_notes(run: Run) -> list[str]:
    """One line per exported controller whose loop evaluate found unstable on the model or the FD beam, and one per
    controller unstable on some of evaluate's FD beam variants or uncertain models (report.json ``robustness``,
    ``model_robustness``), when evaluate's numbers are current for this tune (the CLI prints them); none when evaluate
    has not run or is stale. Its figures are not checked, as identify's and tune's are not (a deleted or edited figure
    changes no number)."""
    if run.folder.staleness("evaluate", run.config, figures=False) is not None:
        return []
    report = run.document("evaluate", "report")[1]
    notes = []
    for name in run.controllers:
        for plant, loop in (("the identified model", report.controllers[name].model), ("the FD beam", report.controllers[name].fd)):
            if loop is not None and not loop.stable:
                rho = "" if loop.spectral_radius is None else f", spectral radius {loop.spectral_radius:.8g}"
                notes.append(f"note: {name.upper()}'s loop is unstable on {plant} (evaluate/report.json{rho}): "
                             f"check it before it drives the rig")
        for key, what, label in (("robustness", "FD beam variants", _variant_label),
                                 ("model_robustness", "uncertain models", lambda row: row.plant)):
            rows = [row for row in getattr(report, key) if row.optimizer == name]
            bad = [label(row) for row in rows if not row.stable]
            if bad:
                shown = "; ".join(bad[:3]) + ("; ..." if len(bad) > 3 else "")
                notes.append(f"note: {name.upper()}'s loop is unstable on {len(bad)} of its {len(rows)} {what} "
                             f"(evaluate/report.json {key}: {shown}): check it before it drives the rig")
    return notes


def _variant_label(row) -> str:
    return f"payload_mass {row.payload_mass:g} kg, damping_ratio {row.damping_ratio:g}"


def mat_bytes(contents: dict[str, Any]) -> bytes:
    """``contents`` as a MAT 5 file (uncompressed, row vectors), with a fixed header text."""
    from scipy.io import savemat

    buf = io.BytesIO()
    savemat(buf, contents, format="5", oned_as="row", do_compression=False)
    data = bytearray(buf.getvalue())
    data[:116] = MAT_HEADER_TEXT.encode("ascii").ljust(116, b" ")
    return bytes(data)


def flat_arrays(contents: dict[str, Any]) -> dict[str, np.ndarray]:
    """The variables with each struct flattened to ``name.field`` (the members of model.npz)."""
    flat: dict[str, np.ndarray] = {}
    for key, value in contents.items():
        if isinstance(value, dict):
            for field, v in value.items():
                flat[f"{key}.{field}"] = np.asarray(v) if isinstance(v, str) else np.asarray(v, dtype=float)
        else:
            flat[key] = np.asarray(value, dtype=float)
    return flat


def npz_bytes(contents: dict[str, Any]) -> bytes:
    """An ``np.load``-readable .npz of :func:`flat_arrays` with fixed member timestamps."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, arr in flat_arrays(contents).items():
            member = io.BytesIO()
            np.lib.format.write_array(member, arr, allow_pickle=False)
            zf.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=NPZ_DATE_TIME), member.getvalue())
    return buf.getvalue()


def export_run(folder: RunFolder, config: Any) -> dict[str, Path]:
    """Write ``export/model.mat``, ``model.npz``, ``controller.json`` and ``flexid_controller.h/.c`` of a run
    whose identify and tune are current; returns their paths by catalogue key.

    Raises
    ------
    flexid.errors.UpstreamError
        identify or tune is missing or stale (the message names the command to run first; their
        figures are not checked), or their JSON is corrupt.
    flexid.errors.UserError
        ``<run>/export`` is a file, not a folder.
    """
    # their numbers must be current; a deleted or edited figure does not change them
    folder.require_current("identify", config, figures=False)
    folder.require_current("tune", config, figures=False)
    run = Run(folder, config)
    contents = export_contents(run)
    inputs = [folder.path("identify", "model"), folder.path("tune", "result")]
    controller = controller_document(run)
    header, source = c_sources(controller, __version__)
    with stage_output(folder, STAGE, config, inputs) as out:
        out.artifact("mat").write_bytes(mat_bytes(contents))
        out.artifact("npz").write_bytes(npz_bytes(contents))
        out.write_json("controller", controller)  # and the C99 controller (flexid/controller_c.py)
        out.artifact("c_header").write_bytes(header.encode())
        out.artifact("c_source").write_bytes(source.encode())
    return {key: folder.path(STAGE, key) for key in ("mat", "npz", "controller", "c_header", "c_source")}
