"""Shared fixtures for reader tests: one synthetic trajectory written in every format."""

from __future__ import annotations

import pytest

from ..profiling.profiling_synthetic import Truth, make_frames
from .reader_writers import (
    READER_CONFIG,  # noqa: F401  (re-exported for tests)
    write_granflow_run,
    write_h5md_lammps_style,
    write_lammps_dump,
    write_mercury_data,
)


@pytest.fixture(scope="session")
def small_frames():
    truth = Truth(L_x=10.0, n_flow=60)
    return list(make_frames(truth, 8, seed=7, dt=0.5, t0=1.0))


@pytest.fixture(scope="session")
def written(tmp_path_factory, small_frames):
    """reader name -> path of the same frames in that reader's format."""
    d = tmp_path_factory.mktemp("formats")
    return {
        "granflow": write_granflow_run(small_frames, d / "run.h5"),
        "h5md": write_h5md_lammps_style(small_frames, d / "lammps.h5md"),
        "lammps-dump": write_lammps_dump(small_frames, d / "run.dump", dt=0.0078125),
        "mercurydpm": write_mercury_data(small_frames, d / "run.data"),
    }
