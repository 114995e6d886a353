"""Where a DEM step's time goes: each pass of the step timed alone on one state, in one process.

    .venv/bin/python benchmarks/dem_parts.py                       # MN01, N = 1000, per-pair
    .venv/bin/python benchmarks/dem_parts.py --convention lammps --warm 100000
    .venv/bin/python benchmarks/dem_parts.py --preset --warm 10000000    # the paper's steady flow

The scene (dem_ab.py's, or with ``--preset`` the paper preset of ``granflow reproduce``) runs
``--warm`` steps; then, on that state, the passes of a step are called over and over inside
compiled loops (so no Python call is timed): the kick pass, its kick-drift and spin-kick parts,
the boundary (base) pass (over every particle listed near the base at the state's last
list build; the loop visits only those of them kernel/admission.py admits, about half in
MN01's young flow), the screen of every particle alone (near the base? within reach of
the nearest disk?: what the pass did before it had the list), and the pair pass; and the whole
step loop (``Simulation.advance``) for comparison. The probes are compiled into a copy of the
kernel template with one more module (``PROBES``), so they call the same specialised, inlined
passes as the time loop. The passes run on a copy of the state; the kick's copy drifts with
zero forces (its time does not depend on where the disks are or on the forces' values), the
force passes add into scratch buffers.

Timed by this thread's CPU time, rounds alternating between the probes; the median round in
microseconds per call (per step), and per particle. A pass timed alone runs with its arrays in
cache. The base and pair probes read every listed particle and every list pair (their
displacement-clock readings all due, ``sample.due`` = inf), where the time loop reads only
those its readings call for (docs/dem.md; ~42 of ~426 pairs a step in MN01's young flow):
since the readings (twenty-second session) these two parts are the passes without them,
and the parts add up to more than the whole step.
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PROBES = '''"""Timing probes of benchmarks/dem_parts.py (not part of the engine)."""
import numpy as np
from numba import njit

from granflow_dem._flags import NUMBA_FLAGS

from .boundaries import external_forces, near_boundaries
from .kick import kick_drift, kick_pass, make_workspace, spin_kick
from .pairs import NO_END, pair_forces


@njit(**NUMBA_FLAGS)
def base(reps, arrays, bodies, params, forces, sample, visit):
    """The boundary pass over the particles listed near the base at the last list build
    (``sample.due`` inf: none passed over)."""
    n_listed = near_boundaries(arrays.x_build, bodies.radius, params, visit)
    acc = 0.0
    readings = (np.full(params.n_flow, -np.inf), np.empty(params.n_flow, np.int64))
    for _ in range(reps):
        t, _, _ = external_forces(
            arrays, bodies, params, forces, sample, 0, params.n_flow, visit, n_listed, readings
        )
        acc += t.elastic
    return acc


@njit(**NUMBA_FLAGS)
def base_screen(reps, arrays, bodies, params):
    """The base pass's tests of every particle (near the base? within reach of the nearest
    disk?), nothing else: the screen the pass ran before it had the list."""
    x = arrays.x
    rad = bodies.radius
    near_base = params.base_y + params.base_radius + 0.5 * params.skin
    inv_spacing = 1.0 / params.base_spacing
    count = 0
    for _ in range(reps):
        for i in range(params.n_flow):
            yi = x[i, 1]
            ri = rad[i]
            if yi - ri < near_base:
                dyb = yi - params.base_y
                screen_b = ri + params.base_radius
                if dyb < screen_b:
                    jn = np.floor((x[i, 0] - params.base_x0) * inv_spacing + 0.5)
                    dxn = x[i, 0] - (params.base_x0 + jn * params.base_spacing)
                    count += dxn * dxn + dyb * dyb < screen_b * screen_b
    return count


@njit(**NUMBA_FLAGS)
def pairs(reps, arrays, bodies, pairs, params, forces, sample):
    """The pair pass over every list pair (``sample.due`` inf: none passed over)."""
    acc = 0.0
    readings = (np.full(pairs.i.size, -np.inf), np.empty(pairs.i.size, np.int64))
    rows = (0, pairs.i.size)
    for _ in range(reps):
        t = pair_forces(arrays, bodies, pairs, params, forces, sample, rows, (0, NO_END), readings)
        acc += t.elastic
    return acc


@njit(**NUMBA_FLAGS)
def kick(reps, arrays, bodies, params, forces, span):
    work = make_workspace(arrays, bodies, params, span)
    f_kick = forces.f_old.reshape(-1)
    f_zero = forces.f_new.reshape(-1)
    top = np.int64(0)
    for _ in range(reps):
        t = kick_pass(work, arrays, bodies, forces, f_kick, f_zero, True, True, params)
        top = max(top, t)
    return top


@njit(**NUMBA_FLAGS)
def kick_drift_only(reps, arrays, bodies, params, forces, span):
    work = make_workspace(arrays, bodies, params, span)
    f_kick = forces.f_old.reshape(-1)
    f_zero = forces.f_new.reshape(-1)
    top = np.int64(0)
    for _ in range(reps):
        t = kick_drift(work, f_kick, f_zero, 0, work.n_components, False, params.dt)
        top = max(top, t)
    return top


@njit(**NUMBA_FLAGS)
def spin_only(reps, arrays, bodies, params, forces):
    for _ in range(reps):
        spin_kick(
            arrays.w, forces.tq_old, bodies.inv_I, forces.tq_new, 0, params.n_flow, True, params.dt
        )
    return 0
'''


def probes_for(sim, folder: Path):
    """The probes module compiled against ``sim``'s specialised kernel (a template copy)."""
    from granflow_dem.specialise import TEMPLATE, kernels_for

    template = folder / "kernel"
    shutil.copytree(TEMPLATE, template, ignore=shutil.ignore_patterns("__pycache__"))
    (template / "probes.py").write_text(PROBES)
    step = kernels_for(sim.flags, template=template)
    return importlib.import_module(step.__name__.rpartition(".")[0] + ".probes")


def main(argv: list[str] | None = None) -> int:
    sys.path.insert(0, str(Path(__file__).parent))
    from granflow_dem._layout import Forces, Sample
    from granflow_dem.config import SceneConfig
    from granflow_dem.simulation import Simulation
    from skin_ab import scene_data  # this folder

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=1000, help="flowing disks (L = 1.002 N)")
    parser.add_argument("--convention", choices=("per-pair", "lammps"), default="per-pair")
    parser.add_argument("--warm", type=int, default=100000, help="steps before timing")
    parser.add_argument("--reps", type=int, default=500, help="calls per round")
    parser.add_argument("--rounds", type=int, default=40)
    parser.add_argument("--preset", action="store_true", help="the paper preset instead")
    args = parser.parse_args(argv)

    sim = Simulation(SceneConfig.model_validate(scene_data(args)), seed=1)
    sim.advance(args.warm)
    if sim.flags.threads or not (sim.flags.base and sim.flags.contact):
        parser.error("the probes are written for the one-thread MN01 kernel (N <= 8192)")
    s = sim.state
    arrays = s.kernel_arrays()
    # the force passes' copy of the state, and the kick's own (which drifts)
    copy = arrays._replace(
        **{name: getattr(arrays, name).copy() for name in ("x", "v", "w", "base_j", "base_xi")}
    )
    moving = arrays._replace(**{name: getattr(arrays, name).copy() for name in ("x", "v", "w")})
    bodies, pairs, params = sim.bodies, s.pairs(), sim.params
    pairs = pairs._replace(xi=pairs.xi.copy())
    n = params.n_flow
    marks = np.zeros((2, (n + 63) // 64), np.uint64)
    scratch = Forces(
        arrays.f.copy(),
        arrays.tq.copy(),
        np.zeros_like(arrays.f),
        np.zeros_like(arrays.tq),
        marks[0],
        marks[1],
        None,
        0,
    )
    # the kick's forces: zero, so its disks drift at their speeds (a kick with the state's
    # forces, over and over, would speed them up and send them through the base)
    kick_f = scratch._replace(f_old=np.zeros_like(arrays.f), tq_old=np.zeros_like(arrays.tq))
    band = 0.5 * params.dt * float(np.sqrt(2.0) * np.abs(s.v[:n]).max()) * 2.0
    sample = Sample(0.5 * params.dt, params.dt, min(band, 0.5 * params.skin), 0.0, np.inf)
    visit = np.empty(n, np.int32)
    span = params.kick_block
    with tempfile.TemporaryDirectory() as tmp:
        p = probes_for(sim, Path(tmp))
        parts = {
            "whole step (advance)": lambda r: sim.advance(r),
            "kick pass": lambda r: p.kick(r, moving, bodies, params, kick_f, span),
            "  kick-drift loop": lambda r: p.kick_drift_only(
                r, moving, bodies, params, kick_f, span
            ),
            "  spin kick": lambda r: p.spin_only(r, moving, bodies, params, kick_f),
            "base pass": lambda r: p.base(r, copy, bodies, params, scratch, sample, visit),
            "  its screen alone": lambda r: p.base_screen(r, copy, bodies, params),
            "pair pass": lambda r: p.pairs(r, copy, bodies, pairs, params, scratch, sample),
        }
        for fn in parts.values():
            fn(2)
        times = np.zeros((args.rounds, len(parts)))
        for r in range(args.rounds):
            order = list(enumerate(parts.values()))
            for k, fn in order if r % 2 == 0 else reversed(order):
                t0 = time.thread_time()
                fn(args.reps)
                times[r, k] = (time.thread_time() - t0) / args.reps
    pairs_now = s.pair_i.size
    what = "the paper preset" if args.preset else f"MN01-type scene, {args.convention} convention"
    print(
        f"{what}, N = {n}, from step {args.warm} "
        f"({pairs_now} list pairs); median of {args.rounds} rounds of {args.reps} calls, "
        "thread CPU time"
    )
    print(f"{'part':>24} {'us per step':>12} {'ns per particle':>16}")
    for k, name in enumerate(parts):
        us = 1e6 * np.median(times[:, k])
        print(f"{name:>24} {us:12.2f} {1e3 * us / n:16.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
