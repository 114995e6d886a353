"""The ``micropolar`` model's set of `granflow bench` knobs (entry point
``granflow_model_micropolar.bench_knobs:MicropolarKnobs``): the series order K and the stable
solver's tolerance rtol.

The knobs and their measurements are :mod:`granflow_model_micropolar.bench_measures`'s,
imported when the set's :meth:`MicropolarKnobs.knobs` are asked for: ``granflow plugins``
loads this module for the set's name and description alone, without numpy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from granflow.plugin import BenchKnobs

if TYPE_CHECKING:
    from granflow.bench.framework import Knob


class MicropolarKnobs(BenchKnobs):
    """The ``micropolar`` model's knobs: the series order and the stable solver's rtol."""

    name: ClassVar[str] = "micropolar"
    description: ClassVar[str] = "micropolar model: series order K, stable solver rtol"

    def knobs(self) -> tuple[Knob, ...]:
        from granflow_model_micropolar import bench_measures as m

        return (m.series_order_knob(), m.STABLE_RTOL)
