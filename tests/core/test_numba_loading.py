"""Cached kernels loaded without numba's registry refresh (granflow.numba_loading): the same
machine code, so the same numbers to the last bit, and numba's own load whenever its
internals are not the ones the shortcut was written against."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from granflow import numba_loading

from .cli_runs import datasets, short_scene, simulate


def run(tmp_path: Path, name: str, refresh: bool) -> tuple[Path, bool]:
    """MN01 for 101 steps with frames (its kernels are compiled at install); whether numba's
    lowering registry (the refresh's imports) was loaded."""
    scene = short_scene(tmp_path, t_end=0.01, frame_interval=0.005)
    out = tmp_path / f"{name}.h5"
    env = dict(os.environ)
    env.pop("GRANFLOW_NUMBA_REFRESH", None)
    env["GRANFLOW_AOT"] = "0"  # the JIT's cached kernels, not those built ahead of time
    if refresh:
        env["GRANFLOW_NUMBA_REFRESH"] = "1"
    registry = "numba.np.arraymath"
    return out, registry in simulate(scene, out, env, (registry,))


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
