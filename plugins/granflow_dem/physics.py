"""The contact law's numbers (stiffness, damping, dt): the core's :mod:`granflow.contact`, which
every engine of the scene model shares, under the names the DEM code and its tests use."""

from granflow.contact import (
    DEFAULT_KN,
    MIN_STEPS_PER_CONTACT,
    WARN_STEPS_PER_CONTACT,
    ContactNumbers,
    ResolutionWarning,
    contact_numbers,
    contact_time,
    gamma_for,
    restitution,
)
from granflow.scene import disk_mass

__all__ = [
    "DEFAULT_KN",
    "MIN_STEPS_PER_CONTACT",
    "WARN_STEPS_PER_CONTACT",
    "ContactNumbers",
    "ResolutionWarning",
    "contact_numbers",
    "contact_time",
    "disk_mass",
    "gamma_for",
    "restitution",
]
