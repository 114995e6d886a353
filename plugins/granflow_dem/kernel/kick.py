"""The kick and drift of velocity Verlet, and the bounds on speed and displacement.

The kick, drift and checks run as flat loops over the 2 n_flow velocity / position
components: no branches and few arrays per loop, so LLVM vectorizes them (SIMD), and every
number is computed exactly as a per-particle loop would compute it. Large scenes run them
block by block (Simulation.kick_block), so a block stays in L1 between its loops.
"""

import math

import numpy as np
from numba import njit, prange, types
from numba.extending import intrinsic

from granflow_dem._flags import INNER_BORROWING_FLAGS, INNER_FLAGS, INNER_PARALLEL_FLAGS
from granflow_dem._layout import Work

from .boundaries import LISTED
from .flags import FRICTION, GRAVITY, PERIODIC, ROTATION, SPARSE_FORCES, THREADS
from .marks import retire_marked, spin_marked

_ABS_BITS = np.int64(0x7FFFFFFFFFFFFFFF)  # every bit of a float64 but its sign
_INF_BITS = np.int64(0x7FF0000000000000)  # +inf; a NaN's magnitude bits are above it
_SQRT2_UP = math.sqrt(2.0) * (1.0 + 1e-12)  # sqrt(2) with a margin for rounding


def _bit_cast(source, target):
    """An intrinsic that reads a ``source`` number's bits as a ``target`` number (a register
    cast, no memory: LLVM vectorizes it)."""

    @intrinsic
    def cast(typingctx, value):
        if value != source:
            return None

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(target))

        return target(source), codegen

    return cast


_float_bits = _bit_cast(types.float64, types.int64)  # a float64's bits as an int64
_bits_float = _bit_cast(types.int64, types.float64)  # the float64 of an int64's bits


@njit(**INNER_FLAGS)
def make_workspace(arrays, bodies, params, span):
    """The workspace of a time loop call; ``span``: the components a kick may take at once."""
    n_flow = params.n_flow
    nf2 = 2 * n_flow
    # inv_m per component; with one mass (monodisperse) one block's worth serves every block,
    # which saves streaming a 2 N array through the kick each step
    inv_m = bodies.inv_m
    uniform_mass = True
    for i in range(n_flow):
        uniform_mass = uniform_mass and inv_m[i] == inv_m[0]
    if uniform_mass:
        inv_m2 = np.full(span, inv_m[0] if n_flow else 0.0)
    else:
        inv_m2 = np.empty(nf2)
        for i in range(n_flow):
            inv_m2[2 * i] = inv_m[i]
            inv_m2[2 * i + 1] = inv_m[i]
    blk = params.kick_block
    n_blocks = (nf2 + blk - 1) // blk
    vf = arrays.v.reshape(-1)
    return Work(
        vf,
        vf.view(np.int64),
        arrays.x.reshape(-1),
        nf2,
        inv_m2,
        uniform_mass,
        params.gx,
        params.gy,
        blk,
        n_blocks,
        np.zeros(n_blocks, np.int64),
        # THREADS: n_flow of scratch, then the boundary list (boundaries.near_boundaries)
        np.empty(2 * n_flow if THREADS else (n_flow if LISTED else 0), np.int32),
        np.zeros(1, np.int64),
        np.empty(n_flow if PERIODIC else 0, np.int32),  # the particles near an edge (periodic.py)
    )


@njit(**INNER_BORROWING_FLAGS)
def kick_drift(work, f_kick, f_zero, k0, k1, zero, dt):
    """The kick and drift of the velocity / position components [k0, k1) with the forces
    ``f_kick`` (flat), the integer max of |v_k|'s bits (see ``speed_bound``) and, when
    ``zero``, zeroing the same components of the next forces ``f_zero`` (flat). One flat
    loop without branches, which LLVM vectorizes (fusing its former four passes over the
    components gave MN01 at N = 10^3 +4 %, docs/performance.md). Returns the max of the
    magnitude bits. (Which particles left [0, L) is not asked here: a test of every x cost a
    quarter of the loop, where the loop's list of the particles near an edge costs a few
    tests a step: kernel/periodic.py.)

    It takes whole arrays and slices them itself, and is compiled without reference counts
    (BORROWING_FLAGS), so the slices cost nothing here, where in the caller each would cost
    two atomic operations per block (docs/dem.md, "The kernel's parts")."""
    vb = work.v[k0:k1]
    xb = work.x[k0:k1]
    fb = f_kick[k0:k1]
    zb = f_zero[k0:k1]
    # one block's worth of 1/m serves every block, or the block's own; chosen by an offset,
    # not by a conditional array (an array that is one of two makes numba keep every
    # reference count of the kernel: docs/dem.md, "The kernel's parts")
    uniform = work.uniform_mass
    m0 = 0 if uniform else k0
    mb = work.inv_m[m0 : m0 + (k1 - k0)]
    im0 = mb[0] if uniform and k1 > k0 else 0.0
    gx = work.gx
    gy = work.gy
    m = vb.size
    # the kick, the drift and the speed bound's max in one loop (the new velocity straight
    # from its register, its bits by a cast); with one mass, 1/m as a number, not an array
    # (LLVM unswitches the loop on ``uniform``): three streams fewer, the same numbers.
    # Gravity by the component's parity (k0 is even: blocks are), which LLVM vectorizes as a
    # select between two constant vectors: an array of it per component was one more 16 kB
    # stream at N = 10^3, in a loop bound by L2 (docs/performance.md)
    top = np.int64(0)
    for k in range(m):
        im = im0 if uniform else mb[k]
        if GRAVITY:
            vn = vb[k] + dt * (fb[k] * im + (gy if k & 1 else gx))
        else:
            vn = vb[k] + dt * (fb[k] * im)
        vb[k] = vn
        xn = xb[k] + dt * vn
        xb[k] = xn
        bk = _float_bits(vn) & _ABS_BITS
        top = bk if bk > top else top
        if zero:  # (LLVM unswitches the loop on it)
            zb[k] = 0.0
    return top


@njit(**INNER_BORROWING_FLAGS)
def spin_kick(w, tq, inv_I, tq_zero, i0, i1, zero, dt):
    """The spin kick of particles [i0, i1), and, when ``zero``, zeroing their next torques
    ``tq_zero`` (whole arrays, sliced here as in ``kick_drift``)."""
    wb = w[i0:i1]
    tb = tq[i0:i1]
    ib = inv_I[i0:i1]
    for i in range(wb.size):
        wb[i] += dt * tb[i] * ib[i]
    if zero:
        tq_zero[i0:i1] = 0.0


# serial: a kernel of its own without reference counts (BORROWING_FLAGS): with several loops
# numba's pass would keep two atomic counts per array it takes, per step (docs/dem.md, "The
# kernel's parts"); threaded: a parallel kernel
@njit(**(INNER_PARALLEL_FLAGS if THREADS else INNER_BORROWING_FLAGS))
def kick_pass(work, arrays, bodies, forces, f_kick, f_zero, dense_old, dense_new, params):
    """A whole step's kick (the half kicks of two steps at once), the drift, the speed bound
    and zeroing the next forces where they are dense, block by block (with THREADS the blocks
    in parallel: each writes its own components and result slots); the marked spin kicks
    and zeroing of a sparse buffer after it; ``f_kick`` / ``f_zero``: ``forces.f_old`` /
    ``f_new`` as flat arrays (made once per call by the caller); ``dense_old`` /
    ``dense_new``: whether the buffers of ``forces`` are to be treated as dense. Returns the
    max of |v_k|'s bits."""
    spin = ROTATION and FRICTION
    w = arrays.w
    inv_I = bodies.inv_I
    n_flow = params.n_flow
    dt = params.dt
    tc = forces.tq_old
    tn = forces.tq_new
    zero_dense = dense_new
    spin_dense = dense_old
    nf2 = work.n_components
    blk = work.block
    block_top = work.block_top
    for b in prange(work.n_blocks):
        k0 = b * blk
        k1 = min(k0 + blk, nf2)
        block_top[b] = kick_drift(work, f_kick, f_zero, k0, k1, zero_dense, dt)
        if spin:
            i0 = k0 // 2
            i1 = k1 // 2
            if spin_dense:
                spin_kick(w, tc, inv_I, tn, i0, i1, zero_dense, dt)
            elif zero_dense:
                tn[i0:i1] = 0.0
    top = np.int64(0)
    for b in range(work.n_blocks):
        top = top if top > block_top[b] else block_top[b]
    if SPARSE_FORCES:
        if spin and not spin_dense:
            spin_marked(w, tc, inv_I, forces.mark_old, 0, n_flow, dt)
        if not zero_dense:
            retire_marked(forces.f_new, tn, forces.mark_new, 0, n_flow)
    return top


@njit(**INNER_FLAGS)
def speed_bound(v_bits, nf2):
    """sqrt(2) max_k |v_k| over the velocity components (bounds every particle's speed), or
    inf when a component is NaN or infinite. The max runs on the float bits as integers:
    for magnitudes the integer order is the float order, and an integer max vectorizes where a
    float max does not (it would have to assume no NaN)."""
    top = np.int64(0)
    for k in range(nf2):
        b = v_bits[k] & _ABS_BITS
        top = b if b > top else top
    return bits_to_speed(top)


@njit(**INNER_FLAGS)
def bits_to_speed(top):
    """sqrt(2) times the float whose magnitude bits are ``top``; inf for a NaN or inf. (A
    register cast: a view of a scratch array cost the loop two reference counts a step.)"""
    if top >= _INF_BITS:
        return math.inf
    return _bits_float(top) * _SQRT2_UP


@njit(**INNER_FLAGS)
def largest_displacement(n_flow, x, x_build):
    """The largest distance any flowing particle has moved since the list was built."""
    moved2 = 0.0
    for i in range(n_flow):
        ddx = x[i, 0] - x_build[i, 0]
        ddy = x[i, 1] - x_build[i, 1]
        d2 = ddx * ddx + ddy * ddy
        moved2 = moved2 if moved2 > d2 else d2
    return math.sqrt(moved2)


@njit(**INNER_FLAGS)
def worst_speed(n_flow, v):
    """The particle behind a failed speed check: the fastest, or the first non-finite one."""
    worst = 0
    best = -1.0
    for i in range(n_flow):
        v2 = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1]
        if not v2 == v2:
            return i
        if v2 > best:
            best = v2
            worst = i
    return worst
