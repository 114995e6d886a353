"""The ``micropolar`` model plugin: fields from the spin solution, the fit, the kinetic option.

Fields (Y = y/h, b = βε², ε = σ/h; see ``solution.py`` for ω̃):

    ω = ω_s ω̃,   u = u0 + u_s [(1 − e^{−Y}) − (b/2)(ω̃'(Y) − ω̃'(0))],
    ½(∇×v)_z − ω = −½ du/dy − ω = ω_s (−½ ũ' − ω̃),  ũ' = e^{−Y} − (b/2) ω̃''.

Free parameters: α, β, μ/ρ₀ (all > 0, fitted in log), ω(0) and u(0) (the boundary values the
paper takes from the data: here fitted to the data near the base, with errors), and the spin's
far-field slope dω/dy(∞) (``domega_inf``; 0 for a couple-stress-free surface). The paper's
ω'(0) (``domega0``) is a smooth function of these and is reported with its propagated error;
fitting it directly would be exponentially ill-conditioned when βε² is small.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import replace
from typing import Any, ClassVar, Literal

import numpy as np
from granflow_model_ns.flow import (
    FlowConfig,
    Scales,
    collect,
    density_parameters,
    first_omega,
    shear_start,
)
from pydantic import Field, model_validator

from granflow.data import FitResult, ProfileSet
from granflow.plugin import Model, PluginConfig


class MicropolarConfig(FlowConfig):
    solver: Literal["auto", "series", "stable"] = Field(
        "auto",
        description="'auto' picks the series where it is accurate and the stable solver "
        "elsewhere (the reason is recorded); 'series' or 'stable' force one",
    )
    series_order: int | None = Field(
        None, ge=0, le=500, description="truncate the series at k = K (the paper's K = 5 curve)"
    )
    rtol: float = Field(1e-12, ge=1e-15, le=1e-3, description="stable solver's tolerance")
    boundary: Literal["paper", "couple-stress-free"] = Field(
        "paper",
        description="'paper': omega(0), u(0) and the spin slope free; 'couple-stress-free': "
        "domega/dy -> 0 far from the base",
    )
    parameters: Literal["fitted", "kinetic"] = Field(
        "fitted",
        description="'fitted': alpha, beta free; 'kinetic': alpha = (n0 sigma^2)^2, beta = 1/8",
    )
    starts: int = Field(3, ge=1, le=20, description="multi-start: number of (alpha, beta) starts")

    @model_validator(mode="after")
    def _order_needs_series(self):
        if self.series_order is not None and self.solver == "stable":
            raise ValueError("series_order applies to solver = 'series' (or 'auto'), not 'stable'")
        return self


class BasisCache:
    """The spin basis depends only on (α, βε²) for a fixed grid: reuse it across the
    finite-difference steps in μ/ρ₀, ω(0), u(0) and the far-field slope."""

    def __init__(self, Y: np.ndarray, config: MicropolarConfig, size: int = 16):
        self.Y = Y
        self.config = config
        self.size = size
        self._cache: OrderedDict = OrderedDict()
        self.solves = 0
        self.solvers: dict[str, str] = {}

    def get(self, alpha: float, b_eps2: float):
        from granflow_model_micropolar.solution import spin_basis

        key = (float(alpha), float(b_eps2))
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        basis, index = spin_basis(
            alpha,
            b_eps2,
            self.Y,
            solver=self.config.solver,
            order=self.config.series_order,
            rtol=self.config.rtol,
        )
        self.solves += 1
        self.solvers[basis.solver] = basis.reason
        self._cache[key] = (basis, index)
        if len(self._cache) > self.size:
            self._cache.popitem(last=False)
        return basis, index


def micropolar_fields(
    profiles: ProfileSet,
    *,
    h: float,
    alpha: float,
    beta: float,
    mu_over_rho0: float,
    omega0: float,
    domega_inf: float,
    u0: float,
    y,
    cache: BasisCache | None = None,
    config: MicropolarConfig | None = None,
) -> dict[str, Any]:
    """Dimensional and scaled micropolar fields at ``y`` (any grid with y ≥ 0)."""
    config = config or MicropolarConfig()
    y = np.asarray(y, float)
    Y = y / h
    if cache is None:
        cache = BasisCache(Y, config)
    elif cache.Y.shape != Y.shape:
        raise ValueError("micropolar_fields: the cache was made for another grid")
    eps = profiles.scene.diameter / h
    b = beta * eps**2
    basis, index = cache.get(alpha, b)
    sc = Scales.of(profiles, h, mu_over_rho0)
    w0 = omega0 / sc.omega_s
    s = domega_inf * h / sc.omega_s
    w, dw = basis.omega(w0, s)
    d2w = basis.d2omega(w)
    Yg = basis.Y
    u_t = u0 / sc.u_s + (1.0 - np.exp(-Yg)) - 0.5 * b * (dw - dw[0])
    du_t = np.exp(-Yg) - 0.5 * b * d2w
    dev_t = -0.5 * du_t - w
    pick = index
    return {
        "y": y,
        "Y": Y,
        "u": sc.u_s * u_t[pick],
        "omega": sc.omega_s * w[pick],
        "domega_dy": sc.omega_s / h * dw[pick],
        "spin_deviation": sc.omega_s * dev_t[pick],
        "u_scaled": u_t[pick],
        "omega_scaled": w[pick],
        "spin_deviation_scaled": dev_t[pick],
        # at the base, for reporting
        "domega0": sc.omega_s / h * dw[0],
        "domega0_scaled": dw[0],
        "A0": u0 / sc.u_s + 1.0 + 0.5 * b * dw[0],
        "b_eps2": b,
        "solver": basis.solver,
        "reason": basis.reason,
        "solver_info": basis.info,
    }


def _starts(alpha0: float, beta0: float, n: int) -> list[tuple[float, float]]:
    """Along and across the α/β valley the paper describes, around the kinetic estimate."""
    grid = [
        (1, 1),
        (0.25, 0.25),
        (1, 0.25),
        (0.25, 1),
        (4, 4),
        (4, 1),
        (1, 4),
        (0.1, 0.1),
        (0.1, 1),
        (2, 0.5),
    ]
    return [(alpha0 * a, beta0 * b) for a, b in grid[:n]]


class MicropolarModel(Model):
    """Micropolar fluid (Mitarai, Hayakawa & Nakanishi 2002): spin coupled to the flow."""

    name: ClassVar[str] = "micropolar"
    Config: ClassVar[type[PluginConfig]] = MicropolarConfig
    parameters: ClassVar[tuple[str, ...]] = (
        "alpha",
        "beta",
        "mu_over_rho0",
        "omega0",
        "domega_inf",
        "u0",
        "domega0",
        "A0",
        "h",
        "T",
    )
    description: ClassVar[str] = (
        "micropolar fluid on the slope: series and stable solvers, paper's kinetic estimates"
    )

    # ------------------------------------------------------------------ fit
    def fit(self, profiles: ProfileSet, config: PluginConfig) -> FitResult:
        from granflow.errors import NumericalError
        from granflow.fitting import (
            Estimate,
            Parameter,
            fit,
            goodness_of_fit_warnings,
            include_fixed_uncertainty,
            multi_start,
            propagate,
            runs_test,
        )
        from granflow_model_micropolar import kinetic

        cfg: MicropolarConfig = config  # type: ignore[assignment]
        data = collect(profiles, cfg, need=("omega",))
        h = data.h
        eps = profiles.scene.diameter / h
        n0, n0_err = data.density.parameters["n0"]
        n0s2 = n0 * profiles.scene.diameter**2
        mu0, u0_start = shear_start(profiles, data)
        fit_u = "u" in data.fields
        kinetic_mode = cfg.parameters == "kinetic"
        free_slope = cfg.boundary == "paper"
        alpha_kin, beta_kin = kinetic.alpha_estimate(n0s2), kinetic.beta_estimate()

        y_all = np.concatenate([d.y for d in data.fields.values()])
        caches: dict[float, BasisCache] = {}

        def cache_for(hv: float) -> BasisCache:
            if hv not in caches:
                caches[hv] = BasisCache(y_all / hv, cfg)
            return caches[hv]

        cache = cache_for(h)

        linear = ["mu_over_rho0", "omega0"] + (["domega_inf"] if free_slope else [])
        linear += ["u0"] if fit_u else []
        names = ([] if kinetic_mode else ["alpha", "beta"]) + linear
        offsets = np.cumsum([0] + [d.y.size for d in data.fields.values()])

        def residual_function(free: list[str], fixed: dict[str, float], hv: float = h):
            cache_h = cache_for(hv)

            def residuals(x: np.ndarray) -> np.ndarray:
                v = {"alpha": alpha_kin, "beta": beta_kin, "domega_inf": 0.0, "u0": 0.0}
                v.update(fixed)
                v.update(zip(free, x, strict=False))
                f = micropolar_fields(profiles, h=hv, y=y_all, cache=cache_h, config=cfg, **v)
                model = {
                    name: f[name][offsets[i] : offsets[i + 1]] for i, name in enumerate(data.fields)
                }
                return data.residuals(model)

            return residuals

        def unpack(x: np.ndarray) -> dict[str, float]:
            v = {"alpha": alpha_kin, "beta": beta_kin, "domega_inf": 0.0, "u0": 0.0}
            v.update(zip(names, x, strict=False))
            return v

        residuals = residual_function(names, {})

        def linear_parameters(start: dict[str, float]) -> list[Parameter]:
            ps = [
                Parameter("mu_over_rho0", start["mu_over_rho0"], True, mu0 * 1e-6, mu0 * 1e6),
                Parameter("omega0", start["omega0"]),
            ]
            if free_slope:
                ps.append(Parameter("domega_inf", start["domega_inf"]))
            if fit_u:
                ps.append(Parameter("u0", start["u0"]))
            return ps

        first = {
            "mu_over_rho0": mu0,
            "omega0": first_omega(data),
            "domega_inf": 0.0,
            "u0": u0_start,
        }
        if kinetic_mode:
            pairs = [(alpha_kin, beta_kin)]
        else:
            a0 = min(max(alpha_kin, 1e-3), 0.5)
            pairs = _starts(a0, beta_kin, cfg.starts)
        starts = []
        for a, b in pairs:
            # stage 1: with (alpha, beta) held, the rest is nearly linear and one spin basis
            # serves every evaluation; its optimum is the start of the full fit
            start = dict(first)
            try:
                stage = fit(
                    residual_function(linear, {"alpha": a, "beta": b}),
                    linear_parameters(first),
                    data.n_data,
                )
                start.update(zip(stage.names, map(float, stage.values), strict=False))
            except NumericalError:
                pass
            ps = []
            if not kinetic_mode:
                ps += [
                    Parameter("alpha", a, True, 1e-8, 1e4),
                    Parameter("beta", b, True, 1e-8, 1e4),
                ]
            starts.append(ps + linear_parameters(start))
        res = multi_start(residuals, starts, data.n_data, errors_known=data.errors_known)

        # h is held at the density fit's value: add its uncertainty (two-stage propagation)
        h_err = data.density.parameters["h"][1]
        template = starts[0]

        def refit(hv: float) -> np.ndarray:
            ps = [
                replace(p, start=float(min(max(v, p.lower), p.upper)))
                for p, v in zip(template, res.values, strict=False)
            ]
            return fit(
                residual_function(names, {}, hv), ps, data.n_data, errors_known=data.errors_known
            ).values

        try:
            res, with_h = include_fixed_uncertainty(res, h, h_err, refit)
            h_note = "the errors include the uncertainty of h from the density fit"
        except NumericalError as exc:
            with_h = Estimate(np.append(res.values, h), np.pad(res.covariance, (0, 1)))
            h_note = f"h's uncertainty could not be propagated ({exc})"

        best = unpack(res.values)
        # curves on the profile grid; the model is defined above the base only (y >= 0)
        y_prof = np.asarray(profiles.y, float)
        above = np.isfinite(y_prof) & (y_prof >= 0)
        final = micropolar_fields(profiles, h=h, y=np.where(above, y_prof, 0.0), config=cfg, **best)
        for key in ("u", "omega", "spin_deviation"):
            final[key] = np.where(above, final[key], np.nan)
        parameters = {
            n: (float(v), float(e))
            for n, v, e in zip(res.names, res.values, res.stderr, strict=False)
        }

        def derived(key: str):
            def fn(x: np.ndarray) -> float:  # x = (free parameters..., h)
                v = unpack(x[:-1])
                f = micropolar_fields(profiles, h=x[-1], y=[0.0], config=cfg, **v)
                return float(f[key])

            return propagate(fn, with_h)

        parameters["domega0"] = derived("domega0")
        parameters["A0"] = derived("A0")
        if not free_slope:
            parameters["domega_inf"] = (0.0, 0.0)
        if kinetic_mode:
            parameters["alpha"] = (alpha_kin, 2 * n0s2 * n0_err * profiles.scene.diameter**2)
            parameters["beta"] = (beta_kin, 0.0)
        else:
            ia, ib = res.names.index("alpha"), res.names.index("beta")
            parameters["alpha_over_beta"] = propagate(lambda x: x[ia] / x[ib], with_h)
            ca, cb = kinetic.prefactors(best["alpha"], best["beta"], n0s2)
            parameters["c_alpha"] = (ca, parameters["alpha"][1] / n0s2**2)
            parameters["c_beta"] = (cb, parameters["beta"][1] / kinetic.DISK_INERTIA_FACTOR)
        parameters.update(density_parameters(data.density))
        parameters["b_eps2"] = (best["beta"] * eps**2, parameters["beta"][1] * eps**2)

        warnings = list(data.density.warnings) + goodness_of_fit_warnings(
            res.chi2, res.dof, data.errors_known, "the micropolar model"
        )
        warnings += res.identifiability_warnings()
        if not kinetic_mode:
            corr = res.correlation[ia, ib]
            a, da = parameters["alpha"]
            r, dr = parameters["alpha_over_beta"]
            if abs(corr) >= 0.9 or not (da < 0.5 * a):
                ratio_known = dr < 0.5 * r and dr / r < 0.5 * da / a
                if ratio_known:
                    what = (
                        f"the data fix alpha/beta = {r:.3g} ± {dr:.3g} ({100 * dr / r:.0f}%) "
                        f"much better than alpha = {a:.3g} ± {da:.3g}"
                    )
                else:
                    what = (
                        f"the data determine neither alpha = {a:.3g} ± {da:.3g} nor alpha/beta "
                        f"= {r:.3g} ± {dr:.3g} (layers too coarse for the spin boundary layer, "
                        f"whose width is ~sqrt(beta*eps^2) h = "
                        f"{math.sqrt(best['beta'] * eps**2) * h:.2g} sigma?)"
                    )
                warnings.append(
                    f"alpha-beta degeneracy (the paper notes it for dilute flow): {what}; "
                    f"correlation(alpha, beta) = {corr:+.3f}. A smaller alpha with alpha/beta "
                    "kept fits almost as well"
                )
        if final["solver"] == "series" and cfg.series_order is not None:
            warnings.append(
                f"fitted with the finite series K = {cfg.series_order}, an approximation"
            )
        runs = runs_test(data.residual_groups(res.residuals))
        corr_list = res.correlation.tolist()
        return FitResult(
            model=self.name,
            parameters=parameters,
            covariance=res.covariance,
            free=res.names,
            chi2=res.chi2,
            dof=res.dof,
            curves={k: final[k] for k in ("u", "omega", "spin_deviation")},
            warnings=warnings,
            info={
                "fields": list(data.fields),
                "n_data": data.n_data,
                "weights": "stderr" if data.errors_known else "none",
                "boundary": cfg.boundary,
                "parameters": cfg.parameters,
                "solver": final["solver"],
                "solver_reason": final["reason"],
                "solvers_used": cache.solvers,
                "solves": sum(c.solves for c in caches.values()),
                "series_order": cfg.series_order,
                "rtol": cfg.rtol,
                "kinetic_estimate": {"alpha": alpha_kin, "beta": beta_kin, "n0_sigma2": n0s2},
                "scales": {
                    "u_s": Scales.of(profiles, h, best["mu_over_rho0"]).u_s,
                    "omega_s": Scales.of(profiles, h, best["mu_over_rho0"]).omega_s,
                    "h": h,
                    "eps": eps,
                },
                "domega0_scaled": final["domega0_scaled"],
                "density": {"chi2_dof": data.density.chi2_dof, **data.density.info},
                "runs_test": {
                    "runs": runs.runs,
                    "expected": runs.expected,
                    "z": runs.z,
                    "p_value": runs.p_value,
                },
                "correlation": corr_list,
                "condition_number": res.condition_number,
                "multi_start": res.starts,
                "n_evaluations": res.n_evaluations,
                "h_fixed": "h is taken from the density fit and held in the flow fit; " + h_note,
            },
        )

    # ------------------------------------------------------------- evaluate
    def evaluate(
        self, result: FitResult, y, profiles: ProfileSet, config: PluginConfig
    ) -> dict[str, Any]:
        """Curves on any grid. With ``config.series_order = K`` (solver 'series') the paper's
        finite series is evaluated with the fit's ω(0), far-field slope and u(0): the
        truncation then changes the curve only between the base and the far field."""
        cfg: MicropolarConfig = config  # type: ignore[assignment]
        p = {k: v[0] for k, v in result.parameters.items()}
        kw = {k: p[k] for k in ("alpha", "beta", "mu_over_rho0", "omega0", "domega_inf")}
        kw["u0"] = p.get("u0", 0.0)
        if not math.isfinite(kw["u0"]):
            kw["u0"] = 0.0
        y = np.asarray(y, float)
        return micropolar_fields(profiles, h=p["h"], y=y, config=cfg, **kw)


__all__ = ["MicropolarConfig", "MicropolarModel", "micropolar_fields", "BasisCache"]
