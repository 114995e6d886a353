"""The ``dem`` engine's set of `granflow bench` knobs (entry point
``granflow_dem.bench_knobs:DEMKnobs``): steps per collision n_c, the Verlet skin, the contact
stress interval.

The knobs and their measurements are :mod:`granflow_dem.bench_measures`'s, imported when the
set's :meth:`DEMKnobs.knobs` are asked for: ``granflow plugins`` loads this module for the
set's name and description alone, without numpy or the engine's modules.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from granflow.plugin import BenchKnobs

if TYPE_CHECKING:
    from granflow.bench.framework import Knob


class DEMKnobs(BenchKnobs):
    """The ``dem`` engine's knobs: steps per collision (collisions, profiles), the skin and
    the contact stress interval."""

    name: ClassVar[str] = "dem"
    description: ClassVar[str] = (
        "DEM engine: steps per collision n_c, Verlet skin, contact stress interval"
    )

    def knobs(self) -> tuple[Knob, ...]:
        from granflow_dem import bench_measures as m

        return (m.NC_RESTITUTION, m.NC_PROFILES, m.SKIN, m.STRESS_INTERVAL)
