"""The between-layer covariance the profiler stores: its diagonal is the stderr², it sees
collective noise, it says what the differences of layers really scatter by, and it survives
the file."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from granflow.blocking import ratio_covariance, ratio_estimate
from granflow.profiling import ProfileSettings, ProfileWarning, profile_frames

from .profiling_synthetic import SCENE, Truth, make_frames


def _profiles(truth, n_frames, seed, **settings):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProfileWarning)
        return profile_frames(
            make_frames(truth, n_frames, seed=seed), ProfileSettings(**settings), SCENE
        )


def _corr(cov, field, a, b):
    L = cov.n_layers
    i = cov.fields.index(field) * L
    m = cov.matrix
    return m[i + a, i + b] / np.sqrt(m[i + a, i + a] * m[i + b, i + b])


def test_diagonal_is_the_reported_stderr_and_the_matrix_is_symmetric():
    ps = _profiles(Truth(), 200, seed=3, n_layers=6)
    cov = ps.covariance
    assert cov is not None and cov.fields[:4] == ("n", "u", "omega", "T")
    assert cov.fields[-1] == "spin_deviation"
    L = cov.n_layers
    for i, name in enumerate(cov.fields):
        d = np.diag(cov.matrix)[i * L : (i + 1) * L]
        err = ps.fields[name].stderr
        ok = np.isfinite(err)
        assert np.sqrt(d[ok]) == pytest.approx(err[ok], rel=1e-10), name
    m = np.nan_to_num(cov.matrix)
    assert m == pytest.approx(m.T)
    assert cov.n_blocks >= 4


def test_collective_noise_shows_as_correlation_between_layers():
    """A flow-wide velocity offset moves every layer's u together: neighbouring layers'
    u correlate strongly; without it they are nearly independent."""
    together = _profiles(Truth(n_flow=300, offset_sd=0.4, offset_rho=0.0), 300, 5, n_layers=5)
    apart = _profiles(Truth(n_flow=300), 300, 5, n_layers=5)
    assert _corr(together.covariance, "u", 1, 2) > 0.7
    assert abs(_corr(apart.covariance, "u", 1, 2)) < 0.35


def test_covariance_gives_the_scatter_of_layer_differences():
    """Over many seeds, u(layer 2) - u(layer 1) scatters about its true value by the error the
    covariance gives (σ₁² + σ₂² − 2C₁₂); the diagonal one overstates it under collective noise."""
    truth = Truth(n_flow=150, L_x=10.0, offset_sd=0.3, offset_rho=0.0)
    exact = truth.expected(np.array([0.0, 1.0]), 1.0)["u"]
    z_full, z_diag = [], []
    for seed in range(60):
        ps = _profiles(truth, 80, 700 + seed, n_layers=4)
        cov = ps.covariance
        L = cov.n_layers
        iu = cov.fields.index("u") * L
        c = cov.matrix[iu + 1 : iu + 3, iu + 1 : iu + 3]
        d = ps.fields["u"].mean[2] - ps.fields["u"].mean[1] - (exact[1] - exact[0])
        z_full.append(d / np.sqrt(c[0, 0] + c[1, 1] - 2 * c[0, 1]))
        z_diag.append(d / np.sqrt(c[0, 0] + c[1, 1]))
    assert 0.75 < np.std(z_full) < 1.3
    assert np.std(z_diag) < 0.6


def test_ratio_covariance_of_one_column_is_its_variance():
    rng = np.random.default_rng(1)
    x = rng.normal(2.0, 1.0, (400, 3))
    d = np.ones((400, 3))
    st = ratio_estimate(x, d, 5.0)
    cov, n_blocks, length = ratio_covariance([(x, d, st)])
    assert np.sqrt(np.diag(cov)) == pytest.approx(st.stderr, rel=1e-12)
    assert n_blocks == int(np.ceil(400 / length))


def test_covariance_survives_the_profile_file(tmp_path):
    from granflow.schema import read_profiles, write_profiles

    ps = _profiles(Truth(), 100, seed=2, n_layers=5)
    write_profiles(tmp_path / "p.h5", ps)
    back = read_profiles(tmp_path / "p.h5")
    assert back.covariance.fields == ps.covariance.fields
    assert back.covariance.n_blocks == ps.covariance.n_blocks
    np.testing.assert_array_equal(back.covariance.matrix, ps.covariance.matrix)


def test_csv_keeps_the_layer_width_and_marks_point_values(tmp_path):
    from granflow.schema import read_profiles

    path = tmp_path / "p.csv"
    path.write_text("# sin_theta = 0.45\n# layer_width = 0.5\ny,u\n0.25,1.0\n0.75,1.5\n")
    ps = read_profiles(path)
    assert ps.layer_width == 0.5 and ps.attrs["sampling"] == "layers"
    path.write_text("# sin_theta = 0.45\ny,u\n0.25,1.0\n0.75,1.5\n1.5,2.0\n")
    ps = read_profiles(path)
    assert ps.attrs["sampling"] == "points" and ps.covariance is None
    from granflow.measurement import sampling_of

    assert sampling_of(ps).kind == "points"
