"""`granflow simulate` (issue 3)."""

import click

from granflow.commands._common import not_landed


@click.command("simulate", context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(args):
    """Run a scene with an engine plugin and write a trajectory / profiles."""
    not_landed("simulate", 3)
