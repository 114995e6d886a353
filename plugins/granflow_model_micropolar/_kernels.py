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

# the tableau's entries as numbers, which the kernel takes as constants: _Amn = A[m-1, n-1]
_C2, _C3, _C4, _C5 = (float(c) for c in _C[1:5])
_A21 = float(_A[1, 0])
_A31, _A32 = (float(a) for a in _A[2, :2])
_A41, _A42, _A43 = (float(a) for a in _A[3, :3])
_A51, _A52, _A53, _A54 = (float(a) for a in _A[4, :4])
_A61, _A62, _A63, _A64, _A65 = (float(a) for a in _A[5, :5])
_B1, _B3, _B4, _B5, _B6 = (float(_B[m]) for m in (0, 2, 3, 4, 5))
_E1, _E3, _E4, _E5, _E6, _E7 = (float(_E[m]) for m in (0, 2, 3, 4, 5, 6))


@njit(inline="always")
def _rhs(y, s0, s1, alpha, b_eps2, sign):
    # s = (w, w', I): w'' = 2 p w + f, I' = sign * w * f, with f = p e^{-y}; returns s'
    # (one exp: e^{-2y} as the square of e^{-y}; the exps are most of a step's time)
    e = math.exp(-y)
    x = alpha * (e * e)
    p = 2.0 * x / (b_eps2 * (1.0 + x))
    return s1, 2.0 * p * s0, sign * s0 * p * e


@njit(inline="always")
def _stage(s, h, k, a):
    """s + h (a_0 k_0 + a_1 k_1 + ...) per component, the terms added in order (a tableau
    row; the zero entries left out: adding h 0 k = 0 changes no bit)."""
    out0, out1, out2 = s
    for m in range(len(a)):
        out0 += h * a[m] * k[m][0]
        out1 += h * a[m] * k[m][1]
        out2 += h * a[m] * k[m][2]
    return out0, out1, out2


@njit(**NUMBA_FLAGS)
def sweep(alpha, b_eps2, sign, s0, t0, t_out, rtol, atol, max_steps):
    """Integrate the 3-component homogeneous system from ``t0`` through the points ``t_out``
    (monotone, in the direction of integration). Returns (values (n, 3), n_evaluations, status)
    with status 0 = success, 1 = too many steps, 2 = step size underflow.

    The seven stages are written out with the state in tuples of three numbers, so that
    everything a step touches stays in registers: with rows of a (7, 3) array for the stages
    the same steps took ~1.4× longer (docs/accuracy.md)."""
    n = t_out.shape[0]
    result = np.empty((n, 3))
    s = (s0[0], s0[1], s0[2])
    t = t0
    direction = 1.0 if (n == 0 or t_out[n - 1] >= t0) else -1.0
    span = abs(t_out[n - 1] - t0) if n > 0 else 0.0
    h = max(span * 1e-4, 1e-8) * direction
    nfev = 0
    steps = 0
    k1 = _rhs(t, s[0], s[1], alpha, b_eps2, sign)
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
            y = _stage(s, h_try, (k1,), (_A21,))
            k2 = _rhs(t + _C2 * h_try, y[0], y[1], alpha, b_eps2, sign)
            y = _stage(s, h_try, (k1, k2), (_A31, _A32))
            k3 = _rhs(t + _C3 * h_try, y[0], y[1], alpha, b_eps2, sign)
            y = _stage(s, h_try, (k1, k2, k3), (_A41, _A42, _A43))
            k4 = _rhs(t + _C4 * h_try, y[0], y[1], alpha, b_eps2, sign)
            y = _stage(s, h_try, (k1, k2, k3, k4), (_A51, _A52, _A53, _A54))
            k5 = _rhs(t + _C5 * h_try, y[0], y[1], alpha, b_eps2, sign)
            y = _stage(s, h_try, (k1, k2, k3, k4, k5), (_A61, _A62, _A63, _A64, _A65))
            k6 = _rhs(t + h_try, y[0], y[1], alpha, b_eps2, sign)
            # the fifth-order solution (B = the last row of A: k2's weight is zero)
            new = _stage(s, h_try, (k1, k3, k4, k5, k6), (_B1, _B3, _B4, _B5, _B6))
            k7 = _rhs(t + h_try, new[0], new[1], alpha, b_eps2, sign)
            nfev += 6
            e = _stage((0.0, 0.0, 0.0), h_try, (k1, k3, k4, k5, k6, k7),
                       (_E1, _E3, _E4, _E5, _E6, _E7))  # fmt: skip
            err = 0.0
            for j in range(3):
                scale = atol + rtol * max(abs(s[j]), abs(new[j]))
                err += (e[j] / scale) ** 2
            err = math.sqrt(err / 3.0)
            steps += 1
            if err <= 1.0:
                t = target if last else t + h_try
                s = new
                k1 = k7  # first same as last
                factor = 5.0 if err == 0.0 else min(5.0, 0.9 * err**-0.2)
                if not last:
                    h = h_try * factor
                else:
                    h = h * max(factor, 1.0) if abs(h) > abs(h_try) else h_try * factor
            else:
                h = h_try * max(0.2, 0.9 * err**-0.2)
                if abs(h) < 1e-14 * max(1.0, abs(t)):
                    return result, nfev, 2
        result[i, 0] = s[0]
        result[i, 1] = s[1]
        result[i, 2] = s[2]
    return result, nfev, 0
