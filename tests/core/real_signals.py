"""Real signals to real granflow processes, at chosen moments (shared by the signal tests).

A moment is named by what the process is doing, observed from outside, never by a hook in
granflow: that it has taken the signals (its caught-signal mask in /proc shows SIGTERM, which
Python alone never catches), a periodic checkpoint at some simulated time published at the
output path (a new file there), the copy of one being written (its ``.NAME.checkpoint.tmp``
beside the output), or the finished file in place. Random moments come from a seeded
generator, so a failing case is found again by its index.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

TIMEOUT = 600.0


def small_scene(run: str) -> str:
    """80 disks of the dem engine on a slope 40 long, soft springs (k_n = 2e4): a run of a few
    seconds; ``run``: the body of its [run] section (and any tables after it)."""
    return (
        '[engine]\nkind = "dem"\n[engine.domain]\nlength = 40.0\n[engine.particles]\n'
        f"count = 80\n[engine.contact]\nk_n = 2e4\n[run]\n{run}"
    )


def granflow(*args: str) -> list[str]:
    return [sys.executable, "-m", "granflow", "-q", *map(str, args)]


def caught_signals(pid: int) -> int:
    """The mask of signals the process catches (Linux: SigCgt in /proc/PID/status)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return int(line.split()[1], 16)
    except (FileNotFoundError, ProcessLookupError):
        pass
    return 0


@dataclass
class Outcome:
    returncode: int
    stderr: str
    signals_sent: int

    @property
    def lines(self) -> list[str]:
        return [line for line in self.stderr.splitlines() if line.strip()]

    def interrupt_line(self, *, after_work: bool = False) -> str:
        """The one line an interrupt prints. ``after_work``: the signal came once a piece of
        work had finished (the run reached t_end, a stage ended), whose usual lines (its
        warnings, 'wrote ...') may come before; nothing else may."""
        lines = self.lines
        if after_work:
            usual = ("warning: ", "wrote ")
            lines = [line for line in lines[:-1] if not line.startswith(usual)] + lines[-1:]
        assert len(lines) == 1, self.stderr  # one line: no traceback, no warnings
        return lines[0]


class Process:
    """A granflow command line in a new session (so a signal to its group reaches only it,
    and its workers, as a terminal's Ctrl-C would)."""

    def __init__(
        self, argv: list[str], cwd: Path | None = None, umask: int | None = None, nice: int = 0
    ):
        """``nice``: run the command that much below this process's priority, so that a
        busy-waiting observer still gets the CPU on a loaded machine (a checkpoint's copy in
        flight lasts milliseconds, and a poller that is not scheduled misses it)."""

        def before_exec() -> None:
            if umask is not None:
                os.umask(umask)
            if nice:
                os.nice(nice)

        self.proc = subprocess.Popen(
            argv,
            cwd=cwd,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=before_exec if umask is not None or nice else None,
        )
        self.sent = 0

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_for_handlers(self, timeout: float = TIMEOUT) -> None:
        """Until granflow has taken SIGINT and SIGTERM as a flag (granflow.entry)."""
        term = 1 << (signal.SIGTERM - 1)
        deadline = time.monotonic() + timeout
        while self.alive and not caught_signals(self.proc.pid) & term:
            if time.monotonic() > deadline:
                raise TimeoutError("granflow never took SIGTERM")
            time.sleep(0.001)

    def send(self, signum: int, *, group: bool = False) -> bool:
        """Send ``signum`` (to the whole process group with ``group``); False when the
        process had already ended."""
        if not self.alive:
            return False
        try:
            if group:
                os.killpg(self.proc.pid, signum)
            else:
                self.proc.send_signal(signum)
        except ProcessLookupError:
            return False
        self.sent += 1
        return True

    def send_repeatedly(self, signum: int, every: float = 0.002, *, group: bool = False) -> None:
        """A first signal, then more every ``every`` seconds until the process ends (Ctrl-C
        pressed again and again while the interrupted file is written)."""
        while self.send(signum, group=group):
            time.sleep(every)

    def finish(self, timeout: float = TIMEOUT) -> Outcome:
        _, err = self.proc.communicate(timeout=timeout)
        return Outcome(self.proc.returncode, err, self.sent)


def wait_for_checkpoint_time(
    path: Path, t: float, process: Process, timeout: float = TIMEOUT
) -> float | None:
    """Until ``path`` holds a published checkpoint at simulated time >= ``t``; returns its
    time (None when the process ended first)."""
    seen = None
    deadline = time.monotonic() + timeout
    while process.alive and time.monotonic() < deadline:
        try:
            inode = os.stat(path).st_ino
        except FileNotFoundError:
            inode = None
        if inode is not None and inode != seen:
            seen = inode
            try:
                with h5py.File(path, "r") as f:
                    now = float(f["checkpoint"].attrs["time"])
            except (OSError, KeyError):
                continue
            if now >= t:
                return now
        time.sleep(0.002)
    return None


def wait_for_path(path: Path, process: Process, timeout: float = TIMEOUT) -> bool:
    """Busy-wait (the copy being caught lasts milliseconds) until ``path`` exists."""
    deadline = time.monotonic() + timeout
    while process.alive and time.monotonic() < deadline:
        if os.path.exists(path):
            return True
    return False


def wait_for_status(path: Path, status: str, process: Process, timeout: float = TIMEOUT):
    deadline = time.monotonic() + timeout
    while process.alive and time.monotonic() < deadline:
        try:
            with h5py.File(path, "r") as f:
                if f.attrs.get("status") == status:
                    return True
        except (OSError, KeyError):
            pass
        time.sleep(0.001)
    return False


def file_status(path: Path) -> tuple[str, float | None]:
    with h5py.File(path, "r") as f:
        t = float(f["checkpoint"].attrs["time"]) if "checkpoint" in f else None
        return str(f.attrs["status"]), t


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def hint_command(line: str) -> list[str]:
    """The command an interrupt line prints after 'continue with: ', as argv to run."""
    words = shlex.split(line.split("continue with: ", 1)[1])
    assert words[0] == "granflow", words
    return [sys.executable, "-m", "granflow", "-q", *words[1:]]


def datasets(group, prefix: str = "") -> dict[str, np.ndarray]:
    out = {}
    for name, item in group.items():
        if isinstance(item, h5py.Dataset):
            out[prefix + name] = item[()]
        else:
            out.update(datasets(item, f"{prefix}{name}/"))
    return out


def assert_same_run(whole: Path, resumed: Path, *, resumes: int = 1) -> list[str]:
    """Every dataset of the two run files equal, bit for bit (frames, observables, profiles,
    the checkpoint's state and accumulator), the provenance records aside; returns the
    datasets compared."""
    with h5py.File(whole, "r") as a, h5py.File(resumed, "r") as b:
        assert a.attrs["status"] == b.attrs["status"] == "complete"
        assert a["checkpoint"].attrs["step"] == b["checkpoint"].attrs["step"]
        assert sum(name.startswith("resume_") for name in b["provenance"]) == resumes
        da = {k: v for k, v in datasets(a).items() if not k.startswith("provenance")}
        db = {k: v for k, v in datasets(b).items() if not k.startswith("provenance")}
    assert sorted(da) == sorted(db)
    for key, value in da.items():
        np.testing.assert_array_equal(value, db[key], err_msg=key)
    for needed in ("observables/", "profiles/", "checkpoint/state/"):  # (frames: if any)
        assert any(k.startswith(needed) for k in da), needed
    return sorted(da)
