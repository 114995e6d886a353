"""Keep particles that are near in space near in memory (large scenes only).

Above ``REORDER_MIN_FLOW`` flowing particles the state outgrows the caches, and list partners
scattered at random through memory cost a cache and TLB miss per gather. Every
``REORDER_EVERY`` steps, counted from step 0 (so where a run is cut into calls never matters:
the renumbering is a function of the state at a fixed step), the flowing particles are
renumbered in x-column, then y, order, with the neighbour list and every per-particle array.
``State.order`` records which input particle each slot holds; everything the engine hands out
(frames, ids, error messages) is in input order. Renumbering changes the order in which forces
are summed, so a renumbered run agrees with an unrenumbered one to round-off, not bit for bit;
with itself (resumed or not, any skin) it agrees bit for bit.
"""

from __future__ import annotations

import numpy as np

#: renumber scenes with at least this many flowing particles (the kick-drift blocking
#: threshold: below it the whole state sits in L2 and renumbering buys nothing)
REORDER_MIN_FLOW = 8193
#: steps between renumberings: a flow shears its neighbourhoods apart slowly (a few
#: diameters per tau), and a renumbering costs about as much as a list rebuild
REORDER_EVERY = 4096


def spatial_permutation(x: np.ndarray, n_flow: int, cell: float) -> np.ndarray | None:
    """Order of the flowing particles by x column of width ``cell``, then by y; None when
    they are in that order already."""
    xs = x[:n_flow, 0]
    column = np.floor((xs - xs.min()) / cell) if n_flow else xs
    perm = np.lexsort((x[:n_flow, 1], column))
    if np.array_equal(perm, np.arange(n_flow)):
        return None
    return perm


def renumber_pairs(
    pair_i: np.ndarray, pair_j: np.ndarray, pair_xi: np.ndarray | None, new_index: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The neighbour list under new particle numbers, again with i < j and sorted by (i, j).

    A spring keeps its value when a pair's two ends swap: its tangential velocity
    (v_i - v_j) . t, t = z x n, n pointing at i, is the same seen from either end.
    """
    a = new_index[pair_i]
    b = new_index[pair_j]
    swap = a > b
    lo = np.where(swap, b, a)
    hi = np.where(swap, a, b)
    by_pair = np.lexsort((hi, lo))
    xi = pair_xi[by_pair] if pair_xi is not None else None
    return (
        np.ascontiguousarray(lo[by_pair]),
        np.ascontiguousarray(hi[by_pair]),
        None if xi is None else np.ascontiguousarray(xi),
    )
