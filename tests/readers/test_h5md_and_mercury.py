"""granflow run files, H5MD from other programs, MercuryDPM .data files."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from granflow_reader_h5md import GranflowRunConfig, GranflowRunReader, H5MDConfig, H5MDReader
from granflow_reader_mercury import MercuryDataConfig, MercuryDataReader

from granflow.errors import InputFileError, SchemaVersionError
from granflow.profiling import LayerAccumulator, ProfileSettings
from granflow.schema import write_profiles

from .reader_writers import write_granflow_run, write_h5md_lammps_style, write_mercury_data


def test_granflow_run_gives_frames_scene_and_ids(tmp_path, small_frames):
    path = write_granflow_run(small_frames, tmp_path / "run.h5", sin_theta=0.3)
    reader = GranflowRunReader()
    frames = list(reader.frames([path], GranflowRunConfig()))
    for got, want in zip(frames, small_frames, strict=True):
        np.testing.assert_array_equal(got.position, want.position)
        np.testing.assert_array_equal(got.omega, want.omega)
        np.testing.assert_array_equal(got.fixed, want.fixed)
        np.testing.assert_array_equal(got.ids, want.ids)
        assert got.box.periodic == (True, False)
    scene = reader.scene([path], GranflowRunConfig())
    assert scene.sin_theta == 0.3


def test_wrong_h5md_version_is_refused(tmp_path, small_frames):
    path = write_granflow_run(small_frames, tmp_path / "v2.h5", h5md_version=(2, 0))
    with pytest.raises(SchemaVersionError, match=r"H5MD version [\[(]2, 0[\])]") as err:
        list(GranflowRunReader().frames([path], GranflowRunConfig()))
    assert str(path) in str(err.value)


def test_missing_velocity_is_a_clear_error(tmp_path, small_frames):
    path = write_granflow_run(small_frames, tmp_path / "nov.h5")
    with h5py.File(path, "a") as f:
        del f["particles/all/velocity"]
    with pytest.raises(InputFileError, match="no 'velocity' element"):
        list(GranflowRunReader().frames([path], GranflowRunConfig()))


def _stored(small_frames):
    acc = LayerAccumulator(ProfileSettings(), _scene())
    for fr in small_frames:
        acc.add(fr)
    return acc.result({"kind": "engine", "name": "dem"})


def _scene():
    from granflow.data import SceneMeta

    return SceneMeta(sin_theta=0.45)


def test_stored_on_the_fly_profiles_are_offered(tmp_path, small_frames):
    import warnings

    from granflow.profiling import ProfileWarning

    path = write_granflow_run(small_frames, tmp_path / "run.h5")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProfileWarning)
        stored = _stored(small_frames)
    with h5py.File(path, "a") as f:
        write_profiles(f.create_group("profiles"), stored)
    reader = GranflowRunReader()
    # the trajectory is there: auto recomputes, 'stored' takes the run's profiles
    assert reader.stored_profiles([path], GranflowRunConfig()) is None
    got = reader.stored_profiles([path], GranflowRunConfig(profiles="stored"))
    np.testing.assert_array_equal(got.fields["u"].mean, stored.fields["u"].mean)
    # a run file with profiles only: auto takes them
    with h5py.File(path, "a") as f:
        del f["particles/all/position"]
    got = reader.stored_profiles([path], GranflowRunConfig())
    assert got is not None and got.source["name"] == "dem"
    with h5py.File(path, "a") as f:
        f["profiles"].attrs["schema_version"] = "2.0"
    with pytest.raises(SchemaVersionError, match="2.0"):
        reader.stored_profiles([path], GranflowRunConfig())


def test_lammps_style_h5md_reads_like_the_original(tmp_path, small_frames):
    path = write_h5md_lammps_style(small_frames, tmp_path / "l.h5md")
    frames = list(H5MDReader().frames([path], H5MDConfig(base_species=[2])))
    for got, want in zip(frames, small_frames, strict=True):
        np.testing.assert_array_equal(got.position, want.position)
        np.testing.assert_array_equal(got.fixed, want.fixed)
        assert got.omega is None  # LAMMPS dump h5md writes no spins
        assert got.box.length[0] == want.box.length[0]
    with pytest.raises(InputFileError, match="no 'species'"):
        with h5py.File(path, "a") as f:
            del f["particles/all/species"]
        list(H5MDReader().frames([path], H5MDConfig(base_species=[2])))


def test_h5md_without_diameter_needs_one(tmp_path, small_frames):
    path = write_h5md_lammps_style(small_frames, tmp_path / "l.h5md")
    with h5py.File(path, "a") as f:
        del f["particles/all/diameter"]
    with pytest.raises(InputFileError, match="diameter"):
        list(H5MDReader().frames([path], H5MDConfig()))
    frames = list(H5MDReader().frames([path], H5MDConfig(diameter=1.0)))
    assert np.all(frames[0].diameter == 1.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_mercury_2d_and_3d(tmp_path, small_frames, dim):
    path = write_mercury_data(small_frames, tmp_path / f"m{dim}.data", dim=dim)
    cfg = MercuryDataConfig(base_species=[1], mass=1.0, axes=("x", "y") if dim == 2 else ("x", "z"))
    assert MercuryDataReader.can_read(path)
    frames = list(MercuryDataReader().frames([path], cfg))
    for got, want in zip(frames, small_frames, strict=True):
        np.testing.assert_array_equal(got.position, want.position)
        np.testing.assert_array_equal(got.velocity, want.velocity)
        np.testing.assert_array_equal(got.omega, want.omega)
        np.testing.assert_array_equal(got.fixed, want.fixed)


def test_mercury_needs_a_mass_and_reports_bad_lines(tmp_path, small_frames):
    path = write_mercury_data(small_frames, tmp_path / "m.data")
    with pytest.raises(InputFileError, match="no masses"):
        list(MercuryDataReader().frames([path], MercuryDataConfig()))
    lines = path.read_text().split("\n")
    lines[5] = "1 2 3"
    path.write_text("\n".join(lines))
    with pytest.raises(InputFileError) as err:
        list(MercuryDataReader().frames([path], MercuryDataConfig(mass=1.0)))
    assert err.value.line == 6


def test_h5md_fixed_interval_steps_and_named_group(tmp_path, small_frames):
    """H5MD allows step/time as scalars with an offset (fixed sampling) and any group name."""
    path = write_h5md_lammps_style(small_frames, tmp_path / "f.h5md")
    with h5py.File(path, "a") as f:
        f.move("particles/all", "particles/flow")
        for name in ("position", "velocity", "species"):
            g = f[f"particles/flow/{name}"]
            del g["step"], g["time"]
            g.create_dataset("step", data=50)
            g["step"].attrs["offset"] = 100
            g.create_dataset("time", data=0.5)
            g["time"].attrs["offset"] = 1.0
    frames = list(H5MDReader().frames([path], H5MDConfig(base_species=[2])))
    assert [f.step for f in frames] == [100 + 50 * i for i in range(len(small_frames))]
    assert [f.time for f in frames] == [fr.time for fr in small_frames]
    with pytest.raises(InputFileError, match="no particle group 'all'"):
        list(H5MDReader().frames([path], H5MDConfig(group="all")))


def test_reads_what_the_trajectory_writer_writes(tmp_path, small_frames):
    """The DEM engine's own writer (granflow.trajectory), not just the test writer."""
    from granflow.trajectory import TrajectoryWriter

    fr0 = small_frames[0]
    path = tmp_path / "engine.h5"
    with h5py.File(path, "w") as f:
        writer = TrajectoryWriter.create(
            f,
            diameter=fr0.diameter,
            mass=fr0.mass,
            fixed=fr0.fixed,
            ids=fr0.ids,
            box=fr0.box,
            has_omega=True,
            creator_version="test",
            parameters={"sin_theta": 0.45},
        )
        for fr in small_frames:
            writer.append_frame(fr)
    assert GranflowRunReader.can_read(path) and not H5MDReader.can_read(path)
    frames = list(GranflowRunReader().frames([path], GranflowRunConfig()))
    assert len(frames) == len(small_frames)
    for got, want in zip(frames, small_frames, strict=True):
        np.testing.assert_array_equal(got.position, want.position)
        np.testing.assert_array_equal(got.omega, want.omega)
        np.testing.assert_array_equal(got.fixed, want.fixed)
    assert GranflowRunReader().scene([path], GranflowRunConfig()).sin_theta == 0.45
