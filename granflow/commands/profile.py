"""`granflow profile` (issue 4)."""

import click

from granflow.commands._common import not_landed


@click.command("profile", context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(args):
    """Turn trajectories into layer profiles in the common schema."""
    not_landed("profile", 4)
