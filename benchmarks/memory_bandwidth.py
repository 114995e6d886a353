"""Memory bandwidth of this machine by working-set size (a numba triad, one thread): the
context for benchmarks/dem_scaling.py, whose N = 10^5 arrays no longer fit the caches.

    .venv/bin/python benchmarks/memory_bandwidth.py

Prints GB/s of a[i] = b[i] + 2 c[i] for arrays of 0.1 to 256 MB each.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit


@njit(cache=False)
def _triad(a, b, c):
    for i in range(a.size):
        a[i] = b[i] + 2.0 * c[i]


def main() -> None:
    print(f"{'MB per array':>12} {'3 arrays, MB':>12} {'GB/s':>8}")
    for mb in (0.03, 0.1, 0.3, 1.0, 4.0, 16.0, 64.0, 256.0):
        n = int(mb * 1e6 / 8)
        a, b, c = np.ones(n), np.ones(n), np.ones(n)
        _triad(a, b, c)
        reps = max(3, int(2000 / mb))
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(max(1, reps // 5)):
                _triad(a, b, c)
            best = min(best, (time.perf_counter() - t0) / max(1, reps // 5))
        print(f"{mb:12g} {3 * mb:12g} {3 * n * 8 / best / 1e9:8.1f}")


if __name__ == "__main__":
    main()
