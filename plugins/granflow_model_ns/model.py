"""The ``navier-stokes`` model's fields and fit (:class:`granflow_model_ns.NavierStokesModel`'s
``implementation``; the equations are the package's docstring)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from granflow.data import FitResult, ProfileSet
from granflow.plugin import PluginConfig
from granflow_model_ns import NavierStokesModel
from granflow_model_ns.flow import (
    FlowConfig,
    Scales,
    collect,
    density_details,
    density_parameters,
    measured_curves,
    merge_warnings,
    report,
    shear_start,
)


class NavierStokesConfig(FlowConfig):
    pass


def ns_fields(profiles: ProfileSet, h: float, mu_over_rho0: float, u0: float, y) -> dict:
    """Dimensional and scaled Navier–Stokes fields at ``y``."""
    sc = Scales.of(profiles, h, mu_over_rho0)
    y = np.asarray(y, float)
    Y = y / h
    e = np.exp(-Y)
    u = u0 + sc.u_s * (1.0 - e)
    omega = -0.5 * sc.omega_s * e
    return {
        "y": y,
        "Y": Y,
        "u": u,
        "omega": omega,
        "domega_dy": 0.5 * sc.omega_s / h * e,
        "spin_deviation": np.zeros_like(y),  # ω = ½(∇×v)_z exactly
        "u_scaled": u / sc.u_s,
        "omega_scaled": -0.5 * e,
        "spin_deviation_scaled": np.zeros_like(y),
    }


class NavierStokesModelImpl(NavierStokesModel):
    """The methods of :class:`granflow_model_ns.NavierStokesModel` (its ``implementation``)."""

    def fit(
        self, profiles: ProfileSet, config: PluginConfig, *, density: FitResult | None = None
    ) -> FitResult:
        """Fit to ``profiles``; ``density`` is the density fit to take h from (fitted here
        when not given)."""
        from granflow.fitting import (
            Parameter,
            fit,
            goodness_of_fit_warnings,
            include_fixed_uncertainty,
            runs_test,
        )

        cfg: NavierStokesConfig = config  # type: ignore[assignment]
        data = collect(profiles, cfg, density=density)
        h = data.h
        mu_start, u0_start = shear_start(profiles, data)
        fit_u = "u" in data.fields
        nodes = data.measurement.nodes
        matrices: dict[float, dict] = {}

        def model(x: np.ndarray, hv: float = h) -> dict[str, np.ndarray]:
            if hv not in matrices:
                matrices[hv] = data.measurement.matrices(hv)
            f = ns_fields(profiles, hv, x[0], x[1] if fit_u else 0.0, nodes)
            return {name: m @ f[name] for name, m in matrices[hv].items()}

        params = [Parameter("mu_over_rho0", mu_start, True, mu_start * 1e-6, mu_start * 1e6)]
        if fit_u:
            params.append(Parameter("u0", u0_start))
        res = fit(
            lambda x: data.residuals(model(x)),
            params,
            data.n_data,
            errors_known=data.errors_known,
            whitening=data.white,
        )

        def refit(hv: float) -> np.ndarray:
            ps = [replace(p, start=float(v)) for p, v in zip(params, res.values, strict=False)]
            return fit(
                lambda x: data.residuals(model(x, hv)),
                ps,
                data.n_data,
                errors_known=data.errors_known,
            ).values

        # h is held at the density fit's value: add its uncertainty (two-stage propagation)
        h_err = data.density.parameters["h"][1]
        h_err_raw = density_details(data.density).get("h", {}).get("stderr_unscaled", h_err)
        res, with_h = include_fixed_uncertainty(res, h, h_err, refit, sigma_unscaled=h_err_raw)
        mu = res.value("mu_over_rho0")
        u0 = res.value("u0") if fit_u else float("nan")
        sc = Scales.of(profiles, h, mu)
        g = profiles.scene.g * profiles.scene.sin_theta
        derived = {
            "omega0": (lambda x: -0.5 * g * x[-1] / x[0], False),
            "domega0": (lambda x: 0.5 * g / x[0], True),
        }
        if fit_u:
            derived["A0"] = (lambda x: 1.0 + x[1] * x[0] / (g * x[-1] ** 2), False)
        parameters, details = report(res, with_h, derived)
        parameters.update(density_parameters(data.density))
        details.update(density_details(data.density))
        u_curve = 0.0 if not fit_u else u0
        curves = measured_curves(
            profiles,
            lambda y: ns_fields(profiles, h, mu, u_curve, y),
            h,
            y_min=cfg.y_min,
            centre=cfg.measurement == "centre",
        )
        runs = runs_test(data.residual_groups(res.residuals))
        return FitResult(
            model=self.name,
            parameters=parameters,
            covariance=res.covariance,
            free=res.names,
            chi2=res.chi2,
            dof=res.dof,
            curves=curves,
            warnings=merge_warnings(
                data.density.warnings,
                data.notes,
                goodness_of_fit_warnings(res.chi2, res.dof, data.errors_known, "Navier-Stokes"),
                res.identifiability_warnings(),
            ),
            info={
                "fields": list(data.fields),
                "n_data": data.n_data,
                "weights": "stderr" if data.errors_known else "none",
                "y_range": [
                    float(min(d.y.min() for d in data.fields.values())),
                    float(max(d.y.max() for d in data.fields.values())),
                ],  # fmt: skip
                "scales": {"u_s": sc.u_s, "omega_s": sc.omega_s, "h": h},
                "density": {"chi2_dof": data.density.chi2_dof, **data.density.info},
                "runs_test": {
                    "runs": runs.runs,
                    "expected": runs.expected,
                    "z": runs.z,
                    "p_value": runs.p_value,
                },
                "correlation": res.correlation.tolist(),
                "n_evaluations": res.n_evaluations,
                "parameter_details": details,
                "uncertainty": data.uncertainty(res),
                "h_fixed": "h is taken from the density fit and held in the flow fit; the errors "
                "include its uncertainty",
            },
        )

    def evaluate(
        self, result: FitResult, y, profiles: ProfileSet, config: PluginConfig
    ) -> dict[str, Any]:
        p = result.parameters
        u0 = p["u0"][0] if "u0" in p else 0.0
        return ns_fields(profiles, p["h"][0], p["mu_over_rho0"][0], u0, y)


__all__ = ["NavierStokesConfig", "NavierStokesModelImpl", "ns_fields"]
