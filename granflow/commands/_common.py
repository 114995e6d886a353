"""What every command shares: config options, dry runs, progress bars, the console."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import click

if TYPE_CHECKING:
    from rich.console import Console

    from granflow.progress import ProgressCallback, ProgressEvent


class LazyConsole:
    """A rich ``Console`` made on first use: importing rich costs a tenth of a second of every
    start-up, and ``granflow --help`` never prints through it."""

    def __init__(self, **options: Any):
        self._options = options
        self._console: Console | None = None

    @property
    def rich(self) -> Console:
        if self._console is None:
            from rich.console import Console

            self._console = Console(**self._options)
        return self._console

    def plain(self, text: str) -> None:
        """One line of plain text, as ``print(text, markup=False, highlight=False)`` gives it;
        written without rich while nothing has made the console yet (``-q simulate`` prints
        only this line: importing rich for it was a tenth of its start-up)."""
        if self._console is None:
            click.echo(text, err=self._options.get("stderr", False))
        else:
            self._console.print(text, markup=False, highlight=False)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.rich, name)


if TYPE_CHECKING:
    from granflow.signals import StopFlag

# messages and progress go to stderr; soft_wrap: a message stays one line however long (a log
# or a pipe gets no line breaks inserted at 80 columns)
console = LazyConsole(stderr=True, highlight=False, soft_wrap=True)
stdout = LazyConsole(highlight=False, soft_wrap=True)  # results (tables, JSON, TOML) to stdout


def verbosity() -> int:
    """-1 quiet, 0 normal, 1 verbose (set by the ``granflow`` group)."""
    ctx = click.get_current_context(silent=True)
    while ctx is not None:
        if isinstance(ctx.obj, dict) and "verbosity" in ctx.obj:
            return ctx.obj["verbosity"]
        ctx = ctx.parent
    return 0


def config_options(func: Callable) -> Callable:
    """Add ``--set KEY=VALUE`` (repeatable) and ``--dry-run`` to a config-driven command."""
    func = click.option(
        "--dry-run",
        is_flag=True,
        help="Print the fully resolved config as TOML and the plan, then exit.",
    )(func)
    func = click.option(
        "--set",
        "overrides",
        multiple=True,
        metavar="KEY=VALUE",
        help="Override a config value, e.g. --set engine.contact.e_n=0.8 (repeatable; values "
        "are TOML literals).",
    )(func)
    return func


def dry_run_exit(resolved: dict[str, Any], plan: list[str]) -> None:
    """Print the resolved config (stdout, valid TOML) and the plan (as TOML comments), exit 0."""
    from granflow.config import to_toml

    click.echo(to_toml(resolved), nl=False)
    click.echo("")
    click.echo("# plan:")
    for line in plan:
        click.echo(f"#   {line}")
    raise SystemExit(0)


def _label(event: ProgressEvent, bar: Any) -> str:
    """A task's label in the bar; a compile's whole message is printed once as a line
    (granflow.compile_notice), whatever the terminal's width, and its row is "compile"."""
    from granflow.compile_notice import is_compile

    if not is_compile(event):
        return event.task
    bar.console.print(event.task)
    return "compile"


@contextlib.contextmanager
def held_signals() -> Iterator[StopFlag]:
    """For the run commands (simulate, reproduce, sweep): SIGINT and SIGTERM only set the
    yielded flag for the whole command (granflow.signals), so a signal at any moment, a
    second Ctrl-C included, never raises in the middle of writing a file. The parts that
    run (the driver, a sweep) answer it themselves; :func:`exit_if_signalled` answers one
    that came when nothing could (as the work ended)."""
    from granflow.signals import StopFlag, deferred_signals

    with deferred_signals(StopFlag()) as stop:
        yield stop


def exit_if_signalled(stop: StopFlag, what: str) -> None:
    """One line and status 130 / 143 if a signal came; ``what`` says what is done."""
    if stop:
        console.plain(f"interrupted by {stop.name}: {what}")
        raise SystemExit(stop.exit_status)


@contextlib.contextmanager
def progress_bar(task: str) -> Iterator[ProgressCallback]:
    """A rich progress bar driven by the core's progress callback (silent with --quiet)."""
    if verbosity() < 0:
        yield lambda event: None
        return
    from rich.progress import (
        BarColumn,
        Progress,
        TaskProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TaskProgressColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[info]}"),
        console=console.rich,
        transient=False,
    ) as bar:
        tasks: dict[str, Any] = {}
        last: dict[str, float] = {}  # per task: a rare task (a compile) is never skipped
        latest: dict[str, ProgressEvent] = {}  # the newest event of each task, drawn at the end

        def draw(event: ProgressEvent) -> None:
            info = "  ".join(
                f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                for k, v in event.info.items()
            )
            bar.update(tasks[event.task], completed=event.completed, total=event.total, info=info)

        def callback(event: ProgressEvent) -> None:
            if event.task not in tasks:
                tasks[event.task] = bar.add_task(_label(event, bar), total=event.total, info="")
            latest[event.task] = event
            now = time.monotonic()
            finished = event.total is not None and event.completed >= event.total
            # redraw a task at most ten times a second
            if now - last.get(event.task, -1.0) < 0.1 and not finished:
                return
            last[event.task] = now
            draw(event)

        yield callback
        for event in latest.values():  # the bar ends showing where the work ended
            draw(event)
