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

from granflow.atomic import check_output_dir
from granflow.commands._common import config_options, console, dry_run_exit, stdout
from granflow.comparison import SHOWN


def _resolve(models: list[str], overrides: tuple[str, ...]):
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
        cls, cfg = resolve_plugin_section("model", {**data[m], "kind": m}, source="--set", prefix=m)
        out.append((m, cls, cfg))
        resolved[m] = {"kind": m, **dump_model(cfg)}
    return out, resolved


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
    type=click.Path(path_type=Path),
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
    from rich.table import Table

    from granflow.atomic import atomic_output
    from granflow.comparison import compare
    from granflow.errors import ConfigError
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
    check_output_dir(out_dir)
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
    cmp = compare(ps, chosen, kinetic=not no_kinetic, figures_dir=out_dir)
    table = Table(title=f"model comparison: {profiles}")
    for col in ("model", "free", "χ²/dof", "AIC", "BIC", "runs z (p)"):
        table.add_column(col, justify="right" if col != "model" else "left")
    params = Table(title="parameters (value ± stderr; no error: derived or fixed)")
    params.add_column("parameter")
    for f in cmp.fits:
        r = f.result
        params.add_column(f.label, justify="right")
        runs = r.info.get("runs_test", {})
        z, p = runs.get("z", math.nan), runs.get("p_value", math.nan)
        table.add_row(
            f.label,
            str(len(r.free)),
            f"{r.chi2_dof:.3g}",
            f"{f.aic:.1f}",
            f"{f.bic:.1f}",
            f"{z:+.2f} ({p:.2g})" if math.isfinite(z) else "-",
        )
    for k in SHOWN:
        params.add_row(
            k, *[_fmt(*f.result.parameters.get(k, (math.nan, math.nan))) for f in cmp.fits]
        )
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
                },
                indent=1,
                allow_nan=False,
            )
            + "\n"
        )
    console.print(
        f"wrote {len(cmp.figures)} figures and comparison.json to {out_dir}", highlight=False
    )
