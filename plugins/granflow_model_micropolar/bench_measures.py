"""The ``micropolar`` model's knobs of `granflow bench`: the series order K and the stable
solver's tolerance rtol.

Errors are against the high-precision (mpmath, >= 25 digits) spin basis of
this package's data granflow_model_micropolar/data/micropolar_reference.json (made by
tests/reference/make_micropolar_reference.py):
the largest of |x - x_ref| / max(1, |x_ref|) over U, U', V, V', R, R' at its Y points. Times are
per solve of the basis on that grid, and per full fit of synthetic paper-point profiles (the
model plugin's ``fit``, the same profiles for every setting). The scales of the scaled
variables are the flow models' shared ones (``granflow_model_ns.flow.Scales``, which the model
itself uses).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from functools import cache, lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from granflow import paper
from granflow.bench.framework import Knob, Measurement
from granflow.bench.knobs_timing import best_time

#: the paper's point (granflow.paper). The paper gives neither omega(0) nor u(0): with its
#: omega'(0) = 2.9 and a bounded spin far from the base (domega_inf = 0) omega(0) = -2.34, the
#: solution the model tests use (docs/models.md)
PAPER = dict(alpha=paper.ALPHA, beta=paper.BETA, mu_over_rho0=paper.MU_OVER_RHO0, h=paper.H,
             domega0=paper.DOMEGA0, domega_inf=0.0, u0=paper.U0_SYNTHETIC)  # fmt: skip
PAPER_B_EPS2 = PAPER["beta"] / PAPER["h"] ** 2
BASIS = ("U", "dU", "V", "dV", "R", "dR")
REFERENCE = Path(
    str(resources.files("granflow_model_micropolar") / "data" / "micropolar_reference.json")
)


@cache
def converged_order() -> int:
    """K the default fit uses at the paper's point: ``series_order = None`` sums the series
    until its terms are negligible, which takes this many."""
    from granflow_model_micropolar import series

    return series.coefficients(PAPER["alpha"], PAPER_B_EPS2).order


@lru_cache(maxsize=1)
def reference_cases() -> tuple[dict, ...]:
    from granflow.errors import GranflowError

    if not REFERENCE.exists():
        raise GranflowError(
            f"the micropolar reference {REFERENCE} is missing from the installed package "
            "(reinstall granflow, or remake it: "
            "python tests/reference/make_micropolar_reference.py)"
        )
    data = json.loads(REFERENCE.read_text())
    cases = []
    for c in data["cases"]:
        case = {"alpha": float(c["alpha"]), "b_eps2": float(c["b_eps2"]), "label": c["label"]}
        case["Y"] = np.array([float(y) for y in c["Y"]])
        for k in BASIS:
            case[k] = np.array([float(v) for v in c[k]])
        cases.append(case)
    return tuple(cases)


def paper_case() -> dict:
    return next(c for c in reference_cases() if c["label"].startswith("paper point"))


def basis_error(case: dict, **solver) -> float:
    from granflow_model_micropolar.solution import spin_basis

    basis, index = spin_basis(case["alpha"], case["b_eps2"], case["Y"], **solver)
    return max(
        float(np.max(np.abs(getattr(basis, k)[index] - case[k]) / np.maximum(1.0, np.abs(case[k]))))
        for k in BASIS
    )


def solve_seconds(case: dict, **solver) -> float:
    from granflow_model_micropolar.solution import spin_basis

    return best_time(lambda: spin_basis(case["alpha"], case["b_eps2"], case["Y"], **solver))


# ---------------------------------------------------------------------- fits
@lru_cache(maxsize=1)
def paper_truth() -> dict:
    """The paper's parameters plus the omega(0) that gives omega'(0) = 2.9 with a bounded
    far-field spin: omega~'(0) = omega~0 U'(0) + s V'(0) + R'(0) with s = 0."""
    from granflow_model_ns.flow import Scales

    from granflow.data import ProfileSet, SceneMeta
    from granflow_model_micropolar.solution import spin_basis

    p = dict(PAPER)
    dummy = ProfileSet(y=np.zeros(1), fields={}, scene=SceneMeta(sin_theta=paper.SIN_THETA))
    basis, _ = spin_basis(p["alpha"], PAPER_B_EPS2, [0.0])
    sc = Scales.of(dummy, p["h"], p["mu_over_rho0"])
    dw0 = p["domega0"] * p["h"] / sc.omega_s
    s = p["domega_inf"] * p["h"] / sc.omega_s
    p["omega0"] = (dw0 - s * basis.dV[0] - basis.dR[0]) / basis.dU[0] * sc.omega_s
    return p


@lru_cache(maxsize=1)
def paper_profiles():
    """Exact paper-point micropolar profiles of n, u, omega at 1-sigma spacing, with the
    standard errors of a typical DEM profile (u 0.05, omega 0.02, n 2%) but no noise, so
    the fit's answer is the truth and its distance from it is the solver's doing."""
    from granflow.data import Field, ProfileSet, SceneMeta
    from granflow_model_micropolar.model import micropolar_fields

    t = paper_truth()
    y = np.arange(0.5, 10.0, 1.0)
    scene = SceneMeta(sin_theta=paper.SIN_THETA)
    dummy = ProfileSet(y=y, fields={}, scene=scene)
    keys = ("alpha", "beta", "mu_over_rho0", "omega0", "domega_inf", "u0")
    f = micropolar_fields(dummy, h=t["h"], y=y, **{k: t[k] for k in keys})
    n = 0.30 * np.exp(-y / t["h"])
    means = {"n": n, "u": f["u"], "omega": f["omega"]}
    errs = {"n": 0.02 * n, "u": np.full(y.size, 0.05), "omega": np.full(y.size, 0.02)}
    fields = {
        k: Field.known(k, means[k], errs[k], np.full(y.size, 200.0)) for k in ("n", "u", "omega")
    }
    # point values (as a CSV without a layer width): the fit evaluates the model at y, so its
    # distance from the truth is the solver's doing alone
    return ProfileSet(y=y, fields=fields, scene=scene, attrs={"sampling": "points"})


def fit_cost(**config) -> dict[str, float]:
    """One full fit of the paper-point profiles: wall seconds and the fitted alpha, beta,
    domega0 relative to the truth."""
    from granflow_model_micropolar import MicropolarConfig, MicropolarModel

    cfg = MicropolarConfig(**config)
    profiles = paper_profiles()
    t0 = time.perf_counter()
    result = MicropolarModel().fit(profiles, cfg)
    seconds = time.perf_counter() - t0
    truth = paper_truth()
    out = {"fit_s": seconds}
    for name in ("alpha", "beta", "domega0"):
        value = result.parameters[name][0]
        out[f"fit_{name}_rel_error"] = float(abs(value / truth[name] - 1.0))
    return out


# ---------------------------------------------------------------------- knobs
def measure_series_order(settings: Sequence[float], quick: bool) -> list[Measurement]:
    case = paper_case()
    rows = []
    for k in settings:
        order = int(k)
        extra = {"alpha": case["alpha"], "b_eps2": case["b_eps2"]}
        # a fit per setting is the slow part: quick fits at the default only
        if not quick or k == converged_order():
            extra.update(fit_cost(solver="series", series_order=order, starts=2))
        rows.append(
            Measurement(
                setting=float(order),
                error=basis_error(case, solver="series", order=order),
                seconds=solve_seconds(case, solver="series", order=order),
                extra=extra,
            )
        )
    return rows


def measure_rtol(settings: Sequence[float], quick: bool) -> list[Measurement]:
    # every reference case: the paper point, stiff beta*eps^2 down to 1e-4 and alpha >= 1
    cases = reference_cases() if not quick else (paper_case(), reference_cases()[3])
    rows = []
    for rtol in settings:
        errors = {c["label"]: basis_error(c, solver="stable", rtol=rtol) for c in cases}
        seconds = float(np.mean([solve_seconds(c, solver="stable", rtol=rtol) for c in cases]))
        extra = {f"error[{label}]": e for label, e in errors.items()}
        if not quick or rtol == RTOL_DEFAULT:
            extra.update(fit_cost(solver="stable", rtol=rtol, starts=2))
        rows.append(
            Measurement(
                setting=float(rtol), error=max(errors.values()), seconds=seconds, extra=extra
            )  # fmt: skip
        )
    return rows


RTOL_DEFAULT = 1e-12


def _with_default(values: Sequence[float], default: float) -> tuple[float, ...]:
    return tuple(sorted(set(values) | {default}))


def series_order_knob() -> Knob:
    default = float(converged_order())
    return Knob(
        name="series_order",
        description="micropolar eta-series order K at the paper's point vs the mpmath reference",
        setting_label="K (series terms)",
        error_label="max rel. error of the spin basis",
        time_label="wall s per solve (11 points)",
        default=default,
        quick_settings=_with_default((2.0, 5.0, 10.0), default),
        full_settings=_with_default((1.0, 2.0, 3.0, 5.0, 8.0, 11.0, 14.0, 24.0), default),
        measure=measure_series_order,
        monotone="error",
        # at and beyond convergence the error is round-off (~1e-16), which need not fall
        slack=4.0,
        notes=(
            "the default (series_order unset) sums until the terms are negligible: "
            f"K = {int(default)} at alpha = 0.1, beta*eps^2 = {PAPER_B_EPS2:.4f}; "
            "extra: fit_s, the time of one full fit with that K (2 starts)",
        ),
    )


STABLE_RTOL = Knob(
    name="stable_rtol",
    description="micropolar stable solver tolerance vs the mpmath reference (all cases)",
    setting_label="rtol",
    error_label="max rel. error of the spin basis over the reference cases",
    time_label="wall s per solve (mean over cases)",
    default=RTOL_DEFAULT,
    quick_settings=(1e-4, 1e-8, 1e-12),
    full_settings=(1e-4, 1e-6, 1e-8, 1e-10, 1e-12, 1e-14),
    measure=measure_rtol,
    monotone="-error",
    slack=3.0,
    notes=(
        "cases: the paper point, beta*eps^2 = 1e-2 ... 1e-4, alpha = 0.5, 1, 1.5, 5 "
        "(quick: the paper point and beta*eps^2 = 1e-3)",
    ),
)
