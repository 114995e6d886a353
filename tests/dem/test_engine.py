"""The engine plugin end to end: config, H5MD output, observables, profiles, resume, Ctrl-C."""

from __future__ import annotations

import signal

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from granflow_dem import DEMEngine, RunSettings, simulate
from granflow_dem.config import SceneConfig
from granflow_dem.engine import OnTheFlyProfile

from granflow.cli import main
from granflow.errors import ConfigError
from granflow.trajectory import iter_frames

SMALL = {
    "domain": {"length": 40.0},
    "particles": {"count": 80},
    "contact": {"k_n": 2e4},
}


def small(**changes) -> SceneConfig:
    data = {**SMALL, **changes}
    return SceneConfig.model_validate(data)


def test_engine_is_a_discoverable_plugin():
    from granflow import plugin

    assert plugin.get("engine", "dem") is DEMEngine
    assert issubclass(DEMEngine.Config, plugin.PluginConfig)


def test_config_errors_name_the_key():
    from granflow.config import validate

    with pytest.raises(ConfigError, match=r"engine\.contact\.e_n"):
        validate(DEMEngine.Config, {"contact": {"e_n": 1.5}}, source="s.toml", prefix="engine")
    with pytest.raises(ConfigError, match=r"engine\.contact"):
        validate(DEMEngine.Config, {"contact": {"kn": 1}}, source="s.toml", prefix="engine")
    with pytest.raises(ConfigError, match="does not divide"):
        simulate(small(base={"spacing": 0.7}), "/tmp/never.h5", run=RunSettings(t_end=0.01))


def test_simulate_writes_h5md_with_frames_observables_and_checkpoint(tmp_path):
    out = tmp_path / "run.h5"
    summary = simulate(small(), out, run=RunSettings(t_end=0.3, frame_interval=0.1, seed=2))
    assert summary["steps"] > 0
    with h5py.File(out, "r") as f:
        assert tuple(f["h5md"].attrs["version"]) == (1, 1)
        assert f["h5md/creator"].attrs["name"] == "granflow"
        part = f["particles/all"]
        assert part["position/value"].shape == (4, 80 + 40, 2)  # t = 0, 0.1, 0.2, 0.3
        assert list(part["box"].attrs["boundary"]) == [b"periodic", b"none"]
        assert part["fixed"][()].sum() == 40  # 40 touching base disks
        for name in ("kinetic_energy_translational", "dissipated_energy", "contact_count"):
            assert f[f"observables/{name}/value"].shape[0] == 4
        assert "checkpoint" in f and f.attrs["status"] == "complete"
        assert f["parameters"].attrs["sin_theta"] == pytest.approx(0.45)
    frames = list(iter_frames(out))
    # frames fall on the step nearest to each multiple of the interval (dt ~ 3e-4 here)
    np.testing.assert_allclose([fr.time for fr in frames], [0.0, 0.1, 0.2, 0.3], atol=4e-4)
    assert frames[-1].omega is not None and frames[-1].fixed.sum() == 40


def test_frictionless_scene_has_no_spin_or_spring_state(tmp_path):
    from granflow_dem.simulation import Simulation

    cfg = small(effects=["gravity", "normal_contact", "bumpy_base", "periodic_x"])
    sim = Simulation(cfg, seed=1)
    s = sim.state
    assert s.w is None and s.tq is None and s.pair_xi is None and s.base_xi is None
    assert sim.frame().omega is None
    assert not sim.flags.friction and not sim.flags.rotation
    out = tmp_path / "run.h5"
    simulate(cfg, out, run=RunSettings(t_end=0.1, frame_interval=0.05, seed=1))
    with h5py.File(out, "r") as f:
        assert "omega" not in f["particles/all"]
        assert "pair_xi" not in f["checkpoint/state"] and "w" not in f["checkpoint/state"]


def test_effect_order_and_assembly_do_not_change_the_trajectory():
    """The same scene given at once, in another order, or assembled effect by effect through
    --set overrides, runs the same compiled kernel and the same trajectory, bit for bit."""
    from granflow_dem.simulation import Simulation

    from granflow.config import apply_overrides

    at_once = small()
    shuffled = small(effects=list(reversed(at_once.effects)))
    data = {**SMALL, "effects": []}
    for effect in at_once.effects:
        current = data["effects"]
        data = apply_overrides(data, [f"effects={[*current, effect]!r}".replace("'", '"')])
    assembled = SceneConfig.model_validate(data)
    runs = []
    for cfg in (at_once, shuffled, assembled):
        sim = Simulation(cfg, seed=3)
        sim.advance(800)
        runs.append(sim)
    for other in runs[1:]:
        assert other.kernels is runs[0].kernels
        np.testing.assert_array_equal(other.state.x, runs[0].state.x)
        np.testing.assert_array_equal(other.state.w, runs[0].state.w)


def test_an_edited_kernel_gets_a_module_of_its_own(tmp_path):
    """The specialised kernel's name carries a hash of every file it is made from: the same
    template gives the same cached module, an edited copy a module of its own."""
    import shutil

    from granflow_dem import specialise
    from granflow_dem.simulation import Simulation

    sim = Simulation(small(), seed=3)
    assert specialise.kernels_for(sim.flags) is sim.kernels
    copies = []
    for name in ("same", "edited"):
        copies.append(tmp_path / name)
        shutil.copytree(specialise.TEMPLATE, copies[-1], ignore=shutil.ignore_patterns("*.pyc"))
    same = specialise.kernels_for(sim.flags, template=copies[0])
    assert same.__name__ == sim.kernels.__name__
    with open(copies[1] / "contact.py", "a") as f:
        f.write("\n# another version\n")
    other = specialise.kernels_for(sim.flags, template=copies[1])
    assert other.__name__ != sim.kernels.__name__ and other is not sim.kernels


@pytest.mark.parametrize("block", [2, 6, 32])
@pytest.mark.parametrize("polydispersity", [0.0, 0.2])
def test_kick_drift_blocks_do_not_change_the_trajectory(block, polydispersity):
    """Large scenes run the kick-drift loops block by block (simulation.kick_block); any block
    size, a remainder block included, gives the one-block trajectory bit for bit, with one
    mass (a block-sized 1/m) or many (1/m per component)."""
    from granflow_dem.simulation import Simulation, kick_block

    assert kick_block(80) == 160 and kick_block(10**5) % 2 == 0 and kick_block(0) == 2
    cfg = small(particles={"count": 80, "polydispersity": polydispersity})
    one, blocked = Simulation(cfg, seed=3), Simulation(cfg, seed=3)
    assert (np.ptp(one.mass[: one.n_flow]) > 0) == (polydispersity > 0)
    blocked.params = blocked.params._replace(kick_block=block)
    for sim in (one, blocked):
        sim.advance(3000)
    assert one.state.totals.dissipated > 0  # the particles have collided
    for name in ("x", "v", "w", "image", "pair_xi", "base_xi"):
        np.testing.assert_array_equal(getattr(blocked.state, name), getattr(one.state, name))


def test_resume_is_bit_for_bit_identical_to_an_uninterrupted_run(tmp_path):
    cfg = small()
    whole = tmp_path / "whole.h5"
    part = tmp_path / "part.h5"
    simulate(cfg, whole, run=RunSettings(t_end=0.4, frame_interval=0.1, seed=5))
    simulate(cfg, part, run=RunSettings(t_end=0.2, frame_interval=0.1, seed=5))
    simulate(cfg, part, run=RunSettings(t_end=0.4, frame_interval=0.1, seed=5), resume=part)
    with h5py.File(whole, "r") as a, h5py.File(part, "r") as b:
        for key in (
            "particles/all/position/value",
            "particles/all/velocity/value",
            "particles/all/omega/value",
            "observables/dissipated_energy/value",
        ):
            np.testing.assert_array_equal(a[key][()], b[key][()])
        for key in a["checkpoint/state"]:
            np.testing.assert_array_equal(
                a[f"checkpoint/state/{key}"][()], b[f"checkpoint/state/{key}"][()]
            )
        assert "seed" in a["provenance"].attrs and "resume_1" in b["provenance"]


def test_resume_refuses_a_different_scene(tmp_path):
    out = tmp_path / "run.h5"
    simulate(small(), out, run=RunSettings(t_end=0.05, seed=1))
    before = out.read_bytes()
    with pytest.raises(ConfigError, match="contact") as err:
        simulate(small(contact={"k_n": 3e4}), out, run=RunSettings(t_end=0.1), resume=out)
    # the message names the field and both values, and the file is untouched
    k_n = small().contact.k_n
    assert f"engine.contact.k_n: {k_n!r} there, 30000.0 here" in str(err.value)
    assert err.value.key == "engine.contact.k_n"
    assert out.read_bytes() == before
    # (a changed skin too, though it changes no number: a resumed run is the same scene)
    with pytest.raises(ConfigError, match=r"engine\.numerics\.skin: 0\.1 there, 0\.3 here"):
        simulate(small(numerics={"skin": 0.3}), out, run=RunSettings(t_end=0.1), resume=out)
    with pytest.raises(ConfigError, match="t_end"):
        simulate(small(), out, run=RunSettings(t_end=0.01), resume=out)


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_leaves_a_valid_file_that_resumes_exactly(tmp_path, signum, status):
    """A real signal to this process mid-run (sent from the progress callback, so it arrives
    while the run is going on): the run stops at the end of the chunk, leaves an interrupted
    file with a checkpoint, and its resume ends bit for bit where an uninterrupted run ends."""
    import os

    from granflow.driver import RunInterrupted

    cfg = small()
    whole = tmp_path / "whole.h5"
    simulate(cfg, whole, run=RunSettings(t_end=0.3, frame_interval=0.05, seed=7))
    sent, handler = [], signal.getsignal(signum)

    def signal_after_a_while(event):
        if event.completed >= 0.1 and not sent:
            sent.append(event.completed)
            os.kill(os.getpid(), signum)

    cut = tmp_path / "cut.h5"
    with pytest.raises(RunInterrupted) as err:
        simulate(
            cfg,
            cut,
            run=RunSettings(t_end=0.3, frame_interval=0.05, seed=7),
            progress=signal_after_a_while,
        )
    assert err.value.exit_code == status and err.value.summary["interrupted"]
    assert signal.getsignal(signum) is handler  # the driver put the handler back
    with h5py.File(cut, "r") as f:
        assert f.attrs["status"] == "interrupted" and "checkpoint" in f
        assert sent[0] <= f["checkpoint"].attrs["time"] < 0.3
    simulate(cfg, cut, run=RunSettings(t_end=0.3, frame_interval=0.05, seed=7), resume=cut)
    with h5py.File(whole, "r") as a, h5py.File(cut, "r") as b:
        np.testing.assert_array_equal(
            a["particles/all/position/value"][()], b["particles/all/position/value"][()]
        )


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")  # a 0.3 tau run
def test_periodic_checkpoint_survives_a_crash_and_resumes_exactly(tmp_path):
    """run.checkpoint_interval puts a resumable copy at the output path while running: a run
    that dies without a chance to write anything (here an exception out of the progress
    callback; a kill -9 alike) leaves the last one, and resuming it ends bit for bit where
    an uninterrupted run ends, frames, observables and on-the-fly profiles included."""
    from granflow.profiling import ProfileSettings

    cfg = small()
    profile = OnTheFlyProfile(sample_interval=0.02, settings=ProfileSettings(layer_width=1.0))
    settings = {"t_end": 0.3, "frame_interval": 0.05, "seed": 7}
    whole = tmp_path / "whole.h5"
    simulate(cfg, whole, run=RunSettings(**settings), profile=profile)

    def crash_after_a_while(event):
        if event.completed >= 0.17:
            raise RuntimeError("node lost")

    cut = tmp_path / "cut.h5"
    with pytest.raises(RuntimeError, match="node lost"):
        simulate(
            cfg,
            cut,
            run=RunSettings(**settings, checkpoint_interval=0.04),
            profile=profile,
            progress=crash_after_a_while,
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.h5", "whole.h5"]  # no debris
    with h5py.File(cut, "r") as f:
        assert f.attrs["status"] == "checkpoint"
        t_checkpoint = f["checkpoint"].attrs["time"]
        assert 0.159 < t_checkpoint < 0.17  # the last multiple of 0.04 before the crash
        assert f["particles/all/position/time"][-1] <= t_checkpoint + 1e-12
    simulate(
        cfg, cut, run=RunSettings(**settings, checkpoint_interval=0.04), profile=profile, resume=cut
    )
    with h5py.File(whole, "r") as a, h5py.File(cut, "r") as b:
        assert b.attrs["status"] == "complete"
        for key in (
            "particles/all/position/value",
            "particles/all/omega/value",
            "observables/dissipated_energy/value",
            "observables/contact_count/step",
        ):
            np.testing.assert_array_equal(a[key][()], b[key][()])
        # the neighbour list (when it was last built, so x_build, the pairs, the rebuild count)
        # depends on where the run was cut into calls; it never changes a force
        list_keys = {"x_build", "pair_i", "pair_j", "pair_xi", "total_rebuilds"}
        for key in set(a["checkpoint/state"]) - list_keys:
            np.testing.assert_array_equal(
                a[f"checkpoint/state/{key}"][()], b[f"checkpoint/state/{key}"][()]
            )
        for key in a["profiles"]:
            if isinstance(a[f"profiles/{key}"], h5py.Dataset):
                np.testing.assert_array_equal(a[f"profiles/{key}"][()], b[f"profiles/{key}"][()])


def test_periodic_checkpoints_rewrite_in_place(tmp_path):
    """Many checkpoints do not grow the file: the state datasets are rewritten in place."""
    sizes = {}
    for interval in (0.0, 0.005):
        out = tmp_path / f"run{interval}.h5"
        run = RunSettings(t_end=0.3, frame_interval=0, seed=2, checkpoint_interval=interval)
        simulate(small(), out, run=run)
        sizes[interval] = out.stat().st_size
    assert sizes[0.005] < 1.5 * sizes[0.0], sizes  # 60 checkpoints


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")  # a 0.4 tau run
def test_on_the_fly_profiles_are_written_in_the_profile_schema(tmp_path):
    from granflow.profiling import ProfileSettings
    from granflow.schema import read_profiles

    out = tmp_path / "run.h5"
    profile = OnTheFlyProfile(sample_interval=0.02, settings=ProfileSettings(layer_width=1.0))
    simulate(small(), out, run=RunSettings(t_end=0.4, frame_interval=0, seed=1), profile=profile)
    with h5py.File(out, "r") as f:
        assert "position" not in f["particles/all"]  # no frames stored
        assert "profiles" in f
    profiles = read_profiles(out)
    assert profiles.n_frames == 21
    assert np.nansum(profiles.fields["n"].mean) > 0


def test_cli_dry_run_and_run(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(
        '[engine]\nkind = "dem"\n[engine.domain]\nlength = 40.0\n[engine.particles]\n'
        "count = 50\n[run]\nt_end = 0.05\nframe_interval = 0.05\nseed = 3\n"
    )
    runner = CliRunner()
    res = runner.invoke(
        main,
        [
            "simulate",
            str(scene),
            "-o",
            str(tmp_path / "r.h5"),
            "--dry-run",
            "--set",
            "engine.contact.e_n=0.8",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "e_n = 0.8" in res.output and "dt = " in res.output
    res = runner.invoke(main, ["-q", "simulate", str(scene), "-o", str(tmp_path / "r.h5")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "r.h5").exists()
    res = runner.invoke(
        main,
        ["simulate", str(scene), "-o", str(tmp_path / "bad.h5"), "--set", "engine.contact.mu=-1"],
    )
    assert res.exit_code == 2 and "engine.contact.mu" in res.output
    assert not (tmp_path / "bad.h5").exists()


def test_example_scene_validates():
    from pathlib import Path

    from granflow.scene import resolve_scene as resolve

    root = Path(__file__).resolve().parents[2]
    engine, cfg, run, profile, _ = resolve(root / "examples" / "mn01.toml", ())
    assert cfg.particles.count == 1000 and cfg.domain.length == 1002
    assert cfg.gravity.sin == 0.45 and cfg.contact.e_n == 0.7 and cfg.contact.mu == 0.5
    assert cfg.contact.k_t == pytest.approx(2 * cfg.contact.k_n / 7)
    assert profile is not None and profile.settings.t_start == 1000


def test_cli_resume_continues_a_run(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(
        '[engine]\nkind = "dem"\n[engine.domain]\nlength = 40.0\n[engine.particles]\n'
        "count = 30\n[run]\nt_end = 0.02\nframe_interval = 0.01\nseed = 3\n"
    )
    out = tmp_path / "r.h5"
    runner = CliRunner()
    assert runner.invoke(main, ["-q", "simulate", str(scene), "-o", str(out)]).exit_code == 0
    res = runner.invoke(
        main,
        [
            "-q",
            "simulate",
            str(scene),
            "-o",
            str(out),
            "--resume",
            str(out),
            "--set",
            "run.t_end=0.04",
        ],
    )
    assert res.exit_code == 0, res.output
    with h5py.File(out, "r") as f:
        assert f["particles/all/position/time"][-1] == pytest.approx(0.04, abs=1e-3)


def _file_scene(path):
    return small(
        particles={"source": "file", "file": str(path)},
        effects=[
            "gravity",
            "normal_contact",
            "tangential_friction",
            "rotation",
            "bumpy_base",
            "periodic_x",
        ],
    )


def test_particles_from_csv_and_hdf5(tmp_path):
    from granflow_dem.simulation import Simulation

    csv = tmp_path / "p.csv"
    csv.write_text(
        "x,y,vx,vy,omega,diameter,fixed\n5,3,1,0,0.5,1,0\n8,3,0,0,0,1.2,0\n20,0.2,0,0,0,1,1\n"
    )
    sim = Simulation(_file_scene(csv), seed=0)
    assert sim.n_flow == 2 and sim.n_total == 3  # plus the regular base
    np.testing.assert_allclose(sim.velocities()[0], [1.0, 0.0], atol=1e-12)  # as in the file
    assert sim.spins()[0] == pytest.approx(0.5)
    h5 = tmp_path / "p.h5"
    with h5py.File(h5, "w") as f:
        for name, col in zip(
            ["x", "y", "diameter"], [[5.0, 8.0], [3.0, 3.0], [1.0, 1.0]], strict=True
        ):
            f[name] = np.array(col)
    sim = Simulation(_file_scene(h5), seed=0)
    assert sim.n_flow == 2
    np.testing.assert_allclose(sim.velocities()[:2], 0.0, atol=1e-12)  # vx, vy default 0


def test_bad_particle_files_name_file_line_and_column(tmp_path):
    from granflow_dem.simulation import Simulation

    from granflow.errors import InputFileError

    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,diameter\n1,2,1\n3,oops,1\n")
    with pytest.raises(InputFileError, match=r"bad.csv:3: column y: 'oops' is not a number"):
        Simulation(_file_scene(bad), seed=0)
    bad.write_text("x,y,size\n1,2,1\n")
    with pytest.raises(InputFileError, match=r"unknown column\(s\) \['size'\]"):
        Simulation(_file_scene(bad), seed=0)
    bad.write_text("x,y,diameter\n1,2,1\n1.5,2,1\n")
    with pytest.raises(ConfigError, match="overlap"):
        Simulation(_file_scene(bad), seed=0)


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")
def test_on_the_fly_profiles_of_a_window_equal_the_run_frames_profiled_afterwards(tmp_path):
    """A sample outside the profile window is counted without making its frame (a run makes
    none it does not use). The run's own frames, stored at every sample and profiled
    afterwards, frames outside the window included, give the same profiles and the same
    account of what was left out."""
    from granflow.profiling import LayerAccumulator, ProfileSettings
    from granflow.schema import read_profiles

    settings = ProfileSettings(layer_width=1.0, t_start=0.2, t_end=0.3)
    out = tmp_path / "run.h5"
    run = RunSettings(t_end=0.4, frame_interval=0.02, seed=1)
    profile = OnTheFlyProfile(sample_interval=0.02, settings=settings)
    simulate(small(), out, run=run, profile=profile)
    on_the_fly = read_profiles(out)
    frames = list(iter_frames(out))
    assert len(frames) == 21
    later = LayerAccumulator(settings, on_the_fly.scene)
    for frame in frames:
        later.add(frame)
    afterwards = later.result(on_the_fly.source)
    assert on_the_fly.n_frames == afterwards.n_frames == 5
    for name in ("n", "u", "T", "omega"):
        np.testing.assert_array_equal(on_the_fly.fields[name].mean, afterwards.fields[name].mean)
    with h5py.File(out, "r") as f:  # the run's account of the samples outside the window
        assert f["checkpoint/profile"].attrs["n_skipped"] == later.state()["n_skipped"] == 16
        np.testing.assert_array_equal(f["checkpoint/profile/t_seen"][()], later.state()["t_seen"])
    assert later.state()["t_seen"][0] == 0.0 and later.state()["t_seen"][1] > 0.39


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")
def test_resumed_on_the_fly_profiles_equal_uninterrupted_ones(tmp_path):
    from granflow.profiling import ProfileSettings
    from granflow.schema import read_profiles

    def profile():
        return OnTheFlyProfile(sample_interval=0.02, settings=ProfileSettings(layer_width=1.0))

    whole, part = tmp_path / "whole.h5", tmp_path / "part.h5"
    run = RunSettings(t_end=0.4, frame_interval=0, seed=4)
    simulate(small(), whole, run=run, profile=profile())
    simulate(small(), part, run=run.model_copy(update={"t_end": 0.2}), profile=profile())
    simulate(small(), part, run=run, profile=profile(), resume=part)
    a, b = read_profiles(whole), read_profiles(part)
    assert a.n_frames == b.n_frames == 21
    for name in ("n", "u", "T"):
        np.testing.assert_array_equal(a.fields[name].mean, b.fields[name].mean)
