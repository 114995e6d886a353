"""Another git revision's DEM engine beside the working tree's, in one process.

``engine_at(rev)`` extracts ``plugins/granflow_dem`` as it is at ``rev`` (``git archive``)
into a folder of its own, renames the package (every ``granflow_dem`` of its sources becomes
``granflow_dem_<commit>``) and imports it: its config, ``Simulation`` and kernels are that
revision's, everything it imports from the core (``granflow``) is the working tree's. Its
specialised kernels go to the same kernel cache under names of their own (their sources
differ), so both versions can be stepped side by side (benchmarks/dem_ab.py) or compiled
from an empty cache (benchmarks/dem_scaling.py --compile --rev).

Every version here runs its JIT kernels (``GRANFLOW_AOT=0`` unless set): a revision's copy
has no kernels built ahead of time (granflow_dem.ahead), so the working tree's must not use
its own either, or an A/B would compare the two builds as well as the two versions.
"""

from __future__ import annotations

import importlib
import io
import os
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from types import ModuleType

os.environ.setdefault("GRANFLOW_AOT", "0")
ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "plugins/granflow_dem"
_NAME = re.compile(r"\bgranflow_dem\b")


def _git(*args: str) -> bytes:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, check=True, capture_output=True).stdout
    except subprocess.CalledProcessError as err:
        raise SystemExit(f"git {' '.join(args)}: {err.stderr.decode().strip()}") from None


def engine_at(rev: str) -> ModuleType:
    """The ``granflow_dem`` package of git revision ``rev``, under a name of its own."""
    commit = _git("rev-parse", "--verify", f"{rev}^{{commit}}").decode().strip()
    name = f"granflow_dem_{commit[:10]}"
    if name in sys.modules:
        return sys.modules[name]
    folder = Path(tempfile.gettempdir()) / "granflow-revisions" / commit[:10]
    target = folder / name
    if not target.is_dir():
        archive = tarfile.open(fileobj=io.BytesIO(_git("archive", commit, PACKAGE)))
        staging = Path(tempfile.mkdtemp(dir=folder.parent if folder.parent.exists() else None))
        archive.extractall(staging, filter="data")
        for path in (staging / PACKAGE).rglob("*.py"):
            path.write_text(_NAME.sub(name, path.read_text()))
        folder.mkdir(parents=True, exist_ok=True)
        try:
            (staging / PACKAGE).rename(target)
        except OSError:  # another process was quicker: its copy is the same
            pass
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    module = importlib.import_module(name)
    for sub in ("config", "simulation"):
        importlib.import_module(f"{name}.{sub}")
    return module


def simulation_class(rev: str | None):
    """``(Simulation, SceneConfig)`` of revision ``rev``; None: the working tree's."""
    if rev is None:
        from granflow_dem.config import SceneConfig
        from granflow_dem.simulation import Simulation

        return Simulation, SceneConfig
    module = engine_at(rev)
    return module.simulation.Simulation, module.config.SceneConfig
