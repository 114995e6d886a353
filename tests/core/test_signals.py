"""Real signals to a real `granflow simulate` process running the numba DEM engine.

The run driver takes SIGINT and SIGTERM as a flag checked between two compiled chunks (never
an exception raised inside a numba kernel, which surfaces as a SystemError and loses the
state): the process exits 130 or 143 and leaves an interrupted run file with a checkpoint,
whose resume ends bit for bit where the uninterrupted run ends.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from granflow.driver import RunInterrupted

SCENE = """[engine]
kind = "dem"
[engine.domain]
length = 40.0
[engine.particles]
count = 80
[engine.contact]
k_n = 2e4
[run]
t_end = 20.0
frame_interval = 1.0
observable_interval = 0.5
seed = 11
checkpoint_interval = 0.5
[profile]
sample_interval = 0.25
"""


def granflow(*args: str) -> list[str]:
    return [sys.executable, "-m", "granflow", "-q", *args]


def compare(whole, resumed) -> None:
    with h5py.File(whole, "r") as a, h5py.File(resumed, "r") as b:
        assert a.attrs["status"] == b.attrs["status"] == "complete"
        keys = [f"particles/all/{name}/value" for name in ("position", "velocity", "omega")]
        keys += [f"observables/{name}/value" for name in a["observables"]]
        keys += [f"profiles/layers/{name}/mean" for name in ("n", "u", "T", "omega")]
        keys += [f"checkpoint/state/{name}" for name in ("x", "v", "w", "pair_xi", "base_xi")]
        for key in keys:
            np.testing.assert_array_equal(a[key][()], b[key][()], err_msg=key)
        assert "resume_1" in b["provenance"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """(scene file, the run file of its uninterrupted run)."""
    folder = tmp_path_factory.mktemp("signals")
    scene, whole = folder / "scene.toml", folder / "whole.h5"
    scene.write_text(SCENE)
    subprocess.run(granflow("simulate", str(scene), "-o", str(whole)), check=True, timeout=600)
    return scene, whole


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signalled_run_resumes_to_the_uninterrupted_one(uninterrupted, tmp_path, signum, status):
    scene, whole = uninterrupted
    cut = tmp_path / "cut.h5"
    proc = subprocess.Popen(
        granflow("simulate", str(scene), "-o", str(cut)), stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 300
    while not cut.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)  # the first periodic checkpoint: the loop is stepping
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == status, err
    assert "Traceback" not in err and "SystemError" not in err
    with h5py.File(cut, "r") as f:
        assert f.attrs["status"] == "interrupted"
        assert 0 < f["checkpoint"].attrs["time"] < 20.0
    resume = granflow("simulate", str(scene), "-o", str(cut), "--resume", str(cut))
    subprocess.run(resume, check=True, timeout=600)
    compare(whole, cut)


def test_the_profile_window_is_checked_for_python_callers_too(tmp_path):
    from granflow_dem import simulate
    from granflow_dem.config import SceneConfig

    from granflow.errors import ConfigError
    from granflow.profiling import ProfileSettings
    from granflow.run import OnTheFlyProfile, RunSettings

    profile = OnTheFlyProfile(settings=ProfileSettings(t_start=2.0))
    with pytest.raises(ConfigError) as err:
        simulate(SceneConfig(), tmp_path / "r.h5", run=RunSettings(t_end=1.0), profile=profile)
    assert err.value.key == "profile.t_start" and not (tmp_path / "r.h5").exists()


def test_run_interrupted_carries_the_exit_status():
    assert RunInterrupted({}, signal.SIGINT, "x").exit_code == 130
    assert RunInterrupted({}, signal.SIGTERM, "x").exit_code == 143
