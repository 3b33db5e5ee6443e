"""What the plot processes' fork server imports first (:mod:`flexid.plots.worker`): matplotlib, and a prompt end.

The server holds the command's stdout and stderr; tearing matplotlib down once the command has ended kept a pipe from
it (``flexid evaluate 2>&1 | tee log``) open ~0.06 s more. Only the server ends at once: the command sets
:data:`~flexid.plots.worker.SERVER_VARIABLE` to its own pid for the server's start, taken out of the environment here (the
drawing processes end through ``os._exit`` anyway; any other process that imports this module ends as usual).
"""

import atexit
import os

import matplotlib.backends.backend_agg  # noqa: F401
import matplotlib.figure  # noqa: F401

from flexid.plots.worker import SERVER_VARIABLE

if os.environ.pop(SERVER_VARIABLE, None) == str(os.getppid()):  # started by the command that set it (not inherited)
    atexit.register(os._exit, 0)
