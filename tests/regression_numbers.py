"""Headline numbers of a run, as pinned by ``tests/test_regression_v01.py``.

The numbers are those the 0.1 architecture issue promised to keep: per optimiser the tuned
gains and cost (``result.json``), and per optimiser and plant the step metrics, the cost and
the stability verdict of the undisturbed and the disturbed runs (``report.json``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

OPTIMIZERS = ("ga", "pso")
TUNE_KEYS = ("kp", "ki", "kd", "cost")
STEP_KEYS = ("rise_time", "overshoot_percent", "settling_time", "peak", "peak_time", "steady_state_error", "cost")


def _number(value):
    """A JSON number, or ``None`` for a non-finite one (written as a string or null)."""
    if value is None or isinstance(value, str):
        return None
    return float(value) if math.isfinite(value) else None


def headline(run: Path) -> dict:
    """``{dotted key: number or bool or None}`` of one run folder."""
    result = json.loads((run / "tune" / "result.json").read_text())
    report = json.loads((run / "evaluate" / "report.json").read_text())
    out: dict = {}
    for opt in OPTIMIZERS:
        for key in TUNE_KEYS:
            out[f"tune.{opt}.{key}"] = _number(result[opt][key])
        for plant, metrics in report["controllers"][opt].items():
            if plant not in ("model", "fd"):
                continue
            out[f"evaluate.{opt}.{plant}.stable"] = bool(metrics["stable"])
            for key in STEP_KEYS:
                out[f"evaluate.{opt}.{plant}.{key}"] = _number(metrics[key])
                out[f"evaluate.{opt}.{plant}.disturbed.{key}"] = _number(metrics["disturbed"][key])
    return out


if __name__ == "__main__":  # python tests/regression_numbers.py RUN_FOLDER > expected.json
    import sys

    print(json.dumps(headline(Path(sys.argv[1])), indent=1, sort_keys=True))
