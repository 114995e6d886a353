"""Independent truth for the fit tests: profiles made without the code under test.

- The micropolar solution comes from ``scipy.integrate.solve_bvp`` on the spin equation of
  docs/models.md with the boundary conditions themselves (ω'(0) given, dω/dy → the far-field
  slope), not from the plugin's series or stable solver; Navier–Stokes is closed form.
- The profiler's measurement (number-weighted layer means over [y − w/2, y + w/2), the density
  per layer) is done by ``scipy.integrate.quad``, not by ``granflow.measurement``.
- The noise is DEM-like: errors that grow with height as in the reproduction's profiles, and
  correlated between neighbouring layers and between u and ω at the same height (as measured
  on the MN01 run: neighbouring u layers ~0.7, u–ω ~ −0.5), drawn as ``n_blocks`` time blocks
  whose mean is the profile and whose sample covariance is the profile's covariance — what the
  profiler stores.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from granflow import paper
from granflow.data import Field, ProfileCovariance, ProfileSet, SceneMeta

SIN_THETA = paper.SIN_THETA
N0 = 0.30
LAYERS = tuple(np.arange(0.5, 10.0, 1.0))


@dataclass(frozen=True)
class Truth:
    """Model parameters of synthetic profiles (granflow's units, g = 1, σ = 1)."""

    alpha: float = paper.ALPHA
    beta: float = paper.BETA
    mu_over_rho0: float = paper.MU_OVER_RHO0
    h: float = paper.H
    domega0: float = paper.DOMEGA0
    domega_inf: float = 0.0
    u0: float = paper.U0_SYNTHETIC
    model: str = "micropolar"

    @property
    def omega_s(self) -> float:
        return self.h * SIN_THETA / self.mu_over_rho0

    @property
    def b_eps2(self) -> float:
        return self.beta / self.h**2


@lru_cache(maxsize=32)
def spin_solution(truth: Truth):
    """ω̃(Y) and ω̃'(Y) of the spin equation by solve_bvp: ω̃'(0) and ω̃'(Y_far) given."""
    from scipy.integrate import solve_bvp

    a, b = truth.alpha, truth.b_eps2
    dw0 = truth.domega0 * truth.h / truth.omega_s
    slope = truth.domega_inf * truth.h / truth.omega_s
    Y_far = 30.0

    def fun(Y, s):
        x = a * np.exp(-2.0 * Y)
        p = 2.0 * x / (b * (1.0 + x))
        return np.vstack([s[1], p * (np.exp(-Y) + 2.0 * s[0])])

    def bc(s0, s1):
        return np.array([s0[1] - dw0, s1[1] - slope])

    # graded towards the base, where the spin boundary layer is
    mesh = np.unique(np.concatenate([np.geomspace(1e-4, Y_far, 500), [0.0]]))
    guess = np.vstack([dw0 * np.exp(-mesh), -dw0 * np.exp(-mesh)])
    sol = solve_bvp(fun, bc, mesh, guess, tol=1e-10, max_nodes=200000, bc_tol=1e-12)
    assert sol.success, sol.message
    return sol


def point_fields(truth: Truth, y: np.ndarray) -> dict[str, np.ndarray]:
    """u(y), ω(y), n(y)/n0 of the truth at heights y ≥ 0."""
    y = np.asarray(y, float)
    Y = y / truth.h
    e = np.exp(-Y)
    u_s = truth.omega_s * truth.h
    if truth.model == "navier-stokes":
        return {"u": truth.u0 + u_s * (1 - e), "omega": -0.5 * truth.omega_s * e, "n": e}
    sol = spin_solution(truth)
    w, dw = sol.sol(Y)
    dw0 = sol.sol(0.0)[1]
    b = truth.b_eps2
    # u~ = -e^{-Y} - (b/2) w~' + A0 with u(0) = u0
    A0 = truth.u0 / u_s + 1.0 + 0.5 * b * dw0
    return {"u": u_s * (-e - 0.5 * b * dw + A0), "omega": truth.omega_s * w, "n": e}


def omega0(truth: Truth) -> float:
    return float(point_fields(truth, np.array([0.0]))["omega"][0])


@lru_cache(maxsize=64)
def layer_means(truth: Truth, y: tuple[float, ...], width: float | None) -> dict[str, np.ndarray]:
    """What the profiler reports for the truth: n per unit area (n0 = N0) and the
    n-weighted layer means of u and ω over [y − w/2, y + w/2) ∩ [0, ∞); point values when
    ``width`` is None. A layer wholly below y = 0 gets made-up base values (no model
    describes it; the fits must leave it out)."""
    from scipy.integrate import quad

    ys = np.asarray(y, float)
    if width is None:
        f = point_fields(truth, ys)
        return {"n": N0 * f["n"], "u": f["u"], "omega": f["omega"]}
    out = {"n": [], "u": [], "omega": []}
    for yk in ys:
        a, b = max(yk - 0.5 * width, 0.0), yk + 0.5 * width
        if b <= a:  # a layer below the origin: particles between the base disks, no model
            base = point_fields(truth, np.array([0.0]))
            out["n"].append(1.2 * N0)
            out["u"].append(0.7 * truth.u0)
            out["omega"].append(float(base["omega"][0]))
            continue
        breaks = [a + (b - a) * t for t in (0.01, 0.05, 0.2)] if a == 0.0 else None
        den = quad(lambda t: math.exp(-t / truth.h), a, b, epsabs=0, epsrel=1e-13)[0]
        out["n"].append(N0 * den / width)
        for name in ("u", "omega"):

            def g(t, name=name):
                return math.exp(-t / truth.h) * float(point_fields(truth, [t])[name][0])

            num = quad(g, a, b, epsabs=1e-15, epsrel=1e-12, limit=200, points=breaks)[0]
            out[name].append(num / den)
    return {k: np.array(v) for k, v in out.items()}


def dem_errors(y: np.ndarray, n_mean: np.ndarray) -> dict[str, np.ndarray]:
    """Standard errors like the MN01 reproduction's 500 τ profiles, growing with height."""
    return {
        "n": 0.004 * n_mean * np.exp(y / 3.0),
        "u": 0.006 * np.exp(y / 5.0),
        "omega": 0.011 * np.exp(y / 3.5),
    }


def _ar1(n: int, rho: float) -> np.ndarray:
    i = np.arange(n)
    return rho ** np.abs(i[:, None] - i[None, :])


def noise_covariance(errors: dict[str, np.ndarray], *, correlated: bool = True) -> np.ndarray:
    """Σ of the profile means over the stacked (n, u, ω) layers: AR(1) between layers within a
    field (n 0.5, u 0.75, ω 0.4) and u–ω correlated −0.5 at equal heights, or diagonal."""
    L = errors["u"].size
    if not correlated:
        return np.diag(np.concatenate([errors[k] ** 2 for k in ("n", "u", "omega")]))
    An = np.linalg.cholesky(_ar1(L, 0.5))
    Au = np.linalg.cholesky(_ar1(L, 0.75))
    Aw = np.linalg.cholesky(_ar1(L, 0.4))
    c = -0.5
    # latent construction: u = Au z1, ω = Aw (c z1 + sqrt(1 - c²) z2): positive definite
    M = np.zeros((3 * L, 3 * L))
    M[:L, :L] = An
    M[L : 2 * L, L : 2 * L] = Au
    M[2 * L :, L : 2 * L] = c * Aw
    M[2 * L :, 2 * L :] = math.sqrt(1 - c * c) * Aw
    D = np.concatenate([errors[k] for k in ("n", "u", "omega")])
    R = M @ M.T
    return R * np.outer(D, D)


def synthetic_profiles(
    truth: Truth,
    *,
    y=LAYERS,
    width: float | None = 1.0,
    rng: np.random.Generator | None = None,
    errors: dict[str, np.ndarray] | None = None,
    correlated: bool = True,
    n_blocks: int = 40,
    declared: float = 1.0,
    with_covariance: bool = True,
    empty_layers: tuple[int, ...] = (),
) -> ProfileSet:
    """Profiles of n, u, ω as the profiler would report them for ``truth``.

    With ``rng``: noise drawn as ``n_blocks`` time blocks with covariance ``n_blocks`` Σ (Σ the
    covariance of the means, :func:`noise_covariance`), the profile being their mean; the
    stderr and the stored covariance are then the blocks' sample estimates (what the profiler
    stores), multiplied by ``declared`` (< 1: errors declared too small). Without ``rng``:
    the exact means, the true Σ as the covariance. ``width=None``: point values (no layer
    width, as a CSV without ``# layer_width``)."""
    ys = tuple(float(v) for v in y)
    y_arr = np.asarray(ys)
    exact = layer_means(truth, ys, width)
    errs = errors or dem_errors(y_arr, exact["n"])
    sigma = noise_covariance(errs, correlated=correlated)
    L = y_arr.size
    mean = np.concatenate([exact[k] for k in ("n", "u", "omega")])
    if rng is not None:
        chol = np.linalg.cholesky(sigma * n_blocks)
        blocks = rng.standard_normal((n_blocks, 3 * L)) @ chol.T
        mean = mean + blocks.mean(axis=0)
        cov = np.cov(blocks, rowvar=False) / n_blocks
        nb = n_blocks
    else:
        cov, nb = sigma, 10**6
    cov = cov * declared**2
    stderr = np.sqrt(np.diag(cov))
    fields = {}
    for i, name in enumerate(("n", "u", "omega")):
        m = mean[i * L : (i + 1) * L].copy()
        e = stderr[i * L : (i + 1) * L].copy()
        count = np.full(L, 200.0)
        for k in empty_layers:
            m[k] = e[k] = np.nan
            count[k] = 0
        fields[name] = Field.known(name, m, e, count)
    if empty_layers:
        bad = np.concatenate([np.isin(np.arange(L), empty_layers)] * 3)
        cov = cov.copy()
        cov[bad, :] = np.nan
        cov[:, bad] = np.nan
    ps = ProfileSet(
        y=y_arr,
        fields=fields,
        scene=SceneMeta(sin_theta=SIN_THETA),
        layer_width=width if width is not None else 1.0,
    )
    if width is None:
        ps.attrs["sampling"] = "points"
    if with_covariance:
        ps.covariance = ProfileCovariance(("n", "u", "omega"), cov, nb, 1)
    return ps


def at(**changes) -> Truth:
    return replace(Truth(), **changes)
