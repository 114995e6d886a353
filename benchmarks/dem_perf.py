"""Where a DEM step's time goes, by compiled function: ``perf`` sampling with numba's names.

    .venv/bin/python benchmarks/dem_perf.py --preset --warm 10000000      # the paper's steady flow
    .venv/bin/python benchmarks/dem_perf.py --convention lammps --warm 100000
    .venv/bin/python benchmarks/dem_perf.py --preset --warm 10000000 --annotate kick_drift

The scene is run in this process (the same scenes as ``dem_ab.py``: MN01 at N = 1000 or the
paper preset, ``--contact-stress`` measuring it as the reproduction does). After the warm-up it
writes ``/tmp/perf-PID.map``, the file ``perf`` reads names of JIT code from: every function
of every numba dispatcher loaded, each one's size taken as the distance to the next one's
address (numba's cached code keeps no object file to read sizes from). Then it starts
``perf record -e cpu-clock`` on itself for ``--seconds`` while it steps, and prints the share
of the samples each function took (``perf report --sort sym``). ``--annotate NAME`` prints
the hottest instructions of the functions whose name contains NAME (their machine code read
from this process's memory, disassembled by ``objdump``).

Needs ``perf`` (linux-perf; a VM without hardware counters still samples ``cpu-clock``) and,
for ``--annotate``, ``objdump``. Not a test; the shares move with the machine's load less than
times do.
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import gc
import os
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from dem_ab import measure_contact_stress, paper_preset, scene  # this folder
from dem_revision import simulation_class


def loaded_functions() -> list[tuple[int, int, str]]:
    """(address, size, name) of every function numba has loaded in this process."""
    from numba.core.dispatcher import Dispatcher

    found: dict[int, str] = {}
    for dispatcher in [o for o in gc.get_objects() if isinstance(o, Dispatcher)]:
        for result in dispatcher.overloads.values():
            library = result.library
            module = getattr(library, "_shared_module", None) or getattr(
                library, "_final_module", None
            )
            if module is None:
                continue
            engine = library._codegen._engine
            for function in module.functions:
                if function.is_declaration:
                    continue
                address = engine.get_function_address(function.name)
                if address:
                    found[address] = function.name
    order = sorted(found)
    ends = order[1:] + [order[-1] + 0x4000] if order else []
    return [(a, min(end - a, 0x20000), found[a]) for a, end in zip(order, ends, strict=True)]


def short(name: str) -> str:
    """A numba mangled name as ``module.function`` (``kick.kick_drift``): the Itanium
    ``_ZN<len><part>...`` parts, the kernel package's name dropped."""
    if not name.startswith("_ZN"):
        return name
    parts, rest = [], name[3:]
    while rest[:1].isdigit():
        digits = len(rest) - len(rest.lstrip("0123456789"))
        length = int(rest[:digits])
        parts.append(rest[digits : digits + length])
        rest = rest[digits + length :]
    return ".".join(p for p in parts[-2:] if not p.startswith("granflow_dem_kernel_")) or name


def annotate(functions, samples: collections.Counter, pattern: str, top: int = 30) -> None:
    for address, size, name in functions:
        if pattern not in name:
            continue
        hits = {ip: c for ip, c in samples.items() if address <= ip < address + size}
        if not hits:
            continue
        with tempfile.NamedTemporaryFile(suffix=".bin", delete=False) as f:
            f.write(ctypes.string_at(address, size))
        listing = subprocess.run(
            ["objdump", "-D", "-b", "binary", "-mi386:x86-64", f"--adjust-vma={address:#x}",
             f.name],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        os.unlink(f.name)
        text = {}
        for line in listing.splitlines():
            head, _, rest = line.strip().partition(":")
            try:
                text[int(head, 16)] = rest.strip()
            except ValueError:
                continue
        print(f"\n{short(name)}: {sum(hits.values())} samples; the hottest instructions")
        for ip, c in sorted(hits.items(), key=lambda kv: -kv[1])[:top]:
            print(f"{c:6d}  {ip:x}  {text.get(ip, '?')[:100]}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--convention", choices=("per-pair", "lammps"), default="per-pair")
    parser.add_argument("--preset", action="store_true", help="the paper preset instead")
    parser.add_argument("--contact-stress", action="store_true",
                        help="measure the contact stress, integrated every 50 steps")  # fmt: skip
    parser.add_argument("--warm", type=int, default=100000)
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--annotate", action="append", default=[])
    args = parser.parse_args(argv)

    simulation, config = simulation_class(None)
    data = paper_preset() if args.preset else scene(args.n, args.convention)
    sim = simulation(config.model_validate(data), seed=1, source="dem_perf.py")
    if args.contact_stress:
        measure_contact_stress(sim, 50)
    sim.advance(args.warm)
    functions = loaded_functions()
    with open(f"/tmp/perf-{os.getpid()}.map", "w") as f:
        for address, size, name in functions:
            f.write(f"{address:x} {size:x} {short(name)}\n")
    data_file = Path(tempfile.mkdtemp()) / "perf.data"
    done = threading.Event()

    def step() -> None:
        while not done.is_set():
            sim.advance(20000)

    worker = threading.Thread(target=step)  # the kernel releases the GIL (nogil)
    worker.start()
    try:
        subprocess.run(
            ["perf", "record", "-q", "-e", "cpu-clock", "-t", str(worker.native_id), "-o",
             str(data_file), "--", "sleep", str(args.seconds)],
            check=True, capture_output=True,
        )  # fmt: skip
    finally:
        done.set()
        worker.join()
    report = subprocess.run(
        ["perf", "report", "-i", str(data_file), "--sort", "sym", "--stdio"],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    what = "the paper preset" if args.preset else f"MN01, {args.convention} convention"
    print(f"{what}, N = {sim.n_flow}, from step {args.warm}: perf cpu-clock samples by function")
    for line in report.splitlines():
        share = line.strip().split("%")[0]
        if line and not line.startswith("#") and float(share or 0) >= 0.1:
            print(line)
    if args.annotate:
        script = subprocess.run(
            ["perf", "script", "-i", str(data_file), "-F", "ip"],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        samples = collections.Counter(int(line, 16) for line in script.split())
        for pattern in args.annotate:
            annotate(functions, samples, pattern)
    return 0


if __name__ == "__main__":
    sys.exit(main())
