"""Logs every top-level numba compile of this process (benchmarks/suite_compiles.py).

Imported at start-up by any Python that has this folder on ``PYTHONPATH`` and
``COMPILE_LOG_DIR`` set: it imports numba (so start-up tests fail under it) and writes, at
exit, ``COMPILE_LOG_DIR/<pid>.json``: one ``[function, seconds, test]`` row per top-level
compile (a compile and every compile nested in it), ``test`` being pytest's current test (or
the command line). A measuring aid only; nothing in granflow imports it.
"""

import atexit
import json
import os
import sys
import time

_LOG = os.environ.get("COMPILE_LOG_DIR")
if _LOG:
    import numba.core.event as _event

    _depth = [0]
    _started = [0.0]
    _rows = []

    class _Listener(_event.Listener):
        def on_start(self, event):
            if _depth[0] == 0:
                _started[0] = time.perf_counter()
            _depth[0] += 1

        def on_end(self, event):
            _depth[0] -= 1
            if _depth[0] == 0:
                func = getattr(event.data["dispatcher"], "py_func", None)
                name = f"{func.__module__}.{func.__qualname__}" if func else "?"
                test = os.environ.get("PYTEST_CURRENT_TEST", " ".join(sys.argv[:3]))
                _rows.append([name, time.perf_counter() - _started[0], test])

    _event.register("numba:compile", _Listener())

    def _write():
        if _rows:
            with open(os.path.join(_LOG, f"{os.getpid()}.json"), "w") as out:
                json.dump(_rows, out)

    atexit.register(_write)
