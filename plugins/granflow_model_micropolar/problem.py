"""The micropolar fit as a problem in (α, β) with the other parameters profiled out exactly.

For fixed (α, β) and h the measured fields are *linear* in four coefficients
θ = (u0, ω0, c₁, c₂) with c₂ = ω_s = g h sinθ/(μ/ρ₀) and c₁ = ω_s s = h dω/dy(∞)
(``docs/models.md``): with the spin basis U, Ṽ, R of ``solution.py`` and b = βε²,

    ω = ω0 U + c₁ Ṽ + c₂ R,
    u = u0 + c₂ h (1 − e^{−Y}) − (h b/2) [ω0 (U' − U'₀) + c₁ (Ṽ' − Ṽ'₀) + c₂ (R' − R'₀)],

(' = d/dY, ₀ at Y = 0), and so are their layer means. A weighted linear least-squares solve
therefore gives the minimum of χ² over θ at each (α, β): the profile χ²(α, β) that the α–β map
draws, that the fit's start is searched on, and that the profile-likelihood limits of α, β and
α/β follow. μ/ρ₀ > 0 needs c₂ > 0; where the unconstrained optimum has c₂ ≤ 0 the point is
reported as excluded (χ² = inf).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granflow.errors import NumericalError

#: α and β are searched in log space within these bounds (the fit's parameter bounds)
LOG_BOUNDS = (math.log(1e-8), math.log(1e4))


@dataclass(frozen=True)
class LinearSolution:
    theta: np.ndarray  # (u0, omega0, c1, c2) with the absent ones dropped, see columns
    chi2: float
    residuals: np.ndarray  # whitened


class MicropolarProblem:
    """Data, measurement and h of one fit; χ²(α, β) with θ profiled out."""

    def __init__(self, profiles, data, config, h: float, *, cache_size: int = 64):
        from granflow_model_micropolar.model import BasisCache

        self.profiles = profiles
        self.data = data
        self.config = config
        self.h = float(h)
        self.eps = profiles.scene.diameter / self.h
        self.nodes = data.measurement.nodes
        self.Y = self.nodes / self.h
        self.cache = BasisCache(self.Y, config, size=cache_size)
        # e^{-Y} and the constant columns of node_columns, the same at every (alpha, beta)
        e = np.exp(-self.Y)
        self._exp_zero_one = (e, np.zeros_like(e), np.ones_like(e))
        self.matrices = data.measurement.matrices(self.h)
        self.free_slope = config.boundary == "paper"
        self.fit_u = "u" in data.fields
        self.columns = (["u0"] if self.fit_u else []) + ["omega0"]
        self.columns += (["c1"] if self.free_slope else []) + ["c2"]
        self.target = data.white(data.mean)

    # ------------------------------------------------------------------ linear structure
    def node_columns(self, alpha: float, beta: float) -> dict[str, np.ndarray]:
        """Per field, the (nodes, coefficients) matrix of the point values."""
        basis, index = self.cache.get(alpha, beta * self.eps**2)
        b = beta * self.eps**2
        h = self.h
        U, V, R = basis.U[index], basis.V[index], basis.R[index]
        dU, dV, dR = basis.dU[index], basis.dV[index], basis.dR[index]
        dU0, dV0, dR0 = basis.dU[0], basis.dV[0], basis.dR[0]
        e, zero, one = self._exp_zero_one
        spin = {"u0": zero, "omega0": U, "c1": V, "c2": R}
        k = 0.5 * h * b
        speed = {
            "u0": one,
            "omega0": -k * (dU - dU0),
            "c1": -k * (dV - dV0),
            "c2": h * (1.0 - e) - k * (dR - dR0),
        }
        out = {}
        for name in self.data.fields:
            table = spin if name == "omega" else speed
            out[name] = np.column_stack([table[c] for c in self.columns])
        return out

    def design(self, alpha: float, beta: float) -> np.ndarray:
        """(n_data, n_coefficients): the measured fields per unit coefficient, stacked."""
        cols = self.node_columns(alpha, beta)
        return np.vstack([self.matrices[name] @ cols[name] for name in self.data.fields])

    def solve(self, alpha: float, beta: float) -> LinearSolution:
        X = self.data.white(self.design(alpha, beta))
        theta, *_ = np.linalg.lstsq(X, self.target, rcond=None)
        r = X @ theta - self.target
        chi2 = float(r @ r) if theta[-1] > 0 else math.inf
        return LinearSolution(theta, chi2, r)

    def chi2(self, log_alpha: float, log_beta: float) -> float:
        """Profile χ² at (ln α, ln β); inf where the model cannot be evaluated or μ ≤ 0."""
        try:
            return self.solve(math.exp(log_alpha), math.exp(log_beta)).chi2
        except NumericalError:
            return math.inf

    # ------------------------------------------------------------------ parameters
    def parameters(self, theta: np.ndarray) -> dict[str, float]:
        """θ → (mu_over_rho0, omega0, domega_inf, u0)."""
        c = dict(zip(self.columns, theta, strict=True))
        sc = self.profiles.scene
        return {
            "mu_over_rho0": sc.g * self.h * sc.sin_theta / c["c2"],
            "omega0": c["omega0"],
            "domega_inf": c.get("c1", 0.0) / self.h,
            "u0": c.get("u0", 0.0),
        }

    def theta(self, values: dict[str, float]) -> np.ndarray:
        sc = self.profiles.scene
        c = {
            "u0": values.get("u0", 0.0),
            "omega0": values["omega0"],
            "c1": values.get("domega_inf", 0.0) * self.h,
            "c2": sc.g * self.h * sc.sin_theta / values["mu_over_rho0"],
        }
        return np.array([c[k] for k in self.columns])

    def residuals(self, alpha: float, beta: float, values: dict[str, float]) -> np.ndarray:
        return self.data.white(self.design(alpha, beta)) @ self.theta(values) - self.target

    # ------------------------------------------------------------------ searches
    def grid(self, log_alpha: np.ndarray, log_beta: np.ndarray) -> np.ndarray:
        """χ² on the grid (rows: α, columns: β)."""
        return np.array([[self.chi2(a, b) for b in log_beta] for a in log_alpha])

    def refine(self, log_alpha: float, log_beta: float) -> tuple[float, float, float]:
        """Minimise the profile χ² from (ln α, ln β) by least squares on the whitened
        residuals (variable projection); returns (ln α, ln β, χ²)."""
        from scipy.optimize import least_squares

        n = self.target.size
        big = np.full(n, 1e8)

        def resid(z: np.ndarray) -> np.ndarray:
            try:
                sol = self.solve(math.exp(z[0]), math.exp(z[1]))
            except NumericalError:
                return big
            return sol.residuals if math.isfinite(sol.chi2) else big

        sol = least_squares(
            resid,
            np.array([log_alpha, log_beta]),
            bounds=([LOG_BOUNDS[0]] * 2, [LOG_BOUNDS[1]] * 2),
            method="trf",
            xtol=1e-10,
            ftol=1e-12,
            gtol=1e-12,
            max_nfev=150,
        )
        return float(sol.x[0]), float(sol.x[1]), self.chi2(*sol.x)

    def profile_over(self, fixed, guess: float, *, width: float = 1.0) -> tuple[float, float]:
        """min over the free log coordinate t of χ²(fixed(t)), ``fixed(t) -> (ln α, ln β)``,
        searched locally from ``guess`` (the valley floor moves smoothly along a profile, so
        each point starts from the last one's minimum): a bracket grown from guess ± width,
        then a bounded Brent search inside it. Returns (χ², t at the minimum)."""
        from scipy.optimize import minimize_scalar

        lo_b, hi_b = LOG_BOUNDS

        def f(t: float) -> float:
            return self.chi2(*fixed(min(max(t, lo_b), hi_b)))

        a, b, c = guess - width, guess, guess + width
        fa, fb, fc = f(a), f(b), f(c)
        for _ in range(12):  # walk downhill until the middle point is the lowest
            if fb <= fa and fb <= fc:
                break
            if fa < fc:
                a, b, c, fc, fb = a - 2 * (b - a), a, b, fb, fa
                fa = f(a)
            else:
                a, b, c, fa, fb = b, c, c + 2 * (c - b), fb, fc
                fc = f(c)
        best, t_best = min((fa, a), (fb, b), (fc, c))
        if not math.isfinite(best):
            return math.inf, guess

        def finite(t: float) -> float:  # Brent's parabolas need finite values
            v = f(t)
            return v if math.isfinite(v) else 1e100

        with np.errstate(all="ignore"):
            res = minimize_scalar(finite, bounds=(a, c), method="bounded", options={"xatol": 1e-3})
        if res.fun < min(best, 1e99):
            best, t_best = float(res.fun), float(res.x)
        return float(best), float(t_best)


def kinetic_point(n0_sigma2: float) -> tuple[float, float]:
    from granflow_model_micropolar import kinetic

    return kinetic.alpha_estimate(n0_sigma2), kinetic.beta_estimate()
