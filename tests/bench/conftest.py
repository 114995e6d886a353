"""The bench tests cache their long DEM run in a per-session temporary directory, never in the
user's ~/.cache."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def bench_cache(tmp_path_factory, monkeypatch):
    path = tmp_path_factory.getbasetemp() / "bench-cache"
    path.mkdir(exist_ok=True)
    monkeypatch.setenv("GRANFLOW_BENCH_CACHE", str(path))
    return path
