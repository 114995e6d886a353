"""granflow's built-in DEM engine ``dem``: 2D frictional inelastic disks on a bumpy slope.

Python entry points (docs/dem.md):

- ``granflow_dem.Simulation(config: SceneConfig, seed)``: build a scene, ``advance(n_steps)``,
  ``frame()``, ``observables()``; kernels compile (or load from the cache) on construction.
- ``granflow_dem.simulate(config: DEMEngine.Config, output, run=RunSettings(...))``: a whole
  run written to an H5MD file, as ``granflow simulate`` does (the core's run driver with this
  engine's stepper).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from granflow.plugin import lazy_exports
from granflow_dem.engine import DEMEngine, simulate

if TYPE_CHECKING:  # heavy: numba kernels (and numpy, the run settings) are imported on first use
    from granflow.run import RunSettings
    from granflow_dem.simulation import Simulation

__getattr__ = lazy_exports({"Simulation": "granflow_dem.simulation", "RunSettings": "granflow.run"})


__all__ = ["DEMEngine", "RunSettings", "Simulation", "simulate"]
