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
import importlib.abc
import importlib.util
import sys
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, NamedTuple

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
    seconds), or None when nobody listens or the engine compiles nothing.

    numba is not imported for it: a run whose kernels were built ahead of time never imports
    numba. The listener is registered when numba is imported, if it is (``_when_imported``)."""
    what = engine.compiles(config)
    if progress is None or what is None:
        yield None
        return
    package = type(engine).__module__.partition(".")[0]
    spans = _CompileSpans(progress, compile_task(what), package)
    registered = []

    def register() -> None:
        from numba.core import event

        listener = _listener_class()(spans)
        event.register("numba:compile", listener)
        registered.append((event, listener))

    hook = _when_imported("numba", register)
    try:
        yield spans
    finally:
        if hook in sys.meta_path:
            sys.meta_path.remove(hook)
        for event, listener in registered:
            event.unregister("numba:compile", listener)


class _AfterImport(importlib.abc.MetaPathFinder):
    """Calls ``callback`` once the module ``name`` has been imported (a post-import hook):
    it finds the module as the finders after it would, and runs the callback after the
    module's own code."""

    def __init__(self, name: str, callback: Callable[[], None]):
        self.name = name
        self.callback = callback

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self.name:
            return None
        sys.meta_path.remove(self)  # once; and so that the search below finds the real one
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        run_module = spec.loader.exec_module

        def exec_module(module) -> None:
            run_module(module)
            self.callback()

        spec.loader.exec_module = exec_module  # (this spec's own loader object)
        return spec


def _when_imported(name: str, callback: Callable[[], None]) -> _AfterImport | None:
    """Call ``callback`` now if the module ``name`` is imported, else once it is; returns the
    hook waiting for it (None if called now)."""
    if name in sys.modules:
        callback()
        return None
    hook = _AfterImport(name, callback)
    sys.meta_path.insert(0, hook)
    return hook


class Warmed(NamedTuple):
    """What :func:`warm_kernels` did: the compile spans (None when the engine compiles
    nothing) and what the engine built ahead of time (``Stepper.build_ahead_of_time``)."""

    spans: _CompileSpans | None
    ahead: str | None


def warm_kernels(
    engine: Engine,
    config: StrictModel,
    seed: int,
    progress: ProgressCallback | None,
    *,
    contact_stress: bool = False,
) -> Warmed:
    """Start ``config`` in ``engine`` and take one step, so that every kernel its runs need is
    compiled into the cache (or loaded from it) before a first run, then let the engine build
    what it can ahead of time: ``granflow compile``. ``contact_stress``: the runs measure the
    contact stress (``[profile] contact_stress``), so the step measures it too (an engine
    compiles other kernels for that)."""
    if engine.whole_run(config) or engine.compiles(config) is None:
        return Warmed(None, None)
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
            ahead = stepper.build_ahead_of_time()
        finally:
            stepper.close()
    return Warmed(spans, ahead)


def _listener_class():
    """numba's listeners must subclass its ``Listener``: the class (which hands each event to
    its :class:`_CompileSpans`) is made on first use, so that importing this module does not
    import numba."""
    global _Listener
    if _Listener is None:
        from numba.core.event import Listener

        def __init__(self, spans: _CompileSpans) -> None:
            self.spans = spans

        def notify(self, event) -> None:
            self.spans.notify(event)

        methods = {"__init__": __init__, "notify": notify, "on_start": notify, "on_end": notify}
        _Listener = type("CompileListener", (Listener,), methods)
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
