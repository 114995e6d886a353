"""The micropolar constitutive law measured from the stress profiles, and the exact balances.

For u = u(y), ω = ω(y) the paper's constitutive equations give (docs/profiles.md, "The
constitutive law, measured")

    S_yx = μ u' + μ_r (u' + 2ω),   S_xy = μ u' − μ_r (u' + 2ω),   C_yz = μ_B ω',

hence, per layer and without any fit,

    μ = (S_xy + S_yx) / (2u'),   μ_r = (S_yx − S_xy) / (2(u' + 2ω)),   μ_B = C_yz / ω',
    α(y) = μ_r / μ,   β(y) = μ_B / (μ σ²).

u' and ω' are the profiler's finite differences (:func:`granflow.profiling.gradient_matrix`),
u' + 2ω = −2 (½(∇×v)_z − ω). Errors: the delta method over the joint covariance of the layer
means of (S_xy + S_yx)/2, S_xy − S_yx, C_yz, u and ω that the profiler stores (the same time
blocks as the error bars), or independent layers with a note where the profile has none.

The balances of steady uniform flow, with W(y) = g ∫_y^∞ ρ dy' (the exact layer mean,
``weight_above``): S_yx = sin θ W, S_yy = −cos θ W, and dC_yz/dy + S_xy − S_yx = 0, whose exact
layer form is C̄_k = ∫ (S_xy − S_yx) φ_k dy (φ_k the ramp of the layer: ``balance_spin``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from granflow.data import ProfileSet
from granflow.errors import GranflowError
from granflow.profiling import gradient_matrix

#: the stress fields the constitutive coefficients need (present when the source gave contacts)
NEEDED = ("stress_symmetric_xy", "stress_antisymmetric", "couple_stress_yz", "u", "omega")
#: a coefficient's layer is used only where its denominator (u', u' + 2ω, ω') is resolved by
#: this many standard errors: a ratio over an unresolved difference has no honest error bar
#: (the delta method is first order in the denominator's relative error, 1/4 here)
MIN_SIGNIFICANCE = 4.0
#: the summary α(0), β are averaged over the layers 0 ≤ y ≤ this (the dense part, where the
#: density fit is made too: docs/mn01-calibration.md)
SUMMARY_Y_MAX = 5.5


class StressDataError(GranflowError):
    """Profiles without the stress fields a measured constitutive law needs."""

    exit_code = 2


@dataclass
class Estimate:
    """Per-layer values with standard errors, and the layers where they are resolved."""

    mean: np.ndarray
    stderr: np.ndarray
    resolved: np.ndarray  # bool: the denominator is significant (MIN_SIGNIFICANCE)

    def as_record(self) -> dict[str, list]:
        def clean(a):
            return [float(x) if np.isfinite(x) else None for x in a]

        return {"mean": clean(self.mean), "stderr": clean(self.stderr),
                "resolved": [bool(x) for x in self.resolved]}  # fmt: skip


@dataclass
class Coefficients:
    """The measured μ(y), μ_r(y), μ_B(y), α(y), β(y) and the paper's constants α(0), β, α/β."""

    y: np.ndarray
    layers: dict[str, Estimate]
    summary: dict[str, tuple[float, float]]  # alpha0, beta, alpha_over_beta: (value, stderr)
    kinetic: dict[str, np.ndarray]  # the paper's eq. (mumu) estimates per layer
    used: np.ndarray  # layers that entered the summary
    h: float
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        def num(x):
            return float(x) if np.isfinite(x) else None

        return {
            "y": [float(v) for v in self.y],
            "layers": {k: e.as_record() for k, e in self.layers.items()},
            "summary": {
                k: {"value": num(v), "stderr": num(e)} for k, (v, e) in self.summary.items()
            },  # fmt: skip
            "kinetic": {k: [num(x) for x in v] for k, v in self.kinetic.items()},
            "used_y": [float(v) for v in self.y[self.used]],
            "h": num(self.h),
            "notes": list(self.notes),
        }


def has_stress(ps: ProfileSet) -> bool:
    """Whether ``ps`` carries the stress fields the measured law needs."""
    return all(name in ps.fields for name in NEEDED)


def require_stress(ps: ProfileSet) -> None:
    missing = [name for name in NEEDED if name not in ps.fields]
    if missing:
        raise StressDataError(
            "the measured constitutive law needs the stress and couple-stress profiles "
            f"(missing: {', '.join(missing)}); they come from contact forces: a granflow DEM run "
            "with [profile] contact_stress = true, or a reader given per-contact data (LAMMPS "
            "'dump local' of compute pair/local, MercuryDPM .fstat; docs/profiles.md)"
        )


def _joint_covariance(ps: ProfileSet, names: tuple[str, ...]) -> tuple[np.ndarray, bool]:
    """Covariance of the stacked layer means of ``names`` (field-major), from the profile's
    covariance where it holds them all, else diagonal (independent layers)."""
    L = ps.y.size
    cov = ps.covariance
    if cov is not None and set(names) <= set(cov.fields):
        C = cov.select([(n, np.arange(L)) for n in names])
        return np.nan_to_num(C), True
    err = np.concatenate([np.nan_to_num(ps.fields[n].stderr, nan=0.0) for n in names])
    return np.diag(err**2), False


def _monomial_rows(value: np.ndarray, factors: list[tuple[np.ndarray, np.ndarray, float]]):
    """Jacobian rows of c_k = const Π_i x_i[k]^p_i with each x_i = A_i z linear in the stacked
    inputs z (factors: (A_i, x_i, p_i)): dc_k/dz = c_k Σ_i p_i A_i[k] / x_i[k]."""
    rows = np.zeros_like(factors[0][0])
    with np.errstate(divide="ignore", invalid="ignore"):
        for matrix, x, power in factors:
            rows = rows + power * matrix / x[:, None]
    return value[:, None] * rows


def measure(
    ps: ProfileSet, *, h: float | None = None, y_min: float = 0.0, y_max: float = SUMMARY_Y_MAX
) -> Coefficients:
    """The measured constitutive coefficients of ``ps`` (docs/profiles.md). ``h``: the density
    scale height for α(0) (α(y) = α(0) e^{−2y/h}); fitted here when not given."""
    require_stress(ps)
    L = ps.y.size
    w = ps.layer_width
    sigma = ps.scene.diameter
    f = {n: ps.fields[n] for n in NEEDED}
    C, full = _joint_covariance(ps, NEEDED)
    notes = [] if full else ["no between-layer covariance: errors assume independent layers"]
    eye, zero = np.eye(L), np.zeros((L, L))

    def block(i: int, matrix: np.ndarray) -> np.ndarray:
        out = [zero] * len(NEEDED)
        out[i] = matrix
        return np.hstack(out)

    Gu = np.nan_to_num(gradient_matrix(ps.valid("u"), w))
    Gw = np.nan_to_num(gradient_matrix(ps.valid("omega"), w))
    has_u = ~np.isnan(gradient_matrix(ps.valid("u"), w)[:, 0])
    has_w = ~np.isnan(gradient_matrix(ps.valid("omega"), w)[:, 0])
    A = {  # each input as a linear map of the stacked means z = [Ssym, Asym, C, u, ω]
        "sym": block(0, eye), "asym": block(1, eye), "couple": block(2, eye),
        "du": block(3, Gu), "dw": block(4, Gw), "dev": block(3, Gu) + block(4, 2 * eye),
    }  # fmt: skip
    z = np.concatenate([np.nan_to_num(f[n].mean) for n in NEEDED])
    x = {k: M @ z for k, M in A.items()}
    var = {k: np.einsum("ij,jk,ik->i", M, C, M) for k, M in A.items()}
    sig = {k: np.abs(x[k]) / np.sqrt(np.maximum(var[k], 1e-300)) for k in ("du", "dw", "dev")}
    defined = np.all([ps.valid(n) for n in NEEDED], axis=0) & has_u & has_w
    specs = {
        "mu": (1.0, [("sym", 1), ("du", -1)], ("du",)),
        "mu_r": (-0.5, [("asym", 1), ("dev", -1)], ("dev",)),
        "mu_B": (1.0, [("couple", 1), ("dw", -1)], ("dw",)),
        "alpha": (-0.5, [("asym", 1), ("du", 1), ("dev", -1), ("sym", -1)], ("du", "dev")),
        "beta": (sigma**-2, [("couple", 1), ("du", 1), ("dw", -1), ("sym", -1)], ("du", "dw")),
    }
    layers, jac = {}, {}
    for name, (const, powers, denominators) in specs.items():
        with np.errstate(divide="ignore", invalid="ignore"):
            value = const * np.prod([x[k] ** p for k, p in powers], axis=0)
            J = _monomial_rows(value, [(A[k], x[k], p) for k, p in powers])
        resolved = defined & np.all([sig[k] >= MIN_SIGNIFICANCE for k in denominators], axis=0)
        J[~defined] = 0.0
        err = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", J, C, J), 0.0))
        value = np.where(defined, value, np.nan)
        layers[name] = Estimate(value, np.where(defined, err, np.nan), resolved)
        jac[name] = J
    if h is None:
        from granflow.density import DensitySettings, fit_density

        h = fit_density(ps, DensitySettings(y_max=y_max)).parameters["h"][0]
    used = (ps.y >= y_min) & (ps.y <= y_max)
    summary, used_all = _summary(ps.y, layers, jac, C, used, h)
    T = ps.fields["T"].mean if "T" in ps.fields else np.full(L, np.nan)
    n = ps.fields["n"].mean if "n" in ps.fields else np.full(L, np.nan)
    root = np.sqrt(np.maximum(T, 0.0) * ps.scene.mass)
    kinetic = {"mu": root / sigma, "mu_B": sigma * root, "mu_r": n**2 * sigma**3 * root}
    if not used_all.any():
        notes.append(
            f"no layer in {y_min:g} <= y <= {y_max:g} resolves u', u' + 2 omega and omega' by "
            f"{MIN_SIGNIFICANCE:g} standard errors: no summary alpha(0), beta"
        )
    return Coefficients(ps.y.copy(), layers, summary, kinetic, used_all, float(h), notes)


def _summary(y, layers, jac, C, window, h):
    """α(0) = mean of α(y) e^{2y/h}, β = mean of β(y) over the resolved layers of ``window``,
    each weighted by its own inverse variance; errors from the full covariance (wᵀ Σ w), so
    the correlation between layers is in them, and α/β with the covariance of the two."""
    use = window & layers["alpha"].resolved & layers["beta"].resolved
    use &= np.isfinite(layers["alpha"].stderr) & (layers["alpha"].stderr > 0)
    use &= np.isfinite(layers["beta"].stderr) & (layers["beta"].stderr > 0)
    nan = (math.nan, math.nan)
    if not use.any():
        return {"alpha0": nan, "beta": nan, "alpha_over_beta": nan}, use
    growth = np.exp(2.0 * y / h)
    rows = []
    for name, scale in (("alpha", growth), ("beta", np.ones_like(y))):
        e = layers[name]
        wts = np.where(use, 1.0 / (e.stderr * scale) ** 2, 0.0)
        wts = wts * scale / wts.sum()  # the estimate is Σ wts · coefficient
        rows.append((float(np.sum(wts * np.nan_to_num(e.mean))), wts @ np.nan_to_num(jac[name])))
    (a, ra), (b, rb) = rows
    R = np.vstack([ra, rb])
    cov = R @ C @ R.T
    ea, eb = math.sqrt(max(cov[0, 0], 0.0)), math.sqrt(max(cov[1, 1], 0.0))
    ratio = a / b if b != 0 else math.nan
    g = np.array([1.0 / b, -a / b**2]) if b != 0 else np.full(2, np.nan)
    er = math.sqrt(max(float(g @ cov @ g), 0.0)) if b != 0 else math.nan
    return {"alpha0": (a, ea), "beta": (b, eb), "alpha_over_beta": (ratio, er)}, use


# ---------------------------------------------------------------------------- balances
@dataclass
class Balance:
    """One balance per layer: the measured side, the predicted side, their difference with its
    standard error (from the per-bin residual, so the two sides' correlation is in it)."""

    name: str
    y: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray
    residual: np.ndarray
    stderr: np.ndarray

    @property
    def relative(self) -> np.ndarray:
        """|residual| / |predicted| per layer."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.abs(self.residual) / np.abs(self.predicted)

    @property
    def pull(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.residual / self.stderr

    def to_json(self, mask: np.ndarray | None = None) -> dict[str, Any]:
        keep = np.ones(self.y.size, bool) if mask is None else mask

        def clean(a):
            return [float(v) if np.isfinite(v) else None for v in a[keep]]

        return {"name": self.name, "y": clean(self.y), "measured": clean(self.measured),
                "predicted": clean(self.predicted), "residual": clean(self.residual),
                "stderr": clean(self.stderr), "relative": clean(self.relative)}  # fmt: skip


def balances(ps: ProfileSet) -> dict[str, Balance]:
    """The exact balances of steady uniform flow on the slope (module docstring), from the
    profile's ``balance_*`` fields: ``yx`` (S_yx = sin θ W), ``yy`` (S_yy = −cos θ W) and
    ``spin`` (C̄_yz = ∫ (S_xy − S_yx) φ dy, the exact layer form of dC/dy + S_xy − S_yx = 0)."""
    if "balance_yx" not in ps.fields:
        raise StressDataError(
            "the balances need the contact parts of the stress (fields balance_yx, "
            "balance_yy); see docs/profiles.md for the sources that give them"
        )
    s, c = ps.scene.sin_theta, ps.scene.cos_theta
    W = ps.fields["weight_above"].mean
    out = {}
    for name, measured, predicted in (
        ("yx", ps.fields["stress_yx"].mean, s * W),
        ("yy", ps.fields["stress_yy"].mean, -c * W),
    ):
        r = ps.fields[f"balance_{name}"]
        out[name] = Balance(name, ps.y, measured, predicted, r.mean, r.stderr)
    if "balance_spin" in ps.fields:
        r = ps.fields["balance_spin"]
        C = ps.fields["couple_stress_yz"].mean
        out["spin"] = Balance("spin", ps.y, C, C - r.mean, r.mean, r.stderr)
    return out


def spin_balance_derivative(ps: ProfileSet) -> Balance:
    """dC_yz/dy + S_xy − S_yx per layer with the profiler's finite differences (second order
    in w: near the base, where C changes fast, the exact layer form of :func:`balances` is the
    one to test). Error from the covariance of C and S_xy − S_yx where stored."""
    names = ("couple_stress_yz", "stress_antisymmetric")
    C, _ = _joint_covariance(ps, names)
    L = ps.y.size
    G = gradient_matrix(ps.valid("couple_stress_yz") & ps.valid("stress_antisymmetric"),
                        ps.layer_width)  # fmt: skip
    rows = ~np.isnan(G[:, 0])
    M = np.hstack([np.nan_to_num(G), np.eye(L)])
    z = np.concatenate([np.nan_to_num(ps.fields[n].mean) for n in names])
    value = M @ z
    err = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", M, C, M), 0.0))
    dC = np.nan_to_num(G) @ z[:L]
    nan = np.full(L, np.nan)
    return Balance(
        "spin_derivative", ps.y, np.where(rows, dC, nan),
        np.where(rows, -z[L:], nan), np.where(rows, value, nan), np.where(rows, err, nan),
    )  # fmt: skip


def dense_layers(ps: ProfileSet, fraction: float = 0.1) -> np.ndarray:
    """Layers whose number density is at least ``fraction`` of the densest layer's."""
    n = ps.fields["n"].mean
    valid = ps.valid("n")
    top = np.nanmax(np.where(valid, n, np.nan)) if valid.any() else math.nan
    return valid & (n >= fraction * top)


__all__ = [
    "Balance",
    "Coefficients",
    "Estimate",
    "StressDataError",
    "balances",
    "dense_layers",
    "has_stress",
    "measure",
    "spin_balance_derivative",
]
