"""Session fixtures of the fuzz tests: seed files made by the real programs."""

from __future__ import annotations

import numpy as np
import pytest

from .fuzzing import MERCURY, SCENE, cli


@pytest.fixture(scope="session")
def granflow_files(tmp_path_factory):
    """A tiny granflow run (frames + on-the-fly profiles), its profiles (HDF5, CSV)."""
    d = tmp_path_factory.mktemp("granflow_seed")
    run = d / "run.h5"
    r = cli(
        "simulate", SCENE, "-o", run, "--set", "engine.particles.count=40",
        "--set", "engine.domain.length=20", "--set", "run.t_end=6", "--set", "run.seed=5",
        "--set", "run.frame_interval=0.5", "--set", "run.checkpoint_interval=0",
        "--set", "profile.t_start=2", "--set", "profile.t_end=6",
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    profiles, csv = d / "profiles.h5", d / "profiles.csv"
    r = cli("profile", run, "-o", profiles, "--csv", csv)
    assert r.exit_code == 0, r.output
    return {"run": run, "profiles": profiles, "csv": csv}


@pytest.fixture(scope="session")
def pyh5md_file(tmp_path_factory):
    """MercuryDPM's chute frames (the first 53 particles of each frame that has them),
    written by pyh5md."""
    pyh5md = pytest.importorskip("pyh5md")
    from ..readers.test_real_programs import read_mercury_plainly

    n = 53
    frames = [f for f in read_mercury_plainly(MERCURY) if len(f[2]) >= n]
    path = tmp_path_factory.mktemp("h5md_seed") / "chute.h5"
    with pyh5md.File(str(path), "w", creator="pyh5md", author="granflow fuzz seed") as f:
        part = f.particles_group("all")
        part.create_box(dimension=3, boundary=["periodic", "periodic", "none"], store="fixed",
                        data=[0.1, 0.002, 0.12])  # fmt: skip
        pos = pyh5md.element(part, "position", store="time", time=True, shape=(n, 3),
                             dtype=float)  # fmt: skip
        vel = pyh5md.element(part, "velocity", store="time", time=True, shape=(n, 3),
                             dtype=float)  # fmt: skip
        pyh5md.element(part, "diameter", store="fixed", data=np.full(n, 0.002))
        pyh5md.element(part, "mass", store="fixed", data=np.ones(n))
        for k, (t, _, rows) in enumerate(frames):
            pos.append(rows[:n, 0:3], k, t)
            vel.append(rows[:n, 3:6], k, t)
    return path
