"""Figures written by a second process (granflow.background_figures): the same files as in
place, errors raised here, nothing lost to a worker killed by a real signal, Ctrl-C ignored by
the worker."""

from __future__ import annotations

import os
import time
from signal import SIGINT, SIGKILL

import numpy as np
import pytest

from granflow.background_figures import background_figures
from granflow.errors import OutputPathError
from granflow.figures import FORMATS, _figure, write_formats

TIMEOUT = 120.0


def figure(seed: int):
    """A laid-out figure like the comparison's: constrained layout, mathtext, a legend."""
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
        assert time.monotonic() < deadline, "the worker never finished"
        time.sleep(0.02)


def worker_pid(worker) -> int:
    return worker.pool.submit(os.getpid).result(timeout=TIMEOUT)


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
        job = worker.pending[0].future
        wait_until(job.done)  # by the worker, not by this process at the block's end
        assert not job.cancelled() and job.exception() is None
        assert worker_pid(worker) != os.getpid()
    assert (tmp_path / "here" / "f.png").read_bytes() == (tmp_path / "there" / "f.png").read_bytes()
    assert (tmp_path / "there" / "f.pdf").read_bytes().startswith(b"%PDF")
    assert sorted(p.name for p in tmp_path.rglob("*")) == sorted(
        ["here", "there", "f.png", "f.pdf", "f.png", "f.pdf"]
    )  # no temporary file left


def test_every_figure_is_in_place_when_the_block_ends(tmp_path):
    with background_figures(True):
        for k in range(6):
            write_formats(figure(k), tmp_path / f"f{k}")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"f{k}.{fmt}" for k in range(6) for fmt in FORMATS
    )


def test_an_error_of_the_worker_is_raised_here_after_the_other_figures(tmp_path):
    (tmp_path / "a_file").write_text("not a folder")
    with pytest.raises(OutputPathError, match="a_file/f.png: cannot be written") as raised:
        with background_figures(True) as worker:
            write_formats(figure(0), tmp_path / "a_file" / "f")
            job = worker.pending[0].future
            wait_until(job.done)
            assert isinstance(job.exception(), OutputPathError)  # the worker's, come back whole
            write_formats(figure(1), tmp_path / "g")
    assert raised.value.exit_code == OutputPathError.exit_code
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "g.pdf", "g.png"]


@pytest.mark.parametrize("when", ["before the figures", "while writing them"])
def test_a_worker_killed_by_sigkill_loses_no_figure(tmp_path, when):
    with background_figures(True) as worker:
        pid = worker_pid(worker)
        if when == "before the figures":
            os.kill(pid, SIGKILL)
        for k in range(3):
            write_formats(figure(k), tmp_path / f"f{k}")
        if when == "while writing them":
            wait_until(worker.pending[0].future.running)
            os.kill(pid, SIGKILL)
            wait_until(worker.pending[0].future.done)
            assert not worker.pending[0].future.cancelled()  # failed: the pool is broken
    assert len(list(tmp_path.iterdir())) == 3 * len(FORMATS)
    reference = tmp_path / "reference"
    reference.mkdir()
    write_formats(figure(2), reference / "f2")
    assert (reference / "f2.png").read_bytes() == (tmp_path / "f2.png").read_bytes()


def test_the_worker_ignores_sigint(tmp_path):
    with background_figures(True) as worker:
        os.kill(worker_pid(worker), SIGINT)
        write_formats(figure(0), tmp_path / "f")
        job = worker.pending[0].future
        wait_until(job.done)
        assert not job.cancelled() and job.exception() is None  # still the worker's
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.pdf", "f.png"]


def test_an_error_in_the_block_is_raised_and_the_worker_stopped(tmp_path):
    with pytest.raises(RuntimeError, match="a fit failed"):
        with background_figures(True) as worker:
            pid = worker_pid(worker)
            raise RuntimeError("a fit failed")
    wait_until(lambda: not _alive(pid))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _in_a_daemon(folder: str) -> None:
    from pathlib import Path

    with background_figures() as worker:
        assert worker is None
        write_formats(figure(0), Path(folder) / "f")
        assert (Path(folder) / "f.png").exists()  # written in place, at once


def test_a_daemonic_process_writes_in_place(tmp_path):
    """A pool's worker (a daemonic process) may not start processes of its own."""
    import multiprocessing

    process = multiprocessing.get_context("spawn").Process(
        target=_in_a_daemon, args=(str(tmp_path),), daemon=True
    )
    process.start()
    process.join(TIMEOUT)
    assert process.exitcode == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.pdf", "f.png"]
