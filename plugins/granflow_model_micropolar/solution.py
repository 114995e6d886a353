"""One interface over both solvers: the spin basis on a grid, the automatic choice, the fields.

Every solution of the spin equation is written as

    ω̃(Y) = ω̃₀ U(Y) + s Ṽ(Y) + R(Y),

with ω̃₀ = ω̃(0) and s = ω̃'(Y → ∞) the far-field slope (s = 0 is a couple-stress-free surface),
U(0) = 1, U'(∞) = 0, Ṽ(0) = 0, Ṽ'(∞) = 1, R(0) = 0, R'(∞) = 0. In the paper's basis,
s = −B and U = ω̃₁/ω̃₁(0), Ṽ = −ω̃₂ + ω̃₂(0) U, R = ω̃_p − ω̃_p(0) U. Both parameters are well
conditioned however stiff the problem; ω̃'(0) = ω̃₀ U'(0) + s Ṽ'(0) + R'(0) is derived from them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from granflow.errors import NumericalError

#: the series is used only where its result keeps this relative accuracy
SERIES_TARGET = 1e-12
#: and only where it converges quickly at the base (term ratio → −α)
SERIES_MAX_ALPHA = 0.9
_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class SpinBasis:
    """U, Ṽ, R and their first Y-derivatives on ``Y`` (which starts at 0), plus the solver
    that made them and why."""

    alpha: float
    b_eps2: float
    Y: np.ndarray
    U: np.ndarray
    dU: np.ndarray
    V: np.ndarray
    dV: np.ndarray
    R: np.ndarray
    dR: np.ndarray
    solver: str
    reason: str
    info: dict[str, Any] = field(default_factory=dict)

    def omega(self, omega0: float, slope_inf: float) -> tuple[np.ndarray, np.ndarray]:
        """Scaled ω̃ and dω̃/dY on the grid."""
        w = omega0 * self.U + slope_inf * self.V + self.R
        dw = omega0 * self.dU + slope_inf * self.dV + self.dR
        return w, dw

    def p(self) -> np.ndarray:
        """The equation's coefficient p(Y) = 2αe^{−2Y}/(βε²(1+αe^{−2Y})) on the grid."""
        x = self.alpha * np.exp(-2.0 * self.Y)
        return 2.0 * x / (self.b_eps2 * (1.0 + x))

    def d2omega(self, w: np.ndarray) -> np.ndarray:
        """ω̃'' from the equation itself: 2pω̃ + p e^{−Y}."""
        p = self.p()
        return p * (2.0 * w + np.exp(-self.Y))

    def slope_inf_from_domega0(self, omega0: float, domega0: float) -> float:
        """The far-field slope that gives ω̃'(0) = ``domega0`` (the paper's parameter). Badly
        conditioned when the problem is stiff: Ṽ'(0) = 1/ω̃₁(0) is then tiny."""
        return (domega0 - omega0 * self.dU[0] - self.dR[0]) / self.dV[0]


def _series_basis(coef, Y: np.ndarray) -> tuple[np.ndarray, ...]:
    from granflow_model_micropolar import series

    fn = series.evaluate(coef, Y)
    w10, w20, p0 = fn.w1[0], fn.w2[0], fn.p[0]
    U, dU = fn.w1 / w10, fn.dw1 / w10
    V = -fn.w2 + w20 * U
    dV = -fn.dw2 + w20 * dU
    R = fn.p - p0 * U
    dR = fn.dp - p0 * dU
    return U, dU, V, dV, R, dR, max(abs(w10), abs(w20), abs(p0))


def choose_solver(alpha: float, b_eps2: float) -> tuple[str, str]:
    """'series' or 'stable', and the reason, for this (α, βε²)."""
    solver, reason, _ = _choose(alpha, b_eps2)
    return solver, reason


def _choose(alpha: float, b_eps2: float):
    """As :func:`choose_solver`, plus the series coefficients when they were computed."""
    from granflow_model_micropolar import series, stable

    if alpha >= SERIES_MAX_ALPHA:
        return (
            "stable",
            (
                f"alpha = {alpha:.4g} >= {SERIES_MAX_ALPHA}: the eta-series converges at the base "
                "only "
                "for alpha < 1 and too slowly near it"
            ),
            None,
        )
    E = stable.growth_exponent(alpha, b_eps2)
    # the basis functions reach ~e^E at the base and the solution is O(1): the series result
    # keeps about eps * e^E relative accuracy (cheap a-priori test before any coefficient)
    if _EPS * np.exp(min(E, 700.0)) > SERIES_TARGET:
        return (
            "stable",
            (
                f"beta*eps^2 = {b_eps2:.3g} makes the problem stiff (growth e^{E:.1f} across the "
                "base "
                "layer): the series would cancel that many digits"
            ),
            None,
        )
    coef = series.coefficients(alpha, b_eps2)
    if _EPS * coef.largest_term > SERIES_TARGET:
        return (
            "stable",
            (
                f"series terms reach {coef.largest_term:.2g}: summing them would lose "
                f"{np.log10(coef.largest_term):.0f} digits"
            ),
            None,
        )
    return (
        "series",
        (
            f"alpha = {alpha:.4g} < {SERIES_MAX_ALPHA} and growth e^{E:.1f}: the series converges "
            "at "
            f"the base in {coef.order} terms with largest term {coef.largest_term:.2g}"
        ),
        coef,
    )


def grid_with_base(Y) -> tuple[np.ndarray, np.ndarray]:
    """Sorted unique grid starting at 0, and the index of each requested point in it."""
    Y = np.asarray(Y, float)
    if Y.size and (np.any(~np.isfinite(Y)) or Y.min() < 0):
        raise NumericalError("the spin solution is defined for 0 <= Y < inf only")
    grid, inverse = np.unique(np.concatenate([[0.0], Y.ravel()]), return_inverse=True)
    return grid, inverse[1:].reshape(Y.shape)


def spin_basis(
    alpha: float,
    b_eps2: float,
    Y,
    *,
    solver: str = "auto",
    order: int | None = None,
    rtol: float = 1e-12,
) -> tuple[SpinBasis, np.ndarray]:
    """Compute the basis on the sorted grid {0} ∪ Y. Returns it and the index array that picks
    the requested points (``basis.U[index]`` is U at ``Y``).

    ``solver``: 'auto' (choice recorded in ``basis.reason``), 'series' (``order`` = K truncates
    to the paper's finite series), or 'stable'."""
    grid, index = grid_with_base(Y)
    return basis_on_grid(alpha, b_eps2, grid, solver=solver, order=order, rtol=rtol), index


def basis_on_grid(
    alpha: float, b_eps2: float, grid: np.ndarray, *, solver: str, order: int | None, rtol: float
) -> SpinBasis:
    """:func:`spin_basis` on a grid that is already sorted, unique and starts at 0 (as
    ``grid_with_base`` makes it): a fit's cache makes its grid once and calls this for each
    (α, βε²)."""
    from granflow_model_micropolar import series, stable

    if not (np.isfinite(alpha) and alpha > 0):
        raise NumericalError(f"alpha must be positive and finite, got {alpha!r}")
    if not (np.isfinite(b_eps2) and b_eps2 > 0):
        raise NumericalError(f"beta*eps^2 must be positive and finite, got {b_eps2!r}")
    t0 = time.perf_counter()
    if order is not None and solver == "auto":
        solver = "series"
    coef = None
    if solver == "auto":
        solver, reason, coef = _choose(alpha, b_eps2)
    elif solver == "series":
        reason = "requested" + (f" (finite series, K = {order})" if order is not None else "")
    elif solver == "stable":
        reason = "requested"
    else:
        raise ValueError(f"unknown solver {solver!r}; use 'auto', 'series' or 'stable'")
    info: dict[str, Any] = {}
    if solver == "series":
        if coef is None:
            coef = series.coefficients(alpha, b_eps2, order)
        U, dU, V, dV, R, dR, size = _series_basis(coef, grid)
        info.update(series_terms=coef.order, largest_term=coef.largest_term, basis_size=size)
        if order is None and _EPS * max(size, coef.largest_term) > 1e-6:
            raise NumericalError(
                f"the series loses {np.log10(max(size, coef.largest_term)):.0f} digits at "
                f"alpha = {alpha:g}, beta*eps^2 = {b_eps2:g} (terms up to "
                f"{coef.largest_term:.2g}); use the stable solver"
            )
    else:
        sw = stable.solve(alpha, b_eps2, grid, rtol=rtol)
        w10 = sw.w1[0]
        U, dU = sw.w1 / w10, sw.dw1 / w10
        V, dV = sw.V / w10, sw.dV / w10
        R = -(U * sw.IV + V * sw.I1)
        dR = -(dU * sw.IV + dV * sw.I1)
        info.update(
            wronskian_error=sw.wronskian_error,
            n_evaluations=sw.n_evaluations,
            growth_exponent=stable.growth_exponent(alpha, b_eps2),
            rtol=rtol,
        )
    info["seconds"] = time.perf_counter() - t0
    basis = SpinBasis(alpha, b_eps2, grid, U, dU, V, dV, R, dR, solver, reason, info)
    for name in ("U", "dU", "V", "dV", "R", "dR"):
        if not np.all(np.isfinite(getattr(basis, name))):
            raise NumericalError(
                f"{solver} solver gave non-finite {name} (alpha = {alpha:g}, "
                f"beta*eps^2 = {b_eps2:g})"
            )
    return basis
