"""A running DEM scene: its state arrays, the specialised kernels, and advancing in time.

State exists only for the effects a scene simulates: without tangential friction there are no
springs (``pair_xi``, ``base_xi``, ... are None) and without rotation no spins or torques.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from granflow.contact import ContactNumbers, contact_numbers
from granflow.data import Box, Frame, SceneMeta
from granflow.errors import NumericalError
from granflow.placement import (
    Particles,
    RegularBase,
    check_overlaps,
    disordered_base,
    file_particles,
    random_particles,
    regular_base,
)
from granflow.scene import disk_mass
from granflow_dem import _layout as L
from granflow_dem import reorder
from granflow_dem.compose import KernelFlags, kernels_for
from granflow_dem.config import SceneConfig

_EMPTY_F = np.empty(0)
_EMPTY_I = np.empty(0, np.int64)
#: the step loop reads neighbour-list indices as unsigned 32-bit integers (_step_template)
MAX_PARTICLES = 2**32 - 1

# The kick-drift loops run over blocks of velocity components once the arrays outgrow the
# caches (above ONE_BLOCK components, 128 kB per array): a block stays in L1 between its
# loops, so each array streams from memory once per step, not three times (+14-20 % at
# N = 1e5). Smaller scenes run as one block: more blocks there only add loop overhead
# (measured, docs/performance.md). Blocking never changes a number.
ONE_BLOCK = 16384
BLOCK = 2048  # components per block (even: x and y alternate)


def kick_block(n_flow: int) -> int:
    """Velocity components per block of the kick-drift loops for ``n_flow`` particles."""
    components = 2 * n_flow
    return max(components, 2) if components <= ONE_BLOCK else BLOCK


@dataclass
class State:
    """Everything that evolves (arrays are per particle: flowing first, then fixed)."""

    step: int
    x: np.ndarray
    v: np.ndarray
    f: np.ndarray
    image: np.ndarray
    x_build: np.ndarray
    pair_i: np.ndarray
    pair_j: np.ndarray
    acc: np.ndarray
    w: np.ndarray | None = None  # rotation
    tq: np.ndarray | None = None  # rotation with friction
    pair_xi: np.ndarray | None = None  # friction: one spring per neighbour-list entry
    base_j: np.ndarray | None = None  # friction + regular base: base disk per slot, -1 free
    base_xi: np.ndarray | None = None
    wall_xi: np.ndarray | None = None  # friction + flat wall
    lid_xi: np.ndarray | None = None  # friction + lid
    order: np.ndarray | None = None  # large scenes: the input particle in each slot (reorder)
    rng_state: dict = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if isinstance(getattr(self, f.name), np.ndarray)
        }


def compact_base_slots(base_j: np.ndarray, base_xi: np.ndarray) -> None:
    """Move each particle's held base springs to its first slots, in place, keeping their order.

    The step loop keeps a held spring in slot 0 (it reads only that slot to tell whether a
    particle out of the base's reach still has history to drop); a state written by an earlier
    version may not, so a loaded state is put in that form. Which slot holds a spring never
    changes a force."""
    free = base_j < 0
    if not (free[:, 0] & ~free[:, 1:].all(axis=1)).any():  # already in that form
        return
    order = np.argsort(free, axis=1, kind="stable")
    base_j[:] = np.take_along_axis(base_j, order, axis=1)
    base_xi[:] = np.take_along_axis(base_xi, order, axis=1)


def _status_message(status: int, particle: int, sim: Simulation) -> str:
    x = sim.state.x[particle] if 0 <= particle < sim.n_total else None
    order = sim.state.order
    number = int(order[particle]) if order is not None and x is not None else particle
    where = f"particle {number}" + (f" at ({x[0]:.4g}, {x[1]:.4g})" if x is not None else "")
    t = sim.time
    if status == L.NOT_FINITE:
        return (
            f"t = {t:.6g}: {where} reached a speed above numerics.max_speed = "
            f"{sim.config.numerics.max_speed:g} or a non-finite value; the contact springs are "
            "too stiff for dt or particles were placed deeply overlapping"
        )
    if status == L.TOO_FAST:
        return (
            f"t = {t:.6g}: {where} would move more than half the Verlet skin "
            f"({sim.config.numerics.skin / 2:g}) in one step (dt = {sim.dt:.4g}); raise "
            "numerics.skin or lower dt"
        )
    if status == L.BASE_SLOTS:
        return f"t = {t:.6g}: {where} touches more base disks at once than expected"
    if status == L.FAR_AWAY:
        return (
            f"t = {t:.6g}: a particle is too far from the scene (|y| / cell above 2^52) for "
            "the cell hash"
        )
    return f"t = {t:.6g}: kernel status {status}"


@dataclass
class InitialScene:
    """A scene at t = 0 before any kernel exists: the particles drawn from the seed (regular
    base, disordered base, then random or file particles, in that order), their masses and the
    contact numbers. Quick and numpy only: the dry run's plan is made from it."""

    regular_base: RegularBase | None
    particles: Particles  # the flowing particles (and fixed ones of a file)
    x0: np.ndarray  # flowing, then fixed (file rows, disordered base); no regular base
    diameter: np.ndarray
    mass: np.ndarray
    ids: np.ndarray
    n_flow: int
    numbers: ContactNumbers
    threaded: bool  # a large scene: renumbered and run by the threaded kernel
    rng_state: dict

    @classmethod
    def build(
        cls,
        cfg: SceneConfig,
        seed: int,
        *,
        particles: Particles | None = None,
        source: str = "engine",
    ) -> InitialScene:
        rng = np.random.default_rng(seed)
        base = None
        fixed_x = np.zeros((0, 2))
        fixed_d = np.zeros(0)
        if cfg.has("bumpy_base"):
            if cfg.base.layout == "regular":
                base = regular_base(cfg, source)
            else:
                fixed_x, fixed_d = disordered_base(cfg, rng)
        if particles is not None:
            parts = particles
        elif cfg.particles.source == "file":
            parts = file_particles(cfg, source)
        else:
            parts = random_particles(cfg, rng, source)
        n_flow = parts.n_flow
        x0 = np.concatenate([parts.x, fixed_x])
        diameter = np.concatenate([parts.diameter, fixed_d])
        n_fixed_file = parts.x.shape[0] - parts.n_flow
        if (n_fixed_file or fixed_d.size) and not cfg.has("normal_contact"):
            raise ValueError("fixed particles need the normal_contact effect")
        ids = np.concatenate([parts.ids, parts.ids.size + np.arange(fixed_d.size)])
        n_total = x0.shape[0]
        if n_total > MAX_PARTICLES:
            from granflow.errors import ConfigError

            raise ConfigError(
                f"{n_total} particles (flowing and fixed); the engine takes at most "
                f"{MAX_PARTICLES} (its neighbour list indexes them with 32-bit integers)",
                source=source,
                key="engine.particles",
            )
        mass = disk_mass(diameter, cfg.particles.density)
        m_min = float(mass[:n_flow].min()) if n_flow else 1.0
        numbers = contact_numbers(cfg, m_min, has_fixed=n_total > n_flow, source=source)
        threaded = n_flow >= reorder.REORDER_MIN_FLOW and cfg.has("normal_contact")
        state = rng.bit_generator.state
        return cls(base, parts, x0, diameter, mass, ids, n_flow, numbers, threaded, state)

    @property
    def n_fixed(self) -> int:
        """Fixed particles, the regular base's disks included."""
        base = self.regular_base.count if self.regular_base is not None else 0
        return self.x0.shape[0] - self.n_flow + base


class Simulation:
    """A scene built from its config: ``advance(n)``, ``frame()``, ``observables()``."""

    def __init__(
        self,
        config: SceneConfig,
        seed: int = 0,
        *,
        state: State | None = None,
        particles: Particles | None = None,
        source: str = "engine",
    ):
        """``particles``: explicit initial particles (flowing first) instead of the config's
        ``particles.source``; tests and scripts use it to set up exact collisions."""
        self.config = config
        self.seed = seed
        self.source = source
        cfg = config
        init = InitialScene.build(cfg, seed, particles=particles, source=source)
        self.regular_base: RegularBase | None = init.regular_base
        parts = init.particles
        self.n_flow = init.n_flow
        x0, diameter = init.x0, init.diameter
        self.ids = init.ids
        self.n_total = x0.shape[0]
        self.diameter = diameter
        self.radius = diameter / 2
        self.mass = init.mass
        self.inv_m = np.zeros(self.n_total)
        self.inv_m[: self.n_flow] = 1.0 / self.mass[: self.n_flow]
        self.inertia = self.mass * diameter**2 / 8.0  # disk: I = m d^2 / 8
        self.inv_I = np.zeros(self.n_total)
        self.inv_I[: self.n_flow] = 1.0 / self.inertia[: self.n_flow]
        self.numbers: ContactNumbers = init.numbers
        self.dt = self.numbers.dt
        self.flags = KernelFlags(
            gravity=cfg.has("gravity"),
            contact=cfg.has("normal_contact"),
            friction=cfg.has("tangential_friction"),
            rotation=cfg.has("rotation"),
            base=cfg.has("bumpy_base") and cfg.base.layout == "regular",
            wall=cfg.has("flat_wall"),
            lid=cfg.has("lid"),
            periodic=cfg.has("periodic_x"),
            clip=cfg.contact.clip_normal_force,
            lammps=cfg.contact.damping_convention == "lammps",
            onset=cfg.contact.onset_quadrature,
            threads=init.threaded,
        )
        self.threads = self._thread_count(source)
        self._check_box(source)
        self.kernels = kernels_for(self.flags)
        self.prm = self._params()
        self.slots = self._base_slots()
        if state is None:
            if (
                (cfg.particles.source == "file" or particles is not None)
                and cfg.particles.initial_overlap == "error"
                and cfg.has("normal_contact")
            ):
                check_overlaps(
                    x0,
                    diameter,
                    self.n_flow,
                    cfg.domain.length,
                    self.flags.periodic,
                    cfg.particles.file or "particles",
                )
            state = self._fresh_state(x0, parts.v, parts.omega)
            state.rng_state = init.rng_state
            self.state = state
            self._prime()
        else:
            self._adopt(state)

    def restore(self, state: State) -> None:
        """Continue from ``state``, a state of a simulation of the same config and seed."""
        if self.state.order is not None:  # the static arrays back in input order first
            self._permute_static(np.argsort(self.state.order))
        self._adopt(state)

    def _adopt(self, state: State) -> None:
        self.state = state
        if state.base_j is not None:
            compact_base_slots(state.base_j, state.base_xi)
        if state.order is not None:  # a renumbered run: the static arrays follow its slots
            self._permute_static(state.order)

    # ------------------------------------------------------------------ setup
    def _thread_count(self, source: str) -> int:
        """numerics.threads for a threaded (large) scene, else 1; checked against numba's
        limit (NUMBA_NUM_THREADS)."""
        import numba

        from granflow.errors import ConfigError

        wanted = self.config.numerics.threads
        if not self.flags.threads:
            return 1
        limit = numba.config.NUMBA_NUM_THREADS
        if wanted > limit:
            raise ConfigError(
                f"numerics.threads = {wanted}, but numba may start at most {limit} here "
                "(NUMBA_NUM_THREADS, default the number of cores)",
                source=source,
                key="engine.numerics.threads",
            )
        return wanted

    def _check_box(self, source: str) -> None:
        from granflow.errors import ConfigError

        cfg = self.config
        if self.flags.periodic and self.n_total:
            d_max = float(self.diameter.max())
            cell = d_max + cfg.numerics.skin
            if cfg.domain.length < 3 * cell:
                raise ConfigError(
                    f"periodic length {cfg.domain.length:g} must be at least 3 neighbour cells "
                    f"(3 x (d_max + skin) = {3 * cell:g})",
                    source=source,
                    key="engine.domain.length",
                )

    def _params(self) -> np.ndarray:
        cfg = self.config
        n = self.numbers
        prm = np.zeros(L.N_PARAMS)
        prm[L.P_DT] = self.dt
        prm[L.P_L] = cfg.domain.length
        g = cfg.gravity
        prm[L.P_GX] = g.g * g.sin if self.flags.gravity else 0.0
        prm[L.P_GY] = -g.g * g.cos if self.flags.gravity else 0.0
        prm[L.P_KN] = n.k_n
        prm[L.P_KT] = n.k_t
        prm[L.P_MU] = n.mu
        prm[L.P_GN] = n.gamma_coef
        prm[L.P_GT] = n.gamma_t_ratio
        prm[L.P_SKIN] = cfg.numerics.skin
        if self.regular_base is not None:
            b = self.regular_base
            prm[L.P_BX0], prm[L.P_BS], prm[L.P_BY] = b.x0, b.spacing, b.y
            prm[L.P_BR], prm[L.P_BN] = b.diameter / 2, b.count
        prm[L.P_WY] = cfg.wall.y
        prm[L.P_LY] = cfg.lid.y
        prm[L.P_VMAX] = cfg.numerics.max_speed
        prm[L.P_BLOCK] = kick_block(self.n_flow)
        return prm

    def _base_slots(self) -> int:
        if self.regular_base is None:
            return 1
        b = self.regular_base
        r_max = float(self.radius[: self.n_flow].max()) if self.n_flow else 0.5
        reach = r_max + b.diameter / 2 + self.config.numerics.skin / 2
        return int(math.floor(2 * reach / b.spacing)) + 2

    def _fresh_state(self, x0, v0, omega0) -> State:
        n = self.n_total
        fl = self.flags
        v = np.zeros((n, 2))
        v[: self.n_flow] = v0[: self.n_flow]
        st = State(
            step=0,
            x=np.ascontiguousarray(x0, float),
            v=v,
            f=np.zeros((n, 2)),
            image=np.zeros(n, np.int64),
            x_build=np.ascontiguousarray(x0, float).copy(),
            pair_i=_EMPTY_I.copy(),
            pair_j=_EMPTY_I.copy(),
            acc=np.zeros(L.N_ACC),
        )
        if fl.rotation:
            st.w = np.zeros(n)
            st.w[: self.n_flow] = omega0[: self.n_flow]
            if fl.friction:
                st.tq = np.zeros(n)
        if fl.friction:
            st.pair_xi = _EMPTY_F.copy()
            if fl.base:
                st.base_j = np.full((self.n_flow, self.slots), -1, np.int32)
                st.base_xi = np.zeros((self.n_flow, self.slots))
            if fl.wall:
                st.wall_xi = np.zeros(n)
            if fl.lid:
                st.lid_xi = np.zeros(n)
        if fl.threads:  # the large scenes: renumbered, and split between threads
            st.order = np.arange(n, dtype=np.int64)
        return st

    def _args(self):
        s = self.state
        pair_xi = s.pair_xi if s.pair_xi is not None else _EMPTY_F
        base_j = s.base_j if s.base_j is not None else np.full((1, 1), -1, np.int32)
        base_xi = s.base_xi if s.base_xi is not None else np.zeros((1, 1))
        return (
            s.w if s.w is not None else _EMPTY_F,
            s.tq if s.tq is not None else _EMPTY_F,
            pair_xi,
            base_j,
            base_xi,
            s.wall_xi if s.wall_xi is not None else _EMPTY_F,
            s.lid_xi if s.lid_xi is not None else _EMPTY_F,
        )

    def _prime(self) -> None:
        """Build the neighbour list and the forces of the initial state (velocity Verlet's
        first half kick needs them)."""
        s = self.state
        k = self.kernels
        w, tq, pair_xi, base_j, base_xi, wall_xi, lid_xi = self._args()
        if self.flags.contact:
            pi, pj, pxi, ok = k.rebuild(
                self.n_flow, s.x, self.radius, s.x_build, s.pair_i, s.pair_j, pair_xi, self.prm
            )
            if not ok:
                raise NumericalError(_status_message(L.FAR_AWAY, -1, self))
            s.pair_i, s.pair_j = pi, pj
            if s.pair_xi is not None:
                s.pair_xi = pxi
                pair_xi = pxi
        k.prime_forces(
            self.n_flow,
            s.x,
            s.v,
            w,
            s.f,
            tq,
            self.inv_m,
            self.inv_I,
            self.radius,
            s.pair_i,
            s.pair_j,
            pair_xi,
            base_j,
            base_xi,
            wall_xi,
            lid_xi,
            self.prm,
            s.acc,
        )
        # the loop keeps half-step velocities (leapfrog form of velocity Verlet)
        nf = self.n_flow
        s.v[:nf] -= 0.5 * self.dt * self._accelerations()
        if s.w is not None and s.tq is not None:
            s.w[:nf] -= 0.5 * self.dt * s.tq[:nf] * self.inv_I[:nf]

    def _accelerations(self) -> np.ndarray:
        nf = self.n_flow
        a = self.state.f[:nf] * self.inv_m[:nf, None]
        if self.flags.gravity:
            a = a + np.array([self.prm[L.P_GX], self.prm[L.P_GY]])
        return a

    def velocities(self) -> np.ndarray:
        """Full-step velocities v(t) = v(t - dt/2) + dt/2 a(t) (fixed particles: 0), in input
        particle order."""
        return self._input_order(self._slot_velocities())

    def spins(self) -> np.ndarray | None:
        """Full-step spins (None without the rotation effect), in input particle order."""
        w = self._slot_spins()
        return None if w is None else self._input_order(w)

    def _slot_velocities(self) -> np.ndarray:
        v = self.state.v.copy()
        nf = self.n_flow
        v[:nf] += 0.5 * self.dt * self._accelerations()
        return v

    def _slot_spins(self) -> np.ndarray | None:
        s = self.state
        if s.w is None:
            return None
        w = s.w.copy()
        if s.tq is not None:
            nf = self.n_flow
            w[:nf] += 0.5 * self.dt * s.tq[:nf] * self.inv_I[:nf]
        return w

    # ------------------------------------------------------------------ running
    @property
    def time(self) -> float:
        return self.state.step * self.dt

    def advance(self, n_steps: int) -> None:
        """Advance ``n_steps`` steps inside the compiled loop; raise on a kernel error.

        A large scene is renumbered (``reorder``) whenever it stands at a multiple of
        ``REORDER_EVERY`` steps, before stepping on."""
        every = reorder.REORDER_EVERY
        while n_steps > 0:
            chunk = n_steps
            if self.state.order is not None:
                if self.state.step % every == 0:
                    self._reorder()
                chunk = min(n_steps, every - self.state.step % every)
            self._advance_kernel(chunk)
            n_steps -= chunk

    def _reorder(self) -> None:
        """Renumber the flowing particles in x-column, then y, order (see ``reorder``)."""
        s = self.state
        nf = self.n_flow
        cell = 2.0 * float(self.radius[:nf].max()) + self.config.numerics.skin
        perm = reorder.spatial_permutation(s.x, nf, cell)
        if perm is None:
            return
        full = np.concatenate([perm, np.arange(nf, self.n_total)])
        for name in ("x", "v", "f", "image", "x_build", "w", "tq", "wall_xi", "lid_xi", "order"):
            arr = getattr(s, name)
            if arr is not None:
                setattr(s, name, np.ascontiguousarray(arr[full]))
        for name in ("base_j", "base_xi"):  # one row per flowing particle
            arr = getattr(s, name)
            if arr is not None:
                setattr(s, name, np.ascontiguousarray(arr[perm]))
        self._permute_static(full)
        new_index = np.empty(self.n_total, np.int64)
        new_index[full] = np.arange(self.n_total)
        s.pair_i, s.pair_j, pair_xi = reorder.renumber_pairs(
            s.pair_i, s.pair_j, s.pair_xi, new_index
        )
        if s.pair_xi is not None:
            s.pair_xi = pair_xi

    def _permute_static(self, full: np.ndarray) -> None:
        """Per-particle constants into slot order: slot k holds input particle full[k]."""
        for name in ("diameter", "radius", "mass", "inv_m", "inertia", "inv_I"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[full]))

    def _input_order(self, arr: np.ndarray) -> np.ndarray:
        """A per-slot array (n_total rows) in input particle order."""
        order = self.state.order
        if order is None:
            return arr
        out = np.empty_like(arr)
        out[order] = arr
        return out

    def _advance_kernel(self, n_steps: int) -> None:
        if self.flags.threads:
            import numba

            numba.set_num_threads(self.threads)
        s = self.state
        w, tq, pair_xi, base_j, base_xi, wall_xi, lid_xi = self._args()
        f2 = np.empty_like(s.f)
        tq2 = np.empty_like(tq)
        done, status, pi, pj, pxi = self.kernels.run_steps(
            n_steps,
            self.n_flow,
            s.x,
            s.v,
            w,
            s.f,
            tq,
            f2,
            tq2,
            self.inv_m,
            self.inv_I,
            self.radius,
            s.image,
            s.x_build,
            s.pair_i,
            s.pair_j,
            pair_xi,
            base_j,
            base_xi,
            wall_xi,
            lid_xi,
            self.prm,
            s.acc,
        )
        s.pair_i, s.pair_j = pi, pj
        if s.pair_xi is not None:
            s.pair_xi = pxi
        s.step += int(done)
        if status != L.OK:
            raise NumericalError(_status_message(status, int(s.acc[L.A_BAD_PARTICLE]), self))

    # ------------------------------------------------------------------ looking
    @property
    def contact_count(self) -> int:
        return int(self.state.acc[L.A_CONTACTS])

    def all_positions(self) -> np.ndarray:
        """Flowing, fixed, then regular base disks (input particle order)."""
        x = self._input_order(self.state.x)
        if self.regular_base is None:
            return x.copy()
        return np.concatenate([x, self.regular_base.positions()])

    def all_static(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """diameter, mass, fixed, id of every particle written to a frame (input order)."""
        d, m = self._input_order(self.diameter), self._input_order(self.mass).copy()
        fixed = np.arange(self.n_total) >= self.n_flow
        ids = self.ids
        if self.regular_base is not None:
            b = self.regular_base
            d = np.concatenate([d, np.full(b.count, b.diameter)])
            m = np.concatenate(
                [m, np.full(b.count, disk_mass(b.diameter, self.config.particles.density))]
            )
            fixed = np.concatenate([fixed, np.ones(b.count, bool)])
            ids = np.concatenate([ids, ids.size + np.arange(b.count)])
        return d, m, fixed, ids

    def box(self) -> Box:
        cfg = self.config
        lo = np.array([0.0, min(0.0, self.prm[L.P_BY] - 1.0)])
        hi = np.array([cfg.domain.length, lo[1] + cfg.domain.height])
        if not self.flags.lid:
            hi[1] = np.inf
        else:
            hi[1] = cfg.lid.y
        return Box(lo=lo, hi=hi, periodic=(self.flags.periodic, False))

    def frame(self) -> Frame:
        s = self.state
        d, m, fixed, ids = self.all_static()
        n_extra = d.size - self.n_total
        v = np.concatenate([self.velocities(), np.zeros((n_extra, 2))])
        omega = None
        spins = self.spins()
        if spins is not None:
            omega = np.concatenate([spins, np.zeros(n_extra)])
        return Frame(
            step=s.step,
            time=self.time,
            position=self.all_positions(),
            velocity=v,
            diameter=d,
            mass=m,
            fixed=fixed,
            box=self.box(),
            omega=omega,
            ids=ids,
        )

    def scene_meta(self) -> SceneMeta:
        g = self.config.gravity
        return SceneMeta(
            sin_theta=g.sin if self.flags.gravity else 0.0,
            g=g.g,
            diameter=self.config.particles.diameter,
            mass=self.numbers.m_ref,
        )

    def observables(self) -> dict[str, float]:
        s = self.state
        n = self.n_flow
        m = self.mass[:n]
        v = self._slot_velocities()[:n]
        ke = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v)))
        ke_rot = 0.0
        spins = self._slot_spins()
        if spins is not None:
            ke_rot = 0.5 * float(np.sum(self.inertia[:n] * spins[:n] ** 2))
        pe = 0.0
        if self.flags.gravity:
            gx, gy = self.prm[L.P_GX], self.prm[L.P_GY]
            x_unwrapped = s.x[:n, 0] + s.image[:n] * self.config.domain.length
            pe = -float(np.sum(m * (gx * x_unwrapped + gy * s.x[:n, 1])))
        return {
            "kinetic_energy_translational": ke,
            "kinetic_energy_rotational": ke_rot,
            "potential_energy": pe,
            "elastic_energy": float(s.acc[L.A_ELASTIC]),
            "dissipated_energy": float(s.acc[L.A_DISSIPATED]),
            "contact_count": float(s.acc[L.A_CONTACTS]),
        }

    def describe(self) -> dict[str, Any]:
        n = self.numbers
        return {
            "n_flow": self.n_flow,
            "n_fixed": self.n_total
            - self.n_flow
            + (self.regular_base.count if self.regular_base else 0),
            "dt": self.dt,
            "k_n": n.k_n,
            "k_t": n.k_t,
            "t_c_min": n.t_c_min,
            "steps_per_contact": n.steps_per_contact,
            "pair_types": n.pair_types,
            "kernel": self.kernels.__name__,
        }
