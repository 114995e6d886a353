"""examples/granflow-ballistic, installed from its wheel beside granflow's: a third-party engine
that only steps gets frames, observables, on-the-fly profiles, checkpoints, Ctrl-C and a
bit-identical --resume from the core, and passes the engine contract test.

Its disks fly under gravity and bounce elastically off the floor: the frames are checked
against the closed-form trajectory (a parabola until the first impact, then periodic with the
period 2w/g of a bounce at speed w), not against a second integration.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from granflow.schema import read_profiles
from granflow.trajectory import iter_frames

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "granflow-ballistic"
SCENE = """[engine]
kind = "ballistic"
[run]
t_end = {t_end}
frame_interval = 0.25
seed = 4
checkpoint_interval = {checkpoint}
[profile]
sample_interval = 0.05
origin = 0.0
"""


@pytest.fixture(scope="module")
def site(installed, pip_install):
    tmp, target = installed
    pip_install(target, EXAMPLE, tmp)
    return tmp, target


def scene(tmp, t_end: float, checkpoint: float = 0.0, name: str = "scene.toml"):
    path = tmp / name
    path.write_text(SCENE.format(t_end=t_end, checkpoint=checkpoint))
    return path


def exact(first, t: float, g: float = 1.0, r: float = 0.5, length: float = 20.0):
    """Position and velocity at time t of disks that started as ``first``."""
    y0, vy0 = first.position[:, 1], first.velocity[:, 1]
    w = np.sqrt(vy0**2 + 2 * g * (y0 - r))  # speed at the floor
    t1 = (vy0 + w) / g  # the first impact
    tau = np.mod(t - t1, 2 * w / g)
    before = t < t1
    y = np.where(before, y0 + vy0 * t - g * t * t / 2, r + w * tau - g * tau * tau / 2)
    vy = np.where(before, vy0 - g * t, w - g * tau)
    x = np.mod(first.position[:, 0] + first.velocity[:, 0] * t, length)
    return np.column_stack([x, y]), np.column_stack([first.velocity[:, 0], vy])


def test_the_engine_is_found_and_its_kind_alone_is_a_scene(site, run_isolated):
    tmp, target = site
    listed = run_isolated(target, "plugins", "--json", "--kind", "engine", cwd=tmp)
    assert listed.returncode == 0, listed.stderr
    assert '"granflow-ballistic"' in listed.stdout and '"ballistic"' in listed.stdout
    (tmp / "bare.toml").write_text('[engine]\nkind = "ballistic"\n')
    dry = run_isolated(target, "simulate", "bare.toml", "-o", "x.h5", "--dry-run", cwd=tmp)
    assert dry.returncode == 0, dry.stderr
    assert "engine ballistic: 20 disks" in dry.stdout and "100000 steps" in dry.stdout


def test_frames_follow_the_exact_trajectory_and_profiles_are_written(site, run_isolated):
    tmp, target = site
    out = tmp / "run.h5"
    result = run_isolated(target, "-q", "simulate", str(scene(tmp, 3.0)), "-o", str(out), cwd=tmp)
    assert result.returncode == 0, result.stderr
    frames = list(iter_frames(out))
    assert len(frames) == 13 and frames[-1].time == pytest.approx(3.0, rel=1e-12)
    for frame in frames[1:]:
        x, v = exact(frames[0], frame.time)
        dx = np.mod(frame.position[:, 0] - x[:, 0] + 10.0, 20.0) - 10.0  # periodic in x
        assert np.abs(dx).max() < 1e-9
        np.testing.assert_allclose(frame.position[:, 1], x[:, 1], rtol=0, atol=1e-9)
        np.testing.assert_allclose(frame.velocity, v, rtol=0, atol=1e-9)
    assert (frames[-1].velocity[:, 1] != frames[0].velocity[:, 1] - 3.0).any()  # they bounced
    with h5py.File(out, "r") as f:
        energy = f["observables/kinetic_energy_translational/value"][()]
        energy = energy + f["observables/potential_energy/value"][()]
        assert sorted(f["observables"]) == ["kinetic_energy_translational", "potential_energy"]
        assert f["parameters"].attrs["engine"] == "ballistic" and "checkpoint" in f
    np.testing.assert_allclose(energy, energy[0], rtol=1e-12)  # elastic: energy is conserved
    profiles = read_profiles(out)
    assert profiles.n_frames == 61 and np.nansum(profiles.fields["n"].mean) > 0


def same_runs(a_path, b_path) -> None:
    with h5py.File(a_path, "r") as a, h5py.File(b_path, "r") as b:
        assert a.attrs["status"] == b.attrs["status"] == "complete"
        keys = ["particles/all/position/value", "particles/all/velocity/value"]
        keys += [f"observables/{name}/value" for name in a["observables"]]
        keys += [f"profiles/layers/{name}/mean" for name in ("n", "u", "T")]
        keys += [f"checkpoint/state/{name}" for name in ("x", "v")]
        for key in keys:
            np.testing.assert_array_equal(a[key][()], b[key][()], err_msg=key)


def test_a_resumed_run_is_the_uninterrupted_one(site, run_isolated):
    tmp, target = site
    whole, part = tmp / "whole.h5", tmp / "part.h5"
    long, short = scene(tmp, 3.0, name="long.toml"), scene(tmp, 1.3, name="short.toml")
    for args in (
        (str(long), "-o", str(whole)),
        (str(short), "-o", str(part)),
        (str(long), "-o", str(part), "--resume", str(part)),
    ):
        result = run_isolated(target, "-q", "simulate", *args, cwd=tmp)
        assert result.returncode == 0, result.stderr
    same_runs(whole, part)


def test_ctrl_c_leaves_a_file_whose_resume_is_the_uninterrupted_run(
    site, run_isolated, isolated_env
):
    """A real SIGINT to a running `granflow simulate`: exit 130, an interrupted file with a
    checkpoint, and resuming it gives the uninterrupted run bit for bit."""
    tmp, target = site
    path, cut, whole = (
        scene(tmp, 12.0, checkpoint=0.5, name="ctrl_c.toml"),
        tmp / "cut.h5",
        tmp / "w.h5",
    )
    command = [sys.executable, "-S", "-m", "granflow", "-q", "simulate", str(path), "-o", str(cut)]
    proc = subprocess.Popen(command, cwd=tmp, env=isolated_env(target), stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not cut.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)  # the first checkpoint: the run is stepping
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err.decode()
    with h5py.File(cut, "r") as f:
        assert f.attrs["status"] == "interrupted" and f["checkpoint"].attrs["time"] < 12.0
    resumed = run_isolated(
        target, "-q", "simulate", str(path), "-o", str(cut), "--resume", str(cut), cwd=tmp
    )
    assert resumed.returncode == 0, resumed.stderr
    assert (
        run_isolated(target, "-q", "simulate", str(path), "-o", str(whole), cwd=tmp).returncode == 0
    )
    same_runs(whole, cut)


def test_the_engine_contract_holds_for_it(site, isolated_env):
    tmp, target = site
    result = subprocess.run(
        [sys.executable, "-S", "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", "ballistic",
         str(ROOT / "tests" / "engines" / "test_contract.py")],
        cwd=ROOT, env=isolated_env(target), capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert " passed" in result.stdout and "failed" not in result.stdout
