"""The density fit every flow model starts from: the isothermal atmosphere n = n₀ e^{−y/h}.

With p = nT and a uniform temperature T̄, the slope-normal momentum balance −ρ g cosθ − p' = 0
gives h = T̄/(m g cosθ) (Mitarai, Hayakawa & Nakanishi 2002, Eq. 15). The fit is weighted least
squares on the valid layers of ``n``, with the model measured as the profiler measured the data
(:mod:`granflow.measurement`: the layer average of the exponential, (2h/w) sinh(w/2h) times its
centre value for bins) and the layers' covariance where the profile has one. It reports h,
T̄ = m g cosθ h, n₀ = n(0), ρ₀ = m n₀ and n₀σ².

This is core, not a plugin's private step: ``granflow fit``, ``compare-models`` and ``reproduce``
fit the density once and hand it to every flow model (a model's ``fit`` takes it as the
``density`` keyword).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granflow.data import FitResult, ProfileSet


@dataclass(frozen=True)
class DensitySettings:
    """What the density fit uses: weights, the y range, how the model is measured, the
    covariance (the ``density`` model's options and the flow models' ``density_*`` options)."""

    weights: str = "stderr"
    y_min: float | None = 0.0
    y_max: float | None = None
    measurement: str = "layer-average"  # or "centre": the model at the layer centres
    covariance: str = "full"  # or "diagonal"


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


def fit_density(profiles: ProfileSet, settings: DensitySettings | None = None) -> FitResult:
    """Fit n(y) = n₀ exp(−y/h); h and T̄ = m g cosθ h with standard errors and statuses."""
    from granflow.fitting import (
        DataError,
        Parameter,
        field_data,
        fit,
        goodness_of_fit_warnings,
        parameter_status,
        whitening,
    )
    from granflow.measurement import LayerAverage, sampling_of

    s = settings or DensitySettings()
    data = field_data(profiles, "n", weights=s.weights, y_min=s.y_min, y_max=s.y_max)
    if data.y.size < 3:
        raise DataError(
            f"density: {data.y.size} usable layer(s) of n in the fitted range cannot determine "
            "n0 and h; at least 3 are needed"
        )
    y, n = data.y, data.mean
    errors_known = s.weights == "stderr"
    sampling = sampling_of(profiles)
    average = LayerAverage(y, sampling, floor=-math.inf, centre=s.measurement == "centre")
    white = whitening(profiles, [data], s.covariance if errors_known else "diagonal")
    n0_start, h_start = _start(y, n, data.sigma)

    def residuals(x: np.ndarray) -> np.ndarray:
        return white(x[0] * average.number(x[1]) - n)

    params = [
        Parameter("n0", n0_start, positive=True, lower=n0_start * 1e-6, upper=n0_start * 1e6),
        Parameter("h", h_start, positive=True, lower=h_start * 1e-4, upper=h_start * 1e4),
    ]
    res = fit(residuals, params, y.size, errors_known=errors_known, whitening=white)
    scene = profiles.scene
    n0, h = res.value("n0"), res.value("h")
    mgc = scene.mass * scene.g * scene.cos_theta
    warnings = data.warnings() + res.identifiability_warnings()
    warnings += goodness_of_fit_warnings(res.chi2, res.dof, errors_known, "density")
    if white.kind == "diagonal" and errors_known and white.note:
        warnings.append(f"density: {white.note}")
    d = scene.diameter
    err_h, err_n0 = res.error("h"), res.error("n0")
    raw_h, raw_n0 = (float(e) for e in res.stderr_unscaled[[1, 0]])
    parameters = {
        "h": (h, err_h),
        "T": (mgc * h, mgc * err_h),
        "n0": (n0, err_n0),
        "rho0": (scene.mass * n0, scene.mass * err_n0),
        "n0_sigma2": (n0 * d**2, err_n0 * d**2),
    }
    unscaled = {"h": raw_h, "T": mgc * raw_h, "n0": raw_n0, "rho0": scene.mass * raw_n0,
                "n0_sigma2": raw_n0 * d**2}  # fmt: skip
    at_bound = {"h": "h" in res.at_bound, "n0": "n0" in res.at_bound}
    at_bound.update(T=at_bound["h"], rho0=at_bound["n0"], n0_sigma2=at_bound["n0"])
    details = {
        k: {
            "status": parameter_status(v, e, positive=True, at_bound=at_bound[k]),
            "stderr_unscaled": unscaled[k],
        }
        for k, (v, e) in parameters.items()
    }
    return FitResult(
        model="density",
        parameters=parameters,
        covariance=res.covariance,
        free=res.names,
        chi2=res.chi2,
        dof=res.dof,
        curves={"n": n0 * _curve(profiles, sampling, h, s.measurement == "centre")},
        warnings=warnings,
        info={
            "n_layers": int(y.size),
            "masked_layers": data.n_masked,
            "dropped_layers": list(data.dropped),
            "weights": s.weights,
            "y_range": [float(y.min()), float(y.max())],
            "correlation": res.correlation.tolist(),
            "formula": "n(y) = n0 exp(-y/h), T = m g cos(theta) h",
            "measurement": "centre" if s.measurement == "centre" else sampling.describe(),
            "parameter_details": details,
            "uncertainty": {
                "covariance": white.kind,
                "shrinkage": white.shrinkage,
                "n_blocks": white.n_blocks,
                "error_scale": res.error_scale,
                "p_value": res.p_value,
                "note": white.note,
            },
        },
    )


def _curve(profiles: ProfileSet, sampling, h: float, centre: bool) -> np.ndarray:
    """The measured model density per n₀ on the profile's whole layer grid (NaN where the
    model cannot be measured)."""
    from granflow.measurement import LayerAverage

    y = np.asarray(profiles.y, float)
    if not y.size:
        return y
    return LayerAverage(y, sampling, floor=-math.inf, centre=centre).number(h)


def density_parameters(density: FitResult) -> dict[str, tuple[float, float]]:
    """h, T̄ and n₀ of a density fit, for a flow model's own table."""
    return {k: density.parameters[k] for k in ("h", "T", "n0")}
