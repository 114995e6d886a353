"""Model ``density``: the isothermal atmosphere ρ = ρ₀ exp(−y/h) fitted to n(y).

With p = nT and a uniform temperature T̄, the slope-normal momentum balance −ρ g cosθ − p' = 0
gives h = T̄/(m g cosθ) (Mitarai, Hayakawa & Nakanishi 2002, Eq. 15). The fit is weighted least
squares on the valid layers of ``n``; it reports h, T̄ = m g cosθ h and n₀ = n(0).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from granflow.data import FitResult, ProfileSet
from granflow.plugin import Model, PluginConfig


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


def _start(y: np.ndarray, n: np.ndarray, sigma: np.ndarray) -> tuple[float, float]:
    """Weighted straight line through log n (weights (n/σ)², the log's inverse variance)."""
    from granflow.fitting import FitError

    pos = n > 0
    if pos.sum() < 2:
        raise FitError(
            "density: fewer than two layers with n > 0; an exponential profile cannot be fitted"
        )
    w = (n[pos] / sigma[pos]) ** 2
    slope, intercept = np.polyfit(y[pos], np.log(n[pos]), 1, w=np.sqrt(w))
    if not slope < 0:
        raise FitError(
            f"density: n(y) does not decrease with height (log-slope {slope:+.3g} per sigma); "
            "rho = rho0 exp(-y/h) needs a decreasing profile"
        )
    return float(math.exp(intercept)), float(-1.0 / slope)


def fit_density(profiles: ProfileSet, config: DensityConfig) -> FitResult:
    """Fit n(y) = n₀ exp(−y/h); h and T̄ = m g cosθ h with standard errors."""
    from granflow.fitting import Parameter, field_data, fit

    data = field_data(profiles, "n", weights=config.weights, y_max=config.y_max)
    y, n, sigma = data.y, data.mean, data.sigma
    if config.y_min is not None:
        keep = y >= config.y_min
        y, n, sigma = y[keep], n[keep], sigma[keep]
    n0_start, h_start = _start(y, n, sigma)

    def residuals(x: np.ndarray) -> np.ndarray:
        return (x[0] * np.exp(-y / x[1]) - n) / sigma

    params = [
        Parameter("n0", n0_start, positive=True, lower=n0_start * 1e-6, upper=n0_start * 1e6),
        Parameter("h", h_start, positive=True, lower=h_start * 1e-4, upper=h_start * 1e4),
    ]
    res = fit(residuals, params, y.size, errors_known=config.weights == "stderr")
    scene = profiles.scene
    n0, h = res.value("n0"), res.value("h")
    mgc = scene.mass * scene.g * scene.cos_theta
    warnings = res.identifiability_warnings()
    if config.weights == "stderr" and res.chi2_dof > 3.0:
        warnings.append(
            f"density: chi2/dof = {res.chi2_dof:.3g}: n(y) departs from a single exponential "
            "beyond its errors (typical near the base or the dilute top); h is the best "
            "single-exponential compromise"
        )
    d = scene.diameter
    return FitResult(
        model="density",
        parameters={
            "h": (h, res.error("h")),
            "T": (mgc * h, mgc * res.error("h")),
            "n0": (n0, res.error("n0")),
            "rho0": (scene.mass * n0, scene.mass * res.error("n0")),
            "n0_sigma2": (n0 * d**2, res.error("n0") * d**2),
        },
        covariance=res.covariance,
        free=res.names,
        chi2=res.chi2,
        dof=res.dof,
        curves={"n": n0 * np.exp(-np.asarray(profiles.y, float) / h)},
        warnings=warnings,
        info={
            "n_layers": int(y.size),
            "masked_layers": data.n_masked,
            "weights": config.weights,
            "y_range": [float(y.min()), float(y.max())],
            "correlation": res.correlation.tolist(),
            "formula": "n(y) = n0 exp(-y/h), T = m g cos(theta) h",
        },
    )


class DensityModel(Model):
    """Isothermal atmosphere n(y) = n0 exp(-y/h): gives h and T = m g cos(theta) h."""

    name: ClassVar[str] = "density"
    Config: ClassVar[type[PluginConfig]] = DensityConfig
    parameters: ClassVar[tuple[str, ...]] = ("h", "T", "n0")
    description: ClassVar[str] = (
        "isothermal atmosphere n = n0 exp(-y/h); h and T = m g cos(theta) h"
    )

    def fit(self, profiles: ProfileSet, config: PluginConfig) -> FitResult:
        return fit_density(profiles, config)  # type: ignore[arg-type]

    def evaluate(
        self, result: FitResult, y, profiles: ProfileSet, config: PluginConfig
    ) -> dict[str, Any]:
        y = np.asarray(y, float)
        n0, h = result.parameters["n0"][0], result.parameters["h"][0]
        n = n0 * np.exp(-y / h)
        return {"y": y, "Y": y / h, "n": n, "rho": profiles.scene.mass * n}


__all__ = ["DensityConfig", "DensityModel", "fit_density"]
