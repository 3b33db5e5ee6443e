"""``flexid run CONFIG``: the catalog's pipeline stages in order, rerunning only what is stale.

A stage is skipped when it is current (:meth:`flexid.store.folder.RunFolder.staleness` is ``None``),
its figures are in the ``--plot-format`` asked for (its data files come out the same, byte for
byte, when it reruns for them) and no stage upstream of it ran in this invocation; otherwise it
runs, and so does everything downstream. ``--force`` reruns every stage.
"""

from __future__ import annotations

import dataclasses
import time
from contextlib import suppress

from flexid import interrupts
from flexid.stages import StageContext, run_stage
from flexid.store import catalog


def _why_run(ctx: StageContext, stage: str, ran: set[str], force: bool) -> str | None:
    """Why ``stage`` runs (None: it is skipped)."""
    upstream_ran = [up for up in catalog.upstream_of(stage, ctx.config) if up in ran]
    if force or upstream_ran:
        return "--force" if force else f"upstream {', '.join(upstream_ran)} reran"
    why = ctx.run.staleness(stage, ctx.config)
    figures = [rel for rel in (ctx.run.load_manifest(stage)[0] or {}).get("outputs", {}) if "/plots/" in rel]
    if why is None and not all(rel.endswith("." + ctx.plot_format) for rel in figures):
        why = f"its figures are not in the requested format ({ctx.plot_format})"
    return why


def run(ctx: StageContext, force: bool = False) -> dict[str, float | None]:
    """Run the pipeline; return the wall time of each stage that ran (``None`` for a skipped one), s.

    A stage is committed when the next one opens its output (``StageContext.defer_commits``), so
    its figures are drawn while the next stage reads and computes; the last is committed at the
    end. If a stage fails, the one before it is still committed first (as if each ran alone).
    """
    ctx = dataclasses.replace(ctx, defer_commits=True)  # the same Session
    timings: dict[str, float | None] = {}
    try:
        for stage in catalog.pipeline(ctx.config):
            why = _why_run(ctx, stage, {s for s, t in timings.items() if t is not None}, force)
            ctx.echo(f"{stage}: up to date, skipped" if why is None else f"{stage}: running ({why})")
            t0 = time.perf_counter()
            if why is not None:
                run_stage(ctx, stage)
            timings[stage] = None if why is None else time.perf_counter() - t0
    except BaseException as exc:
        with suppress(Exception):  # the stage's own failure is the one to report
            ctx.commit_pending()
        committed = ctx.session.committed  # by this run: as the next stage opened its output, or just now
        if committed and isinstance(exc, KeyboardInterrupt):  # say what the stop still committed
            note = interrupts.noted(exc, interrupts.BEFORE_STAGES).note  # between stages: none was running
            raise interrupts.Stopped(f"{', '.join(committed)} had been computed and {'is' if len(committed) == 1 else 'are'} "
                                     f"committed; {note}") from None
        raise
    ctx.commit_pending()
    done = {s: t for s, t in timings.items() if t is not None}
    if done:
        ctx.echo("run: " + ", ".join(f"{s} {t:.1f} s" for s, t in done.items()) + f"; total {sum(done.values()):.1f} s")
    else:
        ctx.echo("run: every stage is up to date")
    return timings
