"""``granflow`` commands in a fresh interpreter, for the tests of what a command imports and
how the kernels load (test_startup.py, test_numba_loading.py, test_ahead.py): which modules
it imported, and short MN01 runs. MN01's kernels are compiled (and built ahead of time) at
install, so these runs only load them.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "mn01.toml"

RUN = """
import json, sys
from granflow.cli import main
names = json.loads(sys.argv[1])
try:
    main(sys.argv[2:])
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
print(json.dumps([name for name in names if name in sys.modules]), file=sys.stderr)
"""


def imported_after(*args: str, names: tuple[str, ...], env: dict[str, str] | None = None):
    """The modules of ``names`` a fresh interpreter holds after ``granflow ARGS`` (under
    ``env``, else this process's environment)."""
    done = subprocess.run(
        [sys.executable, "-c", RUN, json.dumps(list(names)), *args],
        env=env,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    return set(json.loads(done.stderr.strip().splitlines()[-1]))


def short_scene(folder: Path, t_end: float, frame_interval: float | None = None) -> Path:
    """examples/mn01.toml without its profile window, to ``t_end``, with frames every
    ``frame_interval`` tau (None: none, as the example)."""
    text = EXAMPLE.read_text().split("\n[profile]")[0].replace("t_end = 1500.0", f"t_end = {t_end}")
    if frame_interval is not None:
        text = text.replace("frame_interval = 0.0", f"frame_interval = {frame_interval}")
    path = folder / "short.toml"
    path.write_text(text)
    return path


def simulate(scene: Path, out: Path, env: dict[str, str], modules: tuple[str, ...]) -> set[str]:
    """``granflow -q simulate SCENE -o OUT`` under ``env``; which of ``modules`` it imported."""
    return imported_after("-q", "simulate", str(scene), "-o", str(out), names=modules, env=env)


def datasets(path: Path) -> dict[str, np.ndarray]:
    """Every numeric dataset of a run file, by its path."""
    found: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        f.visititems(
            lambda name, obj: (
                found.__setitem__(name, obj[()])
                if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "fiu"
                else None
            )
        )
    return found
