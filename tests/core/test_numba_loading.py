"""Cached kernels loaded without numba's registry refresh (granflow.numba_loading): the same
machine code, so the same numbers to the last bit, and numba's own load whenever its
internals are not the ones the shortcut was written against."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from granflow import numba_loading

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "mn01.toml"

RUN = """
import json, sys
from granflow.cli import main
try:
    main(sys.argv[1:])
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
print(json.dumps("numba.np.arraymath" in sys.modules), file=sys.stderr)
"""


def run(tmp_path: Path, name: str, refresh: bool) -> tuple[Path, bool]:
    """MN01 for 101 steps with frames (its kernels are compiled at install); whether numba's
    lowering registry (the refresh's imports) was loaded."""
    text = EXAMPLE.read_text().split("\n[profile]")[0].replace("t_end = 1500.0", "t_end = 0.01")
    text = text.replace("frame_interval = 0.0", "frame_interval = 0.005")
    scene = tmp_path / "short.toml"
    scene.write_text(text)
    out = tmp_path / f"{name}.h5"
    env = dict(os.environ)
    env.pop("GRANFLOW_NUMBA_REFRESH", None)
    if refresh:
        env["GRANFLOW_NUMBA_REFRESH"] = "1"
    args = ["-q", "simulate", str(scene), "-o", str(out)]
    done = subprocess.run(
        [sys.executable, "-c", RUN, *args], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return out, json.loads(done.stderr.strip().splitlines()[-1])


def datasets(path: Path) -> dict[str, np.ndarray]:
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


def test_cached_kernels_load_without_the_refresh_and_give_the_same_run(tmp_path):
    # numba's own load first: it compiles the kernels if an edit made them new
    numba_own, registry_loaded = run(tmp_path, "numba", refresh=True)
    assert registry_loaded
    shortcut, registry_loaded = run(tmp_path, "shortcut", refresh=False)
    assert not registry_loaded
    a, b = datasets(shortcut), datasets(numba_own)
    assert a.keys() == b.keys() and any("position" in k for k in a)
    for name in a:
        assert np.array_equal(a[name], b[name], equal_nan=True), name


def test_nothing_is_installed_over_a_numba_whose_load_is_not_the_known_one(monkeypatch):
    from numba.core.caching import Cache

    def other_load(self, sig, target_context):  # a numba that loads some other way
        return None

    monkeypatch.setattr(numba_loading, "_installed", False)
    monkeypatch.setattr(Cache, "load_overload", other_load)
    assert numba_loading.install() is False
    assert Cache.load_overload is other_load


def test_the_environment_leaves_numba_alone(monkeypatch):
    from numba.core.caching import Cache

    before = Cache.__dict__["load_overload"]
    monkeypatch.setattr(numba_loading, "_installed", False)
    monkeypatch.setenv("GRANFLOW_NUMBA_REFRESH", "1")
    assert numba_loading.install() is False
    assert Cache.__dict__["load_overload"] is before
