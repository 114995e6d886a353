"""Effect-independent numba kernels: the Verlet neighbour list and its history transfer.

The neighbour search never assumes a box height: cells are hashed from their integer
coordinates and found by sorting the hashes, so a particle thrown to y = 1e9 costs one more
entry in a sorted array, not a dense grid up to its height.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from granflow_dem._flags import NUMBA_FLAGS

#: largest |y| / cell size the integer cell coordinates may take (well inside int64)
MAX_CELL_COORD = 2.0**52


@njit(**NUMBA_FLAGS)
def _cell_key(cx, cy):
    # A hash, not an index: two cells may share a key. That only adds candidates, which the
    # distance test rejects, and duplicate candidates, which build_pairs removes.
    return (np.uint64(cx) * np.uint64(0x9E3779B97F4A7C15)) ^ (
        np.uint64(cy) * np.uint64(0xC2B2AE3D27D4EB4F)
    )


@njit(**NUMBA_FLAGS)
def build_pairs(x, rad, n_flow, skin, length, periodic):
    """All pairs (i, j), i < j, i a flowing particle, whose gap is below ``skin``.

    Returns ``(pair_i, pair_j)`` sorted by (i, j), or two empty arrays and ``ok = False`` when a
    position is not finite or too far out for integer cell coordinates.
    """
    n = x.shape[0]
    empty = np.empty(0, np.int64)
    if n_flow == 0:
        return empty, empty, True
    rmax = 0.0
    for i in range(n):
        rmax = max(rmax, rad[i])
    cell = 2.0 * rmax + skin
    ncx = 1
    cell_x = cell
    if periodic:
        ncx = max(int(length // cell), 1)
        cell_x = length / ncx
    half = 0.5 * length
    cxs = np.empty(n, np.int64)
    cys = np.empty(n, np.int64)
    keys = np.empty(n, np.uint64)
    for i in range(n):
        fx = x[i, 0] / cell_x
        fy = x[i, 1] / cell
        if not (abs(fx) < MAX_CELL_COORD and abs(fy) < MAX_CELL_COORD):
            return empty, empty, False
        cx = np.int64(math.floor(fx))
        if periodic:
            cx = cx % ncx
        cy = np.int64(math.floor(fy))
        cxs[i] = cx
        cys[i] = cy
        keys[i] = _cell_key(cx, cy)
    order = np.argsort(keys)
    sorted_keys = keys[order]
    # cell key -> first index into `order`: an open-addressing table, so each of the nine
    # neighbour-cell lookups per particle is O(1) instead of a binary search
    size = 16
    while size < 2 * n:
        size *= 2
    mask = np.uint64(size - 1)
    table_key = np.empty(size, np.uint64)
    table_start = np.full(size, -1, np.int64)
    for k in range(n):
        if k > 0 and sorted_keys[k] == sorted_keys[k - 1]:
            continue
        slot = sorted_keys[k] & mask
        while table_start[slot] >= 0:
            slot = (slot + np.uint64(1)) & mask
        table_key[slot] = sorted_keys[k]
        table_start[slot] = k

    cap = max(16, 4 * n_flow)
    out_i = np.empty(cap, np.int64)
    out_j = np.empty(cap, np.int64)
    n_out = 0
    buf = np.empty(64, np.int64)
    for i in range(n_flow):
        nb = 0
        xi = x[i, 0]
        yi = x[i, 1]
        ri = rad[i]
        for ddy in range(-1, 2):
            for ddx in range(-1, 2):
                cx = cxs[i] + ddx
                if periodic:
                    cx = cx % ncx
                key = _cell_key(cx, cys[i] + ddy)
                slot = key & mask
                k = n  # not found: an empty cell
                while table_start[slot] >= 0:
                    if table_key[slot] == key:
                        k = table_start[slot]
                        break
                    slot = (slot + np.uint64(1)) & mask
                while k < n and sorted_keys[k] == key:
                    j = order[k]
                    k += 1
                    if j <= i:
                        continue
                    dx = xi - x[j, 0]
                    if periodic:
                        if dx > half:
                            dx -= length
                        elif dx < -half:
                            dx += length
                    dy = yi - x[j, 1]
                    reach = ri + rad[j] + skin
                    if dx * dx + dy * dy < reach * reach:
                        if nb == buf.size:
                            bigger = np.empty(2 * nb, np.int64)
                            bigger[:nb] = buf
                            buf = bigger
                        buf[nb] = j
                        nb += 1
        if nb == 0:
            continue
        js = np.sort(buf[:nb])
        if n_out + nb > cap:
            cap = max(2 * cap, n_out + nb)
            grown_i = np.empty(cap, np.int64)
            grown_j = np.empty(cap, np.int64)
            grown_i[:n_out] = out_i[:n_out]
            grown_j[:n_out] = out_j[:n_out]
            out_i = grown_i
            out_j = grown_j
        last = -1
        for j in js:
            if j != last:  # hash collisions or a narrow periodic box can list a cell twice
                out_i[n_out] = i
                out_j[n_out] = j
                n_out += 1
                last = j
    return out_i[:n_out].copy(), out_j[:n_out].copy(), True


@njit(**NUMBA_FLAGS)
def transfer_history(old_i, old_j, old_xi, new_i, new_j):
    """Tangential springs of the old list moved onto the new list (both sorted by (i, j)).

    A pair in contact is always within the skin, so no live spring can be lost.
    """
    new_xi = np.zeros(new_i.size)
    p = 0
    n_old = old_i.size
    for q in range(new_i.size):
        a = new_i[q]
        b = new_j[q]
        while p < n_old and (old_i[p] < a or (old_i[p] == a and old_j[p] < b)):
            p += 1
        if p < n_old and old_i[p] == a and old_j[p] == b:
            new_xi[q] = old_xi[p]
    return new_xi
