"""``flexid runs`` (every run folder, each stage's status, headline numbers) and ``flexid show`` (one run).

Both read only JSON artifacts and manifests (and hash the files the manifests list), never
MCAP messages, and import no matplotlib (``flexid runs`` no scipy either), so they stay quick. Stage status is
:func:`flexid.store.folder.stage_status`: ``flexid runs`` looks at folders without their config
files, so there ``stale`` means a file changed or an upstream stage is not current; ``flexid
show CONFIG`` also compares each stage's config section.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable

from flexid import documents
from flexid.api import STATUS_STAGES, MissingStageError, Run, is_run_folder, open_run
from flexid.errors import UserError
from flexid.store import catalog
from flexid.text import mm, moves_text, number

__all__ = ["NOT_CURRENT_EXIT", "cost_cell", "find_runs", "headline", "runs_table", "show"]

#: how deep below --runs-dir run folders are looked for (``<sweep>/<point>/`` is two levels)
MAX_DEPTH = 2
#: FD beam modes listed by ``flexid show``
BEAM_MODES_SHOWN = 4
#: exit status of ``flexid show`` when a stage of the run is stale or failed (0: none is)
NOT_CURRENT_EXIT = 3
#: appended to every line ``flexid show`` prints from a stage that is stale or failed
NOT_CURRENT_MARK = "  [{status}]"


def find_runs(runs_dir: Path) -> list[Path]:
    """Run folders under ``runs_dir`` (a folder holding a stage folder or one being built), sorted, up to :data:`MAX_DEPTH` deep."""
    found: list[Path] = []

    def visit(folder: Path, depth: int) -> None:
        try:
            children = sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
        except OSError:
            return
        if folder != runs_dir and is_run_folder(folder):
            found.append(folder)
            return
        if depth < MAX_DEPTH:
            for child in children:
                visit(child, depth + 1)

    visit(runs_dir, 0)
    return found


def _fmt(v: Any) -> str:
    """A cell: ``yes``/``no`` for booleans, integers as they are, other numbers by :func:`flexid.text.number`."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    return number(v)


def cost_cell(c) -> str:
    """A controller's tuned cost, with ``(infeasible: Ms)`` when its constraints were not met."""
    note = c.infeasibility
    return _fmt(c.cost) + (f" ({note})" if note else "")


def _safe(fn: Callable[[], Any], problems: list[str] | None = None) -> Any:
    """``fn()``, or None when the artifact behind it is missing or malformed (a table cell shows '–'); what
    makes a present artifact unreadable is appended to ``problems`` (``flexid show`` prints it)."""
    try:
        return fn()
    except MissingStageError:
        return None
    except (UserError, OSError, KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        if problems is not None:  # one line: the reason, then the command that rewrites the artifact
            problems.append("; ".join(line.strip() for line in str(exc).splitlines() if line.strip()))
        return None


def evaluate_cost_name(report, run: Run) -> str:
    """The name of the cost evaluate reports per loop (``ITAE``, ``MSE``…): report.json's, else tune's, else ``cost``."""
    name = report.cost
    if name is None:
        name = _safe(lambda: run.result_document.cost)
    return name.upper() if isinstance(name, str) else "cost"


def _fit_percent(doc: documents.Model) -> float | None:
    """The fit %, of the validation when model.json has one (else its top-level ``fit_percent``)."""
    if doc.validation is not None and "fit_percent" in doc.validation.model_fields_set:
        return doc.validation.fit_percent
    return doc.fit_percent


def headline(run: Run, problems: list[str] | None = None) -> dict[str, Any]:
    """The numbers ``flexid runs`` prints for a run: order, fit %, cost and feasibility per optimiser, FD stability.

    Values are None where the artifact is missing or does not hold them; why a present one is unreadable is
    appended to ``problems`` (:func:`_safe`).
    """
    model = _safe(lambda: run.model, problems)
    controllers = _safe(lambda: run.controllers, problems) or {}
    report = _safe(lambda: run.report_document, problems)
    return {
        "order": model.order if model else None,
        "fit_percent": _fit_percent(model.document) if model else None,
        "cost": {name: c.cost for name, c in controllers.items()},
        "cost_cell": {name: cost_cell(c) for name, c in controllers.items()},
        "feasible": {name: c.feasible for name, c in controllers.items()},
        "fd_stable": {name: _safe(lambda name=name: report.controllers[name].fd.stable) for name in controllers},
    }


def _table(header: list[str], rows: Iterable[list[str]]) -> list[str]:
    """The lines of a text table: the header, a rule, a line per row, columns padded to their widest cell."""
    rows = [header] + list(rows)
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return lines


def runs_table(runs_dir: Path) -> str:
    """The text of ``flexid runs``: one row per run folder under ``runs_dir``.

    Raises
    ------
    UserError
        ``runs_dir`` is not a folder.
    """
    if not runs_dir.is_dir():
        raise UserError(f"{runs_dir}: no such runs folder (pass --runs-dir, or make a run with: flexid run CONFIG)")
    runs = [open_run(p, warn_stale=False) for p in find_runs(runs_dir)]
    if not runs:
        if any((runs_dir / s).is_dir() for s in STATUS_STAGES):
            return f"{runs_dir} is a run folder, not a folder of runs: --runs-dir {runs_dir.parent}, or flexid show CONFIG"
        return f"{runs_dir}: no run folders"
    status = {r.root: r.status() for r in runs}
    # simulate and the stages every config runs; ingest and adapt, which run for some configs only, when some run
    # has their folder (docs/contract.md)
    stages = [s for s in STATUS_STAGES if s == "simulate" or catalog.STAGES[s].when is None
              or any((r.root / s).is_dir() for r in runs)]
    unreadable: dict[Path, list[str]] = {r.root: [] for r in runs}
    heads = {r.root: headline(r, unreadable[r.root]) for r in runs}
    optimizers: list[str] = []
    for h in heads.values():
        optimizers += [o for o in h["cost"] if o not in optimizers]
    constrained = any(v is not None for h in heads.values() for v in h["feasible"].values())
    slash = f" ({'/'.join(optimizers)})" if optimizers else ""
    header = ["run", *stages, "order", "fit %", *(f"tuned cost {o}" for o in optimizers),
              *(["feasible" + slash] if constrained else []), "FD stable" + slash]
    rows = []
    for r in runs:
        h = heads[r.root]
        stable = "/".join(_fmt(h["fd_stable"].get(o)) for o in optimizers) if h["fd_stable"] else "–"
        feasible = ["/".join(_fmt(h["feasible"].get(o)) for o in optimizers) if h["feasible"] else "–"] if constrained else []
        rows.append([
            r.root.relative_to(runs_dir).as_posix(), *(status[r.root][s].status if s in status[r.root] else "–" for s in stages),
            _fmt(h["order"]), _fmt(h["fit_percent"]), *(h["cost_cell"].get(o, "–") for o in optimizers),
            *feasible, stable,
        ])
    # a run's status has its own first stage only (simulate or ingest)
    notes = [f"  {r.root.relative_to(runs_dir).as_posix()}/{s}: {st.status}: {st.reason}"
             for r in runs for s, st in status[r.root].items() if s in stages and st.status in ("stale", "failed", "running")]
    notes += [f"  {r.root.relative_to(runs_dir).as_posix()}: unreadable: {p}"  # a '–' that is not a missing stage
              for r in runs for p in dict.fromkeys(unreadable[r.root])]
    text = "\n".join(_table(header, rows))
    legend = ("without the config files, stale = a file changed since its stage ran or an upstream stage is not current\n"
              "(`flexid show CONFIG` also compares the config); failed = an interrupted write or an unreadable manifest;\n"
              "running = being written now by the process holding the run folder's lock")
    return text + "\n\n" + ("\n".join(notes) + "\n" if notes else "") + legend


def _marked(lines: list[str], status) -> list[str]:
    """``lines`` of one stage, each marked when that stage is stale or failed."""
    if status.status not in ("stale", "failed"):
        return lines
    return [line + NOT_CURRENT_MARK.format(status=status.status) if line else line for line in lines]


def show(run: Run) -> tuple[str, int]:
    """``(text, exit status)`` of ``flexid show``: stage status, model, modes, controllers, step metrics on model and
    FD; exit status :data:`NOT_CURRENT_EXIT` when a stage is stale or failed, or an artifact is there but unreadable
    (a last ``unreadable:`` line says which and why).

    Every line that comes from such a stage ends in ``[stale]`` (or ``[failed]``).
    """
    status = run.status()
    skip = _unconfigured(run, status)
    problems: list[str] = []
    out = [f"run {run.root}"] + _status_lines(run, status, skip)
    summary = _safe(lambda: run.summary_document, problems)
    if summary is not None and "simulate" in status:  # the FD beam's line (not for a recording)
        out += ["", *_marked([_beam_line(summary)], status["simulate"])]
    model = _safe(lambda: run.model, problems)
    if model is not None:
        out += ["", *_marked(_model_lines(model), status["identify"])]
    controllers = _safe(lambda: run.controllers, problems)
    if controllers:
        out += ["", *_marked(_controller_lines(controllers), status["tune"])]
    report = _safe(lambda: run.report_document, problems)
    if report is not None:
        rows = _step_rows(report, controllers or {})
        if rows:
            out += ["", *_marked(_table(["controller", "plant", "stable", "rise (s)", "overshoot (%)", "settling (s)",
                                         f"step {evaluate_cost_name(report, run)}"], rows), status["evaluate"])]
        out += _marked(_shaping_lines(report), status["evaluate"])
    adapt = None if "adapt" in skip or "adapt" not in status else _safe(lambda: run.document("adapt", "report")[1], problems)
    if adapt is not None:
        out += ["", *_marked(_adapt_lines(adapt), status["adapt"])]
    out += [f"unreadable: {p}" for p in dict.fromkeys(problems)]
    bad = any(st.status in ("stale", "failed") for s, st in status.items() if s not in skip)
    return "\n".join(out), NOT_CURRENT_EXIT if bad or problems else 0


def _adapt_lines(report: documents.AdaptReport) -> list[str]:
    """adapt/report.json's headline: the updates, the loops' stability, the residual, the tracked mode, the time to adapt."""
    return [f"adapt: {len(report.adaptive.updates)} controller update(s); stable on the true plant: fixed "
            f"{_fmt(report.fixed.stable_on_true_plant)}, adaptive {_fmt(report.adaptive.stable_on_true_plant)}",
            f"  residual after the change {report.must_show.residual_ratio_text}",
            f"  tracked first mode {report.must_show.tracked_mode_text}",
            f"  time to adapt: {moves_text(report.time_to_adapt_manoeuvres)}"]


def _unconfigured(run: Run, status: dict) -> set[str]:
    """The optional stages (``adapt``) that the run's config does not ask for."""
    if run.config is None:
        return set()
    return {s for s in status if (when := catalog.STAGES[s].when) is not None and not when(run.config)}


def _status_lines(run: Run, status: dict, unconfigured: set[str]) -> list[str]:
    """One line per stage: its status, and for one that is not current the reason and the command that fixes it."""
    out = []
    for s, st in status.items():  # Run.status: of simulate and ingest, the one this run starts from
        if s in unconfigured:  # e.g. adapt without adapt: (flexid run would not make or remake it)
            left = "" if st.status == "missing" else f"; {s}/ is left from an earlier config"
            out.append(f"  {s:<9} not configured (the config has no {s}: section{left})")
            continue
        line = f"  {s:<9} {st.status}"
        if st.status == "running":
            line += f" ({st.reason})"
        elif st.status != "current":
            fix = run.command("run")
            if s == "export":  # export refuses unless identify and tune are current
                upstream_current = all(status[u].status == "current" for u in catalog.STAGES["export"].upstream)
                fix = run.command("export") if upstream_current else f"{fix}, then {run.command('export')}"
            line += f"  ({st.reason}; run: {fix})"
        out.append(line)
    return out


def _beam_line(summary) -> str:
    freqs = summary.natural_frequencies_hz[:BEAM_MODES_SHOWN]
    return (f"FD beam: {_fmt(summary.samples)} samples at {_fmt(summary.sample_time)} s, "
            f"first modes {', '.join(_fmt(f) for f in freqs) or '–'} Hz")


def _model_lines(model) -> list[str]:
    """The selected ARX model: structure, scales, validation and its lightly damped modes."""
    from flexid.ident.arx import (  # scipy.linalg: only here, not in `flexid runs`
        MODE_DAMPING_MAX,
        lightly_damped_modes,
    )

    doc = model.document
    modes = lightly_damped_modes(doc.modal_frequencies_hz, doc.damping_ratios)
    units = doc.units or documents.Units()
    integrators = doc.structure.integrators if doc.structure is not None else 0
    built_in = f", A = Δ{'²' if integrators == 2 else ''}A'" if integrators else ""
    return [
        f"model: ARX order {model.order} (na {model.na}, nb {model.nb}, nk {model.nk}{built_in}), Ts {_fmt(model.Ts)} s, "
        f"u_scale {_fmt(model.u_scale)} {units.input}, y_scale {_fmt(model.y_scale)} {units.output}",
        f"  validation: fit {_fmt(_fit_percent(doc))} %, one-step MSE {_fmt(doc.mse_one_step)}, "
        f"simulation MSE {_fmt(doc.mse_simulation)}, stable {_fmt(doc.stable)}",
        f"  lightly damped modes (ζ < {MODE_DAMPING_MAX}): {', '.join(_fmt(f) for f in modes) + ' Hz' if modes else 'none'}",
    ]


def _controller_lines(controllers: dict) -> list[str]:
    """The tuned controllers' table: gains, cost, feasibility (for a constrained run) and the gains on a bound."""
    constrained = any(c.feasible is not None for c in controllers.values())
    return _table(["controller", "Kp", "Ki", "Kd", "b", "N", "tuned cost", *(["feasible"] if constrained else []),
                   "at bounds"], [
        [name, _fmt(c.kp), _fmt(c.ki), _fmt(c.kd), _fmt(c.b), _fmt(c.N), cost_cell(c),
         *([_fmt(c.feasible)] if constrained else []), ", ".join(c.at_bounds) or "–"]
        for name, c in controllers.items()
    ])


def _step_rows(report, controllers: dict) -> list[list[str]]:
    """One row per controller and plant of report.json: stable, rise, overshoot, settling, cost (tune's order first)."""
    names = [n for n in controllers if n in report.controllers]
    names += [n for n in report.controllers if n not in names]
    rows = []
    for name in names:
        for plant in ("model", "fd"):
            m = getattr(report.controllers[name], plant)
            if m is None:
                continue
            if m.stable is False:  # a growing response's rise, overshoot and cost mean nothing (as in report.md)
                rows.append([name, plant, _fmt(False)] + ["diverges"] * 4)
                continue
            settling = m.settling_time
            if settling is None and m.settled is False:
                settling = "not settled"  # null beside settled: false (artifact format 2)
            rows.append([name, plant, _fmt(m.stable), _fmt(m.rise_time), _fmt(m.overshoot_percent), _fmt(settling),
                         _fmt(m.cost)])
    return rows


def _shaping_lines(report) -> list[str]:
    """``flexid show``'s input-shaping lines (docs/shaping.md) from the typed report.json (:class:`flexid.documents.Report`):
    the shaper, open-loop and closed-loop residuals (mm)."""
    from flexid.control.shaping import shaper_text

    sh = report.shaper
    if sh is None:
        return []
    out = ["", f"shaper: {shaper_text(sh.modes)}, {len(sh.samples)} impulses over {_fmt(sh.duration)} s"]
    if report.open_loop:
        out += (_table(["open loop", "residual unshaped (mm)", "residual shaped (mm)", "shaped/unshaped (%)"], [
            [name, mm(e.unshaped.residual_tip_deflection), mm(e.shaped.residual_tip_deflection),
             number(e.ratio, scale=100)] for name, e in report.open_loop.items()]))
    rows = [[name, mm(entry.fd.unshaped.residual_tip_deflection), mm(entry.fd.residual_tip_deflection),
             _fmt(entry.fd.unshaped.overshoot_percent), _fmt(entry.fd.overshoot_percent)]
            for name, entry in report.controllers.items() if entry.fd is not None and entry.fd.unshaped is not None]
    if rows:
        out += _table(["controller on fd", "residual unshaped (mm)", "residual shaped (mm)", "overshoot unshaped (%)",
                       "overshoot shaped (%)"], rows)
    return out
