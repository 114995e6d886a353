"""Figures saved by a second process while this one goes on computing (docs/performance.md,
"The comparison's figures in a second process").

Inside ``with background_figures():``, :func:`granflow.figures.write_formats` hands each
figure, pickled before its layout, to a worker process and returns its paths at once: laying
a figure out and writing its PNG and PDF is most of its cost, and the comparison's fits keep
this process busy meanwhile. The worker takes the figures oldest first, one at a time. Leaving
the block waits for every file: this process writes the figures the worker has not taken,
newest first, until none is left, then waits for the one it has. The PNGs are the same bytes
either way (tests/reproduce/test_background_figures.py).

The worker is ``python -m granflow.figure_worker`` with this process's ``sys.path``, talking
over its standard input and output: not a ``multiprocessing`` child, which would run this
process's main script again in the worker (a user's script without a ``__main__`` guard
would start its work again there).

What can go wrong stays this process's:

- an error of the worker (a full disk, an unwritable folder) is raised here when the block is
  left, as the same exception, after the other figures are written;
- a worker that dies (killed, out of memory) or cannot start loses nothing: this process
  writes what it had not finished;
- Ctrl-C is the run's to handle (granflow.signals decides when to stop): the worker is in a
  process group of its own, which a terminal's Ctrl-C does not reach, and ignores SIGINT
  sent to it; a figure is never cut (each file is written atomically, granflow.atomic); a
  worker whose parent has gone ends when its input does;
- with one CPU for this process the block writes in place, as without it.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import struct
import subprocess
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterator
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

_ACTIVE: ContextVar[FigureWorker | None] = ContextVar("granflow_background_figures", default=None)

#: a frame's length, before its bytes
_LENGTH = struct.Struct("<Q")

Write = Callable[[Any, Path, float], None]


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity where the system has one; also how
    many scenes ``granflow compile`` compiles side by side)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def active() -> FigureWorker | None:
    """The worker of the innermost ``background_figures`` block, or None."""
    return _ACTIVE.get()


def send_frame(stream: BinaryIO, payload: bytes) -> None:
    stream.write(_LENGTH.pack(len(payload)) + payload)
    stream.flush()


def read_frame(stream: BinaryIO) -> bytes | None:
    """The next frame, None at the end of the stream (the other side has gone)."""
    head = stream.read(_LENGTH.size)
    if len(head) < _LENGTH.size:
        return None
    (length,) = _LENGTH.unpack(head)
    payload = stream.read(length)
    return payload if len(payload) == length else None


@dataclass
class Job:
    """One figure: ``write(fig, stem, dpi)`` writes it (a module-level function, which the
    worker finds by its name). ``state``: waiting, taken (by the worker), done (by it), lost
    (the worker died with it) or here (written by this process)."""

    write: Write
    fig: Any
    stem: Path
    dpi: float
    blob: bytes
    outputs: tuple[Path, ...]  # the files it writes
    state: str = "waiting"
    error: BaseException | None = None


@dataclass
class FigureWorker:
    """The worker process and the figures handed to it (see the module docstring)."""

    process: subprocess.Popen
    jobs: list[Job] = field(default_factory=list)
    waiting: deque[Job] = field(default_factory=deque)
    changed: threading.Condition = field(default_factory=threading.Condition)
    closing: bool = False

    def submit(self, write: Write, fig, stem: Path, dpi: float, outputs: list[Path]) -> None:
        """Hand ``fig`` to the worker, to be written as ``stem`` with every format (the files
        ``outputs``)."""
        blob = pickle.dumps((write, pickle.dumps(fig), str(stem), dpi))
        job = Job(write, fig, stem, dpi, blob, tuple(outputs))
        with self.changed:
            self.jobs.append(job)
            self.waiting.append(job)
            self.changed.notify_all()

    def feed(self) -> None:
        """The thread that hands the worker its figures, oldest first, one at a time."""
        while True:
            with self.changed:
                while not self.waiting and not self.closing:
                    self.changed.wait()
                if not self.waiting:
                    return
                job = self.waiting.popleft()
                job.state = "taken"
            state, error = self._have_written(job)
            with self.changed:
                job.state, job.error = state, error
                self.changed.notify_all()
            if state == "lost":
                return

    def _have_written(self, job: Job) -> tuple[str, BaseException | None]:
        try:
            send_frame(self.process.stdin, job.blob)
            reply = read_frame(self.process.stdout)
        except (OSError, ValueError):  # a closed pipe: the worker has gone
            reply = None
        if reply is None:
            return "lost", None
        return "done", pickle.loads(reply)

    def finish(self) -> None:
        """Every figure written (module docstring); the first error raised once all are."""
        while True:
            with self.changed:
                if not self.waiting:
                    self.closing = True
                    self.changed.notify_all()
                    break
                job = self.waiting.pop()  # the newest: the worker takes the oldest
                job.state = "here"
            job.error = _write_here(job)
        with self.changed:
            while any(job.state == "taken" for job in self.jobs):
                self.changed.wait()
        for job in self.jobs:
            if job.state == "lost":
                _remove_partial_files(job)
                job.state, job.error = "here", _write_here(job)
        errors = [job.error for job in self.jobs if job.error is not None]
        if errors:
            raise errors[0]


def _remove_partial_files(job: Job) -> None:
    """A worker killed while it wrote a figure leaves the temporary file of its atomic write
    (granflow.atomic) beside the figure: removed, so the folder holds the figures alone."""
    from granflow.atomic import remove_temporaries

    for path in job.outputs:
        remove_temporaries(path)


def _write_here(job: Job) -> BaseException | None:
    try:
        job.write(job.fig, job.stem, job.dpi)
    except Exception as exc:  # noqa: BLE001 (raised by finish, once all are written)
        return exc
    return None


def _start_worker() -> subprocess.Popen | None:
    """``python -m granflow.figure_worker`` on this process's ``sys.path``, in a process
    group of its own (a terminal's Ctrl-C reaches the foreground group: this process's);
    None where no process can be started."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    command = [sys.executable, "-m", "granflow.figure_worker"]
    group = {"process_group": 0} if os.name == "posix" else {}
    try:
        return subprocess.Popen(
            command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, **group
        )
    except OSError:
        return None


@contextlib.contextmanager
def background_figures(enabled: bool | None = None) -> Iterator[FigureWorker | None]:
    """Figures written by a worker process inside the block (module docstring). ``enabled``:
    None for "when this process may use two CPUs"."""
    if enabled is None:
        enabled = usable_cpus() >= 2
    process = _start_worker() if enabled else None
    if process is None:
        yield None
        return
    worker = FigureWorker(process)
    feeder = threading.Thread(target=worker.feed, name="granflow figure worker", daemon=True)
    feeder.start()
    token = _ACTIVE.set(worker)
    try:
        try:
            yield worker
        finally:
            _ACTIVE.reset(token)
        worker.finish()
    finally:  # after an error in the block, the figures not taken are not written
        with worker.changed:
            worker.waiting.clear()
            worker.closing = True
            worker.changed.notify_all()
        feeder.join()
        _stop(process)


def _stop(process: subprocess.Popen) -> None:
    """The worker's end: its input closed, it ends after the figure it has."""
    with contextlib.suppress(OSError):
        process.stdin.close()
    try:
        process.wait(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
    process.stdout.close()
