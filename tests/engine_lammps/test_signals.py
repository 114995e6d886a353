"""Real signals to a real `granflow simulate --engine lammps` (one MPI rank: LAMMPS in the
process, stepped by the run driver): one line, exit 130 / 143, and a valid interrupted file
whose frames and observables are, bit for bit, the first ones of the uninterrupted run (LAMMPS
gives the same numbers however its steps are split into ``run N`` chunks). The engine cannot
resume (docs/lammps-engine.md says why): a --resume of the file is refused with exit 2. The
engine's folder beside the output follows the umask."""

from __future__ import annotations

import random
import signal
import stat
import subprocess
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from granflow_engine_lammps import lammps_available

from ..core.real_signals import Process, datasets, file_status, granflow

pytestmark = pytest.mark.skipif(
    not lammps_available(), reason='LAMMPS is not importable (pip install "lammps[mpi]")'
)

T_END = 30.0
SCENE = f"""[engine]
kind = "dem"
[engine.domain]
length = 30.0
[engine.particles]
count = 50
[engine.contact]
k_n = 2e4
[run]
t_end = {T_END}
frame_interval = 0.1
seed = 3
[profile]
sample_interval = 0.25
t_start = 4.0
t_end = 8.0
"""
STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lammps-signals")
    scene, whole = folder / "scene.toml", folder / "whole.h5"
    scene.write_text(SCENE)
    command = granflow("simulate", scene, "-o", whole, "--engine", "lammps")
    subprocess.run(command, check=True, capture_output=True, timeout=600)
    return scene, whole


def wait_for_lammps(out: Path, process: Process, timeout: float = 600) -> None:
    """Until LAMMPS runs: its log in the engine's (temporary) folder beside the output."""
    deadline = time.monotonic() + timeout
    while process.alive and time.monotonic() < deadline:
        if list(out.parent.glob(f".{out.name}.lammps-*/log.lammps")):
            return
        time.sleep(0.005)
    raise AssertionError("LAMMPS never started")


def signal_lammps(uninterrupted, folder: Path, signum: int, delay: float) -> float:
    """Signal a LAMMPS run ``delay`` s after LAMMPS started; check what it leaves against the
    uninterrupted run; returns the time it stopped at."""
    scene, whole = uninterrupted
    out = folder / "cut.h5"
    process = Process(granflow("simulate", scene, "-o", out, "--engine", "lammps"), umask=0o027)
    process.wait_for_handlers()
    wait_for_lammps(out, process)
    time.sleep(delay)
    process.send(signum)
    outcome = process.finish()
    assert outcome.returncode == STATUS[signum], outcome.stderr
    status, t_checkpoint = file_status(out)
    assert t_checkpoint is None  # no checkpoint: no resume
    line = outcome.interrupt_line(after_work=status == "complete")
    if status == "complete":  # the signal came as the run ended
        assert "holds the complete run" in line, line
    else:
        assert status == "interrupted", status
        assert "the lammps engine cannot resume it" in line, line
    with h5py.File(whole, "r") as a, h5py.File(out, "r") as b:
        t = float(b["particles/all/position/time"][-1])
        assert 0 <= t < T_END or status == "complete"
        full, cut = datasets(a["particles"]), datasets(b["particles"])
        full.update({f"obs/{k}": v for k, v in datasets(a["observables"]).items()})
        cut.update({f"obs/{k}": v for k, v in datasets(b["observables"]).items()})
    assert sorted(full) == sorted(cut)
    for key, value in cut.items():  # the run up to the signal, exactly
        np.testing.assert_array_equal(value, full[key][: len(value)], err_msg=key)
    engine_folder = out.with_name(out.name + ".lammps")
    assert stat.S_IMODE(engine_folder.stat().st_mode) == 0o750  # as the umask 027 says
    assert stat.S_IMODE(out.stat().st_mode) == 0o640
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]
    return t


def test_a_signal_leaves_the_lammps_run_up_to_there(uninterrupted, tmp_path):
    t = signal_lammps(uninterrupted, tmp_path, signal.SIGINT, 1.0)
    scene, _ = uninterrupted
    out = tmp_path / "cut.h5"
    refused = subprocess.run(
        granflow("simulate", scene, "-o", out, "--engine", "lammps", "--resume", out),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert refused.returncode == 2 and "cannot resume" in refused.stderr
    assert file_status(out)[0] == "interrupted" and 0 < t < T_END


@pytest.mark.slow
def test_signals_at_random_moments_of_lammps_runs(uninterrupted, tmp_path):
    rng = random.Random(1802)
    stopped = []
    for i in range(6):
        folder = tmp_path / f"case{i}"
        folder.mkdir()
        signum = rng.choice([signal.SIGINT, signal.SIGTERM])
        stopped.append(signal_lammps(uninterrupted, folder, signum, rng.uniform(0.0, 3.0)))
    print("stopped at t =", stopped)


@pytest.mark.slow
def test_a_lammps_restart_is_not_the_run_continued(tmp_path):
    """Why the engine has no resume (docs/lammps-engine.md): LAMMPS's own restart of this
    scene does not continue it bit for bit (its read_restart documentation says granular pair
    styles do not restart exactly). Should a LAMMPS version make it exact, this fails, and a
    restart-based resume becomes possible."""
    from granflow_engine_lammps import LammpsConfig, LammpsEngine

    from granflow.config import validate

    cfg = validate(
        LammpsConfig,
        {"domain": {"length": 30.0}, "particles": {"count": 50}, "contact": {"k_n": 2e4}},
        source="t",
        prefix="engine",
    )
    engine, half = LammpsEngine(), 4000

    def stepper(name: str):
        (tmp_path / name).mkdir()
        return engine.start(cfg, 3, workdir=tmp_path / name)

    whole = stepper("whole")
    whole.advance(2 * half)
    continued = whole.frame()
    whole.close()
    first = stepper("first")
    first.advance(half)
    restart = tmp_path / "half.restart"
    first.lmp.command(f"write_restart {restart} noinit")
    first.advance(half)
    assert np.array_equal(first.frame().position, continued.position)  # no side effect
    first.close()
    second = stepper("second")
    commands = second.scene.scene_commands(folder=f"{tmp_path / 'second'}/")
    groups = next(i for i, c in enumerate(commands) if c.startswith("group fixed"))
    after_groups = commands[groups:]
    second.lmp.commands_list(
        ["clear", "units lj", "dimension 2", "atom_style sphere", "comm_modify vel yes",
         f"read_restart {restart}", *after_groups[1:], "run 0 post no"]
    )  # fmt: skip
    second.step = half
    second.advance(half)
    restarted = second.frame()
    second.close()
    difference = np.abs(restarted.position - continued.position).max()
    print(f"restart vs continued run after {half} + {half} steps: max |dx| = {difference:.3g}")
    assert difference > 0


@pytest.mark.slow
def test_ctrl_c_to_a_run_on_two_mpi_ranks_writes_nothing_and_says_so(uninterrupted, tmp_path):
    """Several ranks run in one piece in a child mpiexec (no file until the end): Ctrl-C to the
    terminal's group, which reaches mpiexec and the ranks too, still ends with one line and
    status 130, and leaves no output and no engine folder."""
    from granflow_engine_lammps.library import LammpsUnavailableError, mpi_commands

    try:
        mpi_commands(2)
    except LammpsUnavailableError as exc:
        pytest.skip(str(exc))
    scene, _ = uninterrupted
    out = tmp_path / "mpi.h5"
    argv = granflow(
        "simulate", scene, "-o", out, "--engine", "lammps", "--set", "engine.mpi_ranks=2"
    )
    process = Process(argv)
    process.wait_for_handlers()
    wait_for_lammps(out, process)
    time.sleep(0.5)
    process.send(signal.SIGINT, group=True)
    outcome = process.finish()
    assert outcome.returncode == 130, outcome.stderr
    assert outcome.lines == [
        "interrupted by SIGINT: the lammps engine runs this scene in one piece and keeps no "
        "checkpoint, so nothing was written"
    ], outcome.stderr
    assert list(tmp_path.iterdir()) == []
