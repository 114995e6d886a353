"""Weighted least squares with honest uncertainties, shared by every model plugin.

A model supplies a function from its natural parameter vector to *weighted* residuals
(model − data)/σ; :func:`fit` minimises their squares with ``scipy.optimize.least_squares``
(trust-region reflective), in transformed coordinates where a parameter must stay positive
(log), and returns values, the covariance (JᵀJ)⁻¹ from a central-difference Jacobian at the
optimum, χ²/dof and the numbers needed to judge identifiability (correlations, singular values
of the column-equilibrated Jacobian and its weakest direction). :func:`multi_start` runs several
starts where the objective is not convex. Third-party model plugins are welcome to use all of it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from granflow.errors import FitError, NumericalError


@dataclass(frozen=True)
class Parameter:
    """One free parameter: its start value and how it is constrained.

    ``positive=True`` fits log(value): it keeps the value > 0 and makes steps relative.
    ``lower``/``upper`` are in natural units (for a positive parameter they must be > 0)."""

    name: str
    start: float
    positive: bool = False
    lower: float = -math.inf
    upper: float = math.inf

    def __post_init__(self) -> None:
        if not math.isfinite(self.start):
            raise FitError(f"start value of {self.name!r} is not finite ({self.start!r})")
        if self.positive and self.start <= 0:
            raise FitError(f"start value of {self.name!r} must be > 0, got {self.start!r}")
        if not self.lower <= self.start <= self.upper:
            raise FitError(
                f"start value {self.start:g} of {self.name!r} is outside "
                f"[{self.lower:g}, {self.upper:g}]"
            )

    def to_internal(self, value: float) -> float:
        return math.log(value) if self.positive else value

    def to_natural(self, value: float) -> float:
        return math.exp(value) if self.positive else value

    def internal_bounds(self) -> tuple[float, float]:
        if self.positive:
            lo = math.log(self.lower) if self.lower > 0 else -math.inf
            hi = math.log(self.upper) if math.isfinite(self.upper) else math.inf
            return lo, hi
        return self.lower, self.upper


@dataclass
class LeastSquaresResult:
    """The outcome of :func:`fit`; arrays follow ``names`` order, in natural units."""

    names: tuple[str, ...]
    values: np.ndarray
    covariance: np.ndarray
    chi2: float
    n_data: int
    jacobian: np.ndarray  # d(weighted residual)/d(parameter), natural units, at the optimum
    residuals: np.ndarray  # weighted residuals (model - data)/sigma at the optimum
    n_evaluations: int
    message: str
    at_bound: tuple[str, ...] = ()
    scaled_by_residuals: bool = False  # errors unknown: covariance scaled by chi2/dof
    singular_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    weakest_direction: np.ndarray = field(default_factory=lambda: np.zeros(0))
    starts: list[dict[str, Any]] = field(default_factory=list)  # multi-start record
    positive: tuple[bool, ...] = ()  # which parameters were fitted in log (scale parameters)

    @property
    def dof(self) -> int:
        return self.n_data - len(self.names)

    @property
    def chi2_dof(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    @property
    def stderr(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def correlation(self) -> np.ndarray:
        d = self.stderr
        with np.errstate(divide="ignore", invalid="ignore"):
            corr = self.covariance / np.outer(d, d)
        return np.where(np.isfinite(corr), corr, 0.0)

    @property
    def condition_number(self) -> float:
        s = self.singular_values
        if s.size == 0:
            return math.nan
        return float(s[0] / s[-1]) if s[-1] > 0 else math.inf

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])

    def error(self, name: str) -> float:
        return float(self.stderr[self.names.index(name)])

    def parameters(self) -> dict[str, tuple[float, float]]:
        return {
            n: (float(v), float(e))
            for n, v, e in zip(self.names, self.values, self.stderr, strict=False)
        }

    def identifiability_warnings(
        self, *, max_correlation: float = 0.95, max_condition: float = 1e4
    ) -> list[str]:
        """Plain-language warnings about parameters the data do not pin down."""
        out: list[str] = []
        corr = self.correlation
        n = len(self.names)
        for i in range(n):
            for j in range(i + 1, n):
                if abs(corr[i, j]) >= max_correlation:
                    out.append(
                        f"{self.names[i]} and {self.names[j]} are strongly correlated "
                        f"(correlation {corr[i, j]:+.3f}): the data constrain mainly a "
                        "combination of them, not each one"
                    )
        cond = self.condition_number
        if self.weakest_direction.size and cond > max_condition:
            v = self.weakest_direction
            terms = [
                f"{c:+.2f}·{name}" for c, name in zip(v, self.names, strict=False) if abs(c) >= 0.2
            ]
            out.append(
                f"the fit is ill-conditioned (condition number {cond:.3g} of the scaled "
                f"Jacobian): the data barely change along {' '.join(terms)} "
                "(relative changes of the parameters)"
            )
        for name, value, err, positive in zip(
            self.names, self.values, self.stderr, self.positive, strict=False
        ):
            # relative precision means something only for scale (positive) parameters
            if name in self.at_bound or not positive:
                continue
            if np.isfinite(err) and err > abs(value):
                out.append(
                    f"{name} is not determined by the data: stderr {err:.3g} exceeds "
                    f"|value| {abs(value):.3g}"
                )
        for name in self.at_bound:
            out.append(
                f"{name} ran to its bound: its value is a limit the data push towards, not an "
                "estimate (its stderr is reported as infinite)"
            )
        return out


ResidualFunction = Callable[[np.ndarray], np.ndarray]
_PENALTY = 1e8  # residual returned where the model cannot be evaluated


def _safe(residual_fn: ResidualFunction, n_data: int) -> Callable[[np.ndarray], np.ndarray]:
    """Turn a solver failure or a non-finite model at a trial point into a large finite residual,
    so the trust region shrinks away from it instead of the fit crashing or seeing NaN."""
    big = _PENALTY

    def wrapped(x: np.ndarray) -> np.ndarray:
        try:
            r = np.asarray(residual_fn(x), float)
        except NumericalError:
            return np.full(n_data, big)
        if r.shape != (n_data,):
            raise ValueError(f"residual function returned shape {r.shape}, expected ({n_data},)")
        if not np.all(np.isfinite(r)):
            return np.full(n_data, big)
        return r

    return wrapped


def _jacobian(fn: Callable[[np.ndarray], np.ndarray], x: np.ndarray, steps: np.ndarray, r0):
    """Central differences; one-sided where one side cannot be evaluated (at a bound, or where
    the solver refuses). Returns None when a column cannot be formed at all."""
    cols = []
    for j in range(x.size):
        xp, xm = x.copy(), x.copy()
        xp[j] += steps[j]
        xm[j] -= steps[j]
        rp, rm = fn(xp), fn(xm)
        good_p, good_m = not np.all(rp == _PENALTY), not np.all(rm == _PENALTY)
        if good_p and good_m:
            cols.append((rp - rm) / (2.0 * steps[j]))
        elif good_p:
            cols.append((rp - r0) / steps[j])
        elif good_m:
            cols.append((r0 - rm) / steps[j])
        else:
            return None
    return np.column_stack(cols)


def fit(
    residual_fn: ResidualFunction,
    parameters: Sequence[Parameter],
    n_data: int,
    *,
    errors_known: bool = True,
    max_evaluations: int = 2000,
    xtol: float = 1e-12,
) -> LeastSquaresResult:
    """Minimise Σ r² where ``residual_fn(natural values) -> r`` (length ``n_data``).

    With ``errors_known=False`` (no error bars), the covariance is scaled by χ²/dof, so the
    standard errors reflect the scatter of the residuals."""
    from scipy.optimize import least_squares

    params = list(parameters)
    k = len(params)
    if k == 0:
        raise FitError("nothing to fit: no free parameters")
    if n_data <= k:
        raise FitError(
            f"{n_data} data points cannot determine {k} free parameters "
            f"({', '.join(p.name for p in params)}); at least {k + 1} are needed"
        )

    def to_natural(z: np.ndarray) -> np.ndarray:
        return np.array([p.to_natural(v) for p, v in zip(params, z, strict=False)])

    safe = _safe(residual_fn, n_data)

    def internal(z: np.ndarray) -> np.ndarray:
        return safe(to_natural(z))

    z0 = np.array([p.to_internal(p.start) for p in params])
    lo, hi = map(np.array, zip(*(p.internal_bounds() for p in params), strict=False))
    r0 = internal(z0)
    if np.all(r0 == _PENALTY):
        raise FitError(
            "the model cannot be evaluated at the start values "
            + ", ".join(f"{p.name}={p.start:g}" for p in params)
        )
    sol = least_squares(
        internal,
        z0,
        bounds=(lo, hi),
        method="trf",
        x_scale="jac",
        xtol=xtol,
        ftol=1e-14,
        gtol=1e-14,
        max_nfev=max_evaluations,
    )
    if sol.status == 0:
        raise FitError(
            f"the fit did not converge in {max_evaluations} model evaluations ({sol.message})"
        )
    z = sol.x
    values = to_natural(z)
    r = internal(z)
    if np.all(r == _PENALTY):
        raise FitError("the model cannot be evaluated at the fitted parameters")
    chi2 = float(r @ r)
    span = hi - lo
    at_bound = tuple(
        p.name
        for p, zi, l, h, s in zip(params, z, lo, hi, span, strict=False)
        if (np.isfinite(l) and zi - l <= 1e-6 * max(1.0, abs(l)))
        or (np.isfinite(h) and h - zi <= 1e-6 * max(1.0, abs(h)))
    )
    # central differences in natural units for the covariance (2-point Jacobians from the
    # optimiser are good enough to steer, not to report errors from)
    steps = np.array(
        [
            max(abs(v), 1e-12) * 1e-5 if p.positive else 1e-5 * max(abs(v), 1e-3)
            for p, v in zip(params, values, strict=False)
        ]
    )
    natural = _safe(residual_fn, n_data)
    J = _jacobian(natural, values, steps, r)
    if J is None or not np.all(np.isfinite(J)):
        raise FitError(
            "the model cannot be evaluated near the fitted parameters "
            + ", ".join(f"{p.name}={v:.4g}" for p, v in zip(params, values, strict=False))
        )
    # equilibrate the columns: the singular values then measure identifiability in relative
    # units, independent of the parameters' scales
    norms = np.linalg.norm(J, axis=0)
    if np.any(norms == 0):
        dead = [p.name for p, nrm in zip(params, norms, strict=False) if nrm == 0]
        raise FitError(
            f"the data do not depend on {', '.join(dead)} at all (zero sensitivity); fix "
            "these parameters or add data that constrain them"
        )
    U, s, Vt = np.linalg.svd(J / norms, full_matrices=False)
    if s[-1] <= s[0] * 1e-13:
        cov = np.full((k, k), np.inf)
    else:
        inv = (Vt.T / s**2) @ Vt
        cov = inv / np.outer(norms, norms)
    dof = n_data - k
    if not errors_known:
        cov = cov * (chi2 / dof)
    for name in at_bound:  # a limit, not an estimate: no finite error, no correlations
        i = [p.name for p in params].index(name)
        cov[i, :] = 0.0
        cov[:, i] = 0.0
        cov[i, i] = np.inf
    weakest = Vt[-1] * np.sign(Vt[-1][np.argmax(np.abs(Vt[-1]))])
    return LeastSquaresResult(
        names=tuple(p.name for p in params),
        values=values,
        covariance=cov,
        chi2=chi2,
        n_data=n_data,
        jacobian=J,
        residuals=r,
        n_evaluations=int(sol.nfev) + 2 * k,
        message=str(sol.message),
        at_bound=at_bound,
        scaled_by_residuals=not errors_known,
        singular_values=s,
        weakest_direction=weakest,
        positive=tuple(p.positive for p in params),
    )


def multi_start(
    residual_fn: ResidualFunction,
    starts: Sequence[Sequence[Parameter]],
    n_data: int,
    **kwargs: Any,
) -> LeastSquaresResult:
    """Fit from every start and keep the lowest χ² (the objective need not be convex). The
    record of all starts is kept in ``result.starts``; starts that fail are recorded too."""
    best: LeastSquaresResult | None = None
    record: list[dict[str, Any]] = []
    failures: list[str] = []
    for params in starts:
        entry: dict[str, Any] = {"start": {p.name: p.start for p in params}}
        try:
            res = fit(residual_fn, params, n_data, **kwargs)
        except FitError as exc:
            entry["error"] = str(exc)
            failures.append(str(exc))
            record.append(entry)
            continue
        entry["chi2"] = res.chi2
        entry["values"] = dict(zip(res.names, map(float, res.values), strict=False))
        record.append(entry)
        if best is None or res.chi2 < best.chi2:
            best = res
    if best is None:
        raise FitError("every start failed: " + "; ".join(dict.fromkeys(failures)))
    return replace(best, starts=record)


def propagate(
    fn: Callable[[np.ndarray], float], result, *, rel_step: float = 1e-6
) -> tuple[float, float]:
    """Value and standard error of a derived quantity ``fn(values)`` (delta method);
    ``result`` is anything with ``values`` and ``covariance`` (a fit, an :class:`Estimate`)."""
    x = result.values
    value = float(fn(x))
    grad = np.empty(x.size)
    for j in range(x.size):
        h = rel_step * max(abs(x[j]), 1e-8)
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        try:
            grad[j] = (fn(xp) - fn(xm)) / (2 * h)
        except NumericalError:
            # the model cannot be evaluated next to the best fit (e.g. at the edge of what the
            # solver can represent): the value stands, its error is not determined
            return value, math.inf
    cov = result.covariance
    used = grad != 0
    if np.any(~np.isfinite(cov[np.ix_(used, used)])):
        return value, math.inf
    var = float(grad[used] @ cov[np.ix_(used, used)] @ grad[used])
    return value, math.sqrt(max(var, 0.0))


def information_criteria(chi2: float, n_parameters: int, n_data: int) -> tuple[float, float]:
    """AIC and BIC for Gaussian errors of known size: −2 ln L = χ² + const."""
    return chi2 + 2.0 * n_parameters, chi2 + n_parameters * math.log(n_data)


@dataclass(frozen=True)
class RunsTest:
    """Wald–Wolfowitz runs test of residual signs: too few runs means systematic misfit."""

    runs: int
    expected: float
    z: float
    p_value: float  # one-sided: probability of this few runs or fewer by chance


def runs_test(groups: Sequence[np.ndarray]) -> RunsTest:
    """Runs of residual signs counted within each group (e.g. each field, ordered in y) and
    pooled: expectations and variances add over independent groups."""
    runs = 0
    expected = 0.0
    variance = 0.0
    for r in groups:
        r = np.asarray(r, float)
        r = r[r != 0]
        if r.size == 0:
            continue
        signs = r > 0
        n1, n2 = int(signs.sum()), int((~signs).sum())
        n = n1 + n2
        runs += 1 + int(np.count_nonzero(signs[1:] != signs[:-1]))
        if n1 == 0 or n2 == 0:
            expected += 1.0
            continue
        expected += 2.0 * n1 * n2 / n + 1.0
        if n > 1:
            variance += 2.0 * n1 * n2 * (2.0 * n1 * n2 - n) / (n**2 * (n - 1))
    if variance <= 0:
        return RunsTest(runs, expected, math.nan, math.nan)
    z = (runs - expected) / math.sqrt(variance)
    return RunsTest(runs, expected, z, 0.5 * math.erfc(-z / math.sqrt(2.0)))


def weighted_residual_block(
    name: str, model: np.ndarray, mean: np.ndarray, sigma: np.ndarray
) -> np.ndarray:
    """(model − data)/σ for one field; a helper so models do not repeat the shape checks."""
    if model.shape != mean.shape:
        raise ValueError(f"{name}: model shape {model.shape} != data shape {mean.shape}")
    return (model - mean) / sigma


@dataclass(frozen=True)
class FieldData:
    """The layers of one profile field that a fit uses."""

    name: str
    y: np.ndarray
    mean: np.ndarray
    sigma: np.ndarray  # ones when the fit is unweighted
    n_masked: int  # layers dropped because they hold no data


def field_data(
    profiles,
    name: str,
    *,
    weights: str = "stderr",
    y_min: float | None = None,
    y_max: float | None = None,
) -> FieldData:
    """Valid layers of ``profiles.fields[name]`` (finite mean, count ≠ 0, y_min ≤ y ≤ y_max), their
    standard errors. ``weights='stderr'`` needs a finite, positive error on every such layer and
    says which layers lack one; ``weights='none'`` fits unweighted."""
    if name not in profiles.fields:
        have = ", ".join(sorted(profiles.fields)) or "none"
        raise FitError(f"the profiles have no field {name!r} (fields present: {have})")
    f = profiles.fields[name]
    y = np.asarray(profiles.y, float)
    ok = profiles.valid(name) & np.isfinite(y)
    if y_min is not None:
        ok &= y >= y_min
    if y_max is not None:
        ok &= y <= y_max
    n_masked = int(np.count_nonzero(~profiles.valid(name)))
    mean = np.asarray(f.mean, float)[ok]
    yy = y[ok]
    if weights == "none":
        sigma = np.ones_like(mean)
    elif weights == "stderr":
        sigma = np.asarray(f.stderr, float)[ok]
        bad = ~(np.isfinite(sigma) & (sigma > 0))
        if np.any(bad):
            where = ", ".join(f"{v:g}" for v in yy[bad][:8]) + (" ..." if bad.sum() > 8 else "")
            raise FitError(
                f"field {name!r} has no usable standard error (missing, zero or negative) in "
                f"{int(bad.sum())} layer(s) at y = {where}; a weighted fit needs one per layer. "
                "Set weights = 'none' to fit unweighted (errors then come from the scatter), or "
                "y_max to leave those layers out"
            )
    else:
        raise FitError(f"weights must be 'stderr' or 'none', got {weights!r}")
    return FieldData(name, yy, mean, sigma, n_masked)


@dataclass(frozen=True)
class Estimate:
    """Values and covariance of a parameter vector (what :func:`propagate` needs)."""

    values: np.ndarray
    covariance: np.ndarray


def include_fixed_uncertainty(
    result: LeastSquaresResult,
    value: float,
    sigma: float,
    refit: Callable[[float], np.ndarray],
) -> tuple[LeastSquaresResult, Estimate]:
    """Two-stage error propagation for a parameter held fixed at ``value ± sigma`` (e.g. h from
    the density fit): refit at value ± sigma, g = dθ̂/dvalue, and add g gᵀ σ² to the covariance.

    Returns the result with the enlarged covariance, and the augmented estimate over
    (θ, value) for derived quantities that depend on the fixed parameter too."""
    if not (math.isfinite(sigma) and sigma > 0):
        k = len(result.names)
        cov = np.zeros((k + 1, k + 1))
        cov[:k, :k] = result.covariance
        return result, Estimate(np.append(result.values, value), cov)
    g = (np.asarray(refit(value + sigma)) - np.asarray(refit(value - sigma))) / (2.0 * sigma)
    k = len(result.names)
    cov = np.zeros((k + 1, k + 1))
    with np.errstate(invalid="ignore"):
        cov[:k, :k] = result.covariance + np.outer(g, g) * sigma**2
    cov[:k, k] = cov[k, :k] = g * sigma**2
    cov[k, k] = sigma**2
    for name in result.at_bound:  # keep "a limit, not an estimate"
        i = result.names.index(name)
        cov[i, :] = cov[:, i] = 0.0
        cov[i, i] = np.inf
    return replace(result, covariance=cov[:k, :k].copy()), Estimate(
        np.append(result.values, value), cov
    )


def chi2_p_value(chi2: float, dof: int) -> float:
    """P(χ² ≥ chi2) for ``dof`` degrees of freedom."""
    from scipy.special import gammaincc

    return float(gammaincc(dof / 2.0, chi2 / 2.0)) if dof > 0 else math.nan


def goodness_of_fit_warnings(chi2: float, dof: int, errors_known: bool, what: str) -> list[str]:
    """A warning when a weighted fit does not describe the data within their errors."""
    if not errors_known or dof <= 0:
        return []
    p = chi2_p_value(chi2, dof)
    if chi2 / dof > 2.0 and p < 1e-3:
        return [
            f"{what} does not describe the data within their errors: chi2/dof = "
            f"{chi2 / dof:.3g} (p = {p:.2g}); its parameters are those of the best misfit"
        ]
    return []
