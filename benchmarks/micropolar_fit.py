"""Benchmark: one micropolar solve and a full fit, against a naive solve_ivp shooting fit.

    .venv/bin/python benchmarks/micropolar_fit.py

Prints, on this machine, in one run:
- one solve at the paper's point (auto = series) and with the stable solver at rtol 1e-10, with
  the error against the mpmath reference (targets: <= 1 ms at 1e-10);
- the full fit (alpha, beta, mu/rho0, omega0, far-field slope, u0; single start and the default
  multi-start), target <= 1 s;
- a naive fit of the paper's four parameters (alpha, beta, mu/rho0, omega'(0); omega(0) and u(0)
  fixed from the first layers) that integrates the initial-value problem from (omega(0),
  omega'(0)) with scipy solve_ivp (RK45, rtol 1e-8) at every evaluation;
and the ratios. The synthetic data are the test suite's paper point (tests/models/truth.py:
layer-averaged, DEM-like correlated noise).
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "models"))

from granflow_model_micropolar import MicropolarConfig, MicropolarModel, accuracy  # noqa: E402
from granflow_model_micropolar.solution import spin_basis  # noqa: E402
from truth import Truth, synthetic_profiles  # noqa: E402


def timed(fn, repeats):
    fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def naive_fit(ps, h):
    """Least squares over (alpha, beta, mu/rho0, omega'(0)) with an IVP shot per evaluation."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import least_squares

    _y_u, u = ps.y, ps.fields["u"].mean
    y_w, w = ps.y, ps.fields["omega"].mean
    su, sw = ps.fields["u"].stderr, ps.fields["omega"].stderr
    g = ps.scene.sin_theta
    omega0, u0 = w[0], u[0]  # "from the data": the first layer
    Y = y_w / h

    def model(x):
        alpha, beta, mu, dw0 = np.exp(x[0]), np.exp(x[1]), np.exp(x[2]), x[3]
        b = beta / h**2
        ws = g * h / mu
        us = ws * h

        def rhs(t, s):
            q = alpha * math.exp(-2 * t)
            p = 2 * q / (b * (1 + q))
            return [s[1], p * (2 * s[0] + math.exp(-t))]

        sol = solve_ivp(
            rhs, (0, Y[-1]), [omega0 / ws, dw0 * h / ws], t_eval=Y, rtol=1e-8, atol=1e-10
        )
        if sol.status != 0 or sol.y.shape[1] != Y.size:
            return np.full(2 * Y.size, 1e6)
        wt, dwt = sol.y
        ut = u0 / us + (1 - np.exp(-Y)) - 0.5 * b * (dwt - dw0 * h / ws)
        return np.concatenate([(us * ut - u) / su, (ws * wt - w) / sw])

    x0 = [math.log(0.09), math.log(0.125), math.log(1.0), 2.0]
    return least_squares(model, x0, method="trf", x_scale="jac")


def main() -> None:
    truth = Truth()
    ps = synthetic_profiles(truth, rng=np.random.default_rng(11))
    b = truth.b_eps2
    Y = ps.y / truth.h

    print("== one solve (10 layers), median of 200 ==")
    t_auto = timed(lambda: spin_basis(truth.alpha, b, Y), 200)
    t_stable = timed(lambda: spin_basis(truth.alpha, b, Y, solver="stable", rtol=1e-10), 200)
    err = {r[0]: r[1] for r in accuracy.sweep_tolerance([1e-10], b_eps2=b, repeats=3)}
    print(f"auto (series):        {t_auto * 1e3:.3f} ms")
    print(f"stable rtol 1e-10:    {t_stable * 1e3:.3f} ms, error vs mpmath {err[1e-10]:.2e}")

    print("== full fit ==")
    model = MicropolarModel()
    t_fit1 = timed(lambda: model.fit(ps, MicropolarConfig(starts=1)), 5)
    t_fitd = timed(lambda: model.fit(ps, MicropolarConfig()), 3)
    r = model.fit(ps, MicropolarConfig())
    print(f"granflow fit, 1 start:            {t_fit1:.3f} s")
    print(
        f"granflow fit, {MicropolarConfig().starts} starts (default):  {t_fitd:.3f} s "
        f"(chi2/dof {r.chi2_dof:.3f}, alpha {r.parameters['alpha'][0]:.3g})"
    )
    t0 = time.perf_counter()
    nv = naive_fit(ps, r.parameters["h"][0])
    t_naive = time.perf_counter() - t0
    chi2_naive = float(nv.fun @ nv.fun) / (2 * ps.y.size - 4)
    print(
        f"naive solve_ivp shooting fit:     {t_naive:.3f} s (chi2/dof {chi2_naive:.3f}, "
        f"{nv.nfev} evaluations, status {nv.status})"
    )
    print("== ratios ==")
    print(f"naive / granflow (1 start):   {t_naive / t_fit1:.1f}x")
    print(f"naive / granflow (default):   {t_naive / t_fitd:.1f}x")


if __name__ == "__main__":
    main()
