"""Print the collision numbers quoted in docs/dem.md:
`.venv/bin/python tests/dem/measure_collisions.py` (from the repository root)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import tests.dem.test_collisions as tc  # noqa: E402


def main() -> None:
    for name, collide in (("flow-flow", tc.head_on), ("flow-base", tc.on_base)):
        e = np.array([collide(50, p) for p in tc.PHASES])
        n_cs = np.array([25.0, 50.0, 100.0, 200.0])
        worst = [
            np.max(np.abs(np.array([collide(n, p) for p in tc.PHASES[::2]]) / 0.7 - 1))
            for n in n_cs
        ]
        print(
            f"{name}: e_n at n_c=50 over 8 phases {e.min():.5f}..{e.max():.5f}; "
            f"worst error vs n_c {', '.join(f'{w:.2e}' for w in worst)}, "
            f"order {tc._order(worst, n_cs):.2f}"
        )
    print("clipped exact", tc.clipped_exact(0.7), "measured", tc.head_on(50, 0.3, clip=True))
    print("lammps flow-base", tc.on_base(50, 0.3, convention="lammps"))
    print("plain phase 0:", tc.head_on(50, 0.0, onset=False), "corrected:", tc.head_on(50, 0.0))
    print("sticking beta_t", tc.oblique(0.05, k_t=tc.K_N_OBLIQUE / 4, mu=1e3, convention="lammps"))
    print("sliding beta_t", tc.oblique(5.0, k_t=2 * tc.K_N_OBLIQUE / 7, mu=0.1))


if __name__ == "__main__":
    main()
