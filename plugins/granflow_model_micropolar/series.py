"""The paper's series solution of the spin equation in η = e^{-Y}.

Mitarai, Hayakawa & Nakanishi (2002) write the general solution of

    ω̃'' − (2α e^{−2Y}/(βε²)) (e^{−Y} + 2ω̃)/(1 + α e^{−2Y}) = 0

as ω̃ = A ω̃₁ + B ω̃₂ + ω̃_p with

    ω̃_p = Σ_{k≥1} a_{2k+1} η^{2k+1},  a₃ = 2α/(9βε²),  a_{2k+1} = f_{2k+1} a_{2k−1}
    ω̃₁  = Σ_{k≥0} b_{2k} η^{2k},      b₀ = 1,           b_{2k}   = f_{2k} b_{2k−2}
    ω̃₂  = ω̃₁ log η + Σ_{k≥1} c_{2k} η^{2k},
          c_{2k} = f_{2k} c_{2k−2} − (α/k³)(1/(βε²) + k − 1) b_{2k−2},   c₀ = 0
    f_m  = (α/m²) (4/(βε²) − (m − 2)²).

The term ratio tends to −αη², so at the base (η = 1) the series converges only for α < 1. It is
also useless when βε² is small: the terms grow like e^{2 asinh(√α)/√(βε²)} before they fall and
the physical solution is a difference of such numbers (see ``solution.choose_solver``).

Derivatives are taken with respect to Y = −log η, so d/dY = −η d/dη.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granflow.errors import NumericalError

#: a coefficient this much smaller than the largest one so far no longer changes a double sum
_NEGLIGIBLE = 2.0**-60
#: never sum more terms than this (α = 0.99 needs ~4000 for full double precision)
MAX_TERMS = 20000


class SeriesDivergenceError(NumericalError):
    """The η-series does not converge where it was asked to (α ≥ 1 at the base)."""


@dataclass(frozen=True)
class SeriesCoefficients:
    """Coefficients indexed by k: ``a[k] = a_{2k+1}`` (a[0] = 0), ``b[k] = b_{2k}``,
    ``c[k] = c_{2k}`` (c[0] = 0). ``converged`` is False for a deliberately truncated series."""

    alpha: float
    b_eps2: float
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    converged: bool

    @property
    def order(self) -> int:
        return len(self.b) - 1

    @property
    def largest_term(self) -> float:
        """max |coefficient| (the terms' size at η = 1): what cancellation can cost."""
        return float(max(np.abs(self.a).max(), np.abs(self.b).max(), np.abs(self.c).max()))


def coefficients(alpha: float, b_eps2: float, order: int | None = None) -> SeriesCoefficients:
    """The recursions above. ``order=K`` keeps k ≤ K (the paper's finite series, K = 5 for its
    dashed line); ``order=None`` sums until the terms are negligible at η = 1, and raises
    :class:`SeriesDivergenceError` when they do not become so (α ≥ 1)."""
    if not (alpha > 0 and np.isfinite(alpha)):
        raise NumericalError(f"series: alpha must be a positive finite number, got {alpha!r}")
    if not (b_eps2 > 0 and np.isfinite(b_eps2)):
        raise NumericalError(f"series: beta*eps^2 must be a positive finite number, got {b_eps2!r}")
    if order is None and alpha >= 1.0:
        raise SeriesDivergenceError(
            f"the eta-series diverges at the base for alpha = {alpha:g} >= 1 (its term ratio "
            "tends to -alpha*eta^2); use the stable solver (solver = 'stable' or 'auto')"
        )
    if order is not None and order < 0:
        raise NumericalError(f"series order must be >= 0, got {order}")
    k_max = MAX_TERMS if order is None else order
    four_over_b = 4.0 / b_eps2
    inv_b = 1.0 / b_eps2
    a = [0.0, 2.0 * alpha / (9.0 * b_eps2)]
    b = [1.0]
    c = [0.0]
    largest = max(abs(a[1]), 1.0)
    converged = False
    isfinite = math.isfinite
    for k in range(1, k_max + 1):
        m = 2 * k
        fk = _b_ratio(alpha, four_over_b, k)
        bk = fk * b[k - 1]
        ck = fk * c[k - 1] - alpha / (k * k * k) * (inv_b + k - 1) * b[k - 1]
        b.append(bk)
        c.append(ck)
        if k >= 2:
            a.append(alpha / ((m + 1) * (m + 1)) * (four_over_b - (m - 1) ** 2) * a[k - 1])
        newest = max(abs(a[k]), abs(bk), abs(ck))
        if not isfinite(newest):
            raise NumericalError(
                f"series coefficients overflow for alpha = {alpha:g}, beta*eps^2 = {b_eps2:g}; "
                "use the stable solver"
            )
        if newest > largest:
            largest = newest
        # past the peak (|f| < 1) and negligible: the rest of the tail is smaller still
        if order is None and abs(fk) < 1.0 and newest <= _NEGLIGIBLE * largest:
            converged = True
            break
    if order is None and not converged:
        raise SeriesDivergenceError(
            f"the eta-series did not converge in {MAX_TERMS} terms (alpha = {alpha:g}, "
            f"beta*eps^2 = {b_eps2:g}); use the stable solver"
        )
    return SeriesCoefficients(alpha, b_eps2, np.array(a), np.array(b), np.array(c), converged)


def far_start(alpha: float, b_eps2: float, Y: float, order: int) -> tuple[float, float]:
    """(ω̃₁, dω̃₁/dY) at one point Y from the terms k ≤ ``order``: the stable solver's start far
    from the base, where αη² ≤ 1e−8 and a dozen terms are exact. The b-recursion and a sum in
    plain Python: coefficients() and evaluate() took ~25× longer for one point (147 against
    6 µs on the development VM)."""
    x = math.exp(-2.0 * Y)  # η²
    four_over_b = 4.0 / b_eps2
    b_k = 1.0
    power = 1.0
    w1, dw1 = 1.0, 0.0
    for k in range(1, order + 1):
        b_k *= _b_ratio(alpha, four_over_b, k)
        power *= x
        w1 += b_k * power
        dw1 -= 2 * k * b_k * power
    return w1, dw1


def _b_ratio(alpha: float, four_over_b: float, k: int) -> float:
    """b_k / b_(k−1), the recursion of ω̃₁'s coefficients (above)."""
    m = 2 * k
    return alpha / (m * m) * (four_over_b - (m - 2) ** 2)


@dataclass(frozen=True)
class SeriesFunctions:
    """ω̃_p, ω̃₁, ω̃₂ and their first two Y-derivatives on a grid."""

    p: np.ndarray
    dp: np.ndarray
    d2p: np.ndarray
    w1: np.ndarray
    dw1: np.ndarray
    d2w1: np.ndarray
    w2: np.ndarray
    dw2: np.ndarray
    d2w2: np.ndarray


def evaluate(coef: SeriesCoefficients, Y) -> SeriesFunctions:
    """Evaluate the three series (and Y-derivatives) at ``Y`` ≥ 0: one matrix product of the
    powers x^k (x = η²) with the nine coefficient columns."""
    Y = np.asarray(Y, float)
    eta = np.exp(-Y)
    x = eta * eta
    k = np.arange(len(coef.b), dtype=float)
    odd = 2 * k + 1  # powers of the particular solution: eta * x^k
    even = 2 * k
    columns = np.stack(
        [
            coef.a,
            -odd * coef.a,
            odd**2 * coef.a,
            coef.b,
            -even * coef.b,
            even**2 * coef.b,
            coef.c,
            -even * coef.c,
            even**2 * coef.c,
        ],
        axis=1,
    )
    powers = np.empty((x.size, k.size))
    powers[:, 0] = 1.0
    if k.size > 1:
        powers[:, 1:] = x.ravel()[:, None]
        np.cumprod(powers[:, 1:], axis=1, out=powers[:, 1:])
    v = (powers @ columns).reshape(Y.shape + (9,))
    p, dp, d2p = eta * v[..., 0], eta * v[..., 1], eta * v[..., 2]
    w1, dw1, d2w1 = v[..., 3], v[..., 4], v[..., 5]
    cc, dcc, d2cc = v[..., 6], v[..., 7], v[..., 8]
    # w2 = w1 * log(eta) + C = -Y w1 + C
    w2 = -Y * w1 + cc
    dw2 = -w1 - Y * dw1 + dcc
    d2w2 = -2.0 * dw1 - Y * d2w1 + d2cc
    return SeriesFunctions(p, dp, d2p, w1, dw1, d2w1, w2, dw2, d2w2)
