"""Engine plugin ``lammps``: a granflow scene run in LAMMPS (docs/lammps-engine.md).

Importing this package never imports LAMMPS: the module is loaded when a run starts, so the
plugin is listed (and refuses to run with an install hint) where the optional extra is absent.
Nor does it import numpy or pydantic: the entry point's class :class:`LammpsEngine` is declared
here and its methods are :class:`granflow_engine_lammps.engine.LammpsEngineImpl`'s, imported
when the engine is first instantiated (granflow.plugin, ``implementation``), so that listing
the installed plugins stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from granflow.plugin import Engine, lazy_exports, lazy_import

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow_engine_lammps.config import LammpsConfig
    from granflow_engine_lammps.engine import simulate
    from granflow_engine_lammps.library import (
        LammpsUnavailableError,
        lammps_available,
        load_lammps,
    )
    from granflow_engine_lammps.script import LammpsScene

#: effects this engine can simulate; any other is refused by name (LammpsConfig)
SUPPORTED_EFFECTS = frozenset(
    {"gravity", "normal_contact", "tangential_friction", "rotation", "bumpy_base", "periodic_x"}
)


class LammpsEngine(Engine):
    """LAMMPS (gran/hooke/history or granular pair style) running a granflow scene."""

    name: ClassVar[str] = "lammps"
    Config: ClassVar[type[StrictModel]] = lazy_import("granflow_engine_lammps.config:LammpsConfig")
    capabilities: ClassVar[frozenset[str]] = SUPPORTED_EFFECTS | {
        "spin",
        "on_the_fly_profiles",
        "mpi",
        "whole_run",
        "contact_stress",
    }
    description: ClassVar[str] = (
        "LAMMPS through its Python module or mpiexec (optional extra: granflow[lammps])"
    )
    writes_files: ClassVar[bool] = True
    implementation: ClassVar[str] = "granflow_engine_lammps.engine:LammpsEngineImpl"


__getattr__ = lazy_exports(
    {
        "LammpsConfig": "granflow_engine_lammps.config",
        "simulate": "granflow_engine_lammps.engine",
        "LammpsUnavailableError": "granflow_engine_lammps.library",
        "lammps_available": "granflow_engine_lammps.library",
        "load_lammps": "granflow_engine_lammps.library",
        "LammpsScene": "granflow_engine_lammps.script",
    }
)

__all__ = [
    "SUPPORTED_EFFECTS",
    "LammpsConfig",
    "LammpsEngine",
    "LammpsScene",
    "LammpsUnavailableError",
    "lammps_available",
    "load_lammps",
    "simulate",
]
