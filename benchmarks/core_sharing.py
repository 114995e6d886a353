"""Whether this machine's cores are independent: a DEM step alone, then two at once.

    .venv/bin/python benchmarks/core_sharing.py                # N = 500, per-pair, 5 rounds
    .venv/bin/python benchmarks/core_sharing.py --n 1000 --convention lammps

A step split between two threads (or two pytest workers) can only pay where two processes
computing at once each keep their speed. Each process here builds the MN01-type scene of
``dem_ab.py`` (the same seed), runs ``--warm`` steps, then times ``--rounds`` rounds of
``--steps`` steps by its thread's CPU time. The first run is one process alone, the second two
processes that start their rounds at the same moment; the pair of runs is repeated
``--repeat`` times, taking turns, because a VM's vCPU may share its core with another guest's
at some moments and not at others (a process alone then runs at half speed too). Printed: each
process's median microseconds per step, and the speed each keeps beside the other (1.0:
independent cores; 0.5: the two share one core's throughput). docs/performance.md has the
numbers of the development VM.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def child(args: argparse.Namespace) -> None:
    """One process: build, warm up, wait for the common start, time the rounds."""
    sys.path.insert(0, str(HERE))
    from dem_ab import scene
    from granflow_dem.config import SceneConfig
    from granflow_dem.simulation import Simulation

    sim = Simulation(SceneConfig.model_validate(scene(args.n, args.convention)), seed=1)
    sim.advance(args.warm)
    time.sleep(max(0.0, args.start_at - time.time()))
    per_step = []
    for _ in range(args.rounds):
        t0 = time.thread_time()
        sim.advance(args.steps)
        per_step.append((time.thread_time() - t0) / args.steps * 1e6)
    print(statistics.median(per_step))


def run(args: argparse.Namespace, copies: int) -> list[float]:
    """``copies`` child processes whose timed rounds start together; their medians."""
    start_at = time.time() + args.lead
    command = [sys.executable, __file__, "--child", "--start-at", str(start_at)]
    command += ["--n", str(args.n), "--convention", args.convention, "--warm", str(args.warm)]
    command += ["--steps", str(args.steps), "--rounds", str(args.rounds)]
    procs = [subprocess.Popen(command, stdout=subprocess.PIPE, text=True) for _ in range(copies)]
    out = [p.communicate()[0] for p in procs]
    if any(p.returncode for p in procs):
        raise SystemExit("a child process failed (its error is above)")
    return [float(text.split()[-1]) for text in out]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=500, help="flowing disks (L = 1.002 N)")
    parser.add_argument("--convention", choices=("per-pair", "lammps"), default="per-pair")
    parser.add_argument("--warm", type=int, default=100_000, help="steps before timing")
    parser.add_argument("--steps", type=int, default=20_000, help="steps per round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeat", type=int, default=3, help="alone/together pairs")
    parser.add_argument(
        "--lead", type=float, default=30.0, help="seconds to build and warm up before the start"
    )
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--start-at", type=float, default=0.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if min(args.n, args.steps, args.rounds, args.repeat) < 1 or args.warm < 0 or args.lead < 0:
        parser.error("--n, --steps, --rounds, --repeat must be >= 1, --warm and --lead >= 0")
    if args.child:
        child(args)
        return 0
    print(f"MN01-type scene, N = {args.n}, {args.convention} convention, thread CPU time")
    for _ in range(args.repeat):
        (alone,) = run(args, 1)
        together = run(args, 2)
        kept = ", ".join(f"{alone / t:.2f}" for t in together)
        times = " and ".join(f"{t:.2f}" for t in together)
        print(f"alone {alone:.2f} us per step; two at once {times}: {kept} of the speed alone")
    return 0


if __name__ == "__main__":
    sys.exit(main())
