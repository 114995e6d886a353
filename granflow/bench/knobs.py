"""The core's set of `granflow bench` knobs, ``granflow``: the averaging window and the layer
width (:mod:`granflow.bench.knobs_averaging`) and profile extraction's time per frame
(:mod:`granflow.bench.knobs_profile`). It is registered in pyproject.toml under the group
``granflow.bench_knobs``, as a plugin's set is; the DEM engine's knobs (n_c, skin) and the
micropolar model's (series order, solver tolerance) are their plugins' ``bench_knobs`` modules.
"""

from __future__ import annotations

from typing import ClassVar

from granflow.bench.framework import Knob
from granflow.plugin import BenchKnobs


class CoreKnobs(BenchKnobs):
    """The core's knobs: the averaging window, the layer width, profile extraction."""

    name: ClassVar[str] = "granflow"
    description: ClassVar[str] = "core: averaging window, layer width, profile extraction"

    def knobs(self) -> tuple[Knob, ...]:
        from granflow.bench.knobs_averaging import LAYER_WIDTH, WINDOW
        from granflow.bench.knobs_profile import PROFILE_FRAME

        return (WINDOW, LAYER_WIDTH, PROFILE_FRAME)
