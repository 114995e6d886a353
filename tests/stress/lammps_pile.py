"""Disks on a bumpy slope run by LAMMPS itself (the `lammps` wheel, in this process), written as
a real ``dump custom`` of the atoms and a real ``dump local`` of every contact
(docs/profiles.md), for the reader path of the contact stress: a frictional pile settled at
rest, and a steady dense flow sampled over a window."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

ATOMS = "id type x y vx vy omegaz radius mass"


def lammps_or_skip():
    from granflow_engine_lammps.library import LammpsUnavailableError, load_lammps

    try:
        return load_lammps()
    except LammpsUnavailableError as exc:
        pytest.skip(f"needs the LAMMPS wheel (pip install 'lammps[mpi]'): {exc}")


def _slope(length, base_d, k_n, gamma_n, dt, sin_theta, count, seed, pour, box_y):
    """The commands up to the first run, in a box spanning ``box_y``: a frozen row of touching
    base disks of diameter ``base_d`` (centres at y = 0), ``count`` disks of diameter 0.9–1.1
    poured at random in the band ``pour``, gravity along (sin θ, −cos θ), friction μ = 0.5."""
    cos_theta = math.sqrt(1.0 - sin_theta**2)
    n_base = int(round(length / base_d))
    commands = [
        "units lj", "dimension 2", "atom_style sphere", "boundary p f p",
        "atom_modify map array", "comm_modify vel yes",
        f"region box block 0 {length} {box_y[0]} {box_y[1]} -0.5 0.5", "create_box 2 box",
        f"pair_style gran/hooke/history {k_n} NULL {gamma_n} NULL 0.5 1", "pair_coeff * *",
        "neighbor 0.3 bin", "neigh_modify delay 0 every 1 check yes", f"timestep {dt}",
    ]  # fmt: skip
    commands += [f"create_atoms 2 single {(i + 0.5) * base_d} 0.0 0.0" for i in range(n_base)]
    return commands + [
        f"region flow block 0 {length} {pour[0]} {pour[1]} -0.5 0.5",
        f"create_atoms 1 random {count} {seed} flow overlap 1.1 maxtry 500",
        f"set type 2 diameter {base_d}",
        f"variable d atom 0.9+0.2*random(0,1,{seed + 1})",
        "set type 1 diameter v_d",
        "set group all density/disc 1.2732395447351628",
        "group base type 2", "group flow type 1",
        f"fix grav all gravity 1.0 vector {sin_theta} {-cos_theta} 0",
        "fix move all nve/sphere disc", "fix flat all enforce2d", "fix freeze base freeze",
    ]  # fmt: skip


def _dumps(atoms: Path, pairs: Path, every: int) -> list[str]:
    return [
        "compute pid all property/local patom1 patom2",
        "compute pf all pair/local fx fy p1 p2",
        f"dump d all custom {every} {atoms} {ATOMS}",
        "dump_modify d sort id format float %.17g",
        f"dump p all local {every} {pairs} c_pid[1] c_pid[2] c_pf[1] c_pf[2] c_pf[3] c_pf[4]",
        "dump_modify p format float %.17g colname 1 id1 colname 2 id2 colname 3 fx "
        "colname 4 fy colname 5 ftx colname 6 fty",
    ]


def _run(commands: list[str]) -> None:
    lmp = lammps_or_skip()(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    try:
        for c in commands:
            lmp.command(c)
    finally:
        lmp.close()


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
    atoms, pairs = folder / "pile.dump", folder / "pile_pairs.dump"
    commands = _slope(length, 1.0, k_n, 50, 5e-4, sin_theta, count, seed, (1.2, 14), (-0.5, 40))
    _run([
        *commands, "fix drag flow viscous 2.0", f"run {settle_steps}", "unfix drag",
        "run 10000", *_dumps(atoms, pairs, 1), "run 0",
    ])  # fmt: skip
    return atoms, pairs


def flowing_slope(
    folder: Path,
    *,
    sin_theta: float,
    count: int,
    length: int = 20,
    base_diameter: float = 1.0,
    e_n: float = 0.7,
    seed: int = 7,
    k_n: float = 2e4,
    dt: float = 0.0005,
    t_settle: float = 300.0,
    t_sample: float = 1000.0,
    every: float = 1.0,
):
    """(atom dump, pair dump) of a dense flow down a bumpy slope: ``count`` disks (0.9–1.1)
    poured on ``length / base_diameter`` frozen touching base disks, run ``t_settle`` to a
    steady state, then dumped every ``every`` τ over ``t_sample``. The normal damping gives
    restitution ``e_n`` to a pair of unit masses (m_eff = 1/2)."""
    ln = math.log(e_n)
    gamma_n = -2.0 * ln * math.sqrt(k_n / 0.5) / math.sqrt(math.pi**2 + ln**2)
    atoms, pairs = folder / "flow.dump", folder / "flow_pairs.dump"
    pour = (0.5 * base_diameter + 0.7, 60.0)
    box_y = (-base_diameter, 80.0)
    commands = _slope(length, base_diameter, k_n, gamma_n, dt, sin_theta, count, seed, pour, box_y)
    _run([
        *commands, f"run {int(round(t_settle / dt))}",
        *_dumps(atoms, pairs, int(round(every / dt))), f"run {int(round(t_sample / dt))}",
    ])  # fmt: skip
    return atoms, pairs
