"""`granflow profile` end to end: outputs, auto-detection, dry runs, and bad input that leaves
no output file behind."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from granflow.cli import main
from granflow.schema import read_profiles

from ..readers.reader_writers import LAMMPS_FIXTURES, write_granflow_run, write_lammps_dump
from .profiling_synthetic import Truth, make_frames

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


TINY_RUN = [
    "--set", "engine.particles.count=40", "--set", "engine.domain.length=20",
    "--set", "run.t_end=12", "--set", "run.checkpoint_interval=0", "--set", "run.seed=3",
    "--set", "profile.t_start=8", "--set", "profile.t_end=12",
]  # fmt: skip
SCENE = Path(__file__).resolve().parents[2] / "examples" / "mn01.toml"


@pytest.fixture(scope="module")
def dem_runs(tmp_path_factory):
    """Two tiny runs of the MN01 scene (40 disks, L = 20) whose [profile] window is
    8 <= t < 12: one storing a frame at every profile sample (0.5), one storing no frames."""
    d = tmp_path_factory.mktemp("runs")
    runs = {}
    for name, frames in (("frames", "0.5"), ("profiles_only", "0")):
        path = d / f"{name}.h5"
        r = run("simulate", SCENE, "-o", path, *TINY_RUN, "--set", f"run.frame_interval={frames}")
        assert r.exit_code == 0, r.output
        runs[name] = path
    return runs


def test_a_run_is_profiled_with_its_own_profile_settings(dem_runs, tmp_path):
    out = tmp_path / "p.h5"
    r = CliRunner().invoke(main, ["profile", str(dem_runs["frames"]), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "profile settings from the run's own [profile] section (window [8.0, 12.0))" in r.output
    again, stored = read_profiles(out), read_profiles(dem_runs["frames"])
    # the frames stored at the sampling times, profiled again with the run's settings, give
    # the very profiles the run accumulated on the fly
    assert (again.t_start, again.t_end, again.n_frames) == (8.0, 12.0, stored.n_frames) == (
        8.0, 12.0, 8,
    )  # fmt: skip
    for name in ("n", "u", "omega", "T"):
        for part in ("mean", "stderr"):
            np.testing.assert_array_equal(
                getattr(again.fields[name], part), getattr(stored.fields[name], part)
            )
    # --set still wins over the run's own settings
    out2 = tmp_path / "p2.h5"
    r = run("profile", dem_runs["frames"], "-o", out2, "--set", "profile.t_start=10")
    assert r.exit_code == 0, r.output
    assert read_profiles(out2).n_frames == 4


def test_settings_that_cannot_apply_to_stored_profiles_are_named(dem_runs, tmp_path):
    path = dem_runs["profiles_only"]
    out = tmp_path / "p.h5"
    r = CliRunner().invoke(main, ["profile", str(path), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "warning" not in r.output  # nothing asked, nothing ignored
    r = CliRunner().invoke(
        main,
        ["profile", str(path), "-o", str(out), "--set", "profile.layer_width=2",
         "--set", "profile.t_start=9"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    (line,) = [x for x in r.output.splitlines() if x.startswith("warning:")]
    assert "profile.layer_width, profile.t_start ignored" in line
    assert "the file holds no trajectory to profile" in line and "[8, 12)" in line
    stored = read_profiles(path)
    np.testing.assert_array_equal(read_profiles(out).fields["n"].mean, stored.fields["n"].mean)
    # asking for the stored profiles of a file with frames: the same warning, its own reason
    r = CliRunner().invoke(
        main,
        ["profile", str(dem_runs["frames"]), "-o", str(out), "--set", "reader.profiles=stored",
         "--set", "profile.cg_width=1.0"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "profile.cg_width ignored" in r.output and "reader.profiles = 'stored'" in r.output
