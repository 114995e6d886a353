"""`granflow sweep SWEEP.toml [-o DIR] [--scheduler ADDRESS] [--workers N]`: parameter sweeps.

Each run (simulate -> profile -> fit) is one Dask task, on a local cluster (one worker process
per core) or an existing one. Finished runs are cached by content hash in DIR/cache, so a
repeated sweep does nothing new and an interrupted one resumes. Writes DIR/sweep.h5 (every run's
profiles and fits, with the sweep dimension), DIR/summary.csv and DIR/figures/. docs/sweep.md.
"""

from __future__ import annotations

import math
from pathlib import Path

import click

from granflow.atomic import check_output_dir
from granflow.commands._common import (
    config_options,
    console,
    exit_if_signalled,
    held_signals,
    progress_bar,
    stdout,
    verbosity,
)


def _fmt(value: float, err: float) -> str:
    # compact: a sweep table has many columns
    if not math.isfinite(value):
        return "-"
    return f"{value:.3g}±{err:.1g}" if math.isfinite(err) else f"{value:.3g}±?"


def _plan_lines(plan) -> list[str]:
    from granflow.sweep.plan import result_done

    lines = [
        f"base scene {plan.base_source}; {len(plan.runs)} runs ({plan.sweep.combine} of "
        + ", ".join(f"{k} x{len(v)}" for k, v in plan.axes.items())
        + ")",
        "each run: simulate with its engine, profile on the fly, fit "
        + ", ".join(f.name for f in plan.fits),
    ]
    for run in plan.runs:
        if run.task is None:
            state = f"INVALID, will fail: {run.error}"
        elif result_done(run.task.result_path, run.task.run_key):
            state = f"cached ({run.task.run_key[:12]})"
        else:
            state = f"to run ({run.task.run_key[:12]})"
        lines.append(f"run {run.index}: {run.label}: {state}")
    out = plan.out_dir
    lines.append(f"write {out / 'sweep.h5'}, {out / 'summary.csv'}, {out / 'figures'}/")
    return lines


def _table(plan, outcome, summary):
    from rich.markup import escape
    from rich.table import Table

    from granflow.sweep.quantities import QUANTITIES

    table = Table(title=f"sweep {plan.sweep_path} (value±stderr; ±?: no finite error)")
    table.add_column("run", justify="right")
    for key in plan.axes:
        table.add_column(key.rsplit(".", 1)[-1], justify="right")
    table.add_column("status")
    # only the quantities some run has (no micropolar columns when micropolar was not fitted)
    shown = [
        q
        for q in QUANTITIES
        if any(math.isfinite(qs.get(q.name, (math.nan,))[0]) for qs in summary.values())
    ]
    for q in shown:
        table.add_column(q.label, justify="right")
    for run, record in zip(plan.runs, outcome.records, strict=True):
        qs = summary.get(run.index, {})
        status = "ok" if record["stage"] != "cached" else "cached"
        if record["status"] != "ok":
            status = f"[red]failed: {escape(record['stage'])}[/red]"
        cells = [_fmt(*qs.get(q.name, (math.nan, math.nan))) for q in shown]
        table.add_row(str(run.index), *(str(run.values[k]) for k in plan.axes), status, *cells)
    return table


@click.command("sweep")
@click.argument("sweep_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    default=None,
    help="Output directory (default: <SWEEP stem>_sweep/ beside the sweep file); its cache/ "
    "holds finished runs, so rerunning resumes.",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDRESS",
    help="Address of an existing dask.distributed scheduler (e.g. tcp://host:8786); the "
    "output directory must be on a filesystem its workers share.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Worker processes of the local cluster (default: one per core, at most one per run).",
)
@config_options
def command(
    sweep_file: Path,
    output: Path | None,
    scheduler: str | None,
    workers: int | None,
    overrides: tuple[str, ...],
    dry_run: bool,
) -> None:
    """Run a parameter sweep: every combination of the axes in SWEEP_FILE, one Dask task each.

    Ctrl-C or SIGTERM stops it: runs not started are cancelled, running ones stop at the end
    of a chunk with a checkpoint; the same command again resumes."""
    from granflow.commands._common import dry_run_exit
    from granflow.sweep.plan import build_plan

    if scheduler is not None and workers is not None:
        from granflow.errors import ConfigError

        raise ConfigError(
            "--workers sets the size of the local cluster; an existing cluster (--scheduler) "
            "has its own workers",
            source="--workers",
        )
    out_dir = output if output is not None else sweep_file.with_name(sweep_file.stem + "_sweep")
    plan = build_plan(sweep_file, out_dir, overrides)
    check_output_dir(out_dir)
    if dry_run:
        dry_run_exit(plan.resolved, _plan_lines(plan))

    from granflow.sweep.execute import SweepInterrupted, run_sweep

    if verbosity() <= 0:  # Dask's INFO lines and shutdown tracebacks: only with -v
        from granflow.sweep.cluster import silence_cluster_logs

        silence_cluster_logs()

    with held_signals() as stop:
        try:
            with progress_bar("sweep") as progress:
                outcome = run_sweep(
                    plan,
                    scheduler=scheduler,
                    workers=workers,
                    progress=progress,
                    verbose=verbosity() > 0,
                    stop=stop,
                )
        except SweepInterrupted as exc:
            console.print(str(exc), highlight=False, markup=False)
            raise SystemExit(exc.exit_code) from None
        _report(plan, outcome, out_dir)
        exit_if_signalled(stop, f"every run had finished; the results are in {out_dir}")


def _report(plan, outcome, out_dir: Path) -> None:
    """Gather the runs into the sweep's outputs, print the table and what failed."""
    from granflow.errors import GranflowError
    from granflow.sweep.gather import write_outputs

    written = write_outputs(plan, outcome)
    figures, summary = written["figures"], written["summary"]
    stdout.print(_table(plan, outcome, summary))
    console.print(
        f"{outcome.executed} run(s) executed"
        + (f" on {outcome.workers} worker(s)" if outcome.executed else "")
        + f", {outcome.cached} found in the cache; wrote {out_dir / 'sweep.h5'}, "
        f"{out_dir / 'summary.csv'} and {len(figures)} figure files in {out_dir / 'figures'}",
        highlight=False,
    )
    for record in outcome.records:
        warns = record.get("warnings", [])
        if warns:
            console.print(
                f"[yellow]run {record['index']}: {len(warns)} warning(s)[/yellow]"
                + ("" if verbosity() > 0 else " (-v shows them)"),
                markup=True,
                highlight=False,
            )
            if verbosity() > 0:
                for w in warns:
                    console.print(f"  {w}", highlight=False, markup=False)
    from rich.markup import escape

    failed = outcome.failed
    for record in failed:
        run = plan.runs[record["index"]]
        console.print(
            f"[red]run {run.index} ({escape(run.label)}) failed at {escape(record['stage'])}:"
            f"[/red] {escape(record['error'])}",
            markup=True,
            highlight=False,
        )
        if record.get("traceback") and verbosity() > 0:
            console.print(record["traceback"], markup=False, highlight=False)
    if failed:
        which = ", ".join(str(r["index"]) for r in failed)
        raise GranflowError(
            f"{len(failed)} of {len(plan.runs)} runs failed (run {which}); the others are in "
            f"{out_dir / 'sweep.h5'}. Fix the cause and run the same command again: finished "
            "runs are not repeated"
        )
