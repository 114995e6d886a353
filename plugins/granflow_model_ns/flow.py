"""What the flow models (Navier–Stokes, micropolar) share: config, data, measurement, results.

Scaled variables (Mitarai, Hayakawa & Nakanishi 2002): Y = y/h, ε = σ/h,
ũ = u/u_s and ω̃ = ω/ω_s with u_s = g h² sinθ/(μ/ρ₀) and ω_s = u_s/h = g h sinθ/(μ/ρ₀).
h comes from the density fit (core, ``granflow.density``: done once, first, as in the paper);
it is held fixed in the flow fit and its uncertainty added afterwards.

Every model field is compared with the data as the profiler measured them
(``granflow.measurement``): layer means weighted by n ∝ e^{−y/h} over each layer (or the
coarse-graining kernel), and ½(∇×v)_z − ω from the model's layer-averaged u by the profiler's
own finite differences. The data covariance between layers and fields is the profile's own
where it has one (``granflow.fitting.whitening``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import Field

from granflow.data import FitResult, ProfileSet
from granflow.density import DensitySettings, density_parameters, fit_density
from granflow.plugin import PluginConfig

__all__ = [
    "FlowConfig",
    "FlowData",
    "Scales",
    "collect",
    "density_parameters",
    "first_omega",
    "measured_curves",
    "shear_start",
]


class FlowConfig(PluginConfig):
    fields: list[Literal["u", "omega"]] = Field(
        default_factory=lambda: ["u", "omega"],
        description="profile fields fitted jointly (both models see the same data)",
    )
    weights: Literal["stderr", "none"] = Field(
        "stderr", description="'stderr': weight layers by their standard errors; 'none': unweighted"
    )
    y_min: float = Field(
        0.0,
        ge=0,
        description="fit only layers with y >= y_min (sigma); the flow models are defined above "
        "the profile origin, so layers centred below y = 0 (particles between the base disks) "
        "are always left out",
    )
    y_max: float | None = Field(None, gt=0, description="fit only layers with y <= y_max (sigma)")
    measurement: Literal["layer-average", "centre"] = Field(
        "layer-average",
        description="'layer-average': compare the model as the profiler measured the data "
        "(layer means, coarse-graining kernel); 'centre': the model at the layer centres (the "
        "usual shortcut, biased near the base)",
    )
    covariance: Literal["full", "diagonal"] = Field(
        "full",
        description="'full': the profile's between-layer covariance (regularised); 'diagonal': "
        "layers independent",
    )
    density_y_min: float | None = Field(
        0.0, description="y_min for the density fit that gives h (default: layers y >= 0)"
    )
    density_y_max: float | None = Field(
        None, gt=0, description="y_max for the density fit that gives h (default: all layers)"
    )

    def density_settings(self) -> DensitySettings:
        return DensitySettings(
            weights=self.weights,
            y_min=self.density_y_min,
            y_max=self.density_y_max,
            measurement=self.measurement,
            covariance=self.covariance,
        )


@dataclass(frozen=True)
class Scales:
    h: float
    u_s: float  # velocity scale g h^2 sin(theta) / (mu/rho0)
    omega_s: float  # spin scale g h sin(theta) / (mu/rho0)

    @classmethod
    def of(cls, profiles: ProfileSet, h: float, mu_over_rho0: float) -> Scales:
        sc = profiles.scene
        omega_s = sc.g * h * sc.sin_theta / mu_over_rho0
        return cls(h, omega_s * h, omega_s)


class Measurement:
    """The quadrature of every fitted field on one set of nodes (a union of their layers)."""

    def __init__(self, profiles: ProfileSet, fields: dict, *, centre: bool):
        from granflow.measurement import LayerAverage, sampling_of

        self.sampling = sampling_of(profiles)
        self.centre = centre
        self.y = np.unique(np.concatenate([d.y for d in fields.values()]))
        self.average = LayerAverage(self.y, self.sampling, floor=0.0, centre=centre)
        self.rows = {name: np.searchsorted(self.y, d.y) for name, d in fields.items()}

    @property
    def nodes(self) -> np.ndarray:
        return self.average.nodes

    def matrices(self, h: float) -> dict[str, np.ndarray]:
        """Per field, the (layers, nodes) matrix of its measured means."""
        full = self.average.mean_matrix(h)
        return {name: full[rows] for name, rows in self.rows.items()}

    def describe(self) -> str:
        if self.centre:
            return "the model at the layer centres (measurement = 'centre')"
        return self.sampling.describe()


@dataclass
class FlowData:
    """The layers a flow fit uses, per field, the density fit that fixed h, how the model is
    measured and how the residuals are whitened."""

    fields: dict  # name -> granflow.fitting.FieldData
    density: FitResult
    errors_known: bool = True  # False for weights = 'none'
    measurement: Measurement | None = None
    white: object = None  # granflow.fitting.Whitening
    notes: list[str] = field(default_factory=list)

    @property
    def h(self) -> float:
        return float(self.density.parameters["h"][0])

    @property
    def n_data(self) -> int:
        return sum(int(d.y.size) for d in self.fields.values())

    @property
    def mean(self) -> np.ndarray:
        return np.concatenate([d.mean for d in self.fields.values()])

    def residuals(self, model: dict[str, np.ndarray]) -> np.ndarray:
        """Whitened residuals of the model's measured layer values (one array per field)."""
        diff = np.concatenate([model[name] - d.mean for name, d in self.fields.items()])
        return self.white(diff)

    def residual_groups(self, r: np.ndarray) -> list[np.ndarray]:
        out, i = [], 0
        for d in self.fields.values():
            out.append(r[i : i + d.y.size])
            i += d.y.size
        return out

    def uncertainty(self, res) -> dict:
        """What the errors rest on (``FitResult.info['uncertainty']``)."""
        return {
            "covariance": self.white.kind,
            "shrinkage": self.white.shrinkage,
            "n_blocks": self.white.n_blocks,
            "error_scale": res.error_scale,
            "p_value": res.p_value,
            "note": self.white.note,
            "measurement": self.measurement.describe(),
        }


def collect(
    profiles: ProfileSet,
    config: FlowConfig,
    *,
    need: tuple[str, ...] = (),
    density: FitResult | None = None,
) -> FlowData:
    """The density fit (given, or fitted here), then the flow fields' usable layers, their
    measurement and their covariance."""
    from granflow.fitting import DataError, field_data, whitening

    if not config.fields:
        raise DataError("fields is empty: fit at least one of 'u', 'omega'")
    for name in need:
        if name not in config.fields:
            raise DataError(f"this model needs the field {name!r} in fields = {config.fields}")
    if not 0 < profiles.scene.sin_theta < 1:
        raise DataError(
            f"scene sin_theta = {profiles.scene.sin_theta!r}: the flow models need a slope "
            "0 < sin(theta) < 1 (set it in the profile file's scene metadata, or --sin-theta)"
        )
    if density is None:
        density = fit_density(profiles, config.density_settings())
    y_min = max(config.y_min, 0.0)
    fields = {
        name: field_data(profiles, name, weights=config.weights, y_min=y_min, y_max=config.y_max)
        for name in dict.fromkeys(config.fields)
    }
    for name, d in fields.items():
        if d.y.size == 0:
            raise DataError(
                f"field {name!r} has no usable layers with {y_min:g} <= y"
                + (f" <= {config.y_max:g}" if config.y_max is not None else "")
                + " to fit"
            )
    errors_known = config.weights == "stderr"
    mode = config.covariance if errors_known else "diagonal"
    white = whitening(profiles, list(fields.values()), mode)
    notes = [w for d in fields.values() for w in d.warnings()]
    if errors_known and white.kind == "diagonal" and config.covariance == "full":
        notes.append(white.note)
    measurement = Measurement(profiles, fields, centre=config.measurement == "centre")
    return FlowData(fields, density, errors_known, measurement, white, notes)


def shear_start(profiles: ProfileSet, data: FlowData) -> tuple[float, float]:
    """Start values (mu/rho0, u0) from the Navier–Stokes shape u = u0 + u_s (1 − e^{−y/h}),
    which is linear in (u0, u_s); from ω = −(u_s/2h) e^{−y/h} when u is not fitted.
    A profile without significant shear gets a clear error: it cannot fix μ/ρ₀."""
    from granflow.fitting import DataError

    h = data.h
    sc = profiles.scene
    if "u" in data.fields:
        d = data.fields["u"]
        A = np.column_stack([np.ones_like(d.y), 1.0 - np.exp(-d.y / h)]) / d.sigma[:, None]
        what = "u(y)"
    else:
        d = data.fields["omega"]
        A = (-0.5 / h * np.exp(-d.y / h) / d.sigma)[:, None]
        what = "omega(y)"
    rhs = d.mean / d.sigma
    coef, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    cov = np.linalg.pinv(A.T @ A)
    n, k = A.shape
    if not data.errors_known and n > k:  # unweighted: the scatter sets the error
        resid = A @ coef - rhs
        cov = cov * float(resid @ resid) / (n - k)
    err = math.sqrt(max(cov[-1, -1], 0.0))
    u0, u_s = (coef[0], coef[1]) if k == 2 else (math.nan, coef[0])
    if not u_s > 0:
        raise DataError(
            f"{what} shows no down-slope shear (Navier–Stokes amplitude u_s = {u_s:.3g} <= 0): "
            "mu/rho0 cannot be fitted to a profile that does not increase with height"
        )
    if len(d.y) > 2 and u_s < 2.0 * err:
        raise DataError(
            f"{what} shows no significant shear (amplitude u_s = {u_s:.3g} ± {err:.3g}): "
            "mu/rho0 is not determined by these data"
        )
    return sc.g * h**2 * sc.sin_theta / u_s, float(u0)


def first_omega(data: FlowData) -> float:
    """Start value for ω(0): the layer nearest the base."""
    d = data.fields["omega"]
    return float(d.mean[np.argmin(d.y)])


def measured_curves(
    profiles: ProfileSet,
    fields_at: Callable[[np.ndarray], dict[str, np.ndarray]],
    h: float,
    *,
    y_min: float = 0.0,
    centre: bool = False,
) -> dict[str, np.ndarray]:
    """The model as the profiler would measure it, on the profile's layer grid: ``u`` and
    ``omega`` layer means where the layer lies above max(y_min, 0) (NaN elsewhere), and
    ``spin_deviation`` = −½ Du − ω with D the profiler's finite differences over those layers.
    ``fields_at(y)`` gives the model's point values (keys ``u``, ``omega``) at heights y."""
    from granflow.measurement import LayerAverage, sampling_of
    from granflow.profiling import gradient_matrix

    y = np.asarray(profiles.y, float)
    keep = np.isfinite(y) & (y >= max(y_min, 0.0))
    out = {k: np.full(y.size, np.nan) for k in ("u", "omega", "spin_deviation")}
    if not keep.any():
        return out
    avg = LayerAverage(y[keep], sampling_of(profiles), floor=0.0, centre=centre)
    values = fields_at(avg.nodes)
    A = avg.mean_matrix(h)
    for k in ("u", "omega"):
        if k in values:
            out[k][keep] = A @ values[k]
    if "u" in values and "omega" in values:
        # the stencil of the data's own spin deviation over these layers (figures.py)
        measured = keep & (profiles.valid("u") if "u" in profiles.fields else True)
        G = gradient_matrix(measured, _width(profiles))
        rows = measured & ~np.isnan(G[:, 0])
        u = np.nan_to_num(out["u"])
        out["spin_deviation"][rows] = -0.5 * (np.nan_to_num(G[rows]) @ u) - out["omega"][rows]
    return out


def _width(profiles: ProfileSet) -> float:
    from granflow.measurement import sampling_of

    return sampling_of(profiles).width


def report(
    res,
    with_h,
    derived: dict[str, tuple[Callable[[np.ndarray], float], bool]],
) -> tuple[dict[str, tuple[float, float]], dict[str, dict]]:
    """Parameters ``{name: (value, stderr)}`` and their details (status, unscaled stderr) for
    the free parameters of ``res`` and the ``derived`` ones, ``{name: (fn, positive)}`` with
    ``fn`` of the augmented vector (free parameters..., h) of ``with_h``."""
    from granflow.fitting import parameter_status, propagate

    parameters: dict[str, tuple[float, float]] = {}
    details: dict[str, dict] = {}
    for i, name in enumerate(res.names):
        v, e = float(res.values[i]), float(res.stderr[i])
        parameters[name] = (v, e)
        details[name] = {
            "status": parameter_status(
                v, e, positive=res.positive[i], at_bound=name in res.at_bound
            ),
            "stderr_unscaled": float(res.stderr_unscaled[i]),
        }
    for name, (fn, positive) in derived.items():
        v, e = propagate(fn, with_h)
        _, e_raw = propagate(fn, with_h, unscaled=True)
        parameters[name] = (v, e)
        details[name] = {
            "status": parameter_status(v, e, positive=positive, at_bound=False),
            "stderr_unscaled": e_raw,
        }
    return parameters, details


def density_details(density: FitResult) -> dict[str, dict]:
    d = density.info.get("parameter_details", {})
    return {k: d[k] for k in ("h", "T", "n0") if k in d}


def merge_warnings(*groups: list[str]) -> list[str]:
    """The warnings of a flow fit in order, once each; a density note that repeats a flow note
    word for word ("density: X" beside "X") is kept once, as the flow's."""
    flat = [w for g in groups for w in g]
    plain = set(flat)
    out = []
    for w in flat:
        if w.startswith("density: ") and w[len("density: ") :] in plain:
            continue
        out.append(w)
    return list(dict.fromkeys(out))
