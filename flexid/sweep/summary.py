"""Aggregation of a sweep: one row per point from its artifacts, and statistics per optimiser.

Pure functions on already-read documents (``model.json``, ``result.json``, ``report.json`` as their
models, :mod:`flexid.documents`); :mod:`flexid.sweep.runner` does the reading and writing. Column names
are dotted: ``ga.kp``, ``pso.cost``, ``ga.fd.overshoot_percent`` (docs/contract.md §3, sweep row).
Optimisers are whatever ``result.json`` holds (:meth:`flexid.documents.Result.controllers`), plants
the loops ``report.json`` holds under ``controllers.<optimizer>``.
"""

from __future__ import annotations

import csv
import io
from typing import Any, Iterable, Mapping

import numpy as np

from flexid.documents import Model, Report, Result
from flexid.optim import OPTIMIZERS
from flexid.text import format_value, number

#: gains in result.json, in column order (``b`` only for a 2-DOF controller)
GAINS = ("kp", "ki", "kd", "b")
#: step metrics per plant in report.json, in column order
METRICS = ("stable", "rise_time", "overshoot_percent", "settling_time", "peak", "peak_time", "steady_state_error", "cost")
#: plants in column order (the loops of report.json's controllers.<optimizer>)
PLANTS = ("model", "fd")


def optimizer_order(names: Iterable[str]) -> list[str]:
    """Optimiser names in the registry's order (GA, PSO, DE, ...), unregistered ones after, sorted."""
    names = set(names)
    known = [n for n in OPTIMIZERS.names() if n in names]
    return known + sorted(names - set(known))


def optimizers_of(rows: Iterable[Mapping]) -> list[str]:
    """The optimisers that have a ``<opt>.cost`` column in any of ``rows`` (registry order)."""
    return optimizer_order({c.split(".")[0] for r in rows for c in r if c.endswith(".cost") and c.count(".") == 1})


def point_row(values: Mapping, point: str, status: str, error: str | None, model: Model | None = None,
              result: Result | None = None, report: Report | None = None) -> dict:
    """One summary row (unordered columns; :func:`columns` orders them).

    Parameters
    ----------
    values : mapping
        The point's grid values (dotted key -> value).
    point, status, error : str
        Point id, ``ok`` or ``failed``, and the error message of a failed point.
    model, result, report : Model, Result, Report or None
        The point's ``identify/model.json``, ``tune/result.json`` and ``evaluate/report.json``
        (``None`` for a failed point: its metrics are null).
    """
    row: dict = {"point": point, **values, "status": status, "error": error}
    if model is not None:
        row["order"], row["fit_percent"] = model.order, model.fit_percent
    tuned = result.controllers() if result is not None else {}
    for opt in optimizer_order(tuned):
        entry, loops = tuned[opt], report.controllers.get(opt) if report is not None else None
        row.update({f"{opt}.{g}": getattr(entry, g) for g in GAINS if getattr(entry, g) is not None})
        row[f"{opt}.cost"], row[f"{opt}.feasible"] = entry.cost, entry.feasible
        for plant in PLANTS:
            if (loop := getattr(loops, plant, None)) is not None:
                row.update({f"{opt}.{plant}.{metric}": getattr(loop, metric) for metric in METRICS})
    return row


def columns(rows: Iterable[Mapping], grid_keys: list[str]) -> list[str]:
    """Column order: point, grid keys, status, error, order, fit %, then per optimiser (registry order)
    gains, cost, feasible and the step metrics per plant (model, fd, then others sorted)."""
    present = set().union(*(r.keys() for r in rows))
    cols = ["point", *grid_keys, "status", "error", "order", "fit_percent"]
    for opt in optimizers_of([dict.fromkeys(present)]):
        cols += [f"{opt}.{g}" for g in GAINS if f"{opt}.{g}" in present]
        cols += [f"{opt}.cost", f"{opt}.feasible"]
        plants = {c.split(".")[1] for c in present if c.startswith(opt + ".") and c.count(".") == 2}
        for plant in [p for p in PLANTS if p in plants] + sorted(plants - set(PLANTS)):
            cols += [f"{opt}.{plant}.{m}" for m in METRICS]
    return cols


def complete(rows: list[Mapping], cols: list[str]) -> list[dict]:
    """Rows with every column, in column order (absent = None)."""
    return [{c: r.get(c) for c in cols} for r in rows]


def _csv_cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if np.isfinite(v) else number(v)  # full precision; nan and ±inf spelled as everywhere
    if isinstance(v, (list, tuple, dict)):
        return format_value(v)
    return str(v)


def to_csv(rows: list[Mapping], cols: list[str]) -> str:
    """CSV text: header = column names; empty cell = null (the artifacts' non-finite values); floats exact (repr)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    w.writerows([_csv_cell(r.get(c)) for c in cols] for r in rows)
    return buf.getvalue()


def spread(values: Iterable[Any]) -> dict:
    """Median, quartiles, min and max of the finite values; counts of all and of the others.

    ``non_finite`` counts null (the artifacts' non-finite values: an unstable loop's cost, a
    response that never settles), inf and nan. Quartiles by linear interpolation (numpy's
    default; MATLAB's ``prctile`` differs): with one finite value they are the value itself.
    """
    vals = [np.nan if v is None else float(v) for v in values if not isinstance(v, bool)]
    finite = np.array([v for v in vals if np.isfinite(v)], dtype=float)
    out: dict = {"n": len(vals), "non_finite": len(vals) - int(finite.size)}
    if finite.size:
        q1, med, q3 = np.percentile(finite, [25, 50, 75])
        out.update(median=float(med), q1=float(q1), q3=float(q3), iqr=float(q3 - q1),
                   min=float(finite.min()), max=float(finite.max()))
    else:
        out.update(median=None, q1=None, q3=None, iqr=None, min=None, max=None)
    return out


def rate(values: Iterable[Any]) -> dict:
    """Share of ``True`` among the non-null booleans."""
    vals = [bool(v) for v in values if isinstance(v, bool)]
    return {"n": len(vals), "true": sum(vals), "rate": (sum(vals) / len(vals)) if vals else None}


#: summary statistics per optimiser: column suffix -> kind
STATISTICS = {
    "cost": "spread", "feasible": "rate",
    "model.stable": "rate", "fd.stable": "rate",
    "fd.overshoot_percent": "spread", "fd.settling_time": "spread", "fd.rise_time": "spread", "fd.cost": "spread",
}


def as_samples(rows: list[Mapping]) -> list[dict]:
    """``rows`` with every step metric of an unstable loop null (``<opt>.<plant>.<metric>`` where
    ``<opt>.<plant>.stable`` is false): those are the finite numbers of a growing response (overshoot ~1e36 %
    on the paper config's FD beam), not samples of the metric. What the statistics and the figures count."""
    out = []
    for r in rows:
        row = dict(r)
        for col in r:
            parts = col.split(".")
            if len(parts) == 3 and parts[2] in METRICS and parts[2] != "stable" \
                    and r.get(f"{parts[0]}.{parts[1]}.stable") is False:
                row[col] = None
        out.append(row)
    return out


def group_keys(grid_keys: list[str]) -> list[str]:
    """The grid keys statistics are grouped by: every key except the seed (seeds are the samples)."""
    return [k for k in grid_keys if k != "seed"]


def statistics(rows: list[Mapping], grid_keys: list[str]) -> list[dict]:
    """Per optimiser (and per combination of the non-seed grid values), over the ok points:
    spread of the tuned cost and FD step metrics, feasible and stable rates. An unstable loop's
    step metrics (finite numbers of a growing response) count as non-finite, not as samples.

    Returns
    -------
    list of dict
        ``{"optimizer", "group": {key: value}, "points", "<stat>": spread or rate}``.
    """
    ok = as_samples([r for r in rows if r.get("status") == "ok"])
    gkeys = group_keys(grid_keys)
    groups: dict[str, tuple[dict, list]] = {}
    for r in ok:
        g = {k: r.get(k) for k in gkeys}
        groups.setdefault(format_value(list(g.values())), (g, []))[1].append(r)
    out = []
    for opt in optimizers_of(ok):
        for g, members in groups.values():
            entry: dict = {"optimizer": opt, "group": g, "points": len(members)}
            for suffix, kind in STATISTICS.items():
                vals = [m.get(f"{opt}.{suffix}") for m in members]  # an unstable loop's metrics: null (as_samples)
                entry[suffix] = spread(vals) if kind == "spread" else rate(vals)
            out.append(entry)
    return out


def _median_iqr(s: Mapping) -> str:
    if s["median"] is None:
        return "–"
    return f"{number(s['median'], '.3g')} ({number(s['q1'], '.3g')}–{number(s['q3'], '.3g')})"


def render_report(name: str, grid: Mapping, rows: list[Mapping], stats: list[dict],
                  figures: list[str], cross: list[Mapping] | None = None) -> str:
    """``report.md`` of a sweep: points, failures, and per optimiser the median and spread."""
    ok = sum(r.get("status") == "ok" for r in rows)
    lines = [f"# Sweep `{name}`", "",
             f"{len(rows)} point{'s' if len(rows) != 1 else ''} ({ok} ok, {len(rows) - ok} failed) over "
             + " × ".join(f"`{k}` ({len(v)})" for k, v in grid.items()) + ".", "",
             "Spreads are over the ok points of each group: median, interquartile range "
             "(q1–q3, linear interpolation) and min–max of the finite values; `non-finite` counts "
             "the others (null in the artifacts, e.g. a response that never settles, and every step metric "
             "of an unstable loop).", ""]
    gk = list(stats[0]["group"]) if stats else []
    head = ["optimizer", *gk, "points", "cost median", "cost q1–q3", "cost min–max", "non-finite",
            "feasible", "FD stable", "FD overshoot % median (q1–q3)", "FD settling s median (q1–q3)"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in stats:
        c, os_, st = s["cost"], s["fd.overshoot_percent"], s["fd.settling_time"]
        feas, fds = s["feasible"], s["fd.stable"]
        cells = [s["optimizer"].upper(), *(format_value(v) for v in s["group"].values()), str(s["points"]),
                 number(c["median"]), f"{number(c['q1'])}–{number(c['q3'])}", f"{number(c['min'])}–{number(c['max'])}",
                 str(c["non_finite"]),
                 f"{feas['true']}/{feas['n']}" if feas["n"] else "–",
                 f"{fds['true']}/{fds['n']}" if fds["n"] else "–",
                 _median_iqr(os_), _median_iqr(st)]
        lines.append("| " + " | ".join(cells) + " |")
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        lines += ["", "## Failed points", ""]
        lines += [f"- `{r['point']}`: {r.get('error')}" for r in failed]
    if cross:
        lines += ["", "## Cross-evaluation", "",
                  "Every tuned controller on every point's FD beam (step, no disturbance): "
                  "share of stable loops and median cost, by the plant it was tuned on (rows) and the "
                  "plant it runs on (columns); details in `cross.csv`.", ""]
        lines += cross_table_md(cross)
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"![{f}](plots/{f})" for f in figures]
    return "\n".join(lines) + "\n"


def cross_matrix(cross: list[Mapping], optimizer: str) -> tuple[list[str], list[str], np.ndarray, np.ndarray]:
    """Median cost over controllers by (tuned-on plant, run-on plant), and the stable share.

    Returns
    -------
    tuned, run : list of str
        Plant labels of the rows and columns (first-seen order).
    median : ndarray
        Median of the finite values (NaN where none is finite).
    stable : ndarray
        Share of stable loops.
    """
    entries = [c for c in cross if c["optimizer"] == optimizer]
    tuned = list(dict.fromkeys(c["tuned_on"] for c in entries))
    run = list(dict.fromkeys(c["plant"] for c in entries))
    med = np.full((len(tuned), len(run)), np.nan)
    stab = np.full((len(tuned), len(run)), np.nan)
    for i, t in enumerate(tuned):
        for j, p in enumerate(run):
            cell = [c for c in entries if c["tuned_on"] == t and c["plant"] == p]
            if not cell:
                continue
            stab[i, j] = np.mean([bool(c["stable"]) for c in cell])
            vals = [c["cost"] for c in cell if c["cost"] is not None and np.isfinite(c["cost"])]
            if vals:
                med[i, j] = float(np.median(vals))
    return tuned, run, med, stab


def cross_table_md(cross: list[Mapping]) -> list[str]:
    lines: list[str] = []
    for opt in optimizer_order(c["optimizer"] for c in cross):
        tuned, run, med, stab = cross_matrix(cross, opt)
        lines += [f"**{opt.upper()}** (stable share, median cost)", "",
                  "| tuned on \\ runs on | " + " | ".join(f"`{p}`" for p in run) + " |", "|" + "---|" * (len(run) + 1)]
        for i, t in enumerate(tuned):
            cells = [("–" if np.isnan(stab[i, j]) else f"{stab[i, j]:.0%}, {number(None if np.isnan(med[i, j]) else med[i, j])}")
                     for j in range(len(run))]
            lines.append(f"| `{t}` | " + " | ".join(cells) + " |")
        lines.append("")
    return lines
