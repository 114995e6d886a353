"""`granflow compare-models` (issue 5)."""

import click

from granflow.commands._common import not_landed


@click.command("compare-models", context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(args):
    """Fit several models on the same profiles and compare them."""
    not_landed("compare-models", 5)
