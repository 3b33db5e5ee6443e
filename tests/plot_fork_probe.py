"""A figure module for ``test_a_ctrl_c_that_reaches_the_plot_processes_as_they_start_is_left_to_the_command``.

Imported by the plot processes' fork server, it sends the Ctrl-C a terminal sends to the whole process
group twice: to the server while it imports, and to each drawing process just after it is forked, before
the executor's initializer has set the process's own handlers. It leaves a file saying it was imported.
"""

import os
import signal
from pathlib import Path

os.kill(os.getpid(), signal.SIGINT)
os.register_at_fork(after_in_child=lambda: os.kill(os.getpid(), signal.SIGINT))
Path(os.environ["FLEXID_PROBE_DIR"], "imported").write_text(str(os.getpid()))
