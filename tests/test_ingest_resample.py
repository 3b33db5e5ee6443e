"""A jittered time base put back on a uniform grid: within the linear-interpolation error bound, jitter reported.

References: x(t) = A sin(2πft) + B cos(2πgt) known in closed form; linear interpolation between
samples h apart errs by at most max|x''|·h²/8 (the remainder of the linear interpolant), so the
resampled values must lie within that of x on the grid. The injected jitter e_k ~ N(0, σ²) on
t_k = k·Ts + e_k is what summary.json's ``time.jitter_std`` (std of the times about their
least-squares line) estimates: its relative standard error is 1/sqrt(2N) = 1 % at N = 5 000,
so 5 % is a 5-sigma tolerance.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from ingest_fixtures import read_mcap_record
from typer.testing import CliRunner

from flexid.cli import app

TS, N, SIGMA = 0.002, 5000, 0.1 * 0.002
A, F, B, G = 1.0, 3.0, 0.3, 11.0


def _x(t):
    return A * np.sin(2 * np.pi * F * t) + B * np.cos(2 * np.pi * G * t)


def _run(tmp_path, t, extra: str):
    rows = [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), _x(t).tolist(), (0.5 * _x(t - 0.01)).tolist())]
    (tmp_path / "j.csv").write_text("time,u,y\n" + "\n".join(rows) + "\n")
    (tmp_path / "j.yaml").write_text(f"""name: j
ingest:
  estimation:
    path: j.csv
    time: time
    {extra}
    channels: {{u: {{column: u}}, out: {{column: "y"}}}}
identify: {{input: u, output: out, orders: [2]}}
""")
    r = CliRunner().invoke(app, ["ingest", str(tmp_path / "j.yaml"), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
    return r


def _signals(path):
    return read_mcap_record(path, "/signals")


def test_jittered_times_are_resampled_within_the_interpolation_bound(tmp_path):
    rng = np.random.default_rng(11)
    t = np.arange(N) * TS + 0.5 + SIGMA * rng.standard_normal(N)
    r = _run(tmp_path, t, f"resample: linear\n    sample_time: {TS}")
    assert r.exit_code == 0, r.output
    sig = _signals(tmp_path / "runs/j/ingest/signals.mcap")
    h = float(np.max(np.diff(t)))
    bound = (A * (2 * np.pi * F) ** 2 + B * (2 * np.pi * G) ** 2) * h * h / 8
    err = np.max(np.abs(sig["u"] - _x(sig["t"])))
    assert err <= bound, (err, bound)
    assert err > 0.01 * bound  # the check can fail: the values were interpolated, not copied
    np.testing.assert_allclose(np.diff(sig["t"]), TS, rtol=1e-9)
    s = json.loads((tmp_path / "runs/j/ingest/summary.json").read_text())
    assert s["time"]["resampled"] is True and s["time"]["method"] == "linear"
    assert abs(s["time"]["jitter_std"] / SIGMA - 1) < 0.05, s["time"]["jitter_std"]
    assert s["sample_time"] == TS


def test_jitter_beyond_the_tolerance_without_resampling_is_an_error(tmp_path):
    rng = np.random.default_rng(12)
    t = np.arange(N) * TS + SIGMA * rng.standard_normal(N)
    r = _run(tmp_path, t, "")
    assert r.exit_code == 2 and "jitter" in r.output and "resample: linear" in r.output, r.output
    assert not (tmp_path / "runs").exists()


def test_small_jitter_is_reported_and_the_grid_kept(tmp_path):
    rng = np.random.default_rng(13)
    sigma = 0.002 * TS  # below the default jitter_tolerance of 1 % of Ts
    t = np.arange(N) * TS + sigma * rng.standard_normal(N)
    r = _run(tmp_path, t, "")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "runs/j/ingest/summary.json").read_text())
    assert abs(s["time"]["jitter_std"] / sigma - 1) < 0.05
    assert s["time"]["resampled"] is False and s["sample_time"] == TS
    sig = _signals(tmp_path / "runs/j/ingest/signals.mcap")
    np.testing.assert_array_equal(sig["u"], _x(t))  # on the nominal grid, the recorded values unchanged


def test_resampling_onto_a_coarser_grid_than_recorded_warns_about_aliasing(tmp_path):
    """resample: linear at 4 ms of a 1 ms record interpolates without filtering: a 300 Hz component (above the new
    Nyquist 125 Hz) aliases into the band. ingest says so; resampling at the recorded step says nothing."""
    t = np.arange(4000) * 1e-3
    rng = np.random.default_rng(2)
    u = np.repeat(rng.choice([-1.0, 1.0], size=1000), 4)
    y = np.convolve(u, [0.0, 0.5, 0.3])[:u.size] + 0.1 * np.sin(2 * np.pi * 300 * t)
    rows = [f"{float(a)!r},{float(b)!r},{float(c)!r}" for a, b, c in zip(t, u, y)]
    (tmp_path / "rec.csv").write_text("t,u,y\n" + "\n".join(rows) + "\n")
    for ts, warned in ((0.004, True), (0.001, False)):
        (tmp_path / "rec.yaml").write_text(
            "name: rec\ningest:\n  estimation:\n    path: rec.csv\n    time: t\n    resample: linear\n"
            f"    sample_time: {ts}\n    channels: {{u: {{column: u}}, out: {{column: 'y'}}}}\n"
            "identify: {input: u, output: out, orders: [2]}\n")
        r = CliRunner().invoke(app, ["ingest", str(tmp_path / "rec.yaml"), "--runs-dir", str(tmp_path / "runs"), "-q"])
        assert r.exit_code == 0, r.output
        assert ("warning: ingest.estimation.sample_time: resample: linear onto 0.004 s, coarser than the recorded "
                "step (0.001 s median)" in r.output) == warned, r.output
        assert ("aliases above 125 Hz" in r.output) == warned


def test_a_coarse_resampling_split_for_validation_is_warned_about_once_by_the_key_written(tmp_path):
    """ingest.validation: {split: f} halves the estimation record: its coarse grid is the estimation's, warned
    about as ingest.estimation.sample_time (a second warning named ingest.validation.sample_time, no such key)."""
    t = np.arange(4000) * 1e-3
    u = np.repeat(np.random.default_rng(2).choice([-1.0, 1.0], size=1000), 4)
    y = np.convolve(u, [0.0, 0.5, 0.3])[:u.size]
    rows = [f"{float(a)!r},{float(b)!r},{float(c)!r}" for a, b, c in zip(t, u, y)]
    (tmp_path / "rec.csv").write_text("t,u,y\n" + "\n".join(rows) + "\n")
    (tmp_path / "rec.yaml").write_text(
        "name: rec\ningest:\n  estimation:\n    path: rec.csv\n    time: t\n    resample: linear\n"
        "    sample_time: 0.004\n    channels: {u: {column: u}, out: {column: 'y'}}\n  validation: {split: 0.7}\n"
        "identify: {input: u, output: out, orders: [2], validation: experiment}\n")
    r = CliRunner().invoke(app, ["ingest", str(tmp_path / "rec.yaml"), "--runs-dir", str(tmp_path / "runs"), "-q"])
    assert r.exit_code == 0, r.output
    assert r.output.count("coarser than the recorded step") == 1, r.output
    assert "warning: ingest.estimation.sample_time: resample: linear onto 0.004 s" in r.output
    assert "ingest.validation.sample_time" not in r.output


def test_resampling_checks_and_describes_only_the_trimmed_record(tmp_path):
    """With resample: linear, start/stop trim before the checks: a NaN before ``start`` is neither an error (gaps:
    error) nor listed as a filled gap, and the jitter facts describe the kept part (its jitter 10× the rest's)."""
    rng = np.random.default_rng(4)
    t = np.arange(N) * TS + SIGMA * rng.standard_normal(N)
    t[:500] = np.arange(500) * TS + 5 * SIGMA * rng.uniform(-1, 1, 500)  # before start: jittered far more
    t = np.sort(t)
    x = _x(t)
    x[100] = np.nan  # at ~0.2 s, before start
    rows = [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), x.tolist(), (0.5 * x).tolist())]
    (tmp_path / "j.csv").write_text("time,u,y\n" + "\n".join(rows) + "\n")
    for gaps in ("error", "interpolate"):
        (tmp_path / "j.yaml").write_text(f"""name: j
ingest:
  estimation:
    path: j.csv
    time: time
    resample: linear
    sample_time: {TS}
    start: 2.0
    stop: 9.0
    gaps: {gaps}
    channels: {{u: {{column: u}}, out: {{column: "y"}}}}
identify: {{input: u, output: out, orders: [2]}}
""")
        r = CliRunner().invoke(app, ["ingest", str(tmp_path / "j.yaml"), "--runs-dir", str(tmp_path / "runs"), "--quiet"])
        assert r.exit_code == 0, r.output
        summary = json.loads((tmp_path / "runs/j/ingest/summary.json").read_text())
        assert summary["channels"]["u"]["gaps"]["count"] == 0
        time = summary["time"]
        assert time["jitter_std"] < 1.5 * SIGMA and time["samples_dropped_by_trim"] > 4000 - 3600
        assert time["start"] == 2.0 and summary["samples"] == int(round(7.0 / TS)) + 1


@pytest.mark.parametrize("t0, n", [(0.0, 1_000_000), (1.7e9, 20_000), (12.345, 300_001)])
def test_the_grid_fit_of_a_long_record_is_the_extended_precision_one(t0, n):
    """The least-squares grid of 10⁶ times k·1 ms (their own rounding about it: 2.5e-14 s) had Ts off by 8e-13
    relative and residuals of 4e-10 s at the ends, reported as the jitter; it is now numpy's extended-precision
    (long double) fit of the same times, to their resolution (an ulp of the last time)."""
    from flexid.ingest.process import _grid_fit

    rng = np.random.default_rng(5)
    k = np.arange(n)
    for jitter in (0.0, 2e-6):
        t = t0 + k * 1e-3 + jitter * rng.standard_normal(n)
        kl, tl = k.astype(np.longdouble), t.astype(np.longdouble)
        kc = kl - kl.mean()
        ts_ref = (kc * (tl - tl.mean())).sum() / (kc * kc).sum()
        resid_ref = tl - tl.mean() - ts_ref * kc
        got_t0, got_ts, resid = _grid_fit(t.copy())
        ulp = np.spacing(abs(t0) + n * 1e-3)  # the times' own resolution at the record's end
        assert abs(got_ts - float(ts_ref)) <= 1e-15 * 1e-3, (got_ts, float(ts_ref))
        assert abs(np.std(resid) - float(np.std(resid_ref))) <= ulp, (np.std(resid), float(np.std(resid_ref)))
        assert np.max(np.abs(resid - resid_ref.astype(float))) <= 2 * ulp
        assert abs(got_t0 - float(tl.mean() - ts_ref * kl.mean())) <= 2 * ulp
