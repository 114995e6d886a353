"""Synthetic profiles made from known model parameters (in memory, no files)."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.data import Field, ProfileSet, SceneMeta

#: the paper's point (Mitarai, Hayakawa & Nakanishi 2002): alpha, beta, mu/rho0, h, omega'(0)
#: (read as dimensional d omega/dy at y = 0). The paper gives neither omega(0) nor u(0): we take
#: a bounded spin far from the base (domega_inf = 0), which fixes omega(0) ~ -3.2, and u(0) = 2.
PAPER = dict(alpha=0.10, beta=0.12, mu_over_rho0=0.95, h=2.24, domega0=2.9, domega_inf=0.0, u0=2.0)
SIN_THETA = 0.45
N0 = 0.30


def paper_truth(**changes) -> dict:
    """Full micropolar parameter set at the paper's point: omega(0) is solved for from
    omega'(0) and the far-field slope (unless omega0 is given, then the slope is solved for)."""
    from granflow_model_micropolar.model import micropolar_fields
    from granflow_model_micropolar.solution import spin_basis
    from granflow_model_ns.flow import Scales

    p = {**PAPER, **changes}
    scene = SceneMeta(sin_theta=SIN_THETA)
    dummy = ProfileSet(y=np.zeros(1), fields={}, scene=scene)
    h = p["h"]
    b = p["beta"] / h**2
    basis, _ = spin_basis(p["alpha"], b, [0.0])
    sc = Scales.of(dummy, h, p["mu_over_rho0"])
    dw0 = p["domega0"] * h / sc.omega_s
    if "omega0" in changes:
        s = basis.slope_inf_from_domega0(p["omega0"] / sc.omega_s, dw0)
        p["domega_inf"] = s * sc.omega_s / h
    else:
        s = p["domega_inf"] * h / sc.omega_s
        p["omega0"] = (dw0 - s * basis.dV[0] - basis.dR[0]) / basis.dU[0] * sc.omega_s
    check = micropolar_fields(
        dummy,
        h=h,
        y=[0.0],
        **{k: p[k] for k in ("alpha", "beta", "mu_over_rho0", "omega0", "domega_inf", "u0")},
    )
    assert abs(check["domega0"] - p["domega0"]) < 1e-9
    return p


def synthetic_profiles(
    truth: dict,
    *,
    y=None,
    model: str = "micropolar",
    rng: np.random.Generator | None = None,
    u_err: float = 0.05,
    omega_err: float = 0.02,
    n_rel_err: float = 0.02,
    n0: float = N0,
    empty_layers: tuple[int, ...] = (),
) -> ProfileSet:
    """Profiles of n (exponential with the truth's h), u and omega from ``model``, with
    Gaussian noise of the stated standard errors when ``rng`` is given."""
    from granflow_model_micropolar.model import micropolar_fields
    from granflow_model_ns import ns_fields

    y = np.arange(0.5, 10.0, 1.0) if y is None else np.asarray(y, float)
    scene = SceneMeta(sin_theta=SIN_THETA)
    dummy = ProfileSet(y=y, fields={}, scene=scene)
    h = truth["h"]
    if model == "micropolar":
        f = micropolar_fields(
            dummy,
            h=h,
            y=y,
            **{
                k: truth[k] for k in ("alpha", "beta", "mu_over_rho0", "omega0", "domega_inf", "u0")
            },
        )
    else:
        f = ns_fields(dummy, h, truth["mu_over_rho0"], truth["u0"], y)
    n = n0 * np.exp(-y / h)
    errs = {"n": n_rel_err * n, "u": np.full(y.size, u_err), "omega": np.full(y.size, omega_err)}
    means = {"n": n, "u": f["u"], "omega": f["omega"]}
    fields = {}
    for name in ("n", "u", "omega"):
        mean = means[name].copy()
        if rng is not None:
            mean = mean + rng.normal(size=y.size) * errs[name]
        err = errs[name].copy()
        count = np.full(y.size, 200.0)
        for i in empty_layers:
            mean[i] = err[i] = np.nan
            count[i] = 0
        fields[name] = Field.known(name, mean, err, count)
    return ProfileSet(y=y, fields=fields, scene=scene)


@pytest.fixture
def paper():
    return paper_truth()


@pytest.fixture
def make_profiles():
    return synthetic_profiles


@pytest.fixture
def truth_at():
    return paper_truth
