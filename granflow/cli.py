"""The ``granflow`` command line. Commands live in :mod:`granflow.commands`, one module each."""

from __future__ import annotations

import importlib
import logging
import sys
from collections.abc import Mapping

import click

from granflow.errors import EXIT_SIGINT, GranflowError

#: every command by name, and its module in granflow.commands: a command's module is imported
#: only when the command runs (or ``--help`` lists them all), so ``granflow simulate`` does not
#: pay for the imports of ``bench`` or ``sweep``
COMMANDS = {
    "simulate": "simulate",
    "profile": "profile",
    "fit": "fit",
    "compare-models": "compare",
    "reproduce": "reproduce",
    "bench": "bench",
    "sweep": "sweep",
    "compile": "compile_cmd",
    "plugins": "plugins_cmd",
}

#: the commands that hold SIGINT / SIGTERM as a flag for their whole work (granflow.signals)
RUN_COMMANDS = frozenset({"simulate", "reproduce", "sweep"})


class GranflowGroup(click.Group):
    """Turns every :class:`GranflowError` into a one-line message and its exit code.

    ``lazy_commands``: command name -> module of :mod:`granflow.commands` (its ``command``),
    imported the first time the command is looked up."""

    def __init__(self, *args, lazy_commands: Mapping[str, str] | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy_commands = dict(lazy_commands or {})

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*self.commands, *self.lazy_commands})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in self.commands and cmd_name in self.lazy_commands:
            module = importlib.import_module(f"granflow.commands.{self.lazy_commands[cmd_name]}")
            self.add_command(module.command, cmd_name)
        return self.commands.get(cmd_name)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except GranflowError as exc:
            from rich.markup import escape

            from granflow.commands._common import console

            # escape: messages quote config keys like [profile], which are not rich markup
            console.print(f"[bold red]error:[/bold red] {escape(str(exc))}", highlight=False)
            ctx.exit(exc.exit_code)
        except KeyboardInterrupt:  # Ctrl-C in a command that is not a run (profile, fit, ...)
            from granflow.commands._common import console

            console.print("interrupted by SIGINT", highlight=False)
            ctx.exit(EXIT_SIGINT)


def _show_warnings_through_rich(show_location: bool) -> None:
    """Warnings from the core (unsteady flow, too few blocks, ...) are messages for the user:
    print them as one readable line, with the code location only in verbose mode."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        from rich.markup import escape

        from granflow.commands._common import console

        where = f" ({filename}:{lineno})" if show_location else ""
        console.print(f"[yellow]warning:[/yellow] {escape(str(message))}{where}", highlight=False)

    warnings.showwarning = show


def _print_version(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if not value or ctx.resilient_parsing:
        return
    from granflow import __version__  # looked up only here: the package metadata is slow

    click.echo(f"granflow, version {__version__}")
    ctx.exit()


@click.group(
    cls=GranflowGroup,
    lazy_commands=COMMANDS,
    context_settings={"help_option_names": ["-h", "--help"]},
)
@click.option(
    "--version",
    is_flag=True,
    expose_value=False,
    is_eager=True,
    callback=_print_version,
    help="Show the version and exit.",
)
@click.option("-v", "--verbose", "verbose", count=True, help="More detail (repeatable).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors and results; no progress bars.")
@click.pass_context
def main(ctx: click.Context, verbose: int, quiet: bool) -> None:
    """granflow: granular-flow simulations to layer profiles to fitted continuum models.

    Units throughout are the particle mass m, diameter σ and τ = sqrt(σ/g).
    """
    ctx.ensure_object(dict)
    ctx.obj["verbosity"] = -1 if quiet else verbose
    startup = ctx.obj.pop("startup_signals", None)  # held since the process began (entry.py)
    if startup is not None and ctx.invoked_subcommand not in RUN_COMMANDS:
        from granflow.signals import release_signals

        release_signals(*startup)  # Python's own handling, and a signal that came meanwhile
    _show_warnings_through_rich(show_location=verbose > 0)
    # libraries' INFO lines (Dask's scheduler logs 34 for a two-run sweep) only with -v
    level = {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)
    logging.basicConfig(
        level=logging.ERROR if quiet else level,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )


if __name__ == "__main__":  # pragma: no cover
    main()
