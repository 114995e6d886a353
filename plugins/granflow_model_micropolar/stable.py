"""A numerically stable solver for the spin equation: Green's function from two sweeps.

Write the spin equation as L ω̃ ≡ ω̃'' − 2p(Y) ω̃ = f(Y) with

    p = 2α e^{−2Y} / (βε² (1 + α e^{−2Y})),   f = p e^{−Y}.

Near the base the homogeneous solutions behave like exp(±√(2p) Y), so an initial-value problem
from (ω̃(0), ω̃'(0)) loses e^{2·asinh(√α)/√(βε²)} in accuracy (e^{62} for α = 0.1, βε² = 1e−4).
Instead, each of the two homogeneous solutions is integrated in the direction in which it grows,
where relative error control is stable:

- ``w1``, the paper's ω̃₁ (→ 1 as Y → ∞), inward from a far point Y_L where its η-series
  converges in a few terms, together with I₁(Y) = ∫_Y^∞ ω̃₁ f dY';
- ``V`` with V(0) = 0, V'(0) = 1, outward from the base, with I_V(Y) = ∫_0^Y V f dY'.

Their Wronskian is constant, W(V, ω̃₁) = −ω̃₁(0), and the solution with ω̃(0) = ω̃₀ and far-field
slope ω̃'(∞) = s is a sum of terms of one sign each (no cancellation):

    ω̃ = ω̃₀ U + s Ṽ + R,   U = ω̃₁/ω̃₁(0),  Ṽ = V/ω̃₁(0),  R = −(U I_V + Ṽ I₁).

(R is the Green's-function particular solution with R(0) = 0, R'(∞) = 0; Ṽ'(∞) = 1 because
V'(∞) = ω̃₁(0).) The constancy of the Wronskian on the grid is the solver's own error check.
This is the far-field parametrisation: ω̃'(0) is computed from it only for reporting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granflow.errors import NumericalError

#: e^{this} is the largest growth factor across the boundary layer we accept (double max ~e^709)
MAX_GROWTH_EXPONENT = 600.0


def growth_exponent(alpha: float, b_eps2: float) -> float:
    """∫₀^∞ √(2p) dY = 2 asinh(√α)/√(βε²): log of how much the homogeneous solutions grow across
    the base layer (WKB). This is what an initial-value formulation loses, in e-folds."""
    return 2.0 * math.asinh(math.sqrt(alpha)) / math.sqrt(b_eps2)


def far_point(alpha: float, Y_max: float) -> float:
    """Where the inward sweep starts: beyond the grid, and far enough that α η² ≤ 1e−8, so the
    η-series gives exact starting values in a handful of terms and p is negligible."""
    return max(float(Y_max) + 1.0, 0.5 * math.log(max(alpha, 1e-300) / 1e-8), 1.0)


@dataclass(frozen=True)
class StableSweeps:
    """The solver's raw output on ``Y`` (sorted, starting at 0)."""

    Y: np.ndarray
    w1: np.ndarray
    dw1: np.ndarray
    I1: np.ndarray
    V: np.ndarray
    dV: np.ndarray
    IV: np.ndarray
    wronskian_error: float  # max |W(V, w1)/(-w1(0)) - 1| over the grid
    n_evaluations: int


def _tail_integral(alpha: float, b_eps2: float, eta: float) -> float:
    """∫_{Y_L}^∞ ω̃₁ f dY for η_L = e^{−Y_L} with α η_L² ≤ 1e−8: leading terms of the η-series
    (ω̃₁ = 1 + b₂η² + ..., b₂ = α/βε², f = (2α/βε²) η³ (1 − αη² + ...)), ∫_{Y_L}^∞ ηⁿ dY = η_Lⁿ/n."""
    b2 = alpha / b_eps2
    return 2.0 * alpha / b_eps2 * (eta**3 / 3.0 + (b2 - alpha) * eta**5 / 5.0)


def solve(alpha: float, b_eps2: float, Y, *, rtol: float = 1e-12) -> StableSweeps:
    """Run both sweeps and return them on the sorted grid ``Y`` (which must contain 0)."""
    from granflow_model_micropolar import _kernels, series

    Y = np.asarray(Y, float)
    if Y.ndim != 1 or Y.size == 0 or Y[0] != 0.0 or np.any(np.diff(Y) <= 0):
        raise ValueError("stable.solve needs a strictly increasing grid that starts at Y = 0")
    if not (1e-15 <= rtol <= 1e-3):
        raise NumericalError(f"stable solver: rtol must lie in [1e-15, 1e-3], got {rtol:g}")
    E = growth_exponent(alpha, b_eps2)
    if E > MAX_GROWTH_EXPONENT:
        raise NumericalError(
            f"beta*eps^2 = {b_eps2:.3g} is too small for alpha = {alpha:.3g}: the spin boundary "
            f"layer grows by e^{E:.0f}, beyond double precision (limit e^{MAX_GROWTH_EXPONENT:.0f})"
        )
    # pure relative error control: the sweeps' components span e^{±E}, and an absolute floor
    # would leave the small ones (w1' far out, V near the base) uncontrolled
    atol = rtol * 1e-20
    # each accepted step covers at least ~1/(sqrt(2p)·30) at rtol 1e-12: bound the work
    max_steps = int(2000 + 400 * (E + Y[-1]) * max(1.0, (1e-12 / rtol) ** 0.2))

    Y_L = far_point(alpha, Y[-1])
    # alpha*eta_L^2 <= 1e-8: twelve terms of the eta-series are exact there for any alpha
    w1_L, dw1_L = series.far_start(alpha, b_eps2, Y_L, order=12)
    s_in = np.array([w1_L, dw1_L, _tail_integral(alpha, b_eps2, math.exp(-Y_L))])
    inward, n_in, status_in = _kernels.sweep(
        alpha, b_eps2, -1.0, s_in, Y_L, np.ascontiguousarray(Y[::-1]), rtol, atol, max_steps
    )
    outward, n_out, status_out = _kernels.sweep(
        alpha, b_eps2, 1.0, np.array([0.0, 1.0, 0.0]), 0.0, Y, rtol, atol, max_steps
    )
    for status, which in ((status_in, "inward"), (status_out, "outward")):
        if status != 0:
            why = "too many steps" if status == 1 else "step size underflow"
            raise NumericalError(
                f"stable solver ({which} sweep) failed: {why} (alpha = {alpha:g}, "
                f"beta*eps^2 = {b_eps2:g}, rtol = {rtol:g})"
            )
    w1, dw1, I1 = (np.ascontiguousarray(col) for col in inward[::-1].T)
    V, dV, IV = (np.ascontiguousarray(col) for col in outward.T)
    if not (np.all(np.isfinite(inward)) and np.all(np.isfinite(outward))):
        raise NumericalError(
            f"stable solver produced non-finite values (alpha = {alpha:g}, beta*eps^2 = {b_eps2:g})"
        )
    W = V * dw1 - dV * w1
    wronskian_error = float(np.max(np.abs(W / (-w1[0]) - 1.0)))
    return StableSweeps(Y, w1, dw1, I1, V, dV, IV, wronskian_error, int(n_in + n_out))
