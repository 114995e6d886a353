"""The forward model of the measurement (granflow.measurement) against independent truth:
mpmath quadrature of the 30-digit series solution, and the profiler itself applied to
particles placed deterministically at the quantiles of the density."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from granflow.measurement import LayerAverage, Sampling, spin_deviation

REFERENCE = Path(__file__).resolve().parents[1] / "reference"


def _series(alpha: str, b: str, digits: int):
    """The mpmath η-series of the spin basis (tests/reference, independent of the plugin)."""
    import mpmath as mp

    from ..reference.make_micropolar_reference import series_functions

    mp.mp.dps = digits
    funcs = series_functions(mp.mpf(alpha), mp.mpf(b))
    w10, _, w20, _, p0, _ = funcs(mp.mpf(0))

    memo = {}

    def basis(Y):
        if Y not in memo:
            w1, dw1, w2, dw2, p, dp = funcs(Y)
            U = w1 / w10
            memo[Y] = (U, dw1 / w10, p - p0 * U)
        return memo[Y]

    return basis


@pytest.mark.parametrize(
    "b_eps2", [repr(0.12 / 2.24**2), pytest.param("1e-3", marks=pytest.mark.slow)]
)
def test_layer_means_match_mpmath_quadrature_to_1e_8(b_eps2):
    """U, U' and R of the paper-point (and a stiff, 0.07 sigma boundary layer) solution: the
    n-weighted means over the first layers [0,1), [1,2), [4,5) by the forward model's
    quadrature against mpmath.quad of the series at 30 digits. Measured: ~1e-14."""
    import mpmath as mp
    from granflow_model_micropolar.solution import spin_basis

    h = 2.24
    basis = _series("0.1", b_eps2, 30)
    y = np.array([0.5, 1.5, 4.5])
    avg = LayerAverage(y, Sampling("bins", 1.0, None, 0.5), floor=0.0)
    sb, index = spin_basis(0.1, float(b_eps2), avg.nodes / h)
    values = {"U": sb.U[index], "dU": sb.dU[index], "R": sb.R[index]}
    worst = 0.0
    for k, yk in enumerate(y):
        a, b = mp.mpf(yk) - mp.mpf("0.5"), mp.mpf(yk) + mp.mpf("0.5")
        pts = [a, a + mp.mpf("0.05"), a + mp.mpf("0.3"), b] if yk < 1 else [a, b]
        den = mp.quad(lambda t: mp.e ** (-t / h), pts)
        for j, name in enumerate(("U", "dU", "R")):
            num = mp.quad(lambda t, j=j: mp.e ** (-t / h) * basis(t / h)[j], pts)
            ref = float(num / den)
            got = float((avg.mean_matrix(h) @ values[name])[k])
            worst = max(worst, abs(got - ref) / max(1.0, abs(ref)))
    print(f"worst relative difference from mpmath: {worst:.2e}")
    assert worst < 1e-8


def _frame(y: np.ndarray, u: np.ndarray, omega: np.ndarray, length: float):
    from granflow.data import Box, Frame

    n = y.size
    return Frame(
        step=0,
        time=0.0,
        position=np.column_stack([np.linspace(0, length, n, endpoint=False), y]),
        velocity=np.column_stack([u, np.zeros(n)]),
        diameter=np.ones(n),
        mass=np.ones(n),
        fixed=np.zeros(n, bool),
        box=Box(lo=np.zeros(2), hi=np.array([length, 50.0])),
        omega=omega,
    )


def _fields(y):
    """A spin-like boundary layer 0.3 sigma thick and a shear profile."""
    return 2.0 + 3.0 * (1.0 - np.exp(-y / 0.3)), -1.0 + 0.8 * np.exp(-y / 0.3)


def _profile(frame, **settings):
    import warnings

    from granflow.data import SceneMeta
    from granflow.profiling import LayerAccumulator, ProfileSettings

    acc = LayerAccumulator(ProfileSettings(origin=0.0, y_min=0.0, min_samples=1, **settings),
                           SceneMeta(sin_theta=0.45))  # fmt: skip
    acc.add(frame)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # one frame: no error bars, which this test ignores
        return acc.result()


def test_forward_model_is_what_the_profiler_measures_in_bins():
    """Particles at the conditional quantiles of n ∝ e^{-y/h} within each layer (so no cell
    straddles an edge): the profiler's layer means of u and ω equal the forward model's to the
    quantile rule's O(1/M²)."""
    h, M, L = 2.24, 20000, 8
    ys, q = [], (np.arange(M) + 0.5) / M
    for k in range(L):
        a, b = float(k), float(k + 1)
        # inverse CDF of the exponential truncated to [a, b)
        ys.append(a - h * np.log(1.0 - q * (1.0 - math.exp(-(b - a) / h))))
    y = np.concatenate(ys)
    u, w = _fields(y)
    ps = _profile(_frame(y, u, w, 1.0), layer_width=1.0, n_layers=L)
    avg = LayerAverage(ps.y, Sampling("bins", 1.0, None, float(ps.y[0])), floor=0.0)
    fu, fw = _fields(avg.nodes)
    A = avg.mean_matrix(h)
    assert ps.fields["u"].mean == pytest.approx(A @ fu, abs=2e-9)
    assert ps.fields["omega"].mean == pytest.approx(A @ fw, abs=2e-9)


def test_forward_model_is_what_the_profiler_measures_with_gaussian_coarse_graining():
    """The same with cg_width = 0.6 on a 0.5 sigma grid: the kernel, its cut at 3 sd and the
    profiler's normalisation over every grid point within reach. Particles at global
    quantiles (N = 4e5) from y = 0; the weight's jumps at y_j ± 3s limit the quantile rule to
    O(1/N)."""
    h, N = 2.24, 400000
    q = (np.arange(N) + 0.5) / N
    y = -h * np.log(1.0 - q)
    u, w = _fields(y)
    ps = _profile(_frame(y, u, w, 1.0), layer_width=0.5, cg_width=0.6, n_layers=24)
    keep = (ps.y > 1.8) & (ps.y < 8.0)  # kernels wholly above the floor
    avg = LayerAverage(ps.y[keep], Sampling("gaussian", 0.5, 0.6, float(ps.y[0])), floor=0.0)
    fu, fw = _fields(avg.nodes)
    A = avg.mean_matrix(h)
    assert ps.fields["u"].mean[keep] == pytest.approx(A @ fu, abs=2e-5)
    assert ps.fields["omega"].mean[keep] == pytest.approx(A @ fw, abs=2e-5)
    # the density: (1/w) ∫ W_k n dy with n(0) = N / (L_x h)
    n0 = N / h
    assert ps.fields["n"].mean[keep] == pytest.approx(n0 * avg.number(h), rel=2e-5)


def test_point_values_are_the_model_at_the_layer_centres():
    y = np.array([0.5, 1.5, 3.0])
    avg = LayerAverage(y, Sampling("points", 1.0), floor=0.0)
    assert np.array_equal(avg.nodes, y)
    assert avg.mean_matrix(2.0) == pytest.approx(np.eye(3))
    assert avg.number(2.0) == pytest.approx(np.exp(-y / 2.0))
    centre = LayerAverage(y, Sampling("bins", 1.0, None, 0.5), floor=0.0, centre=True)
    assert np.array_equal(centre.nodes, y)


def test_density_of_a_bin_is_the_layer_average_of_the_exponential():
    h, w = 2.24, 1.0
    y = np.arange(0.5, 6.0, 1.0)
    avg = LayerAverage(y, Sampling("bins", w, None, 0.5), floor=0.0)
    exact = (h / w) * (np.exp(-(y - w / 2) / h) - np.exp(-(y + w / 2) / h))
    assert avg.number(h) == pytest.approx(exact, rel=1e-13)


def test_spin_deviation_uses_the_profilers_stencil():
    from granflow.data import Field
    from granflow.profiling import gradient_matrix
    from granflow.profiling import spin_deviation as profiler_spin_deviation

    rng = np.random.default_rng(0)
    u, w = rng.normal(size=6), rng.normal(size=6)
    G = gradient_matrix(np.ones(6, bool), 1.0)
    ones = np.ones(6)
    ref = profiler_spin_deviation(Field.known("u", u, ones, ones), Field.known("omega", w, ones,
                                  ones), 1.0)  # fmt: skip
    assert spin_deviation(u, w, G) == pytest.approx(ref.mean)
