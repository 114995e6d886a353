"""The DEM time loop, written once and specialised per effect set.

:mod:`granflow_dem.compose` copies this file into the kernel cache with the flag block below
replaced by the scene's effects (``FRICTION = False`` ...). numba freezes module globals as
compile-time constants, so every ``if FRICTION:`` is decided when that copy is compiled: the
machine code of a frictionless scene has no tangential code at all, not a per-pair test. Each
copy is a real file, so ``cache=True`` keeps one compiled loop per effect set on disk.

Integrator: velocity Verlet (kick-drift-kick, second order, symplectic for the conservative
forces). Dissipative forces need the velocity at the end of the step, which velocity Verlet
does not have yet; they use the second-order prediction v(t+dt) ~ v(t) + dt a(t), and the
tangential spring grows with the half-step (drift) velocity, the midpoint rule. Both keep the
scheme second order where the forces are smooth; where they jump or start (a contact's start
and end) the ONSET quadrature of contact_law keeps it second order (tests/dem/test_collisions.py
and test_oblique.py measure the order against exact results and an independent integration).

Contact law (pair, base disk or wall), n the unit normal towards particle i, t = z x n:
  F_n = k_n delta - gamma_n v_n            v_n = (v_i - v_j) . n (negative when approaching)
  xi += v_t dt (ONSET: only the part of dt in contact), F_t = -k_t xi - gamma_t v_t,
  |F_t| <= mu F_n (spring rescaled to the cap); torque on each partner: -r F_t.
The tangential spring is a scalar along t: in 2D that is the stored spring rotated with the
contact plane, keeping its length (LAMMPS' rotate-and-rescale).
"""

import math

import numpy as np
from numba import njit, prange
from numba.cpython.unsafe.numbers import trailing_zeros  # (numba's own, for its gcd)

from granflow_dem._flags import NUMBA_FLAGS, PARALLEL_FLAGS
from granflow_dem._kernels import build_pairs, transfer_history
from granflow_dem._layout import (
    A_BAD_PARTICLE,
    A_CONTACTS,
    A_DISSIPATED,
    A_ELASTIC,
    A_REBUILDS,
    BASE_SLOTS,
    FAR_AWAY,
    NOT_FINITE,
    OK,
    P_BAND,
    P_BLOCK,
    P_BN,
    P_BR,
    P_BS,
    P_BX0,
    P_BY,
    P_DT,
    P_GN,
    P_GT,
    P_GX,
    P_GY,
    P_KN,
    P_KT,
    P_L,
    P_LY,
    P_MU,
    P_SKIN,
    P_VMAX,
    P_WY,
    TOO_FAST,
)

# --- effect flags: granflow_dem.compose rewrites this block ---
GRAVITY = True
CONTACT = True
FRICTION = True
ROTATION = True
BASE = True
WALL = True
LID = True
PERIODIC = True
CLIP = False
LAMMPS = False
ONSET = True
THREADS = False
# --- end of effect flags ---
# The large-scene kernel (THREADS) zeroes forces and kicks spins only where a force was
# written (run_steps): its state streams from L3 or memory, where the dense passes cost more
# than marking. Small scenes keep the dense passes, which are SIMD loops over L1 there (the
# marks made MN01 at N = 10^3 5 % slower).
SPARSE_FORCES = THREADS
# particles per block of a THREADS step (run_steps): the block's state stays in L2 from its
# force passes to its kick; smaller blocks pay more per-call overhead (256: 10 % slower)
FUSED_BLOCK = 1024


@njit(**NUMBA_FLAGS)
def contact_law(
    delta, vn, vt_half, vt_pred, xi_old, meff, kn, kt, mu, gcoef, gt_ratio, dt, spring_dt
):
    """One contact: (F_n, F_t, new spring, elastic energy, dissipated energy this step).

    ``vn``/``vt_pred`` are predicted end-of-step velocities (dashpots), ``vt_half`` the drift
    velocity (spring), which grows by ``vt_half`` times the part of ``spring_dt`` in contact
    (``spring_dt`` = 0 when priming). Dissipation is accounted as it happens (dashpot power,
    clipped spring work, spring energy lost in a slip), so it is never negative for
    gamma_t = 0.
    """
    if LAMMPS:
        gamma_n = gcoef * meff  # one damping rate for every pair, scaled by its m_eff
    else:
        gamma_n = gcoef * math.sqrt(meff)  # every pair type gets the configured e_n
    weight = 1.0  # the part of this force sample's time in contact (ONSET)
    touched = 1.0  # the part of the last step in contact: the time the spring slips (ONSET)
    spring_weight = 1.0  # the weight of the spring force (ONSET: the dashpot's as it parts)
    if ONSET:
        # The dashpot force jumps where a contact starts and ends. A force sample stands for the
        # time from half a step before to half a step after it, so each sample's dashpot is
        # weighted by the part of that time in contact: a ramp 1/2 + delta / (|v_n| dt) clipped
        # to [0, 1], which starts half a step's travel before touching. Over consecutive samples
        # these weights add up to the exact contact time whatever the phase of the jump
        # (a partition of unity), so a collision's impulse is second order in dt; the band
        # shrinks to nothing as dt -> 0. Elsewhere the weight is 1.
        # The tangential spring counts the slip from the instant of touching (Cundall-Strack),
        # delta / |v_n| before this sample, to the instant of parting, (delta + |v_n| dt) / |v_n|
        # after the last one: it grows by v_t times the part of the step in contact, not a
        # whole step. Its force starts from zero but can jump to zero where the contact parts
        # (with the |F_n| cap of the lammps convention), so there it takes the dashpot's weight.
        band = abs(vn) * dt
        if delta < band:
            travel = delta / band if band > 0.0 else -1.0  # the overlap in steps of travel
            if delta < 0.5 * band:
                weight = max(0.5 + travel, 0.0)
                gamma_n *= weight
            if vn < 0.0:
                touched = max(travel, 0.0)
            else:
                touched = min(max(1.0 + travel, 0.0), 1.0)
                spring_weight = weight
    spring = kn * delta if delta > 0.0 else 0.0
    fn = spring - gamma_n * vn
    if CLIP:
        if fn < 0.0:
            fn = 0.0
    dissipated = (spring - fn) * vn * dt
    elastic = 0.5 * spring * delta
    ft = 0.0
    xi = 0.0
    if FRICTION:
        gamma_t = gt_ratio * gamma_n
        xi = xi_old + vt_half * (touched * spring_dt)
        ft = -kt * xi * spring_weight - gamma_t * vt_pred
        if LAMMPS:
            cap = mu * abs(fn)
        else:
            cap = mu * max(fn, 0.0)
        if abs(ft) > cap:  # (so spring_weight > 0: a zero weight leaves ft = 0)
            ft_capped = cap if ft > 0.0 else -cap
            xi_capped = -(ft_capped + gamma_t * vt_pred) / (kt * spring_weight)
            dissipated += 0.5 * kt * (xi * xi - xi_capped * xi_capped)
            xi = xi_capped
            ft = ft_capped
        dissipated += gamma_t * vt_pred * vt_pred * dt
        elastic += 0.5 * kt * xi * xi
    return fn, ft, xi, elastic, dissipated


@njit(**NUMBA_FLAGS)
def _mark(mark, k):
    """Set bit k of the bit set ``mark`` (64 particles a word; see run_steps)."""
    mark[k >> 6] |= np.uint64(1) << np.uint64(k & 63)


@njit(**NUMBA_FLAGS)
def external_forces(
    n_flow,
    x,
    v,
    w,
    fold,
    told,
    fout,
    tout,
    inv_m,
    inv_I,
    rad,
    base_j,
    base_xi,
    wall_xi,
    lid_xi,
    prm,
    pred,
    x_dt,
    visit,
    first,
    mark,
):
    """Forces of the regular base, the flat wall and the lid on every flowing particle, in one
    pass (one call per step: a call per particle would pay numba's array-argument overhead).
    ``visit`` is scratch for the particles to visit (n_flow long; THREADS only). The arrays
    may be a slice of the particles from number ``first`` on; each particle whose force is
    written is marked in ``mark`` (by its number in the whole scene) in a SPARSE_FORCES kernel
    (see run_steps).
    Returns (elastic, contacts, dissipated, status, bad particle)."""
    gx = prm[P_GX]
    gy = prm[P_GY]
    kn = prm[P_KN]
    kt = prm[P_KT]
    mu = prm[P_MU]
    gcoef = prm[P_GN]
    gt_ratio = prm[P_GT]
    dt = prm[P_DT]
    skin_half = 0.5 * prm[P_SKIN]
    near_base = prm[P_BY] + prm[P_BR] + skin_half
    near_wall = prm[P_WY] + skin_half
    near_lid = prm[P_LY] - skin_half
    elastic = 0.0
    contacts = 0
    dissipated = 0.0
    status = OK
    bad = -1
    band = prm[P_BAND]  # bounds dt |v_n| / 2 of every contact (ONSET only)
    inv_spacing = 1.0 / prm[P_BS] if BASE else 1.0
    n_visit = n_flow
    if THREADS:
        # A large scene streams its particles from L3 or memory, where a branch that goes
        # either way (a particle of the first layer is near the base about half the time)
        # waits on a load each time it is mispredicted: a screen with branches costs 5.3 ns
        # a particle at N = 10^5 against 1.2 at 10^4. So the large scenes list, in two
        # branch-free passes, the particles the loop below would do anything for: those near
        # the base, wall or lid (a light pass over every particle), and of those the ones
        # within reach of the nearest base disk, of the wall or of the lid, or holding a
        # spring to drop (a held base spring is always in slot 0). The loop visits only
        # those; small scenes, whose state is in L1, visit every particle (cheaper there).
        band_or_0 = band if ONSET else 0.0
        n_near = 0
        for i in range(n_flow):
            near = False
            if BASE:
                near = near | (x[i, 1] - rad[i] < near_base)
            if WALL:
                near = near | (x[i, 1] - rad[i] < near_wall)
            if LID:
                near = near | (x[i, 1] + rad[i] > near_lid)
            visit[n_near] = i
            n_near += near
        n_visit = 0
        for k in range(n_near):
            i = visit[k]
            yi = x[i, 1]
            ri = rad[i]
            take = False
            if BASE:
                dyb = yi - prm[P_BY]
                screen_b = ri + prm[P_BR] + band_or_0
                jn = np.floor((x[i, 0] - prm[P_BX0]) * inv_spacing + 0.5)
                dxn = x[i, 0] - (prm[P_BX0] + jn * prm[P_BS])
                take = dxn * dxn + dyb * dyb < screen_b * screen_b
                if FRICTION:
                    take = take | (base_j[i, 0] >= 0)
            if WALL:
                take = take | (prm[P_WY] + ri - yi > -band_or_0)
                if FRICTION:
                    take = take | (wall_xi[i] != 0.0)
            if LID:
                take = take | (yi + ri - prm[P_LY] > -band_or_0)
                if FRICTION:
                    take = take | (lid_xi[i] != 0.0)
            visit[n_visit] = i  # n_visit <= k: never overwrites an entry still to be read
            n_visit += take
    for k in range(n_visit):
        i = visit[k] if THREADS else k
        yi = x[i, 1]
        ri = rad[i]
        near = False
        if BASE:
            # a particle in contact (or holding a spring) is within the skin: a spring is always
            # cleared before its particle can leave this band, as no step moves half a skin
            near = near or yi - ri < near_base
        if WALL:
            near = near or yi - ri < near_wall
        if LID:
            near = near or yi + ri > near_lid
        if not near:
            continue
        # can anything touch it this step (or be within the dashpot's onset band)? Most
        # particles near the base are not: they pay this test only, not the predictions below
        reach_any = False
        reach_base = False
        if BASE:
            dyb = yi - prm[P_BY]
            screen_b = ri + prm[P_BR] + (band if ONSET else 0.0)
            if dyb < screen_b:
                # all base disks sit at one height, so the nearest in x is the nearest of all:
                # out of its reach, out of every disk's (most particles in the first layer)
                # (a float floor: no round trip through an integer)
                jn = np.floor((x[i, 0] - prm[P_BX0]) * inv_spacing + 0.5)
                dxn = x[i, 0] - (prm[P_BX0] + jn * prm[P_BS])
                reach_base = dxn * dxn + dyb * dyb < screen_b * screen_b
            reach_any = reach_base
        if WALL:
            reach_any = reach_any or prm[P_WY] + ri - yi > (-band if ONSET else 0.0)
        if LID:
            reach_any = reach_any or yi + ri - prm[P_LY] > (-band if ONSET else 0.0)
        if not reach_any:
            if FRICTION:  # out of reach: any contact has ended, and its history goes with it
                if BASE:
                    if base_j[i, 0] >= 0:  # slot 0 holds a spring whenever any slot does
                        for s in range(base_j.shape[1]):
                            base_j[i, s] = -1
                            base_xi[i, s] = 0.0
                if WALL:
                    wall_xi[i] = 0.0
                if LID:
                    lid_xi[i] = 0.0
            continue
        im = inv_m[i]
        ax = fold[i, 0] * im
        ay = fold[i, 1] * im
        if GRAVITY:
            ax += gx
            ay += gy
        wh = 0.0
        wp = 0.0
        if ROTATION:
            wh = w[i]
            wp = wh
            if FRICTION:
                wp = wh + pred * told[i] * inv_I[i]
        # (written out here, not called: a numba call with array arguments costs more than
        # the work for a particle that only nears the base)
        xi_ = x[i, 0]
        vhx = v[i, 0]
        vhy = v[i, 1]
        vpx = vhx + pred * ax
        vpy = vhy + pred * ay
        fx = 0.0
        fy = 0.0
        torque = 0.0
        meff = 1.0 / inv_m[i]  # the other partner is fixed: m_eff = m_i
        if BASE:
            yb = prm[P_BY]
            rb = prm[P_BR]
            reach = ri + rb
            screen = reach + band if ONSET else reach  # ONSET: the dashpot band too
            if reach_base:
                x0 = prm[P_BX0]
                spacing = prm[P_BS]
                nb = int(prm[P_BN])
                # a disk rounded out of [jlo, jhi] by the reciprocal lies at |dx| = screen,
                # outside the screen anyway
                jlo = int(math.floor((xi_ - screen - x0) * inv_spacing))
                jhi = int(math.floor((xi_ + screen - x0) * inv_spacing))
                used = 0
                for jj in range(jlo, jhi + 1):
                    if PERIODIC:
                        # x is wrapped into [0, L): jj is at most a few disks outside [0, nb),
                        # so one add or subtract is jj % nb without an integer division
                        jb = jj
                        if jb < 0:
                            jb += nb
                            if jb < 0:
                                jb = jj % nb
                        elif jb >= nb:
                            jb -= nb
                            if jb >= nb:
                                jb = jj % nb
                    else:
                        if jj < 0 or jj >= nb:
                            continue
                        jb = jj
                    dx = xi_ - (x0 + jj * spacing)
                    dy = yi - yb
                    r2 = dx * dx + dy * dy
                    if r2 >= screen * screen:
                        continue
                    r = math.sqrt(r2)
                    if r > 0.0:
                        nx = dx / r
                        ny = dy / r
                    else:
                        nx = 0.0
                        ny = 1.0
                    delta = reach - r
                    vn = vpx * nx + vpy * ny
                    if delta <= 0.0 and (not ONSET or delta <= -0.5 * abs(vn) * dt):
                        continue
                    vt_h = 0.0
                    vt_p = 0.0
                    slot = -1
                    xi_old = 0.0
                    if FRICTION:
                        vt_h = -vhx * ny + vhy * nx
                        vt_p = -vpx * ny + vpy * nx
                        if ROTATION:
                            vt_h -= ri * wh
                            vt_p -= ri * wp
                        for s in range(base_j.shape[1]):
                            if base_j[i, s] == jb:
                                slot = s
                                break
                        if slot < 0:
                            for s in range(base_j.shape[1]):
                                if base_j[i, s] < 0 and not (used >> s) & 1:
                                    slot = s
                                    break
                        if slot < 0:
                            status = BASE_SLOTS
                            bad = i
                            continue
                        xi_old = base_xi[i, slot] if base_j[i, slot] == jb else 0.0
                    fn, ft, xi_new, e_el, diss = contact_law(
                        delta, vn, vt_h, vt_p, xi_old, meff, kn, kt, mu, gcoef, gt_ratio, dt, x_dt
                    )
                    if FRICTION:
                        base_j[i, slot] = jb
                        base_xi[i, slot] = xi_new
                        used |= 1 << slot
                        torque -= ri * ft
                    fx += fn * nx - ft * ny
                    fy += fn * ny + ft * nx
                    elastic += e_el
                    dissipated += diss
                    if delta > 0.0:
                        contacts += 1
                if FRICTION:
                    for s in range(base_j.shape[1]):
                        if not (used >> s) & 1 and base_j[i, s] >= 0:
                            base_j[i, s] = -1  # contact ended: its history goes with it
                            base_xi[i, s] = 0.0
                    # keep a held spring in slot 0, so the out-of-reach test above reads one slot
                    if base_j[i, 0] < 0:
                        for s in range(1, base_j.shape[1]):
                            if base_j[i, s] >= 0:
                                base_j[i, 0] = base_j[i, s]
                                base_xi[i, 0] = base_xi[i, s]
                                base_j[i, s] = -1
                                base_xi[i, s] = 0.0
                                break
            elif FRICTION:
                for s in range(base_j.shape[1]):
                    if base_j[i, s] >= 0:
                        base_j[i, s] = -1
                        base_xi[i, s] = 0.0
        if WALL or LID:
            for side in range(2):
                if side == 0:
                    if not WALL:
                        continue
                    delta = prm[P_WY] + ri - yi
                    ny = 1.0
                else:
                    if not LID:
                        continue
                    delta = yi + ri - prm[P_LY]
                    ny = -1.0
                # n = (0, ny), t = z x n = (-ny, 0)
                vn = vpy * ny
                if delta <= 0.0 and (not ONSET or delta <= -0.5 * abs(vn) * dt):
                    if FRICTION:
                        if side == 0:
                            wall_xi[i] = 0.0
                        else:
                            lid_xi[i] = 0.0
                    continue
                vt_h = 0.0
                vt_p = 0.0
                xi_old = 0.0
                if FRICTION:
                    vt_h = -vhx * ny
                    vt_p = -vpx * ny
                    if ROTATION:
                        vt_h -= ri * wh
                        vt_p -= ri * wp
                    xi_old = wall_xi[i] if side == 0 else lid_xi[i]
                fn, ft, xi_new, e_el, diss = contact_law(
                    delta, vn, vt_h, vt_p, xi_old, meff, kn, kt, mu, gcoef, gt_ratio, dt, x_dt
                )
                if FRICTION:
                    if side == 0:
                        wall_xi[i] = xi_new
                    else:
                        lid_xi[i] = xi_new
                    torque -= ri * ft
                fx += -ft * ny
                fy += fn * ny
                elastic += e_el
                dissipated += diss
                if delta > 0.0:
                    contacts += 1
        fout[i, 0] += fx
        fout[i, 1] += fy
        if FRICTION and ROTATION:
            tout[i] += torque
        if SPARSE_FORCES:
            _mark(mark, first + i)
    return elastic, contacts, dissipated, status, bad


@njit(**NUMBA_FLAGS)
def pair_forces(
    n_flow,
    x,
    v,
    w,
    fold,
    told,
    fout,
    tout,
    inv_m,
    inv_I,
    rad,
    pair_i,
    pair_j,
    pair_xi,
    prm,
    pred,
    x_dt,
    j_lo,
    j_hi,
    mark,
):
    """Pair forces from the Verlet list; returns (elastic, contacts, dissipated). Each
    particle whose force is written is marked in ``mark`` in a SPARSE_FORCES kernel (see
    run_steps).

    With THREADS only the pairs whose j lies in [j_lo, j_hi) are taken (run_steps splits the
    list between threads by the particles each may write); otherwise every pair.

    ``v``/``w`` are drift velocities; the dashpots use v + pred * a_old (pred = dt/2 in a
    step, 0 when priming the forces of the initial state).
    """
    kn = prm[P_KN]
    kt = prm[P_KT]
    mu = prm[P_MU]
    gcoef = prm[P_GN]
    gt_ratio = prm[P_GT]
    length = prm[P_L]
    half = 0.5 * length
    gx = prm[P_GX]
    gy = prm[P_GY]
    band = prm[P_BAND]  # no pair's onset band reaches further (ONSET only)
    dt = prm[P_DT]
    elastic = 0.0
    dissipated = 0.0
    contacts = 0
    for p in range(pair_i.size):
        i = np.uint32(pair_i[p])  # unsigned: no negative-index wraparound on every access
        j = np.uint32(pair_j[p])
        if THREADS:
            if j < j_lo or j >= j_hi:
                continue
        dx = x[i, 0] - x[j, 0]
        if PERIODIC:
            if dx > half:
                dx -= length
            elif dx < -half:
                dx += length
        dy = x[i, 1] - x[j, 1]
        reach = rad[i] + rad[j]
        r2 = dx * dx + dy * dy
        screen = reach + band if ONSET else reach  # ONSET: the dashpot band, see contact_law
        if r2 >= screen * screen:
            if FRICTION:
                if pair_xi[p] != 0.0:
                    pair_xi[p] = 0.0  # contact ended: its history goes with it
            continue
        r = math.sqrt(r2)
        if r > 0.0:
            nx = dx / r
            ny = dy / r
        else:
            nx = 0.0
            ny = 1.0
        delta = reach - r
        imi = inv_m[i]
        imj = inv_m[j]
        flow_j = j < n_flow
        axi = fold[i, 0] * imi
        ayi = fold[i, 1] * imi
        if GRAVITY:
            axi += gx
            ayi += gy
        vpx = v[i, 0] + pred * axi
        vpy = v[i, 1] + pred * ayi
        vhx = v[i, 0]
        vhy = v[i, 1]
        if flow_j:
            axj = fold[j, 0] * imj
            ayj = fold[j, 1] * imj
            if GRAVITY:
                axj += gx
                ayj += gy
            vpx -= v[j, 0] + pred * axj
            vpy -= v[j, 1] + pred * ayj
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
                wsum_p = rad[i] * (w[i] + pred * told[i] * inv_I[i])
                if flow_j:
                    wsum_h += rad[j] * w[j]
                    wsum_p += rad[j] * (w[j] + pred * told[j] * inv_I[j])
                vt_h -= wsum_h
                vt_p -= wsum_p
            xi_old = pair_xi[p]
        meff = 1.0 / (imi + imj)  # only for pairs past the onset test
        fn, ft, xi_new, e_el, diss = contact_law(
            delta, vn, vt_h, vt_p, xi_old, meff, kn, kt, mu, gcoef, gt_ratio, dt, x_dt
        )
        fx = fn * nx - ft * ny
        fy = fn * ny + ft * nx
        fout[i, 0] += fx
        fout[i, 1] += fy
        if SPARSE_FORCES:
            _mark(mark, i)
        if flow_j:
            fout[j, 0] -= fx
            fout[j, 1] -= fy
            if SPARSE_FORCES:
                _mark(mark, j)
        if FRICTION:
            pair_xi[p] = xi_new
            if ROTATION:
                tout[i] -= rad[i] * ft
                if flow_j:
                    tout[j] -= rad[j] * ft
        elastic += e_el
        dissipated += diss
        if delta > 0.0:
            contacts += 1
    return elastic, contacts, dissipated


@njit(**NUMBA_FLAGS)
def rebuild(n_flow, x, rad, x_build, pair_i, pair_j, pair_xi, prm):
    """New Verlet list at the current positions, springs carried over. Returns the list and
    ok (False when a position is too far out for the cell hash)."""
    new_i, new_j, ok = build_pairs(x, rad, n_flow, prm[P_SKIN], prm[P_L], PERIODIC)
    if FRICTION:
        new_xi = transfer_history(pair_i, pair_j, pair_xi, new_i, new_j)
    else:
        new_xi = pair_xi
    for i in range(n_flow):
        x_build[i, 0] = x[i, 0]
        x_build[i, 1] = x[i, 1]
    return new_i, new_j, new_xi, ok


@njit(**NUMBA_FLAGS)
def prime_forces(
    n_flow,
    x,
    v,
    w,
    f,
    tq,
    inv_m,
    inv_I,
    rad,
    pair_i,
    pair_j,
    pair_xi,
    base_j,
    base_xi,
    wall_xi,
    lid_xi,
    prm,
    acc,
):
    """Forces and torques of the current state (before the first step), springs unchanged."""
    prm[P_BAND] = 0.5 * prm[P_SKIN]  # the widest onset band the screens allow
    f[:, :] = 0.0
    if FRICTION and ROTATION:
        tq[:] = 0.0
    elastic = 0.0
    contacts = 0
    zero = np.zeros_like(f)
    zt = np.zeros_like(tq)
    mark = np.zeros((n_flow + 63) // 64, np.uint64)  # (not needed here)
    if BASE or WALL or LID:
        e, c, _, _, _ = external_forces(
            n_flow,
            x,
            v,
            w,
            zero,
            zt,
            f,
            tq,
            inv_m,
            inv_I,
            rad,
            base_j,
            base_xi,
            wall_xi,
            lid_xi,
            prm,
            0.0,
            0.0,
            np.empty(n_flow, np.int32),
            0,
            mark,
        )
        elastic += e
        contacts += c
    if CONTACT:
        e, c, _ = pair_forces(
            n_flow,
            x,
            v,
            w,
            zero,
            zt,
            f,
            tq,
            inv_m,
            inv_I,
            rad,
            pair_i,
            pair_j,
            pair_xi,
            prm,
            0.0,
            0.0,
            0,
            _NO_END,
            mark,
        )
        elastic += e
        contacts += c
    acc[A_ELASTIC] = elastic
    acc[A_CONTACTS] = contacts


@njit(**NUMBA_FLAGS)
def _worst_speed(n_flow, v):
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


_ABS_BITS = np.int64(0x7FFFFFFFFFFFFFFF)  # every bit of a float64 but its sign
_INF_BITS = np.int64(0x7FF0000000000000)  # +inf; a NaN's magnitude bits are above it
_SQRT2_UP = math.sqrt(2.0) * (1.0 + 1e-12)  # sqrt(2) with a margin for rounding
_NO_END = np.int64(2**62)  # j_hi of a pair_forces call that takes every pair


@njit(**NUMBA_FLAGS)
def _speed_bound(vbits, nf2, bits):
    """sqrt(2) max_k |v_k| over the velocity components (bounds every particle's speed), or
    inf when a component is NaN or infinite. The max runs on the float bits as integers:
    for magnitudes the integer order is the float order, and an integer max vectorizes where a
    float max does not (it would have to assume no NaN)."""
    top = np.int64(0)
    for k in range(nf2):
        b = vbits[k] & _ABS_BITS
        top = b if b > top else top
    return _bits_to_speed(top, bits)


@njit(**NUMBA_FLAGS)
def _bits_to_speed(top, bits):
    """sqrt(2) times the float whose magnitude bits are ``top``; inf for a NaN or inf."""
    if top >= _INF_BITS:
        return math.inf
    bits[0] = top
    return bits.view(np.float64)[0] * _SQRT2_UP


@njit(**NUMBA_FLAGS)
def _largest_displacement(n_flow, x, x_build):
    """The largest distance any flowing particle has moved since the list was built."""
    moved2 = 0.0
    for i in range(n_flow):
        ddx = x[i, 0] - x_build[i, 0]
        ddy = x[i, 1] - x_build[i, 1]
        d2 = ddx * ddx + ddy * ddy
        moved2 = moved2 if moved2 > d2 else d2
    return math.sqrt(moved2)


@njit(**NUMBA_FLAGS)
def _kick_drift(vb, xb, fb, mb, g2, lo2, hi2, bb, zb, dt):
    """One block of velocity / position components (``bb`` is ``vb``'s bits): the kick, the
    drift, the integer max of |v_k|'s bits (see ``_speed_bound``) and zeroing the next forces
    ``zb``. Flat loops without branches, which LLVM vectorizes. Returns (any x outside
    [0, L), the max of the magnitude bits)."""
    m = vb.size
    if GRAVITY:
        for k in range(m):
            vb[k] = vb[k] + dt * (fb[k] * mb[k] + g2[k])
    else:
        for k in range(m):
            vb[k] = vb[k] + dt * (fb[k] * mb[k])
    outside = False
    for k in range(m):
        xn = xb[k] + dt * vb[k]
        xb[k] = xn
        if PERIODIC:
            outside |= (xn >= hi2[k]) | (xn < lo2[k])
    top = np.int64(0)
    for k in range(m):
        bk = bb[k] & _ABS_BITS
        top = bk if bk > top else top
    zb[:] = 0.0
    return outside, top


@njit(**NUMBA_FLAGS)
def _spin_kick(wb, tb, ib, zb, dt):
    """The spin kick of one block of particles, and zeroing their next torques ``zb``."""
    for i in range(wb.size):
        wb[i] += dt * tb[i] * ib[i]
    zb[:] = 0.0


@njit(**NUMBA_FLAGS)
def _spin_marked(w, tq, inv_I, mark, lo, hi, dt):
    """The spin kick of the particles in [lo, hi) (lo a multiple of 64) whose bit is set in
    ``mark``: the only ones whose torque is not zero. A step with few contacts reads a bit a
    particle and does the kick for the set bits only."""
    for q in range(lo >> 6, (hi + 63) >> 6):
        bits = mark[q]
        while bits != 0:
            k = (q << 6) + trailing_zeros(bits)
            bits &= bits - np.uint64(1)
            w[k] += dt * tq[k] * inv_I[k]


@njit(**NUMBA_FLAGS)
def _retire_marked(f, tq, mark, lo, hi):
    """Zero the forces (and torques) of the particles in [lo, hi) (lo a multiple of 64) whose
    bit is set in ``mark``, the only ones not zero, and clear their bits."""
    for q in range(lo >> 6, (hi + 63) >> 6):
        bits = mark[q]
        while bits != 0:
            k = (q << 6) + trailing_zeros(bits)
            bits &= bits - np.uint64(1)
            f[k, 0] = 0.0
            f[k, 1] = 0.0
            if ROTATION and FRICTION:
                tq[k] = 0.0
        mark[q] = 0


@njit(**(PARALLEL_FLAGS if THREADS else NUMBA_FLAGS))
def run_steps(
    n_steps,
    n_flow,
    x,
    v,
    w,
    f,
    tq,
    f2,
    tq2,
    inv_m,
    inv_I,
    rad,
    image,
    x_build,
    pair_i,
    pair_j,
    pair_xi,
    base_j,
    base_xi,
    wall_xi,
    lid_xi,
    prm,
    acc,
):
    """Advance ``n_steps`` steps, all inside this call.

    Velocity Verlet in its leapfrog form: the state holds x(t), the half-step velocity
    v(t - dt/2) and the forces f(t); the two half kicks between steps are one kick, so a step
    is a kick and a drift (flat, vectorized loops over the components), a speed bound that
    replaces every per-particle check, and the force loops.
    The full-step velocity is v(t - dt/2) + dt/2 a(t) (Simulation.velocities()).
    ``f``/``tq`` hold the current forces on entry and on return; ``f2``/``tq2`` are scratch.
    Returns (steps done, status, pair_i, pair_j, pair_xi): the neighbour list is rebuilt in
    here, after the drift, whenever a particle may have moved more than half the skin since
    the last build.
    """
    dt = prm[P_DT]
    hdt = 0.5 * dt
    length = prm[P_L]
    gx = prm[P_GX]
    gy = prm[P_GY]
    half_skin2 = (0.5 * prm[P_SKIN]) ** 2
    vmax2 = prm[P_VMAX] ** 2
    fc = f
    fn_ = f2
    tc = tq
    tn = tq2
    status = OK
    done = 0
    # The kick, drift and checks run as flat loops over the 2 n_flow velocity / position
    # components: no branches and few arrays per loop, so LLVM vectorizes them (SIMD), and
    # every number is computed exactly as a per-particle loop would compute it.
    nf2 = 2 * n_flow
    vf = v.reshape(-1)
    xf = x.reshape(-1)
    vbits = vf.view(np.int64)
    blk = int(prm[P_BLOCK])  # Simulation.kick_block: one block for small scenes
    span = max(blk, 2 * FUSED_BLOCK) if THREADS else blk  # components a kick may take at once
    # inv_m per component; with one mass (monodisperse) one block's worth serves every block,
    # which saves streaming a 2 N array through the kick each step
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
    # per-component constants repeat with period 2: one block's worth serves every block
    g2 = np.empty(span)  # gravity per component
    lo2 = np.empty(span)  # the periodic range per component: [0, L) for x, all of y
    hi2 = np.empty(span)
    for k in range(0, span, 2):
        g2[k] = gx
        g2[k + 1] = gy
        lo2[k] = 0.0
        hi2[k] = length
        lo2[k + 1] = -math.inf
        hi2[k + 1] = math.inf
    bits = np.empty(1, np.int64)  # a scalar bit cast, through memory
    visit = np.empty(n_flow if THREADS else 0, np.int32)  # external_forces' scratch
    n_blocks = (nf2 + blk - 1) // blk
    block_out = np.zeros(n_blocks, np.bool_)  # each block's results
    block_top = np.zeros(n_blocks, np.int64)
    # THREADS: particles [0, half) belong to part 0, [half, n_flow) to part 1; each part's
    # forces are written by one thread only, whatever the number of threads, so the numbers
    # never depend on it. (half is a multiple of 64: the parts never share a word of the
    # force marks below)
    half = n_flow // 2 // 64 * 64
    part_e = np.zeros(3)
    part_c = np.zeros(3, np.int64)
    part_d = np.zeros(3)
    part_st = np.zeros(2, np.int64)
    part_bad = np.zeros(2, np.int64)
    part_out = np.zeros(2, np.bool_)  # each part's kick: any x outside [0, L), max |v_k| bits
    part_top = np.zeros(2, np.int64)
    # speed bounds: |v_i| <= sqrt(2) max_k |v_k| over the components (an upper bound that
    # only widens screens; exact speeds are computed when a limit comes near)
    speed_old = _speed_bound(vbits, nf2, bits)
    # how far any particle may have moved since the list was built: the true distance now,
    # then grown by each step's bound on the longest step, so the loop needs no per-particle
    # distance test (a rebuild never changes a force: pairs beyond reach add nothing, and the
    # list is sorted)
    moved = _largest_displacement(n_flow, x, x_build) if CONTACT else 0.0
    speed_check = min(math.sqrt(vmax2), math.sqrt(half_skin2) / dt if CONTACT else math.inf)
    # Contact forces are sparse: in a dilute flow a particle touches something a few steps in
    # a hundred. So the force passes mark each particle whose force (and torque) they write,
    # in a bit set per force buffer (buffer 0 is the f / tq passed in, 1 the scratch f2 /
    # tq2; ``cur`` is the one the kick reads), and the step loop zeroes a buffer, and
    # kicks the spins, only where a mark is set, not for every particle: elsewhere the torque
    # is exactly zero and the kick would add +0.0 to a spin that is never -0.0 after the first
    # kick. At N = 10^5 that saves streaming, every step, the two arrays zeroed and the spin
    # kick's four (spins, torques, 1/I). A buffer whose contents came from outside this call
    # (``dense``), or any buffer of a kernel without SPARSE_FORCES, is zeroed and spin-kicked
    # whole.
    marks = np.zeros((2, (n_flow + 63) // 64), np.uint64)
    dense = np.ones(2, np.bool_)
    cur = 0
    spin = ROTATION and FRICTION
    # THREADS: the force pass of a step also does the next step's kick and drift, block by
    # block, while the block is in L2 (see below); only the first step of a call runs them as
    # a pass of their own
    kicked = False
    outside = False  # any x outside [0, L): only then look for particles to wrap
    top = np.int64(0)  # the max of |v_k|'s bits after the kick
    for step in range(n_steps):
        new = 1 - cur
        if not kicked:
            # kick (a whole step: the half kicks of two steps at once), drift, the speed bound
            # and zeroing the next forces, block by block
            ff = fc.reshape(-1)
            fnf = fn_.reshape(-1)
            outside = False
            top = np.int64(0)
            zero_dense = dense[new]
            spin_dense = dense[cur]
            # prange: the blocks in parallel with THREADS (each writes its own components and
            # result slots), a plain loop otherwise
            for b in prange(n_blocks):
                k0 = b * blk
                k1 = min(k0 + blk, nf2)
                out_b, top_b = _kick_drift(
                    vf[k0:k1],
                    xf[k0:k1],
                    ff[k0:k1],
                    inv_m2 if uniform_mass else inv_m2[k0:k1],
                    g2,
                    lo2,
                    hi2,
                    vbits[k0:k1],
                    fnf[k0:k1] if zero_dense else fnf[k0:k0],
                    dt,
                )
                block_out[b] = out_b
                block_top[b] = top_b
                if spin:
                    i0 = k0 // 2
                    i1 = k1 // 2
                    if spin_dense:
                        tz = tn[i0:i1] if zero_dense else tn[i0:i0]
                        _spin_kick(w[i0:i1], tc[i0:i1], inv_I[i0:i1], tz, dt)
                    elif zero_dense:
                        tn[i0:i1] = 0.0
            for b in range(n_blocks):
                outside |= block_out[b]
                top = top if top > block_top[b] else block_top[b]
            if spin and not spin_dense:
                _spin_marked(w, tc, inv_I, marks[cur], 0, n_flow, dt)
            if not zero_dense:
                _retire_marked(fn_, tn, marks[new], 0, n_flow)
            dense[new] = not SPARSE_FORCES
        kicked = False
        if PERIODIC and outside:
            for i in range(n_flow):
                xn = x[i, 0]
                if xn >= length:
                    x[i, 0] = xn - length
                    x_build[i, 0] -= length
                    image[i] += 1
                elif xn < 0.0:
                    x[i, 0] = xn + length
                    x_build[i, 0] += length
                    image[i] -= 1
        # sqrt(2) max_k |v_k| bounds every speed; inf for a NaN or infinite component
        speed_new = _bits_to_speed(top, bits)
        if speed_new >= speed_check:
            # near a limit (or not finite): the exact fastest speed decides
            max_speed2 = 0.0
            sum_speed2 = 0.0  # NaN-sticky, where a running max is not
            for i in range(n_flow):
                v2 = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1]
                max_speed2 = max_speed2 if max_speed2 > v2 else v2
                sum_speed2 += v2
            if not (max_speed2 < vmax2 and sum_speed2 == sum_speed2):  # too fast, or NaN
                status = NOT_FINITE
                acc[A_BAD_PARTICLE] = _worst_speed(n_flow, v)
                break
            if CONTACT and dt * dt * max_speed2 > half_skin2:  # the longest step, squared
                status = TOO_FAST
                acc[A_BAD_PARTICLE] = _worst_speed(n_flow, v)
                break
        moved += dt * speed_new
        need = moved * moved > half_skin2
        if ONSET:
            # |v_n| dt / 2 <= dt max|v_pred| for any pair: only pairs that close are screened
            # (capped at half the skin, the margin of the list and of the base / wall screens).
            # The predicted velocity v + dt/2 a = 1.5 v_new - 0.5 v_old is bounded by the
            # fastest speeds after and before the kick, so no per-particle prediction is needed
            # here; a looser bound only screens a few more pairs, it never changes a force.
            bound = 1.5 * speed_new + 0.5 * speed_old
            prm[P_BAND] = min(dt * bound, 0.5 * prm[P_SKIN])
        speed_old = speed_new
        if CONTACT and need:
            # the bound says some particle may have moved half the skin; the true largest
            # displacement since the build decides (it costs a hundredth of a rebuild)
            moved = _largest_displacement(n_flow, x, x_build)
            need = moved * moved > half_skin2
        if CONTACT and need:
            pair_i, pair_j, pair_xi, ok = rebuild(
                n_flow, x, rad, x_build, pair_i, pair_j, pair_xi, prm
            )
            if not ok:
                status = FAR_AWAY
                break
            acc[A_REBUILDS] += 1.0
            moved = 0.0
        if THREADS:
            # Two parts, each on one thread: particles [0, half) and [half, n_flow). The pairs
            # between the parts come first, in this thread. Then each part goes through its
            # particles in blocks of FUSED_BLOCK: the block's base / wall / lid forces, the
            # pairs of its rows (i in the block, j > i in the part), and, as every force on a
            # particle of the block is then summed (a pair (i', i) has i' < i, so it came in
            # this block or an earlier one), the next step's kick and drift of the block,
            # while what the force passes read of it is still in L2. After the part's last
            # block its spins are kicked and its old forces zeroed (nothing reads them again
            # this step). Not in the last step of a call (which hands back x(t), v(t - dt/2)
            # and f(t)). A particle's forces are summed in an order that is a function of the
            # numbering and the list only: never of the thread count, nor of where a run is
            # cut into calls.
            fuse = step + 1 < n_steps
            n_lo = np.searchsorted(pair_i, half)  # pairs with i < half
            part_e[2], part_c[2], part_d[2] = pair_forces(
                n_flow,
                x,
                v,
                w,
                fc,
                tc,
                fn_,
                tn,
                inv_m,
                inv_I,
                rad,
                pair_i[:n_lo],
                pair_j[:n_lo],
                pair_xi[:n_lo] if FRICTION else pair_xi,
                prm,
                hdt,
                dt,
                half,
                _NO_END,
                marks[new],
            )
            ff = fc.reshape(-1)
            fnf = fn_.reshape(-1)
            kb = FUSED_BLOCK
            for t in prange(2):
                i0 = 0 if t == 0 else half
                i1 = half if t == 0 else n_flow
                p = 0 if t == 0 else n_lo  # the part's rows are pair_i[p:p_end]
                p_end = n_lo if t == 0 else pair_i.size
                e = 0.0
                c = 0
                d = 0.0
                st = OK
                bad = -1
                out_t = False
                top_t = np.int64(0)
                for b0 in range(i0, i1, kb):
                    b1 = min(b0 + kb, i1)
                    if BASE or WALL or LID:
                        e1, c1, d1, st1, bad1 = external_forces(
                            b1 - b0,
                            x[b0:b1],
                            v[b0:b1],
                            w[b0:b1],
                            fc[b0:b1],
                            tc[b0:b1],
                            fn_[b0:b1],
                            tn[b0:b1],
                            inv_m[b0:b1],
                            inv_I[b0:b1],
                            rad[b0:b1],
                            base_j[b0:b1],
                            base_xi[b0:b1],
                            wall_xi[b0:b1],
                            lid_xi[b0:b1],
                            prm,
                            hdt,
                            dt,
                            visit[b0:b1],
                            b0,
                            marks[new],
                        )
                        e += e1
                        c += c1
                        d += d1
                        if st1 != OK and st == OK:
                            st = st1
                            bad = b0 + bad1
                    q = p + np.searchsorted(pair_i[p:p_end], b1)  # the block's rows end at q
                    e2, c2, d2 = pair_forces(
                        n_flow,
                        x,
                        v,
                        w,
                        fc,
                        tc,
                        fn_,
                        tn,
                        inv_m,
                        inv_I,
                        rad,
                        pair_i[p:q],
                        pair_j[p:q],
                        pair_xi[p:q] if FRICTION else pair_xi,
                        prm,
                        hdt,
                        dt,
                        0,
                        half if t == 0 else _NO_END,
                        marks[new],
                    )
                    p = q
                    e += e2
                    c += c2
                    d += d2
                    # (after a failed base pass nothing more is kicked: the run stops with an
                    # error after this step, and its state is not kept)
                    if fuse and st == OK:
                        k0 = 2 * b0
                        k1 = 2 * b1
                        out_b, top_b = _kick_drift(
                            vf[k0:k1],
                            xf[k0:k1],
                            fnf[k0:k1],
                            inv_m2 if uniform_mass else inv_m2[k0:k1],
                            g2,
                            lo2,
                            hi2,
                            vbits[k0:k1],
                            ff[k0:k0],
                            dt,
                        )
                        out_t |= out_b
                        top_t = top_t if top_t > top_b else top_b
                if fuse and st == OK:
                    # the part's spin kick (its torques are now whole), and its old forces
                    # zeroed: the next step writes them
                    if spin:
                        if SPARSE_FORCES:
                            _spin_marked(w, tn, inv_I, marks[new], i0, i1, dt)
                        else:
                            _spin_kick(w[i0:i1], tn[i0:i1], inv_I[i0:i1], tn[i0:i0], dt)
                    if dense[cur]:
                        fc[i0:i1] = 0.0
                        if spin:
                            tc[i0:i1] = 0.0
                    else:
                        _retire_marked(fc, tc, marks[cur], i0, i1)
                part_e[t] = e
                part_c[t] = c
                part_d[t] = d
                part_st[t] = st
                part_bad[t] = bad
                part_out[t] = out_t
                part_top[t] = top_t
            elastic = part_e[0] + part_e[1] + part_e[2]
            contacts = part_c[0] + part_c[1] + part_c[2]
            dissipated = part_d[0] + part_d[1] + part_d[2]
            for t in range(2):
                if part_st[t] != OK:
                    status = part_st[t]
                    acc[A_BAD_PARTICLE] = part_bad[t]
            if fuse and status == OK:
                kicked = True
                dense[cur] = not SPARSE_FORCES
                outside = part_out[0] | part_out[1]
                top = part_top[0] if part_top[0] > part_top[1] else part_top[1]
        else:
            elastic = 0.0
            contacts = 0
            dissipated = 0.0
            if BASE or WALL or LID:
                e, c, d, st, bad = external_forces(
                    n_flow,
                    x,
                    v,
                    w,
                    fc,
                    tc,
                    fn_,
                    tn,
                    inv_m,
                    inv_I,
                    rad,
                    base_j,
                    base_xi,
                    wall_xi,
                    lid_xi,
                    prm,
                    hdt,
                    dt,
                    visit,
                    0,
                    marks[new],
                )
                elastic += e
                contacts += c
                dissipated += d
                if st != OK:
                    status = st
                    acc[A_BAD_PARTICLE] = bad
            if CONTACT:
                e, c, d = pair_forces(
                    n_flow,
                    x,
                    v,
                    w,
                    fc,
                    tc,
                    fn_,
                    tn,
                    inv_m,
                    inv_I,
                    rad,
                    pair_i,
                    pair_j,
                    pair_xi,
                    prm,
                    hdt,
                    dt,
                    0,
                    _NO_END,
                    marks[new],
                )
                elastic += e
                contacts += c
                dissipated += d
        fc, fn_ = fn_, fc
        tc, tn = tn, tc
        cur = new
        acc[A_DISSIPATED] += dissipated
        acc[A_ELASTIC] = elastic
        acc[A_CONTACTS] = contacts
        done += 1
        if status != OK:
            break
    if done % 2 == 1:  # the current forces live in the scratch arrays: hand them back in f
        f[:, :] = fc
        if FRICTION and ROTATION:
            tq[:] = tc
    return done, status, pair_i, pair_j, pair_xi
