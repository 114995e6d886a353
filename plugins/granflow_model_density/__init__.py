"""Model ``density``: the isothermal atmosphere ρ = ρ₀ exp(−y/h) fitted to n(y).

The fit itself is core (``granflow.density``): every flow model needs it first, and
``compare-models`` fits it once for all of them. This plugin makes it a model of its own for
``granflow fit --model density``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from granflow.plugin import Model, lazy_exports, lazy_import

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow.density import fit_density
    from granflow_model_density.model import DensityConfig


class DensityModel(Model):
    """Isothermal atmosphere n(y) = n0 exp(-y/h): gives h and T = m g cos(theta) h.

    Declared here, light; the config and the fit are :mod:`granflow_model_density.model`'s,
    imported on first use (granflow.plugin, ``implementation``)."""

    name: ClassVar[str] = "density"
    Config: ClassVar[type[StrictModel]] = lazy_import("granflow_model_density.model:DensityConfig")
    parameters: ClassVar[tuple[str, ...]] = ("h", "T", "n0")
    description: ClassVar[str] = (
        "isothermal atmosphere n = n0 exp(-y/h); h and T = m g cos(theta) h"
    )
    implementation: ClassVar[str] = "granflow_model_density.model:DensityModelImpl"


__getattr__ = lazy_exports(
    {"DensityConfig": "granflow_model_density.model", "fit_density": "granflow.density"}
)

__all__ = ["DensityConfig", "DensityModel", "fit_density"]
