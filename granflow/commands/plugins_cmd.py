"""`granflow plugins`: what is installed, from which package, with which capabilities."""

from __future__ import annotations

import json

import click

from granflow.commands._common import stdout


@click.command("plugins")
@click.option("--json", "as_json", is_flag=True, help="Print the list as JSON.")
@click.option(
    "--kind",
    type=click.Choice(["engine", "reader", "model", "bench_knobs"]),
    help="Only plugins of this kind.",
)
def command(as_json: bool, kind: str | None) -> None:
    """List every engine, reader, model and bench-knob plugin with its package, version and
    capabilities."""
    import warnings

    from granflow.plugin import plugin_infos

    with warnings.catch_warnings(record=True):  # broken plugins are shown in the table instead
        warnings.simplefilter("always")
        infos = plugin_infos(kind)
    if as_json:
        click.echo(
            json.dumps(
                [
                    {
                        "kind": i.kind,
                        "name": i.name,
                        "package": i.package,
                        "version": i.version,
                        "entry_point": i.value,
                        "capabilities": list(i.capabilities),
                        "description": i.description,
                        "error": i.error,
                    }
                    for i in infos
                ],
                indent=2,
            )
        )
        return
    from rich.markup import escape
    from rich.table import Table

    table = Table(title="granflow plugins")
    for col in ("kind", "name", "package", "version", "capabilities", "description"):
        table.add_column(col, overflow="fold")
    for i in infos:
        desc = f"[red]failed to load: {escape(i.error)}[/red]" if i.error else escape(i.description)
        table.add_row(i.kind, i.name, i.package, i.version, ", ".join(i.capabilities), desc)
    stdout.print(table)
