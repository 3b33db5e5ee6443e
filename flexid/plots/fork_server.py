"""What the plot processes' fork server imports first (:mod:`flexid.plots.worker`): matplotlib, and a prompt end.

The server holds the command's stdout and stderr, which the drawing processes it forks inherit. Once the command
has ended, an ordinary exit would tear matplotlib down first, ~0.06 s in which a pipe from the command stays open
(``flexid evaluate 2>&1 | tee log``, a CI log). The server writes no file, so it ends at once. Only the server: the
command sets :data:`~flexid.plots.worker.SERVER_VARIABLE` for its start, and it is taken out of the environment here
(the drawing processes end through ``os._exit`` anyway; any other process importing this module ends as usual).
"""

import atexit
import os

import matplotlib.backends.backend_agg  # noqa: F401
import matplotlib.figure  # noqa: F401

from flexid.plots.worker import SERVER_VARIABLE

if os.environ.pop(SERVER_VARIABLE, None) == "1":
    atexit.register(os._exit, 0)
