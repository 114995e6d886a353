"""Figures saved by a second process while this one goes on computing (docs/performance.md,
"The comparison's figures in a second process").

Inside ``with background_figures():``, :func:`granflow.figures.write_formats` hands each
figure, pickled before its layout, to one worker process and returns its paths at once; laying
a figure out and writing its PNG and PDF is ~60 % of a figure's cost, and the comparison's
fits keep this process busy meanwhile. Leaving the block waits for every file: first this
process writes, newest first, the figures the worker has not begun (so the two finish
together), then it waits for the worker's. The files are the same: the PNGs are the same
bytes either way (tests/reproduce/test_background_figures.py).

What can go wrong stays this process's:

- an error of the worker (a full disk, an unwritable folder) is raised here when the block is
  left, as the same exception type, after the other figures are written;
- a worker that dies (killed, out of memory) or cannot start loses nothing: this process
  writes what it had not finished;
- the worker ignores SIGINT: Ctrl-C reaches the whole process group, and the run's own
  handler (granflow.signals) decides when to stop; a figure is never cut (each file is
  written atomically, granflow.atomic);
- with one CPU for this process, in a daemonic process (a pool's worker, which may not start
  processes), or where no process can be started, the block writes in place, as without it.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

_ACTIVE: ContextVar[FigureWorker | None] = ContextVar("granflow_background_figures", default=None)


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity where the system has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def active() -> FigureWorker | None:
    """The worker of the innermost ``background_figures`` block, or None."""
    return _ACTIVE.get()


@dataclass
class _Pending:
    future: Future | None
    write: Callable[[Any, Path, float], None]
    fig: Any
    stem: Path
    dpi: float


@dataclass
class FigureWorker:
    """One worker process and the figures handed to it (see the module docstring)."""

    pool: ProcessPoolExecutor
    pending: list[_Pending] = field(default_factory=list)

    def submit(self, write: Callable[[Any, Path, float], None], fig, stem: Path, dpi: float):
        """Hand ``fig`` to the worker, which calls ``write(fig, stem, dpi)`` (a module-level
        function: the worker finds it by its name)."""
        try:
            future = self.pool.submit(_write, write, pickle.dumps(fig), str(stem), dpi)
        except BrokenProcessPool:  # the worker is gone: written here when the block ends
            future = None
        self.pending.append(_Pending(future, write, fig, stem, dpi))

    def finish(self) -> None:
        """Every figure written: the ones the worker has not begun by this process (newest
        first), then the worker's awaited; the first error raised once all are done."""
        errors: list[BaseException] = []
        for item in reversed(self.pending):
            if item.future is None or item.future.cancel():
                _write_here(errors, item)
        for item in self.pending:
            if item.future is None or item.future.cancelled():
                continue
            try:
                item.future.result()
            except BrokenProcessPool:  # died mid-figure: its file was never put in place
                _write_here(errors, item)
            except Exception as exc:  # noqa: BLE001 (raised below, once all are written)
                errors.append(exc)
        self.pending.clear()
        if errors:
            raise errors[0]


def _write_here(errors: list[BaseException], item: _Pending) -> None:
    try:
        item.write(item.fig, item.stem, item.dpi)
    except Exception as exc:  # noqa: BLE001 (raised by finish, once all are written)
        errors.append(exc)


@contextlib.contextmanager
def background_figures(enabled: bool | None = None) -> Iterator[FigureWorker | None]:
    """Figures written by a worker process inside the block (module docstring). ``enabled``:
    None for "when this process may use two CPUs"."""
    import multiprocessing

    if enabled is None:  # (a daemonic process, a pool's worker, may not start one)
        enabled = usable_cpus() >= 2 and not multiprocessing.current_process().daemon
    if not enabled:
        yield None
        return
    # spawn, not fork: this process may hold numba's worker threads and LLVM's state
    pool = ProcessPoolExecutor(1, multiprocessing.get_context("spawn"), initializer=_start)
    try:
        pool.submit(os.getpid)  # started now, its imports while the fits run
    except (BrokenProcessPool, OSError):  # no process to be had: written in place
        pool.shutdown(wait=False, cancel_futures=True)
        yield None
        return
    worker = FigureWorker(pool)
    token = _ACTIVE.set(worker)
    try:
        try:
            yield worker
        finally:
            _ACTIVE.reset(token)
        worker.finish()
    finally:  # after an error in the block, the figures not begun are not written
        pool.shutdown(wait=True, cancel_futures=True)


def _start() -> None:
    """The worker's first act: Ctrl-C is the run's to handle (module docstring); then
    matplotlib's import (most of a worker's start), before the first figure comes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.backends.backend_pdf  # noqa: F401


def _write(write: Callable[[Any, Path, float], None], blob: bytes, stem: str, dpi: float):
    write(pickle.loads(blob), Path(stem), dpi)
