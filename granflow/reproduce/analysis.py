"""The comparison stage of `reproduce`: fits, the paper's checks, figures, and the variants that
show what the forward model and the covariance change.

The default fits compare each model with the data as the profiler measured them (layer means)
and with the profile's between-layer covariance. Two variants are fitted beside them on the
same profiles: ``centre`` (the models evaluated at the layer centres, the usual shortcut and
probably the paper's) and ``diagonal`` (layers treated as independent); the report gives how
much each moves every parameter and χ²/dof."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from granflow.comparison import Comparison, compare, finite, jsonable

#: "within a few diameters of the base": the layers the paper's Fig. 1(a) calls the sharp change
NEAR_BASE = 3.0


#: h comes from the exponential fit of n over the dense layers 0.5 ≤ y ≤ 5.5, the convention of
#: the calibration (docs/mn01-calibration.md) and of the issue's LAMMPS table: the measured n(y)
#: is not a single exponential (T rises with y), so h depends on the range, and the report
#: gives the all-layer value beside it
DENSITY_Y_MAX = 5.5
MODEL_SETTINGS = {"navier-stokes": {"density_y_max": DENSITY_Y_MAX},
                  "micropolar": {"density_y_max": DENSITY_Y_MAX}}  # fmt: skip
#: the variants fitted beside the default: what each changes in every model's settings
VARIANTS = {"centre": {"measurement": "centre"}, "diagonal": {"covariance": "diagonal"}}
#: the quantities the variants table compares
VARIANT_QUANTITIES = ("alpha", "beta", "alpha_over_beta", "mu_over_rho0", "domega0", "omega0")


def _models(changes: dict | None = None):
    from granflow.plugin import resolve_plugin_section

    chosen = []
    for name, settings in MODEL_SETTINGS.items():
        cls, cfg = resolve_plugin_section(
            "model", {"kind": name, **settings, **(changes or {})}, source="reproduce",
            prefix=name,
        )  # fmt: skip
        chosen.append((name, cls, cfg))
    return chosen


def variants(ps) -> dict[str, Any]:
    """The micropolar and Navier–Stokes fits (and the density) with each of :data:`VARIANTS`,
    as JSON-able records: {variant: {"density": ..., "models": [...]}}."""
    out = {}
    for name, changes in VARIANTS.items():
        cmp = compare(ps, _models(changes), variants=False, maps=False)
        out[name] = {"density": cmp.density.to_json(), "models": cmp.summary()}
    return out


def _chi2(profiles, curve: np.ndarray, field: str, mask: np.ndarray) -> tuple[float, int]:
    f = profiles.fields[field]
    ok = mask & profiles.valid(field) & np.isfinite(f.stderr) & (f.stderr > 0) & np.isfinite(curve)
    r = (f.mean[ok] - curve[ok]) / f.stderr[ok]
    return float(np.sum(r**2)), int(ok.sum())


def checks(cmp: Comparison) -> dict[str, Any]:
    """The paper's two claims, measured: the micropolar fit follows the sharp change of ω near
    the base better than Navier–Stokes, and ½(∇×v)_z − ω is large near the base."""
    ps = cmp.profiles
    above = ps.y >= 0  # layers centred below y = 0 sit between the base disks
    near = above & (ps.y < NEAR_BASE)
    out: dict[str, Any] = {"near_base_y_max": NEAR_BASE}
    for label in ("navier-stokes", "micropolar"):
        f = cmp.fit(label)
        if f is None:
            continue
        chi2_near, n_near = _chi2(ps, f.result.curves["omega"], "omega", near)
        chi2_all, n_all = _chi2(ps, f.result.curves["omega"], "omega", above)
        out[label] = {
            "omega_chi2_near_base": chi2_near,
            "omega_points_near_base": n_near,
            "omega_chi2": chi2_all,
            "omega_points": n_all,
            "chi2_dof": f.result.chi2_dof,
            "aic": f.aic,
        }
    if "navier-stokes" in out and "micropolar" in out:
        ns, mp = out["navier-stokes"], out["micropolar"]
        out["omega_chi2_ratio_near_base"] = (
            ns["omega_chi2_near_base"] / mp["omega_chi2_near_base"]
            if mp["omega_chi2_near_base"] > 0
            else math.inf
        )
        out["micropolar_better_near_base"] = mp["omega_chi2_near_base"] < ns["omega_chi2_near_base"]
        out["micropolar_lower_aic"] = mp["aic"] < ns["aic"]
    from granflow.figures import spin_deviation_data

    data = spin_deviation_data(ps)  # over the layers y >= 0, as Fig. 1(b) draws it
    if data is not None:
        y, value, err, _ = data
        i0 = 0
        # the paper's Fig. 1(b): large at the base, small a few layers up, large again in
        # the dilute top (few spinning particles); compare the first layer with the
        # smallest deviation among the next layers up to 6σ
        further = (y > y[i0]) & (y < 6.0)
        err0 = float(err[i0])
        out["spin_deviation_first_layer"] = {
            "y": float(y[i0]),
            "value": float(value[i0]),
            "stderr": err0,
            "significance": abs(float(value[i0])) / err0 if err0 > 0 else math.inf,
        }
        if further.any():
            j = int(np.flatnonzero(further)[np.argmin(np.abs(value[further]))])
            out["spin_deviation_smallest_above"] = {
                "y": float(y[j]),
                "value": float(value[j]),
                "stderr": float(err[j]),
            }
            out["spin_deviation_large_near_base"] = bool(
                abs(value[i0]) > 3 * err0 and abs(value[i0]) > 2 * abs(value[j])
            )
    return out


def analyse(profiles_path: Path, figures_dir: Path) -> dict[str, Any]:
    """Fit, store the fits in the profile file, draw, fit the variants, and return a JSON-able
    record."""
    from granflow.density import DensitySettings, fit_density
    from granflow.schema import add_fit, read_profiles

    ps = read_profiles(profiles_path)
    cmp = compare(ps, _models(), variants=True, maps=True, figures_dir=figures_dir)
    add_fit(profiles_path, cmp.density)
    for f in cmp.fits:
        if f.label in ("navier-stokes", "micropolar"):
            add_fit(profiles_path, f.result)
    all_layers = fit_density(ps, DensitySettings())
    record = {
        "density": cmp.density.to_json(),
        "density_all_layers": all_layers.to_json(),
        "density_y_max": DENSITY_Y_MAX,
        "models": cmp.summary(),
        "info": {f.label: finite(jsonable(f.result.info, max_array=64)) for f in cmp.fits},
        "maps": cmp.map_records(),
        "variants": finite(variants(ps)),
        "checks": finite(checks(cmp)),
        "steadiness": finite({k: v for k, v in ps.attrs.items() if k.startswith("stead")}),
        "covariance": (
            {"n_blocks": ps.covariance.n_blocks, "block_length": ps.covariance.block_length}
            if ps.covariance is not None
            else None
        ),
        "n0": finite(cmp.density.parameters.get("n0", (math.nan, math.nan))[0]),
        "figures": sorted(p.name for p in cmp.figures),
        "notes": cmp.notes,
    }
    return record
