"""The ``micropolar`` model plugin: fields from the spin solution, the fit, the kinetic option.

Fields (Y = y/h, b = βε², ε = σ/h; see ``solution.py`` for ω̃):

    ω = ω_s ω̃,   u = u0 + u_s [(1 − e^{−Y}) − (b/2)(ω̃'(Y) − ω̃'(0))],
    ½(∇×v)_z − ω = −½ du/dy − ω = ω_s (−½ ũ' − ω̃),  ũ' = e^{−Y} − (b/2) ω̃''.

Free parameters: α, β, μ/ρ₀ (all > 0, fitted in log), ω(0) and u(0) (the boundary values the
paper takes from the data: here fitted to the data near the base, with errors), and the spin's
far-field slope dω/dy(∞) (``domega_inf``; 0 for a couple-stress-free surface). The paper's
ω'(0) (``domega0``) is a smooth function of these and is reported with its propagated error;
fitting it directly would be exponentially ill-conditioned when βε² is small.

The fields are compared as the profiler measured them (``granflow_model_ns.flow``). For fixed
(α, β) the rest is linear (``problem.py``): the fit searches the profile χ²(α, β) on a grid,
refines the best cells, and finishes with a least-squares fit of all six parameters for the
covariance; where α, β or α/β is not determined it adds profile-likelihood 95 % limits.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Any, Literal

import numpy as np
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
from pydantic import Field, model_validator

from granflow.data import FitResult, ProfileSet
from granflow.errors import FitError, NumericalError
from granflow.plugin import PluginConfig
from granflow_model_micropolar import MicropolarModel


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
    parameters: Literal["fitted", "kinetic", "measured"] = Field(
        "fitted",
        description="'fitted': alpha, beta free; 'kinetic': alpha = (n0 sigma^2)^2, beta = 1/8; "
        "'measured': alpha(0) and beta measured from the stress profiles (granflow.constitutive), "
        "not fitted",
    )
    starts: int = Field(
        3, ge=1, le=20, description="refine this many of the best (alpha, beta) grid cells"
    )
    limits: Literal["auto", "always", "never"] = Field(
        "auto",
        description="profile-likelihood 95 % limits of alpha, beta, alpha/beta: 'auto' where "
        "one is not determined, at a bound or the Jacobian is degenerate",
    )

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
        self._grid: tuple[np.ndarray, np.ndarray] | None = None

    def get(self, alpha: float, b_eps2: float):
        from granflow_model_micropolar.solution import basis_on_grid, grid_with_base

        key = (float(alpha), float(b_eps2))
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        if self._grid is None:  # (the sorted grid with Y = 0, made once: np.unique)
            self._grid = grid_with_base(self.Y)
        grid, index = self._grid
        basis = basis_on_grid(
            alpha,
            b_eps2,
            grid,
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


#: the label of the kinetic-estimate variant that compare-models adds beside the free fit
KINETIC_LABEL = "micropolar (kinetic α, β)"
#: the (ln α, ln β) grid the fit's start is searched on: α 1e-5 ... 10, β 1e-4 ... 10 (the
#: refinement goes beyond; the grid only avoids spending its solves in the stiff corner)
START_GRID = (np.log(np.logspace(-5, 1, 7)), np.log(np.logspace(-4, 1, 6)))
#: the series is drawn for K = 1 ... SERIES_ORDERS (the paper's dashed curves)
SERIES_ORDERS = 5


def _local_minima(chi2: np.ndarray, count: int) -> list[tuple[int, int]]:
    """The ``count`` lowest grid cells that are no higher than any neighbour."""
    finite = np.where(np.isfinite(chi2), chi2, np.inf)
    cells = []
    for i in range(chi2.shape[0]):
        for j in range(chi2.shape[1]):
            v = finite[i, j]
            if not math.isfinite(v):
                continue
            window = finite[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2]
            if v <= window.min():
                cells.append((v, i, j))
    cells.sort()
    return [(i, j) for _, i, j in cells[:count]]


class MicropolarModelImpl(MicropolarModel):
    """The methods of :class:`granflow_model_micropolar.MicropolarModel` (its
    ``implementation``)."""

    # ------------------------------------------------------------------ search
    @staticmethod
    def _search(problem, starts: int) -> tuple[float, float, list[dict]]:
        """(ln α, ln β) of the lowest profile χ² found: the start grid, then its best cells
        refined. Returns the point and a record of every refinement."""
        la_grid, lb_grid = START_GRID
        chi2 = problem.grid(la_grid, lb_grid)
        cells = _local_minima(chi2, starts)
        if cells:
            # other basins are worth refining only if they start close to the best one
            floor = chi2[cells[0]]
            cells = [c for c in cells if chi2[c] <= 2.0 * floor + 10.0]
        if not cells:
            raise FitError(
                "the micropolar model cannot describe these data anywhere on the start grid "
                "(alpha 1e-5...10, beta 1e-4...10): every point gives mu/rho0 <= 0 or fails"
            )
        best, record = None, []
        for i, j in cells:
            la, lb, c = problem.refine(la_grid[i], lb_grid[j])
            record.append(
                {"start": {"alpha": math.exp(la_grid[i]), "beta": math.exp(lb_grid[j])},
                 "alpha": math.exp(la), "beta": math.exp(lb), "chi2": c}
            )  # fmt: skip
            if math.isfinite(c) and (best is None or c < best[2]):
                best = (la, lb, c)
        if best is None:
            raise FitError("no refinement of the (alpha, beta) start cells converged")
        return best[0], best[1], record

    @staticmethod
    def _final_fit(problem, la: float, lb: float, *, kinetic_point=None, errors: bool = True):
        """All free parameters by least squares from the profiled optimum (the covariance)."""
        from granflow.fitting import Parameter, fit

        alpha, beta = (math.exp(la), math.exp(lb)) if kinetic_point is None else kinetic_point
        sol = problem.solve(alpha, beta)
        if not math.isfinite(sol.chi2):
            raise FitError(
                f"at alpha = {alpha:.3g}, beta = {beta:.3g} the best linear fit has mu/rho0 <= 0: "
                "the data show no down-slope shear this model can describe"
            )
        start = problem.parameters(sol.theta)
        mu = start["mu_over_rho0"]
        params = []
        if kinetic_point is None:
            params += [
                Parameter("alpha", alpha, True, 1e-8, 1e4),
                Parameter("beta", beta, True, 1e-8, 1e4),
            ]
        params += [Parameter("mu_over_rho0", mu, True, mu * 1e-6, mu * 1e6),
                   Parameter("omega0", start["omega0"])]  # fmt: skip
        if problem.free_slope:
            params.append(Parameter("domega_inf", start["domega_inf"]))
        if problem.fit_u:
            params.append(Parameter("u0", start["u0"]))
        names = [p.name for p in params]

        def residuals(x: np.ndarray) -> np.ndarray:
            v = dict(zip(names, x, strict=True))
            a = v.pop("alpha", alpha)
            b = v.pop("beta", beta)
            return problem.residuals(a, b, v)

        kwargs = {
            "errors_known": problem.data.errors_known,
            "whitening": problem.data.white if errors else None,
        }
        try:
            return fit(residuals, params, problem.target.size, max_evaluations=600, **kwargs)
        except FitError as exc:
            if "did not converge" not in str(exc):
                raise
            # a valley too flat for the polish: the profiled optimum is the fit (the linear
            # parameters are exact there, alpha and beta at the profile's minimum)
            return fit(residuals, params, problem.target.size, optimise=False, **kwargs)

    # ------------------------------------------------------------------ fit
    def fit(
        self, profiles: ProfileSet, config: PluginConfig, *, density: FitResult | None = None
    ) -> FitResult:
        """Fit to ``profiles``; ``density`` is the density fit to take h from (fitted here when
        not given)."""
        from granflow.errors import NumericalError
        from granflow.fitting import (
            DELTA_CHI2_95_ONE_SIDED,
            FIXED,
            Estimate,
            goodness_of_fit_warnings,
            include_fixed_uncertainty,
            runs_test,
        )
        from granflow_model_micropolar import kinetic
        from granflow_model_micropolar.problem import MicropolarProblem

        cfg: MicropolarConfig = config  # type: ignore[assignment]
        data = collect(profiles, cfg, need=("omega",), density=density)
        h = data.h
        eps = profiles.scene.diameter / h
        n0, n0_err = data.density.parameters["n0"]
        n0s2 = n0 * profiles.scene.diameter**2
        alpha_kin, beta_kin = kinetic.alpha_estimate(n0s2), kinetic.beta_estimate()
        measured = _measured_point(profiles, h) if cfg.parameters == "measured" else None
        fixed_point = {
            "kinetic": (alpha_kin, beta_kin),
            "measured": measured and (measured["alpha0"][0], measured["beta"][0]),
        }.get(cfg.parameters)
        kinetic_mode = fixed_point is not None  # α, β held (kinetic or measured)
        alpha_fix, beta_fix = fixed_point or (alpha_kin, beta_kin)

        shear_start(profiles, data)  # a profile without significant shear: a clear error
        problem = MicropolarProblem(profiles, data, cfg, h)
        record: list[dict] = []
        if kinetic_mode:
            la, lb = math.log(alpha_kin), math.log(beta_kin)
        else:
            la, lb, record = self._search(problem, cfg.starts)
        res = self._final_fit(problem, la, lb, kinetic_point=fixed_point)

        def unpack(x: np.ndarray) -> dict[str, float]:
            v = {"alpha": alpha_fix, "beta": beta_fix, "domega_inf": 0.0, "u0": 0.0}
            v.update(zip(res.names, x, strict=False))
            return v

        # h is held at the density fit's value: add its uncertainty (two-stage propagation)
        h_err = data.density.parameters["h"][1]
        h_err_raw = density_details(data.density).get("h", {}).get("stderr_unscaled", h_err)
        best0 = unpack(res.values)

        def refit(hv: float) -> np.ndarray:
            p = MicropolarProblem(profiles, data, cfg, hv)
            if kinetic_mode:
                a, b = la, lb
            else:
                a, b, _ = p.refine(math.log(best0["alpha"]), math.log(best0["beta"]))
            return self._final_fit(p, a, b, kinetic_point=fixed_point, errors=False).values

        try:
            res, with_h = include_fixed_uncertainty(res, h, h_err, refit, sigma_unscaled=h_err_raw)
            h_note = "the errors include the uncertainty of h from the density fit"
        except NumericalError as exc:
            pad = np.pad(res.covariance, (0, 1))
            with_h = Estimate(np.append(res.values, h), pad, pad)
            h_note = f"h's uncertainty could not be propagated ({exc})"

        best = unpack(res.values)
        names = list(res.names)

        def at_base(key: str):
            def fn(x: np.ndarray) -> float:  # x = (free parameters..., h)
                v = unpack(x[:-1])
                f = micropolar_fields(profiles, h=x[-1], y=[0.0], config=cfg, **_field_args(v))
                return float(f[key])

            return fn

        derived = {"domega0": (at_base("domega0"), False), "A0": (at_base("A0"), False)}
        if not kinetic_mode:
            ia, ib = names.index("alpha"), names.index("beta")
            derived["alpha_over_beta"] = (lambda x: x[ia] / x[ib], True)
            derived["c_alpha"] = (lambda x: x[ia] / n0s2**2, True)
            derived["c_beta"] = (lambda x: x[ib] / kinetic.DISK_INERTIA_FACTOR, True)
        derived["b_eps2"] = (
            (lambda x: x[ib] * (profiles.scene.diameter / x[-1]) ** 2, True)
            if not kinetic_mode
            else (lambda x: beta_fix * (profiles.scene.diameter / x[-1]) ** 2, True)
        )
        parameters, details = report(res, with_h, derived)
        if not cfg.boundary == "paper":
            parameters["domega_inf"] = (0.0, 0.0)
            details["domega_inf"] = {"status": FIXED, "stderr_unscaled": 0.0}
        if cfg.parameters == "kinetic":
            parameters["alpha"] = (alpha_kin, 2 * n0s2 * n0_err * profiles.scene.diameter**2)
            parameters["beta"] = (beta_kin, 0.0)
        elif measured is not None:  # held at the measured values, with their measured errors
            for key, name in (("alpha0", "alpha"), ("beta", "beta"),
                              ("alpha_over_beta", "alpha_over_beta")):  # fmt: skip
                parameters[name] = measured[key]
        for name in ("alpha", "beta", "alpha_over_beta"):
            if kinetic_mode and name in parameters:
                details[name] = {"status": FIXED, "stderr_unscaled": parameters[name][1]}
        parameters.update(density_parameters(data.density))
        details.update(density_details(data.density))

        warnings = merge_warnings(
            data.density.warnings,
            data.notes,
            goodness_of_fit_warnings(res.chi2, res.dof, data.errors_known, "the micropolar model"),
            res.identifiability_warnings(),
        )
        limits_info = {}
        if not kinetic_mode:
            corr = res.correlation[ia, ib]
            degenerate = abs(corr) >= 0.95 or res.condition_number > 1e4
            unsettled = any(
                details[k]["status"] != "determined" for k in ("alpha", "beta", "alpha_over_beta")
            )
            if cfg.limits == "always" or (cfg.limits == "auto" and (degenerate or unsettled)):
                threshold = DELTA_CHI2_95_ONE_SIDED * res.error_scale**2
                limits_info = _profile_limits(problem, best, res.chi2, threshold)
                for key, (lo, hi) in limits_info.items():
                    details[key]["lower_95"] = lo
                    details[key]["upper_95"] = hi
            warnings += _degeneracy_warnings(parameters, details, corr, best, eps, h)
        if final_solver_is_truncated(cfg):
            warnings.append(
                f"fitted with the finite series K = {cfg.series_order}, an approximation"
            )
        final = micropolar_fields(profiles, h=h, y=[0.0], config=cfg, **_field_args(best))
        curves = measured_curves(
            profiles,
            lambda y: micropolar_fields(profiles, h=h, y=y, config=cfg, **_field_args(best)),
            h,
            y_min=cfg.y_min,
            centre=cfg.measurement == "centre",
        )
        runs = runs_test(data.residual_groups(res.residuals))
        sc = Scales.of(profiles, h, best["mu_over_rho0"])
        return FitResult(
            model=self.name,
            parameters=parameters,
            covariance=res.covariance,
            free=res.names,
            chi2=res.chi2,
            dof=res.dof,
            curves=curves,
            warnings=warnings,
            info={
                "fields": list(data.fields),
                "n_data": data.n_data,
                "weights": "stderr" if data.errors_known else "none",
                "y_range": [
                    float(min(d.y.min() for d in data.fields.values())),
                    float(max(d.y.max() for d in data.fields.values())),
                ],  # fmt: skip
                "boundary": cfg.boundary,
                "parameters": cfg.parameters,
                "solver": final["solver"],
                "solver_reason": final["reason"],
                "solvers_used": problem.cache.solvers,
                "solves": problem.cache.solves,
                "series_order": cfg.series_order,
                "rtol": cfg.rtol,
                "kinetic_estimate": {"alpha": alpha_kin, "beta": beta_kin, "n0_sigma2": n0s2},
                "measured_constitutive": measured,
                "field_chi2": _field_chi2(profiles, curves, data),
                "scales": {"u_s": sc.u_s, "omega_s": sc.omega_s, "h": h, "eps": eps},
                "domega0_scaled": final["domega0_scaled"],
                "density": {"chi2_dof": data.density.chi2_dof, **data.density.info},
                "runs_test": {
                    "runs": runs.runs,
                    "expected": runs.expected,
                    "z": runs.z,
                    "p_value": runs.p_value,
                },
                "correlation": res.correlation.tolist(),
                "condition_number": res.condition_number,
                "multi_start": record,
                "n_evaluations": res.n_evaluations,
                "parameter_details": details,
                "uncertainty": data.uncertainty(res),
                "profile_limits": {k: list(v) for k, v in limits_info.items()},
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
        kw = {k: p.get(k, 0.0) for k in ("alpha", "beta", "mu_over_rho0", "omega0", "domega_inf")}
        kw["u0"] = p.get("u0", 0.0)
        if not math.isfinite(kw["u0"]):
            kw["u0"] = 0.0
        y = np.asarray(y, float)
        return micropolar_fields(profiles, h=p["h"], y=y, config=cfg, **kw)

    # ------------------------------------------------- what compare-models adds
    def comparison_variants(self, config: PluginConfig) -> list[tuple[str, PluginConfig]]:
        """The paper's kinetic estimates beside a fit with α, β free."""
        if getattr(config, "parameters", "") != "fitted":
            return []
        return [(KINETIC_LABEL, config.model_copy(update={"parameters": "kinetic"}))]

    def illustrations(
        self, result: FitResult, y, profiles: ProfileSet, config: PluginConfig
    ) -> tuple[list[tuple[str, dict[str, np.ndarray]]], list[str]]:
        """The paper's finite series K = 1 … 5 of the fitted spin (its Fig. 1a, dashed), and
        notes on what was not drawn: nothing where the series diverges (α ≥ 1)."""
        alpha = result.parameters.get("alpha", (math.nan, 0.0))[0]
        if not (math.isfinite(alpha) and alpha < 1.0):
            return [], [
                f"the eta-series (paper's K = 1...{SERIES_ORDERS} curves) is not drawn: it "
                f"diverges at the base for the fitted alpha = {alpha:.3g} >= 1"
            ]
        out, notes = [], []
        for K in range(1, SERIES_ORDERS + 1):
            kcfg = config.model_copy(update={"series_order": K, "solver": "series"})
            try:
                values = self.evaluate(result, y, profiles, kcfg)
            except NumericalError as exc:
                notes.append(f"series K={K} not drawn: {exc}")
                continue
            out.append((f"series K={K}", {"omega": values["omega"]}))
        return out, notes

    def chi2_map(
        self,
        result: FitResult,
        profiles: ProfileSet,
        config: PluginConfig,
        *,
        density: FitResult | None = None,
        points: int = 40,
    ) -> dict[str, Any] | None:
        """The profile χ² over ln α × ln β (the other parameters profiled out) around the fit,
        the paper's point and the kinetic estimate; None for the kinetic variant."""
        from granflow import paper
        from granflow_model_micropolar.problem import MicropolarProblem

        cfg: MicropolarConfig = config  # type: ignore[assignment]
        if cfg.parameters != "fitted":
            return None
        data = collect(profiles, cfg, need=("omega",), density=density)
        problem = MicropolarProblem(profiles, data, cfg, data.h, cache_size=4)
        kin = result.info.get("kinetic_estimate", {})
        a_best, b_best = result.parameters["alpha"][0], result.parameters["beta"][0]
        alphas = [a_best, paper.ALPHA, kin.get("alpha", paper.ALPHA)]
        betas = [b_best, paper.BETA, kin.get("beta", paper.KINETIC_BETA)]
        la = _map_axis(alphas, points)
        lb = _map_axis(betas, points)
        chi2 = problem.grid(la, lb)
        finite = chi2[np.isfinite(chi2)]
        error_scale = result.info.get("uncertainty", {}).get("error_scale", 1.0)
        return {
            "alpha": np.exp(la),
            "beta": np.exp(lb),
            "chi2": chi2,
            "chi2_min": float(min([result.chi2, *finite.tolist()])),
            # a rejected fit's errors are scaled by error_scale: its contours at Δχ²·scale²
            "scale": float(error_scale) ** 2,
            "best": (a_best, b_best),
            "paper": (paper.ALPHA, paper.BETA),
            "kinetic": (kin.get("alpha"), kin.get("beta")),
        }


def _measured_point(profiles: ProfileSet, h: float) -> dict[str, Any]:
    """α(0), β and α/β measured from the stress profiles (granflow.constitutive), as
    (value, stderr) pairs; a FitError naming what is missing where they cannot be measured."""
    from granflow.constitutive import StressDataError, measure

    try:
        coefficients = measure(profiles, h=h)
    except StressDataError as exc:
        raise FitError(f"--parameters measured: {exc}") from None
    summary = {k: (float(v), float(e)) for k, (v, e) in coefficients.summary.items()}
    a, b = summary["alpha0"][0], summary["beta"][0]
    if not (math.isfinite(a) and math.isfinite(b) and a > 0 and b > 0):
        notes = "; ".join(coefficients.notes) or "alpha(0) or beta not positive"
        raise FitError(
            f"--parameters measured: the stress profiles give no usable alpha(0) = {a:.3g} and "
            f"beta = {b:.3g} ({notes})"
        )
    return {**summary, "layers_y": [float(v) for v in coefficients.y[coefficients.used]],
            "notes": coefficients.notes}  # fmt: skip


def _field_chi2(profiles: ProfileSet, curves: dict[str, np.ndarray], data) -> dict[str, Any]:
    """Per fitted field, Σ ((data − model)/stderr)² over the fitted layers with independent
    layers (a plain measure of how well the curve follows that field; the fit's own χ² uses
    the covariance)."""
    out = {}
    for name, d in data.fields.items():
        curve = curves.get(name)
        if curve is None:
            continue
        at = np.asarray(d.layers, int)
        model = np.asarray(curve, float)[at]
        f = profiles.fields[name]
        err = f.stderr[at]
        ok = np.isfinite(model) & np.isfinite(err) & (err > 0)
        r = (f.mean[at][ok] - model[ok]) / err[ok]
        out[name] = {"chi2": float(np.sum(r**2)), "points": int(ok.sum()),
                     "rms_pull": float(np.sqrt(np.mean(r**2))) if ok.any() else None}  # fmt: skip
    return out


def _map_axis(values: list[float], points: int) -> np.ndarray:
    """ln of a log-spaced axis from two decades below the given values (the α–β valley runs
    down to small α) to one above them, clipped to the bounds."""
    from granflow_model_micropolar.problem import LOG_BOUNDS

    v = np.log([x for x in values if x is not None and x > 0])
    lo = max(float(v.min()) - math.log(100.0), LOG_BOUNDS[0])
    hi = min(float(v.max()) + math.log(10.0), LOG_BOUNDS[1])
    return np.linspace(lo, hi, points)


def final_solver_is_truncated(cfg: MicropolarConfig) -> bool:
    return cfg.solver in ("series", "auto") and cfg.series_order is not None


def _field_args(v: dict[str, float]) -> dict[str, float]:
    return {k: v[k] for k in ("alpha", "beta", "mu_over_rho0", "omega0", "domega_inf", "u0")}


def _profile_limits(problem, best: dict, chi2_best: float, threshold: float):
    """One-sided 95 % limits of α, β and α/β from the profile χ² (h held). Each profile
    follows the valley: the free coordinate of the next point starts from the last minimum."""
    from granflow.fitting import profile_limits
    from granflow_model_micropolar.problem import LOG_BOUNDS

    la, lb = math.log(best["alpha"]), math.log(best["beta"])
    span = LOG_BOUNDS[1] - LOG_BOUNDS[0]

    def follower(fixed, start: float):
        memory = {"t": start}

        def chi2_at(x: float) -> float:
            value, t = problem.profile_over(lambda s: fixed(x, s), memory["t"])
            if math.isfinite(value):
                memory["t"] = t
            return value

        return chi2_at

    axes = {
        # alpha fixed: the free ln beta starts on the valley ln beta = ln alpha - ln(alpha/beta)
        "alpha": (la, LOG_BOUNDS, lambda x, s: (x, x - s), la - lb),
        "beta": (lb, LOG_BOUNDS, lambda x, s: (x + s, x), la - lb),
        # ln(alpha/beta) = x: alpha = e^s, beta = e^(s - x)
        "alpha_over_beta": (la - lb, (-span / 2, span / 2), lambda x, s: (s, s - x), la),
    }
    out = {}
    for key, (x0, (lower, upper), fixed, start) in axes.items():
        limits = []
        for side_lower, side_upper in ((lower, x0), (x0, upper)):
            lo, hi = profile_limits(
                follower(fixed, start), x0, chi2_best, threshold=threshold,
                lower=side_lower, upper=side_upper,
            )  # fmt: skip
            limits.append(lo if side_upper == x0 else hi)
        out[key] = tuple(None if v is None else math.exp(v) for v in limits)
    return out


def _degeneracy_warnings(parameters, details, corr, best, eps, h) -> list[str]:
    """The paper's α–β degeneracy in plain words, with the profile limits where known."""
    a, da = parameters["alpha"]
    r, dr = parameters["alpha_over_beta"]
    out = []
    if not (abs(corr) >= 0.9 or not (da < 0.5 * a)):
        return out
    ratio_known = details["alpha_over_beta"]["status"] == "determined" and dr / r < 0.5 * (
        da / a if a > 0 else math.inf
    )
    if ratio_known:
        what = (
            f"the data fix alpha/beta = {r:.3g} ± {dr:.3g} ({100 * dr / r:.0f}%) much better "
            f"than alpha = {a:.3g} ± {da:.3g}"
        )
    else:
        what = (
            f"the data determine neither alpha = {a:.3g} ± {da:.3g} nor alpha/beta = {r:.3g} ± "
            f"{dr:.3g} (layers too coarse for the spin boundary layer, whose width is "
            f"~sqrt(beta*eps^2) h = {math.sqrt(best['beta'] * eps**2) * h:.2g} sigma?)"
        )
    out.append(
        f"alpha-beta degeneracy (the paper notes it for dilute flow): {what}; "
        f"correlation(alpha, beta) = {corr:+.3f}. A smaller alpha with alpha/beta kept fits "
        "almost as well"
    )
    for key in ("alpha", "beta", "alpha_over_beta"):
        lo, hi = details[key].get("lower_95"), details[key].get("upper_95")
        if lo is None and hi is None and "lower_95" not in details[key]:
            continue
        parts = []
        if lo is not None:
            parts.append(f"> {lo:.3g}")
        if hi is not None:
            parts.append(f"< {hi:.3g}")
        text = " and ".join(parts) if parts else "no limit on either side within the bounds"
        out.append(f"profile likelihood: {key} {text} (one-sided 95 % each)")
    return out


__all__ = [
    "KINETIC_LABEL",
    "BasisCache",
    "MicropolarConfig",
    "MicropolarModel",
    "micropolar_fields",
]
