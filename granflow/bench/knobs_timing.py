"""Small helpers the knob measurements share: wall-time measurement and error norms."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np


def best_time(fn: Callable[[], object], *, min_seconds: float = 0.05, repeats: int = 3) -> float:
    """Wall time of one call of ``fn``: the best of ``repeats`` batches, each batch long enough
    (>= ``min_seconds``) that timer resolution and one-off hiccups do not dominate. The best
    batch is used because other load on the machine only ever adds time."""
    fn()  # warm-up: compilation, caches, first-touch allocation
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    calls = max(1, int(min_seconds / one))
    best = one
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def relative_rms(values: np.ndarray, reference: np.ndarray, scale: float) -> float:
    """RMS of (values - reference) over the finite entries, divided by ``scale``."""
    d = np.asarray(values, float) - np.asarray(reference, float)
    d = d[np.isfinite(d)]
    if d.size == 0:
        raise ValueError("no finite entries to compare")
    return float(np.sqrt(np.mean(d * d)) / scale)


def cache_dir() -> Path:
    """Where long bench runs are cached between invocations: $GRANFLOW_BENCH_CACHE, else
    $XDG_CACHE_HOME/granflow/bench (~/.cache/granflow/bench)."""
    env = os.environ.get("GRANFLOW_BENCH_CACHE")
    if env:
        path = Path(env)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        path = Path(base) / "granflow" / "bench"
    path.mkdir(parents=True, exist_ok=True)
    return path
