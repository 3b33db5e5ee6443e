"""One BLAS thread per flexid process, unless the user has chosen a number.

OpenBLAS (numpy's and scipy's wheels) splits long dot products and matrix products across
threads, and the order in which the partial sums are added depends on the number of threads,
so the same config and seed gave results that differed in the last digits from one machine to
another (identify's fit and residual statistics: measured, 2 threads against 1). flexid's
matrices are small (at most a few hundred columns), so the threads saved no time either; they
took CPU from the plot processes (docs/performance.md). Dask's workers are started with one
thread each for the same reason, so ``flexid sweep`` and ``flexid run`` now agree bit for bit.

:func:`single_threaded_blas` must run before numpy is first imported: the libraries read the
variables once, when they are loaded. The CLI calls it first thing; API users who want the
same bits set the variables themselves.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

#: the variables OpenBLAS, OpenMP, MKL and BLIS read for their number of threads
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


def single_threaded_blas(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Set every variable of :data:`BLAS_THREAD_VARIABLES` to ``"1"`` unless one of them is set.

    Returns ``True`` if it set them, ``False`` if the user had chosen (any one set counts as a
    choice, and is left to the library that reads it).
    """
    if any(name in environ for name in BLAS_THREAD_VARIABLES):
        return False
    for name in BLAS_THREAD_VARIABLES:
        environ[name] = "1"
    return True
