"""Figures written by a second process (granflow.background_figures): the same files as in
place, errors raised here, nothing lost to a worker killed by a real signal, Ctrl-C ignored by
the worker, and a script without a ``__main__`` guard run once."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
import time
from signal import SIGCONT, SIGINT, SIGKILL, SIGSTOP

import numpy as np
import pytest

from granflow.background_figures import background_figures
from granflow.errors import OutputPathError
from granflow.figures import FORMATS, _figure, write_formats

TIMEOUT = 120.0


def figure(seed: int):
    """A figure like the comparison's: constrained layout, mathtext, a legend."""
    rng = np.random.default_rng(seed)
    fig = _figure()
    ax = fig.add_subplot()
    y = np.linspace(0.0, 10.0, 40)
    ax.errorbar(rng.normal(size=40), y, xerr=0.1, fmt="o", ms=3, label="layers")
    ax.plot(np.sin(y), y, label=r"$\omega(y)$")
    ax.set_xlabel(r"$\omega\,\sqrt{\sigma/g}$")
    ax.set_ylabel(r"$y/\sigma$")
    ax.legend()
    return fig


def wait_until(condition) -> None:
    deadline = time.monotonic() + TIMEOUT
    while not condition():
        assert time.monotonic() < deadline, "the worker never got there"
        time.sleep(0.01)


def names(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_a_figure_of_the_worker_is_the_same_png_as_one_written_in_place(tmp_path):
    (tmp_path / "here").mkdir()
    (tmp_path / "there").mkdir()
    with background_figures(False) as none:
        assert none is None
        write_formats(figure(1), tmp_path / "here" / "f")
        assert (tmp_path / "here" / "f.png").exists()  # in place: written at once
    with background_figures(True) as worker:
        paths = write_formats(figure(1), tmp_path / "there" / "f")
        assert paths == [tmp_path / "there" / f"f.{fmt}" for fmt in FORMATS]
        job = worker.jobs[0]
        wait_until(lambda: job.state == "done")  # by the worker, not here at the block's end
        assert job.error is None and worker.process.pid != os.getpid()
    assert (tmp_path / "here" / "f.png").read_bytes() == (tmp_path / "there" / "f.png").read_bytes()
    assert (tmp_path / "there" / "f.pdf").read_bytes().startswith(b"%PDF")
    assert names(tmp_path / "there") == ["f.pdf", "f.png"]  # no temporary file left
    assert worker.process.returncode == 0


def continue_once_none_waits(worker) -> None:
    """SIGCONT to a stopped worker once no figure waits for it (the block's end has taken the
    rest); sent in any case, so that a failure cannot leave the block waiting for it."""
    try:
        wait_until(lambda: not worker.waiting)
    finally:
        os.kill(worker.process.pid, SIGCONT)


def test_every_figure_is_in_place_when_the_block_ends_some_written_here(tmp_path):
    """The block's end writes here, newest first, the figures the worker has not taken, then
    waits for the one it has. The worker is held (a real SIGSTOP) once it has had the first,
    so that at least four of the six are left to this process whatever the machine's speed,
    and let go (SIGCONT) once the block's end has taken them."""
    with background_figures(True) as worker:
        write_formats(figure(0), tmp_path / "f0")
        wait_until(lambda: worker.jobs[0].state != "waiting")
        os.kill(worker.process.pid, SIGSTOP)
        release = threading.Thread(target=continue_once_none_waits, args=(worker,))
        try:
            for k in range(1, 6):
                write_formats(figure(k), tmp_path / f"f{k}")
        finally:
            release.start()
    release.join()
    assert names(tmp_path) == sorted(f"f{k}.{fmt}" for k in range(6) for fmt in FORMATS)
    states = [job.state for job in worker.jobs]
    # the worker's are the oldest: the first, and the second if it had finished the first
    # before it was stopped; the rest were written here
    by_worker = states.count("done")
    assert 1 <= by_worker <= 2 and states == ["done"] * by_worker + ["here"] * (6 - by_worker)
    assert worker.process.returncode == 0


def test_an_error_of_the_worker_is_raised_here_after_the_other_figures(tmp_path):
    (tmp_path / "a_file").write_text("not a folder")
    with pytest.raises(OutputPathError, match="a_file/f.png: cannot be written") as raised:
        with background_figures(True) as worker:
            write_formats(figure(0), tmp_path / "a_file" / "f")
            job = worker.jobs[0]
            wait_until(lambda: job.state == "done")
            assert isinstance(job.error, OutputPathError)  # the worker's, come back whole
            write_formats(figure(1), tmp_path / "g")
    assert raised.value.exit_code == OutputPathError.exit_code
    assert names(tmp_path) == ["a_file", "g.pdf", "g.png"]


def half_written(folder) -> bool:
    """Whether an atomic write's temporary file (granflow.atomic) is in ``folder``: looked
    for without a pause, as a figure's file is open for tens of milliseconds."""
    deadline = time.monotonic() + TIMEOUT
    while not any(name.endswith(".tmp") for name in os.listdir(folder)):
        assert time.monotonic() < deadline, "the worker never wrote a file"
    return True


@pytest.mark.parametrize(
    "when", ["before the figures", "while writing one", "while a file is half written"]
)
def test_a_worker_killed_by_sigkill_loses_no_figure(tmp_path, when):
    """Every figure is in place, and nothing else: a file the worker had half written when
    it was killed (its temporary file) is removed, and the figure written here."""
    with background_figures(True) as worker:
        if when == "before the figures":
            os.kill(worker.process.pid, SIGKILL)
        for k in range(3):
            write_formats(figure(k), tmp_path / f"f{k}")
        if when != "before the figures":
            wait_until(lambda: worker.jobs[0].state == "taken")
            if when == "while a file is half written":
                assert half_written(tmp_path)
            os.kill(worker.process.pid, SIGKILL)
            wait_until(lambda: any(job.state == "lost" for job in worker.jobs))
    assert names(tmp_path) == sorted(f"f{k}.{fmt}" for k in range(3) for fmt in FORMATS)
    assert worker.process.returncode == -SIGKILL
    reference = tmp_path / "reference"
    reference.mkdir()
    write_formats(figure(0), reference / "f0")
    assert (reference / "f0.png").read_bytes() == (tmp_path / "f0.png").read_bytes()


def test_the_worker_is_in_a_group_of_its_own_and_ignores_sigint(tmp_path):
    with background_figures(True) as worker:
        assert os.getpgid(worker.process.pid) == worker.process.pid != os.getpgid(0)
        write_formats(figure(0), tmp_path / "f")
        wait_until(lambda: worker.jobs[0].state == "done")  # past its start
        os.kill(worker.process.pid, SIGINT)
        write_formats(figure(1), tmp_path / "g")
        wait_until(lambda: worker.jobs[1].state in ("done", "lost"))
        assert worker.jobs[1].state == "done"  # it went on to the next one
        assert [job.error for job in worker.jobs] == [None, None]
    assert names(tmp_path) == ["f.pdf", "f.png", "g.pdf", "g.png"]
    assert worker.process.returncode == 0


def test_an_error_in_the_block_is_raised_and_the_worker_stopped(tmp_path):
    with pytest.raises(RuntimeError, match="a fit failed"):
        with background_figures(True) as worker:
            raise RuntimeError("a fit failed")
    assert worker.process.returncode == 0


def test_a_script_without_a_main_guard_runs_once(tmp_path):
    """A worker started by ``multiprocessing`` (spawn) would run the script again."""
    script = tmp_path / "script.py"
    script.write_text(
        textwrap.dedent(
            f"""
            from pathlib import Path
            from granflow.background_figures import background_figures
            from granflow.figures import write_formats
            from tests.reproduce.test_background_figures import figure

            with open({str(tmp_path / "ran")!r}, "a") as log:
                log.write("ran\\n")
            with background_figures(True):
                write_formats(figure(0), Path({str(tmp_path / "f")!r}))
            """
        )
    )
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    done = subprocess.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        env={**os.environ, "PYTHONPATH": root},
    )
    assert done.returncode == 0 and done.stderr == "", done.stderr
    assert (tmp_path / "ran").read_text() == "ran\n"
    assert (tmp_path / "f.png").is_file() and (tmp_path / "f.pdf").is_file()
