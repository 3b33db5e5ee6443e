"""The identify stage's figures with a broken pole map: a figure that fails in the plot processes.

The drawing processes import a figure module by name (forked from the fork server, not from the test), so a
monkeypatch in the test's own process does not reach them; a test points the stage at this module instead.
"""

from flexid.plots.identify import *  # noqa: F401,F403 - every other figure as it is


def pole_map(*args, **kwargs):
    raise ValueError("a broken figure")
