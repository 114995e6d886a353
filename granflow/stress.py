"""Stress and couple stress in layers: the discrete expressions of ``docs/profiles.md``
("Stress and couple stress").

Coarse graining after Irving & Kirkwood (1950) and Goldhirsch (2010, Granular Matter 12, 239):
particle a is a point at its centre, and the force f that a contact exerts on a (from its
partner b, branch b = r_b − r_a) is carried along the straight line from r_a to r_b. Averaged over
a layer of area A = L_x w, the contact's share of the stress is

    S_ij += b_i f_j λ_k / A,      λ_k = ∫_0^1 1[y_a + s b_y ∈ layer k] ds,

the fraction of the branch line inside layer k (for disks the contact point lies on that line,
so no choice of path is involved). With the torques τ_a and τ_b the contact law applies to its
two particles, Γ' = τ_a + τ_b, the couple stress (the flux of spin along the line, τ_a − s Γ' at
the point s) gets

    C_yz += b_y ∫_{layer k} (τ_a − s Γ') ds / A.

For the exact form of the angular-momentum balance the layer also needs the ramp moment of the
antisymmetric stress Γ = b_x f_y − b_y f_x (= S_xy − S_yx of the contact),

    R_k += Γ ∫_{layer k} (y_a + s b_y − y_k) / w ds / A.

This module is engine independent: readers that know every contact (``Contacts``) have their
contacts split here; an engine that integrates the same sums in its own kernel hands them over as
:class:`LayerContactSums`. Both end up in the same columns of the profile accumulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

#: the per-layer contact columns, in this order: S_xx, S_xy, S_yx, S_yy (branch ⊗ force),
#: C_yz (torque flux), R (ramp moment of S_xy − S_yx)
CONTACT_COLUMNS = ("xx", "xy", "yx", "yy", "couple_yz", "asym_ramp")
N_CONTACT = len(CONTACT_COLUMNS)
C_XX, C_XY, C_YX, C_YY, C_CYZ, C_RAMP = range(N_CONTACT)

#: how a contact's contribution is placed: along its branch line (the default, exact for the
#: method of planes) or half at each particle centre (the per-particle virial, for comparison)
Split = Literal["branch", "centres"]


@dataclass(frozen=True)
class LayerGrid:
    """The layers of a profile in the lab frame: layer k is [y_lo + k w, y_lo + (k + 1) w)."""

    y_lo: float
    width: float
    n_layers: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.y_lo) and self.width > 0 and self.n_layers >= 1):
            raise ValueError(f"invalid layer grid {self}")

    def index(self, y: np.ndarray) -> np.ndarray:
        """The layer holding each y (may be < 0 or >= n_layers: outside the grid)."""
        return np.floor((np.asarray(y, float) - self.y_lo) / self.width).astype(np.int64)

    def same_as(self, other: LayerGrid, rtol: float = 1e-12) -> bool:
        """Same origin and width (the number of layers may differ: grids grow)."""
        scale = max(abs(self.y_lo), abs(other.y_lo), self.width)
        return (
            abs(self.y_lo - other.y_lo) <= rtol * scale
            and abs(self.width - other.width) <= rtol * self.width
        )


@dataclass
class Contacts:
    """Every contact of one state (a reader's per-pair data), K contacts.

    ``i`` is the particle the force acts on (index into the frame's arrays); ``j`` its partner,
    or −1 for a wall (then ``branch`` ends at the contact point). ``branch`` = r_j − r_i (the
    minimum image across periodic boundaries), ``force`` the force on i from j, ``torque_i`` and
    ``torque_j`` the torques (about z) the contact law applies to i and to j (0 for a wall).
    Each contact is listed once.
    """

    i: np.ndarray  # (K,) int
    j: np.ndarray  # (K,) int, -1: a wall
    branch: np.ndarray  # (K, 2)
    force: np.ndarray  # (K, 2)
    torque_i: np.ndarray  # (K,)
    torque_j: np.ndarray  # (K,)

    def __post_init__(self) -> None:
        k = np.shape(self.i)[0]
        for name, shape in (
            ("j", (k,)),
            ("branch", (k, 2)),
            ("force", (k, 2)),
            ("torque_i", (k,)),
            ("torque_j", (k,)),
        ):
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"Contacts.{name} has shape {np.shape(getattr(self, name))}, "
                                 f"expected {shape}")  # fmt: skip

    @property
    def n_contacts(self) -> int:
        return int(np.shape(self.i)[0])

    @classmethod
    def empty(cls) -> Contacts:
        z = np.zeros(0)
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)),
                   np.zeros((0, 2)), z, z.copy())  # fmt: skip


@dataclass
class LayerContactSums:
    """Per-layer contact sums an engine integrated itself, ``sums`` (L, N_CONTACT) in the
    order of :data:`CONTACT_COLUMNS`, *not* divided by the layer area: Σ over contacts of the
    expressions of this module's docstring, integrated over ``duration`` (τ) of simulated time
    (every step × dt). ``duration = 0`` marks a single state (a snapshot, weight 1). The
    profile accumulator takes their time average, sums / duration, as the contact part of the
    sample it arrives with."""

    grid: LayerGrid
    sums: np.ndarray
    duration: float

    def __post_init__(self) -> None:
        if np.ndim(self.sums) != 2 or np.shape(self.sums)[1] != N_CONTACT:
            raise ValueError(f"LayerContactSums.sums must be (L, {N_CONTACT})")
        if not (self.duration >= 0 and math.isfinite(self.duration)):
            raise ValueError(f"LayerContactSums.duration must be >= 0 (got {self.duration})")

    def mean(self) -> np.ndarray:
        """The time average over the interval (the sums themselves for a snapshot)."""
        s = np.asarray(self.sums, float)
        return s / self.duration if self.duration > 0 else s.copy()


@dataclass
class BranchPieces:
    """The pieces of K segments y(s) = y0 + s·dy (0 ≤ s ≤ 1) inside the layers of a grid:
    piece p lies in layer ``layer[p]`` and belongs to segment ``segment[p]``; ``length`` =
    ∫ ds, ``moment`` = ∫ s ds and ``ramp`` = ∫ (y(s) − y_k)/w ds over the piece. Parts of a
    segment outside the grid are not listed."""

    segment: np.ndarray
    layer: np.ndarray
    length: np.ndarray
    moment: np.ndarray
    ramp: np.ndarray


def split_branch(y0, dy, grid: LayerGrid) -> BranchPieces:
    """Split segments from y0 to y0 + dy between the layers of ``grid``, exactly.

    A segment inside one layer (dy = 0 among them; the layer holding y0 by the same floor
    rule as particle binning) has length 1, moment 1/2. Otherwise the parameter interval of layer k
    is s ∈ [(e_k − y0)/dy, (e_{k+1} − y0)/dy] clipped to [0, 1] (sorted when dy < 0)."""
    y0 = np.atleast_1d(np.asarray(y0, float))
    dy = np.broadcast_to(np.asarray(dy, float), y0.shape)
    w, L = grid.width, grid.n_layers
    k0 = grid.index(y0)
    k1 = grid.index(y0 + dy)
    lo = np.clip(np.minimum(k0, k1), 0, None)
    hi = np.clip(np.maximum(k0, k1), None, L - 1)
    span = np.maximum(hi - lo + 1, 0)
    seg = np.repeat(np.arange(y0.size), span)
    layer = np.repeat(lo, span) + (np.arange(seg.size) - np.repeat(np.cumsum(span) - span, span))
    e_lo = grid.y_lo + layer * w
    y_s, d_s = y0[seg], dy[seg]
    flat = (k0 == k1)[seg]  # inside one layer: the whole segment, no division
    safe = np.where(flat, 1.0, d_s)
    with np.errstate(over="ignore"):  # a far edge over a tiny dy: clipped to the end anyway
        a = np.clip((e_lo - y_s) / safe, 0.0, 1.0)
        b = np.clip((e_lo + w - y_s) / safe, 0.0, 1.0)
    s1, s2 = np.minimum(a, b), np.maximum(a, b)
    s1 = np.where(flat, 0.0, s1)
    s2 = np.where(flat, 1.0, s2)
    length = s2 - s1
    moment = 0.5 * (s2 * s2 - s1 * s1)
    ramp = ((y_s - e_lo) * length + d_s * moment) / w
    keep = length > 0.0
    return BranchPieces(seg[keep], layer[keep], length[keep], moment[keep], ramp[keep])


def _centre_pieces(y_a, y_b, grid: LayerGrid):
    """Half of each contact at each end of its branch: (contact, layer, weight, point y)."""
    k = len(y_a)
    seg = np.concatenate([np.arange(k), np.arange(k)])
    y = np.concatenate([y_a, y_b])
    layer = grid.index(y)
    inside = (layer >= 0) & (layer < grid.n_layers)
    return seg[inside], layer[inside], np.full(int(inside.sum()), 0.5), y[inside]


def contact_layer_sums(
    contacts: Contacts, y: np.ndarray, grid: LayerGrid, split: Split = "branch"
) -> np.ndarray:
    """(L, N_CONTACT) per-layer sums of one state's contacts (not divided by the area).

    ``y`` is the lab-frame y of every particle of the frame (``contacts.i`` indexes it).
    ``split = "branch"`` places each contact along its branch line (this module's docstring);
    ``"centres"`` puts half of it at each particle's centre (half the virial b ⊗ f at each
    end, half of the couple (τ_i − τ_j) b_y / 2 at each end, half the antisymmetric moment as a
    point source at each end; a wall's end is its contact point, a base disk's end its centre,
    usually below the grid): the per-particle virial lumped at the centres, the usual shortcut,
    kept to measure what the branch split changes."""
    L = grid.n_layers
    out = np.zeros((L, N_CONTACT))
    if contacts.n_contacts == 0:
        return out
    i = np.asarray(contacts.i, np.int64)
    b = np.asarray(contacts.branch, float)
    f = np.asarray(contacts.force, float)
    ti = np.asarray(contacts.torque_i, float)
    tj = np.asarray(contacts.torque_j, float)
    ya = np.asarray(y, float)[i]
    gamma = b[:, 0] * f[:, 1] - b[:, 1] * f[:, 0]  # the contact's S_xy - S_yx moment
    if split == "branch":
        p = split_branch(ya, b[:, 1], grid)
        c, k, lam = p.segment, p.layer, p.length
        couple = b[c, 1] * (ti[c] * lam - (ti[c] + tj[c]) * p.moment)
        ramp = gamma[c] * p.ramp
    elif split == "centres":
        c, k, lam, yp = _centre_pieces(ya, ya + b[:, 1], grid)
        couple = lam * 0.5 * (ti[c] - tj[c]) * b[c, 1]  # half of ½(τ_i − τ_j) b_y at each end
        ramp = lam * gamma[c] * (yp - (grid.y_lo + k * grid.width)) / grid.width
    else:
        raise ValueError(f"split must be 'branch' or 'centres' (got {split!r})")

    def bins(values: np.ndarray) -> np.ndarray:
        return np.bincount(k, weights=values, minlength=L)[:L]

    out[:, C_XX] = bins(b[c, 0] * f[c, 0] * lam)
    out[:, C_XY] = bins(b[c, 0] * f[c, 1] * lam)
    out[:, C_YX] = bins(b[c, 1] * f[c, 0] * lam)
    out[:, C_YY] = bins(b[c, 1] * f[c, 1] * lam)
    out[:, C_CYZ] = bins(couple)
    out[:, C_RAMP] = bins(ramp)
    return out


__all__ = [
    "CONTACT_COLUMNS",
    "N_CONTACT",
    "BranchPieces",
    "Contacts",
    "LayerContactSums",
    "LayerGrid",
    "contact_layer_sums",
    "split_branch",
]
