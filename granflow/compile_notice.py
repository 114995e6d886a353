"""Making a first compile visible: a progress task while numba compiles a kernel it did not find
in its cache.

numba signals ``numba:compile`` only on a cache miss (a cached kernel is loaded without it), so
a listener on that event is exactly "this kernel is not in the cache yet": a later run of the
same effect set loads the machine code and shows nothing. The core reports the compile through
its progress callback (granflow.progress) as a task named after what is compiled; only the CLI
draws it (docs/performance.md, "First runs compile").
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

from granflow.progress import ProgressCallback, ProgressEvent, report

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow.plugin import Engine

#: the task's name ends with this, so the user knows the wait is paid once
ONCE = "once per effect set"
#: the unit of a compile task's events (kernels compiled): how a display tells them apart
UNIT = "kernels"


def compile_task(what: str) -> str:
    """The progress task of a compile: ``compiling the DEM kernel for effects ..., once per
    effect set``."""
    return f"compiling {what}, {ONCE}"


def is_compile(event: ProgressEvent) -> bool:
    """Whether ``event`` is a compile task's (the CLI prints its name as a message line)."""
    return event.unit == UNIT


@contextlib.contextmanager
def compile_notice(
    progress: ProgressCallback | None, engine: Engine, config: StrictModel
) -> Iterator[_CompileSpans | None]:
    """While the block runs, each numba compile of a function of ``engine``'s package (its
    top-level module name; the DEM engine's generated kernel modules share that prefix) is
    reported to ``progress`` as the task :func:`compile_task` of ``engine.compiles(config)``:
    running while numba compiles, complete when it is done. Yields the spans (compiled count,
    seconds), or None when nobody listens or the engine compiles nothing."""
    what = engine.compiles(config)
    if progress is None or what is None:
        yield None
        return
    from numba.core import event  # the engine imports numba anyway

    package = type(engine).__module__.partition(".")[0]
    listener = _listener_class()(progress, compile_task(what), package)
    event.register("numba:compile", listener)
    try:
        yield listener
    finally:
        event.unregister("numba:compile", listener)


def warm_kernels(
    engine: Engine,
    config: StrictModel,
    seed: int,
    progress: ProgressCallback | None,
    *,
    contact_stress: bool = False,
) -> _CompileSpans | None:
    """Start ``config`` in ``engine`` and take one step, so that every kernel its runs need is
    compiled into the cache (or loaded from it) before a first run: ``granflow compile``.
    ``contact_stress``: the runs measure the contact stress (``[profile] contact_stress``),
    so the step measures it too (an engine compiles other kernels for that)."""
    if engine.whole_run(config) or engine.compiles(config) is None:
        return None
    with compile_notice(progress or (lambda event: None), engine, config) as spans:
        measures = frozenset({"contact_stress"}) if contact_stress else frozenset()
        stepper = engine.start_measuring(config, seed, measures)
        try:
            if contact_stress:
                from granflow.stress import LayerGrid

                stepper.measure_contacts(LayerGrid(0.0, 1.0, 1))  # (any grid: the same code)
            stepper.advance(1)
            stepper.frame()
            stepper.observables()
        finally:
            stepper.close()
    return spans


def _listener_class():
    """numba's listeners must subclass its ``Listener``: the class is made on first use, so that
    importing this module does not import numba."""
    global _Listener
    if _Listener is None:
        from numba.core.event import Listener

        _Listener = type("CompileListener", (_CompileSpans, Listener), {})
    return _Listener


_Listener = None


class _CompileSpans:
    """What the ``numba:compile`` listener does: nested compiles (a kernel and the functions it
    calls) make one span. The task counts spans: while kernel k compiles it stands at k - 1 of
    k, and each finished kernel completes it, so a progress bar shows the compile running and
    done without claiming to know how many kernels are still to come."""

    def __init__(self, progress: ProgressCallback, task: str, package: str):
        self.progress = progress
        self.task = task
        self.package = package
        self.depth = 0
        self.compiled = 0  # outermost compiles finished
        self.seconds = 0.0
        self.started = 0.0

    def notify(self, event) -> None:
        module = getattr(event.data["dispatcher"].py_func, "__module__", "") or ""
        if not module.startswith(self.package):
            return
        if event.is_start:
            self.on_start(event)
        else:
            self.on_end(event)

    def on_start(self, event) -> None:
        self.depth += 1
        if self.depth == 1:  # kernel k starts: k - 1 of k done
            self.started = time.perf_counter()
            self._report(self.compiled, self.compiled + 1)

    def on_end(self, event) -> None:
        self.depth -= 1
        if self.depth == 0:  # kernel k done: k of k
            self.compiled += 1
            self.seconds += time.perf_counter() - self.started
            self._report(self.compiled, self.compiled)

    def _report(self, done: int, known: int) -> None:
        report(self.progress, self.task, float(done), float(known), unit=UNIT)
