"""granflow reader plugins ``granflow`` (granflow run files) and ``h5md`` (H5MD from others).

The entry points' classes are declared here, light; their methods and configs are
:mod:`granflow_reader_h5md.reader`'s (h5py, numpy, pydantic), imported on first use
(granflow.plugin, ``implementation``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from granflow.plugin import Reader, lazy_exports, lazy_import

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow_reader_h5md.reader import GranflowRunConfig, H5MDConfig


class GranflowRunReader(Reader):
    """granflow's own run files (H5MD layout of docs/architecture.md) and their /profiles."""

    name: ClassVar[str] = "granflow"
    Config: ClassVar[type[StrictModel]] = lazy_import(
        "granflow_reader_h5md.reader:GranflowRunConfig"
    )
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"spin", "scene", "stored_profiles", "kinetic_stress"}
    )
    description: ClassVar[str] = "granflow run files (H5MD) and their on-the-fly profiles"
    implementation: ClassVar[str] = "granflow_reader_h5md.reader:GranflowRunReaderImpl"


class H5MDReader(Reader):
    """H5MD files from other programs (LAMMPS dump h5md, pyh5md, MDAnalysis)."""

    name: ClassVar[str] = "h5md"
    Config: ClassVar[type[StrictModel]] = lazy_import("granflow_reader_h5md.reader:H5MDConfig")
    capabilities: ClassVar[frozenset[str]] = frozenset({"spin", "kinetic_stress"})
    description: ClassVar[str] = (
        "H5MD trajectories written by other programs (LAMMPS dump h5md, pyh5md)"
    )
    implementation: ClassVar[str] = "granflow_reader_h5md.reader:H5MDReaderImpl"


__getattr__ = lazy_exports(
    {
        "GranflowRunConfig": "granflow_reader_h5md.reader",
        "H5MDConfig": "granflow_reader_h5md.reader",
    }
)

__all__ = ["GranflowRunConfig", "GranflowRunReader", "H5MDConfig", "H5MDReader"]
