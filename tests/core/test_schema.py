"""The profile schema v1: round trips, units on every dataset, version checks."""

import h5py
import numpy as np
import pytest

from granflow.data import FitResult
from granflow.errors import InputFileError, SchemaVersionError
from granflow.schema import SCHEMA_VERSION, add_fit, read_profiles, write_profiles


def assert_same(a, b):
    np.testing.assert_array_equal(a.y, b.y)
    assert a.fields.keys() == b.fields.keys()
    for name in a.fields:
        for part in ("mean", "stderr", "count"):
            np.testing.assert_array_equal(
                getattr(a.fields[name], part), getattr(b.fields[name], part)
            )
        assert a.fields[name].units == b.fields[name].units
    assert a.scene == b.scene
    for attr in ("layer_width", "origin", "t_start", "t_end", "n_frames", "source", "attrs"):
        assert getattr(a, attr) == getattr(b, attr), attr


def test_round_trip(tmp_path, profile_set):
    path = tmp_path / "p.h5"
    write_profiles(path, profile_set)
    back = read_profiles(path)
    assert_same(profile_set, back)
    fit, fit_back = profile_set.fits["density"], back.fits["density"]
    assert fit_back.parameters == fit.parameters
    assert fit_back.free == fit.free
    assert fit_back.chi2 == fit.chi2 and fit_back.dof == fit.dof
    assert fit_back.warnings == fit.warnings and fit_back.info == fit.info
    np.testing.assert_array_equal(fit_back.covariance, fit.covariance)
    np.testing.assert_array_equal(fit_back.curves["n"], fit.curves["n"])
    assert back.provenance["seed_entropy"] == 42


def test_plain_h5py_sees_units_on_every_dataset(tmp_path, profile_set):
    path = tmp_path / "p.h5"
    write_profiles(path, profile_set)
    missing = []
    with h5py.File(path, "r") as f:
        assert f.attrs["schema_version"] == SCHEMA_VERSION

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and obj.dtype.kind != "O":
                if "units" not in obj.attrs or "long_name" not in obj.attrs:
                    missing.append(name)

        f.visititems(visit)
        # profile data are attached to the y dimension scale
        mean = f["layers/u/mean"]
        assert mean.dims[0][0].name == "/layers/y"
        assert f["layers/y"].attrs["units"] == "sigma"
    assert missing == []


def test_unknown_major_version_refused(tmp_path, profile_set):
    path = tmp_path / "p.h5"
    write_profiles(path, profile_set)
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = "2.0"
    with pytest.raises(SchemaVersionError, match=r"p\.h5: profile schema version 2\.0"):
        read_profiles(path)


def test_newer_minor_version_accepted(tmp_path, profile_set):
    path = tmp_path / "p.h5"
    write_profiles(path, profile_set)
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = "1.7"
    assert read_profiles(path).n_frames == 500


def test_profiles_inside_a_run_file(tmp_path, profile_set):
    path = tmp_path / "run.h5"
    with h5py.File(path, "w") as f:
        f.create_group("h5md")
        write_profiles(f.create_group("profiles"), profile_set)
    assert_same(profile_set, read_profiles(path))


def test_hdf5_without_profiles_is_explained(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["x"] = 1
    with pytest.raises(InputFileError, match="no granflow profile set"):
        read_profiles(path)


def test_missing_file(tmp_path):
    with pytest.raises(InputFileError, match="file not found"):
        read_profiles(tmp_path / "none.h5")


def test_add_fit_replaces_and_keeps_the_rest(tmp_path, profile_set):
    path = tmp_path / "p.h5"
    write_profiles(path, profile_set)
    fit = FitResult(
        "navier-stokes", {"mu_over_rho0": (0.9, 0.1)}, np.eye(1), ("mu_over_rho0",), 3.0, 5
    )
    add_fit(path, fit)
    add_fit(path, fit)  # replacing is fine
    back = read_profiles(path)
    assert set(back.fits) == {"density", "navier-stokes"}
    assert back.fits["navier-stokes"].parameters == fit.parameters
    assert_same(profile_set, back)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.h5"]


def test_failed_write_leaves_no_file(tmp_path, profile_set):
    profile_set.fields["u"].mean = profile_set.fields["u"].mean[:3]  # wrong shape
    with pytest.raises(ValueError, match="shape"):
        write_profiles(tmp_path / "p.h5", profile_set)
    assert list(tmp_path.iterdir()) == []
