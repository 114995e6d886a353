"""Forces of the regular base, the flat wall and the lid on the flowing particles.

None of them is in the neighbour list: the base disks all sit at one height at a fixed
spacing, so the disks a particle can touch follow from its x; the wall and the lid are
planes. The contact of one particle with them is written once, as inline helpers, and the
pass over the particles (``external_forces``) is one call per step (or per block of a
threaded step): a call per particle would pay numba's array-argument overhead.
"""

import math

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros  # (numba's own, as kernel/marks.py)

from granflow_dem._flags import INNER_FLAGS, LLVM_INLINED_FLAGS, NUMBA_FLAGS
from granflow_dem._kernels import _lower_bound
from granflow_dem._layout import BASE_SLOTS, OK, Tally

from .contact import contact_law, law_of
from .flags import (
    BASE,
    CONTACT,
    CONTACT_STRESS,
    FRICTION,
    GRAVITY,
    LID,
    ONSET,
    PERIODIC,
    ROTATION,
    SPARSE_FORCES,
    THREADS,
    WALL,
)
from .marks import mark
from .pairs import WORD, due_word, gap_bound
from .stress import add_contact, add_flat_contact

#: a neighbour list and a boundary: the boundary pass visits (one thread), or screens
#: (THREADS), only the particles listed near a boundary at the last list build
#: (``near_boundaries``), not every particle
BOUNDARY_LIST = CONTACT and (BASE or WALL or LID)
LISTED = BOUNDARY_LIST and not THREADS


@njit(inline="always")
def external_forces(arrays, bodies, params, forces, sample, lo, hi, visit, n_listed, readings):
    """Forces of the regular base, the flat wall and the lid on the flowing particles
    lo <= i < hi, added to ``forces.f_new`` / ``tq_new`` (each particle whose force is
    written is marked in ``forces.mark_new`` in a SPARSE_FORCES kernel). ``visit``: the
    particles that may be near a boundary, ``n_listed`` of them (``near_boundaries``): with
    THREADS at ``visit[n_flow:]``, the first n_flow entries scratch for the particles to
    visit; LISTED at ``visit[:n_listed]`` (lo = 0, hi = n_flow); otherwise unused.
    LISTED (one thread, a neighbour list): ``readings`` = (due_at, picked), ``due_at[i]``
    the displacement clock's reading before which particle i cannot come within a
    boundary's screen, as the pair pass's readings (kernel/pairs.py; a boundary is fixed, so
    a gap closes at the clock's rate, not twice it): of the listed particles, those due are
    picked first (into ``picked``), the others not read, and one found out of reach gets a
    new reading from its gap (``_boundary_gap``; the clock's rounding slack needs the bound
    on the coordinates that a list build renews). THREADS kernels screen instead
    (``_screen``).
    Returns (Tally, status, the particle behind a non-OK status)."""
    # every array out of its tuples here, once, and the per-particle helpers below take
    # numbers, not arrays: numba counts a reference (an atomic add, and a subtract later)
    # for each array a helper is handed, which cost this pass twice its time (docs/dem.md,
    # "The kernel's parts")
    x, v, w, rad, inv_m, inv_I = (
        arrays.x,
        arrays.v,
        arrays.w,
        bodies.radius,
        bodies.inv_m,
        bodies.inv_I,
    )
    base_j, base_xi, wall_xi, lid_xi = arrays.base_j, arrays.base_xi, arrays.wall_xi, arrays.lid_xi
    f_old, tq_old, f_new, tq_new = forces.f_old, forces.tq_old, forces.f_new, forces.tq_new
    mark_new = forces.mark_new
    sums, writer = forces.sums, forces.writer  # CONTACT_STRESS; None: not measured
    grid = (params.layer_y_lo, params.layer_width)
    law = law_of(params)
    dt = params.dt
    n_slots = base_j.shape[1]
    # a particle in contact (or holding a spring) is within the skin: a spring is always
    # cleared before its particle can leave these bands, as no step moves half a skin
    near_base, near_wall, near_lid = _bands(params, 0.5 * params.skin)
    band = sample.band  # bounds dt |v_n| / 2 of every contact (ONSET only)
    inv_spacing = 1.0 / params.base_spacing if BASE else 1.0
    acc = (0.0, 0.0, 0.0, 0.0, 0, 0.0)  # fx, fy, torque (per particle); elastic, contacts, ...
    status = OK
    bad = -1
    clock = sample.clock
    due_at, picked = readings  # LISTED (else stand-ins)
    span = _base_span(params)
    # (sample.due has half the band a pair's gap needs: a boundary's gap needs all of it)
    due = sample.due + 0.5 * band if ONSET else sample.due
    if THREADS:
        near = (near_base, near_wall, near_lid)
        n_visit = _screen(
            x, rad, base_j, wall_xi, lid_xi, params, band, near, lo, hi, visit, n_listed
        )
    elif LISTED:
        n_visit = _picked_listed(visit, n_listed, due_at, picked, due)
    else:
        n_visit = hi - lo
    for k in range(n_visit):
        if THREADS:
            i = lo + visit[lo + k]
        elif LISTED:
            i = np.uint32(picked[k])  # unsigned: no negative-index wraparound on each access
        else:
            i = lo + k
        yi = x[i, 1]
        ri = rad[i]
        near = False
        if BASE:
            near = near or yi - ri < near_base
        if WALL:
            near = near or yi - ri < near_wall
        if LID:
            near = near or yi + ri > near_lid
        if not near:
            if LISTED:
                due_at[i] = clock + _vertical_gap(yi, ri, params)
            continue
        # can anything touch it this step (or be within the dashpot's onset band)? Most
        # particles near the base are not: they pay this test only, not the predictions below
        reach_base = False
        if BASE:
            reach_base = _base_within_reach(x[i, 0], yi, ri, params, band, inv_spacing)
        reach_any = reach_base
        if WALL:
            reach_any = reach_any or params.wall_y + ri - yi > (-band if ONSET else 0.0)
        if LID:
            reach_any = reach_any or yi + ri - params.lid_y > (-band if ONSET else 0.0)
        if not reach_any:
            if FRICTION:  # out of reach: any contact has ended, and its history goes with it
                if BASE and base_j[i, 0] >= 0:  # slot 0 holds a spring whenever any slot does
                    for q in range(n_slots):
                        base_j[i, q] = -1
                        base_xi[i, q] = 0.0
                if WALL:
                    wall_xi[i] = 0.0
                if LID:
                    lid_xi[i] = 0.0
            if LISTED:
                due_at[i] = clock + _boundary_gap(x[i, 0], yi, ri, params, inv_spacing, span)
            continue
        spin = (0.0, 0.0, 0.0)
        if ROTATION:
            spin = (w[i], tq_old[i], inv_I[i]) if FRICTION else (w[i], 0.0, 0.0)
        kin = _kinematics(
            (x[i, 0], yi, ri),
            (v[i, 0], v[i, 1]),
            (f_old[i, 0], f_old[i, 1]),
            inv_m[i],
            spin,
            params,
            sample.pred,
        )
        acc = (0.0, 0.0, 0.0, acc[3], acc[4], acc[5])
        if BASE:
            used = 0  # the slots taken this step, a bit each
            if reach_base:
                # the base disks within reach; each one's spring is kept in a slot of
                # particle i (its own if it has one, else a free one not taken this step)
                reach = ri + params.base_radius
                screen = reach + band if ONSET else reach  # ONSET: the dashpot band too
                jlo, jhi = _base_range(kin[0], screen, params, inv_spacing)
                for jj in range(jlo, jhi + 1):
                    jb = _base_disk(jj, params.base_count)
                    if jb < 0:
                        continue
                    dx = kin[0] - (params.base_x0 + jj * params.base_spacing)
                    hit, normal = _disk_normal(dx, yi - params.base_y, reach, screen, kin, dt)
                    if not hit:
                        continue
                    slot = -1
                    xi_old = 0.0
                    if FRICTION:
                        for q in range(n_slots):
                            if base_j[i, q] == jb:
                                slot = q
                                break
                        if slot < 0:
                            for q in range(n_slots):
                                if base_j[i, q] < 0 and not (used >> q) & 1:
                                    slot = q
                                    break
                        if slot < 0:
                            status = BASE_SLOTS
                            bad = i
                            continue
                        xi_old = base_xi[i, slot] if base_j[i, slot] == jb else 0.0
                    acc, xi_new, fc = _disk_contact(normal, kin, xi_old, law, dt, sample, acc)
                    if CONTACT_STRESS:  # the partner b is the base disk
                        branch = (-dx, params.base_y - yi)
                        torques = (fc[2] * ri, fc[2] * params.base_radius)
                        add_contact(sums, writer, yi, branch, (fc[0], fc[1]), torques, grid)
                    if FRICTION:
                        base_j[i, slot] = jb
                        base_xi[i, slot] = xi_new
                        used |= 1 << slot
            if FRICTION:
                # drop the springs of contacts that ended (the slots not used this step), and
                # keep a held spring in slot 0, so the out-of-reach tests read one slot
                held = -1
                for q in range(n_slots):
                    if (used >> q) & 1:
                        held = q if held < 0 else held
                    elif base_j[i, q] >= 0:
                        base_j[i, q] = -1
                        base_xi[i, q] = 0.0
                if held > 0:
                    base_j[i, 0] = base_j[i, held]
                    base_xi[i, 0] = base_xi[i, held]
                    base_j[i, held] = -1
                    base_xi[i, held] = 0.0
        if WALL:
            xi_old = wall_xi[i] if FRICTION else 0.0
            acc, xi_new, fc = _flat_contact(
                xi_old, params.wall_y + ri - yi, 1.0, kin, law, dt, sample, acc
            )
            if CONTACT_STRESS:
                if fc[3]:  # the branch ends at the contact point
                    add_flat_contact(sums, writer, yi, params.wall_y, fc, ri, grid)
            if FRICTION:
                wall_xi[i] = xi_new
        if LID:
            xi_old = lid_xi[i] if FRICTION else 0.0
            acc, xi_new, fc = _flat_contact(
                xi_old, yi + ri - params.lid_y, -1.0, kin, law, dt, sample, acc
            )
            if CONTACT_STRESS:
                if fc[3]:
                    add_flat_contact(sums, writer, yi, params.lid_y, fc, ri, grid)
            if FRICTION:
                lid_xi[i] = xi_new
        f_new[i, 0] += acc[0]
        f_new[i, 1] += acc[1]
        if FRICTION and ROTATION:
            tq_new[i] += acc[2]
        if SPARSE_FORCES:
            mark(mark_new, i)
    return Tally(acc[3], acc[4], acc[5]), status, bad


@njit(inline="always")
def _picked_listed(visit, n_listed, due_at, picked, due):
    """Of the listed particles visit[:n_listed], those whose reading is due, in the same
    order, into ``picked``; returns how many (a word of tests at a time, as
    pairs.picked_due: the loop before, which stored each one at the count's place, took
    ~2.8x as long in a /tmp copy of both, 254 listed, a quarter due)."""
    n = 0
    for first in range(0, n_listed, WORD):
        bits = due_word(due_at, visit, first, min(WORD, n_listed - first), due)
        while bits != 0:
            picked[n] = visit[first + trailing_zeros(bits)]
            bits &= bits - np.uint64(1)
            n += 1
    return n


@njit(inline="always")
def _base_span(params):
    """gap_bound's span for the base and its reciprocal: two of the largest reaches and two
    skins, about the d + R of a particle the pass reads near the base (beyond it the bound
    takes span - 2 R: it holds for any span)."""
    span = 2.0 * (params.largest_radius + params.base_radius + params.skin)
    return span, 1.0 / span


@njit(inline="always")
def _vertical_gap(yi, ri, params):
    """A lower bound on the gap between a particle and the nearest of the base, wall and
    lid: their heights alone (every base disk's centre is at base_y)."""
    gap = math.inf
    if BASE:
        gap = min(gap, yi - params.base_y - ri - params.base_radius)
    if WALL:
        gap = min(gap, yi - ri - params.wall_y)
    if LID:
        gap = min(gap, params.lid_y - yi - ri)
    return gap


@njit(inline="always")
def _boundary_gap(xi, yi, ri, params, inv_spacing, span):
    """A lower bound on the gap between a particle and the nearest of the base, wall and
    lid, the base's from its nearest disk (nearest_base_dx: a lower bound past the ends of a
    bounded base; kernel/pairs.gap_bound with ``span``, _base_span)."""
    gap = _vertical_gap(yi, ri, params)
    if BASE:
        dxn = nearest_base_dx(xi, params, inv_spacing)
        dyb = yi - params.base_y
        disk = gap_bound(dxn * dxn + dyb * dyb, ri + params.base_radius, span)
        gap = min(gap, disk) if WALL or LID else disk
    return gap


@njit(inline="always")
def nearest_base_dx(xi, params, inv_spacing):
    """x less the x of the nearest base disk: the disks' centres lie on one line at the
    spacing, so the nearest in x is the nearest of all (a lattice point past the ends of a
    bounded base is only nearer). A float floor: no round trip through an integer."""
    jn = np.floor((xi - params.base_x0) * inv_spacing + 0.5)
    return xi - (params.base_x0 + jn * params.base_spacing)


@njit(inline="always")
def _base_within_reach(xi, yi, ri, params, band, inv_spacing):
    """Whether the nearest base disk (or its dashpot's onset band) reaches the particle: all
    base disks sit at one height, so the nearest in x is the nearest of all, and out of its
    reach is out of every disk's (most particles in the first layer)."""
    dyb = yi - params.base_y
    screen_b = ri + params.base_radius + (band if ONSET else 0.0)
    if dyb < screen_b:
        dxn = nearest_base_dx(xi, params, inv_spacing)
        return dxn * dxn + dyb * dyb < screen_b * screen_b
    return False


@njit(**LLVM_INLINED_FLAGS)
def _kinematics(position, velocity, force, im, spin, params, pred):
    """A particle as its boundary contacts see it, from its (x, y, r), half-step velocity,
    force, 1/m and (spin, torque, 1/I): (x, y, r, half-step velocity, predicted velocity,
    half-step spin, predicted spin, m_eff = m: the other partner is fixed)."""
    ax = force[0] * im
    ay = force[1] * im
    if GRAVITY:
        ax += params.gx
        ay += params.gy
    wh = 0.0
    wp = 0.0
    if ROTATION:
        wh = spin[0]
        wp = wh
        if FRICTION:
            wp = wh + pred * spin[1] * spin[2]
    vhx, vhy = velocity
    vpx = vhx + pred * ax
    vpy = vhy + pred * ay
    return (position[0], position[1], position[2], vhx, vhy, vpx, vpy, wh, wp, 1.0 / im)


@njit(inline="always")
def _base_range(x, screen, params, inv_spacing):
    """The base disks (counted in spacings from disk 0) whose screen may reach x. A disk
    rounded out of the range by the reciprocal lies at |dx| = screen, outside it anyway."""
    x0 = params.base_x0
    jlo = int(math.floor((x - screen - x0) * inv_spacing))
    jhi = int(math.floor((x + screen - x0) * inv_spacing))
    return jlo, jhi


@njit(**LLVM_INLINED_FLAGS)
def _disk_normal(dx, dy, reach, screen, kin, dt):
    """A particle at (dx, dy) from a base disk's centre, ``reach`` the sum of the radii:
    (whether they touch or are within the dashpot's onset band, (n, overlap, v_n))."""
    r2 = dx * dx + dy * dy
    if r2 >= screen * screen:
        return False, (0.0, 0.0, 0.0, 0.0)
    r = math.sqrt(r2)
    if r > 0.0:
        nx = dx / r
        ny = dy / r
    else:
        nx = 0.0
        ny = 1.0
    delta = reach - r
    vn = kin[5] * nx + kin[6] * ny
    if delta <= 0.0 and (not ONSET or delta <= -0.5 * abs(vn) * dt):
        return False, (0.0, 0.0, 0.0, 0.0)
    return True, (nx, ny, delta, vn)


@njit(**LLVM_INLINED_FLAGS)
def _disk_contact(normal, kin, xi_old, law, dt, sample, acc):
    """A particle against a base disk (``normal``: n, overlap and v_n, from _disk_normal)
    with the spring ``xi_old``: forces, torque and tallies into ``acc``. Returns (acc, the
    new spring, this contact's (f_x, f_y, -F_t: the torque on a partner is -F_t times its
    radius; 0 without rotation))."""
    nx, ny, delta, vn = normal
    xi_, yi, ri, vhx, vhy, vpx, vpy, wh, wp, meff = kin
    fx, fy, torque, elastic, contacts, dissipated = acc
    vt_h = 0.0
    vt_p = 0.0
    if FRICTION:
        vt_h = -vhx * ny + vhy * nx
        vt_p = -vpx * ny + vpy * nx
        if ROTATION:
            vt_h -= ri * wh
            vt_p -= ri * wp
    fn, ft, xi_new, e_el, diss = contact_law(
        delta, vn, vt_h, vt_p, xi_old, meff, law, dt, sample.spring_dt
    )
    if FRICTION:
        torque -= ri * ft
    fcx = fn * nx - ft * ny
    fcy = fn * ny + ft * nx
    fx += fcx
    fy += fcy
    elastic += e_el
    dissipated += diss
    if delta > 0.0:
        contacts += 1
    lever = -ft if ROTATION else 0.0
    return (fx, fy, torque, elastic, contacts, dissipated), xi_new, (fcx, fcy, lever)


@njit(inline="always")
def _base_disk(jj, nb):
    """Base disk number of the jj-th spacing from base disk 0: wrapped when periodic, -1 past
    the ends of a bounded base."""
    if PERIODIC:
        # x is wrapped into [0, L): jj is at most a few disks outside [0, nb), so one add or
        # subtract is jj % nb without an integer division
        jb = jj
        if jb < 0:
            jb += nb
            if jb < 0:
                jb = jj % nb
        elif jb >= nb:
            jb -= nb
            if jb >= nb:
                jb = jj % nb
        return jb
    if jj < 0 or jj >= nb:
        return -1
    return jj


@njit(**LLVM_INLINED_FLAGS)
def _flat_contact(xi_old, delta, ny, kin, law, dt, sample, acc):
    """A particle against a plane with normal (0, ny) (the wall: +1, the lid: -1) at overlap
    ``delta`` with the spring ``xi_old``: forces, torque and tallies into ``acc``. Returns
    (acc, the new spring: 0 where the contact is over, this contact's (f_x, f_y, -F_t as
    _disk_contact's, whether there is one))."""
    xi_, yi, ri, vhx, vhy, vpx, vpy, wh, wp, meff = kin
    fx, fy, torque, elastic, contacts, dissipated = acc
    # n = (0, ny), t = z x n = (-ny, 0)
    vn = vpy * ny
    if delta <= 0.0 and (not ONSET or delta <= -0.5 * abs(vn) * dt):
        return acc, 0.0, (0.0, 0.0, 0.0, False)
    vt_h = 0.0
    vt_p = 0.0
    if FRICTION:
        vt_h = -vhx * ny
        vt_p = -vpx * ny
        if ROTATION:
            vt_h -= ri * wh
            vt_p -= ri * wp
    fn, ft, xi_new, e_el, diss = contact_law(
        delta, vn, vt_h, vt_p, xi_old, meff, law, dt, sample.spring_dt
    )
    if FRICTION:
        torque -= ri * ft
    fx += -ft * ny
    fy += fn * ny
    elastic += e_el
    dissipated += diss
    if delta > 0.0:
        contacts += 1
    lever = -ft if ROTATION else 0.0
    return (fx, fy, torque, elastic, contacts, dissipated), xi_new, (-ft * ny, fn * ny, lever, True)


@njit(inline="always")
def _bands(params, margin):
    """The heights that bound the boundary pass's bands, ``margin`` from the base's top, the
    wall and the lid: (a particle's bottom below the first two, its top above the third)."""
    return (
        params.base_y + params.base_radius + margin,
        params.wall_y + margin,
        params.lid_y - margin,
    )


@njit(**NUMBA_FLAGS)
def near_boundaries(x_build, rad, params, visit):
    """The flowing particles that may come near the base, the wall or the lid (within the
    bands of ``external_forces``) before the next list build, into ``visit`` in increasing
    order (from ``visit[n_flow]`` on with THREADS, whose pass keeps its scratch before it);
    returns how many.

    No particle moves more than half the skin from where it was at the build before the
    next one (``run_steps`` rebuilds the list before any force pass where one may have), so
    a particle within a band at a step was within the band widened by half a skin at the
    build (and a rounding margin). The boundary pass visits these alone, in the same order:
    every other particle is one it would skip at its first test, so the numbers are those of
    a pass over every particle. In MN01's flow they are a quarter of the disks."""
    # the bands' half skin and half a skin of travel
    near_base, near_wall, near_lid = _bands(params, params.skin * (1.0 + 1e-9))
    start = params.n_flow if THREADS else 0
    n = 0
    for i in range(params.n_flow):
        y = x_build[i, 1]
        r = rad[i]
        slack = 1e-12 * (abs(y) + r)  # the rounding of y -/+ r, at any height
        near = False
        if BASE:
            near = near | (y - r - slack < near_base)
        if WALL:
            near = near | (y - r - slack < near_wall)
        if LID:
            near = near | (y + r + slack > near_lid)
        visit[start + n] = i  # (kept only when near: branch free)
        n += near
    return n


@njit(**INNER_FLAGS)
def _screen(x, rad, base_j, wall_xi, lid_xi, params, band, near, lo, hi, visit, n_listed):
    """The particles in [lo, hi) that the boundary pass must visit, into ``visit[lo:]`` (as
    offsets from lo); returns how many. With BOUNDARY_LIST only the particles of [lo, hi)
    among the ``n_listed`` at ``visit[n_flow:]`` (``near_boundaries``) are screened.

    A large scene streams its particles from L3 or memory, where a branch that goes either
    way (a particle of the first layer is near the base about half the time) waits on a load
    each time it is mispredicted: a screen with branches costs 5.3 ns a particle at N = 10^5
    against 1.2 at 10^4. So the large scenes list, in two branch-free passes, the particles
    the pass would do anything for: those near the base, wall or lid (a light pass over every
    particle), and of those the ones within reach of the nearest base disk, of the wall or of
    the lid, or holding a spring to drop (a held base spring is always in slot 0). Small
    scenes, whose state is in L1, visit every particle (cheaper there)."""
    near_base, near_wall, near_lid = near
    band_or_0 = band if ONSET else 0.0
    inv_spacing = 1.0 / params.base_spacing if BASE else 1.0
    n_near = 0
    # the candidates: the listed particles of [lo, hi) (a sorted run of the list), else all
    first, end = lo, hi
    if BOUNDARY_LIST:
        n_flow = params.n_flow
        first = _lower_bound(visit, n_flow, n_flow + n_listed, lo)
        end = _lower_bound(visit, first, n_flow + n_listed, hi)
    for k in range(first, end):
        i = visit[k] if BOUNDARY_LIST else k
        is_near = False
        if BASE:
            is_near = is_near | (x[i, 1] - rad[i] < near_base)
        if WALL:
            is_near = is_near | (x[i, 1] - rad[i] < near_wall)
        if LID:
            is_near = is_near | (x[i, 1] + rad[i] > near_lid)
        visit[lo + n_near] = i - lo
        n_near += is_near
    n_visit = 0
    for k in range(n_near):
        i = lo + visit[lo + k]
        yi = x[i, 1]
        ri = rad[i]
        take = False
        if BASE:
            dyb = yi - params.base_y
            screen_b = ri + params.base_radius + band_or_0
            dxn = nearest_base_dx(x[i, 0], params, inv_spacing)
            take = dxn * dxn + dyb * dyb < screen_b * screen_b
            if FRICTION:
                take = take | (base_j[i, 0] >= 0)
        if WALL:
            take = take | (params.wall_y + ri - yi > -band_or_0)
            if FRICTION:
                take = take | (wall_xi[i] != 0.0)
        if LID:
            take = take | (yi + ri - params.lid_y > -band_or_0)
            if FRICTION:
                take = take | (lid_xi[i] != 0.0)
        visit[lo + n_visit] = i - lo  # n_visit <= k: never overwrites an entry still to be read
        n_visit += take
    return n_visit
