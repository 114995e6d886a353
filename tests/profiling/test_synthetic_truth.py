"""Known fields in, the same fields out, within error bars that mean what they say."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from granflow.profiling import ProfileSettings, ProfileWarning, profile_frames

from .profiling_synthetic import SCENE, Truth, make_frames

FIELDS = (
    "n",
    "area_fraction",
    "u",
    "v",
    "omega",
    "T_xx",
    "T_yy",
    "T",
    "T_rot",
    "spin_deviation",
    "kinetic_stress_yy",
)


def _z_scores(truth: Truth, profiles, min_count=20.0):
    w = profiles.layer_width
    expected = truth.expected(profiles.y - 0.5 * w, w)
    out = {}
    for name in FIELDS:
        f = profiles.fields[name]
        ok = (f.count >= min_count) & np.isfinite(f.stderr) & (f.stderr > 0)
        out[name] = ((f.mean - expected[name]) / f.stderr)[ok]
    return out


def test_fields_come_back_within_their_error_bars():
    truth = Truth()
    profiles = profile_frames(make_frames(truth, 300, seed=11), ProfileSettings(y_max=8.0), SCENE)
    assert profiles.attrs["origin_lab_y"] == pytest.approx(truth.origin_lab)
    np.testing.assert_allclose(profiles.y, np.arange(-0.5, 8.0, 1.0))
    z = _z_scores(truth, profiles)
    for name, values in z.items():
        assert values.size >= 5, name
        assert np.all(np.abs(values) < 4.5), (name, values)
    # and the errors are small enough to matter: u to better than 2% in the dense layers
    u = profiles.fields["u"]
    assert np.all(u.stderr[:4] < 0.02 * np.abs(u.mean[:4]))
    assert profiles.attrs["steady"] is True


def test_error_bars_cover_the_truth_at_the_stated_rate_over_many_seeds():
    truth = Truth(n_flow=150, L_x=10.0)
    pooled = {name: [] for name in ("n", "u", "omega", "T", "T_rot")}
    false_alarms = 0
    for seed in range(120):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ProfileWarning)
            profiles = profile_frames(
                make_frames(truth, 40, seed=1000 + seed), ProfileSettings(n_layers=6), SCENE
            )
        false_alarms += sum("not steady" in str(w.message) for w in caught)
        z = _z_scores(truth, profiles, min_count=10)
        for name in pooled:
            pooled[name].append(z[name])
    # the steadiness check runs at p < 1e-3 (Bonferroni over layers) on u and T: a steady flow
    # should seldom trip it, even with only 20 frames per half as here
    assert false_alarms <= 3
    for name, chunks in pooled.items():
        z = np.concatenate(chunks)
        assert z.size > 300
        inside1 = np.mean(np.abs(z) < 1)
        inside2 = np.mean(np.abs(z) < 2)
        # 68.3% and 95.4% for exact Gaussian errors; block estimates from ~40 frames are
        # t-distributed, slightly wider tails
        assert 0.62 < inside1 < 0.75, (name, inside1)
        assert 0.92 < inside2 < 0.975, (name, inside2)


def test_coverage_holds_for_time_correlated_frames():
    """A flow-wide AR(1) velocity offset (tau_int = 4.5 frames) correlates the layer means in
    time; the block length follows the measured autocorrelation, so the error bars stay honest
    where a frames-are-independent estimate would be too small by a factor ~3."""
    rho = 0.8
    truth = Truth(n_flow=100, L_x=10.0, offset_sd=0.3, offset_rho=rho)
    z_u = []
    taus = []
    for seed in range(40):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ProfileWarning)
            profiles = profile_frames(
                make_frames(truth, 400, seed=5000 + seed), ProfileSettings(n_layers=4), SCENE
            )
        z_u.append(_z_scores(truth, profiles, min_count=5)["u"])
        taus.append(profiles.attrs["tau_int_u_max_bins"])
    z = np.concatenate(z_u)
    assert 0.58 < np.mean(np.abs(z) < 1) < 0.78
    assert 0.90 < np.mean(np.abs(z) < 2) < 0.985
    # the measured autocorrelation time is that of the AR(1) offset, (1+rho)/(2(1-rho)) = 4.5
    assert 2.5 < np.median(taus) < 6.0
