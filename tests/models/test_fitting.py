"""granflow.fitting against cases with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from granflow.fitting import (
    DELTA_CHI2_95_ONE_SIDED,
    DataError,
    FitError,
    Parameter,
    Whitening,
    fit,
    include_fixed_uncertainty,
    information_criteria,
    multi_start,
    profile_limits,
    propagate,
    regularised_covariance,
    runs_test,
)


@settings(max_examples=30, deadline=None)
@given(
    a=st.floats(-5, 5),
    b=st.floats(-5, 5),
    n=st.integers(4, 30),
    seed=st.integers(0, 2**31),
)
@example(a=0.0, b=0.0, n=4, seed=155)  # 1.5e-8 off: over the old 1e-8 tolerance
def test_straight_line_matches_the_closed_form(a, b, n, seed):
    """Weighted linear regression: values and covariance (XᵀWX)⁻¹ are known exactly."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0, 1, n)
    sigma = rng.uniform(0.1, 1.0, n)
    y = a + b * x + rng.normal(size=n) * sigma
    res = fit(
        lambda p: (p[0] + p[1] * x - y) / sigma, [Parameter("a", 0.0), Parameter("b", 0.0)], n
    )
    X = np.column_stack([np.ones(n), x]) / sigma[:, None]
    cov = np.linalg.inv(X.T @ X)
    coef = cov @ X.T @ (y / sigma)
    # least_squares steers with 2-point finite-difference Jacobians (relative error ~sqrt(eps),
    # 1.5e-8), so its minimum sits that far from the exact one, times the residuals' size:
    # with 4 points and no trend a value came out 1.5e-8 off
    assert res.values == pytest.approx(coef, abs=1e-7 * (1 + np.abs(coef).max()))
    assert res.unscaled_covariance == pytest.approx(cov, rel=1e-5, abs=1e-12)
    # a fit the data reject (p < 0.01) reports the covariance scaled by chi2/dof
    scale = res.chi2 / res.dof if res.p_value < 0.01 else 1.0
    assert res.covariance == pytest.approx(cov * scale, rel=1e-5, abs=1e-12)
    assert res.dof == n - 2


def test_positive_parameter_stays_positive_and_errors_are_natural_units():
    x = np.linspace(0, 3, 20)
    y = 2.0 * np.exp(-x / 0.7)
    res = fit(
        lambda p: (p[0] * np.exp(-x / p[1]) - y) / 0.01,
        [Parameter("A", 1.0, positive=True), Parameter("L", 5.0, positive=True)],
        x.size,
    )
    assert res.value("A") == pytest.approx(2.0, rel=1e-9)
    assert res.value("L") == pytest.approx(0.7, rel=1e-9)
    # linearised error of L against a direct numerical Jacobian
    J = np.column_stack([np.exp(-x / 0.7), 2.0 * x / 0.7**2 * np.exp(-x / 0.7)]) / 0.01
    assert res.covariance == pytest.approx(np.linalg.inv(J.T @ J), rel=1e-4)


def test_unweighted_fit_scales_errors_by_the_scatter():
    rng = np.random.default_rng(1)
    x = np.linspace(0, 1, 200)
    y = 1 + 2 * x + rng.normal(size=x.size) * 0.3
    res = fit(
        lambda p: p[0] + p[1] * x - y,
        [Parameter("a", 0), Parameter("b", 0)],
        x.size,
        errors_known=False,
    )
    X = np.column_stack([np.ones_like(x), x])
    expected = np.sqrt(np.diag(np.linalg.inv(X.T @ X)) * 0.3**2)
    assert res.stderr == pytest.approx(expected, rel=0.15)


def test_too_few_data_and_dead_parameters_are_errors():
    with pytest.raises(DataError, match="at least 3"):
        fit(lambda p: np.zeros(2), [Parameter("a", 0), Parameter("b", 0)], 2)
    x = np.linspace(0, 1, 10)
    with pytest.raises(FitError, match="do not depend on b"):
        fit(lambda p: p[0] - x, [Parameter("a", 0), Parameter("b", 1.0)], 10)


@pytest.mark.parametrize("b_start", [0.2, 0.5, 0.9])
def test_a_parameter_run_out_of_its_effect_is_undetermined_not_an_error(b_start):
    """y = a + min(b, 1)·x with data of slope 3: the fit runs b past 1, where the model no
    longer changes with it (a zero Jacobian column at the optimum, not at the start). b is
    then undetermined, and a is the least-squares value with the slope held at 1 (closed
    form: the mean of y − x)."""
    x = np.linspace(0, 1, 12)
    y = 0.3 + 3.0 * x + 0.01 * np.cos(7 * x)
    res = fit(
        lambda p: (p[0] + min(p[1], 1.0) * x - y) / 0.1,
        [Parameter("a", 0.0), Parameter("b", b_start)],
        x.size,
    )
    assert res.value("b") > 1.0
    assert res.insensitive == ("b",)
    assert math.isinf(res.error("b")) and res.correlation[0, 1] == 0.0
    # to the optimiser's tolerance: it steers with 2-point Jacobians (~1.5e-8 relative) on
    # residuals of up to 20 sigma here
    assert res.value("a") == pytest.approx(np.mean(y - x), abs=1e-6)
    # the error of a is that of a mean of 12 points of sigma 0.1 (scaled: the data reject the
    # fit, so the error carries sqrt(chi2/dof))
    assert res.stderr_unscaled[0] == pytest.approx(0.1 / math.sqrt(12), rel=1e-6)
    warnings = res.identifiability_warnings()
    assert any("does not depend on b at the fitted point" in w for w in warnings)


def test_degenerate_pair_is_reported():
    x = np.linspace(0, 1, 20)
    # only a*b matters: the data cannot separate a from b
    res = fit(
        lambda p: (p[0] * p[1] * x - 2 * x) / 0.01,
        [Parameter("a", 1.0, positive=True), Parameter("b", 1.5, positive=True)],
        20,
    )
    text = " ".join(res.identifiability_warnings())
    assert "ill-conditioned" in text or "correlated" in text


def test_bound_is_reported_as_a_limit():
    x = np.linspace(0, 1, 10)
    res = fit(
        lambda p: (p[0] - (-1.0 + 0 * x)) / 0.1,
        [Parameter("a", 1.0, positive=True, lower=1e-6, upper=1e6)],
        10,
    )
    assert res.at_bound == ("a",)
    assert math.isinf(res.stderr[0])
    assert any("ran to its bound" in w for w in res.identifiability_warnings())


def test_solver_failure_at_trial_points_does_not_crash_or_give_nan():
    from granflow.errors import NumericalError

    x = np.linspace(0, 1, 10)

    def model(p):
        if p[0] > 3:
            raise NumericalError("refused")
        return (p[0] * x - 2.5 * x) / 0.1

    res = fit(model, [Parameter("a", 1.0)], 10)
    assert res.value("a") == pytest.approx(2.5, rel=1e-8)


def test_multi_start_keeps_the_best_and_records_all():
    x = np.linspace(-2, 2, 40)
    y = np.cos(3 * x)  # local minima in the frequency

    def resid(p):
        return (np.cos(p[0] * x) - y) / 0.1

    res = multi_start(resid, [[Parameter("w", s)] for s in (0.5, 1.5, 2.9)], x.size)
    assert res.value("w") == pytest.approx(3.0, rel=1e-8)
    assert len(res.starts) == 3


def test_propagate_and_fixed_parameter_uncertainty():
    x = np.linspace(0, 1, 50)
    res = fit(
        lambda p: (p[0] + p[1] * x - (1 + 2 * x)) / 0.1, [Parameter("a", 0), Parameter("b", 0)], 50
    )
    v, e = propagate(lambda p: p[0] + p[1], res)
    c = res.covariance
    assert v == pytest.approx(3.0) and e == pytest.approx(math.sqrt(c.sum()), rel=1e-6)
    # a model y = a + b x + k with k fixed at 0.5 +- 0.2: a absorbs k, so var(a) grows by 0.04
    res2, aug = include_fixed_uncertainty(res, 0.5, 0.2, lambda k: np.array([1.0 - (k - 0.5), 2.0]))
    assert res2.covariance[0, 0] == pytest.approx(c[0, 0] + 0.04)
    assert aug.covariance[0, 2] == pytest.approx(-0.04)


def test_information_criteria_and_runs():
    aic, bic = information_criteria(10.0, 3, 100)
    assert aic == 16.0 and bic == pytest.approx(10 + 3 * math.log(100))
    alternating = np.array([1, -1] * 10, float)
    blocks = np.array([1] * 10 + [-1] * 10, float)
    assert runs_test([alternating]).runs == 20
    r = runs_test([blocks])
    assert r.runs == 2 and r.expected == pytest.approx(11.0) and r.p_value < 1e-4
    pooled = runs_test([blocks[:10], blocks[10:]])  # one-signed groups: no information
    assert math.isnan(pooled.z)


def test_rejected_fit_reports_errors_scaled_by_the_misfit():
    """A straight line through data whose errors are declared 10x too small: p < 0.01, so the
    errors are the Jacobian ones times sqrt(chi2/dof); the unscaled ones are kept."""
    rng = np.random.default_rng(2)
    x = np.linspace(0, 1, 40)
    y = 1 + 2 * x + rng.normal(size=x.size) * 0.3
    honest = fit(lambda p: (p[0] + p[1] * x - y) / 0.3, [Parameter("a", 0), Parameter("b", 0)], 40)
    small = fit(lambda p: (p[0] + p[1] * x - y) / 0.03, [Parameter("a", 0), Parameter("b", 0)], 40)
    assert not honest.rejected and honest.error_scale == 1.0
    assert small.rejected and small.p_value < 0.01
    assert small.error_scale == pytest.approx(math.sqrt(small.chi2 / small.dof))
    assert small.stderr == pytest.approx(honest.stderr * math.sqrt(honest.chi2 / honest.dof))
    assert small.stderr_unscaled == pytest.approx(honest.stderr / 10)


def test_shrinkage_goes_to_the_diagonal_for_noise_and_keeps_strong_correlations():
    rng = np.random.default_rng(3)
    L, n = 12, 40
    white = np.cov(rng.normal(size=(n, L)), rowvar=False)
    C, lam = regularised_covariance(white, n)
    assert lam > 0.7  # sample correlations of white noise are within their own noise
    assert np.diag(C) == pytest.approx(np.diag(white))
    i = np.arange(L)
    true = 0.9 ** np.abs(i[:, None] - i[None, :])
    chol = np.linalg.cholesky(true)
    sample = np.cov(rng.normal(size=(2000, L)) @ chol.T, rowvar=False)
    C, lam = regularised_covariance(sample, 2000)
    assert lam < 0.05
    assert np.all(np.linalg.eigvalsh(C) > 0)
    few = np.cov(rng.normal(size=(5, L)) @ chol.T, rowvar=False)  # rank 4: singular
    C, lam = regularised_covariance(few, 5)
    assert lam > 0 and np.all(np.linalg.eigvalsh(C) > 0)


def test_whitened_chi2_is_the_generalised_chi2():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(6, 6))
    C = A @ A.T + np.eye(6)
    w = Whitening("full", np.linalg.cholesky(C))
    r = rng.normal(size=6)
    assert float(w(r) @ w(r)) == pytest.approx(float(r @ np.linalg.solve(C, r)), rel=1e-12)
    M = rng.normal(size=(6, 3))
    assert w(M) == pytest.approx(np.column_stack([w(M[:, j]) for j in range(3)]))


def test_profile_limits_of_a_parabola_are_at_the_threshold():
    """chi2(x) = ((x - 1)/0.5)^2: the one-sided 95 % limits are 1 -/+ 0.5 sqrt(2.71)."""
    lo, hi = profile_limits(
        lambda x: ((x - 1.0) / 0.5) ** 2, 1.0, 0.0, threshold=DELTA_CHI2_95_ONE_SIDED,
        lower=-10, upper=10,
    )  # fmt: skip
    half = 0.5 * math.sqrt(DELTA_CHI2_95_ONE_SIDED)
    assert lo == pytest.approx(1 - half, abs=1e-3) and hi == pytest.approx(1 + half, abs=1e-3)
    # a flat side gives no limit there
    lo, hi = profile_limits(
        lambda x: max(x - 1.0, 0.0) ** 2 / 0.25, 1.0, 0.0, threshold=DELTA_CHI2_95_ONE_SIDED,
        lower=-10, upper=10,
    )  # fmt: skip
    assert lo is None and hi == pytest.approx(1 + half, abs=1e-3)


@pytest.mark.parametrize("condition, rtol", [(1e4, 1e-7), (1e7, 1e-5), (1e9, 1e-3)])
def test_the_errors_of_an_ill_conditioned_linear_fit_match_the_exact_covariance(condition, rtol):
    """A linear model, r = A x − b, whose design has the condition number of the micropolar
    fit's α–β valley (7×10⁸) and around it: the errors come from central differences and an
    SVD, and must match √diag((AᵀA)⁻¹) computed in 50 digits (for a linear model the
    differences have no truncation error, only round-off). Measured here: 4e-9, 1.4e-6 and
    5.8e-5 off (the tolerances leave 7-27× for other machines); 1.6 % at 10¹¹, 43 % at 10¹²."""
    import mpmath

    from granflow.fitting import Parameter, fit

    rng = np.random.default_rng(11)
    n, k = 20, 3
    u, _ = np.linalg.qr(rng.standard_normal((n, k)))
    v, _ = np.linalg.qr(rng.standard_normal((k, k)))
    A = (u * np.array([1.0, 0.1, 1.0 / condition])) @ v.T * np.array([2.0, 0.5, 30.0])
    truth = np.array([1.0, -2.0, 0.5])
    b = A @ truth + 1e-3 * rng.standard_normal(n)
    start = [Parameter(f"x{i}", float(t) + 0.1) for i, t in enumerate(truth)]
    result = fit(lambda x: A @ x - b, start, n)
    with mpmath.workdps(50):
        Am = mpmath.matrix(A.tolist())
        exact = (Am.T * Am) ** -1
        stderr = np.array([float(mpmath.sqrt(exact[i, i])) for i in range(k)])
    np.testing.assert_allclose(np.sqrt(np.diag(result.covariance)), stderr, rtol=rtol)
    assert "not reliable" not in " ".join(result.identifiability_warnings())


def test_errors_past_the_round_off_condition_are_called_unreliable():
    """At a condition number of 10¹² the linear fit's errors are 43 % off the exact ones
    (the test above): the warning says so."""
    from granflow.fitting import ROUND_OFF_CONDITION, Parameter, fit

    rng = np.random.default_rng(11)
    u, _ = np.linalg.qr(rng.standard_normal((20, 3)))
    v, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    A = (u * np.array([1.0, 0.1, 1e-12])) @ v.T
    result = fit(lambda x: A @ x - A @ np.ones(3), [Parameter(f"x{i}", 1.1) for i in range(3)], 20)
    assert result.condition_number > ROUND_OFF_CONDITION
    warned = " ".join(result.identifiability_warnings())
    assert "ill-conditioned" in warned and "not reliable: round-off" in warned


def _noise_factors_in_high_precision(jacobian, white, samples: int, digits: int = 60):
    """covariance_noise_factors' definition computed directly in mpmath: for each Wishart draw
    of the weights (the same float64 draws), A = (XᵀWX)⁻¹XᵀW from the normal matrix, the
    ratio of Σ diag(A C Aᵀ) to Σ diag((XᵀWX)⁻¹). The factors are ratios per parameter, so the
    columns need no equilibration here."""
    import mpmath

    L = white.factor
    n, nb = L.shape[0], white.n_blocks
    draws = np.random.default_rng(0).standard_normal((samples, nb, n)) @ L.T
    with mpmath.workdps(digits):
        Lm = mpmath.matrix(L.tolist())
        X = Lm * mpmath.matrix(jacobian.tolist())
        C = Lm * Lm.T
        p = X.cols
        true_var, reported = [mpmath.mpf(0)] * p, [mpmath.mpf(0)] * p
        for draw in draws:
            z = mpmath.matrix((draw - draw.mean(axis=0)).tolist())
            S = (z.T * z) / (nb - 1)
            d = [mpmath.sqrt(S[i, i]) for i in range(n)]
            R = mpmath.matrix(n, n)
            for i in range(n):
                for j in range(n):
                    R[i, j] = S[i, j] / (d[i] * d[j])
            off = [R[i, j] ** 2 for i in range(n) for j in range(n) if i != j]
            lam = sum((1 - r) ** 2 for r in off) / (nb - 1) / max(sum(off), mpmath.mpf(1e-300))
            lam = min(max(lam, 0), 1)
            shrunk = mpmath.matrix(n, n)
            for i in range(n):
                for j in range(n):
                    shrunk[i, j] = ((1 - lam) * R[i, j] + lam * (i == j)) * d[i] * d[j]
            W = shrunk**-1
            M = (X.T * W * X) ** -1
            A = M * X.T * W
            V = A * C * A.T
            for i in range(p):
                true_var[i] += V[i, i]
                reported[i] += M[i, i]
        return np.array([max(float(t / r), 1.0) for t, r in zip(true_var, reported, strict=True)])


def test_covariance_noise_factors_of_an_ill_conditioned_fit_match_a_60_digit_reference(
    monkeypatch,
):
    """A design of condition number 10⁸ (the micropolar fit's α–β valley is 7×10⁸): its normal
    matrix is 10¹⁶, past double precision, and the factors computed from it were round-off
    (740 against 1 with one BLAS thread or two, docs/performance.md); from each draw's SVD
    they match the definition computed in 60 digits."""
    from granflow import fitting
    from granflow.fitting import Whitening, covariance_noise_factors

    monkeypatch.setattr(fitting, "NOISE_SAMPLES", 12)
    rng = np.random.default_rng(3)
    n, k = 7, 3
    u, _ = np.linalg.qr(rng.standard_normal((n, k)))
    v, _ = np.linalg.qr(rng.standard_normal((k, k)))
    design = (u * np.array([1.0, 3e-3, 1e-8])) @ v.T
    a = rng.standard_normal((n, n))
    factor = np.linalg.cholesky(a @ a.T / n + np.eye(n))
    white = Whitening("full", factor, n_blocks=5)
    jacobian = np.linalg.solve(factor, design * np.array([3.0, 0.02, 50.0]))
    factors = covariance_noise_factors(jacobian, white)
    reference = _noise_factors_in_high_precision(jacobian, white, samples=12)
    assert np.all(reference > 1.05)  # a noisy weighting: every factor is one to compare
    np.testing.assert_allclose(factors, reference, rtol=1e-6)


def test_a_singular_draw_of_the_weights_is_weighted_by_its_pseudo_inverse():
    """Draws of the regularised covariance singular (rank 2 of 3: the zero eigenvalue comes
    out of eigh as round-off, ±1e-16, positive in about half of them) beside a regular one:
    every draw's weight root G⁻¹ then comes from eigh, and G⁻ᵀG⁻¹ is numpy's pseudo-inverse
    of each (the weights a singular draw had before, by pinv), never 1/round-off."""
    from granflow.fitting import _inverse_roots

    rng = np.random.default_rng(2)
    stack = []
    for k in range(12):
        q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        stack.append((q * [2.0, 0.5, 0.3 if k == 0 else 0.0]) @ q.T)
    stack = np.stack(stack)
    roots = _inverse_roots(stack)
    for a, root in zip(stack, roots, strict=True):
        cutoff = np.finfo(float).eps * 3  # relative, as the code's (matrix_rank's rule)
        np.testing.assert_allclose(
            root.T @ root, np.linalg.pinv(a, rcond=cutoff, hermitian=True), atol=1e-12
        )


def test_covariance_noise_factors_of_a_nearly_degenerate_fit_are_finite():
    """8 layers, 6 parameters, singular values over 12 decades and columns over 14 (the design
    of a 60-disk LAMMPS flow's micropolar fit, which ended reproduce with LinAlgError): the
    factors are finite and >= 1."""
    from granflow.fitting import Whitening, covariance_noise_factors

    rng = np.random.default_rng(5)
    n, k = 8, 6
    u, _ = np.linalg.qr(rng.standard_normal((n, k)))
    v, _ = np.linalg.qr(rng.standard_normal((k, k)))
    singular = np.array([2.2, 1.0, 0.29, 2.2e-10, 2.3e-11, 2.6e-12])
    design = (u * singular) @ v.T
    scales = np.array([2.2e7, 2.4e12, 7.1, 0.060, 0.068, 2.0])
    a = rng.standard_normal((n, n))
    factor = np.linalg.cholesky(a @ a.T / n + np.eye(n))
    white = Whitening("full", factor, n_blocks=20)
    jacobian = np.linalg.solve(factor, design * scales)  # whitened, as fit() passes it
    factors = covariance_noise_factors(jacobian, white)
    # finite, not equal to some number: at 12 decades of conditioning the digits are round-off
    assert np.all(np.isfinite(factors)) and np.all(factors >= 1.0)
