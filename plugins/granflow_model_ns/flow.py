"""What the flow models (Navier–Stokes, micropolar) share: config, data, scales, results.

Scaled variables (Mitarai, Hayakawa & Nakanishi 2002): Y = y/h, ε = σ/h,
ũ = u/u_s and ω̃ = ω/ω_s with u_s = g h² sinθ/(μ/ρ₀) and ω_s = u_s/h = g h sinθ/(μ/ρ₀).
h comes from the density fit (done first, as in the paper); it is held fixed in the flow fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import Field

from granflow.data import FitResult, ProfileSet
from granflow.plugin import PluginConfig


class FlowConfig(PluginConfig):
    fields: list[Literal["u", "omega"]] = Field(
        default_factory=lambda: ["u", "omega"],
        description="profile fields fitted jointly (both models see the same data)",
    )
    weights: Literal["stderr", "none"] = Field(
        "stderr", description="'stderr': weight layers by their standard errors; 'none': unweighted"
    )
    y_max: float | None = Field(None, gt=0, description="fit only layers with y <= y_max (sigma)")
    density_y_max: float | None = Field(
        None, gt=0, description="y_max for the density fit that gives h (default: all layers)"
    )


@dataclass(frozen=True)
class Scales:
    h: float
    u_s: float  # velocity scale g h^2 sin(theta) / (mu/rho0)
    omega_s: float  # spin scale g h sin(theta) / (mu/rho0)

    @classmethod
    def of(cls, profiles: ProfileSet, h: float, mu_over_rho0: float) -> Scales:
        sc = profiles.scene
        omega_s = sc.g * h * sc.sin_theta / mu_over_rho0
        return cls(h, omega_s * h, omega_s)


@dataclass(frozen=True)
class FlowData:
    """The layers a flow fit uses, per field, and the density fit that fixed h."""

    fields: dict  # name -> granflow.fitting.FieldData
    density: FitResult
    errors_known: bool = True  # False for weights = 'none'

    @property
    def h(self) -> float:
        return float(self.density.parameters["h"][0])

    @property
    def n_data(self) -> int:
        return sum(int(d.y.size) for d in self.fields.values())

    def residuals(self, model: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([(model[name] - d.mean) / d.sigma for name, d in self.fields.items()])

    def residual_groups(self, r: np.ndarray) -> list[np.ndarray]:
        out, i = [], 0
        for d in self.fields.values():
            out.append(r[i : i + d.y.size])
            i += d.y.size
        return out


def collect(profiles: ProfileSet, config: FlowConfig, *, need: tuple[str, ...] = ()) -> FlowData:
    """Density fit first (h), then the flow fields' valid layers."""
    from granflow_model_density import DensityConfig, fit_density

    from granflow.fitting import FitError, field_data

    if not config.fields:
        raise FitError("fields is empty: fit at least one of 'u', 'omega'")
    for name in need:
        if name not in config.fields:
            raise FitError(f"this model needs the field {name!r} in fields = {config.fields}")
    if not 0 < profiles.scene.sin_theta < 1:
        raise FitError(
            f"scene sin_theta = {profiles.scene.sin_theta!r}: the flow models need a slope "
            "0 < sin(theta) < 1 (set it in the profile file's scene metadata)"
        )
    density = fit_density(
        profiles, DensityConfig(weights=config.weights, y_max=config.density_y_max)
    )
    fields = {
        # the flow models are defined above the base: layers centred below y = 0 hold
        # particles sitting between the base disks and are left out
        name: field_data(profiles, name, weights=config.weights, y_min=0.0, y_max=config.y_max)
        for name in dict.fromkeys(config.fields)
    }
    for name, d in fields.items():
        if d.y.size == 0:
            raise FitError(f"field {name!r} has no valid layers at y >= 0 to fit")
    return FlowData(fields, density, errors_known=config.weights == "stderr")


def shear_start(profiles: ProfileSet, data: FlowData) -> tuple[float, float]:
    """Start values (mu/rho0, u0) from the Navier–Stokes shape u = u0 + u_s (1 − e^{−y/h}),
    which is linear in (u0, u_s); from ω = −(u_s/2h) e^{−y/h} when u is not fitted.
    A profile without significant shear gets a clear error: it cannot fix μ/ρ₀."""
    from granflow.fitting import FitError

    h = data.h
    sc = profiles.scene
    if "u" in data.fields:
        d = data.fields["u"]
        A = np.column_stack([np.ones_like(d.y), 1.0 - np.exp(-d.y / h)]) / d.sigma[:, None]
        what = "u(y)"
    else:
        d = data.fields["omega"]
        A = (-0.5 / h * np.exp(-d.y / h) / d.sigma)[:, None]
        what = "omega(y)"
    rhs = d.mean / d.sigma
    coef, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    cov = np.linalg.pinv(A.T @ A)
    n, k = A.shape
    if not data.errors_known and n > k:  # unweighted: the scatter sets the error
        resid = A @ coef - rhs
        cov = cov * float(resid @ resid) / (n - k)
    err = math.sqrt(max(cov[-1, -1], 0.0))
    u0, u_s = (coef[0], coef[1]) if k == 2 else (math.nan, coef[0])
    if not u_s > 0:
        raise FitError(
            f"{what} shows no down-slope shear (Navier–Stokes amplitude u_s = {u_s:.3g} <= 0): "
            "mu/rho0 cannot be fitted to a profile that does not increase with height"
        )
    if len(d.y) > 2 and u_s < 2.0 * err:
        raise FitError(
            f"{what} shows no significant shear (amplitude u_s = {u_s:.3g} ± {err:.3g}): "
            "mu/rho0 is not determined by these data"
        )
    return sc.g * h**2 * sc.sin_theta / u_s, float(u0)


def first_omega(data: FlowData) -> float:
    """Start value for ω(0): the layer nearest the base."""
    d = data.fields["omega"]
    return float(d.mean[np.argmin(d.y)])


def density_parameters(density: FitResult) -> dict[str, tuple[float, float]]:
    return {k: density.parameters[k] for k in ("h", "T", "n0")}
