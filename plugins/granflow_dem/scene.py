"""The initial particles of a scene: the core's :mod:`granflow.placement`, which every engine of
the scene model shares, under the names the DEM code and its tests use."""

from granflow.placement import (
    PARTICLE_COLUMNS,
    REQUIRED_COLUMNS,
    Particles,
    RegularBase,
    check_overlaps,
    disordered_base,
    file_particles,
    floor_top,
    random_particles,
    regular_base,
)

__all__ = [
    "PARTICLE_COLUMNS",
    "REQUIRED_COLUMNS",
    "Particles",
    "RegularBase",
    "check_overlaps",
    "disordered_base",
    "file_particles",
    "floor_top",
    "random_particles",
    "regular_base",
]
