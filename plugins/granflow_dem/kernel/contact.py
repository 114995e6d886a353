"""The contact law of one contact: a disk on a disk, a base disk, the wall or the lid.

n is the unit normal towards particle i, t = z x n:
  F_n = k_n delta - gamma_n v_n            v_n = (v_i - v_j) . n (negative when approaching)
  xi += v_t dt (ONSET: only the part of dt in contact), F_t = -k_t xi - gamma_t v_t,
  |F_t| <= mu F_n (spring rescaled to the cap); torque on each partner: -r F_t.
The tangential spring is a scalar along t: in 2D that is the stored spring rotated with the
contact plane, keeping its length (LAMMPS' rotate-and-rescale).
"""

import math

from numba import njit

from granflow_dem._flags import INNER_FLAGS
from granflow_dem._layout import Law

from .flags import FRICTION, ONSET


@njit(inline="always")
def law_of(params):
    """The contact law's numbers out of the scene's (Params)."""
    return Law(
        params.k_n,
        params.k_t,
        params.mu,
        params.gamma_coef,
        params.gamma_t_ratio,
        params.clip_normal_force,
        params.lammps_damping,
    )


@njit(**INNER_FLAGS)
def contact_law(delta, vn, vt_half, vt_pred, xi_old, meff, law, dt, spring_dt):
    """One contact: (F_n, F_t, new spring, elastic energy, dissipated energy this step).

    ``vn``/``vt_pred`` are predicted end-of-step velocities (dashpots), ``vt_half`` the drift
    velocity (spring), which grows by ``vt_half`` times the part of ``spring_dt`` in contact
    (``spring_dt`` = 0 when priming). Dissipation is accounted as it happens (dashpot power,
    clipped spring work, spring energy lost in a slip), so it is never negative for
    gamma_t = 0.
    """
    if law.lammps:
        gamma_n = law.gamma_coef * meff  # one damping rate for every pair, scaled by m_eff
    else:
        gamma_n = law.gamma_coef * math.sqrt(meff)  # every pair type gets the configured e_n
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
    spring = law.k_n * delta if delta > 0.0 else 0.0
    fn = spring - gamma_n * vn
    if law.clip:
        if fn < 0.0:
            fn = 0.0
    dissipated = (spring - fn) * vn * dt
    elastic = 0.5 * spring * delta
    ft = 0.0
    xi = 0.0
    if FRICTION:
        kt = law.k_t
        gamma_t = law.gamma_t_ratio * gamma_n
        xi = xi_old + vt_half * (touched * spring_dt)
        ft = -kt * xi * spring_weight - gamma_t * vt_pred
        if law.lammps:
            cap = law.mu * abs(fn)
        else:
            cap = law.mu * max(fn, 0.0)
        if abs(ft) > cap:  # (so spring_weight > 0: a zero weight leaves ft = 0)
            ft_capped = cap if ft > 0.0 else -cap
            xi_capped = -(ft_capped + gamma_t * vt_pred) / (kt * spring_weight)
            dissipated += 0.5 * kt * (xi * xi - xi_capped * xi_capped)
            xi = xi_capped
            ft = ft_capped
        dissipated += gamma_t * vt_pred * vt_pred * dt
        elastic += 0.5 * kt * xi * xi
    return fn, ft, xi, elastic, dissipated
