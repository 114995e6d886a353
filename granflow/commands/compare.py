"""`granflow compare-models PROFILES [--models navier-stokes,micropolar] [-o DIR]`.

Fits the density once and every requested model on the same profiles with it (plus the
variants a model adds, e.g. the micropolar fit with the paper's kinetic estimates of α and β),
prints a table (χ²/dof, AIC, BIC, a runs test of the residual signs) and the parameters with
their errors and statuses, and writes the figures (PNG and PDF, the α–β χ² map among them) and
``comparison.json``. Options of a model are set with ``--set MODEL.KEY=VALUE`` (e.g.
``micropolar.solver=stable``); ``--y-min``/``--y-max`` set every model's fitted range and
``--sin-theta`` the inclination.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from granflow.atomic import check_output_dir
from granflow.commands._common import config_options, console, dry_run_exit, stdout
from granflow.commands.fit import as_input_error, profile_options, range_settings, read_for_fit


def _resolve(models: list[str], overrides: tuple[str, ...], extra: dict | None = None):
    from granflow.config import apply_overrides, dump_model
    from granflow.errors import ConfigError
    from granflow.plugin import resolve_plugin_section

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
        body = {**data[m], **(extra or {}), "kind": m}
        cls, cfg = resolve_plugin_section("model", body, source="--set", prefix=m)
        out.append((m, cls, cfg))
        resolved[m] = {"kind": m, **dump_model(cfg)}
    return out, resolved


def _fmt(result, name: str) -> str:
    """value ± error, with the status where the number is not a measurement."""
    if name not in result.parameters:
        return ""
    value, err = result.parameters[name]
    status = result.status(name)
    if not math.isfinite(value):
        return "-"
    text = f"{value:.4g}" + (f" ± {err:.2g}" if math.isfinite(err) else " ± ∞")
    if status == "fixed":
        return f"{value:.4g} (fixed)"
    if status != "determined":
        detail = result.info.get("parameter_details", {}).get(name, {})
        hi, lo = detail.get("upper_95"), detail.get("lower_95")
        limit = f", < {hi:.3g}" if hi is not None else (f", > {lo:.3g}" if lo is not None else "")
        text += f" ({status}{limit})"
    return text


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
    type=click.Path(path_type=Path),
    default=None,
    help="Directory for figures and comparison.json (default: <PROFILES stem>_compare/).",
)
@click.option(
    "--no-kinetic",
    is_flag=True,
    help="Do not add the models' comparison variants (micropolar: the kinetic estimates).",
)
@click.option("--no-map", is_flag=True, help="Do not compute the models' chi2 maps.")
@profile_options
@config_options
def command(
    profiles: Path,
    models: str,
    output: Path | None,
    no_kinetic: bool,
    no_map: bool,
    sin_theta: float | None,
    y_min: float | None,
    y_max: float | None,
    overrides: tuple[str, ...],
    dry_run: bool,
) -> None:
    """Fit several models on the same profiles and compare them."""
    from rich.table import Table

    from granflow.atomic import atomic_output
    from granflow.background_figures import background_figures
    from granflow.comparison import compare
    from granflow.errors import ConfigError

    names = [m.strip() for m in models.split(",") if m.strip()]
    if not names:
        raise ConfigError(
            "--models is empty; e.g. --models navier-stokes,micropolar", source="--models"
        )
    if len(set(names)) != len(names):
        raise ConfigError(f"--models names a model twice: {models}", source="--models")
    chosen, resolved = _resolve(names, overrides, range_settings(y_min, y_max))
    out_dir = output if output is not None else profiles.with_name(profiles.stem + "_compare")
    check_output_dir(out_dir)
    if dry_run:
        plan = [f"read profiles from {profiles}", "fit density (h, T) once, for every model"]
        plan += [f"fit {m}" for m in names]
        if not no_kinetic:
            plan.append("fit the models' comparison variants (micropolar: kinetic estimates)")
        if not no_map:
            plan.append("chi2 maps of the models that have one (micropolar: alpha x beta)")
        plan.append(
            f"write figures spin, spin_deviation, velocity, density, maps (png, pdf) to {out_dir}"
        )
        dry_run_exit(resolved, plan)

    ps = read_for_fit(profiles, sin_theta)
    with as_input_error(profiles), background_figures():  # figures written while maps are fitted
        cmp = compare(ps, chosen, variants=not no_kinetic, maps=not no_map, figures_dir=out_dir)
    table = Table(title=f"model comparison: {profiles}")
    for col in ("model", "free", "χ²/dof", "p", "error scale", "AIC", "BIC", "runs z (p)"):
        table.add_column(col, justify="right" if col != "model" else "left")
    params = Table(
        title="parameters (value ± stderr, scaled by the error scale where a fit is rejected; "
        "a status where the number is not a measurement)"
    )
    params.add_column("parameter")
    for f in cmp.fits:
        r = f.result
        params.add_column(f.label, justify="right")
        runs = r.info.get("runs_test", {})
        z, p = runs.get("z", math.nan), runs.get("p_value", math.nan)
        unc = r.info.get("uncertainty", {})
        table.add_row(
            f.label,
            str(len(r.free)),
            f"{r.chi2_dof:.3g}",
            f"{unc.get('p_value', math.nan):.2g}",
            f"{unc.get('error_scale', 1.0):.3g}",
            f"{f.aic:.1f}",
            f"{f.bic:.1f}",
            f"{z:+.2f} ({p:.2g})" if math.isfinite(z) else "-",
        )
    for k in cmp.shown_parameters():
        params.add_row(k, *[_fmt(f.result, k) for f in cmp.fits])
    stdout.print(table)
    stdout.print(params)
    h, dh = cmp.density.parameters["h"]
    T, dT = cmp.density.parameters["T"]
    stdout.print(
        f"density: h = {h:.4g} ± {dh:.2g}, T = {T:.4g} ± {dT:.2g}, "
        f"chi2/dof = {cmp.density.chi2_dof:.3g}"
    )
    stdout.print(f"lowest AIC: {cmp.best.label}")
    for f in cmp.fits:
        for w in f.result.warnings:
            console.print(
                f"[yellow]warning ({f.label}):[/yellow] {w}", markup=True, highlight=False
            )
    for note in cmp.notes:
        console.print(note, highlight=False)
    with atomic_output(out_dir / "comparison.json") as tmp:
        tmp.write_text(
            json.dumps(
                {
                    "profiles": str(profiles),
                    "density": cmp.density.to_json(),
                    "models": cmp.summary(),
                    "maps": cmp.map_records(),
                    "notes": cmp.notes,
                },
                indent=1,
                allow_nan=False,
            )
            + "\n"
        )
    console.print(
        f"wrote {len(cmp.figures)} figures and comparison.json to {out_dir}", highlight=False
    )
