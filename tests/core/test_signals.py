"""Real signals to a real `granflow simulate` process running the numba DEM engine.

The command line takes SIGINT and SIGTERM as a flag from the moment it starts, and the run
driver checks it between two compiled chunks (never an exception raised inside a numba
kernel, which surfaces as a SystemError and loses the state). Whatever the moment, before the
run, before, inside or after the profile window, while a periodic checkpoint is being copied
into place, with Ctrl-C pressed again and again while the interrupted file is written, or as
the run ends: the process prints one line, exits 130 or 143, and leaves a valid file (or,
before the run began, none), and running the command the line prints continues it to exactly
the uninterrupted run: every dataset of the file, frames, observables, profiles and the
checkpoint's state, bit for bit. A SIGKILL after a wall-clock checkpoint loses only what came
after it.

The fast tier sends four signals at chosen moments; the slow tier 24 at moments drawn from a
seeded generator (tests/core/real_signals.py says how a moment is observed from outside).
"""

from __future__ import annotations

import random
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import pytest

from granflow.driver import RunInterrupted  # noqa: E402

from .real_signals import (
    Process,
    assert_same_run,
    digest,
    file_status,
    granflow,
    hint_command,
    small_scene,
    wait_for_checkpoint_time,
    wait_for_path,
    wait_for_status,
)

T_END, WINDOW = 12.0, (4.0, 8.0)
CHECKPOINT = 0.5  # simulated time between the periodic checkpoints a moment is observed by
SCENE = small_scene(
    f"t_end = {T_END}\nframe_interval = 0.1\nobservable_interval = 0.5\nseed = 11\n"
    f"[profile]\nsample_interval = 0.25\nt_start = {WINDOW[0]}\nt_end = {WINDOW[1]}\n"
)
#: the run's settings that are not the scene's: the resume hint must repeat them
OVERRIDES = ("--set", f"run.checkpoint_interval={CHECKPOINT}", "--set", "run.seed=11")
STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


@dataclass(frozen=True)
class Moment:
    """When the signal goes: ``start`` ``at`` seconds after granflow took the signals;
    ``time``: once a checkpoint at simulated time >= ``at`` is published; ``publish``: while
    the copy of a periodic checkpoint is written; ``repeat``: like ``time``, then again every
    2 ms until the process ends; ``end``: once the finished file is in place."""

    kind: str
    signum: int
    at: float = 0.0

    def __str__(self) -> str:
        return f"{self.kind}-{signal.Signals(self.signum).name}-{self.at:.3g}"


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """(scene file, the run file of its uninterrupted run)."""
    folder = tmp_path_factory.mktemp("signals")
    scene, whole = folder / "scene.toml", folder / "whole.h5"
    scene.write_text(SCENE)
    run = granflow("simulate", scene, "-o", whole, *OVERRIDES)
    subprocess.run(run, check=True, timeout=600, capture_output=True)
    return scene, whole


def send_at(moment: Moment, process: Process, out: Path) -> float | None:
    """Send the signal at ``moment``; the simulated time of the checkpoint it was sent after
    (None for the moments not tied to one)."""
    seen = None
    process.wait_for_handlers()
    if moment.kind == "start":
        time.sleep(moment.at)
    elif moment.kind in ("time", "repeat"):
        seen = wait_for_checkpoint_time(out, moment.at, process)
    elif moment.kind == "publish":
        wait_for_checkpoint_time(out, moment.at, process)  # then the next copy, caught live
        wait_for_path(out.with_name(f".{out.name}.checkpoint.tmp"), process)
    elif moment.kind == "end":
        wait_for_status(out, "complete", process)
    if moment.kind == "repeat":
        process.send_repeatedly(moment.signum)
    else:
        process.send(moment.signum)
    return seen


def where(out: Path, line: str) -> str:
    """Where in the run the signal landed, from what it left."""
    if not out.exists():
        assert "before the run started: nothing was written" in line, line
        return "before the run"
    status, t = file_status(out)
    if status == "complete":
        return "as the run ended"
    assert status == "interrupted" and t is not None and 0 <= t < T_END
    return where_in_time(t)


def where_in_time(t: float) -> str:
    if t < WINDOW[0]:
        return "before the window"
    return "inside the window" if t < WINDOW[1] else "after the window"


def interrupt_and_resume(uninterrupted, folder: Path, moment: Moment) -> tuple[str, float | None]:
    """Signal a run at ``moment``, check what it leaves, continue it with the printed command
    and compare it with the uninterrupted run; returns where the signal landed and the time of
    the checkpoint it was sent after (see send_at)."""
    scene, whole = uninterrupted
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "cut.h5"
    # a copy in flight is caught by busy-waiting: the run goes at the lowest priority then
    nice = 19 if moment.kind == "publish" else 0
    process = Process(granflow("simulate", scene, "-o", out, *OVERRIDES), nice=nice)
    seen = send_at(moment, process, out)
    outcome = process.finish()
    decided = moment.kind == "end" and outcome.returncode == 0
    if outcome.signals_sent == 0 or decided:
        # an "end" moment missed: the run had ended first, or had decided its exit status
        # (after which a signal changes nothing, granflow.entry): on a loaded machine the
        # poller can see the complete file late, when the process is tearing down
        assert outcome.returncode == 0, outcome.stderr
        assert not [line for line in outcome.lines if line.startswith("interrupted")]
        if decided:
            assert_same_run(whole, out, resumes=0)
        return "missed", seen
    assert outcome.returncode == STATUS[moment.signum], outcome.stderr
    ended = out.exists() and file_status(out)[0] == "complete"
    line = outcome.interrupt_line(after_work=ended)  # a complete run may have said its piece
    assert line.startswith(f"interrupted by {signal.Signals(moment.signum).name}"), line
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]  # no debris
    landed = where(out, line)
    if landed == "before the run":  # nothing to continue: the same command runs it whole
        subprocess.run(process.proc.args, check=True, timeout=600, capture_output=True)
        assert_same_run(whole, out, resumes=0)
    elif landed == "as the run ended":
        # the run's own line, or, when the signal came after the command had returned,
        # granflow.entry's documented one ("... as granflow ended", the same exit status)
        said = ("holds the complete run", "is complete", "as granflow ended")
        assert any(s in line for s in said), line
        assert_same_run(whole, out, resumes=0)
    else:
        resumed = subprocess.run(hint_command(line), timeout=600, capture_output=True, text=True)
        assert resumed.returncode == 0, resumed.stderr
        assert_same_run(whole, out)
    return landed, seen


FAST = [
    Moment("start", signal.SIGINT, 0.0),
    Moment("time", signal.SIGINT, 2.0),
    Moment("publish", signal.SIGTERM, 5.0),
    Moment("repeat", signal.SIGINT, 9.0),
]


@pytest.mark.parametrize("moment", FAST, ids=str)
def test_a_signal_at_any_moment_leaves_a_file_that_resumes_to_the_whole_run(
    uninterrupted, tmp_path, moment
):
    landed, seen = interrupt_and_resume(uninterrupted, tmp_path / "1", moment)
    for attempt in range(2, 5):  # a copy in flight can still be missed on a loaded machine
        if landed != "missed" or moment.kind != "publish":
            break
        landed, seen = interrupt_and_resume(uninterrupted, tmp_path / str(attempt), moment)
    if moment.kind == "publish":  # the copy caught may be any one after the time waited for
        later = ("before the window", "inside the window", "after the window")
        assert landed in later[later.index(where_in_time(moment.at)) :], (moment, landed)
        return
    if moment.kind == "start":
        assert landed == "before the run", (moment, landed)
        return
    # it stops within a chunk or two after the checkpoint it was sent after (on a loaded
    # machine that may be a later one than the time waited for)
    assert landed in (where_in_time(seen), where_in_time(seen + 0.5)), (moment, seen, landed)


@pytest.fixture(scope="module")
def uninterrupted_with_stress(tmp_path_factory):
    """The same scene with the contact stress measured, and its uninterrupted run: the
    engine integrates the sums only from the sample two before the window (driver,
    ``_measure_from``), a resumed run from where it resumes."""
    folder = tmp_path_factory.mktemp("signals-stress")
    scene, whole = folder / "scene.toml", folder / "whole.h5"
    scene.write_text(SCENE + "contact_stress = true\n")
    run = granflow("simulate", scene, "-o", whole, *OVERRIDES)
    subprocess.run(run, check=True, timeout=600, capture_output=True)
    return scene, whole


@pytest.mark.slow
@pytest.mark.parametrize(
    "moment",
    [Moment("time", signal.SIGINT, 1.0), Moment("time", signal.SIGTERM, 3.6),
     Moment("time", signal.SIGINT, 6.0)],
    ids=str,
)  # fmt: skip
def test_a_run_measuring_the_contact_stress_resumes_to_the_whole_run(
    uninterrupted_with_stress, tmp_path, moment
):
    """Stopped before the measurement starts (t = 3.5 here), between it and the window, and
    inside the window: the continued run is the uninterrupted one, its contact-stress
    profiles and the checkpoint's sums included, bit for bit."""
    landed, _ = interrupt_and_resume(uninterrupted_with_stress, tmp_path, moment)
    assert landed in ("before the window", "inside the window"), (moment, landed)


def slow_moments(n: int = 24, seed: int = 18) -> list[Moment]:
    rng = random.Random(seed)
    kinds = ["start", "time", "time", "time", "time", "publish", "repeat", "end"]
    moments = []
    for i in range(n):
        kind = kinds[i % len(kinds)] if i < len(kinds) else rng.choice(kinds)
        signum = rng.choice([signal.SIGINT, signal.SIGTERM])
        at = rng.uniform(0.0, 1.5) if kind == "start" else rng.uniform(0.0, T_END - 1.0)
        moments.append(Moment(kind, signum, round(at, 3)))
    return moments


@pytest.mark.slow
def test_twenty_four_signals_at_random_moments(uninterrupted, tmp_path):
    """24 real signals at seeded random moments; each case resumed and compared. Prints where
    the signals landed; every part of the run is hit."""
    landed = {}
    for i, moment in enumerate(slow_moments()):
        folder = tmp_path / f"case{i}"
        folder.mkdir()
        landed[str(moment)], _ = interrupt_and_resume(uninterrupted, folder, moment)
    print("\n".join(f"{m}: {w}" for m, w in landed.items()))
    hit = set(landed.values())
    for part in ("before the run", "before the window", "inside the window", "after the window"):
        assert part in hit, landed


def test_a_sigkill_loses_only_what_came_after_the_last_wall_clock_checkpoint(
    uninterrupted, tmp_path
):
    """With no simulated-time interval set, a run checkpoints every
    run.checkpoint_wall_interval seconds (here 0.2 s): SIGKILL it (no handler can run), and
    the last copy at the output path continues to the uninterrupted run, bit for bit."""
    scene, whole = uninterrupted
    out = tmp_path / "killed.h5"
    run = ["--set", "run.checkpoint_wall_interval=0.2", "--set", "run.seed=11"]
    process = Process(granflow("simulate", scene, "-o", out, *run))
    process.wait_for_handlers()
    t_seen = wait_for_checkpoint_time(out, 3.0, process)
    assert t_seen is not None, "no wall-clock checkpoint was published"
    process.send(signal.SIGKILL)
    assert process.finish().returncode == -signal.SIGKILL
    status, t = file_status(out)
    assert status == "checkpoint" and 3.0 <= t < T_END
    with h5py.File(out, "r") as f:  # frames up to the checkpoint, no further
        assert f["particles/all/position/time"][-1] <= t + 1e-12
    debris = [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    for p in debris:  # the killed process's temporary file (documented); the user deletes it
        p.unlink()
    resume = granflow("simulate", scene, "-o", out, "--resume", out, *run)
    subprocess.run(resume, check=True, timeout=600, capture_output=True)
    assert_same_run(whole, out)


def test_resuming_a_finished_run_says_so_and_touches_nothing(uninterrupted, tmp_path):
    scene, whole = uninterrupted
    before, mtime = digest(whole), whole.stat().st_mtime_ns
    r = subprocess.run(
        granflow("simulate", scene, "-o", whole, "--resume", whole, *OVERRIDES),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == (
        f"{whole} is complete to t = {file_status(whole)[1]:.6g} (run.t_end): nothing to do, "
        "nothing written; raise run.t_end to continue it"
    )
    assert digest(whole) == before and whole.stat().st_mtime_ns == mtime


def test_the_resume_hint_repeats_the_overrides_and_the_engine(tmp_path):
    from granflow.commands.simulate import resume_hint

    hint = resume_hint(
        Path("my scene.toml"), Path("out.h5"), ("run.t_end=30", "engine.contact.mu=0.3"), "dem"
    )
    assert hint == (
        "granflow simulate 'my scene.toml' -o out.h5 --resume out.h5 --set run.t_end=30 "
        "--set engine.contact.mu=0.3 --engine dem"
    )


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
