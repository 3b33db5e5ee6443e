"""Refusals found by the hostile pass that named the file but not the key the user has to change."""

from tests.small_config import flexid_cli


def test_a_shaper_longer_than_the_tuning_horizon_names_tune_horizon(small_run, tmp_path):
    run = small_run.copy(tmp_path)
    text = run.config.read_text()
    assert "  horizon: 5.0\n" in text
    run.config.write_text(text.replace("  horizon: 5.0\n", "  horizon: 5.0\n  shaper: {kinds: [zvd], frequencies_hz: [0.15]}\n"))
    proc = flexid_cli("tune", run.config.name, "--runs-dir", "runs", "--quiet", cwd=run.cwd, timeout=600)
    assert proc.returncode == 2, proc.stderr
    # the ZVD at 0.15 Hz lasts 1/0.15 = 6.67 s: the shaper and the horizon are the two keys that can fix it
    assert "small.yaml" in proc.stderr and "tune.shaper: the shaper lasts" in proc.stderr, proc.stderr
    assert "(tune.horizon: 5 s)" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
