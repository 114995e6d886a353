"""A slow, readable numpy mirror of one DEM step, for the bookkeeping of the compiled loop.

It copies the kernels' discretisation (granflow_dem/kernel/) on purpose, so it proves
nothing about the physics or the accuracy (tests/dem/test_oblique.py and test_collisions.py do
that against independent truth). What it checks is the bookkeeping the step loop does that a
plain loop does not: the Verlet list and its rebuilds, the base disks found from x / spacing
and their spring slots, springs carried with their pair, periodic images, the force and torque
assembly and the specialised effect flags. All pairs by brute force, every base disk tried,
springs in a dict keyed by contact.
"""

from __future__ import annotations

import math

import numpy as np


def contact(delta, vn, vt_half, vt_pred, xi_old, meff, p):
    """(F_n, F_t, new spring) of one contact, as contact_law in the kernels."""
    if p["lammps"]:
        gamma = p["gcoef"] * meff
    else:
        gamma = p["gcoef"] * math.sqrt(meff)
    band = abs(vn) * p["dt"]
    weight, touched, spring_weight = 1.0, 1.0, 1.0
    if p["onset"] and delta < band:
        travel = delta / band if band > 0 else -1.0
        if delta < 0.5 * band:
            weight = max(0.5 + travel, 0.0)
            gamma *= weight
        if vn < 0:
            touched = max(travel, 0.0)
        else:
            touched, spring_weight = min(max(1.0 + travel, 0.0), 1.0), weight
    spring = p["kn"] * delta if delta > 0 else 0.0
    fn = spring - gamma * vn
    if p["clip"]:
        fn = max(fn, 0.0)
    ft, xi = 0.0, 0.0
    if p["friction"]:
        gamma_t = p["gt_ratio"] * gamma
        xi = xi_old + vt_half * (touched * p["dt"])
        ft = -p["kt"] * xi * spring_weight - gamma_t * vt_pred
        cap = p["mu"] * (abs(fn) if p["lammps"] else max(fn, 0.0))
        if abs(ft) > cap:
            ft = math.copysign(cap, ft)
            xi = -(ft + gamma_t * vt_pred) / (p["kt"] * spring_weight)
    return fn, ft, xi


def in_reach(delta, vn, p):
    if delta > 0:
        return True
    return p["onset"] and delta > -0.5 * abs(vn) * p["dt"]


def step(state, p):
    """One leapfrog step. ``state``: x, v (half step), w (half step), f, tq, springs (dict),
    n_flow, rad, inv_m, inv_I. Returns the new state (a copy)."""
    x = state["x"].copy()
    v = state["v"].copy()
    w = state["w"].copy()
    f_old, tq_old = state["f"], state["tq"]
    nf, rad, inv_m, inv_I = state["n_flow"], state["rad"], state["inv_m"], state["inv_I"]
    g = np.array([p["gx"], p["gy"]])
    length, dt = p["L"], p["dt"]
    a_old = f_old * inv_m[:, None] + g
    a_old[nf:] = 0.0
    v[:nf] += dt * a_old[:nf]
    w[:nf] += dt * tq_old[:nf] * inv_I[:nf]
    x[:nf] += dt * v[:nf]
    x[:nf, 0] = np.where(x[:nf, 0] >= length, x[:nf, 0] - length, x[:nf, 0])
    x[:nf, 0] = np.where(x[:nf, 0] < 0, x[:nf, 0] + length, x[:nf, 0])
    v_pred = v + 0.5 * dt * a_old
    v_pred[nf:] = 0.0
    w_pred = w + 0.5 * dt * tq_old * inv_I
    w_pred[nf:] = 0.0
    f = np.zeros_like(x)
    tq = np.zeros(len(x))
    springs = {}

    def apply(key, i, j, n, delta, meff, rj):
        """Contact between flowing i and partner j (index, or None for base/wall)."""
        t = np.array([-n[1], n[0]])
        vh = v[i] - (v[j] if j is not None else 0.0)
        vp = v_pred[i] - (v_pred[j] if j is not None else 0.0)
        vn = vp @ n
        if not in_reach(delta, vn, p):
            return
        wh = rad[i] * w[i] + (rj * w[j] if j is not None else 0.0)
        wp = rad[i] * w_pred[i] + (rj * w_pred[j] if j is not None else 0.0)
        vt_h = vh @ t - (wh if p["rotation"] else 0.0)
        vt_p = vp @ t - (wp if p["rotation"] else 0.0)
        fn, ft, xi = contact(delta, vn, vt_h, vt_p, state["springs"].get(key, 0.0), meff, p)
        force = fn * n + ft * t
        f[i] += force
        if j is not None and j < nf:
            f[j] -= force
        if p["friction"]:
            springs[key] = xi
            tq[i] -= rad[i] * ft
            if j is not None and j < nf:
                tq[j] -= rj * ft

    n_all = len(x)
    for i in range(nf):
        for j in range(i + 1, n_all):
            d = x[i] - x[j]
            d[0] -= length * round(d[0] / length)
            r = math.hypot(*d)
            delta = rad[i] + rad[j] - r
            meff = 1.0 / (inv_m[i] + inv_m[j])
            apply(("pair", i, j), i, j, d / r, delta, meff, rad[j])
        if p["base"]:
            for k in range(p["base_count"]):
                for image in (-1, 0, 1):
                    bx = p["base_x0"] + k * p["base_spacing"] + image * length
                    d = x[i] - np.array([bx, p["base_y"]])
                    r = math.hypot(*d)
                    if r > rad[i] + p["base_r"] + length / 4:
                        continue
                    delta = rad[i] + p["base_r"] - r
                    apply(("base", i, k), i, None, d / r, delta, 1.0 / inv_m[i], 0.0)
        if p["wall"]:
            delta = p["wall_y"] + rad[i] - x[i, 1]
            apply(("wall", i), i, None, np.array([0.0, 1.0]), delta, 1.0 / inv_m[i], 0.0)
    return {**state, "x": x, "v": v, "w": w, "f": f, "tq": tq, "springs": springs}
