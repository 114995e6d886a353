"""Cost per particle-step of the built-in DEM from N = 10^3 to 10^5 on the MN01 scene, and the
JIT compile time of a first and a second run.

The scene keeps MN01's density: L = 1.002 N with L touching base disks, N flowing disks.
Each size is warmed up (the initial placement falls onto the base) and then timed over the
same steps, so every N is measured in the same phase of the flow.

    .venv/bin/python benchmarks/dem_scaling.py                 # N = 1e3, 1e4, 1e5
    .venv/bin/python benchmarks/dem_scaling.py --sizes 1000 --steps 20000
    .venv/bin/python benchmarks/dem_scaling.py --compile        # first vs second run JIT

Prints a table: N, steps/s, particle-steps/s, ns per particle-step, relative to the smallest.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time


def mn01(n: int):
    from granflow_dem.config import SceneConfig

    length = round(1.002 * n)
    return SceneConfig.model_validate(
        {"domain": {"length": float(length)}, "particles": {"count": n}}
    )


def time_size(n: int, warm_steps: int, steps: int, seed: int = 1) -> dict:
    from granflow_dem.simulation import Simulation

    sim = Simulation(mn01(n), seed=seed)
    sim.advance(warm_steps)
    t0 = time.perf_counter()
    sim.advance(steps)
    wall = time.perf_counter() - t0
    return {
        "N": n,
        "steps_per_s": steps / wall,
        "particle_steps_per_s": steps * n / wall,
        "ns_per_particle_step": wall / (steps * n) * 1e9,
        "contacts": sim.contact_count,
        "pairs_per_particle": sim.state.pair_i.size / n,
    }


def compile_times() -> None:
    """Build the MN01 kernels twice in fresh processes sharing one new, empty cache."""
    code = (
        "import time; t0 = time.perf_counter();"
        "from granflow_dem.config import SceneConfig;"
        "from granflow_dem.simulation import Simulation;"
        "s = Simulation(SceneConfig.model_validate({'domain': {'length': 100.0},"
        " 'particles': {'count': 100}}), seed=1); s.advance(1);"
        "print(time.perf_counter() - t0)"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "GRANFLOW_KERNEL_CACHE": cache}
        for label in ("first run (compile)", "second run (cached)"):
            out = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
            )
            print(f"{label:22s} {float(out.stdout.strip()):7.2f} s to a ready scene")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10_000, 100_000])
    ap.add_argument(
        "--steps",
        type=int,
        default=2000,
        help="timed steps, the same for every N so every size is timed over the same "
        "stretch of simulated time",
    )
    ap.add_argument("--warm", type=int, default=2000, help="warm-up steps")
    ap.add_argument("--compile", action="store_true", help="measure JIT compile times only")
    args = ap.parse_args()
    if args.compile:
        compile_times()
        return
    rows = []
    for n in args.sizes:
        rows.append(time_size(n, args.warm, args.steps))
    base = rows[0]["ns_per_particle_step"]
    print(
        f"{'N':>8} {'steps/s':>10} {'particle-steps/s':>17} {'ns/p-step':>10} "
        f"{'x smallest':>10} {'pairs/N':>8}"
    )
    for r in rows:
        print(
            f"{r['N']:8d} {r['steps_per_s']:10.4g} {r['particle_steps_per_s']:17.4g} "
            f"{r['ns_per_particle_step']:10.3g} {r['ns_per_particle_step'] / base:10.2f} "
            f"{r['pairs_per_particle']:8.2f}"
        )


if __name__ == "__main__":
    main()
