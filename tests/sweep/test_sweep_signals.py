"""Real signals to a real `granflow sweep` on its own local cluster: Ctrl-C to the terminal's
whole process group (the workers get it too), SIGTERM to the sweep's process alone or to the
group (a batch system's kill), and SIGKILL to the group (nothing can run): one line, status
130 / 143 (SIGKILL: none), finished runs kept in the cache, the running ones stopped at the end
of a chunk with an interrupted file (or, after SIGKILL, their last periodic checkpoint); the
same command again resumes them, and every run's profiles and fits equal those of a clean
sweep, bit for bit."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import h5py
import pytest

from granflow.schema import read_profiles  # noqa: E402
from granflow.sweep import build_plan, run_sweep  # noqa: E402
from granflow.sweep.plan import result_done  # noqa: E402

from ..core.real_signals import Process, granflow

pytest.importorskip("distributed")

# four runs of a few seconds each on two workers; a checkpoint every 2 tau shows how far the
# runs are (and is what a SIGKILLed sweep resumes from)
BODY = """\
[axes]
"run.seed" = [1, 2, 3, 4]
[set]
"run.t_end" = 40.0
"run.checkpoint_interval" = 2.0
"profile.t_end" = 40.0
[fit]
models = ["density"]
"""


def sim_files(out: Path) -> list[Path]:
    return sorted((out / "cache").glob("sim-*.h5"))


def wait_for_running_runs(out: Path, process: Process, t: float, timeout: float = 600) -> None:
    """Until some run has published a checkpoint at simulated time >= t."""
    deadline = time.monotonic() + timeout
    while process.alive and time.monotonic() < deadline:
        for path in sim_files(out):
            try:
                with h5py.File(path, "r") as f:
                    if float(f["checkpoint"].attrs["time"]) >= t:
                        return
            except (OSError, KeyError):
                pass
        time.sleep(0.05)
    raise AssertionError("no run got going")


def states(out: Path) -> dict[str, tuple[str, float, int]]:
    """Per run file: (status, checkpoint time, number of resumes)."""
    found = {}
    for path in sim_files(out):
        with h5py.File(path, "r") as f:
            resumes = sum(name.startswith("resume_") for name in f["provenance"])
            found[path.name] = (f.attrs["status"], f["checkpoint"].attrs["time"], resumes)
    return found


@pytest.fixture(scope="module")
def clean(tmp_path_factory, dask_client, tiny_scene):
    """The sweep done without interruption (the reference), and its sweep file."""
    folder = tmp_path_factory.mktemp("clean")
    (folder / "scene.toml").write_text(tiny_scene)
    path = folder / "sweep.toml"
    path.write_text('scene = "scene.toml"\n' + BODY)
    plan = build_plan(path, folder / "out")
    outcome = run_sweep(plan, client=dask_client)
    assert [r["status"] for r in outcome.records] == ["ok"] * 4
    return path, plan


def assert_same_results(plan, clean_plan) -> None:
    for run, ref in zip(plan.runs, clean_plan.runs, strict=True):
        assert run.task.run_key == ref.task.run_key
        a, b = read_profiles(run.task.result_path), read_profiles(ref.task.result_path)
        for name in b.fields:
            for part in ("mean", "stderr", "count"):
                x, y = getattr(a.fields[name], part), getattr(b.fields[name], part)
                assert x.tobytes() == y.tobytes(), (run.index, name, part)
        assert a.fits["density"].parameters == b.fits["density"].parameters


def interrupt_sweep(clean, tmp_path, signum: int, *, group: bool, at: float = 4.0):
    """Start the sweep as a command, signal it once a run is at t >= ``at``; returns (the
    outcome, the run files' states after it, the output folder)."""
    path, _ = clean
    out = tmp_path / "out"
    process = Process(granflow("sweep", path, "-o", out, "--workers", "2"))
    process.wait_for_handlers()
    wait_for_running_runs(out, process, at)
    process.send(signum, group=group)
    return process.finish(), states(out), out


def resume_and_compare(clean, out: Path) -> dict:
    path, clean_plan = clean
    again = subprocess.run(
        granflow("sweep", path, "-o", out, "--workers", "2"),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert again.returncode == 0, again.stderr
    plan = build_plan(path, out)
    assert all(result_done(r.task.result_path, r.task.run_key) for r in plan.runs)
    assert_same_results(plan, clean_plan)
    assert not list((out / "cache").glob(".*.tmp"))
    return states(out)


def check_interrupted(outcome, before: dict, status: int) -> None:
    assert outcome.returncode == status, outcome.stderr
    assert "run the same command again to resume" in outcome.interrupt_line()
    stopped = [name for name, (s, _, _) in before.items() if s == "interrupted"]
    finished = [name for name, (s, _, _) in before.items() if s == "complete"]
    assert stopped, before  # the running runs wrote their interrupted files
    assert len(stopped) <= 2 and len(stopped) + len(finished) == len(before)


def test_ctrl_c_to_the_terminal_group_stops_and_the_same_command_resumes(clean, tmp_path):
    """SIGINT to every process of the sweep (client and workers), as Ctrl-C in a terminal."""
    outcome, before, out = interrupt_sweep(clean, tmp_path, signal.SIGINT, group=True)
    check_interrupted(outcome, before, 130)
    after = resume_and_compare(clean, out)
    for name, (status, _, resumes) in before.items():
        if status == "interrupted":  # continued, not started again
            assert after[name][0] == "complete" and after[name][2] == resumes + 1


@pytest.mark.slow
@pytest.mark.parametrize("group", [False, True], ids=["main-process", "process-group"])
def test_sigterm_stops_and_the_same_command_resumes(clean, tmp_path, group):
    outcome, before, out = interrupt_sweep(clean, tmp_path, signal.SIGTERM, group=group)
    check_interrupted(outcome, before, 143)
    after = resume_and_compare(clean, out)
    for name, (status, _, resumes) in before.items():
        if status == "interrupted":
            assert after[name][0] == "complete" and after[name][2] == resumes + 1


@pytest.mark.slow
def test_a_sigkilled_sweep_resumes_its_runs_from_their_periodic_checkpoints(clean, tmp_path):
    """SIGKILL to the whole group: no handler runs, the runs in progress leave only the
    periodic checkpoint at their run file (status 'checkpoint'); the same command continues
    each from there (a resume_1 record), to the results of a clean sweep."""
    outcome, before, out = interrupt_sweep(clean, tmp_path, signal.SIGKILL, group=True)
    assert outcome.returncode == -signal.SIGKILL
    from_checkpoint = [name for name, (s, _, _) in before.items() if s == "checkpoint"]
    assert from_checkpoint, before
    for debris in (out / "cache").glob(".*.tmp"):  # the killed runs' temporary files
        debris.unlink()
    after = resume_and_compare(clean, out)
    for name in from_checkpoint:
        assert after[name][0] == "complete" and after[name][2] == before[name][2] + 1
