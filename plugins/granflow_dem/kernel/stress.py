"""The contact part of the stress and couple stress, per layer (CONTACT_STRESS).

The sums are granflow.stress's (docs/profiles.md, "Stress and couple stress"): each contact's
force f on particle a, branch b = r_b - r_a (the partner's centre; a flat wall's or the lid's
contact point), torques tau_a and tau_b of the contact law, split along the branch line
between the layers it crosses. A kernel with CONTACT_STRESS measures them at the last step of
each time-loop call (the state a run samples at that step), or, integrated, at every
``params.stress_every``-th step, adding to the sums it was given: a measured step's passes get
``Forces.sums``, one (layers, 6) array per writer of the step (``Forces.writer``; the serial
step and the pairs between a threaded step's parts write sums[0], part t sums[1 + t]), summed
in that order afterwards. Every other force evaluation gets ``Forces.sums = None``, and for
None ``add_contact`` is compiled to nothing: numba compiles the passes once for each type, so
the steps that are not measured run the same machine code as a kernel without the flag.
"""

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from granflow_dem._flags import LLVM_INLINED_FLAGS
from granflow_dem._layout import MAX_LAYERS, STRESS_WRITERS, Forces

#: the six sums, in the order of granflow.stress.CONTACT_COLUMNS
N_SUMS = 6


@njit(inline="always")
def layers_for(x, rad, params):
    """The layers the sums of the state ``x`` need: every layer of the grid, and as many more
    as reach the highest particle's top (no contact reaches above it); 0 when that is more than
    MAX_LAYERS layers."""
    top = -math.inf
    for i in range(x.shape[0]):
        yt = x[i, 1] + rad[i]
        if yt > top:  # (a NaN is never the top; the speed check has stopped such a run)
            top = yt
    n = params.layer_count
    if top > params.layer_y_lo:
        reach = math.floor((top - params.layer_y_lo) / params.layer_width) + 1
        n = 0 if reach > MAX_LAYERS else int(max(n, reach))
    return n


@njit(inline="always")
def new_sums(x, rad, params):
    """Zeroed sums for the state ``x`` (layers_for; None-like, no layers, when too high)."""
    return np.zeros((STRESS_WRITERS, layers_for(x, rad, params), N_SUMS))


@njit(inline="always")
def grown_sums(sums, x, rad, params):
    """``sums`` to add the state ``x`` to: the same array when its layers reach the highest
    particle's top, else a copy with as many more (zero) layers as that needs; no layers when
    that is more than MAX_LAYERS (as new_sums)."""
    n = layers_for(x, rad, params)
    if n == 0 or n <= sums.shape[1]:
        return sums if n > 0 else np.zeros((STRESS_WRITERS, 0, N_SUMS))
    grown = np.zeros((STRESS_WRITERS, n, N_SUMS))
    # element by element: a slice assigned from an array compiles numba's shape mismatch
    # message (kernel/step.py, _copy_back)
    for w in range(STRESS_WRITERS):
        for layer in range(sums.shape[1]):
            for c in range(N_SUMS):
                grown[w, layer, c] = sums[w, layer, c]
    return grown


def add_contact(sums, writer, y_a, branch, force, torques, grid):
    """Add one contact to ``sums[writer]`` (nothing when ``sums`` is None): _add_contact."""


@overload(add_contact, inline="always")
def _add_contact_for(sums, writer, y_a, branch, force, torques, grid):
    if isinstance(sums, types.NoneType):
        return lambda sums, writer, y_a, branch, force, torques, grid: None
    return _add_contact


def _add_contact(sums, writer, y_a, branch, force, torques, grid):
    """Add one contact to ``sums[writer]``: ``y_a`` the y of particle a, ``branch`` (b_x,
    b_y), ``force`` (f_x, f_y) on a, ``torques`` (tau_a, tau_b), ``grid`` the layers' (lower
    edge, width). The branch line is cut at the layer edges exactly as
    granflow.stress.split_branch cuts it (the same floor rule and clipped parameters): piece
    s in [s1, s2] of layer k has length s2 - s1, moment (s2^2 - s1^2) / 2 and ramp
    ((y_a - e_k)(s2 - s1) + b_y moment) / w."""
    bx, by = branch
    fx, fy = force
    t_a, t_b = torques
    y_lo, w = grid
    n_layers = sums.shape[1]
    k0 = math.floor((y_a - y_lo) / w)
    k1 = math.floor((y_a + by - y_lo) / w)
    lo = max(min(k0, k1), 0)
    hi = min(max(k0, k1), n_layers - 1)
    gamma = bx * fy - by * fx  # the contact's S_xy - S_yx moment
    total = t_a + t_b
    for k in range(lo, hi + 1):
        s1, s2 = _piece(k, k0, k1, y_a, by, grid)
        lam = s2 - s1
        if lam <= 0.0:
            continue
        moment = 0.5 * (s2 * s2 - s1 * s1)
        ramp = ((y_a - (y_lo + k * w)) * lam + by * moment) / w
        sums[writer, k, 0] += bx * fx * lam
        sums[writer, k, 1] += bx * fy * lam
        sums[writer, k, 2] += by * fx * lam
        sums[writer, k, 3] += by * fy * lam
        sums[writer, k, 4] += by * (t_a * lam - total * moment)
        sums[writer, k, 5] += gamma * ramp


@njit(**LLVM_INLINED_FLAGS)
def _piece(k, k0, k1, y_a, by, grid):
    """The part [s1, s2] of the branch line (parameter s from a to b) in layer k: all of it
    when the line stays in one layer. (A function of its own, inlined by LLVM, not by numba:
    these branches inlined into the passes made numba's SSA check warn, a
    NumbaIRAssumptionWarning, in every compile of a measuring kernel.)"""
    if k0 == k1:
        return 0.0, 1.0
    y_lo, w = grid
    e = y_lo + k * w
    a = min(max((e - y_a) / by, 0.0), 1.0)
    b = min(max((e + w - y_a) / by, 0.0), 1.0)
    return min(a, b), max(a, b)


@njit(inline="always")
def add_flat_contact(sums, writer, y_a, plane_y, contact, r_a, grid):
    """Add a contact with the flat wall or the lid at height ``plane_y``: its branch ends at
    the contact point on the plane, the plane takes no torque. ``contact`` is (f_x, f_y, -F_t,
    any) from kernel/boundaries.py's _flat_contact."""
    fx, fy, lever, _ = contact
    add_contact(sums, writer, y_a, (0.0, plane_y - y_a), (fx, fy), (lever * r_a, 0.0), grid)


@njit(inline="always")
def measuring(forces, sums):
    """The force buffers of the measured evaluation: ``sums``, writer 0 first."""
    f = forces
    return Forces(f.f_old, f.tq_old, f.f_new, f.tq_new, f.mark_old, f.mark_new, sums, 0)


@njit(inline="always")
def for_part(forces, part):
    """The force buffers as part ``part`` of a threaded step sees them: its own sums."""
    f = forces
    return Forces(
        f.f_old, f.tq_old, f.f_new, f.tq_new, f.mark_old, f.mark_new, f.sums, f.writer + 1 + part
    )
