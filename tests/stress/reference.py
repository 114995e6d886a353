"""An independent reference for the stress tests: the contact forces of one state from positions,
velocities and spins by the contact law documented in docs/dem.md ("Physics"), and their
per-layer stress by the method of planes of docs/profiles.md, written plainly in Python.

It shares no code with the DEM kernel nor with ``granflow.stress``: contacts are found by brute
force over all pairs (periodic minimum image in x), the force is the documented law written out
term by term (no onset ramp, no velocity prediction: exact for a state at rest or a gas without
dashpots), and the branch line is cut between layers by walking its crossings of the layer
edges in order, not by a closed form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Law:
    """The documented contact law's parameters (docs/dem.md): per_pair damping, optional clip."""

    k_n: float
    e_n: float
    k_t: float = 0.0
    mu: float = 0.0
    gamma_t_ratio: float = 0.0
    clip: bool = False
    springs: dict = field(default_factory=dict)  # (i, j) with i < j, (i, "wall"), (i, "lid"): ξ

    def gamma_n(self, m_eff: float) -> float:
        if self.e_n >= 1.0:
            return 0.0
        ln = math.log(self.e_n)
        return -2.0 * ln * math.sqrt(m_eff * self.k_n / (math.pi**2 + ln**2))


@dataclass
class Contact:
    i: int
    j: int  # -1: the flat wall
    branch: tuple[float, float]  # r_j - r_i (or the wall's contact point - r_i)
    force: tuple[float, float]  # on i from j
    torque_i: float
    torque_j: float


def _pair_force(law, ri, rj, vi, vj, wi, wj, Ri, Rj, m_eff, xi):
    d = ri - rj
    dist = math.hypot(d[0], d[1])
    n = d / dist  # towards i
    delta = Ri + Rj - dist
    t = np.array([-n[1], n[0]])
    dv = vi - vj
    vn = float(dv @ n)
    fn = law.k_n * delta - law.gamma_n(m_eff) * vn
    if law.clip:
        fn = max(fn, 0.0)
    vt = float(dv @ t) - (Ri * wi + Rj * wj)
    ft = -law.k_t * xi - law.gamma_t_ratio * law.gamma_n(m_eff) * vt
    cap = law.mu * max(fn, 0.0)
    if abs(ft) > cap:
        ft = math.copysign(cap, ft)
    return fn * n + ft * t, ft, dist, n


def contacts(
    frame, law: Law, *, wall_y: float | None = None, lid_y: float | None = None
) -> list[Contact]:
    """Every contact of ``frame`` (granflow.data.Frame) under ``law``, with a flat wall below
    at ``wall_y`` and a lid above at ``lid_y`` where given (both with friction)."""
    x = np.asarray(frame.position, float)
    v = np.asarray(frame.velocity, float)
    w = np.zeros(len(x)) if frame.omega is None else np.asarray(frame.omega, float)
    R = 0.5 * np.asarray(frame.diameter, float)
    m = np.asarray(frame.mass, float)
    fixed = np.asarray(frame.fixed, bool)
    Lx = float(frame.box.length[0]) if frame.box.periodic[0] else math.inf
    out = []
    # candidate pairs by brute force over all pairs (numpy only to keep the test quick)
    dx = x[None, :, 0] - x[:, None, 0]
    if math.isfinite(Lx):
        dx -= Lx * np.round(dx / Lx)
    dy = x[None, :, 1] - x[:, None, 1]
    touching = np.hypot(dx, dy) < R[:, None] + R[None, :]
    touching &= np.triu(np.ones_like(touching), 1) & ~(fixed[:, None] & fixed[None, :])
    for i, j in zip(*np.nonzero(touching), strict=True):
        i, j = int(i), int(j)
        rj = x[i] + np.array([dx[i, j], dy[i, j]])  # the image of j nearest to i
        a, b = (i, j) if not fixed[i] else (j, i)  # the flowing particle first
        ra = x[a]
        rb = rj if a == i else x[i] + (x[j] - rj)
        m_eff = m[a] * m[b] / (m[a] + m[b]) if not fixed[b] else m[a]
        xi = law.springs.get((min(a, b), max(a, b)), 0.0)
        f, ft, dist, nvec = _pair_force(law, ra, rb, v[a], v[b], w[a], w[b], R[a], R[b], m_eff, xi)
        out.append(Contact(a, b, tuple(rb - ra), tuple(f), -R[a] * ft, -R[b] * ft))
    if wall_y is not None:
        for i in np.flatnonzero(~fixed):
            delta = R[i] - (x[i, 1] - wall_y)
            if delta <= 0:
                continue
            vn = float(v[i, 1])
            fn = law.k_n * delta - law.gamma_n(m[i]) * vn
            if law.clip:
                fn = max(fn, 0.0)
            vt = float(-v[i, 0]) - R[i] * w[i]  # t = z x n = (-1, 0) for n = (0, 1)
            ft = -law.k_t * law.springs.get((int(i), "wall"), 0.0) - (
                law.gamma_t_ratio * law.gamma_n(m[i]) * vt
            )
            cap = law.mu * max(fn, 0.0)
            if abs(ft) > cap:
                ft = math.copysign(cap, ft)
            f = (-ft, fn)
            out.append(Contact(int(i), -1, (0.0, wall_y - x[i, 1]), f, -R[i] * ft, 0.0))
    if lid_y is not None:
        for i in np.flatnonzero(~fixed):
            delta = R[i] - (lid_y - x[i, 1])
            if delta <= 0:
                continue
            fn = law.k_n * delta + law.gamma_n(m[i]) * float(v[i, 1])  # n = (0, -1)
            if law.clip:
                fn = max(fn, 0.0)
            vt = float(v[i, 0]) - R[i] * w[i]  # t = z x n = (1, 0) for n = (0, -1)
            ft = -law.k_t * law.springs.get((int(i), "lid"), 0.0) - (
                law.gamma_t_ratio * law.gamma_n(m[i]) * vt
            )
            cap = law.mu * max(fn, 0.0)
            if abs(ft) > cap:
                ft = math.copysign(cap, ft)
            out.append(Contact(int(i), -1, (0.0, lid_y - x[i, 1]), (ft, -fn), -R[i] * ft, 0.0))
    return out


def _pieces(y0: float, dy: float, y_lo: float, w: float, n_layers: int):
    """(layer, s_start, s_end) of the segment y0 + s dy, walking its edge crossings in order."""
    if dy == 0.0:
        k = math.floor((y0 - y_lo) / w)
        return [(k, 0.0, 1.0)] if 0 <= k < n_layers else []
    cuts = [0.0, 1.0]
    lo, hi = sorted((y0, y0 + dy))
    e = y_lo + math.ceil((lo - y_lo) / w) * w
    while e < hi:
        s = (e - y0) / dy
        if 0.0 < s < 1.0:
            cuts.append(s)
        e += w
    cuts.sort()
    out = []
    for s1, s2 in zip(cuts[:-1], cuts[1:], strict=True):
        mid = y0 + 0.5 * (s1 + s2) * dy
        k = math.floor((mid - y_lo) / w)
        if 0 <= k < n_layers and s2 > s1:
            out.append((k, s1, s2))
    return out


def _simpson(values, a: float, b: float) -> float:
    return (b - a) / 6.0 * (values[0] + 4.0 * values[1] + values[2])


def layer_stress(frame, found: list[Contact], y_lo: float, w: float, n_layers: int):
    """Per-layer contact stress per area (dict of arrays: xx, xy, yx, yy, couple_yz, asym_ramp)
    by the method of planes along each branch line (docs/profiles.md)."""
    area = float(frame.box.length[0]) * w
    out = {k: np.zeros(n_layers) for k in ("xx", "xy", "yx", "yy", "couple_yz", "asym_ramp")}
    y = np.asarray(frame.position, float)[:, 1]
    for c in found:
        bx, by = c.branch
        fx, fy = c.force
        gamma = bx * fy - by * fx
        total = c.torque_i + c.torque_j
        for k, s1, s2 in _pieces(y[c.i], by, y_lo, w, n_layers):
            lam = s2 - s1
            out["xx"][k] += bx * fx * lam / area
            out["xy"][k] += bx * fy * lam / area
            out["yx"][k] += by * fx * lam / area
            out["yy"][k] += by * fy * lam / area
            # ∫ (τ_i − s Γ') ds and ∫ (y(s) − y_k)/w ds by Simpson's rule (exact: polynomials)
            edge = y_lo + k * w
            nodes = (s1, 0.5 * (s1 + s2), s2)
            couple = _simpson([c.torque_i - s * total for s in nodes], s1, s2)
            ramp = _simpson([(y[c.i] + s * by - edge) / w for s in nodes], s1, s2)
            out["couple_yz"][k] += by * couple / area
            out["asym_ramp"][k] += gamma * ramp / area
    return out


def kinetic_stress(frame, y_lo: float, w: float, n_layers: int):
    """Per-layer kinetic stress and couple stress of one frame (tensile positive): −Σ m δv δv / A
    and −Σ I δω δv_y / A with the layer's own means (mass- and inertia-weighted)."""
    area = float(frame.box.length[0]) * w
    flow = ~np.asarray(frame.fixed, bool)
    x = np.asarray(frame.position, float)[flow]
    v = np.asarray(frame.velocity, float)[flow]
    m = np.asarray(frame.mass, float)[flow]
    d = np.asarray(frame.diameter, float)[flow]
    om = None if frame.omega is None else np.asarray(frame.omega, float)[flow]
    out = {k: np.zeros(n_layers) for k in ("xx", "xy", "yy", "couple_yz")}
    for k in range(n_layers):
        inside = np.floor((x[:, 1] - y_lo) / w) == k
        if not inside.any():
            continue
        mk, vk = m[inside], v[inside]
        mean = (mk[:, None] * vk).sum(0) / mk.sum()
        dv = vk - mean
        out["xx"][k] = -(mk * dv[:, 0] ** 2).sum() / area
        out["xy"][k] = -(mk * dv[:, 0] * dv[:, 1]).sum() / area
        out["yy"][k] = -(mk * dv[:, 1] ** 2).sum() / area
        if om is not None:
            inertia = mk * d[inside] ** 2 / 8.0
            wk = om[inside] - (inertia * om[inside]).sum() / inertia.sum()
            vy = vk[:, 1] - (inertia * vk[:, 1]).sum() / inertia.sum()
            out["couple_yz"][k] = -(inertia * wk * vy).sum() / area
    return out


def weight_above(frame, y_lo: float, w: float, n_layers: int, g: float = 1.0):
    """The exact layer mean of W(y) = g Σ_{y_p > y} m_p / L_x over each layer, by integrating
    the step function of every particle over the layer (no ramp formula)."""
    Lx = float(frame.box.length[0])
    flow = ~np.asarray(frame.fixed, bool)
    y = np.asarray(frame.position, float)[flow, 1]
    m = np.asarray(frame.mass, float)[flow]
    out = np.zeros(n_layers)
    for k in range(n_layers):
        a, b = y_lo + k * w, y_lo + (k + 1) * w
        # (1/w) ∫_a^b 1[y_p > y] dy = (min(y_p, b) − a)^+ / w
        out[k] = g * np.sum(m * np.clip(np.minimum(y, b) - a, 0.0, None) / w) / Lx
    return out


def as_contacts(found: list[Contact]):
    """The reference's contacts as granflow.stress.Contacts (what a reader would hand over)."""
    from granflow.stress import Contacts

    if not found:
        return Contacts.empty()
    return Contacts(
        i=np.array([c.i for c in found], np.int64),
        j=np.array([c.j for c in found], np.int64),
        branch=np.array([c.branch for c in found], float),
        force=np.array([c.force for c in found], float),
        torque_i=np.array([c.torque_i for c in found], float),
        torque_j=np.array([c.torque_j for c in found], float),
    )
