"""Do the reported 1σ errors mean what they say? Coverage over >= 200 noisy realisations of
independently made profiles (truth.py): the 68.3 % interval value ± stderr must hold the truth
60–76 % of the time (binomial sd 3.3 % for 200 draws), with DEM-like noise correlated between
layers and fields (fitted with the profile's block covariance), with errors declared 10x too
small (the rejected fits' scaled errors), and with independent noise on a CSV-like profile
without covariance.

The fast tier runs it on the density fit (the core fit every flow model starts from, the same
machinery: forward model, whitening, scaling); the slow tier on Navier–Stokes and micropolar."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.density import fit_density

from .truth import Truth, omega0, synthetic_profiles

N = 200
SCENARIOS = {
    "correlated noise, block covariance": {"correlated": True},
    "errors declared 10x too small": {"correlated": True, "declared": 0.1},
    "independent noise, no covariance": {"correlated": False, "with_covariance": False},
}


def _covered(fit, truths: dict[str, float], scenario: dict, seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    hits = dict.fromkeys(truths, 0)
    for _ in range(N):
        r = fit(synthetic_profiles(Truth(), rng=rng, **scenario))
        for name, true in truths.items():
            value, err = r.parameters[name]
            hits[name] += abs(value - true) < err
    return {k: v / N for k, v in hits.items()}


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_density_errors_cover_the_truth(scenario):
    rates = _covered(fit_density, {"h": 2.24, "n0": 0.30}, SCENARIOS[scenario], seed=2024)
    for name, rate in rates.items():
        assert 0.60 <= rate <= 0.76, (scenario, name, rate)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_navier_stokes_errors_cover_the_truth(scenario):
    from dataclasses import replace

    from granflow_model_ns import NavierStokesConfig, NavierStokesModel

    truth = replace(Truth(), model="navier-stokes")
    cfg = NavierStokesConfig()
    rng = np.random.default_rng(7)
    hits = {"mu_over_rho0": 0, "u0": 0}
    for _ in range(N):
        r = NavierStokesModel().fit(synthetic_profiles(truth, rng=rng, **SCENARIOS[scenario]), cfg)
        for name in hits:
            value, err = r.parameters[name]
            hits[name] += abs(value - getattr(truth, name)) < err
    for name, count in hits.items():
        assert 0.60 <= count / N <= 0.76, (scenario, name, count / N)


@pytest.mark.slow
def test_micropolar_errors_cover_the_truth():
    """The paper's point with DEM-like correlated noise: the parameters the data determine
    (mu/rho0, omega(0), omega'(0), alpha/beta) are covered at the Gaussian rate (~5 min)."""
    from granflow_model_micropolar import MicropolarConfig, MicropolarModel

    t = Truth()
    truths = {"mu_over_rho0": t.mu_over_rho0, "domega0": t.domega0, "omega0": omega0(t),
              "alpha_over_beta": t.alpha / t.beta}  # fmt: skip
    cfg = MicropolarConfig(starts=1, limits="never")
    scenario = SCENARIOS["correlated noise, block covariance"]
    rates = _covered(lambda ps: MicropolarModel().fit(ps, cfg), truths, scenario, seed=99)
    for name, rate in rates.items():
        assert 0.60 <= rate <= 0.76, (name, rate)
