"""The in-memory data model every command shares: frames, scene metadata, profiles, fits.

Units are granflow's dimensionless units throughout: mass m (one flowing particle), length σ
(its diameter), time τ = sqrt(σ/g). Unit strings below use those symbols.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from granflow.stress import Contacts, LayerContactSums

#: Known profile fields: name -> (units, long_name). A field outside this table must bring its own.
FIELD_SPECS: dict[str, tuple[str, str]] = {
    "n": ("sigma^-2", "number density per unit area"),
    "area_fraction": ("1", "area fraction"),
    "u": ("sigma/tau", "mean down-slope velocity u_x"),
    "v": ("sigma/tau", "mean slope-normal velocity u_y"),
    "omega": ("1/tau", "mean spin about z"),
    "T": ("m*sigma^2/tau^2", "2D granular temperature m<|dv|^2>/2"),
    "T_xx": ("m*sigma^2/tau^2", "granular temperature component m<dv_x^2>"),
    "T_yy": ("m*sigma^2/tau^2", "granular temperature component m<dv_y^2>"),
    "T_rot": ("m*sigma^2/tau^2", "rotational temperature I<d omega^2>"),
    "spin_deviation": ("1/tau", "half vorticity minus spin, (curl v)_z/2 - omega"),
    "kinetic_stress_xx": ("m/tau^2", "kinetic stress xx"),
    "kinetic_stress_xy": ("m/tau^2", "kinetic stress xy"),
    "kinetic_stress_yy": ("m/tau^2", "kinetic stress yy"),
    "contact_stress_xx": ("m/tau^2", "contact stress xx"),
    "contact_stress_xy": ("m/tau^2", "contact stress xy"),
    "contact_stress_yx": ("m/tau^2", "contact stress yx"),
    "contact_stress_yy": ("m/tau^2", "contact stress yy"),
    # the stress and couple stress of docs/profiles.md, tensile positive, S_ij the j-component
    # of the force per area on the plane normal to i (2D: force per length, m sigma/tau^2/sigma)
    "weight_above": ("m/tau^2", "weight per area above y, W = g int_y^inf rho dy (layer mean)"),
    **{
        f"stress_{ij}{part}": ("m/tau^2", f"stress S_{ij}{label}")
        for ij in ("xx", "xy", "yx", "yy")
        for part, label in (
            ("", ""),
            ("_kinetic", ", kinetic part"),
            ("_contact", ", contact part"),
        )
        if (ij, part) != ("yx", "_kinetic")  # the kinetic stress is symmetric: S_xy's
    },
    "stress_symmetric_xy": ("m/tau^2", "symmetric shear stress (S_xy + S_yx)/2"),
    "stress_antisymmetric": ("m/tau^2", "antisymmetric stress S_xy - S_yx"),
    "couple_stress_yz": ("m*sigma/tau^2", "couple stress C_yz"),
    "couple_stress_yz_kinetic": ("m*sigma/tau^2", "couple stress C_yz, kinetic part"),
    "couple_stress_yz_contact": ("m*sigma/tau^2", "couple stress C_yz, contact part"),
    "balance_yx": ("m/tau^2", "momentum balance residual S_yx - sin(theta) W"),
    "balance_yy": ("m/tau^2", "momentum balance residual S_yy + cos(theta) W"),
    "balance_spin": ("m*sigma/tau^2", "spin balance residual C_yz - int_y^inf (S_xy - S_yx) dy"),
}

#: The CSV exchange format's columns, in order (the *_err columns are optional on input).
CSV_FIELDS = ("n", "u", "omega", "T")


@dataclass
class Box:
    """Simulation box in the slope frame: x down the slope, y normal to it."""

    lo: np.ndarray  # (2,)
    hi: np.ndarray  # (2,); hi[1] may be +inf (free surface, no lid)
    periodic: tuple[bool, bool] = (True, False)

    @property
    def length(self) -> np.ndarray:
        return np.asarray(self.hi, float) - np.asarray(self.lo, float)


@dataclass
class Frame:
    """One snapshot. Arrays are per particle, flowing and fixed particles together.

    ``omega`` is None when the source has no spins; ``contact_stress`` (N, 2, 2), the
    per-particle contact virial sum_c r_c (x) f_c / 2, is None when contact forces are unknown.
    ``contacts`` lists every contact of the state (force, branch, torques: a reader that has
    per-pair data); ``layer_contacts`` are contact sums an engine split between the profile's
    layers itself, over the interval since its previous sample (``granflow.stress``).
    """

    step: int
    time: float
    position: np.ndarray  # (N, 2)
    velocity: np.ndarray  # (N, 2)
    diameter: np.ndarray  # (N,)
    mass: np.ndarray  # (N,)
    fixed: np.ndarray  # (N,) bool: base / wall particles that are not part of the flow
    box: Box
    omega: np.ndarray | None = None  # (N,)
    ids: np.ndarray | None = None  # (N,) int, stable across frames where the source has them
    contact_stress: np.ndarray | None = None  # (N, 2, 2)
    contacts: Contacts | None = None
    layer_contacts: LayerContactSums | None = None

    @property
    def n_particles(self) -> int:
        return int(self.position.shape[0])


@dataclass
class SceneMeta:
    """What a fit needs to know of the scene. Defaults are granflow's units."""

    sin_theta: float
    g: float = 1.0
    diameter: float = 1.0
    mass: float = 1.0

    @classmethod
    def from_frame(cls, frame: Frame | None, *, sin_theta: float, g: float = 1.0) -> SceneMeta:
        """Scene metadata whose particle diameter and mass are the medians over the flowing
        particles of ``frame`` (1 where there is no frame or no flowing particle)."""
        d, m = 1.0, 1.0
        if frame is not None:
            flow = ~frame.fixed
            if flow.any():
                d, m = float(np.median(frame.diameter[flow])), float(np.median(frame.mass[flow]))
        return cls(sin_theta=sin_theta, g=g, diameter=d, mass=m)

    @property
    def cos_theta(self) -> float:
        return float(np.sqrt(1.0 - self.sin_theta**2))


@dataclass
class Field:
    """One profile field: mean, standard error and effective sample count per layer.

    Empty layers have ``count == 0`` and NaN mean/stderr; consumers must mask them
    (:meth:`ProfileSet.valid`), never let them poison a whole profile.
    """

    mean: np.ndarray
    stderr: np.ndarray
    count: np.ndarray
    units: str = ""
    long_name: str = ""

    @classmethod
    def known(cls, name: str, mean, stderr=None, count=None) -> Field:
        units, long_name = FIELD_SPECS[name]
        mean = np.asarray(mean, float)
        stderr = np.full_like(mean, np.nan) if stderr is None else np.asarray(stderr, float)
        count = np.zeros_like(mean) if count is None else np.asarray(count, float)
        return cls(mean, stderr, count, units, long_name)


@dataclass
class FitResult:
    """A fitted model. ``parameters`` maps name -> (value, stderr); ``curves`` are the model's
    fields evaluated on the profile's ``y`` grid."""

    model: str
    parameters: dict[str, tuple[float, float]]
    covariance: np.ndarray  # over the free parameters, in ``free`` order
    free: tuple[str, ...]  # names of the parameters that were fitted (others were fixed/derived)
    chi2: float
    dof: int
    curves: dict[str, np.ndarray] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)  # solver, reason, n_evaluations, ...

    @property
    def chi2_dof(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else float("nan")

    @property
    def correlation(self) -> np.ndarray:
        cov = np.asarray(self.covariance, float)
        if cov.size == 0:
            return cov
        d = np.sqrt(np.abs(np.diag(cov)))
        with np.errstate(divide="ignore", invalid="ignore"):
            return cov / np.outer(d, d)

    def status(self, name: str) -> str:
        """'determined', 'at a bound', 'undetermined' or 'fixed' (``docs/models.md``): the
        fit's own verdict where it gives one, else 'determined' exactly when the error is
        finite."""
        detail = self.info.get("parameter_details", {}).get(name, {})
        if "status" in detail:
            return str(detail["status"])
        err = self.parameters[name][1]
        return "determined" if np.isfinite(err) else "undetermined"

    def to_json(self) -> dict[str, Any]:
        """The ``granflow fit --json`` object: per parameter its value, stderr (scaled where the
        fit was rejected), status, and what the fit adds (unscaled stderr, 95 % limits)."""

        def num(x: Any) -> Any:
            if isinstance(x, (float, int, np.floating, np.integer)) and not isinstance(x, bool):
                return float(x) if np.isfinite(x) else None
            return x

        details = self.info.get("parameter_details", {})
        out = {
            "model": self.model,
            "parameters": {
                k: {
                    "value": num(v),
                    "stderr": num(e),
                    "status": self.status(k),
                    **{dk: num(dv) for dk, dv in details.get(k, {}).items() if dk != "status"},
                }
                for k, (v, e) in self.parameters.items()
            },
            "chi2_dof": num(self.chi2_dof),
            "dof": self.dof,
            "warnings": list(self.warnings),
        }
        if "uncertainty" in self.info:
            out["uncertainty"] = {k: num(v) for k, v in self.info["uncertainty"].items()}
        if "field_chi2" in self.info:  # how well each field is described (independent layers)
            out["field_chi2"] = {
                k: {kk: num(vv) for kk, vv in v.items()} for k, v in self.info["field_chi2"].items()
            }
        return out


@dataclass
class ProfileCovariance:
    """Covariance of the profile means between layers and fields, from common time blocks
    (``granflow.blocking.ratio_covariance``). ``matrix`` is field-major: row
    ``i * L + k`` is field ``fields[i]``, layer k. NaN rows mark layers without data or error.
    With ``n_blocks`` blocks it is a sample estimate of rank ≤ n_blocks − 1: fits regularise
    it (``granflow.fitting.regularised_covariance``)."""

    fields: tuple[str, ...]
    matrix: np.ndarray
    n_blocks: int
    block_length: int  # time bins per block

    @property
    def n_layers(self) -> int:
        return self.matrix.shape[0] // max(len(self.fields), 1)

    def select(self, picks: list[tuple[str, np.ndarray]]) -> np.ndarray:
        """The covariance of the stacked vector [field a at layers i..., field b at ...]."""
        L = self.n_layers
        index = np.concatenate(
            [self.fields.index(name) * L + np.asarray(layers, int) for name, layers in picks]
        )
        return self.matrix[np.ix_(index, index)]


@dataclass
class ProfileSet:
    """Layer profiles: what ``profile`` writes and ``fit``/``compare-models`` read."""

    y: np.ndarray  # layer centres, sigma
    fields: dict[str, Field]
    scene: SceneMeta
    layer_width: float = 1.0
    origin: str = "y = 0 one diameter above the tops of the base particles"
    t_start: float = float("nan")
    t_end: float = float("nan")
    n_frames: int = 0
    source: dict[str, Any] = field(default_factory=dict)  # kind, name, inputs, ...
    fits: dict[str, FitResult] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)  # extra scalars, e.g. steadiness checks
    covariance: ProfileCovariance | None = None  # between layers and fields; None: unknown

    def valid(self, name: str) -> np.ndarray:
        """Mask of layers where ``name`` has data (finite mean, count not zero)."""
        f = self.fields[name]
        # count NaN means "unknown" (CSV input without counts), which still counts as data
        return np.isfinite(f.mean) & ~(f.count == 0)
