"""The Verlet skin's cost, paired: one kernel, the same trajectory, the skins taking turns.

    .venv/bin/python benchmarks/skin_ab.py                           # MN01, N = 1000, per-pair
    .venv/bin/python benchmarks/skin_ab.py --convention lammps --warm 2000000
    .venv/bin/python benchmarks/skin_ab.py --preset --warm 10000000 --steps 5000 --rounds 40

The skin is a runtime number of the kernel, not a compiled flag, so every skin runs the same
machine code (no placement effect between them, unlike two revisions in dem_ab.py). One
simulation per skin runs ``--warm`` steps from the same start; their positions must then be
the same to the bit (the skin never changes a number), and again after the timed rounds. The
rounds alternate between the skins (forward, then backward), timed by this thread's CPU time;
the table has each skin's median time per step, its speed relative to the first skin (median
of the per-round ratios, with the 10th and 90th percentiles), and its list rebuilds. The scene
is dem_ab.py's MN01-type scene, or with ``--preset`` the paper preset of ``granflow
reproduce`` (docs/accuracy.md, "DEM: Verlet-list skin").
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def scene_data(args) -> dict:
    """The scene as plain data, without its skin."""
    from dem_ab import paper_preset, scene  # this folder

    return paper_preset() if args.preset else scene(args.n, args.convention)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skins", type=float, nargs="+", default=[0.3, 0.2, 0.15, 0.1, 0.07])
    parser.add_argument("--n", type=int, default=1000, help="flowing disks (L = 1.002 N)")
    parser.add_argument("--convention", choices=("per-pair", "lammps"), default="per-pair")
    parser.add_argument("--preset", action="store_true", help="the paper preset instead")
    parser.add_argument("--warm", type=int, default=100_000, help="steps before timing")
    parser.add_argument("--steps", type=int, default=2000, help="steps per round")
    parser.add_argument("--rounds", type=int, default=60)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if any(s <= 0 for s in args.skins):
        parser.error(f"--skins must be > 0, got {args.skins}")

    from granflow_dem.config import SceneConfig
    from granflow_dem.simulation import Simulation

    data = scene_data(args)
    sims = []
    for skin in args.skins:
        numerics = {**data.get("numerics", {}), "skin": skin}
        config = SceneConfig.model_validate({**data, "numerics": numerics})
        sim = Simulation(config, seed=args.seed, source="skin_ab.py")
        sim.advance(args.warm)
        sims.append(sim)
    same_before = _same_positions(sims)
    start = [s.state.totals.rebuilds for s in sims]
    times = np.zeros((args.rounds, len(sims)))
    for r in range(args.rounds):
        order = range(len(sims)) if r % 2 == 0 else reversed(range(len(sims)))
        for k in order:
            t0 = time.thread_time()
            sims[k].advance(args.steps)
            times[r, k] = time.thread_time() - t0
    scene = "the paper preset" if args.preset else f"MN01-type, N = {args.n}, {args.convention}"
    print(
        f"{scene}, from step {args.warm}: {args.rounds} rounds of {args.steps} steps, thread "
        f"CPU time; the same positions before and after: {same_before and _same_positions(sims)}"
    )
    steps = args.rounds * args.steps
    for k, skin in enumerate(args.skins):
        ratio = times[:, 0] / times[:, k]
        rebuilds = sims[k].state.totals.rebuilds - start[k]
        print(
            f"  skin {skin:5.3g}: {np.median(times[:, k]) / args.steps * 1e6:6.2f} us/step, "
            f"speed against {args.skins[0]:g}: {np.median(ratio):.3f} "
            f"[{np.percentile(ratio, 10):.3f}, {np.percentile(ratio, 90):.3f}], "
            f"{1000 * rebuilds / steps:.1f} rebuilds per 1000 steps"
        )
    return 0


def _same_positions(sims) -> bool:
    first = sims[0].frame().position
    return all(np.array_equal(s.frame().position, first) for s in sims[1:])


if __name__ == "__main__":
    raise SystemExit(main())
