"""Effect-independent numba kernels: the Verlet neighbour list and its history transfer.

The neighbour search never assumes a box height: particles are binned into columns in x only
(a periodic or bounded direction) and sorted by y inside each column, so neighbours are found
by a scan of three columns' y-windows. A particle thrown to y = 1e9 costs one more entry at the
end of its column, not a dense grid up to its height.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from granflow_dem._flags import INNER_FLAGS, NUMBA_FLAGS

#: largest |coordinate| accepted (the cell arithmetic stays exact in float64 and int64)
MAX_COORD = 2.0**52


@njit(**INNER_FLAGS)
def _lower_bound(a, lo, hi, value):
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(**INNER_FLAGS)
def _first_at_least(a, lo, hi, value):
    """First index in a[lo:hi] (sorted) with a[k] >= value: a linear scan in the short
    columns of a flow (a few disks; a binary search's unpredictable branches cost more),
    bisection in tall ones."""
    if hi - lo > 16:
        return _lower_bound(a, lo, hi, value)
    while lo < hi and a[lo] < value:
        lo += 1
    return lo


@njit(**INNER_FLAGS)
def _neighbour_column(c_own, dc, ncols, ncx, periodic):
    """Column number ``dc`` of the (up to) three around ``c_own``, wrapped when periodic;
    -1 past the edge of a bounded box."""
    c = c_own + dc - 1 if ncols == 3 else dc
    if periodic:
        if c < 0:
            c += ncx
        elif c >= ncx:
            c -= ncx
    elif c < 0 or c >= ncx:
        return -1
    return c


@njit(**NUMBA_FLAGS)
def build_pairs(x, rad, n_flow, skin, length, periodic):
    """All pairs (i, j), i < j, i a flowing particle, whose gap is below ``skin``.

    Returns ``(pair_i, pair_j)`` sorted by (i, j), or two empty arrays and ``ok = False`` when a
    position is not finite or beyond ``MAX_COORD``.
    """
    n = x.shape[0]
    empty = np.empty(0, np.int64)
    if n_flow == 0:
        return empty, empty, True
    rmax = 0.0
    xmin = math.inf
    xmax = -math.inf
    for i in range(n):
        xi = x[i, 0]
        if not (abs(xi) < MAX_COORD and abs(x[i, 1]) < MAX_COORD):
            return empty, empty, False
        rmax = max(rmax, rad[i])
        xmin = min(xmin, xi)
        xmax = max(xmax, xi)
    cell = 2.0 * rmax + skin  # any pair within reach sits in the same or a neighbouring column
    if periodic:
        ncx = max(int(length // cell), 1)
        x0 = 0.0
        cell_x = length / ncx
    else:
        span = xmax - xmin
        # at most n columns: a particle flying far in x widens the columns, never the memory
        ncx = max(min(int(span // cell), n), 1)
        x0 = xmin
        cell_x = span / ncx if span > 0.0 else 1.0
    inv_cx = 1.0 / cell_x
    col = np.empty(n, np.int64)
    start = np.zeros(ncx + 1, np.int64)
    for i in range(n):
        c = int(math.floor((x[i, 0] - x0) * inv_cx))
        if periodic:
            c %= ncx
        elif c >= ncx:
            c = ncx - 1
        col[i] = c
        start[c + 1] += 1
    for c in range(ncx):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        c = col[i]
        order[fill[c]] = i
        fill[c] += 1
    # sort each column by y: insertion sort for the few disks of a flow's column, a merge sort
    # for tall ones
    ys = np.empty(n)
    for c in range(ncx):
        a = start[c]
        b = start[c + 1]
        if b - a > 24:
            seg = order[a:b].copy()
            yseg = np.empty(b - a)
            for k in range(b - a):
                yseg[k] = x[seg[k], 1]
            idx = np.argsort(yseg, kind="mergesort")
            for k in range(b - a):
                order[a + k] = seg[idx[k]]
                ys[a + k] = yseg[idx[k]]
        else:
            for k in range(a, b):
                j = order[k]
                yj = x[j, 1]
                m = k
                while m > a and ys[m - 1] > yj:
                    ys[m] = ys[m - 1]
                    order[m] = order[m - 1]
                    m -= 1
                ys[m] = yj
                order[m] = j
    half = 0.5 * length
    ncols = 3 if ncx >= 3 else ncx
    # pass 1: an upper bound on the pairs, so the output is allocated once and never grown
    # inside the loop (a reassigned array costs numba reference counting on every access):
    # every disk of the neighbour columns, a few loads per particle; where that is large
    # (tall columns), their y-windows, which cost two searches per column (a third of a
    # flow's rebuild at N = 10^3)
    cap = 0
    for i in range(n_flow):
        for dc in range(ncols):
            c = _neighbour_column(col[i], dc, ncols, ncx, periodic)
            if c >= 0:
                cap += start[c + 1] - start[c]
    if cap > 16 * n + 1024:
        cap = _window_count(x, rad, n_flow, skin, rmax, col, start, ys, ncx, ncols, periodic)
    out_i = np.empty(cap, np.int64)
    out_j = np.empty(cap, np.int64)
    n_out = 0
    for i in range(n_flow):
        xi = x[i, 0]
        yi = x[i, 1]
        ri = rad[i]
        reach_max = ri + rmax + skin
        first = n_out
        for dc in range(ncols):
            c = _neighbour_column(col[i], dc, ncols, ncx, periodic)
            if c < 0:
                continue
            k = _first_at_least(ys, start[c], start[c + 1], yi - reach_max)
            end = start[c + 1]
            ytop = yi + reach_max
            while k < end and ys[k] < ytop:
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
                    # insertion keeps this particle's js sorted: pairs come out by (i, j)
                    m = n_out
                    while m > first and out_j[m - 1] > j:
                        out_j[m] = out_j[m - 1]
                        m -= 1
                    out_j[m] = j
                    out_i[n_out] = i
                    n_out += 1
    return out_i[:n_out].copy(), out_j[:n_out].copy(), True


@njit(**INNER_FLAGS)
def _window_count(x, rad, n_flow, skin, rmax, col, start, ys, ncx, ncols, periodic):
    """The disks in the y-windows of every flowing particle's neighbour columns (build_pairs'
    bound on the pairs where the columns are tall)."""
    cap = 0
    for i in range(n_flow):
        yi = x[i, 1]
        reach_max = rad[i] + rmax + skin
        for dc in range(ncols):
            c = _neighbour_column(col[i], dc, ncols, ncx, periodic)
            if c < 0:
                continue
            lo = _first_at_least(ys, start[c], start[c + 1], yi - reach_max)
            cap += _first_at_least(ys, lo, start[c + 1], yi + reach_max) - lo
    return cap


@njit(**INNER_FLAGS)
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
