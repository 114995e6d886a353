"""Benchmark: profiling a LAMMPS text dump (and a granflow H5MD run) on one core.

Side by side in one run, on the same generated file:
- ``granflow``: the ``lammps-dump`` reader (bulk numba parse of each ATOMS block) + profiling;
- ``loadtxt``: a plain reader that parses each frame's atom lines with ``numpy.loadtxt``, then
  the same profiling;
- ``h5md``: the same frames written as a granflow run file, read with the ``granflow`` reader.

Each variant runs in its own subprocess so its peak resident memory is its own. Usage:

    .venv/bin/python benchmarks/profile_lammps_dump.py [--mb 200] [--atoms 20000] [--keep DIR]

The dump uses LAMMPS's default ``%g`` number format; pass ``--precision 17`` for round-trip
output. Throughput is file megabytes (1e6 bytes) per second of wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

COLUMNS = "id type x y z vx vy vz omegaz radius mass"


def write_dump(path: Path, target_mb: float, n_atoms: int, precision: int) -> int:
    """A 2D chute-like dump: base of type 2 at y = 0, flowing atoms above; returns frames."""
    rng = np.random.default_rng(0)
    length = n_atoms // 10
    n_frames = 0
    fmt = f"%.{precision}g"
    with open(path, "w") as fh:
        while fh.tell() < target_mb * 1e6:
            n_flow = n_atoms - length
            y = np.r_[np.zeros(length), 0.5 + rng.exponential(2.2, n_flow)]
            x = np.r_[np.arange(length) + 0.5, rng.uniform(0, length, n_flow)]
            vx = np.r_[np.zeros(length), 2 + 0.8 * y[length:] + rng.normal(0, 1.4, n_flow)]
            vy = np.r_[np.zeros(length), rng.normal(0, 1.4, n_flow)]
            om = np.r_[np.zeros(length), rng.normal(-0.5, 1.0, n_flow)]
            ids = rng.permutation(n_atoms) + 1
            types = np.where(ids <= length, 2, 1)
            fh.write(f"ITEM: TIMESTEP\n{n_frames * 1000}\nITEM: NUMBER OF ATOMS\n{n_atoms}\n")
            fh.write(f"ITEM: BOX BOUNDS pp fm pp\n0 {length}\n-0.5 100\n-0.5 0.5\n")
            fh.write(f"ITEM: ATOMS {COLUMNS}\n")
            data = np.column_stack(
                [
                    ids,
                    types,
                    x,
                    y,
                    np.zeros(n_atoms),
                    vx,
                    vy,
                    np.zeros(n_atoms),
                    om,
                    np.full(n_atoms, 0.5),
                    np.ones(n_atoms),
                ]
            )
            np.savetxt(fh, data, fmt=["%d", "%d"] + [fmt] * 9)
            n_frames += 1
    return n_frames


def loadtxt_frames(path: Path):
    """The plain reader: Python for the header, numpy.loadtxt for each frame's atom lines."""
    from granflow.data import Box, Frame

    with open(path) as fh:
        while True:
            line = fh.readline()
            if not line:
                return
            assert line.startswith("ITEM: TIMESTEP")
            step = int(fh.readline())
            fh.readline()
            n = int(fh.readline())
            fh.readline()
            bounds = [list(map(float, fh.readline().split())) for _ in range(3)]
            names = fh.readline().split()[2:]
            lines = [fh.readline() for _ in range(n)]
            data = np.loadtxt(lines, ndmin=2)
            c = {name: data[:, i] for i, name in enumerate(names)}
            yield Frame(
                step=step,
                time=step * 1e-4,
                position=np.column_stack([c["x"], c["y"]]),
                velocity=np.column_stack([c["vx"], c["vy"]]),
                diameter=2 * c["radius"],
                mass=c["mass"].copy(),
                fixed=c["type"] == 2,
                box=Box(
                    np.array([bounds[0][0], bounds[1][0]]), np.array([bounds[0][1], bounds[1][1]])
                ),
                omega=c["omegaz"].copy(),
            )


def write_run(dump: Path, run: Path) -> None:
    """The dump's frames as a granflow run file (H5MD layout of docs/architecture.md)."""
    import h5py
    from granflow_reader_lammps import LammpsDumpConfig, LammpsDumpReader

    frames = LammpsDumpReader().frames([dump], LammpsDumpConfig(base_types=[2], dt=1e-4))
    with h5py.File(run, "w") as f:
        f.create_group("h5md").attrs["version"] = np.array([1, 1])
        f["h5md"].create_group("creator").attrs["name"] = "granflow"
        g = f.create_group("particles/all")
        box = g.create_group("box")
        box.attrs["boundary"] = np.array([b"periodic", b"none"])
        els = {}
        for i, fr in enumerate(frames):
            order = np.argsort(fr.ids)  # a run file keeps particles in id order
            if i == 0:
                n = fr.n_particles
                box.create_dataset("edges", data=fr.box.length)
                box.create_dataset("lo", data=fr.box.lo)
                for name, shape in (("position", (n, 2)), ("velocity", (n, 2)), ("omega", (n,))):
                    el = g.create_group(name)
                    els[name] = (
                        el.create_dataset(
                            "value",
                            (0, *shape),
                            maxshape=(None, *shape),
                            chunks=(1, *shape),
                            dtype=float,
                        ),
                        el.create_dataset("step", (0,), maxshape=(None,), dtype=np.int64),
                        el.create_dataset("time", (0,), maxshape=(None,), dtype=float),
                    )
                g.create_dataset("diameter", data=fr.diameter[order])
                g.create_dataset("mass", data=fr.mass[order])
                g.create_dataset("fixed", data=fr.fixed[order].astype(np.uint8))
            for name, arr in (
                ("position", fr.position),
                ("velocity", fr.velocity),
                ("omega", fr.omega),
            ):
                value, step, t = els[name]
                for ds in (value, step, t):
                    ds.resize(i + 1, axis=0)
                value[i] = arr[order]
                step[i] = fr.step
                t[i] = fr.time
        f.create_group("parameters").attrs["sin_theta"] = 0.45


def run_variant(variant: str, path: Path) -> dict:
    """Runs in a subprocess: profile ``path`` one way, report time and peak memory."""
    import warnings

    from granflow.data import SceneMeta
    from granflow.profiling import ProfileSettings, ProfileWarning, profile_frames

    warnings.simplefilter("ignore", ProfileWarning)
    scene = SceneMeta(sin_theta=0.45)
    if variant == "granflow":
        from granflow_reader_lammps import LammpsDumpConfig, LammpsDumpReader

        # warm the numba kernel (cached on disk after the first run) outside the timing
        from granflow.reading import parse_block

        parse_block(b"1 2\n", 1, 2, np.arange(2), 2)
        frames = LammpsDumpReader().frames([path], LammpsDumpConfig(base_types=[2], dt=1e-4))
    elif variant == "loadtxt":
        frames = loadtxt_frames(path)
    else:
        from granflow_reader_h5md import GranflowRunConfig, GranflowRunReader

        frames = GranflowRunReader().frames([path], GranflowRunConfig())
    import scipy.special  # noqa: F401  (imported by the steadiness check; not timed)

    rss_imports = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    start = time.perf_counter()
    ps = profile_frames(frames, ProfileSettings(), scene)
    wall = time.perf_counter() - start
    return {
        "variant": variant,
        "seconds": wall,
        "mb_per_s": path.stat().st_size / 1e6 / wall,
        "frames": ps.n_frames,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "rss_after_imports_mb": rss_imports,
        "u_checksum": float(np.nansum(ps.fields["u"].mean)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mb", type=float, default=200.0, help="dump size, MB")
    ap.add_argument("--atoms", type=int, default=20000, help="atoms per frame")
    ap.add_argument("--precision", type=int, default=6, help="significant digits (%%g: 6)")
    ap.add_argument("--keep", type=Path, help="keep the generated files in this folder")
    ap.add_argument("--variant", help=argparse.SUPPRESS)
    ap.add_argument("--path", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.variant:  # child process
        print(json.dumps(run_variant(args.variant, args.path)))
        return
    folder = Path(args.keep or tempfile.mkdtemp(prefix="granflow-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    dump, run = folder / "bench.dump", folder / "bench.h5"
    n_frames = write_dump(dump, args.mb, args.atoms, args.precision)
    write_run(dump, run)
    print(
        f"dump: {dump.stat().st_size / 1e6:.0f} MB, {n_frames} frames of {args.atoms} atoms; "
        f"run file: {run.stat().st_size / 1e6:.0f} MB"
    )
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    results = {}
    for variant, path in (("granflow", dump), ("loadtxt", dump), ("h5md", run)):
        out = subprocess.run(
            [sys.executable, __file__, "--variant", variant, "--path", str(path)],
            check=True,
            capture_output=True,
            text=True,
            env=env,
        )
        results[variant] = json.loads(out.stdout.strip().splitlines()[-1])
    for r in results.values():
        print(
            f"{r['variant']:>9}: {r['seconds']:7.2f} s  {r['mb_per_s']:7.1f} MB/s  "
            f"peak RSS {r['peak_rss_mb']:6.0f} MB ({r['rss_after_imports_mb']:.0f} MB after "
            f"imports)  ({r['frames']} frames)"
        )
    a, b = results["granflow"], results["loadtxt"]
    same = abs(a["u_checksum"] - b["u_checksum"]) <= 1e-9 * abs(b["u_checksum"])
    print(f"speed-up over loadtxt: {b['seconds'] / a['seconds']:.2f}x; profiles agree: {same}")
    if not args.keep:
        dump.unlink()
        run.unlink()
        folder.rmdir()


if __name__ == "__main__":
    main()
