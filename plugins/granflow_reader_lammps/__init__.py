"""granflow reader plugin ``lammps-dump``: LAMMPS and LIGGGHTS text dumps.

The entry point's class is declared here, light; its methods and config are
:mod:`granflow_reader_lammps.reader`'s, imported on first use (granflow.plugin,
``implementation``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from granflow.plugin import Reader, lazy_exports, lazy_import

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow_reader_lammps.reader import LammpsDumpConfig


class LammpsDumpReader(Reader):
    """LAMMPS and LIGGGHTS text dumps (dump custom/atom), plain or gzip."""

    name: ClassVar[str] = "lammps-dump"
    Config: ClassVar[type[StrictModel]] = lazy_import(
        "granflow_reader_lammps.reader:LammpsDumpConfig"
    )
    #: kinetic stress from any dump with velocities (its couple part with omegaz);
    #: contact stress where reader.pairs gives a 'dump local' of every contact
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"spin", "variable_atom_count", "gzip", "kinetic_stress", "contact_stress"}
    )
    description: ClassVar[str] = (
        "LAMMPS / LIGGGHTS text dumps (dump custom), plain or gzip, streamed"
    )
    implementation: ClassVar[str] = "granflow_reader_lammps.reader:LammpsDumpReaderImpl"


__getattr__ = lazy_exports({"LammpsDumpConfig": "granflow_reader_lammps.reader"})

__all__ = ["LammpsDumpConfig", "LammpsDumpReader"]
