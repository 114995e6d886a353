"""`granflow bench`: what accuracy costs in time, measured for every numerical knob.

A *knob* is one numerical setting (steps per collision, series order, solver tolerance, averaging
window, layer width, ...). For each knob the suite measures, at several settings, an error
against a reference and the wall time it costs, on this machine, now. Knobs register themselves
in :data:`KNOBS` (:mod:`granflow.bench.framework`; the core's are listed in
:mod:`granflow.bench.knobs`, a plugin's come through an entry point); :func:`run` measures
them, :mod:`granflow.bench.report` prints, records and plots the curves.
"""

from granflow.bench.framework import (
    KNOBS,
    Knob,
    KnobResult,
    Measurement,
    load_knobs,
    monotonicity_violations,
    register,
    run,
)

__all__ = [
    "KNOBS",
    "Knob",
    "KnobResult",
    "Measurement",
    "load_knobs",
    "monotonicity_violations",
    "register",
    "run",
]
