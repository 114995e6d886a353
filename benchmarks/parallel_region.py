"""What one numba parallel region costs on this machine: the floor under any threaded DEM step.

    .venv/bin/python benchmarks/parallel_region.py
    NUMBA_THREADING_LAYER=omp .venv/bin/python benchmarks/parallel_region.py

Runs a prange over two halves of a 2000-element array (almost no work) many times inside one
compiled loop and prints microseconds per region with the active threading layer. A threaded
step needs at least two regions (the pair forces need every particle moved), so threads pay
only where a step costs well above twice this.
"""

from __future__ import annotations

import time

import numba
import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=False)
def _regions(a, count):
    half = a.size // 2
    for _ in range(count):
        for t in prange(2):
            for i in range(t * half, (t + 1) * half):
                a[i] += 1e-9
    return a[0]


def main() -> None:
    a = np.zeros(2000)
    _regions(a, 10)
    for count in (1000, 10000):
        t0 = time.perf_counter()
        _regions(a, count)
        per = (time.perf_counter() - t0) / count
        print(
            f"{numba.threading_layer()} layer, {numba.get_num_threads()} threads: "
            f"{per * 1e6:.2f} us per parallel region ({count} regions)"
        )


if __name__ == "__main__":
    main()
