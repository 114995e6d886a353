"""Engine plugin ``lammps``: a granflow scene run in LAMMPS (docs/lammps-engine.md).

Importing this package never imports LAMMPS: the module is loaded when a run starts, so the
plugin is listed (and refuses to run with an install hint) where the optional extra is absent.
"""

from granflow_engine_lammps.config import LammpsConfig
from granflow_engine_lammps.engine import LammpsEngine, simulate
from granflow_engine_lammps.library import LammpsUnavailableError, lammps_available, load_lammps
from granflow_engine_lammps.script import LammpsScene

__all__ = [
    "LammpsConfig",
    "LammpsEngine",
    "LammpsScene",
    "LammpsUnavailableError",
    "lammps_available",
    "load_lammps",
    "simulate",
]
