"""Paired A/B of DEM engines: the working tree's against other git revisions', in one process.

    .venv/bin/python benchmarks/dem_ab.py --rev HEAD                 # MN01, N = 1000, per-pair
    .venv/bin/python benchmarks/dem_ab.py --rev 3eb8cf2 --convention lammps --warm 100000
    .venv/bin/python benchmarks/dem_ab.py --rev HEAD --n 100000 --warm 20000 --steps 256 --rounds 16
    .venv/bin/python benchmarks/dem_ab.py --rev 763b326 --contact-stress    # the measurement's cost
    .venv/bin/python benchmarks/dem_ab.py --rev HEAD --stress-every 10 --stress-every 100
    .venv/bin/python benchmarks/dem_ab.py --rev HEAD~1 --rev HEAD --preset --warm 10000000

Each revision's whole engine, ``plugins/granflow_dem`` (its config, ``Simulation``, kernels),
is imported beside the working tree's under a name of its own (benchmarks/dem_revision.py;
the core, ``granflow``, is the working tree's for both) and run on the same scene from the
same seed.

The versions take turns in rounds of ``--steps`` steps, in ABBA order (so a machine that slows
down during a round pair slows both sides alike). Reported per version: the best and median
round in ns per particle-step, and the working tree's speed-up over it: the median over
rounds of the ratio of the two neighbouring runs' times, with a bootstrap 90 % interval. On a
shared machine whose speed moves by ±20 % from minute to minute this ratio is steady to about
±1 %, where two separate runs of a benchmark are not. Last, whether each version ends on the
working tree's positions bit for bit: a change that should move no number must say "same".

``--contact-stress`` adds the working tree once more with the contact stress measured
(``profile.contact_stress``: Simulation.measure_contacts on a grid of one-diameter layers from
the base, and its sums taken after every round, as the run driver takes them at each sample),
so its row is the cost of the measurement, and its positions must be "same" too.
``--stress-every K`` (repeatable) adds the tree integrating the sums over every K-th step
(``profile.contact_stress_interval``), taken after every round likewise.

Caveat, measured (docs/performance.md, "The kernel in parts" and "One engine a process"):
the working tree's engine runs 6-17 % faster than a revision's copy of the same code
(``--rev HEAD``: 1.067; 1.174 on 2026-12-17), because it is loaded first: an engine loaded
after another engine's copy runs ~15 % slower, whichever it is. A run loads one engine, so
the tree's row is a run's speed and the revisions' rows are not. Give two or more ``--rev``:
each later one's speed-up over the first is printed too, both sides imported as revisions
(``--rev HEAD~1 --rev HEAD``: a commit against its parent), and run both build orders (the
one built later runs 1-3 % faster); benchmarks/dem_ab_processes.py then says whether the
verdict holds with each version alone in its process, as in a run.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from dem_revision import simulation_class  # this folder


def scene(n: int, convention: str) -> dict:
    """The scene as plain data (each version validates it with its own config class)."""
    from dem_scaling import mn01  # this folder: the same scene as the scaling benchmark

    # as benchmarks/dem_vs_lammps.py sets granflow for LAMMPS's gran/hooke/history
    lammps = {"damping_convention": "lammps", "onset_quadrature": False}
    return mn01(n, contact=lammps if convention == "lammps" else None).model_dump()


def paper_preset() -> dict:
    """The engine section of ``granflow reproduce``'s paper preset, as plain data."""
    import tomllib

    from granflow.reproduce.pipeline import preset_path

    data = tomllib.loads(preset_path("paper").read_text())["engine"]
    data.pop("kind", None)
    return data


def measure_contact_stress(sim, every: int) -> None:
    """Have ``sim`` measure the contact stress on 40 one-diameter layers from the base's top
    (``every`` > 0: integrated over every ``every``-th step; 0: a snapshot per call)."""
    from granflow.stress import LayerGrid

    top = sim.regular_base.top if sim.regular_base is not None else 0.0
    sim.measure_contacts(LayerGrid(top, 1.0, 40), every)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rev", action="append", default=[], help="git revision (repeatable)")
    parser.add_argument("--n", type=int, default=1000, help="flowing disks (L = 1.002 N)")
    parser.add_argument("--convention", choices=("per-pair", "lammps"), default="per-pair")
    parser.add_argument("--warm", type=int, default=20000, help="steps before timing")
    parser.add_argument("--steps", type=int, default=1000, help="steps per round")
    parser.add_argument("--rounds", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--preset", action="store_true", help="the paper preset instead")
    parser.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="time each round by the wall clock or by this thread's CPU time (which leaves out "
        "the time the thread waits for a core on a loaded machine)",
    )
    parser.add_argument(
        "--contact-stress",
        action="store_true",
        help="also the working tree measuring the contact stress (sums taken every round)",
    )
    parser.add_argument(
        "--stress-every",
        type=int,
        action="append",
        default=[],
        help="also the working tree integrating the contact stress over every K-th step",
    )
    args = parser.parse_args(argv)
    if not args.rev:
        parser.error("give at least one --rev to compare the working tree against")
    if min(args.n, args.steps, args.rounds, *args.stress_every) < 1 or args.warm < 0:
        parser.error("--n, --steps, --rounds and --stress-every must be >= 1, --warm >= 0")

    versions = [("working tree", None)]
    every = {}  # the rows that measure: how (0: a snapshot after each round)
    if args.contact_stress:
        versions.append(("+contact stress", None))
        every["+contact stress"] = 0
    for k in args.stress_every:
        versions.append((f"+stress every {k}", None))
        every[f"+stress every {k}"] = k
    versions += [(rev, rev) for rev in args.rev]
    data = paper_preset() if args.preset else scene(args.n, args.convention)
    sims = []
    measuring = []
    for name, rev in versions:
        simulation, config = simulation_class(rev)
        t0 = time.perf_counter()
        sim = simulation(config.model_validate(data), seed=args.seed, source="dem_ab.py")
        if name in every:
            measure_contact_stress(sim, every[name])
            measuring.append(len(sims))
        sim.advance(args.warm)
        print(f"{name}: set up and {args.warm} warm-up steps in {time.perf_counter() - t0:.1f} s")
        sims.append(sim)
    clock = time.perf_counter if args.clock == "wall" else time.thread_time
    times = np.zeros((args.rounds, len(sims)))
    for r in range(args.rounds):
        order = range(len(sims)) if r % 2 == 0 else reversed(range(len(sims)))
        for k in order:
            t0 = clock()
            sims[k].advance(args.steps)
            if k in measuring:
                sims[k].contact_sums()
            times[r, k] = clock() - t0
    n = sims[0].n_flow
    rng = np.random.default_rng(0)
    what = "the paper preset" if args.preset else f"MN01-type scene, {args.convention} convention"
    print(
        f"\n{what}, N = {n}, from step {args.warm}: "
        f"{args.rounds} rounds of {args.steps} steps (ABBA), {args.clock} clock"
    )
    print(
        f"{'version':>16} {'best ns/p-step':>15} {'median':>8} {'tree speed-up':>14} "
        f"{'90 % interval':>17}  positions"
    )
    ref = sims[0].state.x
    for k, (name, _) in enumerate(versions):
        speed = times[:, k] / times[:, 0]  # > 1: the working tree runs faster than this version
        mid, lo, hi = _median_interval(speed, rng)
        same = "same" if np.array_equal(sims[k].state.x, ref) else "DIFFER"
        print(
            f"{name:>16} {1e9 * times[:, k].min() / (args.steps * n):15.2f} "
            f"{1e9 * np.median(times[:, k]) / (args.steps * n):8.2f} {mid:14.3f} "
            f"[{lo:.3f}, {hi:.3f}]{'':>2}  {same}"
        )
    revs = [k for k, (_, rev) in enumerate(versions) if rev is not None]
    if len(revs) > 1:
        # both sides imported as revisions: free of the placement effect of the docstring
        first = revs[0]
        print(f"\nagainst {versions[first][0]} (both as revisions):")
        for k in revs[1:]:
            mid, lo, hi = _median_interval(times[:, first] / times[:, k], rng)
            same = "same" if np.array_equal(sims[k].state.x, sims[first].state.x) else "DIFFER"
            print(f"{versions[k][0]:>16} speed-up {mid:.3f} [{lo:.3f}, {hi:.3f}]  {same}")
    return 0


def _median_interval(speed: np.ndarray, rng) -> tuple[float, float, float]:
    """The median of the per-round speed ratios and its bootstrap 90 % interval."""
    boot = np.median(rng.choice(speed, (2000, speed.size)), axis=1)
    lo, hi = np.percentile(boot, [5, 95])
    return float(np.median(speed)), float(lo), float(hi)


if __name__ == "__main__":
    sys.exit(main())
