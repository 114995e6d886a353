"""The core's knobs of `granflow bench`. Each registers itself with
:func:`granflow.bench.framework.register` (a plugin's knobs come through an entry point:
:func:`granflow.bench.framework.load_knobs`).

Measurement functions import their subsystem lazily, so `granflow bench --list` stays fast.
One module per subsystem: DEM (n_c, skin), averaging (window, layer width), micropolar (series
order, stable solver tolerance), profile extraction (time per frame against N).
"""

from __future__ import annotations

import granflow.bench.knobs_averaging  # noqa: F401
import granflow.bench.knobs_dem  # noqa: F401
import granflow.bench.knobs_micropolar  # noqa: F401
import granflow.bench.knobs_profile  # noqa: F401
