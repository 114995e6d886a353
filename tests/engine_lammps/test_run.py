"""Runs through LAMMPS: the output is a granflow run file, contacts behave as documented, errors
leave nothing behind, several MPI ranks give the same run."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from granflow_engine_lammps import LammpsConfig, LammpsScene, lammps_available, simulate

from granflow.config import validate
from granflow.errors import NumericalError
from granflow.run import OnTheFlyProfile, RunSettings
from granflow.schema import read_profiles
from granflow.trajectory import iter_frames

pytestmark = pytest.mark.skipif(
    not lammps_available(), reason='LAMMPS is not importable (pip install "lammps[mpi]")'
)

SMALL = {"domain": {"length": 30.0}, "particles": {"count": 50}, "contact": {"k_n": 2e4}}


def config(section=None, **top) -> LammpsConfig:
    return validate(LammpsConfig, {**(section or SMALL), **top}, source="t", prefix="engine")


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_output_is_a_granflow_run_that_starts_from_the_scene(tmp_path):
    cfg = config()
    out = tmp_path / "run.h5"
    profile = OnTheFlyProfile.from_section({"sample_interval": 0.5, "t_start": 1.0}, source="t")
    with pytest.warns(UserWarning):  # a 3 tau window: few blocks for the error bars
        summary = simulate(
            cfg, out, run=RunSettings(t_end=4.0, frame_interval=1.0, seed=5), profile=profile
        )
    assert leftovers(tmp_path) == ["run.h5", "run.h5.lammps"]
    # one rank: frames and samples are read from LAMMPS's memory, so no dumps are written
    assert leftovers(tmp_path / "run.h5.lammps") == ["granflow.data", "in.granflow", "log.lammps"]
    assert summary["seed"] == 5 and summary["steps"] == int(np.ceil(4.0 / summary["dt"] - 1e-9))
    scene = LammpsScene.build(cfg, seed=5)
    frames = list(iter_frames(out))
    every = round(1.0 / summary["dt"])  # frames on multiples of it, as the dem engine
    assert [f.step for f in frames] == list(range(0, summary["steps"] + 1, every))
    assert frames[1].time == pytest.approx(every * summary["dt"], rel=1e-12)
    first = frames[0]
    np.testing.assert_allclose(first.position, scene.position, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(first.velocity, scene.velocity, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(first.fixed, scene.fixed)
    np.testing.assert_array_equal(first.ids, scene.ids)
    last = frames[-1]
    flow = ~last.fixed
    assert np.all(last.position[last.fixed] == scene.position[scene.fixed])  # frozen base
    assert np.all(last.velocity[flow, 0].mean() > 0.1)  # the flow moves down the slope
    assert np.all(np.isfinite(last.omega)) and np.any(last.omega[flow] != 0)
    with h5py.File(out) as f:
        obs = f["observables"]
        assert sorted(obs) == [
            "contact_count",
            "kinetic_energy_rotational",
            "kinetic_energy_translational",
            "potential_energy",
        ]
        m = scene.mass[~scene.fixed]
        v = scene.velocity[~scene.fixed]
        x = scene.position[~scene.fixed]
        g = cfg.gravity
        ke0 = 0.5 * np.sum(m * (v**2).sum(axis=1))
        pe0 = -np.sum(m * (g.sin * x[:, 0] - g.cos * x[:, 1]))
        assert obs["kinetic_energy_translational/value"][0] == pytest.approx(ke0, rel=1e-5)
        assert obs["potential_energy/value"][0] == pytest.approx(pe0, rel=1e-5)
        assert obs["contact_count/value"][-1] > 0
        assert f["parameters"].attrs["pair_style"] == "granular"
        assert "seed" in f["provenance"].attrs and "lammps_version" in f["provenance"].attrs
    profiles = read_profiles(out)
    assert profiles.source["name"] == "lammps" and profiles.n_frames == 6
    assert profiles.scene.sin_theta == pytest.approx(0.45)


def _collision_scene(style: str) -> dict:
    """No gravity; disk 0 falls at speed 1 onto the base disk under it, disks 1 and 2 meet
    head-on at relative speed 1 well above the base."""
    return {
        "effects": [
            "normal_contact",
            "tangential_friction",
            "rotation",
            "bumpy_base",
            "periodic_x",
        ],
        "domain": {"length": 10.0},
        "contact": {"e_n": 0.7, "damping_convention": style},
        "particles": {"source": "file", "file": "PLACEHOLDER"},
    }


@pytest.mark.parametrize(
    ("style", "flow_flow", "flow_base"),
    [("lammps", 0.70, 0.60), ("per_pair", 0.70, 0.70)],
)
def test_restitution_of_each_contact_convention(tmp_path, style, flow_flow, flow_base):
    particles = tmp_path / "particles.csv"
    particles.write_text(
        "x,y,vx,vy,omega,diameter,fixed\n0.5,1.2,0,-1,0,1,0\n4.4,5,0.5,0,0,1,0\n5.6,5,-0.5,0,0,1,0\n"
    )
    section = _collision_scene(style)
    section["particles"]["file"] = str(particles)
    out = tmp_path / "run.h5"
    simulate(config(section), out, run=RunSettings(t_end=0.6, frame_interval=0.5, seed=1))
    after = list(iter_frames(out))[-1].velocity
    assert after[0, 1] == pytest.approx(flow_base, abs=0.01)  # bounced up at e_n x speed
    assert (after[2, 0] - after[1, 0]) / 1.0 == pytest.approx(flow_flow, abs=0.01)


def test_blow_up_is_an_error_and_leaves_nothing(tmp_path):
    cfg = config(numerics={"max_speed": 0.2})  # the initial velocities already exceed it
    with pytest.raises(NumericalError, match="max_speed = 0.2"):
        simulate(cfg, tmp_path / "run.h5", run=RunSettings(t_end=1.0, seed=1))
    assert leftovers(tmp_path) == []


def test_a_failed_rerun_keeps_the_earlier_output(tmp_path):
    out = tmp_path / "run.h5"
    simulate(config(), out, run=RunSettings(t_end=0.5, frame_interval=0.25, seed=1))
    before = out.read_bytes()
    with pytest.raises(NumericalError):
        simulate(config(numerics={"max_speed": 0.2}), out, run=RunSettings(t_end=1.0, seed=1))
    assert out.read_bytes() == before
    assert leftovers(tmp_path) == ["run.h5", "run.h5.lammps"]


def test_keep_files_false_removes_the_lammps_folder(tmp_path):
    simulate(config(keep_files=False), tmp_path / "run.h5", run=RunSettings(t_end=0.5, seed=1))
    assert leftovers(tmp_path) == ["run.h5"]


def test_two_mpi_ranks_run_the_same_scene(tmp_path):
    from granflow_engine_lammps.library import LammpsUnavailableError, mpi_commands

    try:
        mpi_commands(2)
    except LammpsUnavailableError as exc:
        pytest.skip(str(exc))
    run = RunSettings(t_end=1.0, frame_interval=0.5, seed=2)
    simulate(config(), tmp_path / "one.h5", run=run)
    simulate(config(mpi_ranks=2), tmp_path / "two.h5", run=run)
    log = (tmp_path / "two.h5.lammps" / "log.lammps").read_text()
    assert "on 2 procs" in log
    for a, b in zip(
        iter_frames(tmp_path / "one.h5"), iter_frames(tmp_path / "two.h5"), strict=True
    ):
        assert a.step == b.step
        # one tau of a dilute flow: the ranks' summation order has not grown past round-off
        np.testing.assert_allclose(a.position, b.position, atol=1e-8)
        np.testing.assert_allclose(a.velocity, b.velocity, atol=1e-6)


def test_simulate_engine_option_then_profile_and_fit(tmp_path, lammps_registered):
    from granflow.cli import main

    scene = tmp_path / "scene.toml"
    scene.write_text(
        '[engine]\nkind = "dem"\n[engine.domain]\nlength = 30.0\n[engine.particles]\n'
        "count = 60\n[engine.contact]\nk_n = 2e4\n[run]\nt_end = 6.0\nframe_interval = 0.25\n"
        "seed = 3\n"
    )
    runner = CliRunner()
    dry = runner.invoke(
        main, ["simulate", str(scene), "-o", "x.h5", "--engine", "lammps", "--dry-run"]
    )
    assert dry.exit_code == 0, dry.output
    assert 'kind = "lammps"' in dry.output and "pair granular hooke" in dry.output
    out = tmp_path / "run.h5"
    result = runner.invoke(main, ["simulate", str(scene), "-o", str(out), "--engine", "lammps"])
    assert result.exit_code == 0, result.output
    with h5py.File(out) as f:
        assert f["parameters"].attrs["engine"] == "lammps"
    profiles = tmp_path / "profiles.h5"
    result = runner.invoke(
        main, ["profile", str(out), "-o", str(profiles), "--set", "profile.t_start=2.0"]
    )
    assert result.exit_code == 0, result.output
    result = runner.invoke(main, ["fit", str(profiles), "--model", "density", "--json"])
    assert result.exit_code == 0, result.output
    assert '"h"' in result.output
