"""Fixtures of the core tests: a small profile set, and installing wheels into scratch
directories (test_install.py, test_ballistic_example.py)."""

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from granflow.data import Field, FitResult, ProfileSet, SceneMeta

ROOT = Path(__file__).resolve().parents[2]


def _pip_install(target: Path, source: Path, tmp: Path) -> None:
    """Build a wheel of ``source`` and install it (no dependencies) into ``target``."""
    wheels = tmp / f"wheels-{source.name}"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(wheels), str(source)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    (wheel,) = wheels.glob("*.whl")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
         str(wheel)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip


def _isolated_env(target: Path) -> dict[str, str]:
    """The environment of an interpreter started with ``-S`` that sees ``target`` and the
    dependencies only: no site-packages processing, so the editable install's path hooks and
    the source tree are invisible; the dependencies come from a plain path entry (whose .pth
    files are not processed either)."""
    deps = sysconfig.get_paths()["purelib"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), deps])}
    env.pop("PYTHONHOME", None)
    return env


def _run_isolated(target: Path, *args: str, cwd: Path, timeout: float = 300):
    """Run ``python -S -m granflow ARGS`` seeing ``target`` and the dependencies only."""
    return subprocess.run(
        [sys.executable, "-S", "-m", "granflow", *args],
        cwd=cwd, env=_isolated_env(target), capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


@pytest.fixture(scope="session")
def pip_install():
    return _pip_install


@pytest.fixture(scope="session")
def run_isolated():
    return _run_isolated


@pytest.fixture(scope="session")
def isolated_env():
    return _isolated_env


@pytest.fixture(scope="session")
def installed(tmp_path_factory):
    """(scratch folder, target): granflow's wheel installed into target."""
    tmp = tmp_path_factory.mktemp("wheel")
    target = tmp / "site"
    _pip_install(target, ROOT, tmp)
    return tmp, target


@pytest.fixture
def profile_set():
    """A small profile set with every CSV field, one empty layer and one fit."""
    rng = np.random.default_rng(1)
    y = np.arange(12) + 0.5
    fields = {}
    for name in ("n", "u", "omega", "T", "T_xx"):
        mean = rng.normal(size=y.size)
        stderr = rng.uniform(0.01, 0.1, size=y.size)
        count = rng.uniform(5, 50, size=y.size)
        mean[-1] = stderr[-1] = np.nan  # the top layer is empty
        count[-1] = 0
        fields[name] = Field.known(name, mean, stderr, count)
    ps = ProfileSet(
        y=y,
        fields=fields,
        scene=SceneMeta(sin_theta=0.45, g=1.0, diameter=1.0, mass=1.0),
        layer_width=1.0,
        t_start=1000.0,
        t_end=1500.0,
        n_frames=500,
        source={"kind": "engine", "name": "dem", "inputs": ["run.h5"]},
        provenance={"granflow_version": "0.1.0", "seed_entropy": 42, "command_line": "granflow x"},
        attrs={"steady": True, "drift_u_sigma": 0.3},
    )
    ps.fits["density"] = FitResult(
        model="density",
        parameters={"h": (2.24, 0.02), "T": (2.0, 0.018)},
        covariance=np.array([[4e-4]]),
        free=("h",),
        chi2=9.5,
        dof=9,
        curves={"n": np.exp(-y / 2.24)},
        warnings=["example warning"],
        info={"solver": "least_squares"},
    )
    return ps
