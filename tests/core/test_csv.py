"""The CSV exchange format: exact round trips and line-numbered errors."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from granflow.data import CSV_FIELDS, Field, ProfileSet, SceneMeta
from granflow.errors import InputFileError, InputWarning
from granflow.schema import (
    profiles_to_csv_text,
    read_profiles,
    read_profiles_csv,
    write_profiles,
    write_profiles_csv,
)

HEADER = "y,n,n_err,u,u_err,omega,omega_err,T,T_err"


def test_csv_hdf5_csv_keeps_every_number(tmp_path, profile_set):
    write_profiles_csv(tmp_path / "a.csv", profile_set)
    first = read_profiles(tmp_path / "a.csv")
    write_profiles(tmp_path / "b.h5", first)
    write_profiles_csv(tmp_path / "c.csv", read_profiles(tmp_path / "b.h5"))
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "c.csv").read_text()
    for name in CSV_FIELDS:
        np.testing.assert_array_equal(first.fields[name].mean, profile_set.fields[name].mean)
        np.testing.assert_array_equal(first.fields[name].stderr, profile_set.fields[name].stderr)
    assert first.scene == profile_set.scene
    assert first.t_start == 1000.0 and first.n_frames == 500


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=6), st.floats(0.01, 0.99))
def test_any_float_survives(tmp_path, values, sin_theta):
    mean = np.array([v[0] for v in values])
    err = np.abs(np.array([v[1] for v in values]))
    ps = ProfileSet(
        y=np.arange(len(values)) * 0.5,
        fields={"u": Field.known("u", mean, err, np.ones_like(mean))},
        scene=SceneMeta(sin_theta=sin_theta),
    )
    back = read_profiles_csv_text(tmp_path, profiles_to_csv_text(ps))
    np.testing.assert_array_equal(back.fields["u"].mean, mean)
    np.testing.assert_array_equal(back.fields["u"].stderr, err)
    assert back.scene.sin_theta == sin_theta


def read_profiles_csv_text(tmp_path, text, **kwargs):
    path = tmp_path / "in.csv"
    path.write_text(text)
    return read_profiles_csv(path, **kwargs)


def test_minimal_file_with_optional_columns_missing(tmp_path):
    ps = read_profiles_csv_text(tmp_path, "# sin_theta = 0.45\ny,u,omega\n0.5,1.0,0.2\n1.5,2.0,\n")
    assert set(ps.fields) == {"u", "omega"}
    assert np.isnan(ps.fields["u"].stderr).all()
    assert ps.valid("omega").tolist() == [True, False]  # an empty cell is an empty layer
    assert ps.layer_width == 1.0


def test_command_line_overrides_metadata(tmp_path):
    ps = read_profiles_csv_text(
        tmp_path, "# sin_theta = 0.45\n# mass = 2\ny,u\n0.5,1\n", scene_overrides={"sin_theta": 0.5}
    )
    assert ps.scene.sin_theta == 0.5 and ps.scene.mass == 2.0


@pytest.mark.parametrize(
    "text, match",
    [
        ("y,u\n0.5,1\n", "no inclination"),
        ("# sin_theta = 0.45\ny,u,w\n0.5,1,2\n", r"in\.csv:2: unknown column\(s\) 'w'"),
        ("# sin_thetta = 0.45\ny,u\n", r"in\.csv:1: unknown metadata key 'sin_thetta'"),
        ("# sin_theta = steep\ny,u\n", r"in\.csv:1: sin_theta = 'steep' is not a valid float"),
        ("# sin_theta = 0.45\ny,u\n0.5,1\n1.5,fast\n", r"in\.csv:4: column 'u': 'fast' is not"),
        ("# sin_theta = 0.45\ny,u\n0.5,1,3\n", r"in\.csv:3: 3 values, expected 2"),
        ("# sin_theta = 0.45\ny,u_err\n0.5,1\n", "'u_err' without its value column"),
        ("# sin_theta = 0.45\nu,n\n0.5,1\n", "no 'y' column"),
        ("# sin_theta = 0.45\ny,u\n1.5,1\n0.5,1\n", "y must increase"),
        ("# only a comment\n", "no header line"),
    ],
)
def test_bad_csv_names_file_and_line(tmp_path, text, match):
    with pytest.raises(InputFileError, match=match):
        read_profiles_csv_text(tmp_path, text)


def test_header_is_the_documented_one(profile_set):
    assert HEADER in profiles_to_csv_text(profile_set).splitlines()


@pytest.mark.parametrize(
    "text, match",
    [
        ("# sin_theta = 0.45\ny,u\n", r"in\.csv:2: a header but no data rows"),
        ("# sin_theta = 0.45\ny,u\n0.5,1\n,2\n", r"in\.csv:4: every row needs a finite y"),
        ("# sin_theta = 0.45\ny,u\n0.5,1\nnan,2\n", r"in\.csv:4: every row needs a finite y"),
        ("# sin_theta = 0.45\ny,u\n0.5,1\n1.5,inf\n", r"in\.csv:4: column 'u': 'inf' is not a fin"),
        ("# sin_theta = 0.45\ny,u\n0.5,1\n2.5,1\n1.5,1\n", r"in\.csv:5: y must increase"),
        ("# sin_theta = 1.5\ny,u\n0.5,1\n", r"in\.csv:1: sin_theta = '1.5' must be between"),
        ("# sin_theta = 0.4\n# g = nan\ny,u\n0.5,1\n", r"in\.csv:2: g = 'nan' is not a finite"),
        ("# sin_theta = 0.4\n# mass = -1\ny,u\n0.5,1\n", r"in\.csv:2: mass = '-1' must be pos"),
    ],
)
def test_more_bad_csv_names_file_and_line(tmp_path, text, match):
    with pytest.raises(InputFileError, match=match):
        read_profiles_csv_text(tmp_path, text)


def test_nan_cells_warn_with_their_line_numbers(tmp_path):
    text = "# sin_theta = 0.45\ny,n,u\n0.5,0.3,1.0\n1.5,nan,NaN\n2.5,0.1,2.0\n3.5,0.05,nan\n"
    with pytest.warns(InputWarning, match=r"in\.csv: 'nan' cells on lines 4, 6 are read as empty"):
        ps = read_profiles_csv_text(tmp_path, text)
    assert ps.valid("n").tolist() == [True, False, True, True]
    assert ps.valid("u").tolist() == [True, False, True, False]
    many = "# sin_theta = 0.45\ny,u\n" + "".join(f"{k + 0.5},nan\n" for k in range(12))
    with pytest.warns(InputWarning, match=r"lines 3, 4, .*, 12 and 2 more"):
        read_profiles_csv_text(tmp_path, many)


def test_csv_with_a_header_and_no_rows_exits_2_through_the_cli(tmp_path):
    from click.testing import CliRunner

    from granflow.cli import main

    path = tmp_path / "empty.csv"
    path.write_text("# sin_theta = 0.45\ny,n,n_err,u,u_err\n")
    for args in (["fit", path, "--model", "density"], ["compare-models", path]):
        r = CliRunner().invoke(main, [*map(str, args)])
        assert r.exit_code == 2, r.output
        assert f"{path}:2: a header but no data rows" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.csv"]
