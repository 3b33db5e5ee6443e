"""Speed of ``flexid runs`` and ``flexid show`` against the CLI's bare start-up (``flexid -V``), same run.

Builds one small run (the tests' shared config), copies it into 10 run folders, and times each
command as a fresh process (median of 5). ``flexid runs`` hashes every artifact its manifests
list, so its cost grows with the bytes in the runs folder; the figures print that size too.
"""

from __future__ import annotations

import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.small_config import SMALL_REST, small_config  # noqa: E402

COPIES = 10
REPEATS = 5


def _time(args: list[str], cwd: Path) -> float:
    walls = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "flexid", *args], cwd=cwd, check=True, capture_output=True)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "small.yaml").write_text(small_config("small", 5, SMALL_REST))
        subprocess.run([sys.executable, "-m", "flexid", "run", "small.yaml", "--quiet"], cwd=tmp, check=True,
                       capture_output=True)
        for i in range(1, COPIES):
            shutil.copytree(tmp / "runs" / "small", tmp / "runs" / f"copy{i}")
        size = sum(p.stat().st_size for p in (tmp / "runs").rglob("*") if p.is_file())
        base = _time(["-V"], tmp)
        runs = _time(["runs"], tmp)
        show = _time(["show", "small.yaml"], tmp)
    print(f"flexid -V (start-up baseline)      {base * 1e3:7.0f} ms")
    print(f"flexid runs ({COPIES} runs, {size / 1e6:.0f} MB)      {runs * 1e3:7.0f} ms  ({runs / base:.1f}x the baseline)")
    print(f"flexid show CONFIG                 {show * 1e3:7.0f} ms  ({show / base:.1f}x the baseline)")


if __name__ == "__main__":
    main()
