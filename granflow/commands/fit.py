"""`granflow fit PROFILES --model NAME [--json]`: fit a continuum model to layer profiles.

The density fit runs first (h, T̄, core: ``granflow.density``) and the flow model takes h from
it; both are fitted as the profiler measured the data, with the profile's between-layer
covariance. Model options are set with ``--set model.KEY=VALUE`` (e.g. ``model.solver=stable``,
``model.boundary=couple-stress-free``, ``model.weights=none``); ``--y-min``/``--y-max`` set the
fitted range and ``--sin-theta`` the inclination (required for a CSV file without it). Results
are stored in the profile file's ``/fits/<model>`` group (HDF5 inputs) unless ``--no-store``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import click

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


def _limits_text(result, name: str) -> str:
    detail = result.info.get("parameter_details", {}).get(name, {})
    lo, hi = detail.get("lower_95"), detail.get("upper_95")
    if "lower_95" not in detail and "upper_95" not in detail:
        return ""
    parts = ([f"> {lo:.3g}"] if lo is not None else []) + (
        [f"< {hi:.3g}"] if hi is not None else []
    )
    return " and ".join(parts) if parts else "none"


def parameter_table(result, title: str | None = None):
    """A rich table of one fit's parameters: value, error (scaled by √(χ²/dof) where the fit
    is rejected, the unscaled one beside it), status, profile-likelihood limits, free mark."""
    from rich.table import Table

    details = result.info.get("parameter_details", {})
    scale = result.info.get("uncertainty", {}).get("error_scale", 1.0) or 1.0
    limits = {n: _limits_text(result, n) for n in result.parameters}
    table = Table(title=title or f"{result.model} fit", show_lines=False)
    table.add_column("parameter")
    table.add_column("value", justify="right")
    table.add_column("stderr" if scale == 1.0 else f"stderr (×{scale:.3g})", justify="right")
    if scale != 1.0:
        table.add_column("unscaled", justify="right")
    table.add_column("status")
    if any(limits.values()):
        table.add_column("95 % limits (profile)", justify="right")
    table.add_column("")
    for name, (value, err) in result.parameters.items():
        row = [name, f"{value:.6g}", f"{err:.3g}"]
        if scale != 1.0:
            raw = details.get(name, {}).get("stderr_unscaled")
            row.append("" if raw is None else f"{raw:.3g}")
        row.append(result.status(name))
        if any(limits.values()):
            row.append(limits[name])
        row.append("free" if name in result.free else "")
        table.add_row(*row)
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
            text = f"{c:+.3f}" if math.isfinite(c) else "-"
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


def profile_options(func):
    """``--sin-theta``, ``--y-min`` and ``--y-max`` for the commands that fit profiles."""
    func = click.option(
        "--y-max", type=float, default=None, help="Fit only layers with y <= Y_MAX (sigma)."
    )(func)
    func = click.option(
        "--y-min",
        type=float,
        default=None,
        help="Fit only layers with y >= Y_MIN (sigma; default 0: the flow models are defined "
        "above the profile origin).",
    )(func)
    func = click.option(
        "--sin-theta",
        type=float,
        default=None,
        help="Sine of the inclination; overrides the file's (required for a CSV file without "
        "a '# sin_theta' line).",
    )(func)
    return func


def range_settings(y_min: float | None, y_max: float | None) -> dict[str, float]:
    out = {}
    if y_min is not None:
        out["y_min"] = y_min
    if y_max is not None:
        out["y_max"] = y_max
    return out


def read_for_fit(path: Path, sin_theta: float | None):
    """The profiles, with ``--sin-theta`` applied (checked: 0 < sin theta < 1)."""
    from granflow.errors import ConfigError
    from granflow.schema import read_profiles

    if sin_theta is not None and not 0 < sin_theta < 1:
        raise ConfigError(
            f"{sin_theta!r} is not the sine of a slope; give 0 < sin(theta) < 1",
            source="--sin-theta",
        )
    return read_profiles(path, scene_overrides={"sin_theta": sin_theta})


def as_input_error(path: Path):
    """A context manager that turns a fit's :class:`DataError` into an error naming ``path``."""
    import contextlib

    from granflow.errors import InputFileError
    from granflow.fitting import DataError

    @contextlib.contextmanager
    def guard():
        try:
            yield
        except DataError as exc:
            raise InputFileError(path, str(exc)) from None

    return guard()


@click.command("fit")
@click.argument("profiles", type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--model", "model_name", required=True, help="density, navier-stokes, micropolar, ..."
)
@click.option("--json", "as_json", is_flag=True, help="Print exactly one JSON object on stdout.")
@click.option(
    "--parameters",
    type=click.Choice(["fitted", "kinetic", "measured"]),
    default=None,
    help="micropolar: fit alpha, beta (default), use the paper's kinetic estimates "
    "alpha = (n0 sigma^2)^2, beta = 1/8, or the alpha(0), beta measured from the profiles' "
    "stress and couple stress (docs/profiles.md).",
)
@click.option("--no-store", is_flag=True, help="Do not write the fit into the profile file.")
@profile_options
@config_options
def command(
    profiles: Path,
    model_name: str,
    as_json: bool,
    parameters: str | None,
    no_store: bool,
    sin_theta: float | None,
    y_min: float | None,
    y_max: float | None,
    overrides: tuple[str, ...],
    dry_run: bool,
) -> None:
    """Fit a continuum model to layer profiles (density first, then the flow model)."""
    from granflow.atomic import check_output_file
    from granflow.comparison import density_for, fit_with_density
    from granflow.config import to_toml
    from granflow.errors import ConfigError
    from granflow.schema import is_hdf5

    extra: dict[str, Any] = range_settings(y_min, y_max)
    if parameters is not None:
        extra["parameters"] = parameters
    cls, cfg, resolved = resolve_model(model_name, overrides, extra=extra)
    if parameters is not None and "parameters" not in type(cfg).model_fields:
        raise ConfigError(
            f"model {model_name!r} has no alpha, beta to fix (--parameters applies to micropolar)",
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
    ps = read_for_fit(profiles, sin_theta)
    model = cls()
    with as_input_error(profiles):
        # the density fit the flow models take h from, fitted once and stored beside them (a
        # third-party model of, say, u alone may be fitted to profiles without a density)
        density = None
        if model_name != "density" and "n" in ps.fields:
            density = density_for(ps, cfg)
        result = fit_with_density(model, ps, cfg, density)
    from granflow.provenance import collect

    result.info["provenance"] = collect(config_toml=to_toml(resolved), plugins=[cls])
    to_store = [result] if density is None else [density, result]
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
        unc = result.info.get("uncertainty", {})
        if unc.get("note"):
            stdout.print(f"errors: {unc['note']}")
        if "solver" in result.info:
            stdout.print(f"solver: {result.info['solver']} ({result.info['solver_reason']})")
        per_field = result.info.get("field_chi2") or {}
        if per_field:
            parts = [f"{k}: chi2 = {v['chi2']:.4g} over {v['points']} layers"
                     for k, v in per_field.items()]  # fmt: skip
            stdout.print("per field, layers independent: " + "; ".join(parts))
    for w in result.warnings:
        console.print(f"[yellow]warning:[/yellow] {w}", markup=True, highlight=False)
    if not no_store:
        if stored:
            console.print(f"stored in {profiles} /fits/{model_name}", highlight=False)
        else:
            console.print(f"not stored: {profiles} is not an HDF5 profile file", highlight=False)
