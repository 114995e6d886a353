"""Cost per particle-step of the built-in DEM from N = 10^3 to 10^5 on the MN01 scene, and the
JIT compile time of a first and a second run.

The scene keeps MN01's density: L = 1.002 N with L touching base disks, N flowing disks.
Each size is warmed up (the initial placement falls onto the base) and then timed over the
same steps, so every N is measured in the same phase of the flow.

    .venv/bin/python benchmarks/dem_scaling.py                 # N = 1e3, 1e4, 1e5, two phases
    .venv/bin/python benchmarks/dem_scaling.py --sizes 1000 --steps 20000
    .venv/bin/python benchmarks/dem_scaling.py --threads 2      # large N on both cores
    .venv/bin/python benchmarks/dem_scaling.py --compile        # first vs second run JIT

Prints a table: N, steps/s, particle-steps/s, ns per particle-step (best and median of the
rounds, which alternate between the sizes), relative to the smallest.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time


def mn01(n: int, threads: int = 1, contact: dict | None = None):
    """The MN01 scene at N flowing disks (L = 1.002 N); ``contact`` overrides that section."""
    from granflow_dem.config import SceneConfig

    length = round(1.002 * n)
    return SceneConfig.model_validate(
        {
            "domain": {"length": float(length)},
            "particles": {"count": n},
            "numerics": {"threads": threads},
            "contact": contact or {},
        }
    )


def build(sizes: list[int], seed: int = 1, threads: int = 1) -> dict[int, list]:
    """Identical copies of each size's run (same seed: the same trajectory, step for step), so
    a small N's short rounds are timed several times over the same work: N = 10^3 runs a
    round in milliseconds, where one sample is mostly the machine's noise."""
    from granflow_dem.simulation import Simulation

    copies = {n: max(1, 20_000 // n) for n in sizes}
    return {n: [Simulation(mn01(n, threads), seed=seed) for _ in range(copies[n])] for n in sizes}


def time_sizes(sims: dict[int, list], steps: int, rounds: int) -> list[dict]:
    """Time every size over the same steps, in rounds that alternate between the sizes, so a
    machine that slows down for a minute slows every size alike. A round's time is the best
    of the size's identical copies; the best and the median round are reported."""
    per_round = max(1, steps // rounds)
    walls: dict[int, list[float]] = {n: [] for n in sims}
    for _ in range(rounds):
        for n, copies in sims.items():
            best = float("inf")
            for sim in copies:
                t0 = time.perf_counter()
                sim.advance(per_round)
                best = min(best, time.perf_counter() - t0)
            walls[n].append(best)
    rows = []
    for n, copies in sims.items():
        sim = copies[0]
        best, median = min(walls[n]), float(sorted(walls[n])[len(walls[n]) // 2])
        rows.append(
            {
                "N": n,
                "steps_per_s": per_round / best,
                "particle_steps_per_s": per_round * n / best,
                "ns_per_particle_step": best / (per_round * n) * 1e9,
                "ns_median": median / (per_round * n) * 1e9,
                "contacts": sim.contact_count,
                "pairs_per_particle": sim.state.pair_i.size / n,
            }
        )
    return rows


def compile_times() -> None:
    """Build the MN01 kernels twice in fresh processes sharing one new, empty cache: the
    one-thread kernel (N = 100) and the threaded one of the large scenes (N = 10^4)."""
    for n in (100, 10_000):
        code = (
            "import time; t0 = time.perf_counter();"
            "from granflow_dem.config import SceneConfig;"
            "from granflow_dem.simulation import Simulation;"
            f"s = Simulation(SceneConfig.model_validate({{'domain': {{'length': {n}.0}},"
            f" 'particles': {{'count': {n}}}}}), seed=1); s.advance(1);"
            "print(time.perf_counter() - t0)"
        )
        kernel = "threaded kernel" if n > 8192 else "one-thread kernel"
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "GRANFLOW_KERNEL_CACHE": cache}
            for label in ("first run (compile)", "second run (cached)"):
                command = [sys.executable, "-c", code]
                out = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
                print(
                    f"N = {n:6d}, {kernel:17s} {label:22s} "
                    f"{float(out.stdout.strip()):7.2f} s to a ready scene"
                )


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
    ap.add_argument(
        "--warm",
        type=int,
        nargs="+",
        default=[2000, 20000],
        help="time after this many steps from the start (each a table): at 2000 the placed "
        "disks are still falling (few pairs), at 20000 they have landed and flow",
    )
    ap.add_argument(
        "--rounds", type=int, default=5, help="the timed steps are split into this many rounds"
    )
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="numerics.threads (used from 8193 flowing disks up; smaller N run on one)",
    )
    ap.add_argument("--compile", action="store_true", help="measure JIT compile times only")
    args = ap.parse_args()
    if args.compile:
        compile_times()
        return
    sims = build(args.sizes, threads=args.threads)
    done = 0
    for warm in sorted(args.warm):
        for copies in sims.values():
            for sim in copies:
                sim.advance(warm - done)
        done = warm
        rows = time_sizes(sims, args.steps, args.rounds)
        done += max(1, args.steps // args.rounds) * args.rounds
        dt = sims[args.sizes[0]][0].dt
        threads = f", numerics.threads = {args.threads}" if args.threads > 1 else ""
        print_table(rows, f"after {warm} steps (t = {warm * dt:.3g} tau){threads}")


def print_table(rows: list[dict], title: str) -> None:
    base = rows[0]["ns_per_particle_step"]
    base_median = rows[0]["ns_median"]
    print(title)
    print(
        f"{'N':>8} {'steps/s':>10} {'particle-steps/s':>17} {'ns/p-step':>10} "
        f"{'x smallest':>10} {'median ns':>10} {'x smallest':>10} {'pairs/N':>8}"
    )
    for r in rows:
        print(
            f"{r['N']:8d} {r['steps_per_s']:10.4g} {r['particle_steps_per_s']:17.4g} "
            f"{r['ns_per_particle_step']:10.3g} {r['ns_per_particle_step'] / base:10.2f} "
            f"{r['ns_median']:10.3g} {r['ns_median'] / base_median:10.2f} "
            f"{r['pairs_per_particle']:8.2f}"
        )
    print("(best and median round of each size; the rounds alternate between the sizes)\n")


if __name__ == "__main__":
    main()
