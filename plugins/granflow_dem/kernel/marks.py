"""Bit sets of the particles whose force a step wrote (SPARSE_FORCES, every scene's loop).

Contact forces are sparse: in a dilute flow a particle touches something a few steps in a
hundred. So the force passes mark each particle whose force (and torque) they write, and the
loop zeroes a buffer, and kicks the spins, only where a mark is set: elsewhere
the torque is exactly zero and the kick would add +0.0 to a spin that is never -0.0 after the
first kick. 64 particles a word.
"""

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros  # (numba's own, for its gcd)

from granflow_dem._flags import INNER_FLAGS

from .flags import FRICTION, ROTATION


@njit(**INNER_FLAGS)
def mark(marks, k):
    """Set bit k of the bit set ``marks``."""
    marks[k >> 6] |= np.uint64(1) << np.uint64(k & 63)


@njit(**INNER_FLAGS)
def spin_marked(w, tq, inv_I, marks, lo, hi, dt):
    """The spin kick of the particles in [lo, hi) (lo a multiple of 64) whose bit is set in
    ``marks``: the only ones whose torque is not zero. A step with few contacts reads a bit a
    particle and does the kick for the set bits only."""
    for q in range(lo >> 6, (hi + 63) >> 6):
        bits = marks[q]
        while bits != 0:
            k = (q << 6) + trailing_zeros(bits)
            bits &= bits - np.uint64(1)
            w[k] += dt * tq[k] * inv_I[k]


@njit(**INNER_FLAGS)
def retire_marked(f, tq, marks, lo, hi):
    """Zero the forces (and torques) of the particles in [lo, hi) (lo a multiple of 64) whose
    bit is set in ``marks``, the only ones not zero, and clear their bits."""
    for q in range(lo >> 6, (hi + 63) >> 6):
        bits = marks[q]
        while bits != 0:
            k = (q << 6) + trailing_zeros(bits)
            bits &= bits - np.uint64(1)
            f[k, 0] = 0.0
            f[k, 1] = 0.0
            if ROTATION and FRICTION:
                tq[k] = 0.0
        marks[q] = 0
