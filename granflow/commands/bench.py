"""`granflow bench` (issue 6)."""

import click

from granflow.commands._common import not_landed


@click.command("bench", context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(args):
    """Measure what accuracy costs in time for every numerical knob."""
    not_landed("bench", 6)
