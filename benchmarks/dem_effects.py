"""What each effect costs: the MN01 scene run with effects added one at a time.

Every row is its own specialised kernel (granflow_dem.specialise), so a row without an effect
runs no code for it. Same scene, seed and step count in every row.

    .venv/bin/python benchmarks/dem_effects.py [--n 1000] [--steps 20000]
"""

from __future__ import annotations

import argparse
import time

LADDER = [
    ["periodic_x"],
    ["periodic_x", "gravity"],
    ["periodic_x", "gravity", "bumpy_base"],
    ["periodic_x", "gravity", "bumpy_base", "normal_contact"],
    ["periodic_x", "gravity", "bumpy_base", "normal_contact", "tangential_friction"],
    ["periodic_x", "gravity", "bumpy_base", "normal_contact", "tangential_friction", "rotation"],
]


def main() -> None:
    from granflow_dem.config import SceneConfig
    from granflow_dem.simulation import Simulation

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--warm", type=int, default=2000)
    args = ap.parse_args()
    print(f"{'effects':78s} {'steps/s':>9} {'ns/p-step':>9} {'extra':>7}")
    previous = None
    for effects in LADDER:
        cfg = SceneConfig.model_validate(
            {
                "effects": effects,
                "domain": {"length": float(round(1.002 * args.n))},
                "particles": {"count": args.n},
            }
        )
        sim = Simulation(cfg, seed=1)
        sim.advance(args.warm)
        t0 = time.perf_counter()
        sim.advance(args.steps)
        wall = time.perf_counter() - t0
        ns = wall / (args.steps * args.n) * 1e9
        extra = "" if previous is None else f"{ns - previous:+7.2f}"
        print(f"{', '.join(effects):78s} {args.steps / wall:9.4g} {ns:9.3g} {extra}")
        previous = ns


if __name__ == "__main__":
    main()
