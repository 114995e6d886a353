"""granflow reader plugin ``mercurydpm``: MercuryDPM ``.data`` files.

The entry point's class is declared here, light; its methods and config are
:mod:`granflow_reader_mercury.reader`'s, imported on first use (granflow.plugin,
``implementation``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from granflow.plugin import Reader, lazy_exports, lazy_import

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow_reader_mercury.reader import MercuryDataConfig


class MercuryDataReader(Reader):
    """MercuryDPM .data files (2D and 3D), plain or gzip."""

    name: ClassVar[str] = "mercurydpm"
    Config: ClassVar[type[StrictModel]] = lazy_import(
        "granflow_reader_mercury.reader:MercuryDataConfig"
    )
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"spin", "variable_atom_count", "gzip", "kinetic_stress"}
    )
    description: ClassVar[str] = "MercuryDPM .data files (2D or 3D), plain or gzip, streamed"
    implementation: ClassVar[str] = "granflow_reader_mercury.reader:MercuryDataReaderImpl"


__getattr__ = lazy_exports({"MercuryDataConfig": "granflow_reader_mercury.reader"})

__all__ = ["MercuryDataConfig", "MercuryDataReader"]
