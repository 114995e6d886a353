"""What accuracy costs: error versus time for the series order K and the stable solver's rtol.

Both sweeps measure against a high-precision reference computed here with mpmath (the paper's
η-series at 50 digits, valid for α < 1; the test suite checks the solvers against the committed
25-digit reference in tests/reference/). Each row is ``(setting, error, seconds)`` with

    error = max over Y of |ω̃ − ω̃_ref| / max(1, |ω̃_ref|)  (and the same for ω̃')

for the solution ω̃ = ω̃₀ U + s Ṽ + R with s = 0 and ω̃₀ that of the paper's point (ω'(0) = 2.9
with a bounded far field: ω(0) = −2.34, ω̃₀ = −2.20) unless given, and seconds the median wall
time of one solve on the grid. For the benchmark harness (granflow bench).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence

import numpy as np

from granflow import paper

PAPER_B_EPS2 = paper.BETA / paper.H**2
#: ω̃(0) = ω(0)/ω_s of the paper's point with a bounded far-field spin (ω_s = g h sinθ/(μ/ρ₀))
PAPER_OMEGA0_SCALED = paper.OMEGA0_BOUNDED / (paper.H * paper.SIN_THETA / paper.MU_OVER_RHO0)
DEFAULT_Y = tuple(np.linspace(0.0, 8.0, 33))


def reference(
    alpha: float,
    b_eps2: float,
    Y: Sequence[float],
    omega0: float = PAPER_OMEGA0_SCALED,
    slope: float = 0.0,
    digits: int = 50,
) -> tuple[np.ndarray, np.ndarray]:
    """ω̃ and ω̃' from the η-series in mpmath (α < 1 only)."""
    import mpmath as mp

    if alpha >= 1:
        raise ValueError("the mpmath series reference needs alpha < 1")
    with mp.workdps(digits):
        a_, b_ = mp.mpf(alpha), mp.mpf(b_eps2)

        def f(m):
            return a_ / m**2 * (4 / b_ - (m - 2) ** 2)

        a, bb, c = [mp.mpf(0), 2 * a_ / (9 * b_)], [mp.mpf(1)], [mp.mpf(0)]
        k = 0
        tiny = mp.mpf(10) ** (-digits + 5)
        while True:
            k += 1
            fk = f(2 * k)
            bb.append(fk * bb[-1])
            c.append(fk * c[-1] - a_ / mp.mpf(k) ** 3 * (1 / b_ + k - 1) * bb[-2])
            if k >= 2:
                a.append(f(2 * k + 1) * a[-1])
            if k > 10 and abs(fk) < 1 and max(abs(a[k]), abs(bb[k]), abs(c[k])) < tiny:
                break

        def funcs(y):
            eta = mp.e ** (-mp.mpf(y))
            x = eta**2
            out = [mp.mpf(0)] * 6
            xk = mp.mpf(1)
            for i in range(len(bb)):
                out[0] += bb[i] * xk
                out[1] += -2 * i * bb[i] * xk
                out[2] += c[i] * xk
                out[3] += -2 * i * c[i] * xk
                out[4] += a[i] * eta * xk
                out[5] += -(2 * i + 1) * a[i] * eta * xk
                xk *= x
            w1, dw1, C, dC, p, dp = out
            y = mp.mpf(y)
            return w1, dw1, -y * w1 + C, -w1 - y * dw1 + dC, p, dp

        w10, _, w20, _, p0, _ = funcs(0)
        w, dw = [], []
        for y in Y:
            w1, dw1, w2, dw2, p, dp = funcs(y)
            U, dU = w1 / w10, dw1 / w10
            V, dV = -w2 + w20 * U, -dw2 + w20 * dU
            R, dR = p - p0 * U, dp - p0 * dU
            w.append(float(omega0 * U + slope * V + R))
            dw.append(float(omega0 * dU + slope * dV + dR))
    return np.array(w), np.array(dw)


def _error(basis, index, ref, omega0, slope) -> float:
    w, dw = basis.omega(omega0, slope)
    rw, rdw = ref
    return float(
        max(
            np.max(np.abs(w[index] - rw) / np.maximum(1.0, np.abs(rw))),
            np.max(np.abs(dw[index] - rdw) / np.maximum(1.0, np.abs(rdw))),
        )
    )


def _timed(fn, repeats: int) -> tuple[object, float]:
    out = fn()  # warm (numba compile, caches)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, float(np.median(times))


def sweep_series_order(
    orders: Iterable[int] = (1, 2, 3, 4, 5, 7, 10, 15, 20, 30),
    *,
    alpha: float = 0.1,
    b_eps2: float = PAPER_B_EPS2,
    Y: Sequence[float] = DEFAULT_Y,
    omega0: float = PAPER_OMEGA0_SCALED,
    slope: float = 0.0,
    repeats: int = 20,
) -> list[tuple[int, float, float]]:
    """Rows (K, error, seconds) for the finite series of order K (plus K = 0 meaning 'summed
    to convergence' as the last row)."""
    from granflow_model_micropolar.solution import spin_basis

    ref = reference(alpha, b_eps2, Y, omega0, slope)
    rows = []
    for K in [*orders, None]:
        (basis, index), sec = _timed(
            lambda K=K: spin_basis(alpha, b_eps2, Y, solver="series", order=K), repeats
        )
        rows.append((0 if K is None else int(K), _error(basis, index, ref, omega0, slope), sec))
    return rows


def sweep_tolerance(
    rtols: Iterable[float] = (1e-4, 1e-6, 1e-8, 1e-10, 1e-12, 1e-14),
    *,
    alpha: float = 0.1,
    b_eps2: float = PAPER_B_EPS2,
    Y: Sequence[float] = DEFAULT_Y,
    omega0: float = PAPER_OMEGA0_SCALED,
    slope: float = 0.0,
    repeats: int = 20,
) -> list[tuple[float, float, float]]:
    """Rows (rtol, error, seconds) for the stable solver."""
    from granflow_model_micropolar.solution import spin_basis

    ref = reference(alpha, b_eps2, Y, omega0, slope)
    rows = []
    for rtol in rtols:
        (basis, index), sec = _timed(
            lambda r=rtol: spin_basis(alpha, b_eps2, Y, solver="stable", rtol=r), repeats
        )
        rows.append((float(rtol), _error(basis, index, ref, omega0, slope), sec))
    return rows
