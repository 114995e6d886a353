"""Loading granflow's cached numba kernels without numba's registry refresh.

Before it loads a function's machine code from its cache, numba (``Cache.load_overload``,
0.68) calls ``target_context.refresh()``, which imports every lowering implementation numba
has (the whole of ``numba.np``, ``numba.cpython``, ``numba.typed``, ...), and through
``numba.np.arraymath`` scipy.linalg, to check for BLAS. Those registries are needed to
*compile*, not to load machine code that is already compiled: the compiler refreshes the
context itself (``numba.core.compiler``) before it compiles anything. The refresh was
about 1 s of the 2.5-3 s start-up of every ``granflow simulate`` with cached kernels
(docs/performance.md, "Start-up").

:func:`install` makes the load of functions from granflow's own modules skip it, and falls
back to numba's own load, refresh included, whenever anything differs from what was measured:

- numba's ``Cache.load_overload`` is not the method this was written against (it must call
  ``refresh`` and then ``_load_overload``): nothing is installed;
- the function is not granflow's (a module whose name does not start with ``granflow``);
- the load without the refresh raises or finds nothing in the cache (a first compile):
  numba's own load runs, as if nothing had been installed.

``GRANFLOW_NUMBA_REFRESH=1`` in the environment leaves numba as it is (to compare the two;
tests/core/test_numba_loading.py runs a scene both ways and gets the same numbers).
"""

from __future__ import annotations

import os

#: the function modules whose cached machine code loads without the refresh
PREFIX = "granflow"
_installed = False


def install() -> bool:
    """Make cached granflow kernels load without numba's registry refresh (module docstring);
    True when it is in place. Idempotent; imports numba (callers are about to load kernels)."""
    global _installed
    if _installed:
        return True
    if os.environ.get("GRANFLOW_NUMBA_REFRESH", "") not in ("", "0"):
        return False
    try:
        from numba.core.caching import Cache
        from numba.core.runtime import rtsys
    except ImportError:
        return False
    numba_load = Cache.__dict__.get("load_overload")
    code = getattr(numba_load, "__code__", None)
    expected = ("refresh", "_guard_against_spurious_io_errors", "_load_overload")
    if code is None or not all(name in code.co_names for name in expected):
        return False

    def load_overload(self, sig, target_context):
        module = getattr(getattr(self, "_py_func", None), "__module__", "") or ""
        if module.startswith(PREFIX):
            try:
                rtsys.initialize(target_context)  # what the refresh does that a load needs
                with self._guard_against_spurious_io_errors():
                    loaded = self._load_overload(sig, target_context)
                if loaded is not None:
                    return loaded
            except Exception:  # anything unexpected: numba's own way, below
                pass
        return numba_load(self, sig, target_context)

    load_overload.__doc__ = numba_load.__doc__
    Cache.load_overload = load_overload
    _installed = True
    return True
