"""Signals as a flag: what the run driver checks between two compiled chunks.

Python's default SIGINT handler raises KeyboardInterrupt from whatever runs; out of a numba
kernel that surfaces as a SystemError and the run's state is lost. So while a run steps,
SIGINT and SIGTERM only set a :class:`StopFlag`, and the driver (granflow.driver) stops at the
end of the chunk, writes its file and exits with status 130 or 143 (:data:`EXIT_STATUS`).
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from granflow.errors import EXIT_SIGINT, EXIT_SIGTERM

#: the exit status of a run stopped by each signal (128 + its number, as shells report it)
EXIT_STATUS = {signal.SIGINT: EXIT_SIGINT, signal.SIGTERM: EXIT_SIGTERM}


@dataclass
class StopFlag:
    """Set by the signal handlers; the driver looks at it between chunks."""

    signum: int | None = None

    def __bool__(self) -> bool:
        return self.signum is not None


@contextlib.contextmanager
def deferred_signals(stop: StopFlag) -> Iterator[StopFlag]:
    """SIGINT and SIGTERM set ``stop`` instead of raising, while the block runs.

    Python's default SIGINT handler raises KeyboardInterrupt from whatever runs; out of a
    numba kernel that surfaces as a SystemError and the run's state is lost. Outside the main
    thread (a Dask worker) signals are left alone: Python delivers them to the main thread."""
    previous: dict[int, Any] = {}

    def handler(signum, frame):
        stop.signum = signum

    try:
        for sig in EXIT_STATUS:
            previous[sig] = signal.signal(sig, handler)
    except ValueError:  # not the main thread
        pass
    try:
        yield stop
    finally:
        for sig, old in previous.items():  # (None: a handler installed outside Python)
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
