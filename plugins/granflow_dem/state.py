"""A simulation's state: the arrays of the effects table that its flags call for, and totals.

Which arrays exist, their shapes and initial values come from granflow_dem.effects.STATE;
nothing here names an array but the placeholders' rule. An array of an effect the scene
leaves out is None here and an empty placeholder in the kernels' named tuples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from granflow_dem._layout import NO_TOTALS, Arrays, Pairs, Totals
from granflow_dem.effects import PAIRS, PARTICLES, PER_PARTICLE, STATE, StateArray

NAMES = frozenset(a.name for a in STATE)
_SPEC = {a.name: a for a in STATE}


class State:
    """Everything that evolves: the step, every state array the flags call for (the others are
    None), the totals, and the random generator's state (flowing particles first in every
    per-particle array, then fixed ones)."""

    def __init__(
        self,
        step: int = 0,
        *,
        totals: Totals | None = None,
        rng_state: dict | None = None,
        **arrays: np.ndarray,
    ):
        unknown = set(arrays) - NAMES
        if unknown:
            raise TypeError(f"State: unknown arrays {sorted(unknown)}")
        self.step = step
        self.totals = totals if totals is not None else NO_TOTALS
        self.rng_state = rng_state if rng_state is not None else {}
        for name in NAMES:
            setattr(self, name, arrays.get(name))

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays that exist, by name (a checkpoint holds exactly these)."""
        return {a.name: getattr(self, a.name) for a in STATE if getattr(self, a.name) is not None}

    def kernel_arrays(self) -> Arrays:
        """The state as the kernels take it (placeholders for the arrays that do not exist)."""
        return Arrays(*(_or_placeholder(getattr(self, n), _SPEC[n]) for n in Arrays._fields))

    def pairs(self) -> Pairs:
        """The neighbour list and its springs as the kernels take them."""
        return Pairs(*(_or_placeholder(getattr(self, n), _SPEC[n]) for n in _PAIR_FIELDS))

    def set_pairs(self, pairs: Pairs) -> None:
        """Keep the list the time loop handed back (only the arrays that exist)."""
        for name, arr in zip(_PAIR_FIELDS, pairs, strict=True):
            if getattr(self, name) is not None:
                setattr(self, name, arr)

    def permute(self, full: np.ndarray, flowing: np.ndarray) -> None:
        """Renumber the particles: slot k takes what slot ``full[k]`` held (``flowing``: the
        same for the first n_flow slots). Every per-particle array moves; the neighbour list
        is renumbered separately (granflow_dem.reorder.renumber_pairs)."""
        for spec in STATE:
            arr = getattr(self, spec.name)
            if arr is not None and spec.rows in PER_PARTICLE:
                rows = full if spec.rows == PARTICLES else flowing
                setattr(self, spec.name, np.ascontiguousarray(arr[rows]))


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


def names_for(flags) -> list[str]:
    """The arrays that exist under ``flags``."""
    return [a.name for a in STATE if flags.has(a.name)]


def totals_from(saved) -> Totals:
    """The totals of a saved state (``total_<name>`` entries; a state saved before they had
    names holds them in the array ``acc``: dissipated, elastic, contacts, rebuilds)."""
    if "acc" in saved and "total_dissipated" not in saved:
        values = [saved["acc"][k] for k in range(len(NO_TOTALS))]
    else:
        values = [saved[f"total_{name}"] for name in Totals._fields]
    return Totals(*(type(zero)(v) for zero, v in zip(NO_TOTALS, values, strict=True)))


_PAIR_FIELDS = ("pair_i", "pair_j", "pair_xi")
assert all(_SPEC[n].rows == PAIRS for n in _PAIR_FIELDS) and len(Pairs._fields) == 3


def _or_placeholder(arr: np.ndarray | None, spec: StateArray) -> np.ndarray:
    if arr is not None:
        return arr
    return np.empty((0,) * len(spec.shape), spec.dtype)


@dataclass
class Start:
    """What a fresh state is made from: sizes by name, and the initial conditions."""

    sizes: dict[str, int]
    conditions: dict[str, np.ndarray] = field(default_factory=dict)


def allocate(flags, start: Start) -> State:
    """A fresh state at step 0: every array that ``flags`` call for, shaped by ``start.sizes``
    and filled with its initial value (a number, or a named initial condition, copied)."""
    arrays = {}
    for spec in STATE:
        if not flags.has(spec.name):
            continue
        shape = tuple(start.sizes[s] if isinstance(s, str) else s for s in spec.shape)
        if isinstance(spec.start, str):
            arr = np.array(start.conditions[spec.start], dtype=spec.dtype, order="C")
            if arr.shape != shape:
                raise ValueError(f"initial {spec.start!r} has shape {arr.shape}, not {shape}")
        else:
            arr = np.full(shape, spec.start, dtype=spec.dtype)
        arrays[spec.name] = arr
    return State(**arrays)
