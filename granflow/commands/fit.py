"""`granflow fit` (issue 5)."""

import click

from granflow.commands._common import not_landed


@click.command("fit", context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(args):
    """Fit a continuum model to layer profiles."""
    not_landed("fit", 5)
