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


@njit(inline="always")
def minimum_image(dx, length, half):
    """A periodic x difference brought within half a box of zero, by one length at most
    (positions are wrapped into [0, L), so one suffices)."""
    if dx > half:
        return dx - length
    if dx < -half:
        return dx + length
    return dx


@njit(**NUMBA_FLAGS)
def build_pairs(x, rad, n_flow, skin, length, periodic):
    """All pairs (i, j), i < j, i a flowing particle, whose gap is below ``skin``.

    Returns ``(pair_i, pair_j)`` sorted by (i, j), or two empty arrays and ``ok = False`` when a
    position is not finite or beyond ``MAX_COORD``.

    Each pair is found once (a half shell): the particles are binned into columns in x at
    least one reach wide and sorted by y in each, and each particle is paired with those
    above it in its own column and those within one reach in y in the next column (two
    sorted lists walked together), then the pairs are sorted by (i, j). Every candidate is
    within one reach in y of its partner, so every pair within reach is a candidate
    (``_scan``), and whether it is a pair is decided as the brute-force test decides it.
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
    # the largest reach: any pair within reach sits in the same or a neighbouring column
    cell = 2.0 * rmax + skin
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
    columns = _columns(x, ncx, x0, 1.0 / cell_x, periodic)
    box = (n_flow, skin, length, periodic)
    # the output is allocated before the scan, which only counts the pairs past its end, and
    # is scanned again into arrays of the size counted (a flow has a few pairs a particle):
    # an array reassigned inside the scan would cost numba reference counting on every access
    # (each one place longer than it holds: _pair's spare place)
    cap = 4 * n + 1024
    found_i = np.empty(cap + 1, np.int64)
    found_j = np.empty(cap + 1, np.int64)
    count = _scan(x, rad, box, cell, columns, found_i, found_j)
    if count > cap:
        found_i = np.empty(count + 1, np.int64)
        found_j = np.empty(count + 1, np.int64)
        _scan(x, rad, box, cell, columns, found_i, found_j)
    return _sorted_pairs(found_i, found_j, count, n_flow)


@njit(**INNER_FLAGS)
def _columns(x, ncx, x0, inv_cx, periodic):
    """The particles binned into ``ncx`` columns in x and sorted by y in each: (the particles
    in that order, their y, each column's first entry and, last, the end)."""
    n = x.shape[0]
    col = np.empty(n, np.int64)
    start = np.zeros(ncx + 1, np.int64)
    for i in range(n):
        c = int(math.floor((x[i, 0] - x0) * inv_cx))
        if periodic:
            # x is in [0, L) but for rounding: one add or subtract, not an integer division
            if c >= ncx:
                c -= ncx
            elif c < 0:
                c += ncx
            if c < 0 or c >= ncx:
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
    return order, ys, start


@njit(**INNER_FLAGS)
def _scan(x, rad, box, window, columns, found_i, found_j):
    """The pairs (i, j), i < j, i flowing, within reach, each once and in no particular
    order, into ``found_i`` / ``found_j`` as far as they go (but their last place, _pair's
    spare); returns how many there are.
    ``box``: (n_flow, skin, length, periodic); ``columns``: ``_columns``' result.

    A pair within reach is within ``window`` (the largest reach, 2 rmax + skin: the column
    width) in y, as computed: |dy| < reach <= window in floating point too (r_i + r_j <=
    rmax + rmax, and rounding is monotonic), and the walks below test
    ``dy`` itself. So each particle k of a column pairs with the particles above it in the
    column while their dy is below the window, and with the next column's (periodic: the
    first after the last, if there are three or more) from the first whose dy is above
    -window on: that first one only moves up as k does, so the two columns are walked
    together."""
    order, ys, start = columns
    periodic = box[3]
    ncx = start.size - 1
    count = 0
    for c in range(ncx):
        a1 = start[c + 1]
        c2 = c + 1  # the next column, -1 for none
        if c2 == ncx:
            c2 = 0 if periodic and ncx > 2 else -1
        b0 = start[c2] if c2 >= 0 else 0
        b1 = start[c2 + 1] if c2 >= 0 else 0
        for k in range(start[c], a1):
            yk = ys[k]
            p = order[k]
            m = k + 1
            while m < a1 and ys[m] - yk < window:
                count = _pair(x, rad, box, p, order[m], count, found_i, found_j)
                m += 1
            while b0 < b1 and yk - ys[b0] >= window:
                b0 += 1
            m = b0
            while m < b1 and ys[m] - yk < window:
                count = _pair(x, rad, box, p, order[m], count, found_i, found_j)
                m += 1
    return count


@njit(inline="always")
def _pair(x, rad, box, a, b, count, found_i, found_j):
    """Particles a and b as a candidate: written (as i < j) when i is flowing and they are
    within reach + skin (``box``: n_flow, skin, length, periodic); returns the count of pairs
    found so far."""
    n_flow, skin, length, periodic = box
    half = 0.5 * length
    i = a if a < b else b
    j = b if a < b else a
    if i >= n_flow:
        return count
    dx = x[i, 0] - x[j, 0]
    if periodic:
        dx = minimum_image(dx, length, half)
    dy = x[i, 1] - x[j, 1]
    reach = rad[i] + rad[j] + skin
    # written whether or not it is a pair, and counted only if it is: about one candidate in
    # seven is, unpredictably, and the next one overwrites a candidate left uncounted. The
    # arrays' last place is a spare one that takes every write past the others, so the pairs
    # kept are never overwritten (a count past them says to scan again: build_pairs)
    spare = found_i.size - 1
    place = count if count < spare else spare
    found_i[place] = i
    found_j[place] = j
    count += dx * dx + dy * dy < reach * reach
    return count


@njit(**INNER_FLAGS)
def _sorted_pairs(found_i, found_j, count, n_flow):
    """The first ``count`` pairs found, sorted by (i, j): counted by i, and each particle's
    js kept sorted by insertion (a particle has a few). Returns (pair_i, pair_j, True)."""
    first = np.zeros(n_flow + 1, np.int64)
    for k in range(count):
        first[found_i[k] + 1] += 1
    for i in range(n_flow):
        first[i + 1] += first[i]
    pair_i = np.empty(count, np.int64)
    pair_j = np.empty(count, np.int64)
    fill = first.copy()
    for k in range(count):
        i = found_i[k]
        j = found_j[k]
        q = fill[i]
        fill[i] = q + 1
        pair_i[q] = i
        while q > first[i] and pair_j[q - 1] > j:
            pair_j[q] = pair_j[q - 1]
            q -= 1
        pair_j[q] = j
    return pair_i, pair_j, True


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
