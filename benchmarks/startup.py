"""Start-up of the ``granflow`` command: whole-process wall times, a git revision beside the
working tree, runs interleaved (docs/performance.md, "Start-up").

    .venv/bin/python benchmarks/startup.py                     # the working tree, 9 runs each
    .venv/bin/python benchmarks/startup.py --rev main          # ... and main's sources beside it
    .venv/bin/python benchmarks/startup.py --rev main --only plugins --runs 15

Commands timed (kernels must be in the cache: ``granflow compile examples/mn01.toml``):

- ``help``: ``granflow --help``;
- ``plugins``: ``granflow plugins``;
- ``dry-run``: ``granflow simulate examples/mn01.toml -o X --dry-run``;
- ``simulate``: ``granflow -q simulate`` of MN01 without its ``[profile]`` to t = 0.01 (101
  steps), and, from the same runs, the moment its stepper's first ``advance`` is called (every
  kernel but the time loop's loaded, the scene built) and returns (the time loop's kernel
  loaded and 101 steps taken), and the command returns, all from the moment the process was
  started; ``exit``: from the command's return to the process's end;
- the floors (:data:`FLOORS`, the working tree's interpreter only): the libraries alone, and
  numba with one cached function called, as numba loads it and as granflow does.

A revision's ``granflow`` and ``plugins/*`` sources are extracted by ``git archive`` into a
folder of their own and put first on ``PYTHONPATH``, so that version's modules are imported
instead of the working tree's; the entry points (which plugin class a name loads) are the
installed ones. The versions and commands take turns within each round, so a machine that
slows down slows them alike; the table has the median (and the range) over the rounds, and
the load average before and after. Python's bytecode cache is used (``PYTHONDONTWRITEBYTECODE``
is removed from the children's environment, and one run of each command comes first and is
not counted): an installed granflow has its ``.pyc`` files, and compiling the sources again in
every run would measure the compiler.

A timing measures the machine as much as the code: the modules a command imports (checked,
exactly, by tests/core/test_startup.py) are the cause of the time, and these numbers its size.
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: what the ``granflow`` console script runs
CONSOLE_SCRIPT = "import sys; from granflow.entry import main; sys.argv[0] = 'granflow'; main()"

#: the console script with the first advance of any stepper timed (wall clock, so the parent
#: can subtract its own start time); for ``simulate`` only, as it imports granflow.plugin first
TIMED_SCRIPT = """
import sys, time
from granflow import plugin

def timed(cls):
    advance = cls.__dict__.get("advance")
    if advance is None:
        return
    def first_advance(self, n_steps, _advance=advance):
        sys.stderr.write(f"startup-advance-called {time.time()!r}\\n")
        try:
            return _advance(self, n_steps)
        finally:
            sys.stderr.write(f"startup-advance-returned {time.time()!r}\\n")
            cls.advance = _advance
    cls.advance = first_advance

plugin.Stepper.__init_subclass__ = classmethod(lambda cls, **kw: timed(cls))
from granflow.entry import main
sys.argv[0] = "granflow"
try:
    main()
finally:
    sys.stderr.write(f"startup-command-returned {time.time()!r}\\n")
"""


def short_scene(folder: Path) -> Path:
    """MN01 (examples/mn01.toml) without its profile window, to t = 0.01 (101 steps)."""
    text = (ROOT / "examples" / "mn01.toml").read_text()
    text = text.split("\n[profile]")[0].replace("t_end = 1500.0", "t_end = 0.01")
    path = folder / "mn01_short.toml"
    path.write_text(text)
    return path


#: floors, run as ``python -c`` in the run folder (the same rounds, the tree's version only):
#: the libraries a CLI command with a config and a table imports, those ``plugins`` needs (click,
#: the entry points, rich's table), those a run imports (numba and h5py besides the config's),
#: the same without numba (what an engine compiled ahead of time would import), and a process
#: that only imports numba and calls one cached ``@njit`` function (numba's own cache load, and
#: granflow's without the registry refresh, granflow.numba_loading)
FLOORS = {
    "floor: libraries": "import click, pydantic, numpy, importlib.metadata, rich.table",
    "floor: plugins' libraries": "import click, importlib.metadata, rich.table",
    "floor: a run's libraries": "import click, pydantic, numpy, numba, h5py, importlib.metadata",
    "floor: a run's libraries but numba": "import click, pydantic, numpy, h5py, importlib.metadata",
    "floor: numba cached call": "import numpy, numba, cached_one; cached_one.add_one(1.0)",
    "floor: numba cached call, granflow's load": (
        "import numpy, numba, granflow_cached_one as one; from granflow import numba_loading; "
        "numba_loading.install(); one.add_one(1.0)"
    ),
}
CACHED_ONE = "from numba import njit\n\n\n@njit(cache=True)\ndef add_one(x):\n    return x + 1.0\n"


def commands(folder: Path) -> dict[str, list[str]]:
    out = str(folder / "run.h5")
    (folder / "cached_one.py").write_text(CACHED_ONE)
    (folder / "granflow_cached_one.py").write_text(CACHED_ONE)  # granflow_*: the shortcut's
    return {
        "help": ["--help"],
        "plugins": ["plugins"],
        "dry-run": ["simulate", str(ROOT / "examples" / "mn01.toml"), "-o", out, "--dry-run"],
        "simulate": ["-q", "simulate", str(short_scene(folder)), "-o", out],
        **{name: [FLOOR, code] for name, code in FLOORS.items()},
    }


FLOOR = "--floor"


def revision_sources(rev: str) -> Path:
    """``granflow`` and ``plugins`` of ``rev``, extracted once into a folder of their own."""
    commit = subprocess.run(
        ["git", "rev-parse", "--verify", f"{rev}^{{commit}}"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    folder = Path(tempfile.gettempdir()) / "granflow-revisions" / f"startup-{commit[:10]}"
    if not (folder / "granflow").is_dir():
        data = subprocess.run(
            ["git", "archive", commit, "granflow", "plugins"],
            cwd=ROOT,
            check=True,
            capture_output=True,
        ).stdout
        folder.mkdir(parents=True, exist_ok=True)
        tarfile.open(fileobj=io.BytesIO(data)).extractall(folder, filter="data")
    return folder


def environment(sources: Path | None) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    if sources is not None:
        paths = [str(sources), str(sources / "plugins"), env.get("PYTHONPATH", "")]
        env["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
    return env


def run_once(args: list[str], env: dict[str, str], folder: Path) -> dict[str, float]:
    """Wall seconds of one process, and of its first advance where it had one."""
    (folder / "run.h5").unlink(missing_ok=True)
    if args[0] == FLOOR:
        argv = [sys.executable, "-c", args[1]]
    elif "simulate" in args and "--dry-run" not in args:
        argv = [sys.executable, "-c", TIMED_SCRIPT, *args]
    else:
        argv = [sys.executable, "-c", CONSOLE_SCRIPT, *args]
    start = time.time()
    t0 = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True, cwd=folder)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"granflow {' '.join(args)} failed:\n{done.stderr}")
    times = {"wall": wall}
    for line in done.stderr.splitlines():
        word, _, value = line.partition(" ")
        if word.startswith("startup-"):
            times[word.removeprefix("startup-")] = float(value) - start
    if "command-returned" in times:  # from the command's end to the process's
        times["exit"] = wall - times["command-returned"]
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rev", action="append", default=[], help="git revision (repeatable)")
    parser.add_argument("--runs", type=int, default=9, help="rounds (default 9)")
    parser.add_argument("--only", action="append", default=[], help="only this command")
    args = parser.parse_args(argv)

    folder = Path(tempfile.mkdtemp(prefix="granflow-startup-"))
    cmds = commands(folder)
    unknown = sorted(set(args.only) - set(cmds))
    if unknown:
        shutil.rmtree(folder)
        parser.error(
            f"--only {', '.join(unknown)}: not a command timed here; one of {', '.join(cmds)}"
        )
    names = args.only or list(cmds)
    versions = {"tree": environment(None)}
    versions.update({rev: environment(revision_sources(rev)) for rev in args.rev})
    load_before = os.getloadavg()

    def runs(name: str) -> dict[str, dict[str, str]]:
        return {"tree": versions["tree"]} if name in FLOORS else versions

    for name in names:  # warm-up: the bytecode caches written, the files in the page cache
        for env in runs(name).values():
            run_once(cmds[name], env, folder)
    samples: dict[tuple[str, str, str], list[float]] = {}
    for _ in range(args.runs):
        for name in names:
            for version, env in runs(name).items():
                for what, value in run_once(cmds[name], env, folder).items():
                    samples.setdefault((name, version, what), []).append(value)
    load_after = os.getloadavg()

    print(
        f"{args.runs} rounds; load average (1 min) {load_before[0]:.2f} before, "
        f"{load_after[0]:.2f} after; median [min, max] wall seconds from the process start"
    )
    for (name, version, what), values in samples.items():
        label = name if what == "wall" else f"{name}: {what.replace('-', ' ')}"
        print(
            f"  {label:32s} {version:10s} {statistics.median(values):6.3f} "
            f"[{min(values):.3f}, {max(values):.3f}]"
        )
    shutil.rmtree(folder)
    return 0


if __name__ == "__main__":
    sys.exit(main())
