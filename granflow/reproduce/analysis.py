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


def reproduction_models(changes: dict | None = None):
    """The reproduction's models as ``compare`` takes them, ``(name, plugin class, config)``:
    :data:`MODEL_SETTINGS`, with ``changes`` applied to every model's settings."""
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
    as JSON-able records: {variant: {"density": ..., "models": [...]}}, or {variant:
    {"error": why}} for a variant whose fits failed (FitError; the default fits stand)."""
    from granflow.errors import FitError

    out = {}
    for name, changes in VARIANTS.items():
        try:
            cmp = compare(ps, reproduction_models(changes), variants=False, maps=False)
        except FitError as exc:  # a variant is context: the report says why it is missing
            out[name] = {"error": str(exc)}
            continue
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


#: the measured and the fitted α/β agree when they differ by less than this many σ
AGREE_SIGMA = 2.0


def _free_ratio(cmp: Comparison) -> dict[str, tuple[float, float]]:
    mp = cmp.fit("micropolar")
    if mp is None:
        return {}
    p = mp.result.parameters
    return {k: p[k] for k in ("alpha", "beta", "alpha_over_beta") if k in p}


def _fitted_limits(cmp: Comparison, name: str) -> tuple[float, float] | None:
    """The micropolar fit's profile-likelihood 95 % range of ``name`` (a missing side is
    infinite), where the fit computed one (a parameter it did not determine), else None."""
    mp = cmp.fit("micropolar")
    detail = mp.result.info.get("parameter_details", {}).get(name, {}) if mp else {}
    if "lower_95" not in detail and "upper_95" not in detail:
        return None
    lo, hi = detail.get("lower_95"), detail.get("upper_95")
    return (-math.inf if lo is None else float(lo), math.inf if hi is None else float(hi))


def ratio_verdict(
    measured: tuple[float, float],
    fitted: tuple[float, float],
    limits: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """Does the measured α/β (value, stderr) agree with the fit's? With a fitted stderr: the
    difference in combined standard errors, agreement within AGREE_SIGMA. Without one (the
    fit did not determine the ratio) but with its profile-likelihood 95 % range ``limits``:
    how many of the measurement's standard errors it lies outside that range (0 inside),
    agreement within AGREE_SIGMA. Otherwise no verdict (``agree`` None)."""
    r_m, e_m = measured
    r_f, e_f = fitted
    out: dict[str, Any] = {
        "measured_alpha_over_beta": [r_m, e_m], "fitted_alpha_over_beta": [r_f, e_f],
        "agree_within_sigma": AGREE_SIGMA, "difference_sigma": math.nan, "agree": None,
    }  # fmt: skip
    if np.isfinite(r_m * r_f * e_m * e_f):
        z = (r_m - r_f) / math.hypot(e_m, e_f)
        out.update(difference_sigma=z, agree=bool(abs(z) < AGREE_SIGMA))
    elif limits is not None and np.isfinite(r_m) and e_m > 0 and np.isfinite(e_m):
        lo, hi = limits
        if r_m < lo:
            side, gap = "below", (lo - r_m) / e_m
        elif r_m > hi:
            side, gap = "above", (r_m - hi) / e_m
        else:
            side, gap = "inside", 0.0
        out.update(
            fitted_limits_95=[lo, hi], outside_sigma=gap, side=side, agree=bool(gap < AGREE_SIGMA)
        )
    return out


def _measured_fit(ps, cmp: Comparison) -> dict[str, Any]:
    """The micropolar model with α, β held at the measured values: how well it describes u, ω."""
    from granflow.comparison import fit_with_density
    from granflow.errors import GranflowError
    from granflow.plugin import resolve_plugin_section

    cls, cfg = resolve_plugin_section(
        "model", {"kind": "micropolar", **MODEL_SETTINGS["micropolar"], "parameters": "measured"},
        source="reproduce", prefix="micropolar",
    )  # fmt: skip
    try:
        fit = fit_with_density(cls(), ps, cfg, cmp.density)
    except GranflowError as exc:
        return {"error": str(exc)}
    return finite(
        {
            "chi2_dof": fit.chi2_dof,
            "dof": fit.dof,
            "field_chi2": fit.info["field_chi2"],
            "parameters": fit.to_json()["parameters"],
            "warnings": fit.warnings,
        }
    )


def constitutive(
    ps, cmp: Comparison, figures_dir: Path, frame=None, store: Path | None = None
) -> dict[str, Any]:
    """The constitutive law measured from the stress profiles (docs/profiles.md): the balances
    in the dense layers, μ, μ_r, μ_B, α(y), β(y), the constants α(0), β, α/β beside the fit's
    and the paper's, the verdict on α/β, the prediction with the measured α, β; and the
    figures (with the picture of the flow when ``frame`` is given). The coefficients are
    stored in the profile file ``store`` where given (docs/schema.md, ``constitutive``)."""
    from granflow import paper
    from granflow.constitutive import balances, dense_layers, has_stress, measure
    from granflow.reproduce.figures import draw_all

    fitted = _free_ratio(cmp)
    record: dict[str, Any] = {"available": has_stress(ps)}
    paper_values = {"alpha": paper.ALPHA, "beta": paper.BETA}
    if not record["available"]:
        record["note"] = (
            "the profiles have no contact parts of the stress (the run was made without "
            "[profile] contact_stress = true, or by an engine without that capability): only "
            "the kinetic parts are known, and no constitutive coefficient can be measured"
        )
        figures = draw_all(ps, None, None, paper_values, frame, figures_dir)
        record["figures"] = sorted(p.name for p in figures if p.suffix == ".png")
        return record
    h = cmp.density.parameters["h"][0]
    coef = measure(ps, h=h)
    if store is not None:
        from granflow.schema import add_constitutive

        add_constitutive(store, coef)
    dense = dense_layers(ps)
    found = balances(ps)
    record["dense_y"] = [float(v) for v in ps.y[dense]]
    record["balances"] = {k: b.to_json(dense) for k, b in found.items()}
    record["balance_worst"] = {
        k: finite(float(np.nanmax(b.relative[dense]))) if dense.any() else None
        for k, b in found.items() if k != "spin"
    }  # fmt: skip
    record["coefficients"] = coef.to_json()
    record["fitted"] = {k: list(v) for k, v in fitted.items()}
    record["paper"] = {**paper_values, "alpha_over_beta": paper.ALPHA_OVER_BETA}
    record["verdict"] = finite(ratio_verdict(
        coef.summary["alpha_over_beta"], fitted.get("alpha_over_beta", (math.nan, math.nan)),
        _fitted_limits(cmp, "alpha_over_beta"),
    ))  # fmt: skip
    record["measured_fit"] = _measured_fit(ps, cmp)
    mp = cmp.fit("micropolar")
    if mp is not None:
        record["fitted_field_chi2"] = finite(mp.result.info.get("field_chi2", {}))
        record["fitted_chi2_dof"] = finite(mp.result.chi2_dof)
    figures = draw_all(ps, coef, fitted, paper_values, frame, figures_dir)
    record["figures"] = sorted(p.name for p in figures if p.suffix == ".png")
    return finite(record)


def analyse(profiles_path: Path, figures_dir: Path, frame=None) -> dict[str, Any]:
    """Fit, store the fits in the profile file, draw, fit the variants, and return a JSON-able
    record. ``frame``: a state of the run for the picture of the flow. The figures are written
    by a second process while the fits go on (granflow.background_figures), the variants'
    fits last, so that it has the time to finish."""
    from granflow.background_figures import background_figures
    from granflow.density import DensitySettings, fit_density
    from granflow.schema import add_fit, read_profiles

    ps = read_profiles(profiles_path)
    with background_figures():
        cmp = compare(ps, reproduction_models(), variants=True, maps=True, figures_dir=figures_dir)
        add_fit(profiles_path, cmp.density)
        for f in cmp.fits:
            if f.label in ("navier-stokes", "micropolar"):
                add_fit(profiles_path, f.result)
        measured = constitutive(ps, cmp, figures_dir, frame, store=profiles_path)
        variant_fits = variants(ps)
        all_layers = fit_density(ps, DensitySettings())
    record = {
        "density": cmp.density.to_json(),
        "density_all_layers": all_layers.to_json(),
        "density_y_max": DENSITY_Y_MAX,
        "models": cmp.summary(),
        "info": {f.label: finite(jsonable(f.result.info, max_array=64)) for f in cmp.fits},
        "maps": cmp.map_records(),
        "variants": finite(variant_fits),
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
        "constitutive": measured,
    }
    return record
