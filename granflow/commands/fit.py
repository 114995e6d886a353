"""`granflow fit PROFILES --model NAME [--json]`: fit a continuum model to layer profiles.

The density fit runs first (h, T̄); a flow model then fits its free parameters by weighted least
squares. Model options are set with ``--set model.KEY=VALUE`` (e.g. ``model.solver=stable``,
``model.boundary=couple-stress-free``, ``model.weights=none``). Results are stored in the profile
file's ``/fits/<model>`` group (HDF5 inputs) unless ``--no-store``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click
import numpy as np

from granflow.commands._common import config_options, console, dry_run_exit, stdout


def resolve_model(
    name: str, overrides: tuple[str, ...], *, section: str = "model", extra: dict | None = None
):
    """(model class, validated config, resolved dict) for ``--model NAME --set section.k=v``."""
    from granflow import plugin as registry
    from granflow.config import apply_overrides, dump_model
    from granflow.errors import ConfigError, PluginNotFoundError
    from granflow.plugin import resolve_plugin_section

    try:
        registry.get("model", name)
    except PluginNotFoundError as exc:
        raise ConfigError(str(exc), source="--model") from None
    data = apply_overrides({section: {"kind": name}}, overrides, source="--set")
    unknown = sorted(set(data) - {section})
    if unknown:
        raise ConfigError(
            f"unknown section(s) {', '.join(unknown)}; model options are set as "
            f"--set {section}.KEY=VALUE",
            source="--set",
            key=unknown[0],
        )
    body = dict(data[section])
    body.update(extra or {})
    body["kind"] = name
    cls, cfg = resolve_plugin_section("model", body, source="--set", prefix=section)
    resolved = {section: {"kind": name, **dump_model(cfg)}}
    return cls, cfg, resolved


def parameter_table(result, title: str | None = None):
    """A rich table of one fit's parameters (free ones marked)."""
    from rich.table import Table

    table = Table(title=title or f"{result.model} fit", show_lines=False)
    table.add_column("parameter")
    table.add_column("value", justify="right")
    table.add_column("stderr", justify="right")
    table.add_column("")
    for name, (value, err) in result.parameters.items():
        mark = "free" if name in result.free else ""
        table.add_row(name, f"{value:.6g}", f"{err:.3g}", mark)
    return table


def correlation_table(result):
    """The correlation matrix of the free parameters (None when fewer than two)."""
    from rich.table import Table

    names = list(result.free)
    if len(names) < 2:
        return None
    corr = result.correlation
    table = Table(title="correlation of the free parameters")
    table.add_column("")
    for n in names:
        table.add_column(n, justify="right")
    for i, n in enumerate(names):
        cells = []
        for j in range(len(names)):
            c = corr[i, j]
            text = f"{c:+.3f}" if np.isfinite(c) else "-"
            cells.append(f"[bold]{text}[/bold]" if i != j and abs(c) >= 0.95 else text)
        table.add_row(n, *cells)
    return table


def store_fits(path: Path, results) -> bool:
    from granflow.schema import add_fit, is_hdf5

    if not is_hdf5(path):
        return False
    for r in results:
        add_fit(path, r)
    return True


@click.command("fit")
@click.argument("profiles", type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--model", "model_name", required=True, help="density, navier-stokes, micropolar, ..."
)
@click.option("--json", "as_json", is_flag=True, help="Print exactly one JSON object on stdout.")
@click.option(
    "--parameters",
    type=click.Choice(["fitted", "kinetic"]),
    default=None,
    help="micropolar: fit alpha, beta (default) or use the paper's kinetic estimates "
    "alpha = (n0 sigma^2)^2, beta = 1/8.",
)
@click.option("--no-store", is_flag=True, help="Do not write the fit into the profile file.")
@config_options
def command(
    profiles: Path,
    model_name: str,
    as_json: bool,
    parameters: str | None,
    no_store: bool,
    overrides: tuple[str, ...],
    dry_run: bool,
) -> None:
    """Fit a continuum model to layer profiles (density first, then the flow model)."""
    from granflow.atomic import check_output_file
    from granflow.config import to_toml
    from granflow.errors import ConfigError
    from granflow.schema import is_hdf5, read_profiles

    extra: dict[str, Any] = {}
    if parameters is not None:
        extra["parameters"] = parameters
    cls, cfg, resolved = resolve_model(model_name, overrides, extra=extra)
    if parameters is not None and "parameters" not in type(cfg).model_fields:
        raise ConfigError(
            f"model {model_name!r} has no kinetic-theory estimates (--parameters applies to "
            "micropolar)",
            source="--parameters",
        )
    if not no_store and is_hdf5(profiles):
        check_output_file(profiles)  # the fit is stored in it: copy, modify, rename
    if dry_run:
        plan = [f"read profiles from {profiles}"]
        if model_name != "density":
            plan.append("fit density n = n0 exp(-y/h): h, T = m g cos(theta) h")
        plan.append(f"fit {model_name} by weighted least squares")
        plan.append(
            "store the fit(s) in the file's /fits group" if not no_store else "do not store"
        )
        dry_run_exit(resolved, plan)
    ps = read_profiles(profiles)
    result = cls().fit(ps, cfg)
    from granflow.provenance import collect

    result.info["provenance"] = collect(config_toml=to_toml(resolved), plugins=[cls])
    to_store = [result]
    # the density fit the flow models start from is stored beside them (a third-party model
    # of, say, u alone may be fitted to profiles without a density)
    if model_name != "density" and "n" in ps.fields:
        from granflow_model_density import DensityConfig, DensityModel

        weights = getattr(cfg, "weights", "stderr")
        y_max = getattr(cfg, "density_y_max", None)
        to_store.insert(0, DensityModel().fit(ps, DensityConfig(weights=weights, y_max=y_max)))
    stored = False if no_store else store_fits(profiles, to_store)
    if as_json:
        click.echo(json.dumps(result.to_json(), allow_nan=False))
    else:
        stdout.print(parameter_table(result, f"{model_name} fit of {profiles}"))
        corr = correlation_table(result)
        if corr is not None:
            stdout.print(corr)
        stdout.print(
            f"chi2/dof = {result.chi2_dof:.4g} (chi2 = {result.chi2:.4g}, dof = {result.dof})"
        )
        if "solver" in result.info:
            stdout.print(f"solver: {result.info['solver']} ({result.info['solver_reason']})")
    for w in result.warnings:
        console.print(f"[yellow]warning:[/yellow] {w}", markup=True, highlight=False)
    if not no_store:
        if stored:
            console.print(f"stored in {profiles} /fits/{model_name}", highlight=False)
        else:
            console.print(f"not stored: {profiles} is not an HDF5 profile file", highlight=False)
