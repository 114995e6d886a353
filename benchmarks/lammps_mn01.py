"""The MN01 chute in LAMMPS: write the input, run it on one thread, profile its dumps.

LAMMPS is the peer granflow is measured against, never a runtime requirement of granflow:
this module needs the optional wheel (``.venv/bin/pip install "lammps[mpi]"``) and is used by
``benchmarks/dem_vs_lammps.py``. As a script it runs the scene and prints LAMMPS's steps/s, its
timing breakdown and the layer profiles:

    .venv/bin/python benchmarks/lammps_mn01.py          # t = 0 .. 60, profiles over 30 .. 60
    .venv/bin/python benchmarks/lammps_mn01.py --convention granular --t-end 100 --window 50 100
    .venv/bin/python benchmarks/lammps_mn01.py --write-only run/   # in.mn01 + mn01.data only

The scene (docs/mn01-calibration.md, with its silent choices): 2D disks σ = 1, m = 1, I = mσ²/8
(``fix nve/sphere disc``, ``fix enforce2d``); sin θ = 0.45 with gravity along the slope frame
(``fix gravity 1.0 vector sinθ -cosθ 0``); periodic in x with L = 1002; a base of 1002 touching
disks under ``fix freeze`` (so base contacts have m_eff = m; base-base pairs are excluded from
the neighbour list); a free surface (``boundary p fm p``:
the top of the box shrink-wraps around whatever flies high); N = 1000 flowing disks;
k_n = 2×10⁵, k_t = 2k_n/7, μ = 0.5, dt = t_c/50 with t_c the flow–flow contact time.

Two contact conventions (docs/dem.md "Physics"), chosen with ``--convention``:

``gran/hooke/history`` (default)
    ``pair_style gran/hooke/history k_n k_t γ_n γ_t μ dampflag``. One γ_n (1/time; the dashpot
    force is m_eff γ_n δ̇) for every pair, set so that flow–flow e_n = 0.70; with ``fix freeze``
    the flow–base pair has m_eff = m and e_n = 0.60. The tangential dashpot is m_eff γ_t v_t,
    γ_t = ``--gamma-t-ratio`` × γ_n: 0 by default (dampflag 0), as granflow's MN01 scene;
    LAMMPS's own default would be γ_n/2. F_n is not clipped at zero; friction is capped with
    μ|F_n|.
``granular``
    ``pair_style granular`` with ``hooke k_n e_n``, ``damping coeff_restitution`` and
    ``tangential linear_history k_t x_γt μ``: the damping is computed per pair from that pair's
    m_eff, so flow–flow and flow–base both have e_n = 0.70 (granflow's default convention). The
    tangential dashpot is x_γt times the pair's normal damping, x_γt = ``--gamma-t-ratio``.
    F_n is not clipped; friction is capped with μ|F_n|.

Profiles (the paper's convention): layers 1σ wide parallel to the slope, y = 0 one diameter
above the tops of the base disks; number density n per unit area, mean velocity u (down the
slope), mean spin ω and the 2D temperature T = m⟨|v − ū|²⟩/2 about the layer's mean velocity
over the window (LAMMPS's own ``fix ave/chunk temp`` does not subtract it); errors from block
averages over the window; the density scale height h from a straight-line fit of ln n over
0.5 ≤ y ≤ 5.5, weighted by the particle count of each layer.
"""

from __future__ import annotations

import argparse
import contextlib
import gzip
import math
import os
import re
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from granflow_engine_lammps.script import lammps_gamma_n

CONVENTIONS = ("gran/hooke/history", "granular")


# --------------------------------------------------------------------------- loading LAMMPS


def load_lammps():
    """Return the ``lammps`` class (granflow_engine_lammps.load_lammps: it preloads the
    ``libmpi.so.12`` of the ``mpich`` wheel, which the PyPI ``liblammps`` links to, and sets
    OMP_NUM_THREADS=1 unless the caller set it); a missing wheel stops the script with the
    install hint.
    """
    from granflow_engine_lammps.library import LammpsUnavailableError
    from granflow_engine_lammps.library import load_lammps as load

    try:
        return load()
    except LammpsUnavailableError as err:  # the wheel is optional
        raise SystemExit(str(err)) from None


def lammps_version() -> str:
    """LAMMPS's version, e.g. ``'22 Jul 2025 (20250722)'``."""
    from granflow_engine_lammps.library import lammps_version as version

    load_lammps()
    return version()


# --------------------------------------------------------------------------- contact physics


def restitution(gamma_force: float, k_n: float, m_eff: float) -> float:
    """e_n of a linear spring-dashpot with force-form damping ``gamma_force`` (not clipped)."""
    b = gamma_force / (2.0 * m_eff)
    omega_sq = k_n / m_eff - b * b
    if omega_sq <= 0.0:
        return 0.0  # overdamped: no rebound
    return math.exp(-math.pi * b / math.sqrt(omega_sq))


def contact_time(e_n: float, k_n: float, m_eff: float) -> float:
    """Contact time π/ω of a pair with restitution ``e_n`` (docs/dem.md "Physics")."""
    ln_e = math.log(e_n)
    return math.pi * math.sqrt(m_eff / k_n) * math.sqrt(1.0 + (ln_e / math.pi) ** 2)


# --------------------------------------------------------------------------- the scene


@dataclass
class Scene:
    """The MN01 chute and its silent choices (docs/mn01-calibration.md), in units m, σ, τ."""

    n_flow: int = 1000
    length: float = 1002.0
    sin_theta: float = 0.45
    k_n: float = 2.0e5
    k_t_over_k_n: float = 2.0 / 7.0
    e_n: float = 0.7  # flow-flow restitution (and flow-base too under "granular")
    mu: float = 0.5
    # tangential dashpot / normal dashpot: 0 as granflow's MN01 scene and Silbert et al. 2001
    # (LAMMPS's gran/hooke/history default for a NULL gamma_t would be 1/2)
    gamma_t_over_gamma_n: float = 0.0
    base_spacing: float = 1.0  # centre-to-centre; 1.0 = touching disks of diameter 1
    base_diameter: float = 1.0
    n_c: int = 50  # dt = t_c / n_c, t_c the flow-flow contact time
    seed: int = 2002
    initial_temperature: float = 1.0  # Gaussian velocities about zero mean, T = m<|v|^2>/2
    # extra Gaussian velocity noise (std, sigma/tau) from another stream: the same initial
    # state to the eye, a different trajectory after a few collisions (a control run)
    perturbation: float = 0.0
    perturbation_stream: int = 1  # which noise: replicas of one scene use different streams
    convention: str = "gran/hooke/history"
    # LAMMPS's neighbour skin (``neighbor SKIN bin``), sigma: 0.2, a careful user's setting;
    # a numerical choice, not the physics (the trajectory does not depend on it)
    neighbor_skin: float = 0.2

    def __post_init__(self) -> None:
        checks = [
            (self.n_flow >= 1, "n_flow must be >= 1"),
            (self.length > 0, "length must be > 0"),
            (0.0 < self.sin_theta < 1.0, "sin_theta must lie in (0, 1)"),
            (self.k_n > 0, "k_n must be > 0"),
            (self.k_t_over_k_n >= 0, "k_t_over_k_n must be >= 0"),
            (0.0 < self.e_n <= 1.0, "e_n must lie in (0, 1]"),
            (self.mu >= 0, "mu must be >= 0"),
            (self.gamma_t_over_gamma_n >= 0, "gamma_t_over_gamma_n must be >= 0"),
            (self.base_spacing > 0, "base_spacing must be > 0"),
            (self.base_diameter > 0, "base_diameter must be > 0"),
            (self.n_c >= 10, "n_c must be >= 10 (dt = t_c/n_c must resolve a contact)"),
            (self.initial_temperature >= 0, "initial_temperature must be >= 0"),
            (self.perturbation >= 0, "perturbation must be >= 0"),
            (self.convention in CONVENTIONS, f"convention must be one of {CONVENTIONS}"),
            (self.neighbor_skin > 0, "neighbor_skin must be > 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"Scene: {message} (got {asdict(self)})")
        n_base = self.n_base
        if abs(n_base * self.base_spacing - self.length) > 1e-9 * self.length:
            raise ValueError(
                f"Scene: base_spacing {self.base_spacing} does not tile length {self.length}: "
                f"choose a spacing L/k for an integer k (e.g. {self.length / n_base:.6g})"
            )
        if self.base_spacing > 2.0 * self.base_diameter:
            raise ValueError(
                "Scene: base_spacing > 2 base diameters lets flowing disks fall through"
            )

    @property
    def n_base(self) -> int:
        return max(1, round(self.length / self.base_spacing))

    @property
    def cos_theta(self) -> float:
        return math.sqrt(1.0 - self.sin_theta**2)

    @property
    def k_t(self) -> float:
        return self.k_t_over_k_n * self.k_n

    @property
    def gamma_n(self) -> float:
        """LAMMPS's γ_n for ``gran/hooke/history``: flow-flow pairs (m_eff = m/2) get e_n."""
        return lammps_gamma_n(self.e_n, self.k_n, 0.5) if self.e_n < 1.0 else 0.0

    @property
    def gamma_t(self) -> float:
        return self.gamma_t_over_gamma_n * self.gamma_n

    @property
    def dt(self) -> float:
        return contact_time(self.e_n, self.k_n, 0.5) / self.n_c

    @property
    def flow_base_e_n(self) -> float:
        """The flow-base restitution this convention gives (m_eff = m against a frozen disk)."""
        if self.convention == "granular":
            return self.e_n
        return restitution(self.gamma_n * 1.0, self.k_n, 1.0)

    @property
    def base_top(self) -> float:
        return 0.5 * self.base_diameter  # base centres sit at y = 0

    @property
    def profile_origin(self) -> float:
        """LAMMPS y of the profile origin: one flowing diameter above the base tops."""
        return self.base_top + 1.0

    def pair_commands(self) -> list[str]:
        if self.convention == "gran/hooke/history":
            dampflag = 1 if self.gamma_t > 0 else 0
            return [
                f"pair_style gran/hooke/history {self.k_n:.10g} {self.k_t:.10g} "
                f"{self.gamma_n:.10g} {self.gamma_t:.10g} {self.mu:.10g} {dampflag}",
                "pair_coeff * *",
            ]
        return [
            "pair_style granular",
            f"pair_coeff * * hooke {self.k_n:.10g} {self.e_n:.10g} "
            f"tangential linear_history {self.k_t:.10g} {self.gamma_t_over_gamma_n:.10g} "
            f"{self.mu:.10g} damping coeff_restitution",
        ]

    def describe_convention(self) -> str:
        if self.convention == "gran/hooke/history":
            return (
                f"LAMMPS gran/hooke/history: one gamma_n = {self.gamma_n:.6g}/tau for every pair "
                f"(flow-flow e_n = {self.e_n:.3f}, flow-base e_n = {self.flow_base_e_n:.3f} under "
                f"fix freeze), {self._tangential_damping()}, F_n not clipped, "
                "friction capped with mu|F_n|"
            )
        return (
            f"LAMMPS pair granular hooke + damping coeff_restitution: e_n = {self.e_n:.3f} for "
            f"every pair type (damping from each pair's m_eff), {self._tangential_damping()}, "
            "F_n not clipped, friction capped with mu|F_n|"
        )

    def _tangential_damping(self) -> str:
        if self.gamma_t_over_gamma_n == 0:
            return "no tangential dashpot"
        if self.convention == "gran/hooke/history":
            return f"tangential dashpot m_eff*{self.gamma_t:.6g}*v_t"
        return f"tangential dashpot {self.gamma_t_over_gamma_n:g} x normal damping"


@dataclass
class InitialState:
    """Every particle, base first: granflow's explicit-particle columns."""

    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    omega: np.ndarray
    diameter: np.ndarray
    fixed: np.ndarray  # bool

    def write_csv(self, path: str | os.PathLike) -> Path:
        """Write ``x,y,vx,vy,omega,diameter,fixed`` (granflow's explicit initial-state CSV)."""
        path = Path(path)
        table = np.column_stack(
            [self.x, self.y, self.vx, self.vy, self.omega, self.diameter, self.fixed.astype(int)]
        )
        header = "x,y,vx,vy,omega,diameter,fixed"
        fmt = ["%.17g"] * 6 + ["%d"]
        np.savetxt(path, table, delimiter=",", header=header, comments="", fmt=fmt)
        return path


def flow_particles_csv(scene: Scene, path: str | os.PathLike) -> Path:
    """The flowing particles of :func:`initial_state` as granflow's particle CSV (the base is
    granflow's regular base, configured to the same disks)."""
    s = initial_state(scene)
    flow = ~s.fixed
    subset = InitialState(
        s.x[flow], s.y[flow], s.vx[flow], s.vy[flow], s.omega[flow], s.diameter[flow], s.fixed[flow]
    )
    return subset.write_csv(path)


def initial_state(scene: Scene) -> InitialState:
    """Base disks touching at y = 0 and flowing disks on a jittered grid above them.

    A grid with 1.25σ spacing and ±0.1σ jitter cannot overlap (closest centres 1.05σ apart),
    so no rejection loop is needed; sites are drawn at random from the rows it takes. The
    velocities are Gaussian about zero mean with the scene's initial temperature; spins are 0.
    """
    rng = np.random.default_rng(scene.seed)
    n_base = scene.n_base
    base_x = (np.arange(n_base) + 0.5) * scene.base_spacing
    spacing, jitter = 1.25, 0.1
    n_cols = int(scene.length // spacing)
    if n_cols < 1:
        raise ValueError(f"Scene: length {scene.length} is shorter than one grid cell")
    n_rows = -(-scene.n_flow // n_cols)
    sites = rng.choice(n_rows * n_cols, size=scene.n_flow, replace=False)
    rows, cols = np.divmod(np.sort(sites), n_cols)
    pitch = scene.length / n_cols
    first_row = scene.base_top + 0.5 + 0.5 * spacing  # clear of the base tops by > jitter
    x = (cols + 0.5) * pitch + rng.uniform(-jitter, jitter, scene.n_flow)
    y = first_row + rows * spacing + rng.uniform(-jitter, jitter, scene.n_flow)
    v_scale = math.sqrt(scene.initial_temperature)  # per component: <v_x^2> = T/m in 2D
    vx = rng.normal(0.0, v_scale, scene.n_flow)
    vy = rng.normal(0.0, v_scale, scene.n_flow)
    vx -= vx.mean()
    vy -= vy.mean()
    if scene.perturbation > 0:
        noise = np.random.default_rng([scene.seed, scene.perturbation_stream]).normal(
            0.0, scene.perturbation, (2, vx.size)
        )
        vx += noise[0]
        vy += noise[1]
    n_all = n_base + scene.n_flow
    return InitialState(
        x=np.concatenate([base_x, np.mod(x, scene.length)]),
        y=np.concatenate([np.zeros(n_base), y]),
        vx=np.concatenate([np.zeros(n_base), vx]),
        vy=np.concatenate([np.zeros(n_base), vy]),
        omega=np.zeros(n_all),
        diameter=np.concatenate([np.full(n_base, scene.base_diameter), np.ones(scene.n_flow)]),
        fixed=np.concatenate([np.ones(n_base, bool), np.zeros(scene.n_flow, bool)]),
    )


# --------------------------------------------------------------------------- the LAMMPS input


@dataclass
class RunPlan:
    """How long to run and when to dump, in simulated time (τ)."""

    t_end: float = 60.0
    window: tuple[float, float] = (30.0, 60.0)  # profiles over window[0] <= t < window[1]
    dump_interval: float = 0.5

    def __post_init__(self) -> None:
        lo, hi = self.window
        if not (0.0 <= lo < hi <= self.t_end):
            raise ValueError(
                f"RunPlan: need 0 <= window start < window end <= t_end, got window "
                f"{self.window} and t_end {self.t_end}"
            )
        if self.dump_interval <= 0:
            raise ValueError(f"RunPlan: dump_interval must be > 0, got {self.dump_interval}")

    def steps(self, dt: float) -> tuple[int, int, int]:
        """(steps before the window, steps in it, steps between dumps)."""
        n_before = round(self.window[0] / dt)
        n_total = round(self.t_end / dt)
        every = max(1, round(self.dump_interval / dt))
        n_window = round((self.window[1] - self.window[0]) / dt)
        # the window ends before t_end when the user asked so; run the rest without dumps
        return n_before, min(n_window, n_total - n_before), every


def write_lammps_input(scene: Scene, plan: RunPlan, workdir: str | os.PathLike) -> Path:
    """Write ``mn01.data`` and ``in.mn01`` into ``workdir``; return the input's path.

    The input runs stand-alone too: ``cd workdir && lmp -in in.mn01``.
    """
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    state = initial_state(scene)
    n_all = state.x.size
    types = np.where(state.fixed, 2, 1)
    y_top = max(float(state.y.max()) + 2.0, 10.0)
    data = [
        "LAMMPS data file: granflow MN01 chute (benchmarks/lammps_mn01.py)",
        "",
        f"{n_all} atoms",
        "2 atom types",
        "",
        f"0 {scene.length:.17g} xlo xhi",
        f"{-0.5 * scene.base_diameter:.17g} {y_top:.17g} ylo yhi",
        "-0.5 0.5 zlo zhi",
        "",
        "Atoms # sphere",
        "",
    ]
    # columns: id type diameter density x y z; the mass is set exactly below with `set`
    for i in range(n_all):
        data.append(
            f"{i + 1} {types[i]} {state.diameter[i]:.17g} 1 {state.x[i]:.17g} {state.y[i]:.17g} 0"
        )
    data += ["", "Velocities", ""]
    for i in range(n_all):
        data.append(f"{i + 1} {state.vx[i]:.17g} {state.vy[i]:.17g} 0 0 0 {state.omega[i]:.17g}")
    (workdir / "mn01.data").write_text("\n".join(data) + "\n")

    n_before, n_window, every = plan.steps(scene.dt)
    n_after = round(plan.t_end / scene.dt) - n_before - n_window
    lines = [
        "# granflow MN01 chute, written by benchmarks/lammps_mn01.py",
        f"# contact convention: {scene.describe_convention()}",
        f"# dt = t_c/{scene.n_c} = {scene.dt:.10g}; t_end = {plan.t_end}; profiles over "
        f"{plan.window[0]} <= t < {plan.window[1]}",
        "units lj",
        "dimension 2",
        "atom_style sphere",
        "boundary p fm p  # periodic x; fixed bottom under the base; free surface on top",
        "comm_modify vel yes",
        "read_data mn01.data",
        "set type 1 mass 1.0",
        "set type 2 mass 1.0",
        "group flow type 1",
        "group base type 2",
        *scene.pair_commands(),
        f"neighbor {scene.neighbor_skin:g} bin",
        "neigh_modify delay 0 every 1 check yes",
        # base disks never move: no base-base pairs in the list (a careful user's setting)
        "neigh_modify exclude type 2 2",
        f"timestep {scene.dt:.17g}",
        "fix integrate flow nve/sphere disc  # I = m d^2/8",
        "fix base base freeze  # base contacts get m_eff = m",
        f"fix gravity flow gravity 1.0 vector {scene.sin_theta:.17g} {-scene.cos_theta:.17g} 0",
        "fix plane flow enforce2d  # the frozen base has no force or torque to project",
        "compute flow_ke flow ke",
        f"thermo {max(1, (n_before + n_window) // 10)}",
        "thermo_style custom step atoms c_flow_ke",
        "thermo_modify lost error norm no",
        f"run {n_before}",
        f"dump window flow custom {every} window.dump id type x y vx vy omegaz",
        "dump_modify window format float %.10g",
        f"run {n_window}",
        "undump window",
    ]
    if n_after > 0:
        lines.append(f"run {n_after}")
    (workdir / "in.mn01").write_text("\n".join(lines) + "\n")
    return workdir / "in.mn01"


# --------------------------------------------------------------------------- running it


@dataclass
class Timing:
    """What LAMMPS's log says about the loops it ran."""

    steps: int
    loop_seconds: float
    wall_seconds: float  # the whole Python call, setup included
    breakdown: dict[str, float] = field(default_factory=dict)  # section -> seconds (summed)
    neighbours_per_atom: float = float("nan")
    atoms: int = 0
    # CPU time of the calling thread over the whole lmp.file() call (setup included): on a
    # shared machine it measures LAMMPS's work where the wall clock measures the queue too
    cpu_seconds: float = float("nan")

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.loop_seconds

    @property
    def cpu_steps_per_second(self) -> float:
        return self.steps / self.cpu_seconds

    def percent(self, section: str) -> float:
        total = sum(self.breakdown.values())
        return 100.0 * self.breakdown.get(section, 0.0) / total if total else float("nan")


_LOOP = re.compile(r"^Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
_SECTION = re.compile(r"^(Pair|Neigh|Comm|Output|Modify|Other)\s*\|")
_NEIGHS = re.compile(r"^Ave neighs/atom = ([0-9.eE+-]+)")


def parse_log(text: str, wall_seconds: float) -> Timing:
    """Sum the ``Loop time`` lines and timing breakdowns of every run in a LAMMPS log."""
    steps, loop, atoms = 0, 0.0, 0
    breakdown: dict[str, float] = {}
    neighs = float("nan")
    for line in text.splitlines():
        if m := _LOOP.match(line):
            if int(m.group(2)) != 1:
                raise RuntimeError(f"expected a one-rank LAMMPS run, log says {line!r}")
            loop += float(m.group(1))
            steps += int(m.group(3))
            atoms = int(m.group(4))
        elif m := _SECTION.match(line):
            cells = [c.strip() for c in line.split("|")]
            # Section | min | avg | max | %varavg | %total ; "Other" has only avg
            avg = cells[2] if cells[2] else cells[1]
            breakdown[m.group(1)] = breakdown.get(m.group(1), 0.0) + float(avg)
        elif m := _NEIGHS.match(line):
            neighs = float(m.group(1))
    if steps == 0:
        raise RuntimeError("the LAMMPS log holds no completed run")
    return Timing(steps, loop, wall_seconds, breakdown, neighs, atoms)


def run_lammps(input_path: str | os.PathLike, *, omp_suffix: bool = False) -> Timing:
    """Run an input file through the ``lammps`` Python module on one MPI rank, one thread.

    ``omp_suffix`` runs the OPENMP package's styles (``-sf omp -pk omp 1``) on that one thread.
    """
    input_path = Path(input_path).resolve()
    lammps = load_lammps()
    log = input_path.parent / "log.lammps"
    cwd = Path.cwd()
    os.chdir(input_path.parent)  # the input names its data and dump files relative to itself
    try:
        args = ["-log", str(log), "-screen", "none", "-nocite"]
        if omp_suffix:
            args += ["-sf", "omp", "-pk", "omp", "1"]
        lmp = lammps(cmdargs=args)
        start, cpu_start = time.perf_counter(), time.thread_time()
        try:
            lmp.file(str(input_path))
        finally:
            wall = time.perf_counter() - start
            cpu = time.thread_time() - cpu_start
            lmp.close()
    finally:
        os.chdir(cwd)
    timing = parse_log(log.read_text(), wall)
    timing.cpu_seconds = cpu
    return timing


# --------------------------------------------------------------------------- reading dumps


@dataclass
class DumpFrame:
    step: int
    columns: dict[str, np.ndarray]


def read_dump(path: str | os.PathLike) -> Iterator[DumpFrame]:
    """Yield the frames of a LAMMPS text dump (``.gz`` too), any column order, one at a time."""
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as fh:
        line_no = 0

        def next_line() -> str:
            nonlocal line_no
            line = fh.readline()
            line_no += 1
            if not line:
                raise ValueError(f"{path}:{line_no}: dump ends inside a frame")
            return line

        while True:
            line = fh.readline()
            line_no += 1
            if not line:
                return
            if line.startswith("ITEM: TIME") and not line.startswith("ITEM: TIMESTEP"):
                next_line()
                continue
            if not line.startswith("ITEM: TIMESTEP"):
                raise ValueError(f"{path}:{line_no}: expected 'ITEM: TIMESTEP', got {line!r}")
            step = int(next_line())
            if not next_line().startswith("ITEM: NUMBER OF ATOMS"):
                raise ValueError(f"{path}:{line_no}: expected 'ITEM: NUMBER OF ATOMS'")
            n_atoms = int(next_line())
            if not next_line().startswith("ITEM: BOX BOUNDS"):
                raise ValueError(f"{path}:{line_no}: expected 'ITEM: BOX BOUNDS'")
            for _ in range(3):
                next_line()
            header = next_line()
            if not header.startswith("ITEM: ATOMS"):
                raise ValueError(f"{path}:{line_no}: expected 'ITEM: ATOMS', got {header!r}")
            names = header.split()[2:]
            text = "".join(next_line() for _ in range(n_atoms))
            values = np.array(text.split(), dtype=float)
            if values.size != n_atoms * len(names):
                raise ValueError(f"{path}:{line_no}: frame at step {step} has ragged rows")
            table = values.reshape(n_atoms, len(names))
            yield DumpFrame(step, {name: table[:, k] for k, name in enumerate(names)})


# --------------------------------------------------------------------------- layer profiles


@dataclass
class Profiles:
    """Layer profiles over a time window: means, block standard errors, counts per layer."""

    y: np.ndarray  # layer centres, relative to the profile origin
    fields: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (mean, stderr)
    count: np.ndarray  # particle-frames per layer
    n_frames: int
    n_blocks: int
    h: tuple[float, float]  # density scale height and its block standard error
    layer_width: float = 1.0

    def table(self, fields=("n", "u", "T", "omega")) -> str:
        head = "    y " + "".join(f"{name:>22}" for name in fields)
        rows = [head]
        for k, y in enumerate(self.y):
            if self.count[k] == 0:
                continue
            cells = "".join(
                f"{self.fields[f][0][k]:>12.4g} ± {self.fields[f][1][k]:<7.2g}" for f in fields
            )
            rows.append(f"{y:5.1f} {cells}")
        return "\n".join(rows)


def _layer_sums(y, vx, vy, omega, edges) -> np.ndarray:
    """Per-layer (count, Σvx, Σvy, scatter Σ|v − v̄_frame|², Σω) of one frame's flowing disks.

    The scatter is taken about the frame's own layer mean (two passes), so pooling frames
    later (:func:`_fields_from_sums`) never subtracts two large numbers: T stays >= 0 exactly.
    """
    k = np.searchsorted(edges, y, side="right") - 1
    inside = (k >= 0) & (k < edges.size - 1)
    k, vx, vy, omega = k[inside], vx[inside], vy[inside], omega[inside]
    n = edges.size - 1
    count = np.bincount(k, minlength=n).astype(float)
    sx = np.bincount(k, weights=vx, minlength=n)
    sy = np.bincount(k, weights=vy, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = np.where(count > 0, sx / count, 0.0)
        my = np.where(count > 0, sy / count, 0.0)
    scatter = np.bincount(k, weights=(vx - mx[k]) ** 2 + (vy - my[k]) ** 2, minlength=n)
    return np.stack([count, sx, sy, scatter, np.bincount(k, weights=omega, minlength=n)])


def _fields_from_sums(per_frame: np.ndarray, length: float, width: float, mass: float):
    """Fields pooled over the frames of ``per_frame`` (frames, 5, layers).

    T = m<|v − v̄|²>/2 about the layer's mean over those frames (2D, docs/profiles.md): the total
    scatter is Σ_f [scatter_f + c_f |v̄_f − v̄|²] (the exact pooled-variance identity).
    """
    count_f, sx_f, sy_f, scatter_f, sw_f = np.moveaxis(per_frame, 1, 0)
    count = count_f.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = sx_f.sum(axis=0) / count
        v = sy_f.sum(axis=0) / count
        ux_f = np.where(count_f > 0, sx_f / np.where(count_f > 0, count_f, 1.0), 0.0)
        uy_f = np.where(count_f > 0, sy_f / np.where(count_f > 0, count_f, 1.0), 0.0)
        between = np.sum(count_f * ((ux_f - u) ** 2 + (uy_f - v) ** 2), axis=0)
        temperature = 0.5 * mass * (scatter_f.sum(axis=0) + between) / count
        omega = sw_f.sum(axis=0) / count
    density = count / (per_frame.shape[0] * length * width)
    return {"n": density, "u": u, "v": v, "T": temperature, "omega": omega}


def scale_height(
    y: np.ndarray, density: np.ndarray, counts: np.ndarray | None = None, fit_range=(0.5, 5.5)
) -> float:
    """h of n = n₀ exp(−y/h) from a straight-line fit of ln n over the layers in fit_range.

    With ``counts`` (particle-frames per layer) the fit is weighted by them: a layer's ln n has
    a counting variance of about 1/count, so the sparse top layers, whose ln n is mostly noise,
    do not drive h.
    """
    use = (y >= fit_range[0]) & (y <= fit_range[1]) & (density > 0) & np.isfinite(density)
    if counts is not None:
        use &= counts > 0
    if use.sum() < 2:
        return float("nan")
    weights = None if counts is None else np.sqrt(counts[use])  # polyfit weights are 1/σ
    slope = np.polyfit(y[use], np.log(density[use]), 1, w=weights)[0]
    return -1.0 / slope if slope < 0 else float("inf")


def layer_profiles(
    frames,
    *,
    length: float,
    origin: float,
    dt: float,
    window: tuple[float, float],
    layer_width: float = 1.0,
    y_range: tuple[float, float] = (-1.0, 15.0),
    n_blocks: int = 10,
    mass: float = 1.0,
    flow_type: int = 1,
) -> Profiles:
    """Profiles of the flowing particles in dump frames with ``window[0] <= step*dt < window[1]``.

    Errors: the frames are cut into ``n_blocks`` contiguous blocks; each field is computed per
    block and its standard error is std(blocks)/sqrt(n_blocks). Blocks must be longer than the
    flow's correlation time for these to be honest (the default window of 30τ gives 3τ blocks).
    """
    if layer_width <= 0:
        raise ValueError(f"layer_width must be > 0, got {layer_width}")
    edges = np.arange(y_range[0], y_range[1] + 0.5 * layer_width, layer_width)
    per_frame = []
    for frame in frames:
        t = frame.step * dt
        if not (window[0] - 1e-9 <= t < window[1] - 1e-9):
            continue
        c = frame.columns
        flow = c["type"] == flow_type
        y = c["y"][flow] - origin
        spin = c["omegaz"][flow] if "omegaz" in c else np.zeros(flow.sum())
        per_frame.append(_layer_sums(y, c["vx"][flow], c["vy"][flow], spin, edges))
    n_frames = len(per_frame)
    if n_frames < n_blocks:
        raise ValueError(
            f"only {n_frames} frames fall in the window {window}; need at least n_blocks = "
            f"{n_blocks} (dump more often or widen the window)"
        )
    sums = np.stack(per_frame)  # (frames, 5, layers)
    centres = 0.5 * (edges[:-1] + edges[1:])
    total = _fields_from_sums(sums, length, layer_width, mass)
    blocks = np.array_split(np.arange(n_frames), n_blocks)
    block_fields = [_fields_from_sums(sums[b], length, layer_width, mass) for b in blocks]
    fields = {}
    for name, mean in total.items():
        stack = np.stack([bf[name] for bf in block_fields])
        finite = np.isfinite(stack).sum(axis=0)
        with np.errstate(invalid="ignore"), warnings_off():
            spread = np.nanstd(stack, axis=0, ddof=1)
        stderr = np.where(finite >= 2, spread / np.sqrt(np.maximum(finite, 1)), np.nan)
        fields[name] = (mean, stderr)
    h_blocks = np.array(
        [
            scale_height(centres, bf["n"], sums[b, 0].sum(axis=0))
            for bf, b in zip(block_fields, blocks, strict=True)
        ]
    )
    h_blocks = h_blocks[np.isfinite(h_blocks)]
    h_err = (
        float(np.std(h_blocks, ddof=1) / np.sqrt(h_blocks.size)) if h_blocks.size > 1 else np.nan
    )
    return Profiles(
        y=centres,
        fields=fields,
        count=sums[:, 0, :].sum(axis=0),
        n_frames=n_frames,
        n_blocks=n_blocks,
        h=(scale_height(centres, total["n"], sums[:, 0].sum(axis=0)), h_err),
        layer_width=layer_width,
    )


@contextlib.contextmanager
def warnings_off():
    """nanstd warns on all-NaN layers (empty in every block); those stay NaN on purpose."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


# --------------------------------------------------------------------------- convention check


def measure_restitution(scene: Scene, *, base: bool, speed: float = 1.0) -> float:
    """Measure e_n of one head-on collision in LAMMPS with the scene's contact settings.

    ``base=False``: two free flowing disks approach each other at ±speed/2 (m_eff = m/2).
    ``base=True``: a flowing disk hits a disk under ``fix freeze`` at ``speed`` (m_eff = m).
    No gravity. Checks the γ_n conversion and what each convention does to base contacts.
    """
    lammps = load_lammps()
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    try:
        lmp.commands_list(
            [
                "units lj",
                "dimension 2",
                "atom_style sphere",
                "boundary p p p",
                "comm_modify vel yes",
                "region box block -5 5 -5 5 -0.5 0.5 units box",
                "create_box 2 box",
                "create_atoms 1 single -0.6 0 0 units box",
                f"create_atoms {2 if base else 1} single 0.6 0 0 units box",
                "set group all diameter 1.0",
                "set group all mass 1.0",
                "group mover id 1",
                "group target id 2",
                *scene.pair_commands(),
                f"neighbor {scene.neighbor_skin:g} bin",
                "neigh_modify delay 0",
                f"timestep {scene.dt:.17g}",
                f"fix integrate {'mover' if base else 'all'} nve/sphere disc",
                "fix plane all enforce2d",
            ]
        )
        if base:
            lmp.commands_list(["fix base target freeze", f"velocity mover set {speed} 0 0"])
        else:
            lmp.commands_list(
                [f"velocity mover set {0.5 * speed} 0 0", f"velocity target set {-0.5 * speed} 0 0"]
            )
        # closing a 0.2 gap at relative speed `speed`, then the contact, then some margin
        n_steps = round((0.2 / speed + 3.0 * contact_time(scene.e_n, scene.k_n, 1.0)) / scene.dt)
        lmp.command(f"run {n_steps}")
        v = lmp.numpy.extract_atom("v")
        ids = lmp.numpy.extract_atom("id")
        vel = {int(i): v[k, 0] for k, i in enumerate(ids)}
        relative = vel[2] - vel[1]
    finally:
        lmp.close()
    return relative / speed


# --------------------------------------------------------------------------- one call does all


@dataclass
class LammpsResult:
    scene: Scene
    plan: RunPlan
    timing: Timing
    profiles: Profiles
    workdir: Path


def run_mn01(
    scene: Scene, plan: RunPlan, workdir: str | os.PathLike, *, omp_suffix: bool = False
) -> LammpsResult:
    """Write, run and profile the scene in ``workdir`` (which keeps the input, log and dump)."""
    input_path = write_lammps_input(scene, plan, workdir)
    timing = run_lammps(input_path, omp_suffix=omp_suffix)
    profiles = layer_profiles(
        read_dump(Path(workdir) / "window.dump"),
        length=scene.length,
        origin=scene.profile_origin,
        dt=scene.dt,
        window=plan.window,
    )
    return LammpsResult(scene, plan, timing, profiles, Path(workdir))


def format_timing(timing: Timing, n_flow: int) -> str:
    """One line: steps/s, flowing-particle-steps/s (the unit granflow reports) and where the
    time goes."""
    sections = ", ".join(f"{s} {timing.percent(s):.0f}%" for s in timing.breakdown)
    return (
        f"{timing.steps} steps in {timing.loop_seconds:.2f} s loop time "
        f"({timing.wall_seconds:.2f} s with setup, {timing.cpu_seconds:.2f} s CPU): "
        f"{timing.steps_per_second:,.0f} steps/s, "
        f"{timing.steps_per_second * n_flow / 1e6:.2f} M flowing-particle-steps/s "
        f"({timing.atoms} atoms with the base); {sections}; "
        f"{timing.neighbours_per_atom:.2f} neighbours/atom"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--convention", choices=CONVENTIONS, default="gran/hooke/history")
    parser.add_argument("--t-end", type=float, default=60.0, help="simulated time (tau)")
    parser.add_argument(
        "--window",
        type=float,
        nargs=2,
        default=(30.0, 60.0),
        metavar=("START", "END"),
        help="profile window (tau)",
    )
    parser.add_argument("--dump-interval", type=float, default=0.5)
    parser.add_argument("--n-flow", type=int, default=1000)
    parser.add_argument("--length", type=float, default=1002.0)
    parser.add_argument("--base-spacing", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=2002)
    parser.add_argument(
        "--gamma-t-ratio",
        type=float,
        default=0.0,
        help="tangential dashpot / normal dashpot (0: none, granflow's MN01; LAMMPS's NULL: 0.5)",
    )
    parser.add_argument("--workdir", type=Path, help="keep input, log and dump here")
    parser.add_argument(
        "--omp-suffix",
        action="store_true",
        help="use the OPENMP package's styles (-sf omp), still one thread",
    )
    parser.add_argument(
        "--write-only",
        type=Path,
        metavar="DIR",
        help="write in.mn01 and mn01.data into DIR and stop",
    )
    args = parser.parse_args(argv)
    try:
        scene = Scene(
            n_flow=args.n_flow,
            length=args.length,
            base_spacing=args.base_spacing,
            seed=args.seed,
            gamma_t_over_gamma_n=args.gamma_t_ratio,
            convention=args.convention,
        )
        plan = RunPlan(
            t_end=args.t_end, window=tuple(args.window), dump_interval=args.dump_interval
        )
    except ValueError as err:
        parser.error(str(err))
    if args.write_only:
        path = write_lammps_input(scene, plan, args.write_only)
        print(
            f"wrote {path} and {path.parent / 'mn01.data'}; "
            f"run: cd {path.parent} && lmp -in in.mn01"
        )
        return 0
    print(f"LAMMPS {lammps_version()}, 1 MPI rank, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}")
    print(f"contact convention: {scene.describe_convention()}")
    print(f"dt = {scene.dt:.6g}, {round(plan.t_end / scene.dt)} steps to t = {plan.t_end}")
    with contextlib.ExitStack() as stack:
        workdir = args.workdir or Path(stack.enter_context(tempfile.TemporaryDirectory()))
        result = run_mn01(scene, plan, workdir, omp_suffix=args.omp_suffix)
    print("LAMMPS:", format_timing(result.timing, scene.n_flow))
    p = result.profiles
    print(
        f"profiles over {plan.window[0]} <= t < {plan.window[1]} ({p.n_frames} frames, "
        f"{p.n_blocks} blocks); y = 0 one diameter above the base tops"
    )
    print(f"density scale height h = {p.h[0]:.3f} ± {p.h[1]:.3f} (fit of ln n, 0.5 <= y <= 5.5)")
    print(p.table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
