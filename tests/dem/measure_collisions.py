"""Print the collision numbers quoted in docs/dem.md (from the repository root):

    .venv/bin/python tests/dem/measure_collisions.py              # head-on, formulas, oblique
    .venv/bin/python tests/dem/measure_collisions.py --only knob  # the bench knob's friction

To see what a change of the loop did, run it in a checkout of the other revision too
(benchmarks/dem_ab.py compares two revisions' trajectories and speed in one process).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import tests.dem.oblique as ob  # noqa: E402
import tests.dem.test_collisions as tc  # noqa: E402

N_CS = (50.0, 100.0, 200.0, 400.0)
NC_KNOB = (5.0, 10.0, 20.0, 35.0, 50.0, 75.0, 100.0, 200.0)  # the knob's full settings


def head_on() -> None:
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


def formulas() -> None:
    """beta_t of the sticking (formula 0.9197) and sliding (-0.898) collisions over 8 phases."""
    k = tc.K_N_OBLIQUE
    for n_c in N_CS:
        stick = [
            tc.oblique(0.05, k_t=k / 4, mu=1e3, n_c=n_c, phase=p, convention="lammps")
            for p in tc.PHASES
        ]
        slide = [tc.oblique(5.0, k_t=2 * k / 7, mu=0.1, n_c=n_c, phase=p) for p in tc.PHASES]
        print(
            f"n_c = {n_c:g}: sticking beta_t {min(stick):.4f}..{max(stick):.4f}, "
            f"sliding {min(slide):.4f}..{max(slide):.4f}"
        )


def oblique_table() -> None:
    """The worst errors over 12 phases against the independent integration, per case."""
    print(
        "worst over 12 phases of e_v (velocity error / collision speed), e_w (spin error x "
        "radius / speed), e_beta (relative error of beta_t); orders from n_c = 50 to 100"
    )
    cols = " | ".join(f"n_c={n:g}: e_v e_w e_beta" for n in N_CS)
    print(f"{'case':20s} {'beta_t':>7s} | {cols} | order e_v e_w")
    for case in ob.FLOW_FLOW + ob.FLOORS:
        worst = {n: ob.worst(case, n, ob.PHASES) for n in N_CS}
        beta = ob.compare(case, 50.0, 0.5)["beta_ref"]
        row = " | ".join(f"{w['e_v']:.1e} {w['e_w']:.1e} {w['e_beta']:.1e}" for w in worst.values())
        orders = [math.log2(worst[50.0][k] / worst[100.0][k]) for k in ("e_v", "e_w")]
        print(f"{case.name:20s} {beta:+7.4f} | {row} | {orders[0]:.2f} {orders[1]:.2f}")


def knob() -> None:
    """The tangential errors of the nc_restitution bench knob (granflow_dem/bench_measures.py)."""
    from granflow_dem import bench_knobs as K

    for n_c in NC_KNOB:
        errors = K.tangential_errors(n_c)
        print(f"n_c = {n_c:g}: tangential error flow-flow {errors[0]:.2e}, base {errors[1]:.2e}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", choices=("head-on", "formulas", "oblique", "knob"))
    args = parser.parse_args(argv)
    if args.only in (None, "knob"):
        from granflow_dem import bench_knobs as K

        for collision in K.OBLIQUE:  # the knob's reference: always the working tree's loop
            K._oblique_reference(collision)
    parts = (("head-on", head_on), ("formulas", formulas), ("oblique", oblique_table))
    for name, part in (*parts, ("knob", knob)):
        if args.only in (None, name):
            part()
    return 0


if __name__ == "__main__":
    sys.exit(main())
