"""`granflow compare-models PROFILES [--models navier-stokes,micropolar] [-o DIR]`.

Fits every requested model on the same profiles (and, for micropolar, also with the paper's
kinetic estimates of α and β), prints a table (parameters with errors, χ²/dof, AIC, BIC, a runs
test of the residual signs), and writes the figures (PNG and PDF) and ``comparison.json``.
Options of a model are set with ``--set MODEL.KEY=VALUE`` (e.g. ``micropolar.solver=stable``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import click
import numpy as np

from granflow.commands._common import config_options, console, dry_run_exit, stdout

SHOWN = ("alpha", "beta", "mu_over_rho0", "domega0", "omega0", "u0")


def _resolve(models: list[str], overrides: tuple[str, ...]):
    from granflow.config import apply_overrides, dump_model, resolve_plugin_section
    from granflow.errors import ConfigError

    data = apply_overrides({m: {} for m in models}, overrides, source="--set")
    unknown = sorted(set(data) - set(models))
    if unknown:
        raise ConfigError(
            f"--set names model(s) not compared: {', '.join(unknown)}; compared: "
            f"{', '.join(models)}",
            source="--set",
            key=unknown[0],
        )
    out, resolved = [], {}
    for m in models:
        cls, cfg = resolve_plugin_section("model", {**data[m], "kind": m}, source="--set", prefix=m)
        out.append((m, cls, cfg))
        resolved[m] = {"kind": m, **dump_model(cfg)}
    return out, resolved


def _finite(obj):
    """JSON-safe copy: NaN and inf become null."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _fmt(value: float, err: float) -> str:
    if not math.isfinite(value):
        return "-"
    if not math.isfinite(err):
        return f"{value:.4g} ± ∞"
    return f"{value:.4g} ± {err:.2g}"


@click.command("compare-models")
@click.argument("profiles", type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--models",
    default="navier-stokes,micropolar",
    show_default=True,
    help="Comma-separated model names.",
)
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(path_type=Path, file_okay=False),
    default=None,
    help="Directory for figures and comparison.json (default: <PROFILES stem>_compare/).",
)
@click.option("--no-kinetic", is_flag=True, help="Do not add the micropolar kinetic-estimate fit.")
@config_options
def command(
    profiles: Path,
    models: str,
    output: Path | None,
    no_kinetic: bool,
    overrides: tuple[str, ...],
    dry_run: bool,
) -> None:
    """Fit several models on the same profiles and compare them."""
    from granflow_model_density import DensityConfig, DensityModel
    from rich.table import Table

    from granflow.atomic import atomic_output
    from granflow.errors import ConfigError
    from granflow.figures import Curve, comparison_figures
    from granflow.fitting import information_criteria
    from granflow.schema import read_profiles

    names = [m.strip() for m in models.split(",") if m.strip()]
    if not names:
        raise ConfigError(
            "--models is empty; e.g. --models navier-stokes,micropolar", source="--models"
        )
    if len(set(names)) != len(names):
        raise ConfigError(f"--models names a model twice: {models}", source="--models")
    chosen, resolved = _resolve(names, overrides)
    out_dir = output if output is not None else profiles.with_name(profiles.stem + "_compare")
    if dry_run:
        plan = [f"read profiles from {profiles}", "fit density (h, T)"]
        plan += [f"fit {m}" for m in names]
        if "micropolar" in names and not no_kinetic:
            plan.append("fit micropolar with the kinetic estimates alpha=(n0 sigma^2)^2, beta=1/8")
        plan.append(
            f"write figures spin, spin_deviation, velocity, density (png, pdf) to {out_dir}"
        )
        dry_run_exit(resolved, plan)

    ps = read_profiles(profiles)
    first_cfg = chosen[0][2]
    density = DensityModel().fit(
        ps,
        DensityConfig(
            weights=getattr(first_cfg, "weights", "stderr"),
            y_max=getattr(first_cfg, "density_y_max", None),
        ),
    )
    fits = []  # (label, model instance, config, result)
    for m, cls, cfg in chosen:
        model = cls()
        fits.append((m, model, cfg, model.fit(ps, cfg)))
        if m == "micropolar" and not no_kinetic and getattr(cfg, "parameters", "") == "fitted":
            kcfg = cfg.model_copy(update={"parameters": "kinetic"})
            fits.append(("micropolar (kinetic α, β)", model, kcfg, model.fit(ps, kcfg)))

    table = Table(title=f"model comparison: {profiles}")
    for col in ("model", "free", "χ²/dof", "AIC", "BIC", "runs z (p)"):
        table.add_column(col, justify="right" if col != "model" else "left")
    params = Table(title="parameters (value ± stderr; no error: derived or fixed)")
    params.add_column("parameter")
    summary = []
    for label, _, _, r in fits:
        params.add_column(label, justify="right")
        n = r.info.get("n_data", r.dof + len(r.free))
        aic, bic = information_criteria(r.chi2, len(r.free), n)
        runs = r.info.get("runs_test", {})
        z, p = runs.get("z", math.nan), runs.get("p_value", math.nan)
        table.add_row(
            label,
            str(len(r.free)),
            f"{r.chi2_dof:.3g}",
            f"{aic:.1f}",
            f"{bic:.1f}",
            f"{z:+.2f} ({p:.2g})" if math.isfinite(z) else "-",
        )
        summary.append(
            _finite(
                {
                    **r.to_json(),
                    "label": label,
                    "aic": aic,
                    "bic": bic,
                    "runs_test": dict(runs),
                    "free": list(r.free),
                }
            )
        )
    for k in SHOWN:
        params.add_row(k, *[_fmt(*r.parameters.get(k, (math.nan, math.nan))) for *_, r in fits])
    stdout.print(table)
    stdout.print(params)
    h, dh = density.parameters["h"]
    T, dT = density.parameters["T"]
    stdout.print(
        f"density: h = {h:.4g} ± {dh:.2g}, T = {T:.4g} ± {dT:.2g}, "
        f"chi2/dof = {density.chi2_dof:.3g}"
    )
    best = min(summary, key=lambda s: s["aic"])
    stdout.print(f"lowest AIC: {best['label']}")
    for label, _, _, r in fits:
        for w in r.warnings:
            console.print(f"[yellow]warning ({label}):[/yellow] {w}", markup=True, highlight=False)

    # curves on a fine grid
    y_top = float(np.nanmax(ps.y)) + 0.5
    grid = np.linspace(0.0, y_top, 400)
    styles = {
        "navier-stokes": {"color": "tab:blue", "ls": "-.", "lw": 1.4},
        "micropolar": {"color": "tab:red", "ls": "-", "lw": 1.6},
        "micropolar (kinetic α, β)": {"color": "tab:green", "ls": ":", "lw": 1.6},
    }
    curves, series = [], []
    for label, model, cfg, r in fits:
        values = model.evaluate(r, grid, ps, cfg)
        curves.append(
            Curve(
                f"{label} (χ²/dof {r.chi2_dof:.3g})", grid, values, styles.get(label, {"lw": 1.2})
            )
        )
        if label == "micropolar":
            for K in range(1, 6):
                kcfg = cfg.model_copy(update={"series_order": K, "solver": "series"})
                try:
                    sv = model.evaluate(r, grid, ps, kcfg)
                except Exception as exc:  # the finite series is an illustration only
                    console.print(f"series K={K} not drawn: {exc}", highlight=False)
                    continue
                shade = 0.75 - 0.13 * K
                series.append(
                    Curve(
                        f"series K={K}" if K in (1, 5) else "",
                        grid,
                        {"omega": sv["omega"]},
                        {"color": (1.0, shade, shade), "ls": "--", "lw": 1.0},
                    )
                )
    dens_curve = Curve(
        f"n0 exp(-y/h), h = {h:.3g}",
        grid,
        DensityModel().evaluate(density, grid, ps, DensityConfig()),
        {"color": "tab:purple", "lw": 1.4},
    )
    for s in series:
        if not s.label:
            s.label = "_nolegend_"
    paths = comparison_figures(ps, curves, series, dens_curve, out_dir)
    with atomic_output(out_dir / "comparison.json") as tmp:
        tmp.write_text(
            json.dumps(
                {"profiles": str(profiles), "density": density.to_json(), "models": summary},
                indent=1,
                allow_nan=False,
            )
            + "\n"
        )
    console.print(f"wrote {len(paths)} figures and comparison.json to {out_dir}", highlight=False)
