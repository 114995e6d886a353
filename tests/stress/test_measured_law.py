"""The measured constitutive law (granflow.constitutive): the coefficients of an exact micropolar
fluid are recovered from its stresses, the delta-method errors match a Monte Carlo, and
`granflow fit --parameters measured` holds the measured α, β."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from granflow.cli import main
from granflow.constitutive import measure
from granflow.data import Field, ProfileSet, SceneMeta
from granflow.schema import write_profiles

from ..models.truth import N0, SIN_THETA, Truth, spin_solution, synthetic_profiles


def exact_fields(truth: Truth, y: np.ndarray) -> dict[str, np.ndarray]:
    """u, ω, their slopes and the stresses of the paper's micropolar fluid at points y:
    μ = (μ/ρ₀) ρ₀, μ_r = α μ e^{−2y/h}, μ_B = β σ² μ (eq. (16)), solved by solve_bvp."""
    h, b = truth.h, truth.b_eps2
    Y = y / h
    e = np.exp(-Y)
    sol = spin_solution(truth)
    w, dw = sol.sol(Y)
    x = truth.alpha * np.exp(-2 * Y)
    d2w = 2 * x / (b * (1 + x)) * (e + 2 * w)  # the spin equation itself
    u_s = truth.omega_s * h
    du = u_s / h * (e - 0.5 * b * d2w)
    omega = truth.omega_s * w
    domega = truth.omega_s / h * dw
    A0 = truth.u0 / u_s + 1.0 + 0.5 * b * sol.sol(0.0)[1]
    u = u_s * (-e - 0.5 * b * dw + A0)
    mu = truth.mu_over_rho0 * N0  # m = 1
    mu_r, mu_B = truth.alpha * mu * np.exp(-2 * Y), truth.beta * mu
    dev = du + 2 * omega
    return {
        "u": u, "omega": omega, "n": N0 * e, "T": np.full_like(y, h * (1 - SIN_THETA**2) ** 0.5),
        "stress_symmetric_xy": mu * du, "stress_antisymmetric": -2 * mu_r * dev,
        "couple_stress_yz": mu_B * domega, "mu": np.full_like(y, mu), "mu_r": mu_r,
        "mu_B": np.full_like(y, mu_B),
    }  # fmt: skip


def profiles(values: dict[str, np.ndarray], y: np.ndarray, errors: dict[str, float], width):
    fields = {}
    for name in ("u", "omega", "n", "T", "stress_symmetric_xy", "stress_antisymmetric",
                 "couple_stress_yz"):  # fmt: skip
        err = np.full(y.size, errors.get(name, 1e-9))
        fields[name] = Field.known(name, values[name], err, np.full(y.size, 100.0))
    return ProfileSet(y=y, fields=fields, scene=SceneMeta(sin_theta=SIN_THETA), layer_width=width)


def test_the_coefficients_of_an_exact_micropolar_fluid_are_recovered():
    truth = Truth()
    w = 0.05
    y = np.arange(0.5 * w, 6.0, w)
    exact = exact_fields(truth, y)
    c = measure(profiles(exact, y, {}, w), h=truth.h)
    inner = slice(2, -2)  # one-sided differences at the ends are first order in w
    for name in ("mu", "mu_r", "mu_B"):
        np.testing.assert_allclose(c.layers[name].mean[inner], exact[name][inner], rtol=2e-3,
                                   err_msg=name)  # fmt: skip
    np.testing.assert_allclose(
        c.layers["alpha"].mean[inner], truth.alpha * np.exp(-2 * y[inner] / truth.h), rtol=2e-3
    )
    np.testing.assert_allclose(c.layers["beta"].mean[inner], truth.beta, rtol=2e-3)
    assert c.summary["alpha0"][0] == pytest.approx(truth.alpha, rel=3e-3)
    assert c.summary["beta"][0] == pytest.approx(truth.beta, rel=3e-3)
    assert c.summary["alpha_over_beta"][0] == pytest.approx(truth.alpha / truth.beta, rel=5e-3)
    np.testing.assert_allclose(c.kinetic["mu"], np.sqrt(exact["T"]), rtol=1e-12)


def test_the_delta_method_errors_match_the_scatter_of_noisy_profiles():
    truth = Truth()
    y = np.arange(0.5, 6.0, 1.0)
    exact = exact_fields(truth, y)
    errors = {"u": 0.01, "omega": 0.01, "stress_symmetric_xy": 0.002,
              "stress_antisymmetric": 0.002, "couple_stress_yz": 0.0005}  # fmt: skip
    reported = measure(profiles(exact, y, errors, 1.0), h=truth.h)
    rng = np.random.default_rng(17)
    draws = {k: [] for k in ("mu", "mu_r", "mu_B", "alpha", "beta")}
    for _ in range(600):
        noisy = {k: v + errors.get(k, 0.0) * rng.standard_normal(v.shape) for k, v in
                 exact.items()}  # fmt: skip
        got = measure(profiles(noisy, y, errors, 1.0), h=truth.h)
        for k in draws:
            draws[k].append(got.layers[k].mean)
    for k, values in draws.items():
        lo, hi = np.percentile(values, [15.87, 84.13], axis=0)
        spread = 0.5 * (hi - lo)  # the 1σ half-width, robust to the tails of 1/x
        ok = reported.layers[k].resolved
        assert ok.sum() >= 3, k
        # first order in the noise: within 15 % where the denominator is resolved
        np.testing.assert_allclose(spread[ok], reported.layers[k].stderr[ok], rtol=0.15,
                                   err_msg=k)  # fmt: skip


def _fit(*args):
    return CliRunner().invoke(main, ["-q", *map(str, args)], catch_exceptions=False)


def test_fit_with_the_measured_alpha_beta(tmp_path):
    truth = Truth()
    ps = synthetic_profiles(truth, rng=np.random.default_rng(3))
    exact = exact_fields(truth, ps.y)
    for name in ("stress_symmetric_xy", "stress_antisymmetric", "couple_stress_yz"):
        ps.fields[name] = Field.known(name, exact[name], np.abs(exact[name]) * 1e-3 + 1e-6,
                                      np.full(ps.y.size, 100.0))  # fmt: skip
    path = tmp_path / "p.h5"
    write_profiles(path, ps)
    res = _fit("fit", path, "--model", "micropolar", "--parameters", "measured", "--json")
    assert res.exit_code == 0, res.output
    blob = json.loads(res.stdout)
    alpha, beta = blob["parameters"]["alpha"], blob["parameters"]["beta"]
    assert alpha["status"] == beta["status"] == "fixed"
    # held at what the profiles measure (the noise of u and ω moves it from the truth)
    measured = measure(ps, h=blob["parameters"]["h"]["value"]).summary
    assert alpha["value"] == pytest.approx(measured["alpha0"][0], rel=1e-9)
    assert alpha["stderr"] == pytest.approx(measured["alpha0"][1], rel=1e-9)
    assert beta["value"] == pytest.approx(measured["beta"][0], rel=1e-9)
    assert alpha["value"] == pytest.approx(truth.alpha, rel=0.3)
    assert set(blob["field_chi2"]) == {"u", "omega"}
    assert blob["chi2_dof"] < 3.0


def test_fit_measured_without_stress_profiles_is_refused_clearly(tmp_path):
    path = tmp_path / "p.h5"
    write_profiles(path, synthetic_profiles(Truth(), rng=np.random.default_rng(4)))
    res = _fit("fit", path, "--model", "micropolar", "--parameters", "measured")
    assert res.exit_code == 3
    assert "contact_stress" in res.output and "stress_antisymmetric" in res.output


def test_the_coefficients_are_stored_with_the_profiles_and_documented(tmp_path):
    import h5py

    from granflow.schema import add_constitutive, read_profiles

    truth = Truth()
    w = 0.05
    y = np.arange(0.5 * w, 6.0, w)
    ps = profiles(exact_fields(truth, y), y, {}, w)
    path = tmp_path / "p.h5"
    write_profiles(path, ps)
    c = measure(ps, h=truth.h)
    add_constitutive(path, c)
    add_constitutive(path, c)  # replaced, not duplicated
    doc = (Path(__file__).resolve().parents[2] / "docs" / "schema.md").read_text()
    with h5py.File(path) as f:
        g = f["constitutive"]
        assert g.attrs["beta"] == c.summary["beta"][0] and g.attrs["h"] == truth.h
        for name, est in c.layers.items():
            np.testing.assert_array_equal(g[name]["mean"][()], est.mean)
            np.testing.assert_array_equal(g[name]["resolved"][()], est.resolved)
            assert g[name]["stderr"].dims[0][0].name == "/layers/y"
        names = []
        g.visit(names.append)
        for name in names:
            parts = name.split("/")
            if parts[0] in c.layers or parts[0] == "kinetic" and len(parts) == 2:
                parts[-1 if parts[0] == "kinetic" else 0] = "<coefficient>"
            assert f"`constitutive/{'/'.join(parts)}`" in doc, name
        for attr in g.attrs:
            assert f"`{attr}`" in doc, attr
    assert read_profiles(path).y.size == y.size  # readers of the profiles are unaffected
