"""From a validated scene to LAMMPS: the initial particles, the data file and the input script.

The initial state comes from the core's scene placement (granflow.placement) with the same seed
and in the same order as every engine (regular base, then random or file particles), so one
scene and seed start the dem engine and LAMMPS from the same particles. Contact numbers (k_n,
k_t, damping, dt = t_c / n_c) come from :func:`granflow.contact.contact_numbers`, so both
engines step with the same dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from granflow.contact import ContactNumbers, contact_numbers
from granflow.data import Box, SceneMeta
from granflow.placement import check_overlaps, file_particles, random_particles, regular_base
from granflow.scene import disk_mass
from granflow_engine_lammps.config import LammpsConfig

FLOW_TYPE, FIXED_TYPE = 1, 2
DATA_FILE, INPUT_FILE, LOG_FILE = "granflow.data", "in.granflow", "log.lammps"
FRAMES_DUMP, SAMPLES_DUMP, OBSERVABLES_FILE = "frames.dump", "samples.dump", "observables.txt"
#: columns of both dumps; the lammps-dump reader reads them back
DUMP_COLUMNS = "id type x y vx vy omegaz diameter mass"


def lammps_gamma_n(e_n: float, k_n: float, m_eff: float) -> float:
    """gran/hooke/history's gamma_n (1/time; its dashpot force is m_eff gamma_n d(delta)/dt)
    giving restitution ``e_n`` to a pair of effective mass ``m_eff`` (docs/lammps-engine.md)."""
    if e_n >= 1.0:
        return 0.0
    ln_e = math.log(e_n)
    return -2.0 * ln_e * math.sqrt(k_n / m_eff) / math.sqrt(math.pi**2 + ln_e**2)


@dataclass
class LammpsScene:
    """Every particle in LAMMPS order (flowing, fixed from a file, regular base), with the
    granflow id of each, and the contact numbers."""

    config: LammpsConfig
    seed: int
    position: np.ndarray  # (N, 2)
    velocity: np.ndarray  # (N, 2)
    omega: np.ndarray  # (N,)
    diameter: np.ndarray  # (N,)
    fixed: np.ndarray  # (N,) bool
    ids: np.ndarray  # granflow ids, as the dem engine numbers them
    n_flow: int
    numbers: ContactNumbers
    base_y: float | None

    @classmethod
    def build(cls, config: LammpsConfig, seed: int, source: str = "engine") -> LammpsScene:
        cfg = config
        rng = np.random.default_rng(seed)
        base = regular_base(cfg, source) if cfg.has("bumpy_base") else None
        parts = (
            file_particles(cfg, source)
            if cfg.particles.source == "file"
            else random_particles(cfg, rng, source)
        )
        n_parts = parts.x.shape[0]
        if cfg.particles.source == "file" and cfg.particles.initial_overlap == "error":
            check_overlaps(
                parts.x, parts.diameter, parts.n_flow, cfg.domain.length, True, cfg.particles.file
            )
        base_x = base.positions() if base is not None else np.zeros((0, 2))
        n_base = base_x.shape[0]
        position = np.concatenate([parts.x, base_x])
        position[:, 0] = np.mod(position[:, 0], cfg.domain.length)
        diameter = np.concatenate([parts.diameter, np.full(n_base, base.diameter if base else 1)])
        mass = disk_mass(diameter, cfg.particles.density)
        m_min = float(mass[: parts.n_flow].min()) if parts.n_flow else 1.0
        numbers = contact_numbers(
            cfg, m_min, has_fixed=position.shape[0] > parts.n_flow, source=source
        )
        fixed = np.arange(position.shape[0]) >= parts.n_flow
        velocity = np.concatenate([parts.v, np.zeros((n_base, 2))])
        velocity[fixed] = 0.0
        omega = np.concatenate([parts.omega, np.zeros(n_base)])
        omega[fixed] = 0.0
        if not cfg.has("rotation"):
            omega[:] = 0.0
        ids = np.concatenate([parts.ids, n_parts + np.arange(n_base)]).astype(np.int64)
        return cls(
            cfg,
            seed,
            position,
            velocity,
            omega,
            diameter,
            fixed,
            ids,
            parts.n_flow,
            numbers,
            base.y if base is not None else None,
        )

    # ------------------------------------------------------------------ derived numbers
    @property
    def dt(self) -> float:
        return self.numbers.dt

    @property
    def mass(self) -> np.ndarray:
        return disk_mass(self.diameter, self.config.particles.density)

    @property
    def n_total(self) -> int:
        return int(self.diameter.size)

    def box(self) -> Box:
        """The granflow box, as the dem engine writes it (no lid: open at the top)."""
        by = self.base_y if self.base_y is not None else 0.0
        lo = np.array([0.0, min(0.0, by - 1.0)])
        return Box(lo=lo, hi=np.array([self.config.domain.length, np.inf]), periodic=(True, False))

    def scene_meta(self) -> SceneMeta:
        return self.config.scene_meta()

    @property
    def base_top(self) -> float:
        """Top of the regular base's disks (NaN without a base)."""
        if self.base_y is None:
            return float("nan")
        return self.base_y + self.config.base.diameter / 2

    def gamma_n(self) -> float:
        """gran/hooke/history's single gamma_n: the dem 'lammps' convention's rate."""
        return self.numbers.gamma_coef  # gamma_n = coef * m_eff: coef is LAMMPS's gamma_n

    # ------------------------------------------------------------------ LAMMPS text
    def pair_commands(self) -> list[str]:
        c = self.config.contact
        n = self.numbers
        friction = self.config.has("tangential_friction")
        mu = n.mu if friction else 0.0
        k_t = n.k_t if friction else 0.0
        limit = " limit_damping" if c.clip_normal_force else ""
        if self.config.pair_style == "gran/hooke/history":
            gamma_n = self.gamma_n()
            gamma_t = n.gamma_t_ratio * gamma_n if friction else 0.0
            dampflag = 1 if gamma_t > 0 else 0
            return [
                f"pair_style gran/hooke/history {n.k_n:.17g} {k_t:.17g} {gamma_n:.17g} "
                f"{gamma_t:.17g} {mu:.17g} {dampflag}{limit}",
                "pair_coeff * *",
            ]
        x_gamma_t = n.gamma_t_ratio if friction else 0.0
        return [
            "pair_style granular",
            f"pair_coeff * * hooke {n.k_n:.17g} {c.e_n:.17g} tangential linear_history "
            f"{k_t:.17g} {x_gamma_t:.17g} {mu:.17g} damping coeff_restitution{limit}",
        ]

    def describe_contacts(self) -> str:
        c = self.config.contact
        clip = "F_n clipped at 0 (limit_damping)" if c.clip_normal_force else "F_n not clipped"
        if self.config.pair_style == "gran/hooke/history":
            return (
                f"gran/hooke/history: one gamma_n = {self.gamma_n():.6g}/tau for every pair "
                f"(e_n per pair type: {self._restitutions()}), {clip}, friction capped with "
                "mu |F_n|"
            )
        return (
            f"granular hooke + damping coeff_restitution: e_n = {c.e_n:g} for every pair type, "
            f"{clip}, friction capped with mu |F_n|"
        )

    def _restitutions(self) -> str:
        return ", ".join(f"{k} {v['e_n']:.3f}" for k, v in self.numbers.pair_types.items())

    def write_data(self, path: Path) -> None:
        """``atom_style sphere`` data file. Its density column is a placeholder: read_data
        computes mass from a sphere's volume even in 2D, so the input sets the masses with
        ``set ... density/disc`` (mass = density * pi r^2, as the dem engine)."""
        cfg = self.config
        y_lo = self.lammps_y_lo()
        y_hi = float(np.max(self.position[:, 1] + self.diameter / 2)) + 1.0
        types = np.where(self.fixed, FIXED_TYPE, FLOW_TYPE)
        lines = [
            "LAMMPS data file written by granflow (engine lammps)",
            "",
            f"{self.n_total} atoms",
            "2 atom types",
            "",
            f"0 {cfg.domain.length:.17g} xlo xhi",
            f"{y_lo:.17g} {y_hi:.17g} ylo yhi",
            "-0.5 0.5 zlo zhi",
            "",
            "Atoms # sphere",
            "",
        ]
        x, v = self.position, self.velocity
        for i in range(self.n_total):
            lines.append(
                f"{i + 1} {types[i]} {self.diameter[i]:.17g} 1 {x[i, 0]:.17g} {x[i, 1]:.17g} 0"
            )
        lines += ["", "Velocities", ""]
        for i in range(self.n_total):
            lines.append(f"{i + 1} {v[i, 0]:.17g} {v[i, 1]:.17g} 0 0 0 {self.omega[i]:.17g}")
        path.write_text("\n".join(lines) + "\n")

    def lammps_y_lo(self) -> float:
        """The fixed lower box face: below every particle (an atom crossing it is lost)."""
        return float(np.min(self.position[:, 1] - self.diameter / 2)) - 1.0

    def setup_commands(
        self, *, frame_every: int, sample_every: int, observable_every: int, folder: str = ""
    ) -> list[str]:
        """Everything before ``run`` of a run in one piece: :meth:`scene_commands`, then the
        dumps and the observables table that granflow reads back when LAMMPS is done."""
        lines = self.scene_commands(folder=folder)
        lines += [
            f"fix observables flow ave/time {observable_every} 1 {observable_every} c_ke "
            f"v_erot v_pe v_contacts file {folder}{OBSERVABLES_FILE} format ' %.17g'",
            f"thermo {max(1, observable_every)}",
        ]
        for name, every in ((FRAMES_DUMP, frame_every), (SAMPLES_DUMP, sample_every)):
            if every:
                tag = name.split(".")[0]
                lines += [
                    f"dump {tag} all custom {every} {folder}{name} {DUMP_COLUMNS}",
                    f"dump_modify {tag} sort id format float %.17g",
                ]
        return lines

    def scene_commands(self, *, folder: str = "") -> list[str]:
        """The scene in LAMMPS: box, atoms, contacts, integration, gravity, the computes of
        granflow's observables and the max_speed guard (no outputs).

        ``folder`` prefixes the file names (the Python path runs with absolute names; the
        stand-alone input names them relative to itself)."""
        cfg = self.config
        g = cfg.gravity
        ranks = cfg.mpi_ranks
        lines = [
            "units lj",
            "dimension 2",
            "atom_style sphere",
            "boundary p fm p  # periodic x; fixed face under the base; free surface on top",
            "comm_modify vel yes",
        ]
        if ranks > 1:
            lines.append(f"processors {ranks} 1 1  # a long thin chute: split along x")
        lines += [
            f"read_data {folder}{DATA_FILE}",
            f"set type {FLOW_TYPE} density/disc {cfg.particles.density:.17g}",
            f"set type {FIXED_TYPE} density/disc {cfg.particles.density:.17g}",
            f"group flow type {FLOW_TYPE}",
            f"group fixed type {FIXED_TYPE}",
            *self.pair_commands(),
            f"neighbor {cfg.numerics.skin:.17g} bin",
            "neigh_modify delay 0 every 1 check yes",
            f"neigh_modify exclude type {FIXED_TYPE} {FIXED_TYPE}  # fixed disks never move",
            f"timestep {self.dt:.17g}",
        ]
        if cfg.has("rotation"):
            lines.append("fix integrate flow nve/sphere disc  # I = m d^2 / 8")
        else:
            lines.append("fix integrate flow nve  # no rotation effect: spins stay 0")
        if self.fixed.any():
            lines.append("fix freeze fixed freeze  # contacts with fixed disks: m_eff = m")
        if cfg.has("gravity"):
            lines.append(f"fix gravity flow gravity {g.g:.17g} vector {g.sin:.17g} {-g.cos:.17g} 0")
        lines += [
            "fix plane flow enforce2d",
            # observables: energies as granflow defines them, contacts with either partner
            "compute ke flow ke",
            "compute spin flow property/atom omegaz radius xu",
            "variable erot_atom atom 0.5*0.5*mass*c_spin[2]^2*c_spin[1]^2  # I = m r^2 / 2",
            "compute erot flow reduce sum v_erot_atom",
            f"variable pe_atom atom -mass*(({self.gx:.17g})*c_spin[3]+({self.gy:.17g})*y)",
            "compute pe flow reduce sum v_pe_atom",
            "compute cflow flow contact/atom flow",
            "compute cfixed fixed contact/atom flow",
            "compute nflow flow reduce sum c_cflow",
            "compute nfixed fixed reduce sum c_cfixed",
            "variable erot equal c_erot",
            "variable pe equal c_pe",
            "variable contacts equal 0.5*c_nflow+c_nfixed",
            # the dem engine's max_speed guard
            "variable speed atom sqrt(vx*vx+vy*vy)",
            "compute vmax flow reduce max v_speed",
            "variable vmax equal c_vmax",
            f"fix halt flow halt 10 v_vmax > {cfg.numerics.max_speed:.17g} error hard",
            "thermo_style custom step atoms c_ke v_contacts",
            "thermo_modify lost error norm no",
        ]
        return lines

    @property
    def gx(self) -> float:
        return self.config.gravity.g * self.config.gravity.sin if self.config.has("gravity") else 0

    @property
    def gy(self) -> float:
        return -self.config.gravity.g * self.config.gravity.cos if self.config.has("gravity") else 0

    def write_input(self, path: Path, setup: list[str], end_step: int) -> None:
        """The whole run as one stand-alone input (``lmp -in in.granflow`` in its folder)."""
        head = [
            "# granflow scene run by the lammps engine",
            f"# contacts: {self.describe_contacts()}",
            f"# dt = t_c/{self.numbers.steps_per_contact:.4g} = {self.dt:.10g}; seed {self.seed}",
        ]
        path.write_text("\n".join([*head, *setup, f"run {end_step}"]) + "\n")
