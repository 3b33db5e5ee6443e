"""numpy.testing and numpy.f2py deferred to first use (flexid/deferred.py): scipy's import no
longer loads them, and code that uses them still gets the real modules."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {str(ROOT)!r})\n" + code],
                          capture_output=True, text=True, timeout=120, env=dict(os.environ, MPLBACKEND="Agg"))
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_without_the_finder_scipy_loads_numpy_testing():
    """The cost the finder removes exists: scipy's `from numpy import *` imports unittest via numpy.testing."""
    assert _python("import numpy, scipy.linalg, scipy.special\nprint('unittest' in sys.modules)") == "True"


def test_scipy_no_longer_loads_numpy_testing_or_f2py():
    out = _python(
        "from flexid.deferred import defer_numpy_extras\n"
        "assert defer_numpy_extras()\n"
        "import numpy, scipy.linalg, scipy.special\n"
        "print('unittest' in sys.modules, 'numpy.f2py.crackfortran' in sys.modules)\n"
    )
    assert out == "False False"


def test_deferred_modules_work_when_used():
    out = _python(
        "from flexid.deferred import defer_numpy_extras\n"
        "defer_numpy_extras()\n"
        "import numpy, scipy.linalg\n"
        "numpy.testing.assert_allclose([1.0, 2.0], [1.0, 2.0 + 1e-12])\n"
        "try:\n"
        "    numpy.testing.assert_allclose(1.0, 1.1)\n"
        "except AssertionError:\n"
        "    print('raises')\n"
        "from numpy.testing import assert_array_equal\n"
        "import numpy.f2py\n"
        "print(assert_array_equal.__module__, callable(numpy.f2py.run_main), 'unittest' in sys.modules)\n"
    )
    assert out.splitlines() == ["raises", "numpy.testing._private.utils True True"]


def test_too_late_is_said_and_changes_nothing():
    out = _python("import numpy.testing\nfrom flexid.deferred import defer_numpy_extras\n"
                  "n = len(sys.meta_path)\nprint(defer_numpy_extras(), len(sys.meta_path) == n)")
    assert out == "False True"


def test_the_cli_installs_the_finder_before_the_command_runs():
    out = _python(
        "import flexid.cli as cli\n"
        "from flexid.deferred import _DeferredFinder\n"
        "cli.app = lambda: print(any(isinstance(f, _DeferredFinder) for f in sys.meta_path))\n"
        "sys.argv = ['flexid', 'runs']\n"
        "try:\n"
        "    cli.main()\n"
        "except SystemExit:\n"
        "    pass\n"
    )
    assert out == "True"
