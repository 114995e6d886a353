"""The knobs `granflow bench` measures. Each registers itself with :func:`granflow.bench.register`.

Measurement functions import their subsystem lazily, so `granflow bench --list` stays fast.
One module per subsystem: DEM (n_c, skin), averaging (window, layer width), micropolar (series
order, stable solver tolerance), profile extraction (time per frame against N).
"""

from __future__ import annotations

from granflow.bench import (
    knobs_averaging,  # noqa: F401
    knobs_dem,  # noqa: F401
    knobs_micropolar,  # noqa: F401
    knobs_profile,  # noqa: F401
)
