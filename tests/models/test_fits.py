"""Fits recover known parameters; bad and hard inputs give a right answer or a clear error."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from granflow_model_density import DensityConfig, DensityModel
from granflow_model_micropolar import MicropolarConfig, MicropolarModel
from granflow_model_ns import NavierStokesConfig, NavierStokesModel

from granflow.fitting import FitError

COS_THETA = math.sqrt(1 - 0.45**2)


def _no_nan(result):
    blob = json.dumps(result.to_json(), allow_nan=False)  # raises on NaN/inf
    assert '"model"' in blob
    for name, (value, _) in result.parameters.items():
        assert math.isfinite(value), name


# ---------------------------------------------------------------- density
def test_density_noise_free_recovers_h_and_T(paper, make_profiles):
    r = DensityModel().fit(make_profiles(paper), DensityConfig())
    assert r.parameters["h"][0] == pytest.approx(2.24, rel=1e-10)
    assert r.parameters["T"][0] == pytest.approx(COS_THETA * 2.24, rel=1e-10)
    assert r.parameters["n0"][0] == pytest.approx(0.30, rel=1e-10)
    assert r.chi2 < 1e-18
    _no_nan(r)


def test_density_noisy_errors_cover_truth_at_the_stated_rate(paper, make_profiles):
    rng = np.random.default_rng(7)
    inside, n = 0, 300
    pulls = []
    for _ in range(n):
        r = DensityModel().fit(make_profiles(paper, rng=rng), DensityConfig())
        h, dh = r.parameters["h"]
        pulls.append((h - 2.24) / dh)
        inside += abs(h - 2.24) < dh
    # 68.3% within 1 sigma; binomial sd for 300 draws is 2.7%
    assert 0.60 < inside / n < 0.76
    assert np.std(pulls) == pytest.approx(1.0, abs=0.12)


def test_density_masks_empty_layers(paper, make_profiles):
    full = make_profiles(paper)
    holes = make_profiles(paper, empty_layers=(2, 5))
    r = DensityModel().fit(holes, DensityConfig())
    assert r.info["masked_layers"] == 2 and r.info["n_layers"] == full.y.size - 2
    assert r.parameters["h"][0] == pytest.approx(2.24, rel=1e-10)


def test_density_increasing_profile_is_a_clear_error(paper, make_profiles):
    ps = make_profiles(paper)
    ps.fields["n"].mean[:] = ps.fields["n"].mean[::-1]
    with pytest.raises(FitError, match="does not decrease"):
        DensityModel().fit(ps, DensityConfig())


def test_missing_errors_named_and_unweighted_fit_offered(paper, make_profiles):
    ps = make_profiles(paper)
    ps.fields["n"].stderr[3] = np.nan
    with pytest.raises(FitError, match=r"'n'.*y = 3\.5.*weights = 'none'"):
        DensityModel().fit(ps, DensityConfig())
    r = DensityModel().fit(ps, DensityConfig(weights="none"))
    assert r.parameters["h"][0] == pytest.approx(2.24, rel=1e-8)


# ---------------------------------------------------------------- Navier-Stokes
def test_navier_stokes_noise_free_recovery(paper, make_profiles):
    truth = dict(paper, mu_over_rho0=0.8, u0=1.5)
    ps = make_profiles(truth, model="navier-stokes")
    r = NavierStokesModel().fit(ps, NavierStokesConfig())
    assert r.parameters["mu_over_rho0"][0] == pytest.approx(0.8, rel=1e-9)
    assert r.parameters["u0"][0] == pytest.approx(1.5, rel=1e-9)
    # A0 = 1 + u0/u_s, u_s = g h^2 sin(theta)/(mu/rho0)
    assert r.parameters["A0"][0] == pytest.approx(1 + 1.5 * 0.8 / (2.24**2 * 0.45), rel=1e-9)
    assert r.chi2 < 1e-15
    assert r.curves["spin_deviation"] == pytest.approx(np.zeros(ps.y.size))
    _no_nan(r)


def test_navier_stokes_fails_on_micropolar_spin_data(paper, make_profiles):
    ps = make_profiles(paper)
    ns = NavierStokesModel().fit(ps, NavierStokesConfig())
    mp = MicropolarModel().fit(ps, MicropolarConfig(starts=1))
    assert mp.chi2 < 1e-12 < 100 < ns.chi2


# ---------------------------------------------------------------- micropolar
def test_micropolar_noise_free_recovers_the_papers_point(paper, make_profiles):
    r = MicropolarModel().fit(make_profiles(paper), MicropolarConfig())
    p = r.parameters
    for name in ("alpha", "beta", "mu_over_rho0", "omega0", "u0", "domega0"):
        assert p[name][0] == pytest.approx(paper[name], rel=1e-6), name
    assert p["domega0"][0] == pytest.approx(2.9, rel=1e-6)
    assert p["h"][0] == pytest.approx(2.24, rel=1e-10)
    assert r.info["solver"] == "series" and "converges" in r.info["solver_reason"]
    assert p["c_beta"][0] == pytest.approx(8 * 0.12)
    assert p["c_alpha"][0] == pytest.approx(0.10 / 0.09)
    _no_nan(r)


def test_micropolar_reports_the_alpha_beta_degeneracy(paper, make_profiles):
    r = MicropolarModel().fit(make_profiles(paper), MicropolarConfig(starts=1))
    assert any("alpha-beta degeneracy" in w for w in r.warnings)
    corr = np.array(r.info["correlation"])
    ia, ib = r.free.index("alpha"), r.free.index("beta")
    assert corr[ia, ib] > 0.9
    ratio, dratio = r.parameters["alpha_over_beta"]
    assert dratio / ratio < r.parameters["alpha"][1] / r.parameters["alpha"][0]


def test_micropolar_noisy_uncertainties_cover_truth(paper, make_profiles):
    """80 noisy synthetic data sets at the paper's point, errors small enough for the linearised
    covariance to apply (u 0.005, omega 0.002, n 0.2%): the reported 1-sigma errors (which include
    h's uncertainty) contain the truth at the Gaussian rate, 68.3%."""
    rng = np.random.default_rng(1000)
    names = ("alpha", "beta", "mu_over_rho0", "omega0", "u0", "domega0", "alpha_over_beta")
    truth = dict(paper, alpha_over_beta=paper["alpha"] / paper["beta"])
    hits = {k: 0 for k in names}
    n = 80
    for _ in range(n):
        ps = make_profiles(paper, rng=rng, u_err=0.005, omega_err=0.002, n_rel_err=0.002)
        r = MicropolarModel().fit(ps, MicropolarConfig(starts=1))
        _no_nan(r)
        for k in names:
            v, e = r.parameters[k]
            hits[k] += abs(v - truth[k]) < e
    # binomial sd for 80 draws is 5.2%: each within 3 sd, the mean of the seven within 2 sd
    for k in names:
        assert 0.52 < hits[k] / n < 0.84, (k, hits[k] / n)
    assert np.mean([hits[k] / n for k in names]) == pytest.approx(0.683, abs=0.08)


def test_micropolar_realistic_noise_alpha_may_be_only_a_limit(paper, make_profiles):
    """With errors like a short DEM run's, the data fix alpha/beta but not alpha (the paper's
    remark): when alpha runs to its bound the fit says so and reports no finite error for it."""
    rng = np.random.default_rng(1000)
    seen_bound = False
    for _ in range(12):
        r = MicropolarModel().fit(make_profiles(paper, rng=rng), MicropolarConfig(starts=1))
        _no_nan(r)
        if any("alpha ran to its bound" in w for w in r.warnings):
            seen_bound = True
            assert not math.isfinite(r.parameters["alpha"][1])
            assert r.to_json()["parameters"]["alpha"]["stderr"] is None
        else:
            assert any("degeneracy" in w or "correlated" in w for w in r.warnings)
    assert seen_bound


@pytest.mark.parametrize("alpha", [1.0, 1.5, 5.0])
def test_micropolar_recovers_alpha_at_or_above_one(paper, make_profiles, truth_at, alpha):
    truth = truth_at(alpha=alpha, beta=0.3)
    r = MicropolarModel().fit(make_profiles(truth), MicropolarConfig(starts=1))
    assert r.parameters["alpha"][0] == pytest.approx(alpha, rel=1e-5)
    assert r.parameters["beta"][0] == pytest.approx(0.3, rel=1e-5)
    assert r.info["solver"] == "stable" and "alpha" in r.info["solver_reason"]
    _no_nan(r)


@pytest.mark.parametrize("b_eps2", [1e-2, 1e-3])
def test_micropolar_recovers_small_beta_eps2(paper, make_profiles, truth_at, b_eps2):
    beta = b_eps2 * 2.24**2
    truth = truth_at(beta=beta)
    ps = make_profiles(truth)
    r = MicropolarModel().fit(ps, MicropolarConfig(starts=1))
    assert r.parameters["b_eps2"][0] == pytest.approx(b_eps2, rel=1e-4)
    assert r.parameters["omega0"][0] == pytest.approx(truth["omega0"], rel=1e-6)
    assert r.chi2 < 1e-10
    _no_nan(r)


@pytest.mark.slow
def test_micropolar_unresolved_boundary_layer_is_reported_not_invented(make_profiles, truth_at):
    """beta*eps^2 = 1e-4: the spin boundary layer (0.02 sigma) is far thinner than the layers
    (1 sigma), so the data cannot fix alpha, beta. The fit must describe the data, contain the
    truth within its (large) errors and say that the parameters are not determined (~20 s)."""
    truth = truth_at(beta=1e-4 * 2.24**2)
    r = MicropolarModel().fit(make_profiles(truth), MicropolarConfig(starts=1))
    assert r.chi2 < 1e-6
    b, db = r.parameters["b_eps2"]
    assert abs(b - 1e-4) < db
    assert any("not determined" in w for w in r.warnings)
    _no_nan(r)


def test_domain_to_Y_20(paper, make_profiles):
    y = np.arange(0.5, 45.0, 1.0)  # Y = y/h up to ~20
    r = MicropolarModel().fit(make_profiles(paper, y=y), MicropolarConfig(starts=1))
    assert r.parameters["mu_over_rho0"][0] == pytest.approx(0.95, rel=1e-6)
    _no_nan(r)


def test_empty_layers_are_masked(paper, make_profiles):
    ps = make_profiles(paper, empty_layers=(1, 4))
    r = MicropolarModel().fit(ps, MicropolarConfig(starts=1))
    assert r.info["n_data"] == 2 * (ps.y.size - 2)
    assert r.parameters["alpha"][0] == pytest.approx(0.10, rel=1e-5)
    assert np.all(np.isfinite(r.curves["omega"]))


def test_fewer_layers_than_parameters_is_a_clear_error(paper, make_profiles):
    ps = make_profiles(paper, y=[0.5, 1.5, 2.5])
    with pytest.raises(FitError, match="cannot determine 6 free parameters"):
        MicropolarModel().fit(ps, MicropolarConfig())


@pytest.mark.parametrize(
    "model,config", [(NavierStokesModel, NavierStokesConfig), (MicropolarModel, MicropolarConfig)]
)
def test_flat_velocity_is_a_clear_error(paper, make_profiles, model, config):
    ps = make_profiles(paper)
    ps.fields["u"].mean[:] = 2.0
    with pytest.raises(FitError, match="shear"):
        model().fit(ps, config())


def test_very_noisy_data_give_finite_values_and_warnings(paper, make_profiles):
    rng = np.random.default_rng(3)
    ps = make_profiles(paper, rng=rng, u_err=0.5, omega_err=0.3)
    r = MicropolarModel().fit(ps, MicropolarConfig(starts=3))
    _no_nan(r)
    assert r.warnings  # something is said about what the data cannot determine
    assert all(np.isfinite(c).all() for c in r.curves.values())


def test_kinetic_estimates(paper, make_profiles):
    ps = make_profiles(paper)
    r = MicropolarModel().fit(ps, MicropolarConfig(parameters="kinetic"))
    assert "alpha" not in r.free and "beta" not in r.free
    assert r.parameters["alpha"][0] == pytest.approx(0.30**2, rel=1e-8)
    assert r.parameters["beta"][0] == 0.125
    assert r.parameters["mu_over_rho0"][0] == pytest.approx(0.95, rel=0.1)
    _no_nan(r)


def test_couple_stress_free_surface(paper, make_profiles, truth_at):
    assert paper["domega_inf"] == 0.0  # the paper point is generated with a bounded spin
    ps = make_profiles(paper)
    r = MicropolarModel().fit(ps, MicropolarConfig(boundary="couple-stress-free", starts=1))
    assert "domega_inf" not in r.free
    assert r.parameters["domega_inf"] == (0.0, 0.0)
    assert r.parameters["alpha"][0] == pytest.approx(0.10, rel=1e-5)


def test_json_has_the_documented_shape(paper, make_profiles):
    r = MicropolarModel().fit(make_profiles(paper), MicropolarConfig(starts=1))
    blob = r.to_json()
    assert set(blob) >= {"model", "parameters", "chi2_dof", "warnings"}
    for name in ("h", "T", "alpha", "beta", "mu_over_rho0", "domega0", "u0", "omega0", "A0"):
        assert set(blob["parameters"][name]) == {"value", "stderr"}


def test_flat_spin_means_no_coupling(paper, make_profiles):
    """omega(y) constant: the only micropolar solution is the decoupled one (alpha -> 0), which
    the fit must report as a limit, not as a number."""
    ps = make_profiles(paper)
    ps.fields["omega"].mean[:] = -0.4
    r = MicropolarModel().fit(ps, MicropolarConfig(starts=1))
    _no_nan(r)
    alpha, dalpha = r.parameters["alpha"]
    assert alpha < 1e-3 or dalpha > alpha
    assert any("alpha" in w for w in r.warnings)


def test_evaluate_gives_scaled_and_dimensional_fields_on_any_grid(paper, make_profiles):
    ps = make_profiles(paper)
    model, cfg = MicropolarModel(), MicropolarConfig(starts=1)
    r = model.fit(ps, cfg)
    y = np.linspace(0, 25, 101)  # beyond the data too
    f = model.evaluate(r, y, ps, cfg)
    h, mu = r.parameters["h"][0], r.parameters["mu_over_rho0"][0]
    omega_s = 0.45 * h / mu
    assert f["omega"] == pytest.approx(omega_s * f["omega_scaled"])
    assert f["u"] == pytest.approx(omega_s * h * f["u_scaled"])
    assert f["omega"][0] == pytest.approx(r.parameters["omega0"][0])
    assert f["u"][0] == pytest.approx(r.parameters["u0"][0])
    # spin deviation = -du/dy/2 - omega, checked by finite differences of u
    dudy = np.gradient(f["u"], y)
    assert f["spin_deviation"][5:-5] == pytest.approx((-0.5 * dudy - f["omega"])[5:-5], abs=2e-3)
    ns = NavierStokesModel()
    rn = ns.fit(ps, NavierStokesConfig())
    fn = ns.evaluate(rn, y, ps, NavierStokesConfig())
    assert fn["omega"][1:-1] == pytest.approx(-0.5 * np.gradient(fn["u"], y)[1:-1], abs=2e-3)


def test_empty_layer_below_the_origin_gets_no_curve(paper, make_profiles):
    from granflow.data import Field, ProfileSet

    ps = make_profiles(paper)
    y = np.concatenate([[-0.5], ps.y])
    fields = {}
    for name, f in ps.fields.items():
        fields[name] = Field.known(
            name,
            np.concatenate([[np.nan], f.mean]),
            np.concatenate([[np.nan], f.stderr]),
            np.concatenate([[0.0], f.count]),
        )
    r = MicropolarModel().fit(ProfileSet(y=y, fields=fields, scene=ps.scene), MicropolarConfig())
    assert np.isnan(r.curves["omega"][0]) and np.all(np.isfinite(r.curves["omega"][1:]))
    assert r.parameters["alpha"][0] == pytest.approx(0.10, rel=1e-5)
