"""The per-run numbers a sweep tabulates and plots: h, T̄, mean velocity, α, β, μ/ρ₀."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granflow.data import ProfileSet


@dataclass(frozen=True)
class Quantity:
    name: str  # dataset name in /sweep/summary and column in summary.csv
    label: str  # axis label of the figures
    units: str
    long_name: str


QUANTITIES: tuple[Quantity, ...] = (
    Quantity("h", "h", "sigma", "density decay height h (density fit)"),
    Quantity("T", "T̄", "m*sigma^2/tau^2", "mean temperature m g cos(theta) h (density fit)"),
    Quantity(
        "u_mean", "ū", "sigma/tau", "density-weighted mean down-slope velocity sum(n u)/sum(n)"
    ),
    Quantity("alpha", "α", "1", "micropolar alpha = mu_r/mu e^{2y/h} at the base"),
    Quantity("beta", "β", "1", "micropolar beta = mu_B/(mu sigma^2)"),
    Quantity(
        "mu_over_rho0_navier-stokes", "μ/ρ₀ (NS)", "sigma^2/tau", "navier-stokes viscosity mu/rho0"
    ),
    Quantity(
        "mu_over_rho0_micropolar",
        "μ/ρ₀ (micropolar)",
        "sigma^2/tau",
        "micropolar viscosity mu/rho0",
    ),
)

NAN = (math.nan, math.nan)


def _param(profiles: ProfileSet, model: str, name: str) -> tuple[float, float]:
    fit = profiles.fits.get(model)
    if fit is None or name not in fit.parameters:
        return NAN
    v, e = fit.parameters[name]
    return float(v), float(e)


def mean_velocity(profiles: ProfileSet) -> tuple[float, float]:
    """Σ n u / Σ n over the layers with both n and u, and its standard error from the u errors
    (layers treated as independent; the n errors are second order for this mean)."""
    if "n" not in profiles.fields or "u" not in profiles.fields:
        return NAN
    ok = profiles.valid("n") & profiles.valid("u")
    n = profiles.fields["n"].mean[ok]
    u = profiles.fields["u"].mean[ok]
    du = profiles.fields["u"].stderr[ok]
    total = float(np.sum(n))
    if not ok.any() or total <= 0:
        return NAN
    err = float(np.sqrt(np.sum((n * du) ** 2)) / total) if np.all(np.isfinite(du)) else math.nan
    return float(np.sum(n * u) / total), err


def quantities(profiles: ProfileSet) -> dict[str, tuple[float, float]]:
    """``{name: (value, stderr)}``; NaN where the fit that gives it is missing or failed."""
    h, T = _param(profiles, "density", "h"), _param(profiles, "density", "T")
    for model in ("navier-stokes", "micropolar"):  # they fit the density first too
        if math.isnan(h[0]):
            h, T = _param(profiles, model, "h"), _param(profiles, model, "T")
    return {
        "h": h,
        "T": T,
        "u_mean": mean_velocity(profiles),
        "alpha": _param(profiles, "micropolar", "alpha"),
        "beta": _param(profiles, "micropolar", "beta"),
        "mu_over_rho0_navier-stokes": _param(profiles, "navier-stokes", "mu_over_rho0"),
        "mu_over_rho0_micropolar": _param(profiles, "micropolar", "mu_over_rho0"),
    }


#: which stored fit parameter each fitted quantity is (u_mean is computed from the profiles)
SOURCES: dict[str, tuple[tuple[str, str], ...]] = {
    "h": (("density", "h"), ("navier-stokes", "h"), ("micropolar", "h")),
    "T": (("density", "T"), ("navier-stokes", "T"), ("micropolar", "T")),
    "alpha": (("micropolar", "alpha"),),
    "beta": (("micropolar", "beta"),),
    "mu_over_rho0_navier-stokes": (("navier-stokes", "mu_over_rho0"),),
    "mu_over_rho0_micropolar": (("micropolar", "mu_over_rho0"),),
}


def statuses(profiles: ProfileSet) -> dict[str, str]:
    """Each quantity's status, as its fit reports it (docs/models.md: determined, at a bound,
    undetermined, fixed); '' where the quantity is missing."""
    out: dict[str, str] = {}
    values = quantities(profiles)
    for q in QUANTITIES:
        status = ""
        for model, name in SOURCES.get(q.name, ()):
            fit = profiles.fits.get(model)
            if fit is not None and name in fit.parameters:
                status = fit.status(name)
                break
        if q.name not in SOURCES and math.isfinite(values[q.name][0]):
            status = "determined" if math.isfinite(values[q.name][1]) else "undetermined"
        out[q.name] = status
    return out
