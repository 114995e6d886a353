"""Layer profiles from frames: binning parallel to the slope, time averages, block-averaged errors.

:class:`LayerAccumulator` takes frames one at a time (``granflow profile`` feeds it from a
reader, the DEM engine feeds it on the fly and checkpoints :meth:`LayerAccumulator.state`).
Per frame it reduces the flowing particles to per-layer sums (count, mass, momentum, scatter
about the frame's layer mean, spin, ...) with ``numpy.bincount``; the sums of consecutive frames
are kept as a time series of bins so that :mod:`granflow.blocking` can measure their
autocorrelation and attach honest error bars. Memory stays bounded: when the series reaches
``max_bins`` bins, neighbouring bins are merged pairwise (sums add; scatters combine exactly
with Chan's parallel formula), halving the time resolution of the error analysis only.

Conventions (see ``docs/profiles.md``):
- Layers are ``layer_width`` wide, parallel to the slope; their edges are ``y_min + k w``
  measured from the profile origin. A particle belongs to the layer holding its centre (or,
  with ``cg_width``, to every grid point through a Gaussian kernel, as MercuryCG does).
- The default origin is the paper's: y = 0 one flowing-particle diameter above the highest
  top of the fixed base particles, ``max(y_base + d_base/2) + d_flow``.
- Means are mass-weighted (number-weighted for equal masses); the temperature is the 2D
  T = m<|dv|^2>/2 with dv the velocity minus the layer's time-averaged mean velocity.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Iterable
from typing import Any, Literal

import numpy as np
from pydantic import Field as PydanticField
from pydantic import model_validator

from granflow.blocking import ratio_estimate
from granflow.config import StrictModel
from granflow.data import Field, Frame, ProfileCovariance, ProfileSet, SceneMeta
from granflow.errors import GranflowError
from granflow.progress import ProgressCallback, report
from granflow.stress import (
    C_CYZ,
    C_RAMP,
    C_XX,
    C_XY,
    C_YX,
    C_YY,
    N_CONTACT,
    LayerGrid,
    contact_layer_sums,
)

#: Gaussian coarse-graining kernels are cut at this many standard deviations (MercuryCG's choice)
CG_CUTOFF = 3.0

#: bump when the layout of :meth:`LayerAccumulator.state` changes (2: the stress columns)
STATE_VERSION = 2


class ProfilingError(GranflowError):
    """Frames that cannot be profiled as asked (no frames in the window, no base, ...)."""

    exit_code = 2


class ProfileWarning(UserWarning):
    """Something the user should look at: unsteady flow, too few blocks for error bars."""


class ProfileSettings(StrictModel):
    """How frames become layer profiles (the ``[profile]`` section of ``granflow profile``)."""

    layer_width: float = PydanticField(1.0, gt=0, description="layer width, sigma")
    origin: Literal["base"] | float = PydanticField(
        "base",
        description="'base': y = 0 one diameter above the tops of the fixed base particles "
        "(the paper's convention); a number: the lab-frame y of the profile origin",
    )
    y_min: float | None = PydanticField(
        None,
        description="lower edge of the first layer, relative to the origin; default: the "
        "layer edge at or below the tops of the base (-ceil(d/w) w)",
    )
    y_max: float | None = PydanticField(
        None, description="upper edge of the last layer; default: grow up to the highest particle"
    )
    n_layers: int | None = PydanticField(None, gt=0, description="number of layers (or y_max)")
    max_layers: int = PydanticField(4096, gt=0, description="refuse to grow beyond this")
    t_start: float | None = PydanticField(None, description="first time included, tau")
    t_end: float | None = PydanticField(None, description="end of the window (excluded), tau")
    cg_width: float | None = PydanticField(
        None, gt=0, description="Gaussian coarse-graining standard deviation, sigma (off: bins)"
    )
    block_factor: float = PydanticField(
        5.0, ge=1, description="block length = 1 + ceil(block_factor (2 tau_int - 1)) bins"
    )
    min_samples: int = PydanticField(
        10,
        ge=1,
        description="layers with fewer particle samples in the window report only n and the "
        "area fraction (velocities and temperatures of a handful of particles have no honest "
        "error bar)",
    )
    min_blocks: int = PydanticField(8, ge=2, description="warn when fewer blocks than this")
    max_bins: int = PydanticField(
        4096, ge=16, description="time bins kept for the error analysis (memory bound)"
    )
    steadiness_p: float = PydanticField(
        1e-3, gt=0, lt=1, description="warn when the first/second-half drift has p below this"
    )

    @model_validator(mode="after")
    def _check(self) -> ProfileSettings:
        if isinstance(self.origin, float) and not math.isfinite(self.origin):
            raise ValueError(f"origin must be 'base' or a finite number (got {self.origin})")
        if self.y_max is not None and self.n_layers is not None:
            raise ValueError("give y_max or n_layers, not both")
        if self.t_start is not None and self.t_end is not None and self.t_end <= self.t_start:
            raise ValueError(f"t_end ({self.t_end}) must be greater than t_start ({self.t_start})")
        if self.y_min is not None and self.y_max is not None and self.y_max <= self.y_min:
            raise ValueError(f"y_max ({self.y_max}) must be greater than y_min ({self.y_min})")
        if self.cg_width is not None and self.cg_width < 0.5 * self.layer_width:
            raise ValueError(
                f"cg_width ({self.cg_width}) must be at least half the layer width "
                f"({self.layer_width}): the grid has to resolve the kernel"
            )
        if self.max_bins % 2:
            raise ValueError(f"max_bins must be even (got {self.max_bins})")
        return self


# Per-layer sums kept for every time bin (w is the particle's weight in the layer: 1 for bins,
# the kernel for coarse graining; I = m d^2 / 8 is a disk's moment of inertia).
Q_N, Q_M, Q_A = 0, 1, 2  # Σw, Σwm, Σw·(disk area)
Q_PX, Q_PY = 3, 4  # Σwm v_x, Σwm v_y
Q_WXX, Q_WYY, Q_WXY = 5, 6, 7  # Σwm (v - u_bin)(v - u_bin): scatter about the bin's mean
Q_OM = 8  # Σwm ω
Q_I, Q_IO, Q_WR = 9, 10, 11  # Σw I, Σw I ω, Σw I (ω - ω̄_bin)²
Q_CXX, Q_CXY, Q_CYX, Q_CYY = 12, 13, 14, 15  # Σw per-particle virial (Frame.contact_stress)
Q_IVY, Q_WRV = 16, 17  # Σw I v_y, Σw I (ω - ω̄_bin)(v_y - v̄_I,bin): the kinetic spin flux
Q_WT = 18  # w Σ_all m φ_k(y): the mass above, ramp-weighted inside the layer (_weight_above)
Q_S = 19  # Q_S + c, c in granflow.stress.CONTACT_COLUMNS: contact sums split along the branches
NQ = Q_S + N_CONTACT


def combine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sums of two sets of samples (``(..., L, NQ)`` arrays): plain sums add, scatters about
    each set's own mean combine with Chan et al.'s exact parallel formula."""
    c = a + b
    for weight, first, scatter_terms in (
        (Q_M, (Q_PX, Q_PY), ((Q_WXX, 0, 0), (Q_WYY, 1, 1), (Q_WXY, 0, 1))),
        (Q_I, (Q_IO, Q_IVY), ((Q_WR, 0, 0), (Q_WRV, 0, 1))),
    ):
        wa, wb = a[..., weight], b[..., weight]
        both = (wa > 0) & (wb > 0)
        factor = np.divide(wa * wb, wa + wb, out=np.zeros_like(wa), where=both)
        diffs = [
            np.divide(a[..., q], wa, out=np.zeros_like(wa), where=both)
            - np.divide(b[..., q], wb, out=np.zeros_like(wb), where=both)
            for q in first
        ]
        for q, i, j in scatter_terms:
            c[..., q] += factor * diffs[i] * diffs[j]
    return c


class LayerAccumulator:
    """Accumulates frames into per-layer time series; :meth:`result` makes the profiles."""

    def __init__(self, settings: ProfileSettings, scene: SceneMeta):
        self.settings = settings
        self.scene = scene
        self._origin_lab: float | None = None  # lab-frame y of profile y = 0
        self._y_lo: float | None = None  # lab-frame y of the first layer's lower edge
        self._fixed_layers = False
        self._n_layers = 0
        self._has_omega: bool | None = None
        self._has_contact: bool | None = None
        self._has_contacts: bool | None = None  # frames carry Contacts or LayerContactSums
        self._series = np.zeros((0, 0, NQ))  # (bins, layers, NQ) completed bins
        self._capacity = self._series  # the buffer _series is a view of
        self._bin_frames = np.zeros(0)  # frames per completed bin
        self._bin_area = np.zeros(0)  # Σ over frames of L_x · w (layer area), per bin
        self._bin_time = np.zeros(0)  # mean time of the frames in each bin
        self._pending = np.zeros((0, NQ))
        self._pending_frames = 0
        self._pending_area = 0.0
        self._pending_time = 0.0
        self._bin_size = 1
        self._n_frames = 0
        self._n_skipped = 0
        self._t_first = math.nan
        self._t_last = math.nan
        self._samples_below = 0.0  # flowing-particle samples under the first layer (not binned)
        self._samples = 0.0
        self._samples_above = 0.0  # ... and above the last layer (with a fixed y_max)
        self._t_seen = (math.inf, -math.inf)  # time span of every frame offered, in or out
        self._deferred: list[tuple[float, float]] = []  # (time, area) of empty leading frames

    # ------------------------------------------------------------------ adding frames
    def _in_window(self, t: float) -> bool:
        s = self.settings
        if s.t_start is None and s.t_end is None:
            return True
        if not math.isfinite(t):
            raise ProfilingError(
                "a time window (t_start/t_end) is set but the frames carry no time; give the "
                "reader the timestep (e.g. --set reader.dt=1e-4) or drop the window"
            )
        if s.t_start is not None and t < s.t_start:
            return False
        return not (s.t_end is not None and t >= s.t_end)

    def _fix_origin(self, frame: Frame) -> None:
        """The profile origin and the lower edge of the first layer, from ``frame``."""
        s = self.settings
        d_flow = float(self.scene.diameter)
        fixed = np.asarray(frame.fixed, bool)
        if s.origin == "base":
            if not fixed.any():
                raise ProfilingError(
                    "origin = 'base' (the paper's convention: one diameter above the tops of the "
                    "base) needs fixed base particles, but the first frame has none; tell the "
                    "reader which particles are the base (e.g. --set reader.base_types=[2]) or "
                    "set the origin's lab-frame y (--set profile.origin=1.5)"
                )
            tops = frame.position[fixed, 1] + 0.5 * frame.diameter[fixed]
            self._origin_lab = float(np.max(tops)) + d_flow
        else:
            self._origin_lab = float(s.origin)
        w = s.layer_width
        y_min = s.y_min if s.y_min is not None else -w * math.ceil(d_flow / w - 1e-9)
        self._y_lo = self._origin_lab + y_min

    def layer_grid(self, frame: Frame) -> LayerGrid:
        """The lab-frame layer grid the profiles will have, fixed now from ``frame`` if no
        frame fixed it yet (the base does not move): what an engine that accumulates contact
        sums itself (:class:`granflow.stress.LayerContactSums`) must use. ``n_layers`` is the
        fixed number of layers, or ``max_layers`` for a grid that grows with the flow."""
        if self._origin_lab is None:
            if self.settings.cg_width is not None:
                raise ProfilingError(
                    "contact stresses are profiled in bins, not with Gaussian coarse graining: "
                    "unset profile.cg_width"
                )
            self._fix_origin(frame)
        s = self.settings
        n = self._fixed_count()
        return LayerGrid(float(self._y_lo), s.layer_width, n if n is not None else s.max_layers)

    def _fixed_count(self) -> int | None:
        s = self.settings
        if s.n_layers is not None:
            return s.n_layers
        if s.y_max is not None:
            y_min = self._y_lo - self._origin_lab
            return max(1, math.ceil((s.y_max - y_min) / s.layer_width - 1e-9))
        return None

    def _setup(self, frame: Frame) -> None:
        """Fix the origin (unless :meth:`layer_grid` did) and the layer grid from the first
        frame in the window."""
        s = self.settings
        if self._origin_lab is None:
            self._fix_origin(frame)
        fixed_count = self._fixed_count()
        if fixed_count is not None:
            self._n_layers, self._fixed_layers = fixed_count, True
        if self._n_layers > s.max_layers:
            raise ProfilingError(f"{self._n_layers} layers exceed max_layers = {s.max_layers}")
        self._series = np.zeros((0, self._n_layers, NQ))
        self._capacity = self._series
        self._pending = np.zeros((self._n_layers, NQ))
        self._has_omega = frame.omega is not None
        self._has_contact = frame.contact_stress is not None
        self._has_contacts = frame.contacts is not None or frame.layer_contacts is not None
        if self._has_contacts and s.cg_width is not None:
            raise ProfilingError(
                "contact stresses are profiled in bins, not with Gaussian coarse graining: "
                "unset profile.cg_width"
            )

    def _grow(self, n_layers: int) -> None:
        if n_layers > self.settings.max_layers:
            raise ProfilingError(
                f"a particle sits {n_layers} layers above the first layer, beyond max_layers = "
                f"{self.settings.max_layers}; set profile.y_max (or n_layers) to cut the profile, "
                "or raise profile.max_layers"
            )
        extra = n_layers - self._n_layers
        self._series = np.concatenate(
            [self._series, np.zeros((self._series.shape[0], extra, NQ))], axis=1
        )
        self._capacity = self._series
        self._pending = np.concatenate([self._pending, np.zeros((extra, NQ))], axis=0)
        self._n_layers = n_layers

    def _weights(self, y_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(particle index, layer index, weight) triples for the flowing particles."""
        w = self.settings.layer_width
        if self.settings.cg_width is None:
            k = np.floor(y_rel / w).astype(np.int64)
            inside = k >= 0
            self._samples_below += float(np.count_nonzero(~inside))
            idx = np.flatnonzero(inside)
            k = k[idx]
            if self._fixed_layers:
                keep = k < self._n_layers
                self._samples_above += float(np.count_nonzero(~keep))
                idx, k = idx[keep], k[keep]
            elif k.size and int(k.max()) >= self._n_layers:
                self._grow(int(k.max()) + 1)
            return idx, k, np.ones(k.size)
        # Gaussian kernel evaluated at the grid points (layer centres) within CG_CUTOFF sd,
        # normalised so that each particle's weights over its whole support sum to 1 (the
        # discrete profile conserves particles exactly); Σ weights / (L_x w) is a number density.
        sd = self.settings.cg_width
        reach = CG_CUTOFF * sd
        lo = np.ceil((y_rel - reach) / w - 0.5).astype(np.int64)
        hi = np.floor((y_rel + reach) / w - 0.5).astype(np.int64)
        self._samples_below += float(np.count_nonzero(hi < 0))
        top = int(hi.max()) if hi.size else -1
        if not self._fixed_layers and top >= self._n_layers:
            self._grow(top + 1)
        span = np.maximum(hi - lo + 1, 0)
        idx = np.repeat(np.arange(y_rel.size), span)
        offsets = np.arange(idx.size) - np.repeat(np.cumsum(span) - span, span)
        k = lo[idx] + offsets
        z = ((k + 0.5) * w - y_rel[idx]) / sd
        kernel = np.exp(-0.5 * z * z)
        total = np.bincount(idx, weights=kernel, minlength=y_rel.size)
        weight = kernel / total[idx]
        keep = (k >= 0) & (k < self._n_layers)
        if self._fixed_layers:
            self._samples_above += float(np.count_nonzero(lo >= self._n_layers))
        return idx[keep], k[keep], weight[keep]

    def _frame_sums(self, frame: Frame) -> np.ndarray:
        flow = ~np.asarray(frame.fixed, bool)
        pos = np.asarray(frame.position, float)[flow]
        vel = np.asarray(frame.velocity, float)[flow]
        diam = np.asarray(frame.diameter, float)[flow]
        mass = np.asarray(frame.mass, float)[flow]
        self._samples += float(pos.shape[0])
        idx, k, wt = self._weights(pos[:, 1] - self._y_lo)
        contact = self._contact_sums(frame) if self._has_contacts else None  # may grow the grid
        L = self._n_layers
        out = np.zeros((L, NQ))

        def bins(values: np.ndarray) -> np.ndarray:
            return np.bincount(k, weights=values, minlength=L)

        m = mass[idx] * wt
        vx, vy = vel[idx, 0], vel[idx, 1]
        out[:, Q_N] = bins(wt)
        out[:, Q_M] = bins(m)
        out[:, Q_A] = bins(wt * (0.25 * math.pi) * diam[idx] ** 2)
        out[:, Q_PX] = bins(m * vx)
        out[:, Q_PY] = bins(m * vy)
        has = out[:, Q_M] > 0
        # two passes: scatter about this frame's own layer mean, so no cancellation of
        # Σ m v² against (Σ m v)² / Σ m when the mean flow is much faster than its fluctuations
        ux = np.divide(out[:, Q_PX], out[:, Q_M], out=np.zeros(L), where=has)[k]
        uy = np.divide(out[:, Q_PY], out[:, Q_M], out=np.zeros(L), where=has)[k]
        dx, dy = vx - ux, vy - uy
        out[:, Q_WXX] = bins(m * dx * dx)
        out[:, Q_WYY] = bins(m * dy * dy)
        out[:, Q_WXY] = bins(m * dx * dy)
        if self._has_omega:
            om = np.asarray(frame.omega, float)[flow][idx]
            inertia = wt * mass[idx] * diam[idx] ** 2 / 8.0
            out[:, Q_OM] = bins(m * om)
            out[:, Q_I] = bins(inertia)
            out[:, Q_IO] = bins(inertia * om)
            hasi = out[:, Q_I] > 0
            wbar = np.divide(out[:, Q_IO], out[:, Q_I], out=np.zeros(L), where=hasi)[k]
            out[:, Q_WR] = bins(inertia * (om - wbar) ** 2)
            out[:, Q_IVY] = bins(inertia * vy)
            vbar = np.divide(out[:, Q_IVY], out[:, Q_I], out=np.zeros(L), where=hasi)[k]
            out[:, Q_WRV] = bins(inertia * (om - wbar) * (vy - vbar))
        if self.settings.cg_width is None:
            out[:, Q_WT] = self._weight_above(pos[:, 1] - self._y_lo, mass)
        if contact is not None:
            out[:, Q_S:] = contact
        if self._has_contact:
            cs = np.asarray(frame.contact_stress, float)[flow][idx]
            out[:, Q_CXX] = bins(wt * cs[:, 0, 0])
            out[:, Q_CXY] = bins(wt * cs[:, 0, 1])
            out[:, Q_CYX] = bins(wt * cs[:, 1, 0])
            out[:, Q_CYY] = bins(wt * cs[:, 1, 1])
        return out

    def _weight_above(self, y_rel: np.ndarray, mass: np.ndarray) -> np.ndarray:
        """w Σ m φ_k(y) per layer, φ_k = clip((y − y_k)/w, 0, 1): the exact layer average of
        the mass above, (1/w)∫_layer Σ m 1[y_p > y] dy, times w (the accumulator divides every
        sum by L_x w). Every flowing particle counts, also those above a fixed grid's top."""
        w, L = self.settings.layer_width, self._n_layers
        t = y_rel / w
        k = np.floor(t).astype(np.int64)
        inside = (k >= 0) & (k < L)
        per_layer = np.bincount(k[inside], weights=mass[inside], minlength=L)
        ramp = np.bincount(k[inside], weights=mass[inside] * (t[inside] - k[inside]), minlength=L)
        above_top = float(mass[k >= L].sum())
        # mass of the layers strictly above layer k: a reversed cumulative sum, shifted by one
        higher = np.concatenate([np.cumsum(per_layer[::-1])[::-1][1:], [0.0]])
        return w * (higher + ramp + above_top)

    def _contact_sums(self, frame: Frame) -> np.ndarray:
        """(L, N_CONTACT) contact sums of the frame on this accumulator's grid: its own
        :class:`~granflow.stress.Contacts` split here, or an engine's
        :class:`~granflow.stress.LayerContactSums` (time-averaged over their interval)."""
        L = self._n_layers
        grid = LayerGrid(float(self._y_lo), self.settings.layer_width, max(L, 1))
        if frame.layer_contacts is not None:
            given = frame.layer_contacts
            if not given.grid.same_as(grid):
                raise ProfilingError(
                    f"frame at step {frame.step}: the engine's contact sums are on the grid "
                    f"y_lo = {given.grid.y_lo!r}, w = {given.grid.width!r}, the profile's on "
                    f"y_lo = {grid.y_lo!r}, w = {grid.width!r} (an engine bug)"
                )
            sums = given.mean()
        else:
            c = frame.contacts
            y = np.asarray(frame.position, float)[:, 1]
            ends = np.concatenate([y[c.i], y[c.i] + np.asarray(c.branch, float)[:, 1]])
            top = int(grid.index(ends).max()) + 1 if ends.size else 0
            if top > L and not self._fixed_layers:
                self._grow(top)
                L = self._n_layers
                grid = LayerGrid(grid.y_lo, grid.width, L)
            sums = contact_layer_sums(c, y, grid)
        n = sums.shape[0]
        if n > L:
            beyond = sums[L:]
            if not self._fixed_layers and np.any(beyond != 0):
                self._grow(int(np.flatnonzero(np.any(beyond != 0, axis=1))[-1]) + L + 1)
                L = self._n_layers
            sums = sums[:L]
        out = np.zeros((L, N_CONTACT))
        out[: sums.shape[0]] = sums
        return out

    def _check_frame(self, frame: Frame) -> None:
        n = frame.n_particles
        for name, arr, shape in (
            ("position", frame.position, (n, 2)),
            ("velocity", frame.velocity, (n, 2)),
            ("diameter", frame.diameter, (n,)),
            ("mass", frame.mass, (n,)),
            ("fixed", frame.fixed, (n,)),
        ):
            if np.shape(arr) != shape:
                raise ProfilingError(
                    f"frame at step {frame.step}: {name} has shape {np.shape(arr)}, "
                    f"expected {shape}"
                )
        flow = ~np.asarray(frame.fixed, bool)
        for name, arr in (("position", frame.position), ("velocity", frame.velocity)):
            if np.isfinite(arr).all():  # the common case, without indexing copies
                continue
            bad = ~np.isfinite(np.asarray(arr)[flow]).all(axis=-1)
            if bad.any():
                i = int(np.flatnonzero(flow)[np.flatnonzero(bad)[0]])
                raise ProfilingError(
                    f"frame at step {frame.step} (t = {frame.time}): particle {i} has a "
                    f"non-finite {name}; the simulation may have blown up"
                )
        if (frame.omega is not None) != self._has_omega:
            state = "present" if frame.omega is not None else "missing"
            raise ProfilingError(
                f"frame at step {frame.step}: spins are {state} unlike in the first frame; "
                "every frame must carry the same data"
            )
        if (frame.contact_stress is not None) != self._has_contact:
            raise ProfilingError(
                f"frame at step {frame.step}: contact stresses appear or disappear between frames"
            )
        has_contacts = frame.contacts is not None or frame.layer_contacts is not None
        if has_contacts != self._has_contacts:
            raise ProfilingError(
                f"frame at step {frame.step}: contact forces appear or disappear between frames"
            )
        if frame.contacts is not None and frame.contacts.n_contacts:
            c = frame.contacts
            n = frame.n_particles
            if int(np.max(c.i)) >= n or int(np.min(c.i)) < 0 or int(np.max(c.j)) >= n:
                raise ProfilingError(
                    f"frame at step {frame.step}: a contact names a particle outside the frame "
                    f"({n} particles)"
                )
            for name in ("branch", "force", "torque_i", "torque_j"):
                if not np.isfinite(getattr(c, name)).all():
                    raise ProfilingError(
                        f"frame at step {frame.step}: a contact has a non-finite {name}"
                    )
        self._check_box(frame)

    @staticmethod
    def _check_box(frame: Frame) -> None:
        lx = float(frame.box.length[0])
        if not (math.isfinite(lx) and lx > 0):
            raise ProfilingError(
                f"frame at step {frame.step}: the box length along x is {lx}; densities need a "
                "finite box length"
            )

    def in_window(self, t: float) -> bool:
        """Whether a frame at time ``t`` lies in [t_start, t_end) (counting nothing)."""
        return self._in_window(float(t))

    def skip(self, t: float) -> bool:
        """Count a frame at time ``t`` that lies outside [t_start, t_end) as ``add`` counts it,
        without the frame (returns True); returns False, counting nothing, for a time inside
        the window, whose frame ``add`` needs. A run makes no frame it does not use."""
        t = float(t)
        if self._in_window(t):
            return False
        self._seen(t)
        self._n_skipped += 1
        return True

    def _seen(self, t: float) -> None:
        if math.isfinite(t):
            self._t_seen = (min(self._t_seen[0], t), max(self._t_seen[1], t))

    def add(self, frame: Frame) -> bool:
        """Add one frame; frames outside [t_start, t_end) are skipped (returns False)."""
        t = float(frame.time)
        if self.skip(t):
            return False
        self._seen(t)
        if self._has_omega is None:
            if frame.n_particles == 0:
                # a file written before the first insertion (MercuryDPM's Chute, LAMMPS with
                # fix pour): the layer grid needs particles, so these frames wait for the
                # first one that has some and then join as the empty frames they are
                self._check_box(frame)
                self._deferred.append((t, float(frame.box.length[0]) * self.settings.layer_width))
                return True
            self._setup(frame)
            empty = np.zeros((self._n_layers, NQ))
            for t_empty, area in self._deferred:
                self._accumulate(empty, t_empty, area)
            self._deferred.clear()
        self._check_frame(frame)
        sums = self._frame_sums(frame)
        self._accumulate(sums, t, float(frame.box.length[0]) * self.settings.layer_width)
        return True

    def _accumulate(self, sums: np.ndarray, t: float, area: float) -> None:
        if self._pending_frames == 0:
            self._pending = sums
        else:
            self._pending = combine(self._pending, sums)
        self._pending_time += t
        self._pending_frames += 1
        self._pending_area += area
        if self._n_frames == 0:
            self._t_first = t
        self._t_last = t
        self._n_frames += 1
        if self._pending_frames == self._bin_size:
            self._flush_pending()

    def _flush_pending(self) -> None:
        n = self._series.shape[0]
        if n == self._capacity.shape[0]:  # amortised growth: never copy the series per frame
            size = min(max(16, 2 * n), self.settings.max_bins)
            grown = np.zeros((size, self._n_layers, NQ))
            grown[:n] = self._series
            self._capacity = grown
        self._capacity[n] = self._pending
        self._series = self._capacity[: n + 1]
        self._bin_frames = np.append(self._bin_frames, self._pending_frames)
        self._bin_area = np.append(self._bin_area, self._pending_area)
        self._bin_time = np.append(self._bin_time, self._pending_time / self._pending_frames)
        self._pending = np.zeros_like(self._pending)
        self._pending_frames, self._pending_area, self._pending_time = 0, 0.0, 0.0
        if self._series.shape[0] >= self.settings.max_bins:
            # halve the time resolution: merge neighbouring bins
            s = self._series
            self._capacity = combine(s[0::2], s[1::2])
            self._series = self._capacity
            f = self._bin_frames
            self._bin_time = (self._bin_time[0::2] * f[0::2] + self._bin_time[1::2] * f[1::2]) / (
                f[0::2] + f[1::2]
            )
            self._bin_frames = f[0::2] + f[1::2]
            self._bin_area = self._bin_area[0::2] + self._bin_area[1::2]
            self._bin_size *= 2

    @property
    def n_frames(self) -> int:
        return self._n_frames

    # ------------------------------------------------------------------ checkpointing
    def _settings_json(self) -> str:
        return json.dumps(self.settings.model_dump(mode="json"), sort_keys=True)

    def state(self) -> dict[str, Any]:
        """Everything needed to continue exactly where this accumulator is (arrays, scalars)."""
        nan = math.nan
        state = {
            "state_version": STATE_VERSION,
            "settings_json": self._settings_json(),
            "origin_lab": nan if self._origin_lab is None else self._origin_lab,
            "y_lo": nan if self._y_lo is None else self._y_lo,
            "fixed_layers": int(self._fixed_layers),
            "n_layers": self._n_layers,
            "has_omega": -1 if self._has_omega is None else int(self._has_omega),
            "has_contact": -1 if self._has_contact is None else int(self._has_contact),
            "has_contacts": -1 if self._has_contacts is None else int(self._has_contacts),
            "series": self._series.copy(),
            "bin_frames": self._bin_frames.copy(),
            "bin_area": self._bin_area.copy(),
            "bin_time": self._bin_time.copy(),
            "pending": self._pending.copy(),
            "pending_frames": self._pending_frames,
            "pending_area": self._pending_area,
            "pending_time": self._pending_time,
            "bin_size": self._bin_size,
            "n_frames": self._n_frames,
            "n_skipped": self._n_skipped,
            "t_first": self._t_first,
            "t_last": self._t_last,
            "samples_below": self._samples_below,
            "samples": self._samples,
            "samples_above": self._samples_above,
            "t_seen": np.array(self._t_seen),
        }
        if self._deferred:  # only before the first frame with particles (files, not engines)
            state["deferred"] = np.array(self._deferred, float).reshape(-1, 2)
        return state

    @classmethod
    def from_state(
        cls, state: dict[str, Any], settings: ProfileSettings, scene: SceneMeta
    ) -> LayerAccumulator:
        """Rebuild an accumulator from :meth:`state` (e.g. read back from a checkpoint)."""
        acc = cls(settings, scene)
        try:
            version = int(np.asarray(state["state_version"]))
            if version != STATE_VERSION:
                raise ProfilingError(
                    f"profile accumulator state version {version} is not supported (this "
                    f"granflow writes and reads version {STATE_VERSION})"
                )
            saved = str(np.asarray(state["settings_json"]).astype(str))
            if json.loads(saved) != json.loads(acc._settings_json()):
                raise ProfilingError(
                    "the profile settings differ from those the checkpoint was made with "
                    f"(checkpoint: {saved}); resume with the same [profile] settings"
                )

            def scalar(key: str) -> float:
                return float(np.asarray(state[key]))

            origin = scalar("origin_lab")
            acc._origin_lab = None if math.isnan(origin) else origin
            y_lo = scalar("y_lo")
            acc._y_lo = None if math.isnan(y_lo) else y_lo
            acc._fixed_layers = bool(int(scalar("fixed_layers")))
            acc._n_layers = int(scalar("n_layers"))
            flags = {k: int(scalar(k)) for k in ("has_omega", "has_contact", "has_contacts")}
            acc._has_omega = None if flags["has_omega"] < 0 else bool(flags["has_omega"])
            acc._has_contact = None if flags["has_contact"] < 0 else bool(flags["has_contact"])
            acc._has_contacts = None if flags["has_contacts"] < 0 else bool(flags["has_contacts"])
            acc._bin_frames = np.array(state["bin_frames"], float).reshape(-1)
            # the bin count from bin_frames, not reshape(-1, ...): before the window opens
            # there are no layers yet, and a -1 beside a 0 has no meaning to numpy
            n_bins = acc._bin_frames.size
            acc._series = np.array(state["series"], float).reshape(n_bins, acc._n_layers, NQ)
            acc._capacity = acc._series
            acc._bin_area = np.array(state["bin_area"], float).reshape(-1)
            acc._bin_time = np.array(state["bin_time"], float).reshape(-1)
            acc._pending = np.array(state["pending"], float).reshape(acc._n_layers, NQ)
            acc._pending_frames = int(scalar("pending_frames"))
            acc._pending_area = scalar("pending_area")
            acc._pending_time = scalar("pending_time")
            acc._bin_size = int(scalar("bin_size"))
            acc._n_frames = int(scalar("n_frames"))
            acc._n_skipped = int(scalar("n_skipped"))
            acc._t_first = scalar("t_first")
            acc._t_last = scalar("t_last")
            acc._samples_below = scalar("samples_below")
            acc._samples = scalar("samples")
            acc._samples_above = scalar("samples_above")
            t_seen = np.asarray(state["t_seen"], float).reshape(2)
            acc._t_seen = (float(t_seen[0]), float(t_seen[1]))
            deferred = np.asarray(state.get("deferred", np.zeros((0, 2))), float).reshape(-1, 2)
            acc._deferred = [(float(t), float(a)) for t, a in deferred]
        except KeyError as exc:
            raise ProfilingError(f"profile accumulator state lacks {exc}") from None
        except ValueError as exc:  # arrays of the wrong size for the layers and bins
            raise ProfilingError(f"profile accumulator state is inconsistent ({exc})") from None
        n_bins = acc._series.shape[0]
        if not (acc._bin_frames.size == acc._bin_area.size == acc._bin_time.size == n_bins):
            raise ProfilingError("profile accumulator state is inconsistent (bin arrays differ)")
        return acc

    # ------------------------------------------------------------------ results
    def _all_bins(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        series, frames, area = self._series, self._bin_frames, self._bin_area
        if self._pending_frames:
            series = np.concatenate([series, self._pending[None]], axis=0)
            frames = np.append(frames, self._pending_frames)
            area = np.append(area, self._pending_area)
        return series, frames, area

    def result(self, source: dict[str, Any] | None = None) -> ProfileSet:
        """The profiles of every frame added so far."""
        s = self.settings
        if self._n_frames == 0 and self._deferred:
            raise ProfilingError(
                f"no particles to profile: all {len(self._deferred)} frames in the time window "
                "are empty"
            )
        if self._n_frames == 0:
            window = (
                f"[{s.t_start if s.t_start is not None else '-inf'}, "
                f"{s.t_end if s.t_end is not None else 'inf'})"
            )
            seen = self._n_skipped
            raise ProfilingError(
                f"no frames to profile: none of the {seen} frames read lies in the time window "
                f"{window}"
                + (
                    f" (the frames span t = {self._t_seen[0]:g} ... {self._t_seen[1]:g})"
                    if math.isfinite(self._t_seen[0])
                    else ""
                )
                + "; widen profile.t_start/t_end"
            )
        series, frames, area = self._all_bins()
        fields, diag = _profile_fields(
            series, area, s, self._has_omega, self._has_contact,
            has_contacts=bool(self._has_contacts), scene=self.scene,
        )  # fmt: skip
        w = s.layer_width
        y = self._y_lo - self._origin_lab + (np.arange(self._n_layers) + 0.5) * w
        messages: list[str] = []
        steady = _steadiness(series, area, s, messages)
        diag.update(steady)
        n_blocks = diag.pop("_n_blocks")
        diag.pop("_stats")
        covariance = diag.pop("_covariance")
        if n_blocks < 2:
            messages.append(
                f"only {self._n_frames} frame(s) in {series.shape[0]} time bin(s): no error bars "
                "(stderr NaN); profile more frames"
            )
        elif n_blocks < s.min_blocks:
            messages.append(
                f"error bars rest on only {n_blocks} blocks (fewer than min_blocks = "
                f"{s.min_blocks}): the frames are strongly correlated or few; error bars are rough"
            )
        if self._samples > 0 and self._samples_below / self._samples > 0.01:
            messages.append(
                f"{100 * self._samples_below / self._samples:.1f}% of the flowing-particle "
                "samples lie below the first layer and are not profiled (check y_min / origin)"
            )
        for msg in messages:
            warnings.warn(msg, ProfileWarning, stacklevel=2)
        origin_text = (
            "y = 0 one diameter above the tops of the base particles"
            if s.origin == "base"
            else "y = 0 at the lab-frame y given by profile.origin"
        )
        diag.update(
            {
                "origin_lab_y": self._origin_lab,
                "frames_skipped": self._n_skipped,
                "frames_per_bin": self._bin_size,
                "t_first_frame": self._t_first,
                "t_last_frame": self._t_last,
                "fraction_below_first_layer": (
                    self._samples_below / self._samples if self._samples else 0.0
                ),
                "fraction_above_last_layer": (
                    self._samples_above / self._samples if self._samples else 0.0
                ),
                "coarse_graining": (
                    f"gaussian sd={s.cg_width} cut at {CG_CUTOFF} sd" if s.cg_width else "bins"
                ),
                "cg_width": s.cg_width,
                "warnings": messages,
            }
        )
        return ProfileSet(
            y=y,
            fields=fields,
            scene=self.scene,
            layer_width=w,
            origin=f"{origin_text} (lab y = {self._origin_lab!r})",
            t_start=s.t_start if s.t_start is not None else self._t_first,
            t_end=s.t_end if s.t_end is not None else self._t_last,
            n_frames=self._n_frames,
            source=dict(source or {}),
            attrs=diag,
            covariance=covariance,
        )


def _profile_fields(
    series: np.ndarray,
    area: np.ndarray,
    s: ProfileSettings,
    has_omega: bool,
    has_contact: bool,
    covariance: bool = True,
    *,
    has_contacts: bool = False,
    scene: SceneMeta | None = None,
) -> tuple[dict[str, Field], dict[str, Any]]:
    """Ratio estimators of every field from the bin series (B, L, NQ) and bin areas (B,);
    with ``scene`` (bins only) also the stress fields (:func:`_stress_stats`)."""
    q = series
    frame_area = area[:, None]
    mass = q[..., Q_M]
    has = mass > 0
    bf = s.block_factor

    ratios: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # the fields of the covariance

    def est(num, den, name: str | None = None):
        if name is not None:
            ratios[name] = (num, den)
        return ratio_estimate(num, den, bf)

    stats = {}
    stats["n"] = est(q[..., Q_N], frame_area, "n")
    stats["area_fraction"] = est(q[..., Q_A], frame_area)
    stats["u"] = est(q[..., Q_PX], mass, "u")
    stats["v"] = est(q[..., Q_PY], mass)
    u = np.nan_to_num(stats["u"].mean)
    v = np.nan_to_num(stats["v"].mean)
    # each bin's scatter about the *time-averaged* layer mean: its own scatter plus the
    # offset of its mean (exact, the parallel-axis theorem)
    ub = np.divide(q[..., Q_PX], mass, out=np.zeros_like(mass), where=has) - u
    vb = np.divide(q[..., Q_PY], mass, out=np.zeros_like(mass), where=has) - v
    sxx = q[..., Q_WXX] + mass * ub * ub
    syy = q[..., Q_WYY] + mass * vb * vb
    sxy = q[..., Q_WXY] + mass * ub * vb
    number = q[..., Q_N]
    stats["T_xx"] = est(sxx, number)
    stats["T_yy"] = est(syy, number)
    stats["T"] = est(0.5 * (sxx + syy), number, "T")
    stats["kinetic_stress_xx"] = est(sxx, frame_area)
    stats["kinetic_stress_xy"] = est(sxy, frame_area)
    stats["kinetic_stress_yy"] = est(syy, frame_area)
    if has_omega:
        stats["omega"] = est(q[..., Q_OM], mass, "omega")
        inertia = q[..., Q_I]
        wbar_all = np.divide(
            q[..., Q_IO].sum(0), inertia.sum(0), out=np.zeros(q.shape[1]), where=inertia.sum(0) > 0
        )
        wb = np.divide(q[..., Q_IO], inertia, out=np.zeros_like(inertia), where=inertia > 0)
        srot = q[..., Q_WR] + inertia * (wb - wbar_all) ** 2
        stats["T_rot"] = est(srot, number)
    if scene is not None and s.cg_width is None:
        kinetic = {"xx": sxx, "xy": sxy, "yy": syy}
        _stress_stats(q, frame_area, est, stats, kinetic, scene, s, has_omega, has_contacts)
    if has_contact:
        for name, qi in (("xx", Q_CXX), ("xy", Q_CXY), ("yx", Q_CYX), ("yy", Q_CYY)):
            stats[f"contact_stress_{name}"] = est(q[..., qi], frame_area)

    fields = {name: Field.known(name, st.mean, st.stderr, st.count) for name, st in stats.items()}
    samples = number.sum(axis=0)
    for name, f in fields.items():  # empty layers: NaN mean and stderr, count 0
        if name.startswith(STRESS_PREFIXES):
            # a contact line crosses layers that hold no centre: empty only without any data
            f.count[(samples <= 0) & (f.mean == 0.0)] = 0.0
        else:
            f.count[samples <= 0] = 0.0
        if name not in PER_AREA_FIELDS and not name.startswith(STRESS_PREFIXES):
            f.count[samples < s.min_samples] = 0.0
        empty = f.count == 0
        f.mean[empty] = np.nan
        f.stderr[empty] = np.nan
    cov = None
    if covariance:
        cov = _covariance(ratios, stats, fields)
    if has_omega:
        fields["spin_deviation"] = spin_deviation(
            fields["u"], fields["omega"], s.layer_width, covariance=cov
        )
        if cov is not None:
            cov = _with_spin_deviation(cov, fields, s.layer_width)
    n_blocks = int(np.max(stats["n"].n_blocks)) if stats["n"].n_blocks.size else 0
    tau = stats["u"].tau[np.isfinite(stats["u"].mean)]
    diag = {
        "_n_blocks": n_blocks,
        "_stats": stats,
        "_covariance": cov,
        "n_time_bins": int(series.shape[0]),
        "tau_int_u_max_bins": float(tau.max()) if tau.size else 0.5,
        "block_factor": bf,
        "mean_weighting": "mass",
    }
    return fields, diag


#: sums per unit area whose error rests on the time series, not on the particles in the layer:
#: exempt from ``min_samples`` (a contact line crosses a layer that holds few centres)
PER_AREA_FIELDS = ("n", "area_fraction", "weight_above")
STRESS_PREFIXES = ("stress_", "couple_stress_", "balance_")


def _stress_stats(q, frame_area, est, stats, kinetic, scene: SceneMeta, s, has_omega, contacts):
    """The stress fields of docs/profiles.md ("Stress and couple stress"), tensile positive,
    S_ij the j-force per area on the plane normal to i: kinetic parts −Σ m δv_i δv_j / A
    (``kinetic`` holds the scatters Σ m δv_i δv_j about the time-averaged layer means) and
    −Σ I δω δv_y / A; with contacts also the contact parts, the totals, the symmetric and
    antisymmetric shear stress and the residuals of the exact balances (errors of each from
    its own per-bin numerator, so the correlation of stress and weight is in them)."""
    g, sin_t, cos_t, w = scene.g, scene.sin_theta, scene.cos_theta, s.layer_width
    weight = g * q[..., Q_WT]  # × w: per area like every other numerator
    stats["weight_above"] = est(weight, frame_area)
    kin = {"xx": -kinetic["xx"], "xy": -kinetic["xy"], "yx": -kinetic["xy"], "yy": -kinetic["yy"]}
    for ij in ("xx", "xy", "yy"):
        stats[f"stress_{ij}_kinetic"] = est(kin[ij], frame_area)
    couple_kin = None
    if has_omega:
        inertia = q[..., Q_I]
        tot = inertia.sum(0)

        def mean_all(col):
            return np.divide(q[..., col].sum(0), tot, out=np.zeros(q.shape[1]), where=tot > 0)

        def bin_mean(col):
            return np.divide(q[..., col], inertia, out=np.zeros_like(inertia), where=inertia > 0)

        offset = (bin_mean(Q_IO) - mean_all(Q_IO)) * (bin_mean(Q_IVY) - mean_all(Q_IVY))
        couple_kin = -(q[..., Q_WRV] + inertia * offset)
        stats["couple_stress_yz_kinetic"] = est(couple_kin, frame_area)
    if not contacts:
        return
    con = {ij: q[..., Q_S + c] for ij, c in (("xx", C_XX), ("xy", C_XY), ("yx", C_YX),
                                              ("yy", C_YY))}  # fmt: skip
    total = {ij: kin[ij] + con[ij] for ij in con}
    for ij in con:
        stats[f"stress_{ij}_contact"] = est(con[ij], frame_area)
        name = f"stress_{ij}"
        stats[name] = est(total[ij], frame_area)
    antisym = con["xy"] - con["yx"]  # the kinetic stress is symmetric
    stats["stress_symmetric_xy"] = est(0.5 * (total["xy"] + total["yx"]), frame_area,
                                       "stress_symmetric_xy")  # fmt: skip
    stats["stress_antisymmetric"] = est(antisym, frame_area, "stress_antisymmetric")
    couple_con = q[..., Q_S + C_CYZ]
    stats["couple_stress_yz_contact"] = est(couple_con, frame_area)
    couple = couple_con + (couple_kin if couple_kin is not None else 0.0)
    if couple_kin is not None:
        stats["couple_stress_yz"] = est(couple, frame_area, "couple_stress_yz")
    stats["balance_yx"] = est(total["yx"] - sin_t * weight, frame_area)
    stats["balance_yy"] = est(total["yy"] + cos_t * weight, frame_area)
    if couple_kin is not None:
        # C̄_k = w (Σ_{j>k} A_j + R_k): A the antisymmetric stress, R its ramp moment in layer k
        above = np.cumsum(antisym[:, ::-1], axis=1)[:, ::-1] - antisym
        source = w * (above + q[..., Q_S + C_RAMP])
        stats["balance_spin"] = est(couple - source, frame_area)


def gradient_matrix(valid: np.ndarray, width: float) -> np.ndarray:
    """(L, L) matrix G of the profiler's du/dy = G u on the layer grid; rows where no derivative
    is formed are NaN.

    Second-order finite differences over each run of consecutive ``valid`` layers: central
    (u[k+1] − u[k−1]) / 2w inside a run, one-sided (∓3u[k] ± 4u[k±1] ∓ u[k±2]) / 2w at its
    ends; a run of two layers gets the first-order difference, a lone layer nothing. The fits'
    forward model applies the same matrix to the model's layer means (granflow.measurement).
    """
    valid = np.asarray(valid, bool)
    L = valid.size
    G = np.full((L, L), np.nan)
    k = 0
    while k < L:
        if not valid[k]:
            k += 1
            continue
        end = k
        while end + 1 < L and valid[end + 1]:
            end += 1
        idx = np.arange(k, end + 1)
        if idx.size >= 2:
            for j in idx:
                if idx.size >= 3 and j == idx[0]:
                    stencil = {j: -3.0, j + 1: 4.0, j + 2: -1.0}
                elif idx.size >= 3 and j == idx[-1]:
                    stencil = {j: 3.0, j - 1: -4.0, j - 2: 1.0}
                elif idx.size >= 3:
                    stencil = {j + 1: 1.0, j - 1: -1.0}
                else:
                    stencil = {idx[1]: 2.0, idx[0]: -2.0}
                G[j] = 0.0
                for col, c in stencil.items():
                    G[j, col] = c / (2.0 * width)
        k = end + 1
    return G


def velocity_gradient(u: Field, width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """du/dy on the layer grid (:func:`gradient_matrix`) with its standard error assuming
    independent layers, and the smallest count involved."""
    mean, err, cnt = u.mean, np.nan_to_num(u.stderr, nan=np.inf), u.count
    valid = np.isfinite(mean) & (cnt != 0)
    G = gradient_matrix(valid, width)
    rows = ~np.isnan(G[:, 0])
    grad = np.full(mean.size, np.nan)
    gerr = np.full(mean.size, np.nan)
    gcnt = np.zeros(mean.size)
    if rows.any():
        Gr = G[rows]
        used = Gr != 0
        grad[rows] = Gr @ np.where(valid, mean, 0.0)
        with np.errstate(invalid="ignore"):
            var = (Gr**2) @ np.where(valid, err, 0.0) ** 2
        gerr[rows] = np.where(np.isfinite(var), np.sqrt(var), np.nan)
        gcnt[rows] = np.where(used, cnt[None, :], np.inf).min(axis=1)
    return grad, gerr, gcnt


def spin_deviation(
    u: Field, omega: Field, width: float, covariance: ProfileCovariance | None = None
) -> Field:
    """The paper's Fig. 1(b) quantity ½(∇×v)_z − ω = −½ du/dy − ω per layer. Its error comes
    from the between-layer covariance of u and ω where it is known (``covariance``), else from
    independent layers."""
    grad, gerr, gcnt = velocity_gradient(u, width)
    mean = -0.5 * grad - omega.mean
    err = np.sqrt(0.25 * gerr**2 + omega.stderr**2)
    if covariance is not None and {"u", "omega"} <= set(covariance.fields):
        A, rows = _spin_deviation_map(u, omega, width)
        L = mean.size
        C = np.nan_to_num(covariance.select([("u", np.arange(L)), ("omega", np.arange(L))]))
        var = np.einsum("ij,jk,ik->i", A, C, A)
        err = np.where(rows, np.sqrt(np.maximum(var, 0.0)), np.nan)
    count = np.minimum(gcnt, omega.count)
    empty = ~np.isfinite(mean) | (count == 0)
    mean[empty], err[empty], count[empty] = np.nan, np.nan, 0.0
    return Field.known("spin_deviation", mean, err, count)


def _spin_deviation_map(u: Field, omega: Field, width: float) -> tuple[np.ndarray, np.ndarray]:
    """A with spin_deviation = A [u; ω] (L, 2L), and the rows where it is defined."""
    L = u.mean.size
    valid = np.isfinite(u.mean) & (u.count != 0)
    G = gradient_matrix(valid, width)
    rows = ~np.isnan(G[:, 0]) & np.isfinite(omega.mean) & (omega.count != 0)
    A = np.zeros((L, 2 * L))
    A[:, :L] = -0.5 * np.nan_to_num(G)
    A[:, L:] = -np.eye(L)
    A[~rows] = 0.0
    return A, rows


#: fields whose joint between-layer covariance the profiler stores (spin_deviation follows);
#: the stresses where contact parts are known (the constitutive coefficients need them)
COVARIANCE_FIELDS = ("n", "u", "omega", "T", "stress_symmetric_xy", "stress_antisymmetric",
                     "couple_stress_yz")  # fmt: skip
#: store no covariance beyond this many rows (fields × layers): memory grows as its square
MAX_COVARIANCE_SIZE = 2048
#: fewer common blocks than this: no covariance (its correlations would be mostly noise)
MIN_COVARIANCE_BLOCKS = 4


def _covariance(ratios, stats, fields) -> ProfileCovariance | None:
    from granflow.blocking import ratio_covariance

    names = tuple(n for n in COVARIANCE_FIELDS if n in ratios)
    if not names or len(names) * fields[names[0]].mean.size > MAX_COVARIANCE_SIZE:
        return None
    pieces = []
    for name in names:
        st = stats[name]
        # the layers the profile reports (min_samples may have emptied some after estimation)
        keep = fields[name].count != 0
        masked = type(st)(
            np.where(keep, st.mean, np.nan), np.where(keep, st.stderr, np.nan), st.count,
            st.tau, st.block_length, st.n_blocks,
        )  # fmt: skip
        pieces.append((*ratios[name], masked))
    matrix, n_blocks, length = ratio_covariance(pieces)
    if n_blocks < MIN_COVARIANCE_BLOCKS:
        return None
    return ProfileCovariance(names, matrix, n_blocks, length)


def _with_spin_deviation(cov: ProfileCovariance, fields, width: float) -> ProfileCovariance:
    """Append spin_deviation = A [u; ω] to the joint covariance (exact linear propagation)."""
    if not {"u", "omega"} <= set(cov.fields):
        return cov
    L = cov.n_layers
    K = len(cov.fields)
    A_uw, rows = _spin_deviation_map(fields["u"], fields["omega"], width)
    A = np.zeros((L, K * L))
    iu, iw = cov.fields.index("u"), cov.fields.index("omega")
    A[:, iu * L : (iu + 1) * L] = A_uw[:, :L]
    A[:, iw * L : (iw + 1) * L] = A_uw[:, L:]
    C = np.nan_to_num(cov.matrix)
    cross = A @ C
    full = np.block([[C, cross.T], [cross, cross @ A.T]])
    bad = np.concatenate([np.isnan(np.diag(cov.matrix)), ~rows])
    full[bad, :] = np.nan
    full[:, bad] = np.nan
    return ProfileCovariance((*cov.fields, "spin_deviation"), full, cov.n_blocks, cov.block_length)


def _steadiness(
    series: np.ndarray, area: np.ndarray, s: ProfileSettings, messages: list[str]
) -> dict[str, Any]:
    """Drift of u and T between the first and second half of the window.

    Per layer, the difference of the two halves' means over its standard error is a Student
    t statistic (its error comes from the halves' blocks, ν = n_B,1 + n_B,2 − 2 degrees of
    freedom); the smallest two-sided p-value over layers, Bonferroni-corrected for the number of
    layers, is the reported p (valid however correlated the layers are: a flow-wide surge moves
    them together). Also stored: the largest |t|.
    """
    from scipy.special import stdtr  # Student t CDF (scipy.stats is slow to import)

    n = series.shape[0]
    out: dict[str, Any] = {}
    if n < 8:
        out["steadiness"] = f"not checked: {n} time bins (need 8)"
        return out
    halves = (slice(0, n // 2), slice(n // 2, n))
    parts = [_profile_fields(series[h], area[h], s, False, False, False) for h in halves]
    unsteady = []
    for name in ("u", "T"):
        (fa, da), (fb, db) = ((f[name], d["_stats"][name]) for f, d in parts)
        sd = np.sqrt(fa.stderr**2 + fb.stderr**2)
        dof = da.n_blocks + db.n_blocks - 2
        ok = np.isfinite(fa.mean) & np.isfinite(fb.mean) & np.isfinite(sd) & (sd > 0)
        ok &= (da.n_blocks >= 4) & (db.n_blocks >= 4)
        t = np.where(ok, (fb.mean - fa.mean) / np.where(ok, sd, 1.0), 0.0)
        layers = int(ok.sum())
        if layers:
            p_layer = 2.0 * stdtr(np.maximum(dof[ok], 1).astype(float), -np.abs(t[ok]))
            p = float(min(1.0, layers * np.min(p_layer)))
            worst = int(np.flatnonzero(ok)[np.argmin(p_layer)])
        else:
            p, worst = 1.0, -1
        out[f"steadiness_{name}_p"] = p
        out[f"steadiness_{name}_max_abs_t"] = float(np.max(np.abs(t[ok]))) if layers else 0.0
        out[f"steadiness_{name}_layers"] = layers
        if layers and p < s.steadiness_p:
            unsteady.append(
                f"{name} (p = {p:.2g}; worst: layer {worst} from the bottom, t = {t[worst]:+.1f})"
            )
    out["steady"] = not unsteady
    if unsteady:
        messages.append(
            "the flow is not steady over the time window: the first and second halves differ in "
            + ", ".join(unsteady)
            + "; choose a later or shorter window"
        )
    return out


def profile_frames(
    frames: Iterable[Frame],
    settings: ProfileSettings,
    scene: SceneMeta,
    progress: ProgressCallback | None = None,
    source: dict[str, Any] | None = None,
) -> ProfileSet:
    """Profile a stream of frames (bounded memory: frames are not kept)."""
    acc = LayerAccumulator(settings, scene)
    for seen, frame in enumerate(frames, 1):
        acc.add(frame)
        info = {"t": float(frame.time), "used": acc.n_frames}
        report(progress, "profile", seen, None, unit="frames", info=info)
    return acc.result(source)
