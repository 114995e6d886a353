"""Periodic x: which particles may have left [0, L) in a step, and their wrap.

A particle leaves [0, L) only from near one of its edges, and the time loop bounds how far
any particle can have moved (each step by the kick's speed bound, kernel/kick.py). So the
loop keeps a list of the particles within ``2 reach`` of an edge, where ``reach`` is
``edge_reach(params)``, and after each drift wraps those of them that are out. It lists them
again from the positions of the moment once the particles may have moved ``reach`` since the
last listing: until then no particle off the list can be within ``reach`` of an edge, let
alone past one. The slack of ``reach`` is far larger than the rounding of the bound's sum.

A test of every x in the kick cost a quarter of the kick (a timed copy of its loop); without
it the paper preset's step ran 1.11x faster in paired runs (docs/performance.md, "The
periodic edges"). The list holds a few particles at the paper's L = 1002, and is
made again every few hundred steps. The numbers are those of a test of every x: the same
particles are wrapped, in the same step, with the same arithmetic.
"""

from numba import njit

from granflow_dem._flags import INNER_FLAGS

from .flags import CONTACT


@njit(inline="always")
def edge_reach(params):
    """How far the particles may move between two listings: the Verlet skin. (A scene's
    validation keeps the skin > 0; the 1 sigma is a guard for Params made by hand. Written
    as the skin alone, the loop measured 1.5 % slower in paired runs, both scenes, the same
    positions: code placement, so the guard stays.)"""
    return params.skin if params.skin > 0.0 else 1.0


@njit(**INNER_FLAGS)
def near_edges(x, n_flow, length, margin, edge):
    """The flowing particles whose x is within ``margin`` of an edge of [0, L), or out of
    it, into ``edge``; returns their count. (A NaN x is not listed, nor was it wrapped
    before: the speed check stops the run at the same step.)"""
    n = 0
    for i in range(n_flow):
        xi = x[i, 0]
        if xi < margin or xi >= length - margin:
            edge[n] = i
            n += 1
    return n


@njit(inline="always")
def wrap_near_edges(arrays, length, edge, n_edge):
    """The listed particles that left [0, L) come back in, counting the images crossed (and
    their positions at the list build moved with them)."""
    x, x_build, image = arrays.x, arrays.x_build, arrays.image
    for e in range(n_edge):
        i = edge[e]
        xn = x[i, 0]
        if xn >= length:
            x[i, 0] = xn - length
            if CONTACT:
                x_build[i, 0] -= length
            image[i] += 1
        elif xn < 0.0:
            x[i, 0] = xn + length
            if CONTACT:
                x_build[i, 0] += length
            image[i] -= 1
