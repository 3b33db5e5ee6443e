"""``flexid run CONFIG``: the catalog's pipeline stages in order, rerunning only what is stale.

A stage is skipped when its manifest shows the same config section and the same input and
output hashes (:meth:`flexid.artifacts.RunFolder.staleness` is ``None``) and no stage upstream
of it ran in this invocation; otherwise it runs, and so does everything downstream. ``--force``
reruns every stage. A current stage whose figures are in another format than ``--plot-format``
reruns too (its data files come out the same, byte for byte).
"""

from __future__ import annotations

import dataclasses
import time

from flexid import interrupts
from flexid.stages import StageContext, run_stage
from flexid.store import catalog


def _figures_in_other_format(ctx: StageContext, stage: str) -> str | None:
    """Why a current stage must rerun for ``ctx.plot_format`` (None if its figures are in it)."""
    manifest = ctx.run.read_manifest(stage) or {}
    figures = [rel for rel in manifest.get("outputs", {}) if "/plots/" in rel]
    if figures and not all(rel.endswith("." + ctx.plot_format) for rel in figures):
        return f"its figures are not in the requested format ({ctx.plot_format})"
    return None


def _staleness(ctx: StageContext, stage: str) -> str | None:
    why = ctx.run.staleness(stage, ctx.config)
    return why if why is not None else _figures_in_other_format(ctx, stage)


def run(ctx: StageContext, force: bool = False) -> dict[str, float | None]:
    """Run the pipeline; return the wall time of each stage that ran (``None`` for a skipped one).

    A stage is committed when the next one opens its output (``StageContext.defer_commits``), so
    its figures are drawn while the next stage reads and computes; the last is committed at the
    end. If a stage fails, the one before it is still committed first (as if each ran alone).
    """
    ctx = dataclasses.replace(ctx, defer_commits=True)  # a fresh Session
    try:
        timings = _run(ctx, force)
    except BaseException as exc:
        flushed = list(ctx.pending)
        try:
            ctx.commit_pending()
        except Exception:
            flushed = []  # the stage's own failure is the one to report
        if flushed and isinstance(exc, KeyboardInterrupt):  # say what the stop still committed
            note = interrupts.noted(exc, interrupts.not_committed("the stage that was running")).note
            raise interrupts.Stopped(f"{', '.join(flushed)} had been computed and is committed; {note}") from None
        raise
    ctx.commit_pending()
    done = {s: t for s, t in timings.items() if t is not None}
    if done:
        ctx.echo("run: " + ", ".join(f"{s} {t:.1f} s" for s, t in done.items()) + f"; total {sum(done.values()):.1f} s")
    else:
        ctx.echo("run: every stage is up to date")
    return timings


def _run(ctx: StageContext, force: bool) -> dict[str, float | None]:
    ran: set[str] = set()
    timings: dict[str, float | None] = {}
    for stage in catalog.pipeline(ctx.config):
        upstream_ran = [up for up in catalog.upstream_of(stage, ctx.config) if up in ran]
        if force:
            why: str | None = "--force"
        elif upstream_ran:
            why = f"upstream {', '.join(upstream_ran)} reran"
        else:
            why = _staleness(ctx, stage)
        if why is None:
            ctx.echo(f"{stage}: up to date, skipped")
            timings[stage] = None
            continue
        ctx.echo(f"{stage}: running ({why})")
        t0 = time.perf_counter()
        run_stage(ctx, stage)
        timings[stage] = time.perf_counter() - t0
        ran.add(stage)
    return timings
