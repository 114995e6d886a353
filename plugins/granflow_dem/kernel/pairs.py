"""Disk-disk forces from the Verlet neighbour list (flowing pairs and flowing-fixed pairs)."""

import math

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros  # (numba's own, as kernel/marks.py)

from granflow_dem._flags import LLVM_INLINED_FLAGS
from granflow_dem._kernels import minimum_image
from granflow_dem._layout import Tally

from .contact import contact_law, law_of
from .flags import (
    CONTACT_STRESS,
    FRICTION,
    GRAVITY,
    ONSET,
    PERIODIC,
    ROTATION,
    SPARSE_FORCES,
    THREADS,
)
from .marks import mark
from .stress import add_contact

#: the end of a ``partners`` range that takes every pair
NO_END = np.int64(2**62)
#: the readings tested into one word of bits (``picked_due``)
WORD = 64


# forceinline: LLVM inlined it into serial_step by its own judgement until the pass grew the
# readings; called, it cost the step numba's reference counts of every array it takes (perf,
# MN01 `lammps`: NRT_incref and NRT_decref 10 % of the samples instead of 3 %)
@njit(**LLVM_INLINED_FLAGS)
def pair_forces(arrays, bodies, pairs, params, forces, sample, rows, partners, readings):
    """Forces of the list entries rows[0] <= p < rows[1], added to ``forces.f_new`` /
    ``tq_new`` (each particle whose force is written is marked in ``forces.mark_new`` in a
    SPARSE_FORCES kernel). Returns the Tally.

    One thread (not THREADS): ``readings`` = (due_at, picked): ``due_at[p]`` is the
    displacement clock's reading (``sample.clock``) before which pair p cannot come within
    its screen; the pairs whose reading is due (``sample.due``) are picked first, into
    ``picked`` (``picked_due``), the others not read at all, and a pair screened and found
    apart gets a new reading from its gap (``gap_bound``). THREADS kernels screen every pair
    of their rows (``readings`` unused).

    With THREADS only the pairs whose j lies in [partners[0], partners[1]) are taken (the
    threaded step splits the list between threads by the particles each may write);
    otherwise every pair of the rows. ``arrays.v``/``w`` are drift velocities; the dashpots
    use v + sample.pred * a_old.
    """
    # (every array out of its tuple here, once: a tuple's array met inside the loop costs
    # numba a reference count on each pass, see docs/dem.md "The kernel's parts")
    x, v, w, rad, inv_m, inv_I = (
        arrays.x,
        arrays.v,
        arrays.w,
        bodies.radius,
        bodies.inv_m,
        bodies.inv_I,
    )
    pair_i, pair_j, pair_xi = pairs.i, pairs.j, pairs.xi
    f_old, tq_old, f_new, tq_new, marks = (
        forces.f_old,
        forces.tq_old,
        forces.f_new,
        forces.tq_new,
        forces.mark_new,
    )
    sums, writer = forces.sums, forces.writer  # CONTACT_STRESS; None: not measured
    grid = (params.layer_y_lo, params.layer_width)
    pred = sample.pred
    law = law_of(params)
    dt = params.dt
    n_flow = params.n_flow
    length = params.length
    half = 0.5 * length
    band = sample.band  # no pair's onset band reaches further (ONSET only)
    j_lo, j_hi = partners
    elastic = 0.0
    dissipated = 0.0
    contacts = 0
    clock = sample.clock
    span = list_span(params)  # (span, 1 / span)
    due_at, picked = readings
    if THREADS:
        n_read = rows[1] - rows[0]
    else:
        n_read = picked_due(due_at, picked, rows[0], rows[1], sample.due)
    for k in range(n_read):
        p = rows[0] + k if THREADS else np.uint32(picked[k])  # (unsigned, as i and j)
        i = np.uint32(pair_i[p])  # unsigned: no negative-index wraparound on every access
        j = np.uint32(pair_j[p])
        if THREADS:
            if j < j_lo or j >= j_hi:
                continue
        dx = x[i, 0] - x[j, 0]
        if PERIODIC:
            dx = minimum_image(dx, length, half)
        dy = x[i, 1] - x[j, 1]
        reach = rad[i] + rad[j]
        r2 = dx * dx + dy * dy
        screen = reach + band if ONSET else reach  # ONSET: the dashpot band, see contact_law
        if r2 >= screen * screen:
            if FRICTION:
                if pair_xi[p] != 0.0:
                    pair_xi[p] = 0.0  # contact ended: its history goes with it
            if not THREADS:
                due_at[p] = clock + 0.5 * gap_bound(r2, reach, span)
            continue
        r = math.sqrt(r2)
        if r > 0.0:
            nx = dx / r
            ny = dy / r
        else:
            nx = 0.0
            ny = 1.0
        delta = reach - r
        flow_j = j < n_flow
        imi = inv_m[i]
        imj = inv_m[j]
        vpx, vpy = _predicted(v[i, 0], v[i, 1], f_old[i, 0], f_old[i, 1], imi, params, pred)
        vhx = v[i, 0]
        vhy = v[i, 1]
        if flow_j:  # (a fixed j is at rest)
            vpx_j, vpy_j = _predicted(v[j, 0], v[j, 1], f_old[j, 0], f_old[j, 1], imj, params, pred)
            vpx -= vpx_j
            vpy -= vpy_j
            vhx -= v[j, 0]
            vhy -= v[j, 1]
        vn = vpx * nx + vpy * ny
        if delta <= 0.0 and (not ONSET or delta <= -0.5 * abs(vn) * dt):
            if FRICTION:
                if pair_xi[p] != 0.0:
                    pair_xi[p] = 0.0
            continue
        vt_h = 0.0
        vt_p = 0.0
        xi_old = 0.0
        if FRICTION:
            vt_h = -vhx * ny + vhy * nx
            vt_p = -vpx * ny + vpy * nx
            if ROTATION:
                wsum_h = rad[i] * w[i]
                wsum_p = rad[i] * (w[i] + pred * tq_old[i] * inv_I[i])
                if flow_j:  # (a fixed j does not spin)
                    wsum_h += rad[j] * w[j]
                    wsum_p += rad[j] * (w[j] + pred * tq_old[j] * inv_I[j])
                vt_h -= wsum_h
                vt_p -= wsum_p
            xi_old = pair_xi[p]
        meff = 1.0 / (imi + imj)  # only for pairs past the onset test
        fn, ft, xi_new, e_el, diss = contact_law(
            delta, vn, vt_h, vt_p, xi_old, meff, law, dt, sample.spring_dt
        )
        # the force on i and, reversed, on a flowing j; torques; the new spring
        fx = fn * nx - ft * ny
        fy = fn * ny + ft * nx
        f_new[i, 0] += fx
        f_new[i, 1] += fy
        if SPARSE_FORCES:
            mark(marks, i)
        if flow_j:
            f_new[j, 0] -= fx
            f_new[j, 1] -= fy
            if SPARSE_FORCES:
                mark(marks, j)
        if FRICTION:
            pair_xi[p] = xi_new
            if ROTATION:
                tq_new[i] -= rad[i] * ft
                if flow_j:
                    tq_new[j] -= rad[j] * ft
        if CONTACT_STRESS:  # i is a, the branch to j is -(dx, dy)
            t_i = -rad[i] * ft if ROTATION else 0.0
            t_j = -rad[j] * ft if ROTATION else 0.0
            add_contact(sums, writer, x[i, 1], (-dx, -dy), (fx, fy), (t_i, t_j), grid)
        elastic += e_el
        dissipated += diss
        if delta > 0.0:
            contacts += 1
    return Tally(elastic, contacts, dissipated)


@njit(inline="always")
def picked_due(due_at, picked, lo, hi, due):
    """The indices lo <= p < hi whose reading is due (not due_at[p] >= due: a NaN is due),
    in increasing order into ``picked``; returns how many.

    Which pairs are due changes from step to step (a tenth of them at a step in MN01), so
    no branch asks it of each one: a branch was mispredicted about once a due pair. The
    tests of 64 readings go into the bits of a word (``due_word``), whose set bits are then
    walked in order. The loop before, which stored every index at the count's place and
    added the test to the count (branch free too), took ~1.8x as long in a /tmp copy of both
    (425 readings, a tenth due); in the step, MN01 `lammps` 1.017x (docs/performance.md)."""
    n = 0
    for first in range(lo, hi, WORD):
        bits = due_word(due_at, None, first, min(WORD, hi - first), due)
        while bits != 0:
            picked[n] = first + trailing_zeros(bits)
            bits &= bits - np.uint64(1)
            n += 1
    return n


@njit(inline="always")
def due_word(due_at, index, first, count, due):
    """A word whose bit q is set when reading ``first + q`` (q < count <= WORD) is due
    (``index``: of entry ``index[first + q]``, read as unsigned; None: of that entry). A
    whole word is tested by a loop of WORD steps, which LLVM unrolls and vectorizes."""
    if count == WORD:
        return _due_bits(due_at, index, first, WORD, due)
    return _due_bits(due_at, index, first, count, due)


@njit(inline="always")
def _due_bits(due_at, index, first, count, due):
    """``due_word``'s bits, the tests of ``count`` readings from ``first``."""
    bits = np.uint64(0)
    for q in range(count):
        k = first + q if index is None else np.uint32(index[first + q])
        bits |= np.uint64(not due_at[k] >= due) << np.uint64(q)
    return bits


@njit(inline="always")
def list_span(params):
    """A bound on r + reach of every list pair, and its reciprocal (gap_bound): a pair was
    within reach + skin at the list build, and no particle has moved half a skin since, so
    r <= reach + 2 skin."""
    span = 4.0 * params.largest_radius + 2.0 * params.skin
    return span, 1.0 / span


@njit(inline="always")
def gap_bound(r2, reach, span):
    """A lower bound on the gap r - reach of two disks r = sqrt(r2) apart, without the square
    root (on the loop's path: it cost the pair pass a tenth of its time): r - reach =
    (r2 - reach^2) / (r + reach), at least (r2 - reach^2) / span while r + reach <= span,
    and more than span - 2 reach beyond it, so the smaller of the two is a bound whatever
    ``span`` (> 2 reach; with its reciprocal, a product in the loop, not a quotient) is;
    the nearer span is to r + reach, the closer to the gap.

    A pair's reading is clock + gap / 2: the clock adds each step's bound on how far any
    particle moved, so a pair's distance closes by at most twice what it adds (a screen band
    is half of it again: run_steps adds it to ``due``)."""
    return min((r2 - reach * reach) * span[1], span[0] - 2.0 * reach)


@njit(inline="always")
def _predicted(vx, vy, fx, fy, im, params, pred):
    """A particle's velocity ``pred`` ahead: v + pred (f / m + g) (the dashpots' velocity)."""
    ax = fx * im
    ay = fy * im
    if GRAVITY:
        ax += params.gx
        ay += params.gy
    return vx + pred * ax, vy + pred * ay
