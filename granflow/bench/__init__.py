"""`granflow bench`: what accuracy costs in time, measured for every numerical knob.

A *knob* is one numerical setting (steps per collision, series order, solver tolerance, averaging
window, layer width, ...). For each knob the suite measures, at several settings, an error
against a reference and the wall time it costs, on this machine, now. Knobs come in sets, one
per package, through the registry (plugin kind ``bench_knobs``,
:class:`granflow.plugin.BenchKnobs`): the core's set ``granflow`` is
:mod:`granflow.bench.knobs`, the DEM engine's and the micropolar model's live in their plugins.
:func:`load_knobs` finds them, :func:`run` measures them, :mod:`granflow.bench.report` prints,
records and plots the curves.
"""

from granflow.bench.framework import (
    Knob,
    KnobResult,
    Measurement,
    clear_cache,
    load_knobs,
    monotonicity_violations,
    run,
)

__all__ = [
    "Knob",
    "KnobResult",
    "Measurement",
    "clear_cache",
    "load_knobs",
    "monotonicity_violations",
    "run",
]
