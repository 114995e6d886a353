"""The forces of a simulation's initial state (velocity Verlet's first half kick needs them).

A Python function around the step loop's own compiled ``serial_step``, handed buffers of the
types ``run_steps`` hands it (the sums array with CONTACT_STRESS, else None), so it runs the
machine code the loop compiles or loads anyway: a compiled prime of its own would compile the
force passes once more for every effect set (docs/performance.md, "The test suite's
compiles"). It lives outside the kernel package, which imports numba, so that kernels built
ahead of time (granflow_dem.ahead) prime a run without numba. Its cost is one call, once per
run.
"""

from __future__ import annotations

import math

import numpy as np

from granflow_dem._layout import Forces, Readings, Sample


def prime_forces(kernels, flags, arrays, bodies, pairs, params):
    """Forces and torques of the current state (before the first step), springs unchanged,
    by ``kernels`` (a kernel module of granflow_dem.specialise.kernels_for, compiled with
    ``flags``). Returns (elastic energy, contacts, the contact sums: CONTACT_STRESS, else
    None)."""
    f = arrays.f
    tq = arrays.tq
    f[:, :] = 0.0
    if flags.friction and flags.rotation:
        tq[:] = 0.0
    n_flow = params.n_flow
    marks = np.zeros((n_flow + 63) // 64, np.uint64)  # (not needed here)
    sums = kernels.zeroed_sums(arrays.x, bodies.radius, params) if flags.contact_stress else None
    forces = Forces(np.zeros_like(f), np.zeros_like(tq), f, tq, marks, marks, sums, 0)
    # the widest onset band the screens allow; every pair screened (due from -inf up to inf)
    sample = Sample(0.0, 0.0, 0.5 * params.skin, 0.0, math.inf)
    # every particle listed for the boundary pass, where the workspace of run_steps has the
    # list (THREADS: after n_flow entries of scratch; boundaries.near_boundaries)
    listed = np.arange(n_flow, dtype=np.int32)
    visit = np.concatenate((np.zeros(n_flow, np.int32), listed)) if flags.threads else listed
    # (numpy's: new_readings, called from Python, would compile afresh in every process)
    n_pairs = pairs.i.size
    due_pairs, due_particles = np.full(n_pairs, -np.inf), np.full(n_flow, -np.inf)
    scratch = np.empty(n_pairs, np.int64), np.empty(n_flow, np.int64)
    readings = Readings(due_pairs, scratch[0], due_particles, scratch[1])
    tally, _, _ = kernels.serial_step(
        arrays, bodies, pairs, params, forces, sample, visit, n_flow, readings
    )
    return tally.elastic, tally.contacts, sums
