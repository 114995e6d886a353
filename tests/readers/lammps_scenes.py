"""Small LAMMPS runs that write real dumps inside the tests (about a second each).

Each function runs the `lammps` wheel in this process (``granflow_engine_lammps.library``
loads its MPI library), writes ``dump custom`` files with every float at 17 significant digits
(``%.17g``, so a reader must give back LAMMPS's own doubles bit for bit) and returns what LAMMPS
itself reported: the atom count at every dump step and, for the last frame, the atoms' state
from LAMMPS's memory (``extract_atom``) at the end of every ``run``, sorted by id.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

COLUMNS = "id type x y z vx vy vz omegax omegay omegaz radius mass"
DUMP_EVERY = 100


def lammps_or_skip():
    from granflow_engine_lammps.library import LammpsUnavailableError, load_lammps

    try:
        return load_lammps()
    except LammpsUnavailableError as exc:
        pytest.skip(f"needs the LAMMPS wheel (pip install 'lammps[mpi]'): {exc}")


@dataclass
class LammpsRun:
    path: Path
    counts: dict[int, int] = field(default_factory=dict)  # dump step -> atoms LAMMPS had
    states: dict[int, dict[str, np.ndarray]] = field(default_factory=dict)  # step -> state
    sin_theta: float = 0.45
    length: float = 20.0


def _run(path: Path, commands: list[str | tuple[str, int]]) -> LammpsRun:
    """Run ``commands``; a tuple ``("run", steps)`` runs and records the atom count at every
    dump step of that run."""
    lmp = lammps_or_skip()(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    out = LammpsRun(path)
    step = 0
    try:
        for cmd in commands:
            if isinstance(cmd, tuple):
                _, n = cmd
                lmp.command(f"run {n}")
                # the atom count does not change inside these runs: every dump step has it
                first = step if step == 0 else step + DUMP_EVERY
                for s in range(first, step + n + 1, DUMP_EVERY):
                    out.counts[s] = int(lmp.get_natoms())
                step += n
                out.states[step] = _state(lmp)
            else:
                lmp.command(cmd)
    finally:
        lmp.close()
    return out


def _state(lmp) -> dict[str, np.ndarray]:
    n = int(lmp.get_natoms())
    if n == 0:
        return {}
    ids = np.asarray(lmp.numpy.extract_atom("id"))[:n].copy()
    order = np.argsort(ids)
    state = {"id": ids[order]}
    for name in ("x", "v", "omega", "radius", "rmass", "type"):
        state[name] = np.asarray(lmp.numpy.extract_atom(name))[:n][order].copy()
    return state


def _common(dimension: int, box: str, boundary: str) -> list[str]:
    return [
        "units lj",
        f"dimension {dimension}",
        "atom_style sphere",
        f"boundary {boundary}",
        "atom_modify map array",
        "comm_modify vel yes",
        f"region box block {box}",
        "create_box 2 box",
        # a soft Hooke contact (k_n = 2000, dt = t_c/25) keeps these short runs cheap
        "pair_style gran/hooke/history 2000 NULL 30 NULL 0.5 1",
        "pair_coeff * *",
        "neighbor 0.3 bin",
        "neigh_modify delay 0 every 1 check yes",
        "timestep 0.002",
    ]


def insertion_dump(path: Path) -> LammpsRun:
    """A 2D chute written from step 0, before any particle exists: three empty frames, then a
    base of 20 frozen disks (type 2) and 30 flowing disks (type 1) on a slope sin θ = 0.45, and
    after every atom is deleted two more empty frames. Periodic in x (L = 20), free top."""
    cmds = _common(2, "0 20 0 20 -0.5 0.5", "p f p")
    cmds += [
        "fix grav all gravity 1.0 vector 0.45 -0.893 0",
        "fix move all nve/sphere disc",
        "fix flat all enforce2d",
        f"dump d all custom {DUMP_EVERY} {path} {COLUMNS}",
        "dump_modify d sort id format float %.17g",
        ("run", 200),  # frames at steps 0, 100, 200: no atoms yet
    ]
    cmds += [f"create_atoms 2 single {i + 0.5} 0.5 0.0" for i in range(20)]
    cmds += [
        "region flow block 0 20 2 8 -0.5 0.5",
        "create_atoms 1 random 30 4321 flow overlap 1.0 maxtry 200",
        "set type 1 diameter 1.0",
        "set type 2 diameter 1.0",
        "set type 1 density/disc 1.2732395447351628",  # m = ρπr² = 1
        "set type 2 density/disc 1.2732395447351628",
        "group base type 2",
        "group flow type 1",
        "velocity flow create 1.0 8765 loop geom",
        "velocity flow set 2.0 NULL NULL sum yes",
        "fix freeze base freeze",
        ("run", 600),
        "delete_atoms group all",
        ("run", 200),  # two more empty frames
    ]
    return _run(path, cmds)


def quasi2d_dump(path: Path, jitter: float, seed: int = 99) -> LammpsRun:
    """A 3D chute one diameter wide (y in [0, 1], periodic), as MercuryDPM's Chute writes them:
    x down the slope, z normal to it (gravity 0.45, 0, -0.893), a frozen base of 20 disks at
    z = 0.5, 24 flowing spheres whose y is 0.5 plus a uniform jitter of ±``jitter`` diameters.
    ``fix setforce`` holds every y where it started (the slab is one diameter wide, so without it
    the tilted contacts push the grains apart along y), so the spread stays the jitter's."""
    rng = np.random.default_rng(seed)
    cmds = _common(3, "0 20 0 1 0 20", "p p f")
    cmds += [f"create_atoms 2 single {i + 0.5} 0.5 0.5" for i in range(20)]
    for k in range(24):
        x = 0.5 + (k % 12) * 1.6 + 0.3 * (k // 12)
        z = 2.0 + 1.5 * (k // 12)
        y = 0.5 + jitter * rng.uniform(-1.0, 1.0)
        cmds.append(f"create_atoms 1 single {x!r} {y!r} {z!r}")
    cmds += [
        "set group all diameter 1.0",
        "set group all density 1.909859317102744",  # m = ρ (4/3)πr³ = 1
        "group base type 2",
        "group flow type 1",
        "velocity flow set 1.5 0.0 0.0",
        "fix grav all gravity 1.0 vector 0.45 0.0 -0.893",
        "fix move all nve/sphere",
        "fix freeze base freeze",
        "fix slab flow setforce NULL 0.0 NULL",
        f"dump d all custom {DUMP_EVERY} {path} {COLUMNS}",
        "dump_modify d sort id format float %.17g",
        ("run", 2000),
    ]
    return _run(path, cmds)


def read_dump_plainly(path: Path) -> list[dict]:
    """A plain Python reading of a ``dump custom`` file (independent of granflow's parser):
    per frame, step, box and a dict column -> float array (``float(token)`` each)."""
    frames = []
    lines = path.read_text().splitlines()
    i = 0
    while i < len(lines):
        assert lines[i] == "ITEM: TIMESTEP", lines[i]
        step = int(lines[i + 1])
        n = int(lines[i + 3])
        bounds = [[float(v) for v in lines[i + 5 + k].split()] for k in range(3)]
        names = lines[i + 8].split()[2:]
        rows = [line.split() for line in lines[i + 9 : i + 9 + n]]
        cols = {
            name: np.array([float(r[j]) for r in rows], dtype=float) for j, name in enumerate(names)
        }
        frames.append({"step": step, "n": n, "bounds": bounds, "columns": cols})
        i += 9 + n
    return frames
