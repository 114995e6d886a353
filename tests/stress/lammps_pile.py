"""A frictional pile settled at rest on a bumpy slope by LAMMPS itself (the `lammps` wheel, in
this process), written as a real ``dump custom`` of the atoms and a real ``dump local`` of every
contact (docs/profiles.md), for the reader path of the contact stress."""

from __future__ import annotations

from pathlib import Path

import pytest

ATOMS = "id type x y vx vy omegaz radius mass"


def lammps_or_skip():
    from granflow_engine_lammps.library import LammpsUnavailableError, load_lammps

    try:
        return load_lammps()
    except LammpsUnavailableError as exc:
        pytest.skip(f"needs the LAMMPS wheel (pip install 'lammps[mpi]'): {exc}")


def settled_pile(
    folder: Path,
    *,
    sin_theta: float = 0.2,
    count: int = 80,
    length: int = 12,
    seed: int = 4321,
    k_n: float = 2e4,
    settle_steps: int = 120000,
):
    """(atom dump, pair dump): ``count`` disks (polydisperse 0.9–1.1) poured on a frozen row
    of ``length`` touching disks under gravity (sin θ, −cos θ), friction μ = 0.5, settled with a
    viscous drag that is then switched off; both dumps are written once, at the end."""
    lammps = lammps_or_skip()
    cos_theta = (1.0 - sin_theta**2) ** 0.5
    atoms, pairs = folder / "pile.dump", folder / "pile_pairs.dump"
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    commands = [
        "units lj", "dimension 2", "atom_style sphere", "boundary p f p",
        "atom_modify map array", "comm_modify vel yes",
        f"region box block 0 {length} -0.5 40 -0.5 0.5", "create_box 2 box",
        f"pair_style gran/hooke/history {k_n} NULL 50 NULL 0.5 1", "pair_coeff * *",
        "neighbor 0.3 bin", "neigh_modify delay 0 every 1 check yes", "timestep 0.0005",
    ]  # fmt: skip
    commands += [f"create_atoms 2 single {i + 0.5} 0.0 0.0" for i in range(length)]
    commands += [
        f"region flow block 0 {length} 1.2 14 -0.5 0.5",
        f"create_atoms 1 random {count} {seed} flow overlap 1.1 maxtry 500",
        "set type 2 diameter 1.0",
        f"variable d atom 0.9+0.2*random(0,1,{seed + 1})",
        "set type 1 diameter v_d",
        "set group all density/disc 1.2732395447351628",
        "group base type 2", "group flow type 1",
        f"fix grav all gravity 1.0 vector {sin_theta} {-cos_theta} 0",
        "fix move all nve/sphere disc", "fix flat all enforce2d", "fix freeze base freeze",
        "fix drag flow viscous 2.0",
        f"run {settle_steps}",
        "unfix drag",
        "run 10000",
        "compute pid all property/local patom1 patom2",
        "compute pf all pair/local fx fy p1 p2",
        f"dump d all custom 1 {atoms} {ATOMS}",
        "dump_modify d sort id format float %.17g",
        f"dump p all local 1 {pairs} c_pid[1] c_pid[2] c_pf[1] c_pf[2] c_pf[3] c_pf[4]",
        "dump_modify p format float %.17g colname 1 id1 colname 2 id2 colname 3 fx "
        "colname 4 fy colname 5 ftx colname 6 fty",
        "run 0",
    ]  # fmt: skip
    try:
        for c in commands:
            lmp.command(c)
    finally:
        lmp.close()
    return atoms, pairs
