"""Start-up stays cheap: what a command imports before it does its work (docs/performance.md,
"Start-up"). Timing a process would test the machine's load; the modules a fresh interpreter
has imported after the command are the cause of the time, and they are exact."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

#: large libraries, each a tenth of a second or more of start-up
HEAVY = ("numpy", "rich", "pydantic", "numba", "h5py", "scipy", "matplotlib", "dask", "lammps")


def imported_after(*args: str) -> set[str]:
    """The HEAVY modules (and importlib.metadata) a fresh interpreter holds after
    ``granflow ARGS``."""
    code = (
        "import json, sys\n"
        "from granflow.cli import main\n"
        "try:\n"
        f"    main({list(args)!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        f"names = {[*HEAVY, 'importlib.metadata']!r}\n"
        "print(json.dumps([m for m in names if m in sys.modules]), file=sys.stderr)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return set(json.loads(done.stderr.strip().splitlines()[-1]))


@pytest.mark.parametrize("args", [["--help"], ["simulate", "--help"], ["--version"]])
def test_help_imports_no_heavy_library(args):
    # --version reads the package metadata, nothing else
    allowed = {"importlib.metadata"} if args == ["--version"] else set()
    assert imported_after(*args) <= allowed


def test_plugins_loads_plugin_classes_but_no_engine_kernels_or_file_libraries():
    # the plugin classes' configs are pydantic models and the table is rich's; numba, h5py and
    # scipy come only when a kernel runs or a file is read
    assert imported_after("plugins").isdisjoint({"numba", "h5py", "scipy", "matplotlib", "dask"})
