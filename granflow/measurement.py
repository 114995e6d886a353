"""The forward model of a profile measurement: a model field put through what the profiler did.

The profiler (``granflow/profiling.py``, ``docs/profiles.md``) reports per layer the
number-weighted mean ⟨f⟩_k = ∫ n W_k f dy / ∫ n W_k dy of the particles' values, where W_k is
the layer's weight: the indicator of [y_k − w/2, y_k + w/2) for bins, the normalised Gaussian
kernel K(y_k − y)/Σ_j K(y_j − y) (cut at 3 s, the sum over every grid point within reach) for
coarse-grained profiles; and the density n_k = (1/w) ∫ n W_k dy. A model's field compared with
data must be measured the same way, not evaluated at y_k: near the base the spin changes by ~10 %
within one layer, ten times its error bar there.

:class:`LayerAverage` does this by composite Gauss–Legendre quadrature on fixed nodes: pieces
between every point where W_k is not smooth (layer edges, the points y_j ± 3s where a grid point
enters or leaves a kernel's reach) and graded geometrically towards y = 0, where the micropolar
spin has its boundary layer (width ~ h/√K₀, down to a few hundredths of σ for stiff cases).
The model is defined for y ≥ 0 only (the profile origin, one diameter above the base): the
part of a layer or kernel below ``floor`` = 0 is left out of both integrals. Accuracy: better
than 1e-12 relative for the fields of ``docs/models.md`` (tests/models/test_measurement.py
measures it against mpmath quadrature of the 30-digit series solution, for boundary layers down
to βε² = 1e-3).

A profile without a layer width (a CSV file without the ``# layer_width`` comment) holds point
values: the model is evaluated at y_k. ``centre=True`` does the same for any profile (the
"centre-evaluated" variant that the reproduction report compares against).

``spin_deviation`` is ½(∇×v)_z − ω = −½ du/dy − ω with du/dy by the profiler's own finite
differences of the layer means (:func:`granflow.profiling.gradient_matrix`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Literal

import numpy as np

#: Gauss–Legendre points per quadrature piece
GAUSS_POINTS = 8
#: geometric grading towards y = 0: extra breakpoints at 2^-1 ... 2^-GRADING_LEVELS (sigma)
GRADING_LEVELS = 8
#: the profiler's Gaussian kernel cutoff, in standard deviations (granflow.profiling.CG_CUTOFF)
CG_CUTOFF = 3.0


@dataclass(frozen=True)
class Sampling:
    """How a profile was measured: ``bins`` of ``width``, ``gaussian`` coarse graining with
    standard deviation ``cg_width`` on a grid of spacing ``width``, or ``points`` (values at y)."""

    kind: Literal["bins", "gaussian", "points"]
    width: float
    cg_width: float | None = None
    grid_origin: float = 0.0  # a grid point (layer centre); the grid is grid_origin + j width

    def describe(self) -> str:
        if self.kind == "bins":
            return f"layer averages over bins {self.width:g} sigma wide"
        if self.kind == "gaussian":
            return (
                f"Gaussian coarse graining, sd {self.cg_width:g} sigma on a {self.width:g} "
                "sigma grid"
            )
        return "point values at the layer centres (no layer width given)"


def _cg_width_from(attrs: dict) -> float | None:
    value = attrs.get("cg_width")
    if isinstance(value, (int, float)) and math.isfinite(value) and value > 0:
        return float(value)
    text = attrs.get("coarse_graining")  # files written before cg_width was stored
    if isinstance(text, str):
        m = re.search(r"gaussian sd=([0-9.eE+-]+)", text)
        if m:
            return float(m.group(1))
    return None


def sampling_of(profiles) -> Sampling:
    """The measurement a profile set records (``docs/profiles.md``, ``docs/schema.md``)."""
    y = np.asarray(profiles.y, float)
    origin = float(y[0]) if y.size else 0.0
    width = float(profiles.layer_width)
    if profiles.attrs.get("sampling") == "points" or not (math.isfinite(width) and width > 0):
        spacing = float(np.median(np.diff(y))) if y.size > 1 else 1.0
        return Sampling("points", spacing, None, origin)
    cg = _cg_width_from(profiles.attrs)
    if cg is not None:
        return Sampling("gaussian", width, cg, origin)
    return Sampling("bins", width, None, origin)


def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w  # on [0, 1]


class LayerAverage:
    """Quadrature that turns model values at :attr:`nodes` into the layer values the profiler
    reports at the layer centres ``y``.

    ``kernel[k, m]`` is W_k(node_m) times the quadrature weight; the density's exponential
    weight e^{−y/h} is applied per h (:meth:`mean_matrix`, :meth:`number`), because the
    density fit varies h while the nodes stay put."""

    def __init__(self, y, sampling: Sampling, *, floor: float = 0.0, centre: bool = False) -> None:
        self.y = np.asarray(y, float)
        self.sampling = sampling
        self.floor = float(floor)
        self.points = centre or sampling.kind == "points"
        if self.points:
            if self.y.size and np.min(self.y) < self.floor:
                raise ValueError(f"point values below y = {self.floor:g} cannot be modelled")
            self.nodes = self.y.copy()
            self.kernel = np.eye(self.y.size)
            return
        supports = [self._support(yk) for yk in self.y]
        for yk, (a, b) in zip(self.y, supports, strict=True):
            if b <= a:
                raise ValueError(
                    f"the layer at y = {yk:g} lies below y = {self.floor:g}, where no model is "
                    "defined"
                )
        pieces = self._pieces(supports)
        t, wt = _gauss_legendre(GAUSS_POINTS)
        lo, hi = pieces[:, :1], pieces[:, 1:]
        self.nodes = (lo + (hi - lo) * t).ravel()
        quad = ((hi - lo) * wt).ravel()
        self.kernel = self._weights(self.nodes) * quad

    # ----------------------------------------------------------------- geometry
    def _support(self, yk: float) -> tuple[float, float]:
        s = self.sampling
        half = 0.5 * s.width if s.kind == "bins" else CG_CUTOFF * s.cg_width
        return max(yk - half, self.floor), yk + half

    def _breakpoints(self, a: float, b: float) -> np.ndarray:
        s = self.sampling
        points = [a, b]
        if s.kind == "bins":
            k0 = math.floor((a - s.grid_origin) / s.width - 0.5)
            k1 = math.ceil((b - s.grid_origin) / s.width + 0.5)
            edges = s.grid_origin + (np.arange(k0, k1 + 1) + 0.5) * s.width
            points += list(edges) + list(edges - 0.5 * s.width)  # edges and centres
        else:
            reach = CG_CUTOFF * s.cg_width
            j0 = math.floor((a - reach - s.grid_origin) / s.width) - 1
            j1 = math.ceil((b + reach - s.grid_origin) / s.width) + 1
            grid = s.grid_origin + np.arange(j0, j1 + 1) * s.width
            points += list(grid - reach) + list(grid + reach) + list(grid)
        points += [2.0**-j for j in range(1, GRADING_LEVELS + 1)]  # the spin's boundary layer
        points = np.unique(np.asarray(points, float))
        return points[(points >= a) & (points <= b)]

    def _pieces(self, supports) -> np.ndarray:
        a = min(s[0] for s in supports)
        b = max(s[1] for s in supports)
        cuts = self._breakpoints(a, b)
        # pieces inside at least one support (masked layers leave gaps)
        mids = 0.5 * (cuts[1:] + cuts[:-1])
        inside = np.zeros(mids.size, bool)
        for lo, hi in supports:
            inside |= (mids > lo) & (mids < hi)
        return np.column_stack([cuts[:-1], cuts[1:]])[inside & (np.diff(cuts) > 1e-14)]

    def _weights(self, nodes: np.ndarray) -> np.ndarray:
        """W_k(node) for every layer k (rows) and node (columns)."""
        s = self.sampling
        d = self.y[:, None] - nodes[None, :]
        if s.kind == "bins":
            lo = -0.5 * s.width
            return ((d > lo) & (d <= 0.5 * s.width)).astype(float)  # y in [y_k - w/2, y_k + w/2)
        reach = CG_CUTOFF * s.cg_width
        # the profiler normalises each particle's weights over every grid point within reach
        j0 = np.ceil((nodes - reach - s.grid_origin) / s.width - 1e-12)
        j1 = np.floor((nodes + reach - s.grid_origin) / s.width + 1e-12)
        total = np.zeros(nodes.size)
        for j in range(int(j0.min()), int(j1.max()) + 1):
            zj = (s.grid_origin + j * s.width - nodes) / s.cg_width
            total += np.where((j >= j0) & (j <= j1), np.exp(-0.5 * zj * zj), 0.0)
        z = d / s.cg_width
        return np.where(np.abs(d) <= reach, np.exp(-0.5 * z * z), 0.0) / total[None, :]

    # ----------------------------------------------------------------- averages
    def mean_matrix(self, h: float) -> np.ndarray:
        """(L, M): the number-weighted layer mean of values at the nodes, n ∝ e^{−y/h}."""
        if self.points:
            return self.kernel
        weighted = self.kernel * np.exp(-self.nodes / h)[None, :]
        return weighted / weighted.sum(axis=1, keepdims=True)

    def number(self, h: float) -> np.ndarray:
        """(L,): the measured density per unit n(0), for n = n(0) e^{−y/h} (y ≥ floor)."""
        e = np.exp(-self.nodes / h)
        if self.points:
            return e
        return (self.kernel @ e) / self.sampling.width

    def mean(self, values: np.ndarray, h: float) -> np.ndarray:
        return self.mean_matrix(h) @ np.asarray(values, float)


def spin_deviation(u_layers: np.ndarray, omega_layers: np.ndarray, gradient: np.ndarray):
    """−½ (G u) − ω with G the profiler's finite-difference matrix on the same layers."""
    return -0.5 * (gradient @ u_layers) - omega_layers
