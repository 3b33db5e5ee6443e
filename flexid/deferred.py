"""numpy.testing and numpy.f2py loaded when first used, not when scipy is imported.

Every scipy subpackage imports its vendored ``array_api_compat.numpy``, which copies numpy's
namespace with ``from numpy import *``. numpy 2's ``__all__`` names its lazily loaded
submodules, so that line imports them all, among them ``numpy.testing`` (unittest, difflib,
… 94 modules, ~45 ms) and ``numpy.f2py`` (Fortran wrapping, ~25 ms), which no flexid command
uses. :func:`defer_numpy_extras` puts a finder first on ``sys.meta_path`` that gives those two
names :class:`importlib.util.LazyLoader`'s deferred modules: the star import then binds a
module object that executes on its first attribute access, so code that does use them works
as before. The CLI calls it first thing (docs/performance.md); library users are unaffected.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys

#: modules executed on first attribute access instead of on import
DEFERRED_MODULES = frozenset({"numpy.testing", "numpy.f2py"})


class _DeferredFinder(importlib.abc.MetaPathFinder):
    """Finds the modules of :data:`DEFERRED_MODULES` as the path finder does, with a lazy loader."""

    def find_spec(self, name, path, target=None):
        if name not in DEFERRED_MODULES:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return None
        spec.loader = importlib.util.LazyLoader(spec.loader)
        return spec


def defer_numpy_extras() -> bool:
    """Install the finder (once); ``False`` if a deferred module is imported already (nothing to gain)."""
    if any(isinstance(f, _DeferredFinder) for f in sys.meta_path):
        return True
    if any(name in sys.modules for name in DEFERRED_MODULES):
        return False
    sys.meta_path.insert(0, _DeferredFinder())
    return True
