"""Signals as a flag: what the run driver checks between two compiled chunks.

Python's default SIGINT handler raises KeyboardInterrupt from whatever runs; out of a numba
kernel that surfaces as a SystemError and the run's state is lost. So while a run steps,
SIGINT and SIGTERM only set a :class:`StopFlag`, and the driver (granflow.driver) stops at the
end of the chunk, writes its file and exits with status 130 or 143 (:data:`EXIT_STATUS`).

Three places take signals this way (docs/architecture.md, "Signals"):

- the main thread of a run (:func:`deferred_signals`); flags nest: a run inside a command
  that holds signals already (the command line holds them from the first moment of the
  process, granflow.entry) sees a signal that came before it started, and the command sees
  those that came during the run;
- a run in another thread (a Dask worker's task thread, where Python delivers no signal):
  its flag is registered, by :func:`run_group` name, and :func:`stop_runs` sets it; a sweep's
  client calls that on its workers when it is interrupted;
- a sweep's local worker processes (:func:`install_worker_handlers`): SIGINT and SIGTERM
  stop the runs of the process at the end of their chunks; after SIGTERM the process ends
  once their files are written.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator
from typing import Any

from granflow.errors import EXIT_SIGINT, EXIT_SIGTERM

#: the exit status of a run stopped by each signal (128 + its number, as shells report it)
EXIT_STATUS = {signal.SIGINT: EXIT_SIGINT, signal.SIGTERM: EXIT_SIGTERM}
#: how long a worker process that got SIGTERM waits for its runs to write their files
WORKER_DRAIN_SECONDS = 120.0


class StopFlag:
    """Set by the signal handlers; the driver looks at it between chunks. The first signal
    counts: a second one (Ctrl-C pressed again while the file is written) changes nothing.
    (A plain class, not a dataclass: the command line imports this module first thing.)"""

    __slots__ = ("signum",)

    def __init__(self, signum: int | None = None):
        self.signum = signum

    def __repr__(self) -> str:
        return f"StopFlag({self.name or None})"

    def __bool__(self) -> bool:
        return self.signum is not None

    def set(self, signum: int) -> None:
        if self.signum is None:
            self.signum = int(signum)

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""

    @property
    def exit_status(self) -> int:
        return EXIT_STATUS.get(self.signum, 128 + int(self.signum or 0))


def _flag_handler(flags: tuple[StopFlag, ...]):
    def handler(signum, frame):
        for flag in flags:
            flag.set(signum)

    handler.stop_flags = flags  # what an inner deferred_signals chains to
    return handler


# ---------------------------------------------------------------------------- other threads
_lock = threading.Lock()
_runs: list[tuple[str | None, StopFlag]] = []  # active runs outside the main thread
_stopped_groups: dict[str, int] = {}  # run groups told to stop, and by which signal
_local = threading.local()  # .group: the run group of this thread's runs
#: the signal a sweep's worker process took (install_worker_handlers), if any: a run that
#: starts in it afterwards stops at once, before writing anything
_worker_stopped: list[int] = []


@contextlib.contextmanager
def run_group(name: str | None) -> Iterator[None]:
    """Runs started in this thread inside the block belong to the group ``name`` (a sweep's
    token), which :func:`stop_runs` can stop alone."""
    previous = getattr(_local, "group", None)
    _local.group = name
    try:
        yield
    finally:
        _local.group = previous


def stop_runs(signum: int = signal.SIGINT, group: str | None = None) -> int:
    """Set the stop flag of every run of ``group`` (None: every run) active in other threads
    of this process; a group stays stopped, so a run of it that starts later stops at once.
    Returns how many runs were told."""
    with _lock:
        if group is not None:
            _stopped_groups.setdefault(group, int(signum))
        told = [flag for g, flag in _runs if group is None or g == group]
    for flag in told:
        flag.set(signum)
    return len(told)


def active_runs(group: str | None = None) -> int:
    """How many runs of ``group`` (None: any) are active in other threads of this process."""
    with _lock:
        return sum(1 for g, _ in _runs if group is None or g == group)


def group_stopped(group: str | None) -> int | None:
    """The signal that stopped ``group``, or None."""
    with _lock:
        return _stopped_groups.get(group) if group is not None else None


def worker_stopped() -> int | None:
    """The signal this sweep worker process took (install_worker_handlers), or None."""
    with _lock:
        return _worker_stopped[0] if _worker_stopped else None


@contextlib.contextmanager
def _registered(stop: StopFlag) -> Iterator[StopFlag]:
    group = getattr(_local, "group", None)
    with _lock:
        if group in _stopped_groups:
            stop.set(_stopped_groups[group])
        elif _worker_stopped:
            stop.set(_worker_stopped[0])
        entry = (group, stop)
        _runs.append(entry)
    try:
        yield stop
    finally:
        with _lock:
            _runs.remove(entry)


# ---------------------------------------------------------------------------- the main thread
@contextlib.contextmanager
def deferred_signals(stop: StopFlag) -> Iterator[StopFlag]:
    """SIGINT and SIGTERM set ``stop`` instead of raising, while the block runs.

    Python's default SIGINT handler raises KeyboardInterrupt from whatever runs; out of a
    numba kernel that surfaces as a SystemError and the run's state is lost. Outside the main
    thread (a Dask worker's task) the flag is registered for :func:`stop_runs` instead."""
    if threading.current_thread() is not threading.main_thread():
        with _registered(stop):
            yield stop
        return
    previous: dict[int, Any] = {}
    outer: list[StopFlag] = []
    for sig in EXIT_STATUS:
        for flag in getattr(signal.getsignal(sig), "stop_flags", ()):
            if flag not in outer:
                outer.append(flag)
    for flag in outer:  # a signal that came before this block: stop at once
        if flag:
            stop.set(flag.signum)
    handler = _flag_handler((stop, *outer))
    try:
        for sig in EXIT_STATUS:
            previous[sig] = signal.signal(sig, handler)
        yield stop
    finally:
        for sig, old in previous.items():  # (None: a handler installed outside Python)
            signal.signal(sig, old if old is not None else signal.SIG_DFL)


def hold_signals(stop: StopFlag) -> dict[int, Any]:
    """Take SIGINT and SIGTERM as ``stop`` from now on (main thread); returns the previous
    handlers, for :func:`release_signals`. The command line calls it first thing."""
    handler = _flag_handler((stop,))
    return {sig: signal.signal(sig, handler) for sig in EXIT_STATUS}


def release_signals(stop: StopFlag, previous: dict[int, Any]) -> None:
    """Give SIGINT and SIGTERM back to ``previous`` (Python's own handling), and deliver a
    signal that ``stop`` caught meanwhile the way those handlers would have."""
    for sig, old in previous.items():
        signal.signal(sig, old if old is not None else signal.SIG_DFL)
    if stop:
        signal.raise_signal(stop.signum)


# ---------------------------------------------------------------------------- worker processes
def install_worker_handlers() -> bool:
    """In a sweep's local worker process (its main thread, e.g. through ``Client.run``):
    SIGINT and SIGTERM stop the process's runs at the end of their chunks, so they write their
    interrupted files; after SIGTERM the process then ends (status 143), as SIGTERM asks.
    Returns whether the handlers were installed (only in the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return False

    def handler(signum, frame):
        # the runs of this process stop, and one the scheduler hands it before the sweep has
        # cancelled its queue does not start (the race left a third interrupted file with two
        # workers)
        with _lock:
            if not _worker_stopped:
                _worker_stopped.append(int(signum))
        stop_runs(signum)
        if signum == signal.SIGTERM:
            threading.Thread(target=_end_when_written, daemon=True).start()

    for sig in EXIT_STATUS:
        signal.signal(sig, handler)
    return True


def _end_when_written() -> None:
    deadline = time.monotonic() + WORKER_DRAIN_SECONDS
    while active_runs() and time.monotonic() < deadline:
        time.sleep(0.05)
    os._exit(EXIT_SIGTERM)
