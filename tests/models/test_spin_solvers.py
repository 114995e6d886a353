"""The spin equation's two solvers against a 25-digit mpmath reference, each other, and limits."""

from __future__ import annotations

import json
import math
from pathlib import Path

import granflow_model_micropolar
import numpy as np
import pytest
from granflow_model_micropolar import series, stable
from granflow_model_micropolar.solution import choose_solver, spin_basis
from hypothesis import given, settings
from hypothesis import strategies as st

from granflow.errors import NumericalError

REFERENCE_DIR = Path(granflow_model_micropolar.__file__).parent / "data"

REFERENCE = json.loads((REFERENCE_DIR / "micropolar_reference.json").read_text())
BASIS = ("U", "dU", "V", "dV", "R", "dR")
PAPER_B = 0.12 / 2.24**2


def _ref_cases():
    return [pytest.param(c, id=c["label"]) for c in REFERENCE["cases"]]


def _max_rel_error(basis, index, case) -> float:
    worst = 0.0
    for name in BASIS:
        ref = np.array([float(v) for v in case[name]])
        got = getattr(basis, name)[index]
        worst = max(worst, float(np.max(np.abs(got - ref) / np.maximum(1.0, np.abs(ref)))))
    return worst


@pytest.mark.parametrize("case", _ref_cases())
def test_stable_solver_matches_mpmath_reference(case):
    Y = np.array([float(y) for y in case["Y"]])  # includes Y = 20
    basis, index = spin_basis(float(case["alpha"]), float(case["b_eps2"]), Y, solver="stable")
    assert _max_rel_error(basis, index, case) < 1e-10
    assert basis.info["wronskian_error"] < 1e-10


@pytest.mark.parametrize(
    "case",
    [
        c
        for c in _ref_cases()
        if choose_solver(float(c.values[0]["alpha"]), float(c.values[0]["b_eps2"]))[0] == "series"
    ],
)
def test_series_matches_mpmath_reference_where_chosen(case):
    Y = np.array([float(y) for y in case["Y"]])
    basis, index = spin_basis(float(case["alpha"]), float(case["b_eps2"]), Y, solver="series")
    assert _max_rel_error(basis, index, case) < 1e-12


def test_reference_is_what_the_script_says():
    assert REFERENCE["digits"] >= 25
    checked = [c for c in REFERENCE["cases"] if c["series_vs_ode"] is not None]
    assert len(checked) >= 2
    assert all(float(c["series_vs_ode"]) < 1e-25 for c in checked)


@pytest.mark.parametrize(
    "alpha,b,expect",
    [
        (0.1, PAPER_B, "series"),
        (0.5, 0.05, "series"),
        (1.0, 0.02, "stable"),
        (1.5, 0.02, "stable"),
        (5.0, 0.01, "stable"),
        (0.1, 1e-2, "series"),
        (0.1, 1e-3, "stable"),
        (0.1, 1e-4, "stable"),
    ],
)
def test_automatic_choice_and_reason(alpha, b, expect):
    solver, reason = choose_solver(alpha, b)
    assert solver == expect
    assert reason  # a reason is always recorded
    basis, _ = spin_basis(alpha, b, [0.5, 3.0])
    assert basis.solver == expect and basis.reason == reason


@pytest.mark.parametrize("alpha", [1.0, 1.5, 5.0])
def test_series_says_it_diverges_for_alpha_at_least_one(alpha):
    with pytest.raises(series.SeriesDivergenceError, match="diverges at the base"):
        spin_basis(alpha, 0.02, [0.5], solver="series")


def test_series_refuses_catastrophic_cancellation():
    # beta*eps^2 = 1e-4: terms reach ~1e27 before they fall
    with pytest.raises(NumericalError, match="digits"):
        spin_basis(0.1, 1e-4, [0.5, 2.0], solver="series")


@settings(max_examples=25, deadline=None)
@given(
    alpha=st.floats(0.005, 0.85),
    b=st.floats(0.01, 2.0),
    omega0=st.floats(-3, 3),
    slope=st.floats(-0.5, 0.5),
)
def test_series_and_stable_agree_to_1e10_where_both_valid(alpha, b, omega0, slope):
    if choose_solver(alpha, b)[0] != "series":
        return
    Y = np.linspace(0.0, 12.0, 25)
    s_basis, i = spin_basis(alpha, b, Y, solver="series")
    t_basis, j = spin_basis(alpha, b, Y, solver="stable")
    w_s, dw_s = s_basis.omega(omega0, slope)
    w_t, dw_t = t_basis.omega(omega0, slope)
    scale = max(1.0, np.max(np.abs(w_s)))
    assert np.max(np.abs(w_s - w_t)) / scale < 1e-10
    assert np.max(np.abs(dw_s - dw_t)) / max(1.0, np.max(np.abs(dw_s))) < 1e-10


@pytest.mark.parametrize("alpha,b", [(0.1, PAPER_B), (0.5, 0.05), (0.8, 0.3)])
def test_series_satisfies_its_ode(alpha, b):
    Y = np.linspace(0.0, 6.0, 61)
    fn = series.evaluate(series.coefficients(alpha, b), Y)
    x = alpha * np.exp(-2 * Y)
    p = 2 * x / (b * (1 + x))
    for w, d2w, forcing in (
        (fn.p, fn.d2p, p * np.exp(-Y)),
        (fn.w1, fn.d2w1, 0.0),
        (fn.w2, fn.d2w2, 0.0),
    ):
        residual = d2w - 2 * p * w - forcing
        assert np.max(np.abs(residual)) / np.max(np.abs(w) + np.abs(d2w)) < 1e-13


def test_finite_series_converges_to_full_series_with_order():
    Y = np.linspace(0, 5, 21)
    full, _ = spin_basis(0.1, PAPER_B, Y, solver="series")
    errors = []
    for K in range(1, 8):
        trunc, _ = spin_basis(0.1, PAPER_B, Y, solver="series", order=K)
        errors.append(np.max(np.abs(trunc.omega(-1, 0)[0] - full.omega(-1, 0)[0])))
    assert all(b < a for a, b in zip(errors, errors[1:], strict=False))
    assert errors[4] < 1e-2  # K = 5 is "hardly distinguished by the eye" (the paper)


def test_alpha_to_zero_gives_navier_stokes_velocity():
    # u~ = -e^{-Y} - (b/2) w~' + A0: as alpha -> 0, w~ decouples (w~'' -> 0) and u~ -> NS
    Y = np.linspace(0, 8, 33)
    b = 0.03
    errs = []
    for alpha in (1e-2, 1e-4, 1e-6):
        basis, i = spin_basis(alpha, b, Y)
        w, dw = basis.omega(-1.0, 0.0)
        u_mp = -np.exp(-Y) - 0.5 * b * (dw - dw[0]) + 1.0  # u~(0) = 0 for both
        u_ns = -np.exp(-Y) + 1.0
        errs.append(np.max(np.abs(u_mp - u_ns)))
    for alpha, err in zip((1e-2, 1e-4, 1e-6), errs, strict=False):
        assert err < alpha  # the difference is O(alpha)
    assert errs[1] / errs[0] < 0.02 and errs[2] / errs[1] < 0.02


def test_small_beta_slaves_spin_to_half_vorticity():
    # beta*eps^2 -> 0 at fixed alpha: outside a thin base layer, where the coupling
    # p = 2 alpha e^{-2Y}/(beta eps^2 (1 + alpha e^{-2Y})) is large, w~ -> -e^{-Y}/2 (Navier-Stokes)
    Y = np.linspace(0, 4, 41)
    basis, i = spin_basis(0.3, 1e-4, Y)
    w, _ = basis.omega(-2.0, 0.0)
    outside = (Y[i] > 0.5) & (Y[i] < 2.0)  # p > 100 there
    assert np.max(np.abs(w[i][outside] + 0.5 * np.exp(-Y[outside]))) < 1e-3


def test_too_stiff_for_double_precision_is_a_clear_error():
    with pytest.raises(NumericalError, match="beyond double precision"):
        spin_basis(1.0, 1e-7, [0.5], solver="stable")


def test_domega0_is_the_ill_conditioned_direction_and_the_far_field_slope_is_not():
    # stiff: V'(0) = 1/w1(0) ~ e^-27, so omega'(0) cannot tell far-field slopes 0 and 0.2 apart
    # in double precision, while the solutions far out separate at 0.2 per unit Y
    basis, i = spin_basis(0.1, 1e-4, [1.0, 5.0])
    assert 0 < basis.dV[0] < 1e-20
    assert stable.growth_exponent(0.1, 1e-4) == pytest.approx(62.236, abs=1e-3)
    w_a, dw_a = basis.omega(-1.0, 0.0)
    w_b, dw_b = basis.omega(-1.0, 0.2)
    assert dw_a[0] == pytest.approx(dw_b[0], rel=1e-14)
    assert (w_b - w_a)[i][1] > 0.15  # 0.2 (Y - Y_offset), Y_offset ~ 4


def test_numba_sweep_matches_scipy_solve_ivp():
    """The compiled Dormand–Prince sweep against scipy's DOP853 on the same system."""
    from granflow_model_micropolar import _kernels
    from scipy.integrate import solve_ivp

    alpha, b = 1.5, 0.02
    Y = np.array([0.0, 0.3, 1.0, 2.5, 6.0])

    def rhs(y, s):
        x = alpha * math.exp(-2 * y)
        p = 2 * x / (b * (1 + x))
        return [s[1], 2 * p * s[0], s[0] * p * math.exp(-y)]

    ref = solve_ivp(rhs, (0, 6), [0, 1, 0], method="DOP853", t_eval=Y, rtol=1e-13, atol=1e-30)
    got, nfev, status = _kernels.sweep(
        alpha, b, 1.0, np.array([0.0, 1.0, 0.0]), 0.0, Y, 1e-12, 1e-32, 100000
    )
    assert status == 0
    assert np.max(np.abs(got.T - ref.y) / np.maximum(1e-300, np.abs(ref.y) + 1e-30)) < 1e-9


@pytest.mark.parametrize(
    "alpha, b_eps2, Y", [(0.1, 0.03, 9.0), (5.0, 1e-4, 12.0), (0.5, 1e-2, 7.0)]
)
def test_the_stable_solvers_far_start_is_the_series_value_there(alpha, b_eps2, Y):
    """The far start sums the same twelve terms as the series' own evaluation (the stable
    solver's mpmath test above checks the whole solve that starts from it)."""
    full = series.evaluate(series.coefficients(alpha, b_eps2, order=12), [Y])
    w1, dw1 = series.far_start(alpha, b_eps2, Y, order=12)
    assert w1 == pytest.approx(full.w1[0], rel=1e-14)
    assert dw1 == pytest.approx(full.dw1[0], rel=1e-12, abs=1e-300)


def test_nonpositive_parameters_rejected():
    for alpha, b in ((0.0, 0.1), (-1, 0.1), (0.1, 0.0), (float("nan"), 0.1)):
        with pytest.raises(NumericalError):
            spin_basis(alpha, b, [1.0])
    with pytest.raises(NumericalError):
        spin_basis(0.1, 0.1, [-1.0])


@settings(max_examples=30, deadline=None)
@given(
    log_alpha=st.floats(-6, 3),
    log_b=st.floats(-4, 1),
    y_max=st.floats(0.5, 20.0),
)
def test_auto_solver_never_gives_nan_and_checks_itself(log_alpha, log_b, y_max):
    """Over alpha in [1e-6, 1e3], beta*eps^2 in [1e-4, 10], domains to Y = 20: a finite answer
    that satisfies the equation (via its Wronskian or the series), or a clear NumericalError."""
    alpha, b = 10.0**log_alpha, 10.0**log_b
    Y = np.linspace(0.0, y_max, 9)
    try:
        basis, i = spin_basis(alpha, b, Y)
    except NumericalError as exc:
        assert "double precision" in str(exc)
        assert stable.growth_exponent(alpha, b) > stable.MAX_GROWTH_EXPONENT
        return
    w, dw = basis.omega(-1.0, 0.1)
    assert np.all(np.isfinite(w)) and np.all(np.isfinite(dw))
    if basis.solver == "stable":
        assert basis.info["wronskian_error"] < 1e-9
    assert basis.U[0] == 1.0 and basis.V[0] == 0.0 and basis.R[0] == 0.0
