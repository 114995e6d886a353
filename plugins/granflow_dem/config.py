"""The ``[engine]`` section of a scene file (``kind = "dem"``), validated by pydantic.

The scene itself (domain, gravity, particles, contact law, base, wall, lid, effects) is the
core's engine-neutral :class:`granflow.scene.Scene`; the built-in DEM adds one numerical knob of
its own, ``numerics.threads``.
"""

from __future__ import annotations

from pydantic import Field

from granflow.scene import (
    DEFAULT_EFFECTS,
    BaseConfig,
    ContactConfig,
    DomainConfig,
    Effect,
    GravityConfig,
    LidConfig,
    NumericsConfig,
    ParticlesConfig,
    RegionConfig,
    Scene,
    WallConfig,
)

__all__ = [
    "DEFAULT_EFFECTS",
    "BaseConfig",
    "ContactConfig",
    "DEMNumericsConfig",
    "DomainConfig",
    "Effect",
    "GravityConfig",
    "LidConfig",
    "ParticlesConfig",
    "RegionConfig",
    "SceneConfig",
    "WallConfig",
]


class DEMNumericsConfig(NumericsConfig):
    threads: int = Field(
        1,
        ge=1,
        le=1024,
        description="threads for a scene of at least 8193 flowing disks (two halves of the "
        "particles, each on one thread; the numbers do not depend on the count); smaller "
        "scenes always run on one, where a parallel region costs more than it saves",
    )


class SceneConfig(Scene):
    """The scene and numerics of the built-in DEM engine."""

    numerics: DEMNumericsConfig = Field(default_factory=DEMNumericsConfig)
