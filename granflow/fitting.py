"""Least squares with honest uncertainties, shared by every model plugin.

A model supplies a function from its natural parameter vector to *whitened* residuals: with a
diagonal data covariance (model − data)/σ, with a full one L⁻¹(model − data) for C = L Lᵀ
(:class:`Whitening`), so that Σ r² is the generalised χ² = (m − d)ᵀ C⁻¹ (m − d).
:func:`fit` minimises it with ``scipy.optimize.least_squares`` (trust-region reflective), in
transformed coordinates where a parameter must stay positive (log), and returns values, the
covariance (JᵀJ)⁻¹ from a central-difference Jacobian at the optimum, χ²/dof and the numbers
needed to judge identifiability (correlations, singular values of the column-equilibrated
Jacobian and its weakest direction).

The rules (``docs/models.md``):

- a weighted fit that the data reject (χ² p-value below :data:`REJECT_P` = 0.01) reports its
  errors scaled by √(χ²/dof): the misfit says the declared errors are too small for this model,
  and unscaled Jacobian errors would then overstate the precision (the unscaled ones are kept
  beside them);
- every parameter gets a status (:func:`parameter_status`): ``determined``, ``at a bound`` (a
  limit the data push towards, not an estimate) or ``undetermined`` (an error that is infinite
  or, for a scale parameter, larger than the value);
- where that status is not ``determined``, :func:`profile_limits` gives one-sided 95 % limits
  from the profile likelihood (Δχ² = 2.71, times the error scale² of a rejected fit);
- a between-layer covariance estimated from n_B time blocks is regularised by
  :func:`regularised_covariance` (shrinkage towards its diagonal, Schäfer & Strimmer 2005).

:func:`multi_start` runs several starts where the objective is not convex. Third-party model
plugins are welcome to use all of it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from granflow.errors import FitError, GranflowError, NumericalError

#: a weighted fit with a χ² p-value below this is rejected: its errors are scaled by √(χ²/dof)
REJECT_P = 0.01
#: Δχ² of a one-sided 95 % limit for one parameter (the 90 % two-sided χ²₁ quantile)
DELTA_CHI2_95_ONE_SIDED = 2.705543454095404


class DataError(GranflowError):
    """Profiles that cannot support the fit asked for: a missing field, no usable layers, fewer
    layers than free parameters. Bad input (exit 2); the commands name the file."""

    exit_code = 2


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


#: the condition number past which the covariance's weakest direction is round-off: the
#: errors of a linear fit, from the central differences and the SVD, against the exact
#: covariance (tests/models/test_fitting.py, docs/models.md) were 2.6e-4 off at 3.4e9, 1.6 %
#: at 3.4e10 and 43 % at 1.9e11
ROUND_OFF_CONDITION = 1e10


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
    #: parameters the residuals do not change with at the optimum (a zero Jacobian column, or
    #: a scale parameter's negligible one: _insensitive): undetermined, with an infinite
    #: stderr and no correlations
    insensitive: tuple[str, ...] = ()
    scaled_by_residuals: bool = False  # errors unknown: covariance scaled by chi2/dof
    error_scale: float = 1.0  # sqrt(chi2/dof) for a rejected weighted fit, else 1
    unscaled_covariance: np.ndarray | None = None  # (JᵀJ)⁻¹ before any χ²/dof scaling
    noise_factor: np.ndarray | None = None  # sd factor for a covariance estimated from blocks
    #: of the column-equilibrated Jacobian, over the parameters not ``insensitive``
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
    def stderr_unscaled(self) -> np.ndarray:
        cov = self.covariance if self.unscaled_covariance is None else self.unscaled_covariance
        return np.sqrt(np.clip(np.diag(cov), 0.0, None))

    @property
    def p_value(self) -> float:
        return chi2_p_value(self.chi2, self.dof)

    @property
    def rejected(self) -> bool:
        """A weighted fit whose χ² the data reject (p < REJECT_P)."""
        return self.error_scale > 1.0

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
                + (
                    f"; at this condition (past {ROUND_OFF_CONDITION:g}) the errors along it "
                    "are not reliable: round-off in the derivatives (docs/models.md)"
                    if cond > ROUND_OFF_CONDITION
                    else ""
                )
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
        for name in self.insensitive:
            out.append(
                f"the fit does not depend on {name} at the fitted point (zero sensitivity, or "
                f"below {NEGLIGIBLE_SENSITIVITY:g} standard errors for an e-fold change): it is "
                "undetermined (its stderr is reported as infinite)"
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
    whitening: Whitening | None = None,
    optimise: bool = True,
) -> LeastSquaresResult:
    """Minimise Σ r² where ``residual_fn(natural values) -> r`` (length ``n_data``).

    With ``errors_known=False`` (no error bars), the covariance is scaled by χ²/dof, so the
    standard errors reflect the scatter of the residuals. With ``whitening`` a full covariance
    estimated from time blocks, the covariance is corrected for that estimate's own noise
    (:func:`covariance_noise_factors`). ``optimise=False`` takes the start values as the
    optimum (found by another method) and only measures the fit there."""
    from scipy.optimize import least_squares

    params = list(parameters)
    k = len(params)
    if k == 0:
        raise FitError("nothing to fit: no free parameters")
    if n_data <= k:
        raise DataError(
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
    if optimise:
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
        z, nfev, message = sol.x, int(sol.nfev), str(sol.message)
    else:
        z, nfev, message = z0, 1, "evaluated at the given optimum"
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
    natural = _safe(residual_fn, n_data)
    J = _jacobian(natural, values, _steps(params, values), r)
    if J is None or not np.all(np.isfinite(J)):
        raise FitError(
            "the model cannot be evaluated near the fitted parameters "
            + ", ".join(f"{p.name}={v:.4g}" for p, v in zip(params, values, strict=False))
        )
    norms = np.linalg.norm(J, axis=0)
    if np.any(norms == 0):
        _refuse_parameters_dead_everywhere(natural, params, norms == 0)
    dead = _insensitive(norms, params, values)
    if dead.all():
        raise FitError(
            "the data depend on none of the parameters at the fitted point (zero sensitivity "
            f"to {', '.join(p.name for p in params)}); fix some or add data that constrain them"
        )
    cov, noise, s, weakest = _covariance(J, norms, whitening, dead)
    insensitive = tuple(p.name for p, d in zip(params, dead, strict=True) if d)
    for name in at_bound:  # a limit, not an estimate: no finite error, no correlations
        i = [p.name for p in params].index(name)
        cov[i, :] = 0.0
        cov[:, i] = 0.0
        cov[i, i] = np.inf
    unscaled = cov.copy()
    scale = 1.0
    dof = n_data - k
    if not errors_known:
        cov = cov * (chi2 / dof)
    elif chi2_p_value(chi2, dof) < REJECT_P:
        scale = math.sqrt(chi2 / dof)
        cov = cov * (chi2 / dof)
    return LeastSquaresResult(
        names=tuple(p.name for p in params),
        values=values,
        covariance=cov,
        chi2=chi2,
        n_data=n_data,
        jacobian=J,
        residuals=r,
        n_evaluations=nfev + 2 * k,
        message=message,
        at_bound=at_bound,
        insensitive=insensitive,
        scaled_by_residuals=not errors_known,
        error_scale=scale,
        unscaled_covariance=unscaled,
        noise_factor=noise,
        singular_values=s,
        weakest_direction=weakest,
        positive=tuple(p.positive for p in params),
    )


def _steps(params: Sequence[Parameter], values: np.ndarray) -> np.ndarray:
    """Central-difference steps in natural units for the covariance (2-point Jacobians from
    the optimiser are good enough to steer, not to report errors from)."""
    return np.array(
        [
            max(abs(v), 1e-12) * 1e-5 if p.positive else 1e-5 * max(abs(v), 1e-3)
            for p, v in zip(params, values, strict=False)
        ]
    )


def _refuse_parameters_dead_everywhere(natural, params: Sequence[Parameter], dead_at_optimum):
    """A FitError for parameters the residuals depend on neither at the optimum
    (``dead_at_optimum``: a zero Jacobian column there) nor at their start values: the model
    does not use them, and fixing them is the user's call. One the fit ran into a region where
    it no longer matters (dead at the optimum only) is a property of the data, reported as
    undetermined (:func:`_insensitive`)."""
    start = np.array([p.start for p in params])
    J0 = _jacobian(natural, start, _steps(params, start), natural(start))
    if J0 is None:
        return  # not evaluable around the start: no evidence that the model ignores them
    dead = dead_at_optimum & (np.linalg.norm(J0, axis=0) == 0)
    if dead.any():
        names = [p.name for p, d in zip(params, dead, strict=True) if d]
        raise FitError(
            f"the data do not depend on {', '.join(names)} at all (zero sensitivity); fix "
            "these parameters or add data that constrain them"
        )


#: a scale parameter whose relative change by 1 (×e) moves the whitened residuals by less than
#: this (in norm: Δχ² < 1e-12) has no effect on the fit: :func:`_insensitive`
NEGLIGIBLE_SENSITIVITY = 1e-6


def _insensitive(norms: np.ndarray, params: Sequence[Parameter], values: np.ndarray) -> np.ndarray:
    """Which parameters the fit does not depend on at the optimum, from the Jacobian's column
    ``norms`` there: an exactly zero column, or for a scale (positive) parameter one whose
    e-fold change moves the whitened residuals by less than NEGLIGIBLE_SENSITIVITY.

    Both arise where the fit has run a parameter into a limit in which it no longer matters (a
    viscosity run up until the shear it sets is below the data's errors, then below round-off).
    Along such a flat direction the optimiser stops wherever its tolerances say, and the last
    bits of the model decide whether the column there is zero or merely tiny; the threshold
    gives both the same verdict, and keeps the tiny column's correlations out of the others'
    errors. Relative sensitivity means something only for scale parameters, so any other
    parameter must be exactly dead to count."""
    relative = np.array(
        [
            n * abs(v) if p.positive else math.inf
            for p, n, v in zip(params, norms, values, strict=True)
        ]
    )
    return (norms == 0) | (relative < NEGLIGIBLE_SENSITIVITY)


def _covariance(J: np.ndarray, norms: np.ndarray, whitening: Whitening | None, dead: np.ndarray):
    """(covariance, noise factors or None, singular values, weakest direction) from the
    Jacobian at the optimum and its column ``norms``, with the parameters ``dead``
    (:func:`_insensitive`) undetermined: an infinite variance and no correlations. The others'
    covariance, the singular values and the weakest direction (0 for the dead) come from the
    other columns, so the condition number measures what the data do constrain, and the dead
    parameters have their own warning. At least one parameter must be live (``fit`` checks)."""
    k = J.shape[1]
    live = ~dead
    # equilibrate the columns: the singular values then measure identifiability in relative
    # units, independent of the parameters' scales
    Jl = J if live.all() else J[:, live]  # not a copy when all live: the same bits as before
    nl = norms[live]
    _, s, Vt = np.linalg.svd(Jl / nl, full_matrices=False)
    if s[-1] <= s[0] * 1e-13:
        cov_live = np.full((s.size, s.size), np.inf)
    else:
        cov_live = ((Vt.T / s**2) @ Vt) / np.outer(nl, nl)
    noise = None
    if whitening is not None and whitening.kind == "full" and whitening.n_blocks > 0:
        if np.all(np.isfinite(cov_live)):
            noise_live = np.sqrt(covariance_noise_factors(Jl, whitening))
            cov_live = cov_live * np.outer(noise_live, noise_live)
            noise = np.ones(k)
            noise[live] = noise_live
    cov = np.zeros((k, k))
    cov[np.ix_(live, live)] = cov_live
    undetermined = np.flatnonzero(dead)
    cov[undetermined, undetermined] = np.inf  # their diagonal; no correlations
    weakest = np.zeros(k)
    weakest[live] = Vt[-1] * np.sign(Vt[-1][np.argmax(np.abs(Vt[-1]))])
    return cov, noise, s, weakest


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
    fn: Callable[[np.ndarray], float], result, *, rel_step: float = 1e-6, unscaled: bool = False
) -> tuple[float, float]:
    """Value and standard error of a derived quantity ``fn(values)`` (delta method);
    ``result`` is anything with ``values`` and ``covariance`` (a fit, an :class:`Estimate`).
    ``unscaled=True`` propagates the covariance before any χ²/dof scaling."""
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
    if unscaled and getattr(result, "unscaled_covariance", None) is not None:
        cov = result.unscaled_covariance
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


@dataclass(frozen=True)
class FieldData:
    """The layers of one profile field that a fit uses."""

    name: str
    y: np.ndarray
    mean: np.ndarray
    sigma: np.ndarray  # ones when the fit is unweighted
    n_masked: int  # layers dropped because they hold no data
    layers: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # indices into y
    dropped: tuple[float, ...] = ()  # y of layers left out for want of a usable error

    def warnings(self) -> list[str]:
        if not self.dropped:
            return []
        where = ", ".join(f"{v:g}" for v in self.dropped[:8]) + (
            " ..." if len(self.dropped) > 8 else ""
        )
        return [
            f"field {self.name!r}: {len(self.dropped)} layer(s) at y = {where} have no usable "
            "standard error (missing, zero or negative) and are left out of the fit"
        ]


def field_data(
    profiles,
    name: str,
    *,
    weights: str = "stderr",
    y_min: float | None = None,
    y_max: float | None = None,
) -> FieldData:
    """Valid layers of ``profiles.fields[name]`` (finite mean, count ≠ 0, y_min ≤ y ≤ y_max) and
    their standard errors. ``weights='stderr'`` leaves out layers without a finite, positive
    error (naming them in :meth:`FieldData.warnings`); ``weights='none'`` fits unweighted."""
    if name not in profiles.fields:
        have = ", ".join(sorted(profiles.fields)) or "none"
        raise DataError(f"the profiles have no field {name!r} (fields present: {have})")
    f = profiles.fields[name]
    y = np.asarray(profiles.y, float)
    ok = profiles.valid(name) & np.isfinite(y)
    if y_min is not None:
        ok &= y >= y_min
    if y_max is not None:
        ok &= y <= y_max
    n_masked = int(np.count_nonzero(~profiles.valid(name)))
    dropped: tuple[float, ...] = ()
    if weights == "stderr":
        sigma_all = np.asarray(f.stderr, float)
        bad = ok & ~(np.isfinite(sigma_all) & (sigma_all > 0))
        dropped = tuple(float(v) for v in y[bad])
        ok &= ~bad
    elif weights != "none":
        raise FitError(f"weights must be 'stderr' or 'none', got {weights!r}")
    layers = np.flatnonzero(ok)
    mean = np.asarray(f.mean, float)[layers]
    sigma = np.ones_like(mean) if weights == "none" else np.asarray(f.stderr, float)[layers]
    return FieldData(name, y[layers], mean, sigma, n_masked, layers, dropped)


#: the between-layer covariance is used only with at least this many time blocks
MIN_BLOCKS = 4


def regularised_covariance(sample: np.ndarray, n_blocks: int) -> tuple[np.ndarray, float]:
    """Shrink a sample covariance from ``n_blocks`` time blocks towards its own diagonal.

    C = D^½ [(1 − λ) R + λ I] D^½ with R the sample correlation and the intensity λ of
    Schäfer & Strimmer (2005, target "D"): λ = Σ_{i≠j} Var(r_ij) / Σ_{i≠j} r_ij², clipped to
    [0, 1], with Var(r_ij) ≈ (1 − r_ij²)² / (n_B − 1) (normal data). λ → 0 when the blocks are
    many and the correlations strong; λ → 1 (independent layers) when the correlations are
    within their own noise. The result is positive definite for λ > 0, and the variances are
    untouched. Returns (C, λ)."""
    sample = np.asarray(sample, float)
    d = np.sqrt(np.diag(sample))
    R = sample / np.outer(d, d)
    off = ~np.eye(R.shape[0], dtype=bool)
    r = R[off]
    if r.size == 0 or n_blocks < 2:
        return np.diag(d**2), 1.0
    var = (1.0 - r**2) ** 2 / (n_blocks - 1)
    total = float(np.sum(r**2))
    lam = 1.0 if total <= 0 else float(np.clip(np.sum(var) / total, 0.0, 1.0))
    shrunk = (1.0 - lam) * R + lam * np.eye(R.shape[0])
    # round-off can leave the smallest eigenvalue of a λ = 0 sample matrix at -1e-17
    return shrunk * np.outer(d, d), lam


@dataclass(frozen=True)
class Whitening:
    """How a fit turns model − data into independent unit-variance residuals."""

    kind: str  # "diagonal" or "full"
    factor: np.ndarray  # lower Cholesky factor L of C (full), or σ (diagonal)
    shrinkage: float = 1.0  # λ of regularised_covariance (1: diagonal)
    n_blocks: int = 0
    note: str = ""

    def __post_init__(self) -> None:
        if self.kind == "full":
            # fits are a few dozen rows: an explicit L⁻¹ (well conditioned after shrinkage) is
            # one small matrix product per evaluation, far cheaper than a triangular solve call
            object.__setattr__(self, "_inverse", np.linalg.inv(self.factor))

    def __call__(self, difference: np.ndarray) -> np.ndarray:
        """L⁻¹ d for a vector or for each column of a matrix (rows: the data points)."""
        d = np.asarray(difference, float)
        if self.kind == "diagonal":
            return d / self.factor.reshape((-1,) + (1,) * (d.ndim - 1))
        return self._inverse @ d

    @property
    def covariance(self) -> np.ndarray:
        if self.kind == "diagonal":
            return np.diag(self.factor**2)
        return self.factor @ self.factor.T


#: Wishart draws of the covariance-noise correction (fixed seed: the same numbers everywhere)
NOISE_SAMPLES = 200


def covariance_noise_factors(jacobian: np.ndarray, white: Whitening) -> np.ndarray:
    """Variance factors per parameter for a fit whose weights come from a covariance estimated
    from ``white.n_blocks`` time blocks (regularised as the data's).

    Such weights are noisy: the generalised least-squares estimate then varies more than the
    (JᵀĈ⁻¹J)⁻¹ it reports (Dodelson & Schneider 2013 for the unregularised case). A
    parametric bootstrap measures by how much: with the estimate C* as the truth, draw
    ``NOISE_SAMPLES`` sample covariances of n_B blocks, regularise each, and compare the
    estimator's actual variance A_k C* A_kᵀ (A_k the weighted least-squares map with those
    weights) with the variance it would report, both averaged over the draws. ``jacobian`` is
    the whitened one; the factor is the ratio of the diagonals (≥ 1 in practice; → 1 for many
    blocks)."""
    L = white.factor
    X = L @ jacobian  # the unwhitened design
    # equilibrated columns: the factors (ratios per parameter) do not depend on the columns'
    # scales, and the normal matrices of the draws stay invertible where the scales differ by
    # many decades (a tiny LAMMPS flow made them singular to working precision)
    norms = np.linalg.norm(X, axis=0)
    X = X / np.where(norms > 0, norms, 1.0)
    n, nb = white.covariance.shape[0], white.n_blocks
    if nb < 3 or n / nb < 1e-3:  # so many blocks that the estimate's noise is negligible
        return np.ones(X.shape[1])
    rng = np.random.default_rng(0)
    # the draws in chunks (memory), each: (k, n_B, n) blocks, their sample covariances,
    # shrunk as the data's
    chunk = max(1, min(NOISE_SAMPLES, int(2e6 // (nb * n))))
    true_var = np.zeros(X.shape[1])
    reported = np.zeros(X.shape[1])
    done = 0
    while done < NOISE_SAMPLES:
        k = min(chunk, NOISE_SAMPLES - done)
        t, r = _noise_chunk(rng.standard_normal((k, nb, n)) @ L.T, X, L, nb)
        true_var += t
        reported += r
        done += k
    return np.maximum(true_var / reported, 1.0)


def _noise_chunk(draws: np.ndarray, X: np.ndarray, L: np.ndarray, nb: int):
    """Σ over the draws of the estimator's actual and reported variances (``L``: the data
    covariance's factor, C = L Lᵀ).

    Each draw's estimator is computed in that draw's whitened coordinates, from an SVD of its
    whitened design: A = (XᵀWX)⁻¹XᵀW = V S⁻¹ Uᵀ G⁻¹ with W = G⁻ᵀG⁻¹. Forming and inverting
    XᵀWX instead squares the design's condition number: for a degenerate fit (10⁹, the
    micropolar fit's α–β valley) that is 10¹⁸, and the factors were round-off, which moved
    with the BLAS's thread count (docs/performance.md, "The fits' BLAS threads")."""
    n = L.shape[0]
    draws = draws - draws.mean(axis=1, keepdims=True)
    samples = np.swapaxes(draws, 1, 2) @ draws / (nb - 1)
    d = np.sqrt(np.diagonal(samples, axis1=1, axis2=2))
    R = samples / (d[:, :, None] * d[:, None, :])
    off = ~np.eye(n, dtype=bool)
    r = R[:, off]
    lam = np.clip(((1 - r**2) ** 2).sum(axis=1) / (nb - 1) / np.maximum((r**2).sum(axis=1), 1e-300),
                  0.0, 1.0)  # fmt: skip
    shrunk = (1 - lam)[:, None, None] * R + lam[:, None, None] * np.eye(n)
    shrunk *= d[:, :, None] * d[:, None, :]
    root = _inverse_roots(shrunk)  # G⁻¹ of each draw's weights
    U, s, Vt = np.linalg.svd(root @ X, full_matrices=False)
    inv_s = _pseudo_inverse(s)
    VS = np.swapaxes(Vt, 1, 2) * inv_s[:, None, :]  # V S⁻¹, (K, p, p)
    A_L = VS @ (np.swapaxes(U, 1, 2) @ (root @ L))  # A L: its squares sum to diag(A C Aᵀ)
    true_var = (A_L**2).sum(axis=(0, 2))
    reported = (VS**2).sum(axis=(0, 2))  # diag((XᵀWX)⁻¹) = diag(V S⁻² Vᵀ)
    return true_var, reported


def _inverse_roots(a: np.ndarray) -> np.ndarray:
    """G⁻¹ for each symmetric positive matrix of a stack, a = G Gᵀ (Cholesky); where one of
    the draws is singular (a draw is a resampled weighting: one degenerate draw must not end
    the fit), the pseudo-inverse root Λ^(-1/2) Qᵀ of every draw (a = Q Λ Qᵀ)."""
    try:
        return np.linalg.inv(np.linalg.cholesky(a))
    except np.linalg.LinAlgError:
        w, Q = np.linalg.eigh(a)
        return np.sqrt(_pseudo_inverse(w))[:, :, None] * np.swapaxes(Q, 1, 2)


def _pseudo_inverse(s: np.ndarray) -> np.ndarray:
    """1/s for each row of singular values (or eigenvalues of a positive matrix), 0 where one
    is below the row's largest times the working precision times the size (the rank cutoff
    of numpy's ``matrix_rank``)."""
    cutoff = s.max(axis=-1, keepdims=True) * np.finfo(float).eps * max(s.shape[-1], 1)
    return np.where(s > cutoff, 1.0 / np.where(s > cutoff, s, 1.0), 0.0)


def whitening(profiles, fields: Sequence[FieldData], mode: str = "full") -> Whitening:
    """The data covariance of the stacked fields of a fit: the profile's between-layer
    covariance (``mode='full'``, regularised) where the profile has one for every field, else
    the diagonal σ², with a note saying why."""
    sigma = np.concatenate([f.sigma for f in fields]) if fields else np.zeros(0)
    cov = getattr(profiles, "covariance", None)
    names = [f.name for f in fields]
    if mode == "diagonal":
        return Whitening("diagonal", sigma, note="diagonal covariance (as asked)")
    if cov is None:
        return Whitening(
            "diagonal",
            sigma,
            note="the profiles carry no between-layer covariance (e.g. CSV input): the fit "
            "treats the layers as independent, which overstates its precision where the "
            "noise is collective",
        )
    missing = [n for n in names if n not in cov.fields]
    if missing:
        return Whitening(
            "diagonal",
            sigma,
            note=f"no between-layer covariance for {', '.join(missing)}: layers independent",
        )
    if cov.n_blocks < MIN_BLOCKS:
        return Whitening(
            "diagonal",
            sigma,
            note=f"the covariance rests on {cov.n_blocks} time blocks (< {MIN_BLOCKS}): "
            "layers independent",
        )
    sample = cov.select([(f.name, f.layers) for f in fields])
    if not np.all(np.isfinite(sample)):
        return Whitening("diagonal", sigma, note="the covariance has gaps: layers independent")
    # the fit's own σ (equal to the profile's stderr) on the diagonal
    d = np.sqrt(np.diag(sample))
    sample = sample / np.outer(d, d) * np.outer(sigma, sigma)
    C, lam = regularised_covariance(sample, cov.n_blocks)
    try:
        factor = np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        return Whitening("diagonal", sigma, note="the covariance is not positive definite")
    return Whitening(
        "full",
        factor,
        shrinkage=lam,
        n_blocks=cov.n_blocks,
        note=f"full between-layer covariance from {cov.n_blocks} time blocks, shrunk towards "
        f"the diagonal with lambda = {lam:.2f}",
    )


@dataclass(frozen=True)
class Estimate:
    """Values and covariance of a parameter vector (what :func:`propagate` needs)."""

    values: np.ndarray
    covariance: np.ndarray
    unscaled_covariance: np.ndarray | None = None


def include_fixed_uncertainty(
    result: LeastSquaresResult,
    value: float,
    sigma: float,
    refit: Callable[[float], np.ndarray],
    *,
    sigma_unscaled: float | None = None,
) -> tuple[LeastSquaresResult, Estimate]:
    """Two-stage error propagation for a parameter held fixed at ``value ± sigma`` (e.g. h from
    the density fit): refit at value ± sigma, g = dθ̂/dvalue, and add g gᵀ σ² to the covariance
    (and g gᵀ σ_u² to the unscaled one, σ_u = ``sigma_unscaled``, the fixed parameter's own
    unscaled error; σ by default).

    Returns the result with the enlarged covariance, and the augmented estimate over
    (θ, value) for derived quantities that depend on the fixed parameter too."""
    k = len(result.names)
    raw = result.covariance if result.unscaled_covariance is None else result.unscaled_covariance
    if not (math.isfinite(sigma) and sigma > 0):
        pad = [np.pad(c, (0, 1)) for c in (result.covariance, raw)]
        return result, Estimate(np.append(result.values, value), pad[0], pad[1])
    g = (np.asarray(refit(value + sigma)) - np.asarray(refit(value - sigma))) / (2.0 * sigma)
    s_raw = sigma if sigma_unscaled is None or not math.isfinite(sigma_unscaled) else sigma_unscaled
    out = []
    for base, sd in ((result.covariance, sigma), (raw, s_raw)):
        cov = np.zeros((k + 1, k + 1))
        with np.errstate(invalid="ignore"):
            cov[:k, :k] = base + np.outer(g, g) * sd**2
        cov[:k, k] = cov[k, :k] = g * sd**2
        cov[k, k] = sd**2
        for name in result.at_bound:  # keep "a limit, not an estimate"
            i = result.names.index(name)
            cov[i, :] = cov[:, i] = 0.0
            cov[i, i] = np.inf
        out.append(cov)
    return replace(
        result, covariance=out[0][:k, :k].copy(), unscaled_covariance=out[1][:k, :k].copy()
    ), Estimate(np.append(result.values, value), out[0], out[1])


def chi2_p_value(chi2: float, dof: int) -> float:
    """P(χ² ≥ chi2) for ``dof`` degrees of freedom."""
    from scipy.special import gammaincc

    return float(gammaincc(dof / 2.0, chi2 / 2.0)) if dof > 0 else math.nan


def goodness_of_fit_warnings(
    chi2: float, dof: int, errors_known: bool, what: str, *, scaled: bool | None = None
) -> list[str]:
    """A warning when a weighted fit does not describe the data within their errors
    (p < REJECT_P), saying that its errors are scaled."""
    if not errors_known or dof <= 0:
        return []
    p = chi2_p_value(chi2, dof)
    if p < REJECT_P:
        scaled = True if scaled is None else scaled
        tail = (
            f"; its errors are scaled by sqrt(chi2/dof) = {math.sqrt(chi2 / dof):.3g} (the "
            "unscaled ones are given beside them)"
            if scaled
            else ""
        )
        return [
            f"{what} does not describe the data within their errors: chi2/dof = "
            f"{chi2 / dof:.3g} (p = {p:.2g}); its parameters are those of the best misfit" + tail
        ]
    return []


#: parameter statuses (docs/models.md)
DETERMINED, AT_BOUND, UNDETERMINED, FIXED = "determined", "at a bound", "undetermined", "fixed"


def parameter_status(value: float, stderr: float, *, positive: bool, at_bound: bool) -> str:
    """``at a bound``, ``undetermined`` (no finite error; for a scale parameter also an error
    larger than the value) or ``determined``."""
    if at_bound:
        return AT_BOUND
    if not (math.isfinite(value) and math.isfinite(stderr)):
        return UNDETERMINED
    if positive and stderr > abs(value):
        return UNDETERMINED
    return DETERMINED


def profile_limits(
    chi2_at: Callable[[float], float],
    x_best: float,
    chi2_best: float,
    *,
    threshold: float,
    lower: float,
    upper: float,
    step: float = 0.5,
) -> tuple[float | None, float | None]:
    """Where the profile χ² ``chi2_at(x)`` (the other parameters re-optimised at each x) rises
    by ``threshold`` above ``chi2_best``, below and above ``x_best`` within [lower, upper]
    (x is the coordinate the parameter is searched in, e.g. log α). A side on which χ² never
    rises that far before the bound gives None: the data set no limit there. So does a side
    where the model cannot be evaluated (``chi2_at`` returns inf or raises NumericalError)
    before χ² has risen that far."""
    from scipy.optimize import brentq

    memo: dict[float, float] = {}

    def excess(x: float) -> float:
        # memoised: a profile that follows the valley depends on where it was evaluated
        # before, and brentq must see the same value at its bracket ends as the bracketing did
        x = float(x)
        if x not in memo:
            try:
                c = float(chi2_at(x))
            except NumericalError:
                c = math.inf
            # an unevaluable point is excluded: a large finite value keeps brentq's bracket
            memo[x] = (c if math.isfinite(c) else 1e300) - chi2_best - threshold
        return memo[x]

    out: list[float | None] = []
    if excess(x_best) >= 0:  # the profile does not reach the best fit here: no honest limit
        return None, None
    for direction, bound in ((-1.0, lower), (1.0, upper)):
        inner, d = x_best, step
        found = None
        while (bound - inner) * direction > 1e-12:
            outer = min(inner + d, bound) if direction > 0 else max(inner - d, bound)
            if excess(outer) >= 1e299:  # cannot be evaluated there: no limit can be told
                break
            if excess(outer) >= 0:
                a, b = sorted((inner, outer))
                if excess(a) * excess(b) < 0:
                    found = float(brentq(excess, a, b, xtol=1e-4))
                else:
                    found = outer
                break
            inner, d = outer, d * 2.0
        out.append(found)
    return out[0], out[1]
