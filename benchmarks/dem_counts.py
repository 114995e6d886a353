"""Instructions and mispredicted branches per DEM step, by compiled function: counts that do
not move with the machine's load.

    .venv/bin/python benchmarks/dem_counts.py --rev HEAD --rev tree --convention lammps
    .venv/bin/python benchmarks/dem_counts.py --rev HEAD --rev tree --preset
    .venv/bin/python benchmarks/dem_counts.py --rev tree --functions 12

Timings on this shared VM move by 2x between minutes (docs/performance.md), so a change of a
few per cent is found only by many paired runs (dem_ab_processes.py). What valgrind counts is
the same in every run: each version's engine runs, alone in a process under ``valgrind
--tool=callgrind --branch-sim=yes``, once taking no steps and once ``--steps`` steps from the
same warm state (dem_ab_processes.py's: the first ``--rev`` warms the scene, every process
restores it); the difference, per step, is the time loop's. Each process writes where numba
loaded each compiled function (dem_perf.py's table), so the counts of JIT code, which valgrind
knows only by address, go to their functions. Printed per version: instructions (Ir),
conditional branches (Bc) and those mispredicted by valgrind's model of a predictor (Bcm, a
simple one: the counts compare versions, they are not the machine's), in all and for the
functions with most instructions; and whether every process ended on the same positions.

Counts are not times: a loop bound by memory or by a chain of dependent operations can lose
instructions and keep its time (docs/performance.md has such cases). Use them to see where a
step's work is and what a change removed, and dem_ab_processes.py for what it saves.

Needs valgrind. numba's cached kernels are compiled for the host CPU, which valgrind's
emulated CPU does not report as such: the child sets NUMBA_CPU_NAME and NUMBA_CPU_FEATURES to
the host's, so they load instead of compiling anew (a first run of a version still compiles,
outside valgrind, in the warming process or a first child).
"""

from __future__ import annotations

import argparse
import bisect
import collections
import hashlib
import itertools
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from dem_ab_processes import add_scene_arguments, restored, warm_state  # this folder

HERE = Path(__file__).resolve().parent
EVENTS = ("Ir", "Bc", "Bcm")
_RUNS = itertools.count()


def child(args) -> None:
    """Restore the warm state, load the kernels (one step), take ``--steps`` steps; write the
    compiled functions' addresses to ``--functions-file`` and the positions' hash to stdout."""
    from dem_perf import loaded_functions, short

    sim = restored(args, args.child, args.state)
    sim.advance(1)
    if args.steps:
        sim.advance(args.steps)
    with open(args.functions_file, "w") as out:
        for address, size, name in loaded_functions():
            out.write(f"{address:x} {size:x} {short(name)}\n")
    print(hashlib.sha1(sim.state.x.tobytes()).hexdigest())


def host_cpu() -> dict[str, str]:
    """The environment that makes numba under valgrind target the host's CPU."""
    import llvmlite.binding as ll

    return {
        "NUMBA_CPU_NAME": ll.get_host_cpu_name(),
        "NUMBA_CPU_FEATURES": ll.get_host_cpu_features().flatten(),
    }


def run_child(args, rev: str, state: Path, steps: int, folder: Path, *, counted: bool = True):
    """One child, under callgrind when ``counted``; returns (its callgrind file, its function
    table, the positions' hash)."""
    number = next(_RUNS)  # (each run its own files, read before the next one starts)
    out = folder / f"callgrind.{number}"
    table = folder / f"functions.{number}"
    valgrind = [
        "valgrind",
        "--tool=callgrind",
        "--dump-instr=yes",
        "--branch-sim=yes",
        f"--callgrind-out-file={out}",
    ]
    command = [
        *(valgrind if counted else []),
        sys.executable,
        __file__,
        "--child",
        rev,
        "--state",
        str(state),
        "--functions-file",
        str(table),
        "--steps",
        str(steps),
    ]
    for name in ("n", "convention", "seed"):
        command += [f"--{name}", str(getattr(args, name))]
    if args.preset:
        command.append("--preset")
    done = subprocess.run(
        command, capture_output=True, text=True, cwd=HERE, env={**os.environ, **host_cpu()}
    )
    if done.returncode != 0:
        raise SystemExit(f"the process of {rev} failed:\n{done.stderr[-3000:]}")
    return out, table, done.stdout.strip().splitlines()[-1]


def read_table(path: Path) -> tuple[list[int], list[tuple[int, int, str]]]:
    rows = []
    for line in path.read_text().splitlines():
        address, size, name = line.split(None, 2)
        rows.append((int(address, 16), int(size, 16), name))
    rows.sort()
    return [r[0] for r in rows], rows


def costs_by_function(out: Path, table: Path) -> dict[str, list[int]]:
    """Sum each event over the instructions of each JIT function (others: '(not JIT)').

    Callgrind's format with --dump-instr: a cost line is "address line events..." where the
    address is absolute (0x...) or relative to the last (+n, -n, * for the same), trailing
    zero events left out; the line after a ``calls=`` line is a call's inclusive cost."""
    starts, rows = read_table(table)
    names = [r[2] for r in rows]
    sums: dict[str, list[int]] = collections.defaultdict(lambda: [0] * len(EVENTS))
    events = None
    address = 0
    after_call = False
    with out.open() as lines:
        for line in lines:
            if line.startswith("events:"):
                events = line.split()[1:]
                continue
            if line.startswith("calls="):
                after_call = True
                continue
            if not line or line[0] not in "0+-*":
                continue
            parts = line.split()
            token = parts[0]
            if token.startswith("0x"):
                address = int(token, 16)
            elif token[0] == "+":
                address += int(token[1:])
            elif token[0] == "-":
                address -= int(token[1:])
            if after_call:
                after_call = False
                continue
            k = bisect.bisect_right(starts, address) - 1
            inside = k >= 0 and address < rows[k][0] + rows[k][1]
            row = sums[names[k] if inside else "(not JIT)"]
            for e, value in enumerate(parts[2:]):
                name = events[e] if events else None
                if name in EVENTS:
                    row[EVENTS.index(name)] += int(value)
    return sums


def per_step(args, rev: str, state: Path, folder: Path) -> tuple[dict[str, list[float]], str]:
    """Per-step counts by function: the run of ``--steps`` steps less the run of none."""
    none = costs_by_function(*run_child(args, rev, state, 0, folder)[:2])
    out, table, positions = run_child(args, rev, state, args.steps, folder)
    some = costs_by_function(out, table)
    result = {}
    for name in set(none) | set(some):
        a = none.get(name, [0] * len(EVENTS))
        b = some.get(name, [0] * len(EVENTS))
        result[name] = [(y - x) / args.steps for x, y in zip(a, b, strict=True)]
    return result, positions


def report(args, counts: dict[str, dict[str, list[float]]], positions: set[str]) -> None:
    what = "the paper preset" if args.preset else f"MN01-type scene, {args.convention} convention"
    print(f"{what}, from step {args.warm}: per step, over {args.steps} steps (valgrind callgrind)")
    for rev, by_function in counts.items():
        # (the interpreter's own work differs a little between the two runs of a version: its
        # share is printed apart, and left out of the compiled code's total)
        other = by_function.pop("(not JIT)", [0.0] * len(EVENTS))
        total = [sum(row[e] for row in by_function.values()) for e in range(len(EVENTS))]
        cells = ", ".join(f"{e} {v:,.0f}" for e, v in zip(EVENTS, total, strict=True))
        print(f"\n{rev}: compiled code {cells}; the rest of the process Ir {other[0]:,.0f}")
        ranked = sorted(by_function.items(), key=lambda item: -item[1][0])
        print(f"  {'Ir':>9} {'Bc':>9} {'Bcm':>9}")
        for name, row in ranked[: args.functions]:
            if abs(row[0]) >= 1:
                print("  " + " ".join(f"{v:9,.0f}" for v in row) + f"  {name}")
    print(
        "\npositions: the same in every process"
        if len(positions) == 1
        else f"\npositions: DIFFER ({len(positions)} different end states)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_scene_arguments(parser)
    parser.add_argument("--steps", type=int, default=5000, help="steps counted")
    parser.add_argument("--functions", type=int, default=8, help="functions listed per version")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--state", help=argparse.SUPPRESS)
    parser.add_argument("--functions-file", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.warm is None:
        args.warm = 10_000_000 if args.preset else 100_000
    if args.child:
        child(args)
        return 0
    if not args.rev:
        parser.error("give one or more --rev (a git revision, or 'tree' for the working tree)")
    if min(args.n, args.steps) < 1 or args.warm < 0 or args.functions < 0:
        parser.error("--n and --steps must be >= 1, --warm and --functions >= 0")
    if shutil.which("valgrind") is None:
        parser.error("needs valgrind on PATH (e.g. apt install valgrind)")
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        state = folder / "state.pickle"
        warm_state(args, state)
        for rev in args.rev:  # compiles what is not cached, outside valgrind
            run_child(args, rev, state, 0, folder, counted=False)
        counts, positions = {}, set()
        for rev in args.rev:
            counts[rev], hashed = per_step(args, rev, state, folder)
            positions.add(hashed)
    report(args, counts, positions)
    return 0


if __name__ == "__main__":
    sys.exit(main())
