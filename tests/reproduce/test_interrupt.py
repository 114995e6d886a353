"""Real signals to a real `granflow reproduce` (a tiny version of the quick preset): one line,
status 130 / 143, and the same command again continues, the simulation from its checkpoint
(bit for bit the run of the preset never stopped) and the other stages from the cache."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest

from granflow.reproduce.pipeline import preset_path

from ..core.real_signals import (
    Process,
    assert_same_run,
    file_status,
    granflow,
    wait_for_checkpoint_time,
)
from .test_pipeline import TINY  # the tiny preset of the pipeline's own tests

# published copies every 2 tau of simulated time show how far the simulation is. (Every 0.3 s
# of wall time, as before, made the Ctrl-C test a race: the driver sizes its chunks for 0.5 s
# of work, so the first copy came at the first profile sample, t = 20, ~0.3 s into a
# simulation of ~0.6 s, and with a faster step the signal once landed after the simulation
# had ended. At simulated times, a signal sent after the copy at t = 2 has 58 tau of the
# simulation left, ~0.5 s here.)
# (profile.contact_stress: as reproduce runs the preset with the built-in engine, so that the
# reference run by `granflow simulate` is the same run)
CHECKPOINT_EVERY = 2.0
OVERRIDES = (*TINY, f"run.checkpoint_interval={CHECKPOINT_EVERY}", "profile.contact_stress=true")
SETS = [word for override in OVERRIDES for word in ("--set", override)]
T_END = float(next(o for o in TINY if o.startswith("run.t_end=")).split("=")[1])


def reproduce(out: Path) -> list[str]:
    return granflow("reproduce", "--quick", "-o", out, *SETS)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The preset's simulation never stopped, run by `granflow simulate`."""
    out = tmp_path_factory.mktemp("reference") / "run.h5"
    subprocess.run(
        granflow("simulate", preset_path("quick"), "-o", out, *SETS),
        check=True,
        capture_output=True,
        timeout=600,
    )
    return out


def test_ctrl_c_in_the_simulation_and_the_same_command_continues_it(reference, tmp_path):
    out = tmp_path / "results"
    process = Process(reproduce(out))
    process.wait_for_handlers()
    assert wait_for_checkpoint_time(out / "run.h5", CHECKPOINT_EVERY, process) is not None
    process.send(signal.SIGINT)
    outcome = process.finish()
    assert outcome.returncode == 130, outcome.stderr
    assert "run the same command again to continue" in outcome.interrupt_line()
    status, t = file_status(out / "run.h5")
    assert status == "interrupted" and 0 < t < T_END
    assert not (out / "report.md").exists()

    again = subprocess.run(reproduce(out), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert_same_run(reference, out / "run.h5")  # continued, bit for bit
    assert (out / "report.md").is_file() and (out / "summary.json").is_file()


@pytest.mark.slow
@pytest.mark.parametrize(
    "signum, group, moment",
    [
        (signal.SIGTERM, False, "fitted.h5"),  # the compare stage's first output: fits running
        # Ctrl-C at a terminal: the whole process group, once the figure worker (in a group
        # of its own, granflow.background_figures) has written a figure
        (signal.SIGINT, True, "figures/spin.png"),
    ],
    ids=["SIGTERM during the fits", "SIGINT to the group while the figures are written"],
)
def test_a_signal_during_the_comparison_stops_before_the_next_stage(
    reference, tmp_path, signum, group, moment
):
    """A stage is never cut (the fits run numba kernels, a second process writes figures):
    the pipeline stops before the next one, and the same command reuses every finished
    stage."""
    out = tmp_path / "results"
    process = Process(reproduce(out))
    process.wait_for_handlers()
    while process.alive and not (out / moment).exists():
        time.sleep(0.01)
    process.send(signum, group=group)
    outcome = process.finish()
    assert outcome.returncode == 128 + signum, outcome.stderr
    name = signal.Signals(signum).name
    assert outcome.interrupt_line(after_work=True) == (  # (the finished stages' warnings)
        f"interrupted by {name} before the report stage (stages done: simulate, profiles, "
        "compare); run the same command again to continue"
    ), outcome.stderr
    assert "Traceback" not in outcome.stderr
    assert (out / "comparison.json").is_file() and not (out / "report.md").exists()
    figures = json.loads((out / "comparison.json").read_text())["figures"]
    assert figures and all((out / "figures" / figure).is_file() for figure in figures)
    again = subprocess.run(reproduce(out), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    for stage in ("simulate", "profiles", "compare"):
        assert f"stage {stage}: reused" in again.stderr
    assert_same_run(reference, out / "run.h5", resumes=0)
