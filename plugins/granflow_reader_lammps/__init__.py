"""granflow reader plugin ``lammps-dump``: LAMMPS and LIGGGHTS text dumps."""

from granflow_reader_lammps.reader import LammpsDumpConfig, LammpsDumpReader

__all__ = ["LammpsDumpConfig", "LammpsDumpReader"]
