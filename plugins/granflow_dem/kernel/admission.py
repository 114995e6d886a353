"""The particles a one-thread boundary pass visits, admitted as the neighbour list ages.

A list build knows, for each particle listed near a boundary (``near_boundaries``), its gap:
its distance from the nearest base disk, the wall or the lid, less its reach, at the build's
positions. No particle has moved more than ``moved`` since (the time loop's bound,
kernel/step.py), so a particle can come within reach of a boundary (or of its onset band)
only once its gap is below ``moved + band``. In MN01's young flow ~490 disks are listed near
the base and ~30 are within reach of a base disk at a step, while the bound averages a third
of the skin: the test of each of the others (is it within reach?) was over half the pass.

So each build sorts the listed particles into buckets of gap (a counting sort,
``N_BUCKETS``), and each step admits the buckets whose lower edge the bound has passed; an
admitted particle stays admitted until the next build. A particle that holds a spring is
admitted at once (only a pass that visits it drops the spring of a contact that ended), and
one that gets a spring later was within reach, so admitted, then. The pass visits the
admitted particles in increasing order: each one left out is one it would have passed over
at its first test, so the forces, the springs and the tallies are those of a pass over every
listed particle, added in the same order, to the bit.
"""

import math

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros

from granflow_dem._flags import INNER_BORROWING_FLAGS, INNER_FLAGS
from granflow_dem._layout import Admission

from .boundaries import nearest_base_dx
from .flags import BASE, FRICTION, LID, WALL
from .marks import mark

#: buckets of gap: bucket 0 holds the particles admitted at the build (within reach, or
#: holding a spring), bucket b >= 1 the gaps in [(b - 1) w, b w), w = skin / (N_BUCKETS - 2),
#: the last one every larger gap (at most a skin apart: the band and the bound are half a
#: skin each, so the last bucket is admitted only when both are near it)
N_BUCKETS = 16
#: the relative margin on each gap for the rounding of its computation and of the pass's own
_ROUNDING = 1e-9


@njit(**INNER_FLAGS)
def new_admission(n_flow):
    """The admission of a time loop call's particles (sorted at each list build)."""
    return Admission(
        np.empty(n_flow, np.int32),
        np.empty(n_flow, np.int32),
        np.zeros(N_BUCKETS + 1, np.int64),
        np.zeros(N_BUCKETS, np.int64),
        np.zeros((n_flow + 63) // 64, np.uint64),
        np.empty(n_flow, np.int32),
        np.zeros(2, np.int64),
    )


@njit(inline="always")
def _bucket(gap, width):
    """The bucket of a gap (a gap that is not a number is admitted at once)."""
    if not gap >= 0.0:
        return 0
    q = gap / width
    if q >= N_BUCKETS - 2:
        return N_BUCKETS - 1
    return 1 + int(q)


@njit(inline="always")
def _lower_edge(b, width):
    return -math.inf if b == 0 else (b - 1) * width


@njit(**INNER_FLAGS)
def sort_listed(adm, arrays, rad, params, listed, n_listed):
    """Sort the ``n_listed`` particles ``listed`` near a boundary into buckets of their gap
    to the nearest boundary at the build's positions; nothing is admitted yet. Returns the
    reach at which ``admit`` has a bucket to admit (-inf: the first at once)."""
    x_build = arrays.x_build
    base_j, wall_xi, lid_xi = arrays.base_j, arrays.wall_xi, arrays.lid_xi
    width = params.skin / (N_BUCKETS - 2)
    inv_spacing = 1.0 / params.base_spacing if BASE else 1.0
    bucket_of = adm.bucket_of
    starts = adm.starts
    for b in range(N_BUCKETS + 1):
        starts[b] = 0
    for k in range(n_listed):
        i = listed[k]
        xi = x_build[i, 0]
        yi = x_build[i, 1]
        ri = rad[i]
        gap = math.inf
        held = False
        if BASE:
            dxn = nearest_base_dx(xi, params, inv_spacing)
            dyb = yi - params.base_y
            gap = math.sqrt(dxn * dxn + dyb * dyb) - (ri + params.base_radius)
            held = FRICTION and base_j[i, 0] >= 0  # slot 0 holds a spring whenever any does
        if WALL:
            gap = min(gap, yi - ri - params.wall_y)
            held = held or (FRICTION and wall_xi[i] != 0.0)
        if LID:
            gap = min(gap, params.lid_y - yi - ri)
            held = held or (FRICTION and lid_xi[i] != 0.0)
        gap -= _ROUNDING * (1.0 + abs(xi) + abs(yi) + ri)
        b = 0 if held else _bucket(gap, width)
        bucket_of[k] = b
        starts[b + 1] += 1
    for b in range(N_BUCKETS):
        starts[b + 1] += starts[b]
    fill = adm.fill
    for b in range(N_BUCKETS):
        fill[b] = starts[b]
    by_bucket = adm.by_bucket
    for k in range(n_listed):
        b = bucket_of[k]
        by_bucket[fill[b]] = listed[k]
        fill[b] += 1
    bits = adm.bits
    for q in range(bits.size):
        bits[q] = 0
    adm.count[0] = 0
    adm.count[1] = 0
    return -math.inf


# (no reference counts: it allocates nothing, and its caller holds every array it takes)
@njit(**INNER_BORROWING_FLAGS)
def admit(adm, reach, skin):
    """Admit every bucket whose lower edge is below ``reach`` (how far a gap may have closed
    by now: the module docstring). Returns (how many particles are admitted, which are
    ``adm.order[:count]`` in increasing order; the reach at which the next bucket is due, inf
    for none). The time loop calls it only when that reach is passed: a call costs its
    caller two reference counts per array of ``adm``."""
    width = skin / (N_BUCKETS - 2)
    b = adm.count[1]
    if b < N_BUCKETS and _lower_edge(b, width) < reach:
        starts = adm.starts
        by_bucket = adm.by_bucket
        bits = adm.bits
        first = b
        while b < N_BUCKETS and _lower_edge(b, width) < reach:
            b += 1
        adm.count[1] = b
        if starts[b] > starts[first]:  # new particles: the order again, from the bits
            for k in range(starts[first], starts[b]):
                mark(bits, by_bucket[k])
            order = adm.order
            n = 0
            for q in range(bits.size):
                word = bits[q]
                while word != 0:
                    order[n] = (q << 6) + trailing_zeros(word)
                    word &= word - np.uint64(1)
                    n += 1
            adm.count[0] = n
    due = _lower_edge(b, width) if b < N_BUCKETS else math.inf
    return adm.count[0], due
