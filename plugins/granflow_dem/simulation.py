"""A running DEM scene: its state, the specialised kernels, and advancing in time.

State exists only for the effects a scene simulates (granflow_dem.effects): without tangential
friction there are no springs (``pair_xi``, ``base_xi``, ... are None) and without rotation no
spins or torques.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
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
from granflow.stress import N_CONTACT, LayerContactSums, LayerGrid
from granflow_dem import _layout as L
from granflow_dem import reorder
from granflow_dem._layout import MAX_LAYERS, Bodies, Pairs, Params
from granflow_dem.config import SceneConfig
from granflow_dem.effects import OWNER, STATE, KernelFlags, kernel_flags
from granflow_dem.priming import prime_forces
from granflow_dem.specialise import kernels_for
from granflow_dem.state import Start, State, allocate, compact_base_slots, names_for

#: the time loop's ``carried`` when the contact sums are not integrated (it reads none)
_NO_SUMS = np.zeros((L.STRESS_WRITERS, 0, N_CONTACT))
#: a stress_every no call reaches: the CONTACT_STRESS kernel then measures no step
_NEVER_MEASURED = 2**62


@dataclass(frozen=True)
class IntegratedSums:
    """Contact sums added up over ``steps`` measured states (kernel/stress.py), one (layers,
    N_CONTACT) array per writer of the step: ``sums`` (STRESS_WRITERS, layers, N_CONTACT)."""

    sums: np.ndarray
    steps: int

    @classmethod
    def empty(cls, n_layers: int) -> IntegratedSums:
        return cls(np.zeros((L.STRESS_WRITERS, n_layers, N_CONTACT)), 0)

    def added(self, sums: np.ndarray, steps: int) -> IntegratedSums:
        """These with a time loop call's: ``sums`` (the loop added to this array, or to a
        copy with more layers) holding ``steps`` more measured states."""
        return IntegratedSums(sums, self.steps + steps)

    def total(self) -> np.ndarray:
        """(layers, 6): the writers summed in their fixed order."""
        return _writers_total(self.sums)


def _writers_total(per_writer: np.ndarray) -> np.ndarray:
    total = per_writer[0].copy()
    for k in range(1, per_writer.shape[0]):
        total += per_writer[k]
    return total


#: the step loop reads neighbour-list indices as unsigned 32-bit integers (kernel/pairs.py)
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
    if status == L.LAYERS_FAR:
        return (
            f"t = {t:.6g}: a particle is more than {MAX_LAYERS} layers above the profile's "
            "lowest layer; the contact stresses (profile.contact_stress) are not measured so far "
            "out"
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
    flags: KernelFlags  # what the kernel compiles in (granflow_dem.effects)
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
        flags = kernel_flags(cfg, n_flow)
        state = rng.bit_generator.state
        return cls(base, parts, x0, diameter, mass, ids, n_flow, numbers, flags, state)

    @property
    def threaded(self) -> bool:
        """A large scene: renumbered, and run by the threaded kernel."""
        return self.flags.threads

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
        contact_stress: bool = False,
    ):
        """``particles``: explicit initial particles (flowing first) instead of the config's
        ``particles.source``; tests and scripts use it to set up exact collisions.
        ``contact_stress``: the run will measure the contact stress (measure_contacts), so the
        simulation is built on the CONTACT_STRESS kernel from the start: its prime runs that
        kernel's force passes (the same numbers), and the kernel without the flag is never
        compiled or loaded (docs/performance.md, "First runs compile"). Until
        measure_contacts gives it a grid, it steps without measuring."""
        self.config = config
        self.seed = seed
        self.source = source
        cfg = config
        init = InitialScene.build(cfg, seed, particles=particles, source=source)
        self.regular_base: RegularBase | None = init.regular_base
        self.n_flow = init.n_flow
        self.ids = init.ids
        self.n_total = init.x0.shape[0]
        self.bodies = _bodies(init.diameter, init.mass, self.n_flow)
        self.numbers: ContactNumbers = init.numbers
        self.dt = self.numbers.dt
        self.flags = init.flags
        if contact_stress:
            self.flags = dataclasses.replace(self.flags, contact_stress=True)
        self.threads = self._thread_count(source)
        self._check_box(source)
        self.kernels = kernels_for(self.flags)
        self.params = self._params()
        # CONTACT_STRESS (measure_contacts): the grid, and the last sums measured with their step
        self._grid: LayerGrid | None = None
        self._sums: tuple[int, np.ndarray] | None = None
        # ... integrated (every > 0): the sums added up since the last contact_sums(), and the
        # measured steps they hold
        self._carried: IntegratedSums | None = None
        self._primed: tuple[np.ndarray, np.ndarray | None] | None = None  # v, w the prime saw
        if state is None:
            if (
                (cfg.particles.source == "file" or particles is not None)
                and cfg.particles.initial_overlap == "error"
                and cfg.has("normal_contact")
            ):
                check_overlaps(
                    init.x0,
                    init.diameter,
                    self.n_flow,
                    cfg.domain.length,
                    self.flags.periodic,
                    cfg.particles.file or "particles",
                )
            self.state = allocate(self.flags, self._start(init))
            self.state.rng_state = init.rng_state
            self._prime()
        else:
            self._adopt(state)

    # per-particle constants in slot order (self.bodies; renumbered with the particles)
    diameter = property(lambda self: self.bodies.diameter)
    radius = property(lambda self: self.bodies.radius)
    mass = property(lambda self: self.bodies.mass)
    inv_m = property(lambda self: self.bodies.inv_m)
    inertia = property(lambda self: self.bodies.inertia)
    inv_I = property(lambda self: self.bodies.inv_I)

    def restore(self, state: State) -> None:
        """Continue from ``state``, a state of a simulation of the same config and seed."""
        if self.state.order is not None:  # the static arrays back in input order first
            self._permute_bodies(np.argsort(self.state.order))
        self._adopt(state)
        self._sums = self._primed = None
        if self._carried is not None:  # (restore_contact_sums brings a checkpoint's back)
            self._carried = IntegratedSums.empty(self._carried.sums.shape[1])

    def _adopt(self, state: State) -> None:
        missing = [n for n in names_for(self.flags) if getattr(state, n) is None]
        if missing:
            raise ValueError(f"the state lacks the arrays {missing} of this scene's effects")
        self.state = state
        if state.base_j is not None:
            compact_base_slots(state.base_j, state.base_xi)
        if state.order is not None:  # a renumbered run: the static arrays follow its slots
            self._permute_bodies(state.order)

    # ------------------------------------------------------------------ setup
    def _thread_count(self, source: str) -> int:
        """numerics.threads for a threaded (large) scene, else 1; checked against numba's
        limit (NUMBA_NUM_THREADS)."""
        if not self.flags.threads:
            return 1  # (before numba's import: a serial kernel built ahead of time needs none)
        import numba

        from granflow.errors import ConfigError

        wanted = self.config.numerics.threads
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

    def _params(self) -> Params:
        cfg = self.config
        n = self.numbers
        g = cfg.gravity
        b = self.regular_base
        return Params(
            n_flow=self.n_flow,
            dt=self.dt,
            length=cfg.domain.length,
            gx=g.g * g.sin if self.flags.gravity else 0.0,
            gy=-g.g * g.cos if self.flags.gravity else 0.0,
            k_n=n.k_n,
            k_t=n.k_t,
            mu=n.mu,
            gamma_coef=n.gamma_coef,
            gamma_t_ratio=n.gamma_t_ratio,
            clip_normal_force=cfg.contact.clip_normal_force,
            lammps_damping=cfg.contact.damping_convention == "lammps",
            skin=cfg.numerics.skin,
            largest_radius=float(self.radius.max()) if self.radius.size else 0.0,
            max_speed=cfg.numerics.max_speed,
            kick_block=kick_block(self.n_flow),
            base_x0=b.x0 if b is not None else 0.0,
            base_spacing=b.spacing if b is not None else 0.0,
            base_y=b.y if b is not None else 0.0,
            base_radius=b.diameter / 2 if b is not None else 0.0,
            base_count=b.count if b is not None else 0,
            wall_y=cfg.wall.y,
            lid_y=cfg.lid.y,
            layer_y_lo=0.0,
            layer_width=1.0,
            layer_count=0,
            stress_every=0,
            stress_phase=0,
        )

    def _base_slots(self) -> int:
        """Base spring slots per particle: the base disks a particle can touch at once."""
        if self.regular_base is None:
            return 1
        b = self.regular_base
        r_max = float(self.radius[: self.n_flow].max()) if self.n_flow else 0.5
        reach = r_max + b.diameter / 2 + self.config.numerics.skin / 2
        return int(math.floor(2 * reach / b.spacing)) + 2

    def _start(self, init: InitialScene) -> Start:
        """The sizes and initial conditions a fresh state is made from (granflow_dem.state)."""
        n, nf = self.n_total, self.n_flow
        v = np.zeros((n, 2))
        v[:nf] = init.particles.v[:nf]
        w = np.zeros(n)
        w[:nf] = init.particles.omega[:nf]
        sizes = {"particles": n, "flowing": nf, "pairs": 0, "slots": self._base_slots()}
        conditions = {"x": init.x0, "v": v, "w": w, "order": np.arange(n)}
        return Start(sizes, conditions)

    def _prime(self) -> None:
        """Build the neighbour list and the forces of the initial state (velocity Verlet's
        first half kick needs them)."""
        s = self.state
        k = self.kernels
        if self.flags.contact:
            pairs, ok = k.rebuild(s.kernel_arrays(), self.bodies, s.pairs(), self.params)
            if not ok:
                raise NumericalError(_status_message(L.FAR_AWAY, -1, self))
            s.set_pairs(pairs)
        elastic, contacts, sums = prime_forces(
            k, self.flags, s.kernel_arrays(), self.bodies, s.pairs(), self.params
        )
        s.totals = s.totals._replace(elastic=elastic, contacts=contacts)
        self._keep_sums(sums)
        # what the forces were computed from, for measure_contacts at step 0 (the prime's
        # dashpots saw the full-step velocities, which the half kick below replaces)
        self._primed = (s.v.copy(), None if s.w is None else s.w.copy())
        # the loop keeps half-step velocities (leapfrog form of velocity Verlet)
        nf = self.n_flow
        s.v[:nf] -= 0.5 * self.dt * self._accelerations()
        if s.w is not None and s.tq is not None:
            s.w[:nf] -= 0.5 * self.dt * s.tq[:nf] * self.inv_I[:nf]

    def _accelerations(self) -> np.ndarray:
        nf = self.n_flow
        a = self.state.f[:nf] * self.inv_m[:nf, None]
        if self.flags.gravity:
            a = a + np.array([self.params.gx, self.params.gy])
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
        """Renumber the flowing particles in x-column, then y, order (see ``reorder``): every
        per-particle array of the state (granflow_dem.effects) and the bodies, and the
        neighbour list."""
        s = self.state
        nf = self.n_flow
        cell = 2.0 * float(self.radius[:nf].max()) + self.config.numerics.skin
        perm = reorder.spatial_permutation(s.x, nf, cell)
        if perm is None:
            return
        full = np.concatenate([perm, np.arange(nf, self.n_total)])
        s.permute(full, perm)
        self._permute_bodies(full)
        if s.pair_i is not None:
            new_index = np.empty(self.n_total, np.int64)
            new_index[full] = np.arange(self.n_total)
            s.pair_i, s.pair_j, pair_xi = reorder.renumber_pairs(
                s.pair_i, s.pair_j, s.pair_xi, new_index
            )
            if s.pair_xi is not None:
                s.pair_xi = pair_xi

    def _permute_bodies(self, full: np.ndarray) -> None:
        """Per-particle constants into slot order: slot k holds input particle full[k]."""
        self.bodies = Bodies(*(np.ascontiguousarray(a[full]) for a in self.bodies))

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
        params, carried = self.params, self._carried
        if carried is not None:  # the first measured step of the call, counted from s.step
            params = params._replace(stress_phase=s.step % params.stress_every)
        elif self.flags.contact_stress and self._grid is None:
            # built for the contact stress, not measuring it yet (the run driver starts at the
            # sample before the profile window): the kernel measures no step of the call
            params = params._replace(stress_every=_NEVER_MEASURED)
        result = self.kernels.run_steps(
            n_steps,
            s.kernel_arrays(),
            self.bodies,
            s.pairs(),
            params,
            s.totals,
            carried.sums if carried is not None else _NO_SUMS,
        )
        s.set_pairs(result.pairs)
        s.totals = result.totals
        first = s.step
        s.step += int(result.done)
        self._primed = None
        if result.status != L.OK:
            raise NumericalError(_status_message(int(result.status), int(result.bad), self))
        if carried is not None:
            every = params.stress_every
            self._carried = carried.added(result.sums, s.step // every - first // every)
        else:
            self._keep_sums(result.sums)

    # ------------------------------------------------------------------ contact stress
    def measure_contacts(self, grid: LayerGrid, every: int = 0) -> None:
        """From now on measure the per-layer contact sums of granflow.stress on ``grid`` (the
        CONTACT_STRESS kernel; it never changes a number of the run): at the last step of
        every kernel call, or, for ``every`` > 0, integrated over every step whose count is a
        multiple of ``every`` (contact_sums() hands back their time average). At step 0 of a
        fresh simulation the initial state's sums are measured at once (from the velocities
        its forces were computed from). Sums restored with restore_contact_sums() go on."""
        if every < 0:
            raise ValueError(f"measure_contacts: every must be >= 0 (got {every})")
        self.flags = dataclasses.replace(self.flags, contact_stress=True)
        self.kernels = kernels_for(self.flags)
        self.params = self.params._replace(
            layer_y_lo=float(grid.y_lo),
            layer_width=float(grid.width),
            layer_count=grid.n_layers,
            stress_every=int(every),
        )
        self._grid = grid
        self._sums = None
        if every == 0:
            self._carried = None
        elif self._carried is None:
            self._carried = IntegratedSums.empty(grid.n_layers)
        if self._primed is not None:
            self._measure_primed()

    def contact_sums(self) -> LayerContactSums:
        """The contact sums the driver samples, the writers' arrays summed in their fixed
        order (so the numbers never depend on the thread count): integrated, their time
        average since the previous call (and the count starts again); else, or when no step
        was measured since, the current state's (a snapshot, ``duration = 0``)."""
        if self._grid is None:
            raise RuntimeError("contact_sums before measure_contacts")
        carried = self._carried
        if carried is not None and carried.steps > 0:
            self._carried = IntegratedSums.empty(carried.sums.shape[1])
            held = self.params.stress_every * self.dt  # the time each measured state stands for
            return LayerContactSums(self._grid, carried.total() * held, carried.steps * held)
        if self._sums is None or self._sums[0] != self.state.step:
            if carried is not None:
                raise RuntimeError(
                    f"no contact sums measured since the last contact_sums(), at step "
                    f"{self.state.step}: they are integrated over every "
                    f"{self.params.stress_every}th step, so ask at most that often"
                )
            raise RuntimeError(
                f"no contact sums measured at step {self.state.step}: they are measured at the "
                "last step of each advance (and at step 0 of a fresh simulation)"
            )
        return LayerContactSums(self._grid, _writers_total(self._sums[1]), 0.0)

    def contact_sums_state(self) -> dict[str, Any]:
        """The integrated sums not yet handed out, for a checkpoint (empty when not
        integrating): a resumed run adds to them exactly as this one would."""
        if self._carried is None:
            return {}
        carried = self._carried
        return {"contact_sums": carried.sums.copy(), "contact_sums_steps": carried.steps}

    def restore_contact_sums(self, state: Mapping[str, Any]) -> None:
        """Continue the integrated sums of a checkpoint (contact_sums_state)."""
        if "contact_sums" in state:
            sums = np.array(state["contact_sums"], dtype=float, order="C")
            self._carried = IntegratedSums(sums, int(state["contact_sums_steps"]))

    def _keep_sums(self, sums: np.ndarray) -> None:
        # (a simulation built for the contact stress primes before measure_contacts gives it
        # a grid: those sums are not kept, measure_contacts measures step 0 again on its grid)
        if self.flags.contact_stress and self._grid is not None:
            if sums.shape[1] == 0:  # the prime's signal that a particle is too far up
                raise NumericalError(_status_message(L.LAYERS_FAR, -1, self))
            self._sums = (self.state.step, sums)

    def _measure_primed(self) -> None:
        """The sums of the initial state: its forces evaluated again, exactly as the prime
        evaluated them, on copies: the same positions and list, the velocities the prime saw,
        and the springs as they were before it (a fresh state's: their initial values)."""
        s = self.state
        v0, w0 = self._primed
        copies = {name: arr.copy() for name, arr in s.kernel_arrays()._asdict().items()}
        copies["v"] = v0.copy()
        if w0 is not None:
            copies["w"] = w0.copy()
        for spec in STATE:  # the springs (the friction row's arrays) at their initial values
            if OWNER[spec.name] == "FRICTION" and spec.name in copies:
                copies[spec.name] = np.full_like(copies[spec.name], spec.start)
        listed = s.pairs()
        pairs = Pairs(listed.i, listed.j, np.zeros_like(listed.xi))  # (pair_xi starts at 0)
        arrays = type(s.kernel_arrays())(**copies)
        _, _, sums = prime_forces(self.kernels, self.flags, arrays, self.bodies, pairs, self.params)
        self._keep_sums(sums)

    # ------------------------------------------------------------------ looking
    @property
    def contact_count(self) -> int:
        return int(self.state.totals.contacts)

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
        lo = np.array([0.0, min(0.0, self.params.base_y - 1.0)])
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
            gx, gy = self.params.gx, self.params.gy
            x_unwrapped = s.x[:n, 0]
            if s.image is not None:
                x_unwrapped = x_unwrapped + s.image[:n] * self.config.domain.length
            pe = -float(np.sum(m * (gx * x_unwrapped + gy * s.x[:n, 1])))
        totals = s.totals
        return {
            "kinetic_energy_translational": ke,
            "kinetic_energy_rotational": ke_rot,
            "potential_energy": pe,
            "elastic_energy": float(totals.elastic),
            "dissipated_energy": float(totals.dissipated),
            "contact_count": float(totals.contacts),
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


def _bodies(diameter: np.ndarray, mass: np.ndarray, n_flow: int) -> Bodies:
    """The per-particle constants (fixed particles: 1/m = 1/I = 0)."""
    n = diameter.size
    inv_m = np.zeros(n)
    inv_m[:n_flow] = 1.0 / mass[:n_flow]
    inertia = mass * diameter**2 / 8.0  # disk: I = m d^2 / 8
    inv_I = np.zeros(n)
    inv_I[:n_flow] = 1.0 / inertia[:n_flow]
    return Bodies(diameter, diameter / 2, mass, inv_m, inertia, inv_I)
