"""`granflow reproduce` (issue 7)."""

import click

from granflow.commands._common import not_landed


@click.command("reproduce", context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(args):
    """Reproduce the paper end to end on the embedded default scene."""
    not_landed("reproduce", 7)
