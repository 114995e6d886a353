"""The ``density`` model's config and fit (:class:`granflow_model_density.DensityModel`'s
``implementation``)."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field

from granflow.data import FitResult, ProfileSet
from granflow.density import DensitySettings, fit_density
from granflow.plugin import PluginConfig
from granflow_model_density import DensityModel


class DensityConfig(PluginConfig):
    weights: Literal["stderr", "none"] = Field(
        "stderr", description="'stderr': weight layers by their standard errors; 'none': unweighted"
    )
    y_min: float | None = Field(
        0.0,
        description="fit only layers with y >= y_min (sigma); default 0: layers whose centre "
        "lies below the profile origin hold particles sitting between the base disks, where "
        "the isothermal atmosphere does not apply",
    )
    y_max: float | None = Field(None, gt=0, description="fit only layers with y <= y_max (sigma)")
    measurement: Literal["layer-average", "centre"] = Field(
        "layer-average",
        description="'layer-average': the model's layer means as the profiler measured them; "
        "'centre': the model at the layer centres",
    )
    covariance: Literal["full", "diagonal"] = Field(
        "full", description="'full': the profile's between-layer covariance; 'diagonal'"
    )

    def density_settings(self) -> DensitySettings:
        return DensitySettings(
            weights=self.weights,
            y_min=self.y_min,
            y_max=self.y_max,
            measurement=self.measurement,
            covariance=self.covariance,
        )


class DensityModelImpl(DensityModel):
    """The methods of :class:`granflow_model_density.DensityModel` (its ``implementation``)."""

    def fit(self, profiles: ProfileSet, config: PluginConfig) -> FitResult:
        return fit_density(profiles, config.density_settings())  # type: ignore[attr-defined]

    def evaluate(
        self, result: FitResult, y, profiles: ProfileSet, config: PluginConfig
    ) -> dict[str, Any]:
        y = np.asarray(y, float)
        n0, h = result.parameters["n0"][0], result.parameters["h"][0]
        n = n0 * np.exp(-y / h)
        return {"y": y, "Y": y / h, "n": n, "rho": profiles.scene.mass * n}


__all__ = ["DensityConfig", "DensityModelImpl", "fit_density"]
