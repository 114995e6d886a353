"""`granflow profile` end to end: outputs, auto-detection, dry runs, and bad input that leaves
no output file behind."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from granflow.cli import main
from granflow.schema import read_profiles

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "readers"))
from profiling_synthetic import Truth, make_frames  # noqa: E402
from reader_writers import LAMMPS_FIXTURES, write_granflow_run, write_lammps_dump  # noqa: E402

FIXTURE = LAMMPS_FIXTURES / "chute_small.dump"


def run(*args):
    return CliRunner().invoke(main, ["-q", *map(str, args)], catch_exceptions=False)


def test_profiles_a_real_lammps_dump_to_hdf5_and_csv(tmp_path):
    out, csv = tmp_path / "p.h5", tmp_path / "p.csv"
    r = run(
        "profile",
        FIXTURE,
        "-o",
        out,
        "--csv",
        csv,
        "--sin-theta",
        0.45,
        "--set",
        "reader.base_types=[2]",
        "--set",
        "reader.dt=9.998410582049058e-05",
    )
    assert r.exit_code == 0, r.output
    ps = read_profiles(out)
    assert ps.n_frames == 6 and ps.scene.sin_theta == 0.45
    assert ps.source["name"] == "lammps-dump"
    assert "reader_config" in ps.source and "config_toml" in ps.provenance
    assert ps.fields["n"].mean[0] > 0.3
    from_csv = read_profiles(csv)
    np.testing.assert_array_equal(from_csv.fields["u"].mean, ps.fields["u"].mean)


def test_reader_is_detected_and_granflow_runs_need_no_options(tmp_path):
    frames = list(make_frames(Truth(n_flow=80), 12, seed=3))
    run_file = write_granflow_run(frames, tmp_path / "run.h5")
    out = tmp_path / "p.h5"
    r = run("profile", run_file, "-o", out, "--set", "profile.layer_width=0.5")
    assert r.exit_code == 0, r.output
    ps = read_profiles(out)
    assert ps.source["name"] == "granflow" and ps.layer_width == 0.5


def test_dry_run_prints_the_resolved_config_and_writes_nothing(tmp_path):
    out = tmp_path / "p.h5"
    r = run("profile", FIXTURE, "-o", out, "--dry-run", "--set", "reader.base_types=[2]")
    assert r.exit_code == 0
    assert 'kind = "lammps-dump"' in r.output and "layer_width = 1.0" in r.output
    assert "# plan:" in r.output
    assert not out.exists()


@pytest.mark.parametrize(
    ("setup", "extra", "message"),
    [
        ("truncated", [], "truncated"),
        ("missing_column", [], "no velocity column"),
        ("fixture", ["--set", "profile.layer_width=0"], "profile.layer_width"),
        ("fixture", ["--set", "profile.layer_width=-1"], "greater than 0"),
        (
            "fixture",
            ["--set", "profile.t_start=1e6", "--set", "reader.dt=1e-4"],
            "no frames to profile",
        ),
        ("fixture", ["--set", "reader.bogus=1"], "reader.bogus"),
        ("fixture", ["--reader", "nope"], "no reader plugin named 'nope'"),
        ("wrong_version", [], "H5MD version"),
        ("garbage", [], "no installed reader recognises"),
        ("nosin", [], "--sin-theta"),
    ],
)
def test_bad_input_gives_a_clear_error_and_no_output(tmp_path, setup, extra, message):
    frames = list(make_frames(Truth(n_flow=30), 3, seed=1))
    if setup == "fixture":
        src = FIXTURE
        extra = ["--sin-theta", "0.45", "--set", "reader.base_types=[2]", *extra]
    elif setup == "truncated":
        src = tmp_path / "t.dump"
        text = FIXTURE.read_text()
        src.write_text(text[: len(text) - 500])
        extra = ["--sin-theta", "0.45", "--set", "reader.base_types=[2]"]
    elif setup == "missing_column":
        src = write_lammps_dump(
            frames, tmp_path / "m.dump", columns=("id", "type", "x", "y", "vy", "radius", "mass")
        )
        extra = ["--sin-theta", "0.45"]
    elif setup == "wrong_version":
        src = write_granflow_run(frames, tmp_path / "v.h5", h5md_version=(9, 0))
    elif setup == "garbage":
        src = tmp_path / "g.bin"
        src.write_bytes(b"\x00\x01 nothing here")
    else:  # a dump without an inclination
        src = write_lammps_dump(frames, tmp_path / "n.dump")
        extra = ["--set", "reader.base_types=[2]"]
    out, csv = tmp_path / "out.h5", tmp_path / "out.csv"
    r = CliRunner().invoke(main, ["profile", str(src), "-o", str(out), "--csv", str(csv), *extra])
    assert r.exit_code != 0
    assert message in " ".join(r.output.split()), r.output  # rich wraps long lines
    assert not out.exists() and not csv.exists()
    assert not list(tmp_path.glob(".out*"))  # no temporary files left either
