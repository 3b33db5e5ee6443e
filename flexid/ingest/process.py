"""From a :class:`~flexid.ingest.RawRecording` to a uniform record: time checks, trimming, grid, gaps, scale, detrend.

Order of the steps (docs/recordings.md):

1. the times (a time column/field, or ``k · sample_time``) must be finite and strictly increasing
   (a duplicate or a step back is an error naming both places);
2. ``start``/``stop`` trim by record time;
3. ``resample: none``: the times must be a uniform grid -- the largest step at most
   ``max_gap_ratio`` × the median one (else an error naming the largest gap), and the jitter
   (std of the times about their least-squares line t ≈ t₀ + k·Ts) at most ``jitter_tolerance`` · Ts;
   the signals are then taken on the nominal grid t₀ + k·Ts. ``resample: linear``: every channel is
   interpolated onto t₀ + k·sample_time (error ≤ max|x''|·h²/8 for a step h of the recorded times);
4. NaN/inf in a channel: ``gaps: error`` names the first; ``interpolate`` fills linearly (recorded);
5. value = scale · raw, which must lie within ±:data:`MAX_MAGNITUDE` (else an error naming the first sample
   beyond); 6. (:func:`detrended`) detrend (none, mean, linear least squares) per written record.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from flexid.ingest import RawRecording

#: NaN runs listed in summary.json per channel (the count is always given)
GAPS_LISTED = 20
#: largest |scale · raw| of a channel (its unit). Finite is not enough: summary.json's spectra take fourth powers
#: (the coherence |P_uy|²/(P_uu P_yy), a PSD up to (4/3)·1024·(2x)²/fs for Welch segments of 1024), which overflow
#: from |x| ≈ 1e75 at fs = 1 Hz; at 1e50 a PSD is at most 5.5e103/fs and its square 3e207/fs², finite for every
#: sample time below 1e40 s. No measured signal comes near 1e50 (a 64-bit counter: 1.8e19), so a value beyond is a
#: corrupt cell or a wrong scale.
MAX_MAGNITUDE = 1e50
#: largest |record time| (s, after time_scale), 317 years: the grid's fit and steps stay exact to well below a
#: nanosecond step's rounding, and a record's MCAP log times (whole ns from 0, uint64) fit (MCAP topics' times
#: are taken from their first message, a time column is the rig's clock: seconds since 1970 are 1.7e9 s)
MAX_TIME = 1e10


@dataclass
class Record:
    """A recording on a uniform grid: ``t`` (s), channel name → values in SI (scaled), and what was done."""

    t: np.ndarray
    channels: dict[str, np.ndarray]
    sample_time: float
    time: dict = field(default_factory=dict)  # the time base: source, jitter, largest step, resampling
    gaps: dict = field(default_factory=dict)  # channel -> {count, runs: [...], filled}
    trend: dict = field(default_factory=dict)  # channel -> removed offset/slope


def whole_ns(ts: float) -> float:
    """``ts`` rounded to whole nanoseconds (MCAP log times are integer ns)."""
    return round(ts * 1e9) / 1e9


def _check_increasing(raw: RawRecording, t: np.ndarray, name: str = "t") -> None:
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise raw.fail(f"{raw.where(name, int(bad[0]))}: time {t[bad[0]]} is not finite ({bad.size} such times)")
    if t.size and (t.max() > MAX_TIME or t.min() < -MAX_TIME):
        k = int(np.flatnonzero(np.abs(t) > MAX_TIME)[0])
        raise raw.fail(f"{raw.where(name, k)}: time {float(t[k])!r} s is beyond ±{MAX_TIME:g} s (317 years; the times "
                       f"are the time column × time_scale): check the cell and time_scale")
    d = np.diff(t)
    back = np.flatnonzero(d <= 0)
    if back.size:
        k = int(back[0])
        what = "duplicate timestamp" if d[k] == 0 else "timestamp goes back"
        unset = ""
        if back.size == d.size and not d.any():  # one time for every sample: the file never set them
            unset = f"; every time is {float(t[0])!r} s: the file does not set its {raw.time_source} times" + (
                " (a ROS publisher that leaves them at 0?): use timestamps: log_time" if raw.time_source in
                ("header", "publish_time") else "")
        raise raw.fail(f"{raw.where(name, k + 1)}: {what}: {float(t[k + 1])!r} s after {float(t[k])!r} s at {raw.where(name, k)} "
                       f"(times must increase strictly; {back.size} such step(s){unset})")


def _trim(t: np.ndarray, rec) -> slice:
    lo = 0 if rec.start is None else int(np.searchsorted(t, rec.start, side="left"))
    hi = t.size if rec.stop is None else int(np.searchsorted(t, rec.stop, side="right"))
    return slice(lo, hi)


def _grid_fit(t: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Least-squares line t ≈ t₀ + k·Ts; returns (t₀, Ts, residuals).

    Fitted to what is left of ``t`` after the line through its ends, ``t[0] + k·(t[-1] − t[0])/(N − 1)``: residuals of
    the order of the jitter, whose products with k round far below it. Fitted to ``t`` itself, the sums of
    k·t (10¹⁴ for 10⁶ samples) rounded Ts by 8e-13 relative, which left residuals of 4e-10 s at the record's ends of
    an exact 1 ms grid (whose own are 2.5e-14 s: its times' rounding), reported as its jitter.
    """
    n = t.size
    ts0 = float(t[-1] - t[0]) / max(n - 1, 1)
    k = np.arange(n, dtype=np.float64)
    resid = t - t[0]
    resid -= k * ts0
    km, rm = k.mean(), float(resid.mean())
    k -= km
    resid -= rm
    dts = float(np.dot(k, resid) / np.dot(k, k))
    resid -= np.multiply(k, dts, out=k)
    return float(t[0]) + rm - dts * km, ts0 + dts, resid


def _step_facts(d: np.ndarray, resid: np.ndarray, ts_fit: float) -> dict:
    """summary.json's facts of a time base: ``resid`` about the fitted grid of step ``ts_fit`` and the steps ``d`` (s)."""
    return {"jitter_std": float(np.std(resid)), "jitter_max": float(max(resid.max(), -resid.min())),
            "step_median": float(np.median(d)), "step_max": float(np.max(d)), "step_min": float(np.min(d)),
            "step_std": float(np.std(d)), "sample_time_fitted": ts_fit}


def _uniform(raw: RawRecording, t: np.ndarray, rec, offset: int) -> tuple[float, dict]:
    """Sample time of a uniform time base (checked), and the time facts for summary.json."""
    d = np.diff(t)
    _, ts_fit, resid = _grid_fit(t)
    facts = _step_facts(d, resid, ts_fit)
    median, k = facts["step_median"], int(np.argmax(d))
    if d[k] > rec.max_gap_ratio * median:
        raise raw.fail(f"the times are not a uniform grid: the largest gap is {d[k]:.6g} s ({d[k] / median:.3g} × the "
                       f"median step {median:.6g} s) from {t[k]:.9g} s at {raw.where('t', offset + k)} to {t[k + 1]:.9g} s; "
                       f"trim it away (start/stop) or set resample: linear with sample_time")
    jitter = facts["jitter_std"]
    ts = whole_ns(rec.sample_time if rec.sample_time is not None else ts_fit)
    if jitter > rec.jitter_tolerance * ts:
        raise raw.fail(f"the sample times jitter by {jitter:.3g} s (std about a uniform grid), more than "
                       f"jitter_tolerance {rec.jitter_tolerance:g} × {ts:g} s; set resample: linear with sample_time")
    if rec.sample_time is not None and abs(ts_fit - rec.sample_time) > rec.jitter_tolerance * rec.sample_time:
        raise raw.fail(f"sample_time is {rec.sample_time:g} s but the times advance by {ts_fit:.9g} s per sample "
                       f"(remove sample_time, correct it, or set resample: linear)")
    return ts, facts


def _fill(raw: RawRecording, name: str, x: np.ndarray, t: np.ndarray, rec, offset: int) -> tuple[np.ndarray, dict]:
    bad = ~np.isfinite(x)
    if not bad.any():
        return x, {"count": 0, "runs": [], "run_count": 0, "longest": 0, "filled": False}
    edges = np.flatnonzero(np.diff(np.concatenate(([0], bad.view(np.int8), [0]))))
    starts, ends = edges[::2], edges[1::2]
    runs = [{"start": int(s), "samples": int(e - s), "time": float(t[s])} for s, e in zip(starts, ends)]
    info = {"count": int(bad.sum()), "runs": runs[:GAPS_LISTED], "run_count": len(runs), "filled": False,
            "longest": int(np.max(ends - starts)), "of": int(x.size)}  # as recorded (before a resampling)
    if rec.gaps == "error":
        k = int(starts[0])
        raise raw.fail(f"{raw.where(name, offset + k)}: channel '{name}' is {x[k]} at t = {t[k]:.9g} s ({info['count']} "
                       f"non-finite samples in {len(runs)} gap(s)); clean the file, trim it (start/stop), or set "
                       f"gaps: interpolate")
    if bad.all():
        raise raw.fail(f"channel '{name}' has no finite sample")
    good = ~bad
    out = x.copy()
    out[bad] = np.interp(t[bad], t[good], x[good])
    info["filled"] = True
    return out, info


def _check_magnitude(raw: RawRecording, name: str, x: np.ndarray, scale: float, offset: int) -> None:
    """``scale · x`` (``x``: a channel's finite raw values, sample 0 at ``offset`` in the file) must lie within
    ±:data:`MAX_MAGNITUDE`; else an error naming the first sample beyond, its place and the scale."""
    limit = MAX_MAGNITUDE / abs(scale)  # x.max() and x.min(): two passes, no temporary (0.5 ms per 10⁶ samples)
    if x.size and (x.max() > limit or x.min() < -limit):
        k = int(np.flatnonzero(np.abs(x) > limit)[0])
        value = float(x[k])
        times = f" × scale {scale:g} = {value * scale:.3g}" if scale != 1.0 else ""
        raise raw.fail(f"{raw.where(name, offset + k)}: channel '{name}' is {value!r}{times}; a channel's values "
                       f"(× its scale) must lie within ±{MAX_MAGNITUDE:g} (check that sample, and the channel's scale "
                       f"and unit in channels.{name})")


def _detrend(x: np.ndarray, how: str) -> tuple[np.ndarray, dict]:
    if how == "none":
        return x, {}
    if how == "mean":
        m = float(np.mean(x))
        return x - m, {"mean": m}
    k = np.arange(x.size, dtype=np.float64)
    slope, intercept = np.polyfit(k, x, 1)
    return x - (intercept + slope * k), {"offset": float(intercept), "slope_per_sample": float(slope)}


def to_record(raw: RawRecording, rec) -> Record:
    """Check, trim, grid, fill and scale one recording (steps 1–5 of the module docstring)."""
    if raw.time is None and not raw.times:
        if rec.sample_time is None:
            raise raw.fail("the file has no time column: set sample_time (s), or time: the column of times")
        n = min(a.size for a in raw.channels.values())
        if (n - 1) * rec.sample_time > MAX_TIME:
            raise raw.fail(f"{n} samples at sample_time {rec.sample_time:g} s span {(n - 1) * rec.sample_time:.3g} s, "
                           f"more than {MAX_TIME:g} s (317 years): check sample_time")
        t_raw = np.arange(n, dtype=np.float64) * whole_ns(rec.sample_time)
    else:
        t_raw = raw.time
    if t_raw is not None:
        _check_increasing(raw, t_raw)
        return _on_common_times(raw, rec, t_raw)
    for name, t in raw.times.items():
        _check_increasing(raw, t, name)
    if rec.resample != "linear":
        topics = sorted({raw.where(n, 0).split(",")[0] for n in raw.channels})
        raise raw.fail(f"the channels are logged at different instants ({', '.join(topics)}); "
                       f"set resample: linear with sample_time to put them on one grid")
    return _resampled(raw, rec, raw.times)


def detrended(record: Record, how: str) -> Record:
    """``record`` with each channel's mean or least-squares line removed (``how``: none, mean, linear)."""
    channels, trend = {}, {}
    for name, x in record.channels.items():
        channels[name], trend[name] = _detrend(x, how)
    return replace(record, channels=channels, trend=trend)


def _on_common_times(raw: RawRecording, rec, t_raw: np.ndarray) -> Record:
    if t_raw.size < 2:  # before any trim: the file itself holds too little (a header or comments alone)
        raise raw.fail(f"the recording holds {t_raw.size} sample{'s' * (t_raw.size != 1)} (data rows, elements or "
                       f"messages); at least 2 are needed")
    cut = _trim(t_raw, rec)
    t = t_raw[cut]
    if t.size < 2:
        kept = " and ".join(f"{k}: {v:g} s" for k, v in (("start", rec.start), ("stop", rec.stop)) if v is not None)
        span = f"{t_raw[0]:g} to {t_raw[-1]:g} s"
        raise raw.fail(f"fewer than 2 samples kept: the times run from {span} (time_scale: {rec.time_scale:g} s per "
                       f"unit of the time column){', and ' + kept + ' keep' if kept else ''} fewer than 2 of them; "
                       f"check start, stop and time_scale")
    if rec.resample == "linear":
        return _resampled(raw, rec, {n: t_raw for n in raw.channels})
    explicit = raw.time is not None
    if explicit:
        ts, facts = _uniform(raw, t, rec, cut.start)
    else:
        ts, facts = whole_ns(rec.sample_time), {"jitter_std": 0.0, "jitter_max": 0.0}
    grid = t[0] + np.arange(t.size) * ts if explicit else t
    channels, gaps = {}, {}
    for name, x in raw.channels.items():
        x, gaps[name] = _fill(raw, name, x[cut], grid, rec, cut.start)
        _check_magnitude(raw, name, x, rec.channels[name].scale, cut.start)
        channels[name] = x * rec.channels[name].scale if rec.channels[name].scale != 1.0 else x
    time = {"source": raw.time_source, "resampled": False, "start": float(t[0]), "samples_dropped_by_trim":
            int(t_raw.size - t.size), **facts}
    return Record(grid, channels, ts, time, gaps)


def _resampled(raw: RawRecording, rec, times: dict[str, np.ndarray]) -> Record:
    ts = whole_ns(rec.sample_time)
    lo = max(float(t[0]) for t in times.values())
    hi = min(float(t[-1]) for t in times.values())
    if rec.start is not None:
        lo = max(lo, rec.start)
    if rec.stop is not None:
        hi = min(hi, rec.stop)
    n = int(np.floor((hi - lo) / ts + 1e-9)) + 1
    if n < 2:
        raise raw.fail(f"fewer than 2 grid points of {ts:g} s between {lo:.9g} s and {hi:.9g} s")
    grid = lo + np.arange(n) * ts
    # the samples each channel's interpolation reads: a gap, a huge value or jitter outside start/stop is trimmed away
    windows = {name: _window(t, lo, grid[-1]) for name, t in times.items()}
    channels, gaps, steps = {}, {}, []
    for name, x in raw.channels.items():
        s = windows[name]
        t = times[name][s]
        x, gaps[name] = _fill(raw, name, x[s], t, rec, s.start)
        steps.append(np.diff(t))
        _check_magnitude(raw, name, x, rec.channels[name].scale, s.start)
        channels[name] = np.interp(grid, t, x) * rec.channels[name].scale
    name, first = next(iter(times.items()))
    _, ts_fit, resid = _grid_fit(first[windows[name]])
    time = {"source": raw.time_source, "resampled": True, "method": "linear", "start": float(lo),
            **_step_facts(np.concatenate(steps), resid, ts_fit), "recorded_samples": int(first.size),
            "samples_dropped_by_trim": int(first.size - first[_trim(first, rec)].size)}  # as without resampling
    return Record(grid, channels, ts, time, gaps)


def _window(t: np.ndarray, lo: float, hi: float) -> slice:
    """The samples of the times ``t`` that linear interpolation onto ``[lo, hi]`` reads: those inside, and the
    nearest either side."""
    return slice(max(0, int(np.searchsorted(t, lo, side="right")) - 1),
                 min(t.size, int(np.searchsorted(t, hi, side="left")) + 1))


def split(record: Record, fraction: float) -> tuple[Record, Record]:
    """The first ``floor(fraction · N)`` samples and the rest (each keeps its record time)."""
    k = int(np.floor(fraction * record.t.size))

    def part(s: slice) -> Record:
        return replace(record, t=record.t[s], channels={n: x[s] for n, x in record.channels.items()})

    return part(slice(None, k)), part(slice(k, None))
