"""numba kernels of the stable solver: one adaptive Dormand–Prince 5(4) sweep.

scipy's ``solve_ivp`` spends ~10 µs of Python per right-hand-side call; a sweep at rtol 1e−12
needs ~5000 of them, which would make one solve ~30 ms. The same method compiled is ~100× faster.
The test suite checks this kernel against ``scipy.integrate.solve_ivp`` (tests/models).
The step lands exactly on every output point, so no interpolant limits the accuracy.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

NUMBA_FLAGS = {"cache": True, "nogil": True, "fastmath": False}

# Dormand & Prince (1980) RK5(4)7FM tableau
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_A = np.array(
    [
        [0, 0, 0, 0, 0, 0],
        [1 / 5, 0, 0, 0, 0, 0],
        [3 / 40, 9 / 40, 0, 0, 0, 0],
        [44 / 45, -56 / 15, 32 / 9, 0, 0, 0],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0],
        [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84],
    ]
)
_B = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0])
_E = np.array(
    [71 / 57600, 0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40]
)  # fifth- minus fourth-order weights


@njit(**NUMBA_FLAGS)
def _rhs(y, s, alpha, b_eps2, sign, out):
    # s = (w, w', I): w'' = 2 p w + f, I' = sign * w * f, with f = p e^{-y}
    x = alpha * math.exp(-2.0 * y)
    p = 2.0 * x / (b_eps2 * (1.0 + x))
    out[0] = s[1]
    out[1] = 2.0 * p * s[0]
    out[2] = sign * s[0] * p * math.exp(-y)


@njit(**NUMBA_FLAGS)
def sweep(alpha, b_eps2, sign, s0, t0, t_out, rtol, atol, max_steps):
    """Integrate the 3-component homogeneous system from ``t0`` through the points ``t_out``
    (monotone, in the direction of integration). Returns (values (n, 3), n_evaluations, status)
    with status 0 = success, 1 = too many steps, 2 = step size underflow."""
    n = t_out.shape[0]
    result = np.empty((n, 3))
    s = s0.copy()
    k = np.empty((7, 3))
    tmp = np.empty(3)
    t = t0
    direction = 1.0 if (n == 0 or t_out[n - 1] >= t0) else -1.0
    span = abs(t_out[n - 1] - t0) if n > 0 else 0.0
    h = max(span * 1e-4, 1e-8) * direction
    nfev = 0
    steps = 0
    _rhs(t, s, alpha, b_eps2, sign, k[0])
    nfev += 1
    for i in range(n):
        target = t_out[i]
        while (target - t) * direction > 0.0:
            if steps >= max_steps:
                return result, nfev, 1
            last = False
            if (t + h - target) * direction >= 0.0:
                h_try = target - t
                last = True
            else:
                h_try = h
            for stage in range(1, 7):
                for j in range(3):
                    acc = s[j]
                    for m in range(stage):
                        acc += h_try * _A[stage, m] * k[m, j]
                    tmp[j] = acc
                _rhs(t + _C[stage] * h_try, tmp, alpha, b_eps2, sign, k[stage])
            nfev += 6
            err = 0.0
            for j in range(3):
                new = s[j]
                e = 0.0
                for m in range(7):
                    new += h_try * _B[m] * k[m, j]
                    e += h_try * _E[m] * k[m, j]
                scale = atol + rtol * max(abs(s[j]), abs(new))
                err += (e / scale) ** 2
                tmp[j] = new
            err = math.sqrt(err / 3.0)
            steps += 1
            if err <= 1.0:
                t = target if last else t + h_try
                for j in range(3):
                    s[j] = tmp[j]
                    k[0, j] = k[6, j]  # first same as last
                factor = 5.0 if err == 0.0 else min(5.0, 0.9 * err**-0.2)
                if not last:
                    h = h_try * factor
                else:
                    h = h * max(factor, 1.0) if abs(h) > abs(h_try) else h_try * factor
            else:
                h = h_try * max(0.2, 0.9 * err**-0.2)
                if abs(h) < 1e-14 * max(1.0, abs(t)):
                    return result, nfev, 2
        for j in range(3):
            result[i, j] = s[j]
    return result, nfev, 0
