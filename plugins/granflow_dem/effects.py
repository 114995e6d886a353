"""The DEM engine's effects table: every constant compiled into the time loop, and its state.

One row per constant of the generated flag block (``FRICTION``, ``THREADS``, ...).
Everything else is derived from this table, nowhere written out again:

- the kernel flags of a scene (:func:`kernel_flags`, the :class:`KernelFlags` it returns);
- the flag block of each specialised copy of the kernel (``KernelFlags.block``, written by
  :mod:`granflow_dem.specialise`);
- the engine's capabilities (the scene effects the rows name, :data:`CAPABILITIES`);
- the state: which arrays exist for which flags (an array exists when its row's flag and the
  flags in its ``also`` are all on), their shapes, types and initial values
  (:func:`granflow_dem.state.allocate`), the named tuple the kernels take them in
  (:class:`granflow_dem.layout.Arrays`), and which of them the renumbering of a large scene
  permutes (rows ``particles`` and ``flowing``) and renumbers (``pairs``); a checkpoint holds
  every array that exists.

The words a scene file may list in ``effects`` are the core's (:mod:`granflow.scene`, shared
by every engine); a row's ``effect`` names one of them. How to add an effect: docs/dem.md,
"Adding an effect".
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, make_dataclass
from typing import Any

import numpy as np

from granflow.scene import EFFECTS as SCENE_EFFECTS
from granflow_dem import reorder

#: the size names a shape may use (granflow_dem.state.Sizes): one row per particle (flowing,
#: then fixed), per flowing particle, per neighbour-list pair; base spring slots per particle
PARTICLES, FLOWING, PAIRS, SLOTS = "particles", "flowing", "pairs", "slots"
#: the rows a renumbering of the particles moves (granflow_dem.simulation._reorder)
PER_PARTICLE = (PARTICLES, FLOWING)


@dataclass(frozen=True)
class StateArray:
    """One state array: ``shape`` by size names (the first is its rows) and numbers."""

    name: str
    shape: tuple[str | int, ...]
    doc: str
    dtype: type = np.float64
    #: the initial value: a number, or the name of an initial condition (granflow_dem.state)
    start: float | str = 0.0
    #: further flags that must be on (tq: ROTATION and FRICTION)
    also: tuple[str, ...] = ()

    @property
    def rows(self) -> str | int:
        return self.shape[0]


@dataclass(frozen=True)
class Row:
    """A constant of the kernel: its value for a scene, the effect it implements, its state."""

    flag: str
    doc: str
    #: the type of the constant: a switch (bool) or a number (int)
    kind: type = bool
    #: the scene effect that turns it on (declared a capability), None for an option
    effect: str | None = None
    #: the value for a scene: ``rule(config, n_flow)``; default: whether ``effect`` is listed
    rule: Callable[[Any, int], bool | int] | None = None
    state: tuple[StateArray, ...] = ()

    def value(self, config, n_flow: int) -> bool | int:
        if self.rule is not None:
            on = self.rule(config, n_flow)
            return on and config.has(self.effect) if self.effect is not None else on
        return config.has(self.effect)


def _large(config, n_flow: int) -> bool:
    """A large scene: renumbered (granflow_dem.reorder) and stepped by the threaded loop."""
    return n_flow >= reorder.REORDER_MIN_FLOW and config.has("normal_contact")


#: always there, whatever the flags: positions x(t), half-step velocities v(t - dt/2) and the
#: forces f(t) of the current state (flowing particles first, then fixed ones)
CORE_STATE = (
    StateArray("x", (PARTICLES, 2), "positions (x wrapped into [0, L) when periodic)", start="x"),
    StateArray("v", (PARTICLES, 2), "half-step velocities; 0 for fixed particles", start="v"),
    StateArray("f", (PARTICLES, 2), "contact forces of the current positions"),
)

#: Two of the contact law's conventions, ``contact.clip_normal_force`` and
#: ``damping_convention``, are not rows: they are switches of the law (``_layout.Params``,
#: read in each contact), so scenes that differ only in them run one compiled kernel. They need
#: no state and touch a few dozen contacts a step. The onset quadrature stays a row: it also
#: widens every pair's and base disk's screen (docs/performance.md, "The test suite's
#: compiles", has both measured).
TABLE: tuple[Row, ...] = (
    Row("GRAVITY", "g (sin θ, −cos θ) in every kick", effect="gravity"),
    Row(
        "CONTACT",
        "disk–disk spring-dashpot and the Verlet neighbour list",
        effect="normal_contact",
        state=(
            StateArray("x_build", (PARTICLES, 2), "positions at the last list build", start="x"),
            StateArray("pair_i", (PAIRS,), "neighbour list: first particle", np.int64),
            StateArray("pair_j", (PAIRS,), "neighbour list: second particle (j > i)", np.int64),
        ),
    ),
    Row(
        "FRICTION",
        "Cundall–Strack springs (per neighbour-list entry, base contact, wall and lid)",
        effect="tangential_friction",
        state=(
            StateArray("pair_xi", (PAIRS,), "spring of each neighbour-list pair"),
            StateArray(
                "base_j",
                (FLOWING, SLOTS),
                "base disk of each spring slot, -1 free (a held spring in slot 0 first)",
                np.int32,
                start=-1,
                also=("BASE",),
            ),
            StateArray("base_xi", (FLOWING, SLOTS), "base springs", also=("BASE",)),
            StateArray("wall_xi", (PARTICLES,), "flat-wall springs", also=("WALL",)),
            StateArray("lid_xi", (PARTICLES,), "lid springs", also=("LID",)),
        ),
    ),
    Row(
        "ROTATION",
        "spins; with friction, torques and their integration",
        effect="rotation",
        state=(
            StateArray("w", (PARTICLES,), "half-step spins; 0 for fixed particles", start="w"),
            StateArray("tq", (PARTICLES,), "torques of the current state", also=("FRICTION",)),
        ),
    ),
    Row(
        "BASE",
        "regular bumpy base (contacts from x / spacing, no list; a disordered base is fixed "
        "particles in the list)",
        effect="bumpy_base",
        rule=lambda config, n_flow: config.base.layout == "regular",
    ),
    Row("WALL", "flat wall below at wall.y", effect="flat_wall"),
    Row("LID", "flat lid above at lid.y", effect="lid"),
    Row(
        "PERIODIC",
        "periodic x with length L, image counters for the unwrapped x",
        effect="periodic_x",
        state=(StateArray("image", (PARTICLES,), "periodic images crossed", np.int64),),
    ),
    Row(
        "ONSET",
        "contact.onset_quadrature: the dashpot and spring weighted by the time in contact",
        rule=lambda config, n_flow: config.contact.onset_quadrature,
    ),
    Row(
        "THREADS",
        "a large scene (reorder.REORDER_MIN_FLOW flowing disks or more, with contacts): "
        "renumbered in space order, its step split between threads in two halves",
        rule=_large,
        state=(
            StateArray("order", (PARTICLES,), "the input particle in each slot", np.int64, "order"),
        ),
    ),
    # tuning of the loop, never changing a number (tests/dem/test_sparse_forces): on for every
    # scene since the nineteenth session, when it made N = 10^3 4-13 % faster
    # (docs/performance.md, "The force marks for every scene"); off, the dense passes are the
    # reference the tests hold the marks to
    Row(
        "SPARSE_FORCES",
        "zero forces and kick spins only where a force was written (marks)",
        rule=lambda config, n_flow: True,
    ),
    Row(
        "FUSED_BLOCK",
        "particles per block of a threaded step (its state stays in L2 from its force passes "
        "to its kick; 256 was 10 % slower)",
        kind=int,
        rule=lambda config, n_flow: 1024,
    ),
    # a measurement, not physics: never on from the scene; the run driver turns it on for
    # profile.contact_stress (Simulation.measure_contacts), and it never changes a number
    Row(
        "CONTACT_STRESS",
        "per-layer contact sums of granflow.stress at the last step of each time-loop call, "
        "or integrated over every stress_every-th step (kernel/stress.py; one (layers, 6) "
        "array per writer of the step)",
        rule=lambda config, n_flow: False,
    ),
)

#: every state array, in the order of the kernels' named tuples
STATE: tuple[StateArray, ...] = CORE_STATE + tuple(a for row in TABLE for a in row.state)
#: which row owns each array (None: always there)
OWNER: dict[str, str | None] = {a.name: None for a in CORE_STATE} | {
    a.name: row.flag for row in TABLE for a in row.state
}
#: the scene effects this engine simulates
CAPABILITIES: frozenset[str] = frozenset(row.effect for row in TABLE if row.effect)

_unknown = CAPABILITIES - SCENE_EFFECTS
if _unknown:  # a row names an effect the scene model does not know (granflow/scene.py)
    raise RuntimeError(f"granflow_dem.effects: unknown scene effects {sorted(_unknown)}")


def _key(self) -> str:
    """The flags as a short string for module names (booleans 0/1, numbers as they are)."""
    return "".join(str(int(v)) if isinstance(v, bool) else "" for v in self._values())


def _block(self) -> str:
    """The flag block of a specialised kernel: one ``NAME = value`` line per row."""
    return "".join(f"{row.flag} = {getattr(self, row.flag.lower())!r}\n" for row in TABLE)


def _values(self) -> tuple:
    return tuple(getattr(self, f.name) for f in fields(self))


def _has(self, name: str) -> bool:
    """Whether the state array ``name`` exists under these flags."""
    owner = OWNER[name]
    if owner is None:
        return True
    spec = next(a for a in STATE if a.name == name)
    return all(getattr(self, flag.lower()) for flag in (owner, *spec.also))


#: what the compiled loop contains: one field per row of TABLE (lower case), frozen and
#: hashable, so it keys the kernel cache
KernelFlags = make_dataclass(
    "KernelFlags",
    [(row.flag.lower(), row.kind) for row in TABLE],
    frozen=True,
    namespace={"key": _key, "block": _block, "_values": _values, "has": _has},
)
KernelFlags.__module__ = __name__


def kernel_flags(config, n_flow: int, **tuning) -> KernelFlags:
    """The flags of a scene with ``n_flow`` flowing particles; ``tuning`` overrides rows by
    their lower-case name (tests: ``sparse_forces=False``, ``fused_block=16``)."""
    values = {row.flag.lower(): row.value(config, n_flow) for row in TABLE}
    return KernelFlags(**{**values, **tuning})
