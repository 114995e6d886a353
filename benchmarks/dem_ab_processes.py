"""A/B of DEM engines as a run sees them: one engine per process, processes taking turns.

    .venv/bin/python benchmarks/dem_ab_processes.py --rev HEAD~1 --rev HEAD --convention lammps
    .venv/bin/python benchmarks/dem_ab_processes.py --rev main --rev tree --preset
    .venv/bin/python benchmarks/dem_ab_processes.py --rev HEAD --rev tree --processes 12

Why not benchmarks/dem_ab.py alone: in one process, an engine imported after another
engine's copy (a git revision, benchmarks/dem_revision.py) has run steps ~15 % slower than the
same code loaded first (docs/performance.md, "One engine a process"). A run of ``granflow``
loads one engine, so dem_ab.py's tree row is a run's speed and its revision rows are not.
Here every process imports one engine only, the working tree's (``--rev tree``) or a
revision's, so each is timed as a run would run it.

The first ``--rev`` warms the scene (``--warm`` steps from the seed) once, and every process
starts from that state (pickled, restored with ``Simulation.restore``), so all run the same
steps. A process takes one untimed call (its kernels' load), then ``--rounds`` rounds: a call
of ``--steps`` steps, then a fixed numpy workload (``reference``), each timed by the thread's
CPU time. The speed of this VM moves by 2x between minutes and by ±20 % within one, and the
reference moves with it (tried: the steps' time varied 5.9-11.5 µs a step over 14 processes,
its ratio to the reference 71-76). So each process gives the median over its rounds of
steps-time / reference-time, and its list builds per 1000 steps. The processes take turns
(ABAB..., the order reversed every other turn), and a revision's speed-up over the first is
the median over turns of the first's ratio over its, with a bootstrap 90 % interval. Last,
whether every process ended on the same positions bit for bit (a change that should move no
number must say so).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from dem_ab import _median_interval, paper_preset, scene  # this folder
from dem_revision import simulation_class  # this folder

HERE = Path(__file__).resolve().parent
#: the working tree's engine, as a ``--rev``
TREE = "tree"
#: the working tree's engine with its kernels built ahead of time (granflow_dem.ahead): its
#: first, untimed process builds them for the scene if they are not built yet
TREE_AOT = "tree-aot"
#: numpy only: a reference that shares nothing with the engines but the machine
REFERENCE_SIZE = 20_000


def reference(a: np.ndarray) -> float:
    """The fixed workload each round is normalised by."""
    return float(np.sin(a).sum() + np.sqrt(a).sum())


def engine(rev: str):
    return simulation_class(None if rev in (TREE, TREE_AOT) else rev)


def scene_data(args) -> dict:
    return paper_preset() if args.preset else scene(args.n, args.convention)


def warm_state(args, path: Path) -> None:
    """The scene warmed by the first revision's engine, pickled to ``path``."""
    simulation, config = engine(args.rev[0])
    sim = simulation(config.model_validate(scene_data(args)), seed=args.seed, source=__file__)
    sim.advance(args.warm)
    state = sim.state
    saved = {"step": state.step, "totals": tuple(state.totals), "arrays": state.arrays()}
    path.write_bytes(pickle.dumps(saved))


def restored(args, rev: str, state: str | Path):
    """``rev``'s Simulation of the scene, restored to the warm state pickled at ``state``."""
    simulation, config = engine(rev)
    sim = simulation(config.model_validate(scene_data(args)), seed=args.seed, source=__file__)
    saved = pickle.loads(Path(state).read_bytes())
    totals = type(sim.state.totals)(*saved["totals"])
    arrays = {name: arr.copy() for name, arr in saved["arrays"].items()}
    sim.restore(type(sim.state)(saved["step"], totals=totals, **arrays))
    return sim


def child(args) -> None:
    """One process, one engine: restore the warm state, time the rounds, print JSON."""
    if args.preload:  # another engine first, stepped (as dem_ab.py's tree is for its revisions)
        other, other_config = engine(args.preload)
        first = other(
            other_config.model_validate(scene_data(args)), seed=args.seed, source=__file__
        )
        first.advance(10)
    sim = restored(args, args.child, args.state)
    sim.advance(args.steps)  # loads the time loop's kernel: not timed
    if args.child == TREE_AOT:
        from granflow_dem.ahead import AheadKernels
        from granflow_dem.specialise import build_ahead_of_time

        if not isinstance(sim.kernels, AheadKernels):
            if args.rounds > 1:
                raise SystemExit("tree-aot: the kernels were not built ahead of time")
            build_ahead_of_time(sim.kernels, sim.flags)  # (the untimed first process)
    a = np.linspace(0.0, 1.0, REFERENCE_SIZE)
    reference(a)
    steps, refs = [], []
    rebuilds = sim.state.totals.rebuilds
    for _ in range(args.rounds):
        t0 = time.thread_time()
        sim.advance(args.steps)
        steps.append(time.thread_time() - t0)
        t0 = time.thread_time()
        reference(a)
        refs.append(time.thread_time() - t0)
    out = {
        "ratio": float(np.median(np.array(steps) / np.array(refs))),
        "us_per_step": 1e6 * float(np.median(steps)) / args.steps,
        "rebuilds": 1000 * (sim.state.totals.rebuilds - rebuilds) / (args.rounds * args.steps),
        "positions": hashlib.sha1(sim.state.x.tobytes()).hexdigest(),
    }
    print(json.dumps(out))


def run_child(args, rev: str, state: Path) -> dict:
    command = [sys.executable, __file__, "--child", rev, "--state", str(state)]
    for name in ("n", "convention", "steps", "rounds", "seed"):
        command += [f"--{name}", str(getattr(args, name))]
    if args.preload:
        command += ["--preload", args.preload]
    if args.preset:
        command.append("--preset")
    env = {**os.environ, "GRANFLOW_AOT": "1" if rev == TREE_AOT else "0"}
    done = subprocess.run(command, capture_output=True, text=True, cwd=HERE, env=env)
    if done.returncode != 0:
        raise SystemExit(f"the process of {rev} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def report(args, results: dict[str, list[dict]]) -> None:
    what = "the paper preset" if args.preset else f"MN01-type scene, {args.convention} convention"
    if args.preload:
        what += f", each process having stepped {args.preload}'s engine first"
    print(
        f"{what}, from step {args.warm}: {args.processes} processes per version, each "
        f"{args.rounds} rounds of {args.steps} steps (thread CPU time)"
    )
    first = np.array([r["ratio"] for r in results[args.rev[0]]])
    rng = np.random.default_rng(0)
    header = f"{'version':>14} {'µs/step':>8} {'steps/reference':>16} {'builds/1000':>11}"
    print(f"{header}  speed-up over the first")
    for rev in args.rev:
        ratios = np.array([r["ratio"] for r in results[rev]])
        us = np.median([r["us_per_step"] for r in results[rev]])
        mid, lo, hi = _median_interval(first / ratios, rng)
        builds = np.median([r["rebuilds"] for r in results[rev]])
        print(
            f"{rev:>14} {us:8.3f} {np.median(ratios):16.2f} {builds:11.1f}  "
            f"{mid:.3f} [{lo:.3f}, {hi:.3f}]"
        )
    positions = {r["positions"] for rs in results.values() for r in rs}
    print(
        "positions: the same in every process"
        if len(positions) == 1
        else f"positions: DIFFER ({len(positions)} different end states)"
    )


def add_scene_arguments(parser: argparse.ArgumentParser) -> None:
    """The versions and the warm scene, as this script and dem_counts.py take them."""
    parser.add_argument(
        "--rev",
        action="append",
        default=[],
        help=f"git revision, {TREE!r}, or {TREE_AOT!r} (built ahead of time; repeatable)",
    )
    parser.add_argument("--n", type=int, default=1000, help="flowing disks (L = 1.002 N)")
    parser.add_argument("--convention", choices=("per-pair", "lammps"), default="lammps")
    parser.add_argument("--preset", action="store_true", help="the paper preset instead")
    parser.add_argument(
        "--warm", type=int, default=None, help="steps before timing (default 10^7 preset, 10^5)"
    )
    parser.add_argument("--seed", type=int, default=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_scene_arguments(parser)
    parser.add_argument("--steps", type=int, default=None, help="steps per round")
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument("--processes", type=int, default=8, help="processes per version")
    parser.add_argument(
        "--preload",
        help="in every process, first import this engine (a revision, or 'tree') and take 10 "
        "steps with it: shows the cost of a second engine in one process",
    )
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--state", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.warm is None:
        args.warm = 10_000_000 if args.preset else 100_000
    if args.steps is None:
        args.steps = 5000 if args.preset else 500
    if args.child:
        child(args)
        return 0
    if len(args.rev) < 2:
        parser.error("give two or more --rev (a git revision, or 'tree' for the working tree)")
    if min(args.n, args.steps, args.rounds, args.processes) < 1 or args.warm < 0:
        parser.error("--n, --steps, --rounds and --processes must be >= 1, --warm >= 0")
    with tempfile.TemporaryDirectory() as folder:
        state = Path(folder) / "state.pickle"
        warm_state(args, state)
        for rev in args.rev:  # a first process per version compiles what is not cached
            run_child(argparse.Namespace(**{**vars(args), "rounds": 1}), rev, state)
        results: dict[str, list[dict]] = {rev: [] for rev in args.rev}
        for turn in range(args.processes):
            for rev in args.rev if turn % 2 == 0 else reversed(args.rev):
                results[rev].append(run_child(args, rev, state))
    report(args, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
