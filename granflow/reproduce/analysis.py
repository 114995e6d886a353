"""The comparison stage of `reproduce`: fits, the paper's checks, figures."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from granflow.comparison import Comparison, compare, finite

#: "within a few diameters of the base": the layers the paper's Fig. 1(a) calls the sharp change
NEAR_BASE = 3.0


#: h comes from the exponential fit of n over the dense layers 0.5 ≤ y ≤ 5.5, the convention of
#: the calibration (docs/mn01-calibration.md) and of the issue's LAMMPS table: the measured n(y)
#: is not a single exponential (T rises with y), so h depends on the range, and the report
#: gives the all-layer value beside it
DENSITY_Y_MAX = 5.5
MODEL_SETTINGS = {"navier-stokes": {"density_y_max": DENSITY_Y_MAX},
                  "micropolar": {"density_y_max": DENSITY_Y_MAX}}  # fmt: skip


def _models():
    from granflow.plugin import resolve_plugin_section

    chosen = []
    for name, settings in MODEL_SETTINGS.items():
        cls, cfg = resolve_plugin_section(
            "model", {"kind": name, **settings}, source="reproduce", prefix=name
        )
        chosen.append((name, cls, cfg))
    return chosen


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
    if "spin_deviation" in ps.fields:
        sd = ps.fields["spin_deviation"]
        ok = ps.valid("spin_deviation") & above
        if ok.any():
            i0 = int(np.flatnonzero(ok)[0])
            # the paper's Fig. 1(b): large at the base, small a few layers up, large again in
            # the dilute top (few spinning particles); compare the first layer with the
            # smallest deviation among the next layers up to 6σ
            above_first = ok & (ps.y > ps.y[i0]) & (ps.y < 6.0)
            err0 = float(sd.stderr[i0])
            out["spin_deviation_first_layer"] = {
                "y": float(ps.y[i0]),
                "value": float(sd.mean[i0]),
                "stderr": err0,
                "significance": abs(float(sd.mean[i0])) / err0 if err0 > 0 else math.inf,
            }
            if above_first.any():
                j = int(np.flatnonzero(above_first)[np.argmin(np.abs(sd.mean[above_first]))])
                out["spin_deviation_smallest_above"] = {
                    "y": float(ps.y[j]),
                    "value": float(sd.mean[j]),
                    "stderr": float(sd.stderr[j]),
                }
                out["spin_deviation_large_near_base"] = bool(
                    abs(sd.mean[i0]) > 3 * err0 and abs(sd.mean[i0]) > 2 * abs(sd.mean[j])
                )
    return out


def analyse(profiles_path: Path, figures_dir: Path) -> dict[str, Any]:
    """Fit, store the fits in the profile file, draw, and return a JSON-able record."""
    from granflow.schema import add_fit, read_profiles

    ps = read_profiles(profiles_path)
    cmp = compare(ps, _models(), kinetic=True, figures_dir=figures_dir)
    add_fit(profiles_path, cmp.density)
    for f in cmp.fits:
        if f.label in ("navier-stokes", "micropolar"):
            add_fit(profiles_path, f.result)
    from granflow_model_density import DensityConfig, DensityModel

    all_layers = DensityModel().fit(ps, DensityConfig())
    record = {
        "density": cmp.density.to_json(),
        "density_all_layers": all_layers.to_json(),
        "density_y_max": DENSITY_Y_MAX,
        "models": cmp.summary(),
        "info": {f.label: finite(_jsonable(f.result.info)) for f in cmp.fits},
        "checks": finite(checks(cmp)),
        "steadiness": finite({k: v for k, v in ps.attrs.items() if k.startswith("stead")}),
        "n0": finite(cmp.density.parameters.get("n0", (math.nan, math.nan))[0]),
        "figures": sorted(p.name for p in cmp.figures),
        "notes": cmp.notes,
    }
    return record


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist() if obj.size <= 64 else f"array{obj.shape}"
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)
