"""Fits recover known parameters from independently made profiles; bad and hard inputs give a
right answer or a clear error. The truth is ``truth.py`` (solve_bvp, quad, DEM-like noise),
never the code under test; no test asserts which minimum or bound an optimiser reaches."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from granflow_model_density import DensityConfig, DensityModel
from granflow_model_micropolar import MicropolarConfig, MicropolarModel
from granflow_model_ns import NavierStokesConfig, NavierStokesModel

from granflow.fitting import DataError, FitError

from .truth import N0, omega0

COS_THETA = math.sqrt(1 - 0.45**2)
STATUSES = {"determined", "at a bound", "undetermined", "fixed"}
QUICK = MicropolarConfig(starts=1, limits="never")


def _no_nan(result):
    blob = json.dumps(result.to_json(), allow_nan=False)  # raises on NaN/inf
    assert '"model"' in blob
    for name, (value, _) in result.parameters.items():
        assert math.isfinite(value), name
        assert result.status(name) in STATUSES, name


# ---------------------------------------------------------------- density
def test_density_noise_free_recovers_h_and_T(paper, make_profiles):
    r = DensityModel().fit(make_profiles(paper), DensityConfig())
    assert r.parameters["h"][0] == pytest.approx(2.24, rel=1e-9)
    assert r.parameters["T"][0] == pytest.approx(COS_THETA * 2.24, rel=1e-9)
    assert r.parameters["n0"][0] == pytest.approx(N0, rel=1e-9)
    assert r.chi2 < 1e-12
    assert r.status("h") == "determined"
    _no_nan(r)


def test_density_at_the_layer_centres_is_off_by_the_layer_average_of_an_exponential(
    paper, make_profiles
):
    """The mean of n0 e^{-y/h} over a layer is (2h/w) sinh(w/2h) times its centre value: a
    centre-evaluated fit keeps h and overestimates n0 by exactly that factor."""
    ps = make_profiles(paper)
    r = DensityModel().fit(ps, DensityConfig(measurement="centre"))
    assert r.parameters["h"][0] == pytest.approx(2.24, rel=1e-9)
    factor = 2 * 2.24 * math.sinh(1 / (2 * 2.24))
    assert r.parameters["n0"][0] == pytest.approx(N0 * factor, rel=1e-9)


def test_density_masks_empty_layers(paper, make_profiles):
    full = make_profiles(paper)
    holes = make_profiles(paper, empty_layers=(2, 5))
    r = DensityModel().fit(holes, DensityConfig())
    assert r.info["masked_layers"] == 2 and r.info["n_layers"] == full.y.size - 2
    assert r.parameters["h"][0] == pytest.approx(2.24, rel=1e-9)


def test_density_increasing_profile_is_a_clear_error(paper, make_profiles):
    ps = make_profiles(paper)
    ps.fields["n"].mean[:] = ps.fields["n"].mean[::-1]
    with pytest.raises(FitError, match="does not decrease"):
        DensityModel().fit(ps, DensityConfig())


def test_a_layer_without_error_is_left_out_with_a_warning_naming_it(paper, make_profiles):
    ps = make_profiles(paper)
    ps.fields["n"].stderr[3] = np.nan
    r = DensityModel().fit(ps, DensityConfig())
    assert any("'n'" in w and "y = 3.5" in w and "left out" in w for w in r.warnings)
    assert r.info["n_layers"] == ps.y.size - 1
    assert r.parameters["h"][0] == pytest.approx(2.24, rel=1e-9)
    r = DensityModel().fit(ps, DensityConfig(weights="none"))
    assert r.parameters["h"][0] == pytest.approx(2.24, rel=1e-8)


# ---------------------------------------------------------------- Navier-Stokes
def test_navier_stokes_noise_free_recovery(paper, make_profiles, truth_at):
    truth = truth_at(model="navier-stokes", mu_over_rho0=0.8, u0=1.5)
    ps = make_profiles(truth)
    r = NavierStokesModel().fit(ps, NavierStokesConfig())
    assert r.parameters["mu_over_rho0"][0] == pytest.approx(0.8, rel=1e-8)
    assert r.parameters["u0"][0] == pytest.approx(1.5, rel=1e-8)
    # A0 = 1 + u0/u_s, u_s = g h^2 sin(theta)/(mu/rho0)
    assert r.parameters["A0"][0] == pytest.approx(1 + 1.5 * 0.8 / (2.24**2 * 0.45), rel=1e-8)
    assert r.chi2 < 1e-12
    _no_nan(r)


def test_navier_stokes_fails_on_micropolar_spin_data(paper, make_profiles):
    ps = make_profiles(paper)
    ns = NavierStokesModel().fit(ps, NavierStokesConfig())
    mp = MicropolarModel().fit(ps, QUICK)
    assert mp.chi2 < 1e-10 < 100 < ns.chi2


# ---------------------------------------------------------------- micropolar
@pytest.mark.parametrize("point", [{}, {"alpha": 1.5, "beta": 0.06}])
def test_micropolar_noise_free_layer_averages_give_the_truth(paper, make_profiles, truth_at, point):
    """The issue's acceptance: layer-averaged profiles at the paper's point and at alpha = 1.5
    are fitted to alpha, beta within 3 %, mu/rho0 within 1 %, omega'(0) within 3 %."""
    truth = truth_at(**point)
    r = MicropolarModel().fit(make_profiles(truth), MicropolarConfig(limits="never"))
    p = r.parameters
    assert p["alpha"][0] == pytest.approx(truth.alpha, rel=0.03)
    assert p["beta"][0] == pytest.approx(truth.beta, rel=0.03)
    assert p["mu_over_rho0"][0] == pytest.approx(truth.mu_over_rho0, rel=0.01)
    assert p["domega0"][0] == pytest.approx(truth.domega0, rel=0.03)
    assert p["omega0"][0] == pytest.approx(omega0(truth), rel=1e-3)
    assert p["h"][0] == pytest.approx(truth.h, rel=1e-9)
    _no_nan(r)


def test_micropolar_centre_evaluation_is_biased_near_the_base(paper, make_profiles):
    """The same data fitted with the model at the layer centres miss omega'(0) by far more than
    3 % (the size of the bias the forward model removes, docs/models.md)."""
    centre = QUICK.model_copy(update={"measurement": "centre"})
    r = MicropolarModel().fit(make_profiles(paper), centre)
    assert abs(r.parameters["domega0"][0] / paper.domega0 - 1) > 0.1
    assert r.chi2 > 1e-6  # the point model cannot match layer means exactly


def test_micropolar_series_solver_is_chosen_at_the_papers_point(paper, make_profiles):
    r = MicropolarModel().fit(make_profiles(paper), QUICK)
    assert r.info["solver"] == "series" and "converges" in r.info["solver_reason"]
    assert r.parameters["c_beta"][0] == pytest.approx(8 * r.parameters["beta"][0])
    assert r.parameters["c_alpha"][0] == pytest.approx(r.parameters["alpha"][0] / N0**2)


def test_micropolar_reports_the_alpha_beta_degeneracy(paper, make_profiles):
    r = MicropolarModel().fit(make_profiles(paper), MicropolarConfig(starts=1))
    assert any("alpha-beta degeneracy" in w for w in r.warnings)
    corr = np.array(r.info["correlation"])
    ia, ib = r.free.index("alpha"), r.free.index("beta")
    assert corr[ia, ib] > 0.9
    ratio, dratio = r.parameters["alpha_over_beta"]
    assert dratio / ratio < r.parameters["alpha"][1] / r.parameters["alpha"][0]
    # the Jacobian is degenerate: the profile likelihood gives the limits
    details = r.info["parameter_details"]
    for key in ("alpha", "beta", "alpha_over_beta"):
        assert {"lower_95", "upper_95"} <= set(details[key]), key
    lo, hi = details["alpha_over_beta"]["lower_95"], details["alpha_over_beta"]["upper_95"]
    assert lo < paper.alpha / paper.beta < hi


def test_micropolar_realistic_noise_every_number_has_an_honest_status(paper, make_profiles):
    """Errors and correlations like a 500 tau DEM profile: whatever minimum or bound the
    optimiser reaches, every reported number carries a status, a parameter at a bound has no
    finite error and a profile-likelihood limit, an undetermined one is never 'determined',
    and the degeneracy is named."""
    rng = np.random.default_rng(1000)
    for _ in range(6):
        r = MicropolarModel().fit(make_profiles(paper, rng=rng), MicropolarConfig(starts=2))
        _no_nan(r)
        details = r.info["parameter_details"]
        blob = r.to_json()["parameters"]
        for key in ("alpha", "beta"):
            status = r.status(key)
            value, err = r.parameters[key]
            if status == "at a bound":
                assert not math.isfinite(err) and blob[key]["stderr"] is None
            if status != "determined":
                assert "upper_95" in details[key] and "lower_95" in details[key]
            else:
                assert math.isfinite(err) and err <= value
        assert any("degeneracy" in w or "correlated" in w for w in r.warnings)


@pytest.mark.parametrize("alpha", [1.0, 5.0])
def test_micropolar_recovers_alpha_at_or_above_one(make_profiles, truth_at, alpha):
    truth = truth_at(alpha=alpha, beta=0.3)
    r = MicropolarModel().fit(make_profiles(truth), QUICK)
    assert r.parameters["alpha"][0] == pytest.approx(alpha, rel=1e-4)
    assert r.parameters["beta"][0] == pytest.approx(0.3, rel=1e-4)
    assert r.info["solver"] == "stable" and "alpha" in r.info["solver_reason"]
    _no_nan(r)


@pytest.mark.parametrize("b_eps2", [1e-2, 1e-3])
def test_micropolar_recovers_small_beta_eps2(make_profiles, truth_at, b_eps2):
    truth = truth_at(beta=b_eps2 * 2.24**2)
    r = MicropolarModel().fit(make_profiles(truth), QUICK)
    assert r.parameters["b_eps2"][0] == pytest.approx(b_eps2, rel=1e-3)
    assert r.parameters["omega0"][0] == pytest.approx(omega0(truth), rel=1e-5)
    assert r.chi2 < 1e-8
    _no_nan(r)


@pytest.mark.slow
def test_micropolar_unresolved_boundary_layer_is_reported_not_invented(make_profiles, truth_at):
    """beta*eps^2 = 1e-4: the spin boundary layer (0.02 sigma) is far thinner than the layers
    (1 sigma), so the data cannot fix alpha, beta. The fit must describe the data and say that
    the parameters are not determined."""
    truth = truth_at(beta=1e-4 * 2.24**2)
    r = MicropolarModel().fit(make_profiles(truth), MicropolarConfig(starts=1))
    assert r.chi2 < 1e-4
    assert r.status("alpha") != "determined" or r.status("beta") != "determined"
    _no_nan(r)


def test_domain_to_Y_20(paper, make_profiles):
    y = np.arange(0.5, 45.0, 1.0)  # Y = y/h up to ~20
    r = MicropolarModel().fit(make_profiles(paper, y=y), QUICK)
    assert r.parameters["mu_over_rho0"][0] == pytest.approx(0.95, rel=1e-5)
    _no_nan(r)


def test_empty_layers_are_masked(paper, make_profiles):
    ps = make_profiles(paper, empty_layers=(1, 4))
    r = MicropolarModel().fit(ps, QUICK)
    assert r.info["n_data"] == 2 * (ps.y.size - 2)
    assert r.parameters["alpha"][0] == pytest.approx(0.10, rel=1e-4)
    ok = np.ones(ps.y.size, bool)
    ok[[1, 4]] = False
    assert np.all(np.isfinite(r.curves["omega"][ok]))


def test_fewer_layers_than_parameters_is_bad_input(paper, make_profiles):
    ps = make_profiles(paper, y=[0.5, 1.5, 2.5])
    with pytest.raises(DataError, match="cannot determine 6 free parameters") as exc:
        MicropolarModel().fit(ps, MicropolarConfig())
    assert exc.value.exit_code == 2


@pytest.mark.parametrize(
    "model,config", [(NavierStokesModel, NavierStokesConfig), (MicropolarModel, MicropolarConfig)]
)
def test_flat_velocity_is_a_clear_error(paper, make_profiles, model, config):
    ps = make_profiles(paper)
    ps.fields["u"].mean[:] = 2.0
    with pytest.raises((DataError, FitError), match="shear"):
        model().fit(ps, config())


def test_very_noisy_data_give_finite_values_and_warnings(paper, make_profiles):
    rng = np.random.default_rng(3)
    errors = {"n": 0.02 * N0 * np.exp(-np.arange(0.5, 10, 1) / 2.24), "u": np.full(10, 0.5),
              "omega": np.full(10, 0.3)}  # fmt: skip
    ps = make_profiles(paper, rng=rng, errors=errors)
    r = MicropolarModel().fit(ps, MicropolarConfig(starts=3))
    _no_nan(r)
    assert r.warnings  # something is said about what the data cannot determine
    assert all(np.isfinite(c[ps.y >= 0]).all() for c in r.curves.values())


def test_kinetic_estimates(paper, make_profiles):
    ps = make_profiles(paper)
    r = MicropolarModel().fit(ps, MicropolarConfig(parameters="kinetic"))
    assert "alpha" not in r.free and "beta" not in r.free
    assert r.parameters["alpha"][0] == pytest.approx(N0**2, rel=1e-8)
    assert r.parameters["beta"][0] == 0.125
    assert r.status("beta") == "fixed"
    assert r.parameters["mu_over_rho0"][0] == pytest.approx(0.95, rel=0.1)
    _no_nan(r)


def test_couple_stress_free_surface(paper, make_profiles):
    assert paper.domega_inf == 0.0  # the paper point is generated with a bounded spin
    ps = make_profiles(paper)
    r = MicropolarModel().fit(ps, MicropolarConfig(boundary="couple-stress-free", starts=1))
    assert "domega_inf" not in r.free
    assert r.parameters["domega_inf"] == (0.0, 0.0)
    assert r.parameters["alpha"][0] == pytest.approx(0.10, rel=1e-4)


def test_json_has_the_documented_shape(paper, make_profiles):
    r = MicropolarModel().fit(make_profiles(paper), QUICK)
    blob = r.to_json()
    assert set(blob) >= {"model", "parameters", "chi2_dof", "warnings", "uncertainty"}
    for name in ("h", "T", "alpha", "beta", "mu_over_rho0", "domega0", "u0", "omega0", "A0"):
        assert {"value", "stderr", "status", "stderr_unscaled"} <= set(blob["parameters"][name])
    assert blob["uncertainty"]["covariance"] == "full"


def test_flat_spin_means_no_coupling(paper, make_profiles):
    """omega(y) constant: the only micropolar solution is the decoupled one (alpha -> 0), which
    the fit must report as a limit, not as a number."""
    ps = make_profiles(paper)
    ps.fields["omega"].mean[:] = -0.4
    r = MicropolarModel().fit(ps, MicropolarConfig(starts=1))
    _no_nan(r)
    assert r.status("alpha") != "determined"
    assert any("alpha" in w for w in r.warnings)


def test_ten_times_too_small_errors_do_not_shrink_the_errors_of_a_rejected_fit(
    paper, make_profiles
):
    """Same noisy profiles with errors declared 10x too small: the fit is rejected (p < 0.01)
    and reports errors scaled by sqrt(chi2/dof), so they do not shrink 10x; the unscaled ones
    beside them do."""
    rng = np.random.default_rng(11)
    honest = make_profiles(paper, rng=np.random.default_rng(11))
    small = make_profiles(paper, rng=rng, declared=0.1)
    for model, cfg in ((MicropolarModel(), QUICK), (NavierStokesModel(), NavierStokesConfig())):
        a, b = model.fit(honest, cfg), model.fit(small, cfg)
        assert b.info["uncertainty"]["p_value"] < 0.01
        assert b.info["uncertainty"]["error_scale"] > 3
        assert any("scaled by sqrt(chi2/dof)" in w for w in b.warnings)
        for name in ("mu_over_rho0", "domega0", "h"):
            ratio = b.parameters[name][1] / a.parameters[name][1]
            raw = b.info["parameter_details"][name]["stderr_unscaled"] / a.parameters[name][1]
            assert ratio > 0.3, (name, ratio)
            assert raw < 0.2, (name, raw)  # the unscaled Jacobian error did shrink


def test_full_covariance_is_used_and_diagonal_is_a_choice(paper, make_profiles):
    ps = make_profiles(paper, rng=np.random.default_rng(4))
    full = NavierStokesModel().fit(ps, NavierStokesConfig())
    diag = NavierStokesModel().fit(ps, NavierStokesConfig(covariance="diagonal"))
    assert full.info["uncertainty"]["covariance"] == "full"
    assert 0 <= full.info["uncertainty"]["shrinkage"] <= 1
    assert diag.info["uncertainty"]["covariance"] == "diagonal"
    assert full.chi2 != pytest.approx(diag.chi2)
    ps.covariance = None  # e.g. CSV input: diagonal, with a note
    r = NavierStokesModel().fit(ps, NavierStokesConfig())
    assert r.info["uncertainty"]["covariance"] == "diagonal"
    assert any("no between-layer covariance" in w for w in r.warnings)


def test_evaluate_gives_scaled_and_dimensional_fields_on_any_grid(paper, make_profiles):
    ps = make_profiles(paper)
    model, cfg = MicropolarModel(), QUICK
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


def test_curves_are_the_model_as_measured(paper, make_profiles):
    """FitResult.curves hold the model's layer means: at the truth they equal the
    independently computed layer means of the data (to the reference's accuracy)."""
    ps = make_profiles(paper)
    r = MicropolarModel().fit(ps, QUICK)
    for name in ("u", "omega"):
        assert r.curves[name] == pytest.approx(ps.fields[name].mean, rel=1e-7, abs=1e-9)


def test_empty_layer_below_the_origin_gets_no_curve(paper, make_profiles):
    from granflow.data import Field, ProfileSet

    ps = make_profiles(paper, with_covariance=False)
    y = np.concatenate([[-0.5], ps.y])
    fields = {}
    for name, f in ps.fields.items():
        fields[name] = Field.known(
            name,
            np.concatenate([[1.0], f.mean]),  # data below the origin: never fitted
            np.concatenate([[0.01], f.stderr]),
            np.concatenate([[50.0], f.count]),
        )
    r = MicropolarModel().fit(ProfileSet(y=y, fields=fields, scene=ps.scene), QUICK)
    assert np.isnan(r.curves["omega"][0]) and np.all(np.isfinite(r.curves["omega"][1:]))
    assert r.parameters["alpha"][0] == pytest.approx(0.10, rel=1e-4)
