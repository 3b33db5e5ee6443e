"""``flexid ingest CONFIG``: a rig's recording in place of the simulator (docs/contract.md §4, docs/recordings.md).

Reads ``ingest.estimation`` (and ``ingest.validation``: a second recording, or ``{split: f}`` of the
first) through :mod:`flexid.ingest`, checks and grids it (:mod:`flexid.ingest.process`) and writes

* ``signals.mcap`` -- topic ``/signals``: ``t`` (s) and one field per configured channel (its unit
  in the schema), on the uniform grid; ``validation.mcap`` the same for the validation record;
* ``summary.json`` -- sample time, samples, duration, per channel its unit, scale, source, range,
  clipping and NaN gaps, the time base (source, jitter, steps, resampling), the excited band of
  the input's spectrum and the input→output coherence over it;
* ``plots/`` -- time series, spectra, coherence.

Every problem with a recording is a :class:`~flexid.errors.DataError` (exit 2) naming the file and
the place; it is raised before anything is written. :func:`prepare` does all the reading, so the
CLI calls it before it takes the run folder's lock: a bad recording leaves the runs folder as it was.
It also hashes each recording for the manifest, in a thread while the record is checked (hashlib
releases the GIL: the 0.04 s of a 62 MB file's sha256 are off the path, docs/performance.md).
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexid.documents import built
from flexid.errors import ConfigError, DataError
from flexid.ingest import analysis, read_recording
from flexid.ingest.process import Record, detrended, split, to_record
from flexid.plots.lines import envelope_curves
from flexid.settings.ingest import Recording
from flexid.stages import StageContext
from flexid.store.encoding import json_safe, sha256_file
from flexid.store.mcap import write_signals

STAGE = "ingest"


@dataclass
class Prepared:
    """What ingest writes, computed before the run folder is touched."""

    estimation: Record
    validation: Record | None
    paths: list[Path]
    formats: dict = field(default_factory=dict)
    #: recording -> its sha256 for the manifest, being computed (:meth:`input_hashes` waits for them)
    hashing: dict[Path, Future] = field(default_factory=dict)
    #: warnings about the recordings as recorded (before detrending), printed when the stage runs
    notes: list[str] = field(default_factory=list)

    def input_hashes(self) -> dict[Path, str]:
        """Each recording's sha256 (hex), as :func:`flexid.store.commit.stage_output` records its inputs."""
        return {path: future.result() for path, future in self.hashing.items()}


def _read(ctx: StageContext, rec: Recording, cap: int, key: str, hashing: dict,
          pool: ThreadPoolExecutor) -> tuple[Record, Path, dict]:
    """The recording's record, its path and format facts; its sha256 is started in ``pool`` once it is read."""
    path = ctx.run.config_path.parent / Path(rec.path).expanduser()  # relative to the config file; absolute as it is
    raw = read_recording(path, rec, cap, f"ingest.{key}.path")
    hashing[path] = pool.submit(sha256_file, path)
    return to_record(raw, rec), path, raw.info


def _constant_channels(record: Record, cfg) -> list[str]:
    """A channel beside identify's input and output that holds one value over the whole record as recorded (a
    disconnected or saturated sensor; a constant input or output is an error, :func:`_check`)."""
    idn = cfg.identify
    return [f"ingest.estimation.channels.{name}: constant ({x[0]:g}) over the whole record: a disconnected or "
            f"saturated sensor? (it is written to signals.mcap as it is)"
            for name, x in record.channels.items() if name not in (idn.input, idn.output) and np.ptp(x) == 0]


def _check(path: Path, record: Record, cfg, what: str) -> None:
    """The input and the output must vary and there must be enough samples for the largest ARX order."""
    from flexid.ident import ROWS_PER_PARAMETER

    idn = cfg.identify
    u = record.channels[idn.input]
    if np.ptp(u) == 0:
        raise DataError(f"{path}: the input channel '{idn.input}' is constant ({u[0]:g}) over the {what}: nothing is "
                        f"excited (check the channel, or the trim start/stop)")
    y = record.channels[idn.output]
    if np.ptp(y) == 0:  # identify would refuse it, naming signals.mcap after ingest had written it
        raise DataError(f"{path}: the output channel '{idn.output}' is constant ({y[0]:g}) over the {what}: nothing "
                        f"to identify (a disconnected or saturated sensor? check the channel, or the trim start/stop)")
    order = max(idn.orders) + idn.integrators
    need = (ROWS_PER_PARAMETER * 2 * max(idn.orders) + order) * idn.decimate
    split = cfg.ingest.validation is None or idn.validation == "split"  # identify splits this record itself
    if split:
        need = int(np.ceil(need / min(idn.split, 1 - idn.split)))
    if record.t.size < need:
        raise DataError(f"{path}: the {what} has {record.t.size} samples; identify.orders up to {max(idn.orders)} "
                        f"(decimate {idn.decimate}{f', identify.split {idn.split:g}' if split else ''}) need at least "
                        f"{need}: record longer, or lower identify.orders")


def prepare(ctx: StageContext) -> Prepared:
    """Read, check, grid, split and detrend the recordings of ``ctx.config.ingest``."""
    cfg = ctx.config.ingest
    if cfg is None:
        raise ConfigError(f"{ctx.run.config_path}: ingest: the config has no ingest section "
                          f"(its signals come from flexid simulate)")
    hashing: dict[Path, Future] = {}
    pool = ThreadPoolExecutor(1, thread_name_prefix="flexid-sha256")
    try:
        est, path, info = _read(ctx, cfg.estimation, cfg.max_file_bytes, "estimation", hashing, pool)
        paths, val = [path], None
        formats = {"estimation": info}
        if isinstance(cfg.validation, Recording):
            val, vpath, formats["validation"] = _read(ctx, cfg.validation, cfg.max_file_bytes, "validation",
                                                      hashing, pool)
            if val.sample_time != est.sample_time:
                raise DataError(f"{vpath}: sample time {val.sample_time:g} s, but the estimation recording's is "
                                f"{est.sample_time:g} s (resample both to one sample_time)")
            paths.append(vpath)
        elif cfg.validation is not None:
            est, val = split(est, cfg.validation.split)
        # checked as recorded: a detrended constant is 0 (mean) or the fit's rounding, ~1e-15, that varies (linear)
        _check(path, est, ctx.config, "estimation record")
        notes = _constant_channels(est, ctx.config)
        est = detrended(est, cfg.detrend)
        if val is not None:
            if ctx.config.identify.validation == "experiment":  # else identify does not read it (Config.warnings)
                _check(paths[-1], val, ctx.config, "validation record")
            val = detrended(val, cfg.detrend)
    finally:
        pool.shutdown(wait=False)  # the hashes go on; Prepared.input_hashes waits for them
    return Prepared(est, val, paths, formats, hashing, notes)


def summary_of(ctx: StageContext, p: Prepared) -> tuple[dict, analysis.Spectra, dict]:
    """summary.json, the spectra and coherence curves for the figures, and the input's excited band."""
    cfg, idn = ctx.config.ingest, ctx.config.identify
    rec = p.estimation
    ts = rec.sample_time
    spec = analysis.spectra(rec.channels, idn.input, ts)
    band = analysis.excited_band(spec.f, spec.psd[idn.input])
    chans = {}
    for name, x in rec.channels.items():
        ch = cfg.estimation.channels[name]
        chans[name] = {"unit": ch.unit, "scale": ch.scale, "source": _source(ch), **analysis.channel_stats(x, name == idn.input),
                       "gaps": rec.gaps.get(name, {}), "trend_removed": rec.trend.get(name, {})}
        if name != idn.input:
            chans[name]["coherence_in_band"] = analysis.band_mean(spec.coherence[name], spec.psd[idn.input],
                                                                  spec.method["segments"])
    summary = {
        "source": "recording", "sample_time": ts, "samples": int(rec.t.size),
        "duration": float(f"{rec.t.size * ts:.12g}"), "channels": chans,
        "units": _units(ctx),
        "input": idn.input, "spectra": spec.method,
        "excited_band_hz": {**band, "unexcited_hz": band["unexcited_hz"][:analysis.UNEXCITED_LISTED]}
        if "unexcited_hz" in band else band,  # the figures get every stretch
        "time": rec.time, "detrend": cfg.detrend,
        "files": [str(q) for q in p.paths], "format": p.formats,
        "natural_frequencies_hz": [],
    }
    if p.validation is not None:
        v = p.validation
        summary["validation"] = {"kind": "split" if len(p.paths) == 1 else "recording", "samples": int(v.t.size),
                                 "duration": float(f"{v.t.size * ts:.12g}"), "start": float(v.t[0]),
                                 "time": v.time, "gaps": v.gaps, "trend_removed": v.trend}
    return summary, spec, band


def _source(ch) -> str:
    if ch.column is not None:
        return f"column {ch.column!r}"
    if ch.variable is not None:
        return f"variable {ch.variable!r}"
    return f"{ch.topic} {ch.field}"


def _units(ctx: StageContext) -> dict:
    return {"t": "s", **{n: c.unit for n, c in ctx.config.ingest.estimation.channels.items()}}


def _fields(units: dict) -> dict[str, tuple[str, str]]:
    """signals.mcap's title and unit of each field: the time, and each channel by its configured name and unit only
    (not the simulator's title and unit of a field of the same name, :data:`flexid.store.mcap.SIGNAL_FIELDS`)."""
    return {n: ("time" if n == "t" else n, u) for n, u in units.items()}


#: resample: linear onto a grid coarser than this × the recorded median step is warned about (no anti-alias filter)
COARSE_RESAMPLE = 1.5


def _recorded_steps(p: Prepared, cfg):
    """``(key, record, median recorded step in s or None)`` of each recording (``cfg``: the ingest section; a
    validation split is part of the estimation recording: named as that)."""
    records = (("estimation", p.estimation), ("validation", p.validation if isinstance(cfg.validation, Recording) else None))
    return [(key, r, (r.time or {}).get("step_median")) for key, r in records if r is not None]


def _coarse_resampling(p: Prepared, cfg) -> list[str]:
    """A warning per recording resampled onto a grid coarser than its recorded steps: linear interpolation does not
    filter, so what the rig recorded above the new Nyquist frequency aliases into the band."""
    return [f"ingest.{key}.sample_time: resample: linear onto {r.sample_time:g} s, coarser than the recorded step "
            f"({step:.3g} s median): interpolation does not filter, so the record aliases above "
            f"{0.5 / r.sample_time:.3g} Hz; resample at the recorded step and let identify.decimate filter and decimate"
            for key, r, step in _recorded_steps(p, cfg)
            if r.time.get("resampled") and step and r.sample_time > COARSE_RESAMPLE * step]


#: recorded times this far apart or more (s) are warned about: a flexible link is sampled at hundreds of Hz
SLOW_SAMPLES = 0.1


def _slow_samples(p: Prepared, cfg) -> list[str]:
    """A warning per recording whose time column puts its samples :data:`SLOW_SAMPLES` or more apart (the recorded
    median step, also when resampled): times in ms or µs read as seconds (``time_scale`` left at 1) make the
    sample time 10³ or 10⁶ too large, and every frequency as much too low."""
    return [f"ingest.{key}.time_scale: the recorded samples are {step:g} s apart ({getattr(cfg, key).time_scale:g} s "
            f"per unit of the time column {getattr(cfg, key).time!r}); if its times are in ms or µs, set time_scale: "
            f"0.001 or 1e-6"
            for key, r, step in _recorded_steps(p, cfg)
            if getattr(cfg, key).time is not None and step is not None and step >= SLOW_SAMPLES]


#: gaps: interpolate filling a gap this many samples long, or this fraction of a channel, is warned about
LONG_GAP, FILLED_FRACTION = 10, 0.05


def _filled_gaps(p: Prepared, cfg) -> list[str]:
    """A warning per channel whose non-finite samples ``gaps: interpolate`` filled over a long stretch
    (:data:`LONG_GAP` recorded samples in one gap, or :data:`FILLED_FRACTION` of the channel's recorded samples):
    identify then fits straight lines as if the rig had recorded them."""
    return [f"ingest.{key}: channel '{name}': {g['count']} of its {g['of']} recorded samples ({100 * g['count'] / g['of']:.3g} %, "
            f"in {g['run_count']} gap(s), the longest {g['longest']} samples) not finite, filled by linear interpolation "
            f"(gaps: interpolate); identify fits them as recorded: trim the record around long gaps (start/stop)"
            for key, r, _ in _recorded_steps(p, cfg) for name, g in r.gaps.items()
            if g["filled"] and (g["longest"] >= LONG_GAP or g["count"] >= FILLED_FRACTION * g["of"])]


def run(ctx: StageContext) -> None:
    p = ctx.session.prepared.pop(STAGE, None) or prepare(ctx)
    cfg = ctx.config.ingest
    for warning in _coarse_resampling(p, cfg) + _slow_samples(p, cfg) + _filled_gaps(p, cfg) + p.notes:
        ctx.warn(warning)
    units = _units(ctx)
    doc = "one recorded sample: t s, " + ", ".join(f"{n} {u}".strip() for n, u in units.items() if n != "t")
    rec, ts = p.estimation, p.estimation.sample_time
    # the time series go to the plot process as their envelope per pixel column, not 10⁶ samples (computed
    # while the recordings' sha256 finish)
    records = {"signals": (rec, "Estimation recording"), "validation_signals": (p.validation, "Validation recording")}
    curves = {name: (envelope_curves(r.t, r.channels), title) for name, (r, title) in records.items() if r is not None}
    with ctx.output(STAGE, p.input_hashes()) as out:
        plots = ctx.plots("ingest")  # figures first: drawn while this process computes and encodes the MCAP files
        for name, (envelopes, title) in curves.items():
            plots.time_series(out.plot(f"{name}.png"), envelopes, units, title)
        summary, spec, band = summary_of(ctx, p)
        plots.spectra(out.plot("spectra.png"), spec.f, spec.psd, units, band, spec.decades)
        if spec.coherence:
            plots.coherence(out.plot("coherence.png"), spec.f, spec.coherence, ctx.config.identify.input, band)
        for key, r in (("signals", rec), ("validation", p.validation)):
            if r is None:
                continue
            path = out.artifact(key)
            with open(path, "wb") as f:
                m = ctx.mcap(f, STAGE)
                write_signals(m, "/signals", "Signals", {"t": r.t, **r.channels}, ts, doc=doc, known=_fields(units))
                m.finish()
            out.seal(path)  # its fsync and sha256 (0.05 s) while the plot process still draws
        out.write_document("summary", built(STAGE, "summary", json_safe(summary)))
    band = summary["excited_band_hz"]
    shown = f"{band['low_hz']:.3g}–{band['high_hz']:.3g} Hz" if band.get("low_hz") is not None else "none"
    ctx.echo(f"ingest: {rec.t.size} samples at {ts:g} s ({', '.join(rec.channels)}), jitter "
             f"{rec.time.get('jitter_std', 0.0):.3g} s, excited band {shown} -> {ctx.run.stage_dir(STAGE)}")
