"""The time loop: ``run_steps`` (a kick pass, then a serial or a threaded step), the kernel
``rebuild``, and ``serial_step`` and ``zeroed_sums`` for the forces of the initial state
(granflow_dem.priming, a Python function around them)."""

import math

import numpy as np
from numba import njit, prange

from granflow_dem._flags import INNER_FLAGS, INNER_PARALLEL_FLAGS, NUMBA_FLAGS
from granflow_dem._kernels import build_pairs, transfer_history
from granflow_dem._layout import (
    FAR_AWAY,
    LAYERS_FAR,
    NOT_FINITE,
    OK,
    STRESS_WRITERS,
    TOO_FAST,
    Forces,
    Pairs,
    Readings,
    Sample,
    StepResult,
    Tally,
    Totals,
)

from .admission import admit, new_admission, sort_listed
from .boundaries import BOUNDARY_LIST, LISTED, external_forces, near_boundaries
from .flags import (
    BASE,
    CONTACT,
    CONTACT_STRESS,
    FRICTION,
    FUSED_BLOCK,
    LID,
    ONSET,
    PERIODIC,
    ROTATION,
    SPARSE_FORCES,
    THREADS,
    WALL,
)
from .kick import (
    bits_to_speed,
    kick_drift,
    kick_pass,
    largest_displacement,
    make_workspace,
    speed_bound,
    spin_kick,
    worst_speed,
)
from .marks import retire_marked, spin_marked
from .pairs import NO_END, pair_forces
from .periodic import edge_reach, near_edges, wrap_near_edges
from .stress import N_SUMS, for_part, grown_sums, measuring, new_sums

#: what run_steps' outer loop makes before its inner loop resumes a step's forces
_NOTHING, _NEW_LIST, _NEW_SUMS = 0, 1, 2


@njit(**NUMBA_FLAGS)
def run_steps(n_steps, arrays, bodies, pairs, params, totals, carried):
    """Advance ``n_steps`` steps, all inside this call. Returns a StepResult.

    ``carried``: CONTACT_STRESS with ``params.stress_every`` > 0, the contact sums integrated
    so far (STRESS_WRITERS, layers, 6), to which each measured step of the call adds its own
    (kernel/stress.py); they come back in StepResult.sums (a larger copy when a contact
    reached above their layers). Unused otherwise.

    Velocity Verlet in its leapfrog form: the state holds x(t), the half-step velocity
    v(t - dt/2) and the forces f(t); the two half kicks between steps are one kick, so a step
    is a kick and a drift (flat, vectorized loops over the components), a speed bound that
    replaces every per-particle check, and the force passes. The full-step velocity is
    v(t - dt/2) + dt/2 a(t) (Simulation.velocities()). ``arrays.f``/``tq`` hold the current
    forces on entry and on return. The neighbour list is rebuilt in here, after the drift,
    whenever a particle may have moved more than half the skin since the last build.
    """
    dt = params.dt
    half_skin2 = (0.5 * params.skin) ** 2
    vmax2 = params.max_speed**2
    n_flow = params.n_flow
    # THREADS: a step's force pass also kicks its blocks of particles, FUSED_BLOCK at a time
    span = max(params.kick_block, 2 * FUSED_BLOCK) if THREADS else params.kick_block
    work = make_workspace(arrays, bodies, params, span)
    # Contact forces are sparse (kernel/marks.py). So the force passes of a SPARSE_FORCES
    # kernel mark each particle whose force (and torque) they write, in a bit set per force
    # buffer (buffer 0 is arrays.f / tq, 1 the scratch f2 / tq2; ``cur`` holds the current
    # forces), and the loop zeroes a buffer, and kicks the spins, only where a mark is set.
    # At N = 10^5 that saves streaming, every step, the two arrays zeroed and the spin kick's
    # four (spins, torques, 1/I). A buffer whose contents came from outside this call
    # (``dense``), or any buffer of a kernel without SPARSE_FORCES, is zeroed and spin-kicked
    # whole. (Every scene's kernel marks: at N = 10^3 too it is 4-13 % faster than the dense
    # passes, docs/performance.md, "The force marks for every scene".)
    marks = np.zeros((2, (n_flow + 63) // 64), np.uint64)
    dense = np.ones(2, np.bool_)
    # zeros, not empty: the passes write and zero the flowing particles' rows only, and the
    # fixed particles' rows come back in f at an odd step count (_copy_back)
    f2 = np.zeros_like(arrays.f)
    tq2 = np.zeros_like(arrays.tq)
    # The buffers of the two parities of a step, made once, and each kernel called with one
    # of them by name: a tuple of arrays made, or chosen, in the loop costs numba two atomic
    # reference counts per array per step (docs/dem.md, "The kernel's parts"). (The one
    # exception: serial_step, inlined, takes the one chosen, at no count.)
    even = Forces(arrays.f, arrays.tq, f2, tq2, marks[0], marks[1], None, 0)
    odd = Forces(f2, tq2, arrays.f, arrays.tq, marks[1], marks[0], None, 0)
    # the force buffers as flat arrays for the kick, made once (a reshape in the kick pass
    # cost two calls of numba's reshape helper a step)
    f_flat = arrays.f.reshape(-1)
    f2_flat = f2.reshape(-1)
    cur = 0
    visit = work.visit
    # BOUNDARY_LIST: the particles the boundary pass visits (THREADS: screens), refreshed at
    # every list build (valid for the list in hand: a first step whose particles have moved
    # too far rebuilds it); the threaded step's parts read the count from the workspace
    n_listed = _list_near_boundaries(arrays, bodies, params, work) if BOUNDARY_LIST else 0
    # LISTED (one thread): of the listed particles, those the pass visits, admitted by their
    # gap at the build as the list ages (kernel/admission.py); made once for the call
    # (its order out of the tuple once: see serial_step; ``due``: the reach at which admit has
    # more to admit, so the loop calls it, and pays its reference counts, only then)
    near = new_admission(n_flow if LISTED else 0)
    near_order = near.order
    n_near = 0
    due = sort_listed(near, arrays, bodies.radius, params, visit, n_listed) if LISTED else 0.0
    # speed bounds: |v_i| <= sqrt(2) max_k |v_k| over the components (an upper bound that
    # only widens screens; exact speeds are computed when a limit comes near)
    speed_old = speed_bound(work.v_bits, work.n_components)
    # how far any particle may have moved since the list was built: the true distance now,
    # then grown by each step's bound on the longest step, so the loop needs no per-particle
    # distance test (a rebuild never changes a force: pairs beyond reach add nothing, and the
    # list is sorted)
    moved = largest_displacement(n_flow, arrays.x, arrays.x_build) if CONTACT else 0.0
    # One thread: the displacement clock, each step's bound on how far any particle moved
    # added up (never corrected down, as ``moved`` is), from which each list pair keeps the
    # reading before which it cannot come within reach, and so does each flowing particle for
    # the boundaries (``readings``, kernel/pairs.py and kernel/boundaries.py): they are read
    # only when due. Every reading is due at the start of a call, a pair's after each list
    # build too. ``coordinates``: a bound on every coordinate, for the rounding
    # slack the clock adds (_rounding_slack).
    clock = 0.0
    readings = new_readings(pairs.i.size, n_flow, None)
    coordinates = _coordinate_bound(arrays.x, params.skin)
    speed_check = min(math.sqrt(vmax2), math.sqrt(half_skin2) / dt if CONTACT else math.inf)
    band = 0.5 * params.skin
    dissipated = totals.dissipated
    elastic = totals.elastic
    contacts = totals.contacts
    rebuilds = totals.rebuilds
    status = OK
    bad = -1
    done = 0
    # THREADS: the force pass of a step also does the next step's kick and drift, block by
    # block, while the block is in L2; only the first step of a call runs them as a pass of
    # their own
    kicked = False
    top = np.int64(0)  # the max of |v_k|'s bits after the kick
    # PERIODIC: the particles near an edge, the only ones a drift can take out of [0, L),
    # and how far any particle may have moved since they were listed (kernel/periodic.py)
    edge_limit = edge_reach(params)
    edge = work.edge
    n_edge = near_edges(arrays.x, n_flow, params.length, 2.0 * edge_limit, edge) if PERIODIC else 0
    edge_moved = 0.0
    # CONTACT_STRESS: the contact sums (kernel/stress.py), a snapshot of the call's last step,
    # or, integrated (stress_every > 0), ``carried`` and each measured step's added to them;
    # None without the flag
    integrated = CONTACT_STRESS and params.stress_every > 0
    if CONTACT_STRESS:
        sums = carried if integrated else np.zeros((STRESS_WRITERS, 0, N_SUMS))
    else:
        sums = None
    countdown = params.stress_every - params.stress_phase  # steps to the next measured one
    # Two loops: the inner one steps while the list, its readings and the contact sums stay
    # the arrays they are; it breaks, after a step's drift, when that step needs a new list
    # or new (larger) contact sums, which the outer loop makes before the inner one resumes
    # with the same step's forces. A tuple of arrays reassigned inside a loop costs numba two
    # atomic reference counts per array on every pass of that loop, reassigned or not (20 a
    # step, the list's and the readings'); reassigned in an outer loop, none.
    need = _NOTHING  # what the outer loop makes before the inner one resumes
    resume = False  # the step at `done` has had its kick, drift and checks
    measure = False  # CONTACT_STRESS: the step at `done` is measured
    measured = measuring(even, sums) if CONTACT_STRESS else None  # (made before each use)
    new = 1 - cur
    slack = 0.0
    while True:
        while done < n_steps:
            step = done
            if not resume:
                new = 1 - cur
                if not kicked:
                    if cur == 0:
                        top = kick_pass(
                            work, arrays, bodies, even, f_flat, f2_flat, dense[0], dense[1], params
                        )
                    else:
                        top = kick_pass(
                            work, arrays, bodies, odd, f2_flat, f_flat, dense[1], dense[0], params
                        )
                    dense[new] = not SPARSE_FORCES
                kicked = False
                # sqrt(2) max_k |v_k| bounds every speed; inf for a NaN or infinite component
                speed_new = bits_to_speed(top)
                if PERIODIC:
                    # the drift moved no particle more than dt speed_new; listed afresh when the
                    # list may be out of date (``not <=``: also after a NaN)
                    edge_moved += dt * speed_new
                    if not edge_moved <= edge_limit:
                        n_edge = near_edges(arrays.x, n_flow, params.length, 2.0 * edge_limit, edge)
                        edge_moved = 0.0
                    wrap_near_edges(arrays, params.length, edge, n_edge)
                if speed_new >= speed_check:
                    status = _check_speeds(arrays.v, n_flow, vmax2, half_skin2, dt)
                    if status != OK:
                        bad = worst_speed(n_flow, arrays.v)
                        break
                moved += dt * speed_new
                # (one slack for the step: its drift's rounding, and the distances' of its
                # screens)
                slack = _rounding_slack(coordinates, clock)
                clock += dt * speed_new + slack
                if ONSET:
                    # |v_n| dt / 2 <= dt max|v_pred| for any pair: only pairs that close are
                    # screened (capped at half the skin, the margin of the list and of the base
                    # / wall screens). The predicted velocity v + dt/2 a = 1.5 v_new - 0.5 v_old
                    # is bounded by the fastest speeds after and before the kick, so no
                    # per-particle prediction is needed here; a looser bound only screens a few
                    # more pairs, it never changes a force.
                    bound = 1.5 * speed_new + 0.5 * speed_old
                    band = min(dt * bound, 0.5 * params.skin)
                speed_old = speed_new
                # measured (CONTACT_STRESS), with its own compiled copy of the passes: the
                # state a run samples, the last step of the call, or every stress_every-th
                # step (integrated)
                if integrated:
                    countdown -= 1
                    measure = countdown == 0
                    if measure:
                        countdown = params.stress_every
                else:
                    measure = step == n_steps - 1
                if CONTACT and moved * moved > half_skin2:
                    # the bound says some particle may have moved half the skin; the true
                    # largest displacement since the build decides (a hundredth of a rebuild)
                    moved = largest_displacement(n_flow, arrays.x, arrays.x_build)
                    if moved * moved > half_skin2:
                        need = _NEW_LIST
                        break
                if CONTACT_STRESS and measure:
                    need = _NEW_SUMS
                    break
            resume = False
            # a pair is screened from the reading at which a gap of the screen band could close
            screen_due = clock + (0.5 * band if ONSET else 0.0) + slack
            sample = Sample(0.5 * dt, dt, band, clock, screen_due)
            # (the kick and threaded_step are called with `even` or `odd` by name, serial_step
            # with the one chosen: see above)
            if THREADS:
                fuse = step + 1 < n_steps  # not in the last step: it hands back f(t)
                if CONTACT_STRESS and measure:
                    tally, status, bad, top = threaded_step(
                        arrays, bodies, pairs, params, measured, dense[cur], sample, work, fuse
                    )
                elif cur == 0:
                    tally, status, bad, top = threaded_step(
                        arrays, bodies, pairs, params, even, dense[0], sample, work, fuse
                    )
                else:
                    tally, status, bad, top = threaded_step(
                        arrays, bodies, pairs, params, odd, dense[1], sample, work, fuse
                    )
                if fuse and status == OK:
                    kicked = True
                    dense[cur] = not SPARSE_FORCES
            else:
                # the particles near a boundary the pass visits: those a gap may have closed for
                reach = moved + (band if ONSET else 0.0)
                if LISTED and reach > due:
                    n_near, due = admit(near, reach, params.skin)
                if CONTACT_STRESS and measure:
                    tally, status, bad = serial_step(
                        arrays,
                        bodies,
                        pairs,
                        params,
                        measured,
                        sample,
                        near_order,
                        n_near,
                        readings,
                    )
                else:
                    # one call for both parities, the buffers chosen: inlined (serial_step),
                    # one copy of the passes instead of two (MN01 `lammps` 1.011-1.017x, and
                    # built ahead of time 1.05x: docs/performance.md); the choice costs no
                    # reference counts there (tests/dem/test_reference_counts.py)
                    tally, status, bad = serial_step(
                        arrays,
                        bodies,
                        pairs,
                        params,
                        even if cur == 0 else odd,
                        sample,
                        near_order,
                        n_near,
                        readings,
                    )
            cur = new
            dissipated += tally.dissipated
            elastic = tally.elastic
            contacts = tally.contacts
            done += 1
            if status != OK:
                break
        if need == _NOTHING:
            break  # the call's steps are done, or a step failed
        if need == _NEW_LIST:
            pairs, ok = rebuild(arrays, bodies, pairs, params)
            if not ok:
                status = FAR_AWAY
                break
            rebuilds += 1
            moved = 0.0
            readings = new_readings(pairs.i.size, n_flow, readings)
            coordinates = _coordinate_bound(arrays.x, params.skin)
            if BOUNDARY_LIST:
                n_listed = _list_near_boundaries(arrays, bodies, params, work)
            if LISTED:
                due = sort_listed(near, arrays, bodies.radius, params, visit, n_listed)
                n_near = 0
        if CONTACT_STRESS and measure:
            if integrated:
                sums = grown_sums(sums, arrays.x, bodies.radius, params)
            else:
                sums = new_sums(arrays.x, bodies.radius, params)
            if sums.shape[1] == 0:
                status = LAYERS_FAR
                break
            measured = measuring(even, sums) if cur == 0 else measuring(odd, sums)
        need = _NOTHING
        resume = True
    if done % 2 == 1:  # the current forces live in the scratch arrays: hand them back in f
        _copy_back(arrays, f2, tq2)
    totals = Totals(dissipated, elastic, contacts, rebuilds)
    return StepResult(done, status, bad, pairs, totals, sums)


@njit(inline="always")
def _list_near_boundaries(arrays, bodies, params, work):
    """The boundary pass's list for the neighbour list just built (near_boundaries), in
    ``work.visit``, and its count, returned and kept in ``work.listed_count`` (where the
    threaded step's parts read it): the two always change together."""
    n_listed = near_boundaries(arrays.x_build, bodies.radius, params, work.visit)
    work.listed_count[0] = n_listed
    return n_listed


@njit(inline="always")
def new_readings(n_pairs, n_flow, kept):
    """Readings all due, with their scratch, for a list of ``n_pairs``; the particles' kept
    from ``kept`` (a list build changes the pairs only), unless it is None."""
    pair_due = np.full(n_pairs, -math.inf)
    pair_picked = np.empty(n_pairs, np.int64)
    if kept is None:
        return Readings(
            pair_due, pair_picked, np.full(n_flow, -math.inf), np.empty(n_flow, np.int64)
        )
    return Readings(pair_due, pair_picked, kept.particle_due, kept.particle_picked)


@njit(**INNER_FLAGS)
def _coordinate_bound(x, skin):
    """A bound on every |coordinate| until the next list build: the largest now, plus a skin
    (no particle moves half a skin from where it was at the build before the next one). A
    NaN coordinate's pairs and particles are read at every step anyway: a NaN reading is
    always due."""
    big = 0.0
    for i in range(x.shape[0]):
        big = max(big, abs(x[i, 0]), abs(x[i, 1]))
    return big + skin


@njit(inline="always")
def _rounding_slack(coordinates, clock):
    """What a step's rounding may add beyond the displacement clock's bound, and a distance's
    rounding beyond a pair's reading: a drift x + dt v is rounded by up to half an ulp of x,
    a distance by a few ulps of the coordinates, the clock's sum by an ulp of itself.
    2^-46 is 64 ulps of each (``coordinates`` bounds every |coordinate| until the next list
    build: no particle moves half a skin before it)."""
    return 2.0**-46 * (coordinates + clock)


@njit(**INNER_FLAGS)
def _copy_back(arrays, f2, tq2):
    """The scratch forces (and torques) copied into ``arrays.f`` / ``tq``: element by element,
    because an array assigned to a slice (``f[:, :] = f2``) makes numba compile its shape
    mismatch message, string formatting: 43 more compiles, 1.2 s, in every process that
    compiles a kernel (docs/performance.md, "The test suite's compiles")."""
    f = arrays.f
    for i in range(f.shape[0]):
        f[i, 0] = f2[i, 0]
        f[i, 1] = f2[i, 1]
    if FRICTION and ROTATION:
        tq = arrays.tq
        for i in range(tq.size):
            tq[i] = tq2[i]


@njit(**INNER_FLAGS)
def _check_speeds(v, n_flow, vmax2, half_skin2, dt):
    """Near a limit (or not finite): the exact fastest speed decides. Returns the status."""
    max_speed2 = 0.0
    sum_speed2 = 0.0  # NaN-sticky, where a running max is not
    for i in range(n_flow):
        v2 = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1]
        max_speed2 = max_speed2 if max_speed2 > v2 else v2
        sum_speed2 += v2
    if not (max_speed2 < vmax2 and sum_speed2 == sum_speed2):  # too fast, or NaN
        return NOT_FINITE
    if CONTACT and dt * dt * max_speed2 > half_skin2:  # the longest step, squared
        return TOO_FAST
    return OK


# forceinline: LLVM inlines it into the time loop (its one call there, two with the measured
# evaluation of CONTACT_STRESS). Called, each step copied its ~280 arguments (every field of
# every tuple it takes) to the stack and read them back: the preset's step 1.049x and MN01
# `lammps` 1.024x faster inlined, the same positions, and the kernel compiles as fast
# (docs/performance.md, "The force passes inlined into the time loop"). Python's calls
# (priming) go through its wrapper as before.
@njit(**{**NUMBA_FLAGS, "forceinline": True})
def serial_step(arrays, bodies, pairs, params, forces, sample, visit, n_listed, readings):
    """The force passes of a step on one thread: boundaries, then every pair of the list
    (``visit``, ``n_listed``: the boundary pass's particles, external_forces; ``readings``:
    the particles' and the pairs' readings of the displacement clock, external_forces and
    pair_forces). Returns (Tally, status, the particle behind a non-OK status).

    The boundary pass is inlined here (``inline="always"``) and the pair pass by LLVM
    (``forceinline``), so this kernel calls no other: numba then drops the reference counts
    of the ~30 arrays it is handed, which would cost two atomic operations each per step (3 %
    at N = 10^3)."""
    elastic = 0.0
    contacts = 0
    dissipated = 0.0
    status = OK
    bad = -1
    # (out of the tuple once: see pair_forces)
    pair_due, pair_picked, particle_due, particle_picked = readings
    if BASE or WALL or LID:
        t, st, b = external_forces(
            arrays,
            bodies,
            params,
            forces,
            sample,
            0,
            params.n_flow,
            visit,
            n_listed,
            (particle_due, particle_picked),
        )
        elastic += t.elastic
        contacts += t.contacts
        dissipated += t.dissipated
        if st != OK:
            status = st
            bad = b
    if CONTACT:
        rows = (0, pairs.i.size)
        of_pairs = (pair_due, pair_picked)
        t = pair_forces(arrays, bodies, pairs, params, forces, sample, rows, (0, NO_END), of_pairs)
        elastic += t.elastic
        contacts += t.contacts
        dissipated += t.dissipated
    return Tally(elastic, contacts, dissipated), status, bad


@njit(**INNER_PARALLEL_FLAGS)
def threaded_step(arrays, bodies, pairs, params, forces, dense_old, sample, work, fuse):
    """The force passes of a step split between threads, with the next step's kick (when
    ``fuse``; ``dense_old``: whether the current forces are to be treated as dense). Returns
    (Tally, status, bad particle, max |v_k| bits).

    Two parts, each on one thread: particles [0, half) and [half, n_flow) (half a multiple
    of 64: the parts never share a word of the force marks). The pairs between the parts come
    first, in this thread. Then each part goes through its particles in blocks of FUSED_BLOCK
    (``_part``). Each part's forces are written by one thread only, whatever the number of
    threads, so the numbers never depend on it: a particle's forces are summed in an order
    that is a function of the numbering and the list only, never of the thread count, nor of
    where a run is cut into calls.
    """
    half = params.n_flow // 2 // 64 * 64
    n_lo = np.searchsorted(pairs.i, half)  # pairs with i < half
    # (stand-ins for the readings, which a THREADS step does not read)
    unread = (pairs.xi, pairs.i)
    cross = pair_forces(
        arrays, bodies, pairs, params, forces, sample, (0, n_lo), (half, NO_END), unread
    )
    part_e = np.zeros(2)
    part_c = np.zeros(2, np.int64)
    part_d = np.zeros(2)
    part_status = np.zeros(2, np.int64)
    part_bad = np.zeros(2, np.int64)
    part_top = np.zeros(2, np.int64)
    for t in prange(2):
        tally, st, b, top_t = _part(
            t, half, n_lo, arrays, bodies, pairs, params, forces, dense_old, sample, work, fuse
        )
        part_e[t] = tally.elastic
        part_c[t] = tally.contacts
        part_d[t] = tally.dissipated
        part_status[t] = st
        part_bad[t] = b
        part_top[t] = top_t
    status = OK
    bad = -1
    for t in range(2):
        if part_status[t] != OK:
            status = part_status[t]
            bad = part_bad[t]
    tally = Tally(
        part_e[0] + part_e[1] + cross.elastic,
        part_c[0] + part_c[1] + cross.contacts,
        part_d[0] + part_d[1] + cross.dissipated,
    )
    top = part_top[0] if part_top[0] > part_top[1] else part_top[1]
    return tally, status, bad, top


@njit(**INNER_FLAGS)
def _part(t, half, n_lo, arrays, bodies, pairs, params, forces, dense_old, sample, work, fuse):
    """Part t of a threaded step, particles [0, half) or [half, n_flow), block by block: the
    block's base / wall / lid forces, the pairs of its rows (i in the block, j > i in the
    part), and, as every force on a particle of the block is then summed (a pair (i', i) has
    i' < i, so it came in this block or an earlier one), the next step's kick and drift of the
    block (when ``fuse``), while what the force passes read of it is still in L2. After the
    part's last block its spins are kicked and its old forces zeroed (nothing reads them
    again this step). Returns (Tally, status, bad particle, the max of |v_k|'s bits)."""
    if CONTACT_STRESS:
        forces = for_part(forces, t)  # the part's own contact sums
    i0 = 0 if t == 0 else half
    i1 = half if t == 0 else params.n_flow
    p = 0 if t == 0 else n_lo  # the part's rows are pairs.i[p:p_end]
    p_end = n_lo if t == 0 else pairs.i.size
    j_hi = half if t == 0 else NO_END
    f_kick = forces.f_new.reshape(-1)
    f_none = forces.f_old.reshape(-1)
    elastic = 0.0
    contacts = 0
    dissipated = 0.0
    status = OK
    bad = -1
    top = np.int64(0)
    unread = (pairs.xi, pairs.i)  # (stand-ins for the readings, as in threaded_step)
    for b0 in range(i0, i1, FUSED_BLOCK):
        b1 = min(b0 + FUSED_BLOCK, i1)
        if BASE or WALL or LID:
            listed = work.listed_count[0]
            t1, st1, bad1 = external_forces(
                arrays, bodies, params, forces, sample, b0, b1, work.visit, listed, unread
            )
            elastic += t1.elastic
            contacts += t1.contacts
            dissipated += t1.dissipated
            if st1 != OK and status == OK:
                status = st1
                bad = bad1
        q = p + np.searchsorted(pairs.i[p:p_end], b1)  # the block's rows end at q
        t2 = pair_forces(arrays, bodies, pairs, params, forces, sample, (p, q), (0, j_hi), unread)
        p = q
        elastic += t2.elastic
        contacts += t2.contacts
        dissipated += t2.dissipated
        # (after a failed base pass nothing more is kicked: the run stops with an error after
        # this step, and its state is not kept)
        if fuse and status == OK:
            top_b = kick_drift(work, f_kick, f_none, 2 * b0, 2 * b1, False, params.dt)
            top = top if top > top_b else top_b
    if fuse and status == OK:
        _finish_part(arrays, bodies, params, forces, dense_old, i0, i1)
    return Tally(elastic, contacts, dissipated), status, bad, top


@njit(**INNER_FLAGS)
def _finish_part(arrays, bodies, params, forces, dense_old, i0, i1):
    """The part's spin kick (its torques are now whole), and its old forces zeroed: the next
    step writes them."""
    spin = ROTATION and FRICTION
    tn = forces.tq_new
    if spin:
        if SPARSE_FORCES:
            spin_marked(arrays.w, tn, bodies.inv_I, forces.mark_new, i0, i1, params.dt)
        else:
            spin_kick(arrays.w, tn, bodies.inv_I, tn, i0, i1, False, params.dt)
    if dense_old:
        forces.f_old[i0:i1] = 0.0
        if spin:
            forces.tq_old[i0:i1] = 0.0
    else:
        retire_marked(forces.f_old, forces.tq_old, forces.mark_old, i0, i1)


@njit(**NUMBA_FLAGS)
def rebuild(arrays, bodies, pairs, params):
    """A new Verlet list at the current positions, springs carried over. Returns (Pairs, ok:
    False when a position is too far out for the cell hash)."""
    x = arrays.x
    new_i, new_j, ok = build_pairs(
        x, bodies.radius, params.n_flow, params.skin, params.length, PERIODIC
    )
    if FRICTION:
        new_xi = transfer_history(pairs.i, pairs.j, pairs.xi, new_i, new_j)
    else:
        new_xi = pairs.xi
    for i in range(params.n_flow):
        arrays.x_build[i, 0] = x[i, 0]
        arrays.x_build[i, 1] = x[i, 1]
    return Pairs(new_i, new_j, new_xi), ok


@njit(**NUMBA_FLAGS)
def zeroed_sums(x, rad, params):
    """``new_sums`` for Python callers (granflow_dem.priming): a cached kernel, where ``new_sums``,
    inlined into the loop, would compile afresh in every process that calls it from Python."""
    return new_sums(x, rad, params)
